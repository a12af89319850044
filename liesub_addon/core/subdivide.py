"""Log-exponential subdivision of curves in Lie groups.

The linear rule (3.1) ``Sp_j = sum_i a_{j-2i} p_i`` written in difference form (3.3)-(3.4),

    Sp_{2i+eps} = p_i + sum_k c^eps_k w_{i+k},        w_i = p_{i+1} - p_i,

becomes the log-exponential rule T of (3.6)-(3.7),

    Tp_{2i+eps} = p_i exp(sum_k c^eps_k v_{i+k}),     v_i = log(p_i^-1 p_{i+1})   (3.5).

``variant="alternative"`` is the analogue T~ of section 6,
``T~p_{2i+eps} = p_i exp(sum_{j != 0} a_{eps-2j} v_{ij})`` with ``v_{ij} = log(p_i^-1 p_{i+j})``.

Implementation: each round keeps the points *and* the difference vectors. New points are
``p_i exp(x)``; the new difference between two consecutive new points
``q_a = p_i exp(x_a)`` and ``q_b = p_{i+s} exp(x_b)`` (s in {0, 1}) is the logarithm of
``q_a^-1 q_b`` (computed as ``exp(-x_a) exp(x_b)`` when both share the base point) on the
branch nearest its first-order prediction ``x_b - x_a + s v_i``. With principal logarithms
this is the rule above; the branch choice matters only when consecutive rotations reach pi
or more (spins), where it keeps the motion that the input differences describe. In the
abelian groups (``Rn``, ``scale``) the prediction is exact and every round is exactly the
linear rule.

Open curves (``closed=False``): the difference sequence ``v_0 .. v_{n-2}`` is extended by
mirror reflection, ``v_{-j} = v_{j-1}`` and ``v_{n-2+j} = v_{n-1-j}``. In a vector space this
is exactly the point reflection ``p_{-j} = 2 p_0 - p_j`` of the ends; in a Lie group it
extends a geodesic by the same geodesic, keeps the branch of a spin, needs no further
logarithm and works for any ``n >= 2``. New points are kept where their parameter lies in
``[0, n-1]``; the first and the last point are always the input's first and last (exactly),
prepended or appended for dual schemes, whose new points fall strictly inside the intervals.
So a primal scheme maps ``n`` points to ``2n - 1``, a dual scheme to ``2n``; a cubic B-spline
with this rule interpolates its end points, as with the linear point reflection.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from .groups import Rn, Scale, chunked, get_group
from .schemes import Scheme, get_scheme

__all__ = [
    "subdivide",
    "subdivide_params",
    "refine_keys",
    "resample",
    "path_differences",
    "RefinedKeys",
    "refine_many",
    "KeysError",
]

_VARIANTS = ("difference", "alternative")


# ----------------------------------------------------------------------------- plans
@dataclass(frozen=True)
class _Plan:
    """A scheme normalized so that its new points follow ``i + tau0 < i + tau1 < i + 1 + tau0``."""

    scheme: Scheme
    tau: tuple[float, float]
    rows: tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
    alt: tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
    reach: tuple[int, int]


@functools.lru_cache(maxsize=64)
def _plan(scheme: Scheme) -> _Plan:
    best = None
    span = len(scheme.mask) + 4
    for shift in range(-2 * span, 2 * span + 1):
        s = Scheme(scheme.name, scheme.mask, scheme.start + shift)
        t0, t1 = s.offset(0), s.offset(1)
        if 0 <= t0 < 1 and t0 < t1 < t0 + 1 and (best is None or t0 < best[0]):
            best = (t0, t1, s)
    if best is None:
        raise ValueError(
            f"scheme {scheme.name!r}: its new points are not ordered along the curve "
            "(no re-indexing puts the odd points between consecutive even points)"
        )
    t0, t1, s = best
    rows = []
    lo, hi = 0, 0
    for row in s.rows():
        offs = np.array(sorted(row), dtype=np.intp)
        coeffs = np.array([float(row[k]) for k in sorted(row)], dtype=np.float64)
        if offs.size:
            lo, hi = min(lo, int(offs.min())), max(hi, int(offs.max()))
        rows.append((offs, coeffs))
    alt = []
    for eps in (0, 1):
        # T~: sum over j != 0 of a_{eps - 2j} v_{ij}
        js = [j for j in range(-(s.stop - eps) // 2 - 1, (eps - s.start) // 2 + 2)
              if j != 0 and s.coefficient(eps - 2 * j) != 0]
        alt.append(
            (np.array(js, dtype=np.intp),
             np.array([float(s.coefficient(eps - 2 * j)) for j in js], dtype=np.float64))
        )
        if js:
            lo, hi = min(lo, min(js)), max(hi, max(js))
    return _Plan(s, (float(t0), float(t1)), tuple(rows), tuple(alt), (lo, hi))


# ----------------------------------------------------------------------------- validation
def _check_rounds(rounds):
    if isinstance(rounds, bool) or not isinstance(rounds, (int, np.integer)):
        raise TypeError(f"rounds must be an int, got {type(rounds).__name__}")
    if rounds < 0:
        raise ValueError(f"rounds must be >= 0, got {rounds}")
    return int(rounds)


def _check_points(G, points, what):
    P = G.validate(points, what)
    shape = G.point_shape
    if shape is not None and P.ndim != 1 + len(shape):
        raise ValueError(
            f"{what} for group {G.name} must have shape (n, {', '.join(map(str, shape))}), "
            f"got {P.shape}"
        )
    if P.ndim < 1:
        raise ValueError(f"{what} must be a sequence")
    return P


def _initial_differences(G, P, closed, differences, what):
    n = len(P)
    k = n if closed else n - 1
    rel = G.compose(G.inverse(P[:-1]), P[1:])
    if closed:
        rel = np.concatenate((rel, G.compose(G.inverse(P[-1:]), P[:1])), axis=0)
    if differences is None:
        return G.log(rel)
    V = np.asarray(differences, dtype=np.float64) if not isinstance(differences, str) else None
    if V is None:
        raise TypeError("differences must be an array")
    tshape = G.tangent_shape if G.tangent_shape is not None else P.shape[1:]
    if V.shape != (k,) + tuple(tshape):
        raise ValueError(
            f"differences must have shape {(k,) + tuple(tshape)} for {n} "
            f"{'closed' if closed else 'open'} points, got {V.shape}"
        )
    if not np.all(np.isfinite(V)):
        raise ValueError("differences contain NaN or infinite values")
    err = np.abs(G.exp(V) - rel).reshape(k, -1).max(axis=1)
    scale = 1.0 + np.abs(rel).reshape(k, -1).max(axis=1)
    bad = np.flatnonzero(err > 1e-6 * scale)
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"differences[{i}] does not carry {what} {i} to {what} {(i + 1) % n}: "
            f"|exp(v_{i}) - p_{i}^-1 p_{i + 1}| = {err[i]:.3g}"
        )
    return V


# ----------------------------------------------------------------------------- blocks
class _Blocks:
    """Group operations on (D, B, N) blocks: one row per component, B sequences of N points.

    The kernels of :mod:`.groups` work column by column on (D, N) arrays; batches of
    sequences are folded into the columns for them.
    """

    def __init__(self, G, sample):
        self.G = G
        self.abelian = G.abelian
        if G.abelian:
            self.trailing = sample.shape[2:]
            if G.name == "Rn":
                self.exp, self.mul, self.inv = (lambda x: x), np.add, np.negative
            else:
                self.exp, self.mul, self.inv = np.exp, np.multiply, np.reciprocal
        else:
            self.trailing = G.point_shape
            rows, dof = G.point_rows, G.dof
            self.exp = lambda x: _folded(G._exp, rows, x)
            self.mul = lambda a, b: _folded(G._mul, rows, a, b)
            self.inv = lambda g: _folded(G._inv, rows, g)
            self._near = lambda g, p: _folded(G._log_near, dof, g, p)

    def pack(self, P):
        """(B, N, *shape) -> (D, B, N)."""
        B, N = P.shape[:2]
        if self.abelian:
            return np.ascontiguousarray(np.moveaxis(P.reshape(B, N, -1), 2, 0))
        return self.G._pack(P.reshape((B * N,) + self.trailing)).reshape(-1, B, N)

    def unpack(self, X):
        D, B, N = X.shape
        if self.abelian:
            return np.ascontiguousarray(np.moveaxis(X, 0, 2)).reshape((B, N) + self.trailing)
        return self.G._unpack(X.reshape(D, B * N)).reshape((B, N) + self.trailing)

    def pack_tangent(self, V):
        B, N = V.shape[:2]
        return np.ascontiguousarray(np.moveaxis(V.reshape(B, N, -1), 2, 0))

    def unpack_tangent(self, W):
        D, B, N = W.shape
        shape = self.trailing if self.abelian else self.G.tangent_shape
        return np.ascontiguousarray(np.moveaxis(W, 0, 2)).reshape((B, N) + tuple(shape))

    def log_exact(self, a, b):
        """log(a^-1 b) in an abelian group."""
        return b - a if self.G.name == "Rn" else np.log(b / a)

    def log_near(self, g, pred):
        if self.abelian:  # the first-order prediction is exact in an abelian group
            return pred
        return self._near(g, pred)


def _folded(kernel, rows, *blocks):
    """A column kernel on (D, B, N) blocks: batch and sequence folded into the columns."""
    shape = blocks[0].shape[1:]
    flat = [b.reshape(b.shape[0], -1) for b in blocks]
    return chunked(kernel, rows, *flat).reshape((rows,) + shape)


# ----------------------------------------------------------------------------- one round
def _extend(V, lo, hi, n, closed):
    """Differences for indices ``lo .. n - 1 + hi`` (last axis): periodic, or mirrored."""
    left = max(0, -lo)
    idx = np.arange(-left, n + max(0, hi))
    if closed:
        return V[..., idx % n], left
    # Mirror the n-1 differences about both ends: ... v1 v0 | v0 ... v_{n-2} | v_{n-2} ...
    k = n - 1
    idx = np.mod(idx, 2 * k)
    return V[..., np.where(idx < k, idx, 2 * k - 1 - idx)], left


def _combine(Vx, left, n, offs, coeffs):
    """(3.6)-(3.7): ``sum_k c_k v_{i+k}`` for ``i = 0 .. n-1`` (last axis)."""
    out = np.zeros(Vx.shape[:-1] + (n,))
    for k, c in zip(offs, coeffs, strict=True):
        out += c * Vx[..., left + k: left + k + n]
    return out


def _alt_combine(ops, Vx, left, n, js, coeffs):
    """Section 6: ``sum_j a_j v_{ij}``, with ``exp(v_{ij})`` the chain from ``p_i`` to ``p_{i+j}``.

    Each ``v_{ij}`` is the logarithm of the chain on the branch nearest the sum of its links.
    """
    out = np.zeros(Vx.shape[:-1] + (n,))
    if js.size == 0:
        return out
    E = ops.exp(Vx)
    for sign in (1, -1):
        want = {abs(int(j)): c for j, c in zip(js, coeffs, strict=True) if j * sign > 0}
        if not want:
            continue
        chain, pred = None, np.zeros_like(out)
        for step in range(1, max(want) + 1):
            k = left + step - 1 if sign > 0 else left - step
            link = E[..., k: k + n] if sign > 0 else ops.inv(E[..., k: k + n])
            pred = pred + sign * Vx[..., k: k + n]
            chain = link if chain is None else ops.mul(chain, link)
            if step in want:
                out += want[step] * ops.log_near(chain, pred)
    return out


def _interleave(A, B):
    """Along the last axis: a_0, b_0, a_1, b_1, ... (B may have one entry fewer)."""
    out = np.empty(A.shape[:-1] + (A.shape[-1] + B.shape[-1],))
    out[..., 0::2], out[..., 1::2] = A, B
    return out


def _cat(*parts):
    return np.concatenate(parts, axis=-1)


def _split(A, n):
    """The first ``n`` entries along the last axis and the rest."""
    return A[..., :n], A[..., n:]


def _round(ops, plan, P, V, closed, variant):
    """One round on blocks: points ``P`` (D, B, n), differences ``V`` (dof, B, n or n-1).

    Every base point ``p_i`` gets an even and an odd new point ``p_i exp(x^eps_i)``; the new
    differences are ``log(exp(-x^0_i) exp(x^1_i))`` inside a base and
    ``log(q^1_i^-1 q^0_{i+1})`` across, each on the branch nearest its first-order prediction.
    Open curves then keep the run of new points with parameters in ``[0, n-1]`` and put the
    old end points at the ends.
    """
    n = P.shape[-1]
    lo, hi = plan.reach
    Vx, left = _extend(V, lo, hi, n, closed)
    if variant == "difference":
        X0 = _combine(Vx, left, n, *plan.rows[0])
        X1 = _combine(Vx, left, n, *plan.rows[1])
    else:
        X0 = _alt_combine(ops, Vx, left, n, *plan.alt[0])
        X1 = _alt_combine(ops, Vx, left, n, *plan.alt[1])
    # Even and odd points (and below, both kinds of differences) go through each kernel in
    # one call: fewer, larger array operations.
    E0, E1 = _split(ops.exp(_cat(X0, X1)), n)
    Q0, Q1 = _split(ops.mul(_cat(P, P), _cat(E0, E1)), n)
    k = n if closed else n - 1  # differences across bases: o_i -> e_{i+1}
    if closed:
        X0n = _cat(X0[..., 1:], X0[..., :1])
        Q0n = _cat(Q0[..., 1:], Q0[..., :1])
    else:
        X0n, Q0n = X0[..., 1:], Q0[..., 1:]
    pred = _cat(X1 - X0, X0n - X1[..., :k] + V[..., :k])
    if ops.abelian:
        W_in, W_across = _split(pred, n)
    else:
        rel = ops.mul(ops.inv(_cat(E0, Q1[..., :k])), _cat(E1, Q0n))
        W_in, W_across = _split(ops.log_near(rel, pred), n)
    Q = _interleave(Q0, Q1)
    W = _interleave(W_in, W_across)
    if closed:
        return Q, W
    X = _interleave(X0, X1)
    t0, t1 = plan.tau
    param = np.repeat(np.arange(n), 2) + np.tile(np.array([t0, t1]), n)
    keep = np.flatnonzero((param >= 0) & (param <= n - 1))
    a, b = keep[0], keep[-1] + 1  # a contiguous run
    Q, W, X, param = Q[..., a:b], W[..., a:b - 1], X[..., a:b], param[a:b]
    first, last = P[..., :1], P[..., -1:]
    # The ends are the old end points: at parameter 0 and n-1 they replace the new point
    # there (their differences are recomputed unless the rule already left that point in
    # place), otherwise they are added before the first and after the last new point.
    at_start, at_end = param[0] == 0, param[-1] == n - 1
    if not at_start:
        Q, X = _cat(first, Q), _cat(np.zeros_like(X[..., :1]), X)
        W = _cat(np.zeros_like(W[..., :1]), W)
    if not at_end:
        Q, X = _cat(Q, last), _cat(X, np.zeros_like(X[..., :1]))
        W = _cat(W, np.zeros_like(W[..., :1]))
    stale = []  # differences to recompute: (index of the difference, prediction)
    if not (at_start and not np.any(X[..., 0])):
        stale.append((0, X[..., 1:2]))
    if not (at_end and not np.any(X[..., -1])):
        stale.append((W.shape[-1] - 1, V[..., -1:] - X[..., -2:-1]))
    Q[..., :1], Q[..., -1:] = first, last
    if stale:
        idx = np.array([i for i, _ in stale])
        pred = _cat(*(p for _, p in stale))
        W[..., idx] = _boundary(ops, Q[..., idx], Q[..., idx + 1], pred)
    return Q, W


def _boundary(ops, qa, qb, pred):
    """The difference from ``qa`` to ``qb`` (one entry per sequence), nearest ``pred``."""
    if ops.abelian:
        return ops.log_exact(qa, qb)
    return ops.log_near(ops.mul(ops.inv(qa), qb), pred)


def _run(G, plan, P, V, rounds, closed, variant):
    """``rounds`` rounds on batches ``P`` (B, n, *shape), ``V`` (B, k, *tangent)."""
    ops = _Blocks(G, P)
    Pb, Vb = ops.pack(P), ops.pack_tangent(V)
    for _ in range(rounds):
        Pb, Vb = _round(ops, plan, Pb, Vb, closed, variant)
    return ops.unpack(Pb), ops.unpack_tangent(Vb)


def _run1(G, plan, P, V, rounds, closed, variant):
    """:func:`_run` for one sequence."""
    Q, W = _run(G, plan, P[None], V[None], rounds, closed, variant)
    return Q[0], W[0]


def _prepare(points, scheme, rounds, group, closed, variant, differences, what="points"):
    G = get_group(group)
    sch = get_scheme(scheme)
    rounds = _check_rounds(rounds)
    if variant not in _VARIANTS:
        raise ValueError(f"variant must be one of {_VARIANTS}, got {variant!r}")
    if not isinstance(closed, (bool, np.bool_)):
        raise TypeError(f"closed must be a bool, got {type(closed).__name__}")
    P = _check_points(G, points, what)
    if len(P) < 2:
        raise ValueError(f"subdivision needs at least 2 {what}, got {len(P)}")
    if closed and len(P) < 3:
        raise ValueError(f"closed subdivision needs at least 3 {what}, got {len(P)}")
    V = _initial_differences(G, P, bool(closed), differences, what[:-1] if what.endswith("s")
                             else what)
    return G, _plan(sch), P, V, rounds


# ----------------------------------------------------------------------------- public API
def subdivide(
    points,
    scheme,
    rounds=1,
    group="SE3",
    closed=False,
    variant="difference",
    differences=None,
    return_differences=False,
):
    """Refine ``points`` by ``rounds`` rounds of the log-exponential analogue of ``scheme``.

    Parameters
    ----------
    points : array
        ``(n, 4, 4)`` rigid transforms for ``"SE3"`` and ``"SO3xR3"``, ``(n, 3, 3)`` for
        ``"SO3"``, ``(n, ...)`` positive values for ``"scale"``, ``(n, ...)`` for ``"Rn"``.
    scheme : str or Scheme
        A registry name (``cubic_bspline``, ``chaikin``, ``four_point``, ``six_point``,
        ``dfh``) or a :class:`Scheme`.
    rounds : int
        Number of rounds (0 returns the input).
    group : str
        ``"SE3"`` (screw motions), ``"SO3xR3"`` (rotation and translation apart), ``"SO3"``,
        ``"scale"`` or ``"Rn"`` (the linear rule S itself).
    closed : bool
        Periodic data (output ``n * 2**rounds`` points, the first being ``Tp_0``) or open data
        (first and last point kept exactly; see the module docstring for the boundary rule).
    variant : {"difference", "alternative"}
        T of (3.6)-(3.7) or T~ of section 6.
    differences : array, optional
        Difference vectors ``v_i`` with ``p_{i+1} = p_i exp(v_i)`` (``(n-1, dof)`` open,
        ``(n, dof)`` closed; the last one closing the loop), which fix the branch of the
        logarithm where consecutive rotations reach pi or more. Default: principal logs.
    return_differences : bool
        Also return the difference vectors of the refined sequence.
    """
    G, plan, P, V, rounds = _prepare(points, scheme, rounds, group, closed, variant, differences)
    Q, W = _run1(G, plan, P, V, rounds, bool(closed), variant)
    return (Q, W) if return_differences else Q


def subdivide_params(n, scheme, rounds, closed=False):
    """Parameters of the refined points in key-index units.

    The linear rule applied to ``0, 1, ..., n-1`` with the boundary treatment of
    :func:`subdivide` (closed: the sequence continues with period ``n``).
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
        raise TypeError(f"n must be an int, got {type(n).__name__}")
    n = int(n)
    # Validates the arguments as subdivide does; the closed parameters are not periodic
    # (they grow by n per cycle), so the closing step 1 is passed to the rounds directly.
    _, plan, P, _, rounds = _prepare(np.arange(n, dtype=np.float64)[:, None], scheme, rounds,
                                     "Rn", closed, "difference", None)
    steps = np.ones((n if closed else n - 1, 1))
    return _run1(Rn, plan, P, steps, rounds, bool(closed), "difference")[0][:, 0]


