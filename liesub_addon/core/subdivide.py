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

The rounds of the matrix groups run chunk by chunk on structure-of-arrays blocks (one row per
matrix entry), writing the new points straight into the next round's block and, in the last
round, into the output; the last round takes no logarithms unless the differences are
returned (:mod:`._lie_rounds`). In ``Rn`` the rule is applied in point form (3.1), which
there is the same rule (:mod:`._linear_rounds`).

Open curves (``closed=False``): the difference sequence ``v_0 .. v_{n-2}`` is extended by
mirror reflection, ``v_{-j} = v_{j-1}`` and ``v_{n-2+j} = v_{n-1-j}``. In a vector space this
is exactly the point reflection ``p_{-j} = 2 p_0 - p_j`` of the ends; in a Lie group it
extends a geodesic by the same geodesic, keeps the branch of a spin, needs no further
logarithm and works for any ``n >= 2``. New points are kept where their parameter lies in
``[0, n-1]``; the first and the last point are always the input's first and last (exactly),
prepended or appended for dual schemes, whose new points fall strictly inside the intervals.
So a primal scheme maps ``n`` points to ``2n - 1``, a dual scheme to ``2n``; a cubic B-spline
with this rule interpolates its end points, as with the linear point reflection.

The point reflection reproduces lines only: next to the ends, the refined curve has no
acceleration (its second differences vanish at the end points). ``ends="extrapolate"``
(interpolatory schemes) continues the differences instead by the quadratic through the three
nearest ones, ``v_{-1} = 3 v_0 - 3 v_1 + v_2`` (the line, or the constant, when there are
fewer): in a vector space the points continue the cubic through the four end points, so the
four-point and six-point schemes reproduce cubics up to the ends; in a Lie group it is the
same combination of the same differences, which needs no further logarithm and keeps the
branch of a spin. Key times are refined with the reflection either way.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ._blocks import block_ops
from ._lie_rounds import LIE_KERNELS, run_lie
from ._linear_rounds import block_round, run_linear
from .groups import Rn, get_group
from .schemes import Scheme, get_scheme

__all__ = ["subdivide", "subdivide_params"]

_VARIANTS = ("difference", "alternative")


# ----------------------------------------------------------------------------- rules
@dataclass(frozen=True, slots=True)
class _Rules:
    """A scheme's rules for one round, re-indexed so that its new points follow
    ``i + tau0 < i + tau1 < i + 1 + tau0``: the difference-form rows (3.3)-(3.4) of the even
    and odd points, the rows of T~ (section 6), and how far either reaches (``lo, hi``)."""

    scheme: Scheme
    tau: tuple[float, float]
    rows: tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
    alt: tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
    reach: tuple[int, int]
    ends: str = "reflect"


#: How an open curve is continued past its ends (see the module docstring).
ENDS = ("reflect", "extrapolate")


def _check_ends(ends, scheme: Scheme) -> str:
    if ends not in ENDS:
        raise ValueError(f"ends must be one of {ENDS}, got {ends!r}")
    if ends == "extrapolate" and not scheme.is_interpolatory:
        raise ValueError(
            f"ends='extrapolate' needs an interpolatory scheme (four_point, six_point), "
            f"not {scheme.name!r}: an approximating scheme would no longer keep its end points"
        )
    return ends


@functools.lru_cache(maxsize=64)
def round_rules(scheme: Scheme, ends: str = "reflect") -> _Rules:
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
    return _Rules(s, (float(t0), float(t1)), tuple(rows), tuple(alt), (lo, hi),
                  _check_ends(ends, scheme))

# ----------------------------------------------------------------------------- validation
def check_rounds(rounds):
    if isinstance(rounds, bool) or not isinstance(rounds, (int, np.integer)):
        raise TypeError(f"rounds must be an int, got {type(rounds).__name__}")
    if rounds < 0:
        raise ValueError(f"rounds must be >= 0, got {rounds}")
    return int(rounds)


def check_points(G, points, what):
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


def relative_steps(G, P, closed):
    """``p_i^-1 p_{i+1}`` for batches ``P (B, n, *shape)``; closed: also ``p_{n-1}^-1 p_0``."""
    rel = G.compose(G.inverse(P[:, :-1]), P[:, 1:])
    if closed:
        rel = np.concatenate((rel, G.compose(G.inverse(P[:, -1:]), P[:, :1])), axis=1)
    return rel


