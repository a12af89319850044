"""Independent reference implementations used as test oracles (the whole suite's one set).

The core tests import this module as ``oracles``; the Blender tests reach it through
``tests/blender/helpers.py``. Everything here is written for clarity, not speed: one
element at a time, with ``scipy.linalg.expm`` / ``scipy.linalg.logm`` for the group
exponential and logarithm, and a plain loop over output points for the subdivision
rules. Nothing here imports the code under test; scheme masks are written out from the
table in ``shared/schemes.md``.

Conventions (the contract of ``liesub_addon.core``):

- SE(3) twist ``xi = (omega, v)``, rotation part first; ``exp(xi) = expm([[hat(omega), v],
  [0, 0]])``.
- SO(3) x R^3: a 4x4 matrix ``[[R, t], [0, 1]]``, product ``(R1 R2, t1 + t2)``,
  coordinates ``(omega, t)``.
- Positive scales: componentwise product, ``log`` is the natural logarithm.
- R^n: addition; the "logarithm" of ``p^-1 q`` is ``q - p``.
- Linear rule (3.1): ``Sp_j = sum_i a_{j-2i} p_i``; difference form (3.3)-(3.4); the
  log-exp rule T (3.6)-(3.7) and the alternative T~ of section 6.
- Open data: the difference sequence ``v_0 .. v_{n-2}`` is extended by mirror reflection
  (``numpy.pad(..., mode="symmetric")``). Primal schemes give ``2n - 1`` points per round,
  the first and last pose kept; dual schemes give ``p_0``, the ``2(n - 1)`` new points of
  the ``n - 1`` intervals, ``p_{n-1}``.
- Closed data: ``n * 2**rounds`` points, output ``2i + eps`` built on base point ``i``.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import scipy.linalg

F = Fraction

# --------------------------------------------------------------------------- masks
# Written out from the table in shared/schemes.md: {index j: a_j}.


def _mask(coeffs, start, denom=1):
    return {start + k: F(c) / denom for k, c in enumerate(coeffs) if c != 0}


def four_point_mask(w="1/16"):
    w = F(w)
    return {-3: -w, -1: F(1, 2) + w, 0: F(1), 1: F(1, 2) + w, 3: -w}


def dfh_mask(w="1/128"):
    w = F(w)
    coeffs = (-5 * w, -7 * w, F(1, 4) + 3 * w, F(3, 4) + 9 * w, F(3, 4) + 9 * w,
              F(1, 4) + 3 * w, -7 * w, -5 * w)
    return _mask(coeffs, -4)


def bspline_mask(degree):
    m = -(-(degree + 1) // 2)
    return {j - m: F(math.comb(degree + 1, j), 2**degree) for j in range(degree + 2)}


MASKS = {
    "cubic_bspline": _mask((1, 4, 6, 4, 1), -2, 8),
    "chaikin": _mask((1, 3, 3, 1), -2, 4),
    "four_point": four_point_mask(),
    "six_point": _mask((3, 0, -25, 0, 150, 256, 150, 0, -25, 0, 3), -5, 256),
    "dfh": _mask((-5, -7, 35, 105, 105, 35, -7, -5), -4, 128),
}
PRIMAL = {"cubic_bspline": True, "chaikin": False, "four_point": True, "six_point": True,
          "dfh": False}
INTERPOLATORY = {"cubic_bspline": False, "chaikin": False, "four_point": True,
                 "six_point": True, "dfh": False}
REGISTRY = tuple(MASKS)


def as_mask(scheme):
    """A mask dict from a registry name, a dict, or an object with ``mask`` and ``start``."""
    if isinstance(scheme, str):
        return dict(MASKS[scheme])
    if isinstance(scheme, dict):
        return {int(k): F(v) for k, v in scheme.items() if v != 0}
    return {scheme.start + k: F(c) for k, c in enumerate(scheme.mask) if c != 0}


def coef(a, j):
    return a.get(j, F(0))


def offsets(a):
    """(offset(0), offset(1)): parameter of Sp_{2i+eps} minus i on data p_k = k."""
    out = []
    for eps in (0, 1):
        s = F(0)
        for j, c in a.items():
            if (j - eps) % 2 == 0:
                k = (eps - j) // 2  # eps - 2k = j
                s += k * c
        out.append(s)
    return tuple(out)


def diff_rows(a):
    """Difference-form rows (3.3)-(3.4) from the formula in schemes.md.

    ``Sp_{2i+eps} = p_i + sum_{j>=1} (sum_{l>=j} a_{eps-2l}) w_{i+j-1}
    - sum_{j>=1} (sum_{l>=j} a_{eps+2l}) w_{i-j}``. Returns ``(even, odd)`` dicts
    ``{k: c}`` meaning ``sum_k c w_{i+k}``.
    """
    reach = max(abs(j) for j in a) // 2 + 2
    rows = []
    for eps in (0, 1):
        row = {}
        for j in range(1, reach + 1):
            fwd = sum((coef(a, eps - 2 * m) for m in range(j, reach + 1)), F(0))
            bwd = sum((coef(a, eps + 2 * m) for m in range(j, reach + 1)), F(0))
            if fwd:
                row[j - 1] = row.get(j - 1, F(0)) + fwd
            if bwd:
                row[-j] = row.get(-j, F(0)) - bwd
        rows.append({k: c for k, c in sorted(row.items()) if c != 0})
    return rows[0], rows[1]


def reach(a):
    """Largest |j| such that some a_{eps - 2j} is nonzero."""
    r = 0
    for j in a:
        for eps in (0, 1):
            if (eps - j) % 2 == 0:
                r = max(r, abs((eps - j) // 2))
    return r


# --------------------------------------------------------------------------- SO(3), SE(3)


def hat3(w):
    w = np.asarray(w, dtype=float)
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def vee3(m):
    return np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]]) / 2.0


def se3_hat(xi):
    xi = np.asarray(xi, dtype=float)
    m = np.zeros((4, 4))
    m[:3, :3] = hat3(xi[:3])
    m[:3, 3] = xi[3:]
    return m


def se3_vee(m):
    return np.concatenate([vee3(m[:3, :3]), m[:3, 3]])


def _real_logm(m):
    lg = scipy.linalg.logm(m)
    if np.iscomplexobj(lg):
        if np.max(np.abs(lg.imag)) > 1e-9:
            raise ValueError("logm has no real principal value here")
        lg = lg.real
    return lg


def so3_exp(w):
    return scipy.linalg.expm(hat3(w))


def so3_log(r):
    return vee3(_real_logm(np.asarray(r, dtype=float)))


def se3_exp(xi):
    g = scipy.linalg.expm(se3_hat(xi))
    g[3] = (0.0, 0.0, 0.0, 1.0)  # expm leaves rounding noise in the bottom row
    return g


def se3_log(g):
    return se3_vee(_real_logm(np.asarray(g, dtype=float)))


def rotation_angle(w):
    return float(np.linalg.norm(np.asarray(w)[..., :3]))


class OSE3:
    dof = 6
    name = "SE3"

    @staticmethod
    def exp(xi):
        return se3_exp(xi)

    @staticmethod
    def log(g):
        return se3_log(g)

    @staticmethod
    def compose(a, b):
        return a @ b

    @staticmethod
    def inverse(g):
        out = np.eye(4)
        out[:3, :3] = g[:3, :3].T
        out[:3, 3] = -g[:3, :3].T @ g[:3, 3]
        return out

    @staticmethod
    def zero(p):
        return np.zeros(6)


class OSO3:
    dof = 3
    name = "SO3"

    @staticmethod
    def exp(w):
        return so3_exp(w)

    @staticmethod
    def log(r):
        return so3_log(r)

    @staticmethod
    def compose(a, b):
        return a @ b

    @staticmethod
    def inverse(r):
        return r.T.copy()

    @staticmethod
    def zero(p):
        return np.zeros(3)


class OSO3xR3:
    dof = 6
    name = "SO3xR3"

    @staticmethod
    def exp(x):
        out = np.eye(4)
        out[:3, :3] = so3_exp(x[:3])
        out[:3, 3] = x[3:]
        return out

    @staticmethod
    def log(g):
        return np.concatenate([so3_log(g[:3, :3]), g[:3, 3]])

    @staticmethod
    def compose(a, b):
        out = np.eye(4)
        out[:3, :3] = a[:3, :3] @ b[:3, :3]
        out[:3, 3] = a[:3, 3] + b[:3, 3]
        return out

    @staticmethod
    def inverse(g):
        out = np.eye(4)
        out[:3, :3] = g[:3, :3].T
        out[:3, 3] = -g[:3, 3]
        return out

    @staticmethod
    def zero(p):
        return np.zeros(6)


class OScale:
    name = "scale"

    @staticmethod
    def exp(x):
        return np.exp(x)

    @staticmethod
    def log(s):
        return np.log(s)

    @staticmethod
    def compose(a, b):
        return a * b

    @staticmethod
    def inverse(s):
        return 1.0 / s

    @staticmethod
    def zero(p):
        return np.zeros(np.shape(p))


class ORn:
    name = "Rn"

    @staticmethod
    def exp(x):
        return np.array(x, dtype=float)

    @staticmethod
    def log(p):
        return np.array(p, dtype=float)

    @staticmethod
    def compose(a, b):
        return a + b

    @staticmethod
    def inverse(p):
        return -p

    @staticmethod
    def zero(p):
        return np.zeros(np.shape(p))


GROUPS = {"SE3": OSE3, "SO3": OSO3, "SO3xR3": OSO3xR3, "scale": OScale, "Rn": ORn}


# --------------------------------------------------------------------------- subdivision


def _sym_index(m, lo, hi):
    """Index map of numpy.pad(arange(m), (lo, hi), mode='symmetric'), keyed by position."""
    return np.pad(np.arange(m), (lo, hi), mode="symmetric")


def _select_open(n, a, primal):
    """(i, eps) of the new points of an open round, in parameter order."""
    off = offsets(a)
    cand = []
    for i in range(n):
        for eps in (0, 1):
            t = i + off[eps]
            if (primal and 0 <= t <= n - 1) or (not primal and 0 < t < n - 1):
                cand.append((t, i, eps))
    cand.sort()
    return off, cand


def _is_primal(a):
    return offsets(a)[0].denominator == 1


def subdivide_round(points, scheme, group="SE3", closed=False, variant="difference",
                    differences=None):
    """One round of T (3.6)-(3.7), T~ (section 6) or, for group 'Rn', the linear rule."""
    G = GROUPS[group] if isinstance(group, str) else group
    a = as_mask(scheme)
    P = [np.array(p, dtype=float) for p in points]
    n = len(P)
    nd = n if closed else n - 1
    if differences is None:
        V = [G.log(G.compose(G.inverse(P[i]), P[(i + 1) % n])) for i in range(nd)]
    else:
        V = [np.array(v, dtype=float) for v in differences]
        assert len(V) == nd
    L = reach(a) + 2
    zero = G.zero(V[0]) if V else None

    if closed:
        def v(k):
            return V[k % n]

        def point(k):
            return P[k % n]
    else:
        idx = _sym_index(nd, L + n, L + n)

        def v(k):
            return V[idx[k + L + n]]

        # ghost points from the extended difference sequence: p_{k+1} = p_k exp(v_k)
        ext = {k: P[k] for k in range(n)}
        for k in range(-1, -L - 1, -1):
            ext[k] = G.compose(ext[k + 1], G.inverse(G.exp(v(k))))
        for k in range(n, n + L):
            ext[k] = G.compose(ext[k - 1], G.exp(v(k - 1)))

        def point(k):
            return ext[k]

    rows = diff_rows(a)
    cache = {}

    def vij(i, j):  # v_{ij} = log(p_i^-1 p_{i+j}), section 6
        if (i, j) not in cache:
            cache[i, j] = G.log(G.compose(G.inverse(P[i]), point(i + j)))
        return cache[i, j]

    def new(i, eps):
        if variant == "difference":
            x = zero.copy()
            for k, c in rows[eps].items():
                x = x + float(c) * v(i + k)
        elif variant == "alternative":
            x = zero.copy()
            for j, c in a.items():
                if (eps - j) % 2 != 0:
                    continue
                jj = (eps - j) // 2  # a_{eps - 2 jj}
                if jj == 0:
                    continue
                x = x + float(c) * vij(i, jj)
        else:
            raise ValueError(variant)
        return G.compose(P[i], G.exp(x))

    if closed:
        return np.array([new(i, eps) for i in range(n) for eps in (0, 1)])
    primal = _is_primal(a)
    off, cand = _select_open(n, a, primal)
    out = [new(i, eps) for _, i, eps in cand]
    if primal:
        assert cand[0][0] == 0 and cand[-1][0] == n - 1
        out[0] = P[0].copy()
        out[-1] = P[-1].copy()
    else:
        out = [P[0].copy()] + out + [P[-1].copy()]
    return np.array(out)


def subdivide(points, scheme, rounds=1, group="SE3", closed=False, variant="difference",
              differences=None):
    """``rounds`` rounds of :func:`subdivide_round` (differences only for round one)."""
    P = np.array(points, dtype=float)
    for r in range(rounds):
        P = subdivide_round(P, scheme, group, closed, variant,
                            differences if r == 0 else None)
    return P


def linear_mask_round(points, scheme, closed=False):
    """The linear rule (3.1) straight from the mask, with point-reflected ghost points.

    Open data: ``p_{-j} = 2 p_0 - p_j`` and ``p_{n-1+j} = 2 p_{n-1} - p_{n-1-j}``. No end
    point is forced; for the shipped schemes the reflection keeps them by itself.
    """
    a = as_mask(scheme)
    P = np.array(points, dtype=float)
    n = len(P)

    def point(k):
        if closed:
            return P[k % n]
        if k < 0:
            return 2 * P[0] - P[-k]
        if k > n - 1:
            return 2 * P[n - 1] - P[2 * (n - 1) - k]
        return P[k]

    def rule(j):  # Sp_j = sum_i a_{j - 2i} p_i
        s = np.zeros_like(P[0])
        for m, c in a.items():
            if (j - m) % 2 == 0:
                s = s + float(c) * point((j - m) // 2)
        return s

    if closed:
        return np.array([rule(j) for j in range(2 * n)])
    primal = _is_primal(a)
    _, cand = _select_open(n, a, primal)
    out = [rule(2 * i + eps) for _, i, eps in cand]
    if not primal:
        out = [P[0].copy()] + out + [P[-1].copy()]
    return np.array(out)


def linear_mask_subdivide(points, scheme, rounds=1, closed=False):
    P = np.array(points, dtype=float)
    for _ in range(rounds):
        P = linear_mask_round(P, scheme, closed)
    return P


def params(n, scheme, rounds, closed=False):
    """Parameters of the output points: the linear rule on 0..n-1 (closed: lifted, period n)."""
    t = np.arange(n, dtype=float)
    m = n
    for _ in range(rounds):
        if closed:
            a = as_mask(scheme)

            def point(k, t=t, m=m):  # lifted: t_{k + m} = t_k + n
                return t[k % m] + n * (k // m)

            new = []
            for j in range(2 * m):
                s = 0.0
                for idx, c in a.items():
                    if (j - idx) % 2 == 0:
                        s += float(c) * point((j - idx) // 2)
                new.append(s)
            t = np.array(new)
            m = 2 * m
        else:
            # the difference form on R^1 handles the mirror extension for any n >= 2
            t = subdivide_round(t, scheme, "Rn", closed=False)
            m = len(t)
    return t


def output_count(n, scheme, rounds, closed=False):
    a = as_mask(scheme)
    primal = _is_primal(a)
    for _ in range(rounds):
        n = 2 * n if (closed or not primal) else 2 * n - 1
    return n


def linear_subdivide(points, scheme, rounds=1, closed=False, closing=None):
    """The linear rule S in difference form (3.3)-(3.4) on ``points (n, ...)``.

    Open: mirror-extended differences. Closed: periodic; with ``closing``, the difference
    after the last point reaches ``closing`` instead of the first point (lifted data, such as
    key times whose cycle closes one period after the first key).
    """
    X = np.array(points, dtype=float)
    for _ in range(rounds):
        steps = None
        if closed and closing is not None:
            steps = np.diff(np.concatenate((X, np.asarray(closing, dtype=float)[None])), axis=0)
        new = subdivide_round(X, scheme, "Rn", closed, differences=steps)
        if closed and closing is not None:
            closing = new[0] + (closing - X[0])
        X = new
    return X


def linear_times(times, scheme, rounds, closed=False, period=None):
    """Key times refined by the linear rule (closed: the closing key one period on)."""
    t = np.asarray(times, dtype=float)
    return linear_subdivide(t, scheme, rounds, closed, t[0] + period if closed else None)


# --------------------------------------------------------------------------- random data


def random_rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def random_pose(rng, tscale=1.0):
    g = np.eye(4)
    g[:3, :3] = random_rotation(rng)
    g[:3, 3] = rng.normal(size=3) * tscale
    return g


def random_twist(rng, max_angle=1.0, max_trans=1.0):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    ang = rng.uniform(0.0, max_angle)
    v = rng.uniform(-max_trans, max_trans, size=3)
    return np.concatenate([axis * ang, v])


def random_curve(rng, n, group="SE3", max_angle=1.0, max_trans=1.0):
    """A random sequence whose consecutive steps have rotation angle <= max_angle.

    Made with scipy's closed forms (fast); the oracle's own exp/log are not involved.
    """
    from scipy.spatial.transform import RigidTransform, Rotation

    steps = np.array([random_twist(rng, max_angle, max_trans) for _ in range(n - 1)])
    steps = steps.reshape(n - 1, 6)
    if group == "SE3":
        p = [random_pose(rng)]
        for g in RigidTransform.from_exp_coords(steps).as_matrix() if n > 1 else []:
            p.append(p[-1] @ g)
        return np.array(p)
    if group == "SO3":
        p = [random_rotation(rng)]
        for r in Rotation.from_rotvec(steps[:, :3]).as_matrix() if n > 1 else []:
            p.append(p[-1] @ r)
        return np.array(p)
    if group == "SO3xR3":
        p = [random_pose(rng)]
        rots = Rotation.from_rotvec(steps[:, :3]).as_matrix() if n > 1 else []
        for r, t in zip(rots, steps[:, 3:], strict=False):
            g = np.eye(4)
            g[:3, :3] = p[-1][:3, :3] @ r
            g[:3, 3] = p[-1][:3, 3] + t
            p.append(g)
        return np.array(p)
    if group == "scale":
        return np.exp(np.cumsum(rng.uniform(-0.5, 0.5, size=(n, 3)), axis=0))
    if group == "Rn":
        return np.cumsum(rng.normal(size=(n, 3)), axis=0)
    raise ValueError(group)


def is_rigid(g, tol=1e-10):
    g = np.asarray(g)
    r = g[..., :3, :3]
    eye = np.eye(3)
    ok = np.max(np.abs(np.swapaxes(r, -1, -2) @ r - eye)) < tol
    ok &= bool(np.all(np.linalg.det(r) > 0))
    if g.shape[-1] == 4:
        ok &= bool(np.allclose(g[..., 3, :], [0, 0, 0, 1], atol=0, rtol=0))
    return bool(ok)