@dataclass
class RefinedKeys:
    """Refined keys: ``times (m,)``, ``poses (m, 4, 4)``, ``scales (m, 3)``.

    ``monotone_fallback`` is True when the scheme's rule would have made the key times
    non-monotone and the times were refined by the monotone B-spline rule of the same kind
    (linear interpolation for primal schemes, Chaikin for dual ones) instead.
    ``differences`` are the difference vectors of the refined poses.
    """

    times: np.ndarray
    poses: np.ndarray
    scales: np.ndarray
    monotone_fallback: bool = False
    differences: np.ndarray | None = None


def _refine_times(times, plan, rounds, closed, period):
    """Key times (B, n) refined by the scheme's linear rule; per sequence, where that is not
    increasing, by the monotone B-spline rule of the same kind. Returns (times, fallback)."""
    ends = times[:, :1] + period[:, None] if closed else times[:, :0]
    steps = np.diff(np.concatenate((times, ends), axis=1), axis=1)
    t = _run(Rn, plan, times[:, :, None], steps[:, :, None], rounds, closed, "difference")[0]
    t = t[:, :, 0]
    ok = np.all(np.diff(t, axis=1) > 0, axis=1)
    if closed:
        ok &= t[:, 0] + period > t[:, -1]
    if np.all(ok):
        return t, ~ok
    fallback = _plan(Scheme.bspline(1) if plan.scheme.is_primal else Scheme.bspline(2))
    tf = _run(Rn, fallback, times[:, :, None], steps[:, :, None], rounds, closed,
              "difference")[0][:, :, 0]
    return np.where(ok[:, None], t, tf), ~ok