def bad_differences(G, V, rel, n, what):
    """The first sequence whose given differences ``V (B, k, *tangent)`` do not carry each of
    its ``n`` points to the next (``rel`` from :func:`relative_steps`): ``(sequence, message)``, or
    None when all do."""
    B, k = V.shape[:2]
    finite = np.isfinite(V).reshape(B, -1).all(axis=1)
    err = np.abs(G.exp(np.where(np.isfinite(V), V, 0.0)) - rel).reshape(B, k, -1).max(axis=2)
    wrong = err > 1e-6 * (1.0 + np.abs(rel).reshape(B, k, -1).max(axis=2))
    bad = np.flatnonzero(~finite | wrong.any(axis=1))
    if not bad.size:
        return None
    b = int(bad[0])
    if not finite[b]:
        return b, "differences contain NaN or infinite values"
    i = int(np.argmax(wrong[b]))
    return b, (f"differences[{i}] does not carry {what} {i} to {what} {(i + 1) % n}: "
               f"|exp(v_{i}) - p_{i}^-1 p_{i + 1}| = {err[b, i]:.3g}")


def _initial_differences(G, P, closed, differences, what):
    """The differences of one sequence ``P (n, *shape)``: principal logs, or ``differences``
    once checked."""
    n = len(P)
    k = n if closed else n - 1
    rel = relative_steps(G, P[None], closed)
    if differences is None:
        return G.log(rel)[0]
    if isinstance(differences, str):
        raise TypeError("differences must be an array")
    V = np.asarray(differences, dtype=np.float64)
    tshape = G.tangent_shape if G.tangent_shape is not None else P.shape[1:]
    if V.shape != (k,) + tuple(tshape):
        raise ValueError(
            f"differences must have shape {(k,) + tuple(tshape)} for {n} "
            f"{'closed' if closed else 'open'} points, got {V.shape}"
        )
    bad = bad_differences(G, V[None], rel, n, what)
    if bad is not None:
        raise ValueError(bad[1])
    return V


# ----------------------------------------------------------------------------- rounds
def run_rounds(G, rules, P, V, rounds, closed, variant, need_w=True):
    """``rounds`` rounds on batches ``P`` (B, n, *shape), ``V`` (B, k, *tangent).

    Returns the refined points and their differences (None unless ``need_w``). The matrix
    groups run the fused rounds of :mod:`._lie_rounds`, ``Rn`` the point form and ``scale``
    the block rounds of :mod:`._linear_rounds`.
    """
    if rounds and G.name in LIE_KERNELS:
        return run_lie(G, rules, P, V, rounds, closed, variant, need_w)
    if rounds and G.linear:
        return run_linear(rules, P, V, rounds, closed, need_w)
    ops = block_ops(G, P)
    Pb, Vb = ops.pack(P), ops.pack_tangent(V)
    for _ in range(rounds):
        Pb, Vb = block_round(ops, rules, Pb, Vb, closed, variant)
    return ops.unpack(Pb), ops.unpack_tangent(Vb)


def _run1(G, rules, P, V, rounds, closed, variant, need_w=True):
    """:func:`run_rounds` for one sequence."""
    Q, W = run_rounds(G, rules, P[None], None if V is None else V[None], rounds, closed, variant,
                need_w)
    return Q[0], (W[0] if W is not None else None)


def _prepare(points, scheme, rounds, group, closed, variant, differences, what="points",
             ends="reflect"):
    G = get_group(group)
    sch = get_scheme(scheme)
    rounds = check_rounds(rounds)
    if variant not in _VARIANTS:
        raise ValueError(f"variant must be one of {_VARIANTS}, got {variant!r}")
    if not isinstance(closed, (bool, np.bool_)):
        raise TypeError(f"closed must be a bool, got {type(closed).__name__}")
    P = check_points(G, points, what)
    if len(P) < 2:
        raise ValueError(f"subdivision needs at least 2 {what}, got {len(P)}")
    if closed and len(P) < 3:
        raise ValueError(f"closed subdivision needs at least 3 {what}, got {len(P)}")
    if differences is None and rounds and (G.name in LIE_KERNELS or G.linear):
        V = None  # principal logarithms on the engine's blocks; in Rn the points suffice
    else:
        V = _initial_differences(G, P, bool(closed), differences,
                                 what[:-1] if what.endswith("s") else what)
    return G, round_rules(sch, ends), P, V, rounds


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
    ends="reflect",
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
        In ``Rn`` the points determine the result (closed data: the last difference sets how
        far the sequence moves per period, zero for the principal one).
    return_differences : bool
        Also return the difference vectors of the refined sequence.
    ends : {"reflect", "extrapolate"}
        Open curves: how the differences continue past the ends (module docstring).
        ``"extrapolate"`` needs an interpolatory scheme.
    """
    G, rules, P, V, rounds = _prepare(points, scheme, rounds, group, closed, variant, differences,
                                      ends=ends)
    Q, W = _run1(G, rules, P, V, rounds, bool(closed), variant, bool(return_differences))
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
    _, rules, P, _, rounds = _prepare(np.arange(n, dtype=np.float64)[:, None], scheme, rounds,
                                     "Rn", closed, "difference", None)
    steps = np.ones((n if closed else n - 1, 1))
    return _run1(Rn, rules, P, steps, rounds, bool(closed), "difference")[0][:, 0]
