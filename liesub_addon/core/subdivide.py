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
``exp(-x_a) exp(s v_i) exp(x_b)`` on the branch nearest its first-order prediction
``x_b - x_a + s v_i``. With principal logarithms this is the rule above; the branch choice
matters only when consecutive rotations reach pi or more (spins), where it keeps the motion
that the input differences describe. In the abelian groups (``Rn``, ``scale``) the
prediction is exact and every round is exactly the linear rule.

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

import math
from dataclasses import dataclass

import numpy as np

from .groups import Rn, get_group
from .schemes import Scheme, get_scheme

__all__ = [
    "subdivide",
    "subdivide_params",
    "refine_keys",
    "resample",
    "path_differences",
    "RefinedKeys",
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


# ----------------------------------------------------------------------------- one round
def _extend(V, lo, hi, n, closed):
    """Differences for indices ``lo .. n - 1 + hi``: periodic, or mirrored at the ends."""
    left = max(0, -lo)
    if closed:
        idx = np.arange(-left, n + max(0, hi)) % n
        return V[idx], left
    right = max(0, hi + 1)
    pad = [(left, right)] + [(0, 0)] * (V.ndim - 1)
    return np.pad(V, pad, mode="symmetric"), left


def _combine(Vx, left, n, offs, coeffs):
    out = np.zeros((n,) + Vx.shape[1:])
    for k, c in zip(offs, coeffs, strict=True):
        out += c * Vx[left + k: left + k + n]
    return out


def _alt_combine(G, Vx, left, n, js, coeffs):
    """sum_j a_j v_{ij}, with v_{ij} the log of the chain exp(v_i) ... exp(v_{i+j-1})."""
    out = np.zeros((n,) + Vx.shape[1:])
    if js.size == 0:
        return out
    E = G.exp(Vx)
    for sign in (1, -1):
        sel = [(j, c) for j, c in zip(js, coeffs, strict=True) if j * sign > 0]
        if not sel:
            continue
        jmax = max(abs(j) for j, _ in sel)
        want = {abs(j): c for j, c in sel}
        chain = None
        pred = np.zeros_like(out)
        for step in range(1, jmax + 1):
            if sign > 0:
                k = left + step - 1
                Ek = E[k: k + n]
                pred = pred + Vx[k: k + n]
                chain = Ek if chain is None else G.compose(chain, Ek)
            else:
                k = left - step
                Ek = G.inverse(E[k: k + n])
                pred = pred - Vx[k: k + n]
                chain = Ek if chain is None else G.compose(chain, Ek)
            if step in want:
                out += want[step] * G.log_near(chain, pred)
    return out


def _round(G, plan, P, V, closed, variant):
    n = len(P)
    lo, hi = plan.reach
    Vx, left = _extend(V, lo, hi, n, closed)
    if variant == "difference":
        X0 = _combine(Vx, left, n, *plan.rows[0])
        X1 = _combine(Vx, left, n, *plan.rows[1])
    else:
        X0 = _alt_combine(G, Vx, left, n, *plan.alt[0])
        X1 = _alt_combine(G, Vx, left, n, *plan.alt[1])
    X = np.stack((X0, X1), axis=1).reshape((2 * n,) + X0.shape[1:])
    base = np.repeat(np.arange(n), 2)
    if not closed:
        t0, t1 = plan.tau
        param = base + np.tile(np.array([t0, t1]), n)
        keep = (param >= 0) & (param <= n - 1)
        X, base, param = X[keep], base[keep], param[keep]
        X[(param == 0) | (param == n - 1)] = 0.0
        zero = np.zeros((1,) + X.shape[1:])
        if param[0] > 0:
            X, base = np.concatenate((zero, X)), np.concatenate(([0], base))
        if param[-1] < n - 1:
            X, base = np.concatenate((X, zero)), np.concatenate((base, [n - 1]))
    E = G.exp(X)
    Q = G.compose(P[base], E)
    # New differences, each on the branch nearest its first-order prediction.
    if closed:
        nxt = np.roll(np.arange(len(X)), -1)
        step = (base[nxt] - base) % n
    else:
        nxt = np.arange(1, len(X))
        step = base[1:] - base[:-1]
    a = np.arange(len(nxt))
    vi = V[np.minimum(base[a], len(V) - 1)]
    sv = vi * step.reshape((-1,) + (1,) * (vi.ndim - 1))
    rel = G.compose(G.compose(G.inverse(E[a]), G.exp(sv)), E[nxt])
    W = G.log_near(rel, X[nxt] - X[a] + sv)
    if not closed:
        Q[0], Q[-1] = P[0], P[-1]
    return Q, W


def _run(G, plan, P, V, rounds, closed, variant):
    for _ in range(rounds):
        P, V = _round(G, plan, P, V, closed, variant)
    return P, V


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
    Q, W = _run(G, plan, P, V, rounds, bool(closed), variant)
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
    return _run(Rn, plan, P, steps, rounds, bool(closed), "difference")[0][:, 0]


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
    steps = np.diff(times) if not closed else np.diff(np.append(times, times[0] + period))
    G = Rn
    t, _ = _run(G, plan, times[:, None].copy(), steps[:, None], rounds, closed, "difference")
    t = t[:, 0]
    ok = np.all(np.diff(t) > 0)
    if closed:
        ok = ok and (t[0] + period > t[-1])
    if ok:
        return t, False
    fallback = Scheme.bspline(1) if plan.scheme.is_primal else Scheme.bspline(2)
    t, _ = _run(G, _plan(fallback), times[:, None].copy(), steps[:, None], rounds, closed,
                "difference")
    return t[:, 0], True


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
    equal to the first refined pose, one period after it. ``placement="frames"`` samples
    the refined motion at every whole frame (geodesics between refined poses), keeping the
    exact first and last key times of an open animation.
    """
    if placement not in ("subdivision", "frames"):
        raise ValueError(f"placement must be 'subdivision' or 'frames', got {placement!r}")
    G = get_group(group)
    if G.name not in ("SE3", "SO3xR3"):
        raise ValueError(f"refine_keys refines rigid poses in SE3 or SO3xR3, not {G.name}")
    t = Rn.validate(times, "key times")
    if t.ndim != 1:
        raise ValueError(f"key times must have shape (n,), got {t.shape}")
    n = len(t)
    if n < 2:
        raise ValueError(f"refining keys needs at least 2 keys, got {n}")
    if np.any(np.diff(t) <= 0):
        i = int(np.argmax(np.diff(t) <= 0))
        raise ValueError(f"key times must increase: times[{i + 1}] = {t[i + 1]} <= {t[i]}")
    P = np.asarray(poses, dtype=np.float64)
    S = np.asarray(scales, dtype=np.float64)
    if P.shape[:1] != (n,) or S.shape != (n, 3):
        raise ValueError(
            f"poses must have shape ({n}, 4, 4) and scales ({n}, 3) for {n} key times, "
            f"got {P.shape} and {S.shape}"
        )
    closed = bool(closed)
    if closed:
        if period is None or not math.isfinite(period) or period <= t[-1] - t[0]:
            raise ValueError(
                f"a closed animation needs a period longer than its keys span "
                f"({t[-1] - t[0]}), got {period}"
            )
        if n < 3:
            raise ValueError(f"a closed animation needs at least 3 distinct keys, got {n}")
    Gp, plan, Pv, V, rounds = _prepare(P, scheme, rounds, G.name, closed, "difference",
                                       differences, "poses")
    Q, W = _run(Gp, plan, Pv, V, rounds, closed, "difference")
    Gs, _, Sv, Vs, _ = _prepare(S, scheme, 0, "scale", closed, "difference", None, "scales")
    Sq, Ws = _run(Gs, plan, Sv, Vs, rounds, closed, "difference")
    new_t, fallback = _refine_times(t, plan, rounds, closed, period)
    if closed:
        new_t = np.append(new_t, new_t[0] + period)
        Q = np.concatenate((Q, Q[:1]))
        Sq = np.concatenate((Sq, Sq[:1]))
    if placement == "frames":
        if closed:
            first = math.ceil(new_t[0] - 1e-9)
            frames = np.arange(first, first + period + 1e-9)
            local = new_t[0] + np.mod(frames - new_t[0], period)
            local[-1] = new_t[0] + period if np.isclose(frames[-1] - first, period) else local[-1]
        else:
            inner = np.arange(math.ceil(new_t[0] - 1e-9), math.floor(new_t[-1] + 1e-9) + 1.0)
            frames = np.unique(np.concatenate(([new_t[0]], inner, [new_t[-1]])))
            local = frames
        # Closed: W has one difference per refined pose, the last one reaching the closing key.
        Qf = resample(new_t, Q, local, G.name, differences=W)
        Sf = resample(new_t, Sq, local, "scale", differences=Ws)
        return RefinedKeys(frames.astype(np.float64), Qf, Sf, fallback, None)
    return RefinedKeys(new_t, Q, Sq, fallback, W)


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