class KeysError(ValueError):
    """Bad keys given to :func:`refine_many`; ``index`` is the sequence at fault."""

    def __init__(self, index, message):
        super().__init__(f"sequence {index}: {message}" if index is not None else message)
        self.index = index


def _check_keys(t, P, S, closed, period):
    """Validate batched keys; raises :class:`KeysError` naming the first bad sequence."""
    B, n = t.shape
    if n < 2:
        raise KeysError(None, f"refining keys needs at least 2 keys, got {n}")
    if P.shape[:2] != (B, n) or S.shape != (B, n, 3):
        lead = (n,) if B == 1 else (B, n)
        got_p, got_s = (P.shape[1:], S.shape[1:]) if B == 1 else (P.shape, S.shape)
        raise KeysError(None, f"poses must have shape {lead + (4, 4)} and scales "
                        f"{lead + (3,)} for the key times, got {got_p} and {got_s}")
    dt = np.diff(t, axis=1)
    bad = np.flatnonzero(np.any(dt <= 0, axis=1))
    if bad.size:
        b = int(bad[0])
        i = int(np.argmax(dt[b] <= 0))
        raise KeysError(b, f"key times must increase: times[{i + 1}] = {t[b, i + 1]} <= "
                        f"{t[b, i]}")
    if closed:
        if n < 3:
            raise KeysError(None, f"a closed animation needs at least 3 distinct keys, got {n}")
        span = t[:, -1] - t[:, 0]
        bad = np.flatnonzero(~np.isfinite(period) | (period <= span))
        if bad.size:
            b = int(bad[0])
            raise KeysError(b, "a closed animation needs a period longer than its keys span "
                            f"({span[b]}), got {period[b]}")


def _per_sequence(check, *arrays):
    """Run ``check(*items)`` on each sequence; a ValueError becomes a KeysError naming it."""
    for b, items in enumerate(zip(*arrays, strict=True)):
        try:
            check(*items)
        except KeysError:
            raise
        except ValueError as err:
            raise KeysError(b, str(err)) from err


def refine_many(
    times,
    poses,
    scales,
    scheme,
    rounds,
    group="SE3",
    closed=False,
    period=None,
    differences=None,
    placement="subdivision",
):
    """:func:`refine_keys` for a batch of B sequences with the same number of keys at once.

    ``times (B, n)``, ``poses (B, n, 4, 4)``, ``scales (B, n, 3)``, ``period (B,)`` when
    closed, ``differences (B, n-1 or n, 6)`` or None. Every round is one set of array
    operations over the whole batch. Returns a list of B :class:`RefinedKeys`. Raises
    :class:`KeysError` (a ValueError) whose ``index`` names a bad sequence.
    """
    if placement not in ("subdivision", "frames"):
        raise ValueError(f"placement must be 'subdivision' or 'frames', got {placement!r}")
    G = get_group(group)
    if G.name not in ("SE3", "SO3xR3"):
        raise ValueError(f"refine_keys refines rigid poses in SE3 or SO3xR3, not {G.name}")
    plan = _plan(get_scheme(scheme))
    rounds = _check_rounds(rounds)
    closed = bool(closed)
    t = Rn.validate(times, "key times")
    if t.ndim != 2:
        raise ValueError(f"key times must have shape (B, n), got {t.shape}")
    P = np.asarray(poses, dtype=np.float64)
    S = np.asarray(scales, dtype=np.float64)
    period = (np.full(len(t), np.nan) if period is None
              else np.broadcast_to(np.asarray(period, dtype=np.float64), (len(t),)))
    _check_keys(t, P, S, closed, period)
    try:
        G.validate(P, "poses")
        Scale.validate(S, "scales")
    except ValueError:  # find the sequence at fault
        _per_sequence(lambda p, s: (G.validate(p, "poses"), Scale.validate(s, "scales")), P, S)
        raise
    V = _batch_differences(G, P, closed, differences)
    Q, W = _run(G, plan, P, V, rounds, closed, "difference")
    Vs = _batch_differences(Scale, S, closed, None)
    Sq, Ws = _run(Scale, plan, S, Vs, rounds, closed, "difference")
    new_t, fallback = _refine_times(t, plan, rounds, closed, period)
    if closed:
        new_t = np.concatenate((new_t, new_t[:, :1] + period[:, None]), axis=1)
        Q = np.concatenate((Q, Q[:, :1]), axis=1)
        Sq = np.concatenate((Sq, Sq[:, :1]), axis=1)
    out = []
    for b in range(len(t)):
        if placement == "frames":
            out.append(_frames(new_t[b], Q[b], Sq[b], W[b], Ws[b], G.name, closed, period[b],
                               bool(fallback[b])))
        else:
            out.append(RefinedKeys(new_t[b], Q[b], Sq[b], bool(fallback[b]), W[b]))
    return out


def _batch_differences(G, P, closed, differences):
    """Initial differences (B, k, dof): principal logs, or the given ones checked."""
    rel = G.compose(G.inverse(P[:, :-1]), P[:, 1:])
    if closed:
        rel = np.concatenate((rel, G.compose(G.inverse(P[:, -1:]), P[:, :1])), axis=1)
    if differences is None:
        return G.log(rel)
    B, k = rel.shape[:2]
    V = np.asarray(differences, dtype=np.float64)
    tshape = G.tangent_shape if G.tangent_shape is not None else P.shape[2:]
    if V.shape != (B, k) + tuple(tshape):
        raise ValueError(f"differences must have shape {(B, k) + tuple(tshape)}, got {V.shape}")
    _per_sequence(lambda p, v: _initial_differences(G, p, closed, v, "pose"), P, V)
    return V


def _frames(new_t, Q, Sq, W, Ws, group, closed, period, fallback):
    """The refined motion sampled at whole frames (geodesics between refined poses)."""
    if closed:
        first = math.ceil(new_t[0] - 1e-9)
        frames = np.arange(first, first + period + 1e-9)
        local = new_t[0] + np.mod(frames - new_t[0], period)
    else:
        inner = np.arange(math.ceil(new_t[0] - 1e-9), math.floor(new_t[-1] + 1e-9) + 1.0)
        frames = np.unique(np.concatenate(([new_t[0]], inner, [new_t[-1]])))
        local = frames
    # Closed: W has one difference per refined pose, the last one reaching the closing key.
    Qf = resample(new_t, Q, local, group, differences=W)
    Sf = resample(new_t, Sq, local, "scale", differences=Ws)
    return RefinedKeys(frames.astype(np.float64), Qf, Sf, fallback, None)


def refine_keys(
    times,
    poses,
    scales,
    scheme,
    rounds,
    group="SE3",
    closed=False,
    period=None,
    differences=None,
    placement="subdivision",
):
    """Refine keyed rigid-body motion: key times, poses and scales together.

    ``times (n,)`` increasing key times; ``poses (n, 4, 4)`` rigid transforms; ``scales (n, 3)``
    positive. Poses are refined in ``group`` (``"SE3"`` or ``"SO3xR3"``), scales in the
    positive-scale group, times by the linear rule of the same scheme (with a monotone
    fallback, see :class:`RefinedKeys`). ``closed``: the keys are one period of a cycle of
    length ``period`` (the closing key not included); the result ends with the closing key,
    equal to the first refined pose, one period after the first refined time.
    ``placement="frames"`` samples the refined motion at every whole frame (geodesics between
    refined poses) and keeps the exact first and last key times of an open animation.
    :func:`refine_many` does the same for many sequences at once.
    """
    t = Rn.validate(times, "key times")
    if t.ndim != 1:
        raise ValueError(f"key times must have shape (n,), got {t.shape}")
    if closed and (period is None or not math.isfinite(period)):
        raise ValueError(f"a closed animation needs a finite period, got {period}")
    diffs = None if differences is None else np.asarray(differences, dtype=np.float64)[None]
    try:
        return refine_many(t[None], np.asarray(poses, dtype=np.float64)[None],
                           np.asarray(scales, dtype=np.float64)[None], scheme, rounds,
                           group, closed, None if period is None else [period], diffs,
                           placement)[0]
    except KeysError as err:
        raise ValueError(str(err).removeprefix("sequence 0: ")) from None


def resample(times, points, new_times, group="SE3", differences=None):
    """Points at ``new_times`` on the geodesics between consecutive ``points``.

    ``p(t) = p_i exp(s v_i)`` with ``s = (t - t_i) / (t_{i+1} - t_i)`` on ``[t_i, t_{i+1}]``;
    ``differences`` (``(n-1, dof)`` or more) fix the branch of each ``v_i`` (default: principal
    logarithms). Times outside ``[times[0], times[-1]]`` are refused.
    """
    G = get_group(group)
    t = Rn.validate(times, "times")
    P = _check_points(G, points, "points")
    q = Rn.validate(new_times, "new times")
    n = len(t)
    if t.ndim != 1 or len(P) != n or n < 2:
        raise ValueError(f"times and points must have the same length >= 2, got {t.shape}, "
                         f"{P.shape}")
    if np.any(np.diff(t) <= 0):
        raise ValueError("times must increase")
    span = t[-1] - t[0]
    if np.any(q < t[0] - 1e-9 * span) or np.any(q > t[-1] + 1e-9 * span):
        raise ValueError(f"new times must lie within [{t[0]}, {t[-1]}]")
    if differences is None:
        V = G.log(G.compose(G.inverse(P[:-1]), P[1:]))
    else:
        V = np.asarray(differences, dtype=np.float64)[: n - 1]
    i = np.clip(np.searchsorted(t, q, side="right") - 1, 0, n - 2)
    s = np.clip((q - t[i]) / (t[i + 1] - t[i]), 0.0, 1.0)
    out = G.compose(P[i], G.exp(V[i] * s.reshape((-1,) + (1,) * (V.ndim - 1))))
    exact = np.isin(q, t)
    if np.any(exact):
        out[exact] = P[np.searchsorted(t, q[exact])]
    return out


def path_differences(samples, group="SE3"):
    """Difference vectors that follow sampled paths (spins).

    ``samples`` has shape ``(k, m, 4, 4)`` (``(k, m, 3, 3)`` for ``"SO3"``): for each of ``k``
    segments, ``m >= 2`` poses sampled along the played motion, start and end included.
    Returns ``(k, dof)`` vectors ``v`` with ``start^-1 end = exp(v)``, on the branch nearest
    the sum of the sub-step logarithms (so a keyed 360 degree turn stays a full turn).
    The samples must be dense enough that each sub-step turns by less than pi.
    """
    G = get_group(group)
    S = np.asarray(samples, dtype=np.float64)
    if G.point_shape is None or S.ndim != 2 + len(G.point_shape) or S.shape[1] < 2:
        raise ValueError(
            f"samples must have shape (k, m >= 2, {', '.join(map(str, G.point_shape or ()))}), "
            f"got {S.shape}"
        )
    G.validate(S.reshape((-1,) + G.point_shape), "sampled poses")
    sub = G.log(G.compose(G.inverse(S[:, :-1]), S[:, 1:]))
    pred = sub.sum(axis=1)
    total = G.compose(G.inverse(S[:, 0]), S[:, -1])
    return G.log_near(total, pred)
