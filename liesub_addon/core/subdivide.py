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
returned. In ``Rn`` the rule is applied in point form (3.1), which there is the same rule.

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
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ._kernels import (
    _RIGID_ORDER,
    _dp_invmul_into,
    _dp_log_near_into,
    _dp_log_rows,
    _dp_mul_into,
    _dp_rows,
    _log_rows,
    _rot_rows,
    _se3_invmul_into,
    _se3_log_near_into,
    _se3_log_rows,
    _se3_mul_into,
    _se3_rows,
    _so3_invmul_into,
    _so3_log_near_into,
    _so3_mul_into,
    chunked,
)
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


@functools.lru_cache(maxsize=64)
def _rules(scheme: Scheme) -> _Rules:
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
    return _Rules(s, (float(t0), float(t1)), tuple(rows), tuple(alt), (lo, hi))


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


def _relative(G, P, closed):
    """``p_i^-1 p_{i+1}`` for batches ``P (B, n, *shape)``; closed: also ``p_{n-1}^-1 p_0``."""
    rel = G.compose(G.inverse(P[:, :-1]), P[:, 1:])
    if closed:
        rel = np.concatenate((rel, G.compose(G.inverse(P[:, -1:]), P[:, :1])), axis=1)
    return rel


def _bad_differences(G, V, rel, n, what):
    """The first sequence whose given differences ``V (B, k, *tangent)`` do not carry each of
    its ``n`` points to the next (``rel`` from :func:`_relative`): ``(sequence, message)``, or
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
    rel = _relative(G, P[None], closed)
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
    bad = _bad_differences(G, V[None], rel, n, what)
    if bad is not None:
        raise ValueError(bad[1])
    return V


# ----------------------------------------------------------------------------- blocks
@dataclass(frozen=True, slots=True)
class _Blocks:
    """Group operations on (D, B, N) blocks: one row per component, B sequences of N points.

    The kernels of :mod:`._kernels` work column by column on (D, N) arrays; batches of
    sequences are folded into the columns for them. ``trailing`` is the shape of one point.
    """

    G: type
    trailing: tuple
    exp: Callable
    mul: Callable
    inv: Callable

    @property
    def abelian(self):
        return self.G.abelian

    def pack(self, P):
        """(B, N, *shape) -> (D, B, N)."""
        if self.abelian:
            return self.pack_tangent(P)
        B, N = P.shape[:2]
        return self.G._pack(P.reshape((B * N,) + self.trailing)).reshape(-1, B, N)

    def unpack(self, X):
        if self.abelian:
            return self.unpack_tangent(X)
        D, B, N = X.shape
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
        return _folded(self.G._log_near, self.G.dof, g, pred)


def _blocks(G, sample):
    """The block operations of group ``G`` for batches shaped like ``sample`` (B, N, ...)."""
    if G.name == "Rn":
        return _Blocks(G, sample.shape[2:], lambda x: x, np.add, np.negative)
    if G.abelian:
        return _Blocks(G, sample.shape[2:], np.exp, np.multiply, np.reciprocal)
    rows = G.point_rows
    return _Blocks(G, G.point_shape, lambda x: _folded(G._exp, rows, x),
                   lambda a, b: _folded(G._mul, rows, a, b),
                   lambda g: _folded(G._inv, rows, g))


def _folded(kernel, rows, *blocks):
    """A column kernel on (D, B, N) blocks: batch and sequence folded into the columns."""
    shape = blocks[0].shape[1:]
    flat = [b.reshape(b.shape[0], -1) for b in blocks]
    return chunked(kernel, rows, *flat).reshape((rows,) + shape)


# ----------------------------------------------------------------------------- one round
def _extend(V, lo, hi, n, closed):
    """Differences for indices ``lo .. n - 1 + hi`` (last axis): periodic, or mirrored."""
    left = max(0, -lo)
    right = max(0, hi) + (0 if closed else 1)  # entries after the last difference
    k = n if closed else n - 1
    if left <= k and right <= k:  # slices: periodic, or mirrored about both ends
        if closed:
            parts = (V[..., k - left:], V, V[..., :right])
        else:
            parts = (V[..., :left][..., ::-1], V, V[..., k - right:][..., ::-1])
        return np.concatenate(parts, axis=-1), left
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
    E = ops.exp(Vx) if np.any(np.abs(js) > 1) else None
    for sign in (1, -1):
        want = {abs(int(j)): c for j, c in zip(js, coeffs, strict=True) if j * sign > 0}
        if not want:
            continue
        chain, pred = None, np.zeros_like(out)
        for step in range(1, max(want) + 1):
            k = left + step - 1 if sign > 0 else left - step
            pred = pred + sign * Vx[..., k: k + n]
            if step == 1:  # one link: its logarithm nearest its own difference is that one
                if step in want:
                    out += want[step] * pred
                if max(want) == 1:
                    break
                chain = E[..., k: k + n] if sign > 0 else ops.inv(E[..., k: k + n])
                continue
            link = E[..., k: k + n] if sign > 0 else ops.inv(E[..., k: k + n])
            chain = ops.mul(chain, link)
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


def _round(ops, rules, P, V, closed, variant):
    """One round on blocks: points ``P`` (D, B, n), differences ``V`` (dof, B, n or n-1).

    Every base point ``p_i`` gets an even and an odd new point ``p_i exp(x^eps_i)``; the new
    differences are ``log(exp(-x^0_i) exp(x^1_i))`` inside a base and
    ``log(q^1_i^-1 q^0_{i+1})`` across, each on the branch nearest its first-order prediction.
    Open curves then keep the run of new points with parameters in ``[0, n-1]`` and put the
    old end points at the ends.
    """
    n = P.shape[-1]
    lo, hi = rules.reach
    Vx, left = _extend(V, lo, hi, n, closed)
    if variant == "difference":
        X0 = _combine(Vx, left, n, *rules.rows[0])
        X1 = _combine(Vx, left, n, *rules.rows[1])
    else:
        X0 = _alt_combine(ops, Vx, left, n, *rules.alt[0])
        X1 = _alt_combine(ops, Vx, left, n, *rules.alt[1])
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
    t0, t1 = rules.tau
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


# ----------------------------------------------------------------------------- fused rounds
# The matrix groups (SE3, SO3xR3, SO3) run each round chunk by chunk: the new points' tangent
# vectors, their exponentials, the products with the base points and the new differences of a
# chunk are computed while its columns are in cache, with scratch rows allocated once per
# round, and the new points go straight into their places in the next round's block (even and
# odd points through strided views) or, in the last round, into the (B, M, 4, 4) output. The
# last round computes no differences unless they are returned.
_FUSED_CHUNK = 8192  # columns per chunk: fewer, longer numpy calls; a chunk stays in L2


@dataclass(frozen=True, slots=True)
class _Lie:
    """Row kernels of one matrix group: ``rows`` per element, ``dof`` per tangent vector;
    ``order``: where each row goes in a flattened element of ``width`` entries."""

    rows: int
    dof: int
    exp: Callable  # exp(x rows, out rows)
    mul: Callable  # mul(a, b, out, tmp): a b
    invmul: Callable  # invmul(a, b, out, tmp, d): a^-1 b
    log_near: Callable  # log_near(g rows, prediction rows, out rows)
    log: Callable  # log(g rows, out rows): the principal logarithm
    order: tuple
    width: int


_LIE = {
    "SE3": _Lie(12, 6, _se3_rows, _se3_mul_into, _se3_invmul_into, _se3_log_near_into,
                _se3_log_rows, _RIGID_ORDER, 16),
    "SO3xR3": _Lie(12, 6, _dp_rows, _dp_mul_into, _dp_invmul_into, _dp_log_near_into,
                   _dp_log_rows, _RIGID_ORDER, 16),
    "SO3": _Lie(9, 3, _rot_rows, _so3_mul_into, _so3_invmul_into, _so3_log_near_into,
                _log_rows, tuple(range(9)), 9),
}


def _layout(rules, n, closed):
    """Where the new points of a round go: ``(a, b, off, M)``. The interleaved new points
    ``j = 2 i + eps`` in ``[a, b)`` are kept, at output index ``j - a + off``; ``M`` output
    points (open curves: the old end points at ``0`` and ``M - 1``)."""
    if closed:
        return 0, 2 * n, 0, 2 * n, True, True
    t0, t1 = rules.tau
    param = np.repeat(np.arange(n), 2) + np.tile(np.array([t0, t1]), n)
    keep = np.flatnonzero((param >= 0) & (param <= n - 1))
    a, b = int(keep[0]), int(keep[-1]) + 1  # a contiguous run
    at_start, at_end = bool(param[a] == 0), bool(param[b - 1] == n - 1)
    off = 0 if at_start else 1
    return a, b, off, (b - a) + off + (0 if at_end else 1), at_start, at_end


def _kept(a, b, eps, i0, i1):
    """The ``i`` in ``[i0, i1)`` whose new point ``2 i + eps`` lies in ``[a, b)``."""
    lo = max(i0, -((eps - a) // 2))  # ceil((a - eps) / 2)
    hi = min(i1, -((eps - b) // 2))
    return lo, max(lo, hi)


def _tangents(ops, rules, variant, Vx, left, eps, b0, b1, i0, ncols):
    """The tangent vectors ``x^eps_i`` of the new points, ``i = i0 .. i0 + ncols - 1``, of the
    sequences ``b0 .. b1 - 1``: (dof, b1 - b0, ncols), or None where the rule keeps ``p_i``."""
    if variant == "difference":
        offs, coeffs = rules.rows[eps]
        if offs.size == 0:
            return None
        out = np.empty((Vx.shape[0], b1 - b0, ncols))
        tmp = np.empty_like(out)
        for m, (k, c) in enumerate(zip(offs, coeffs, strict=True)):
            src = Vx[:, b0:b1, left + k + i0: left + k + i0 + ncols]
            np.multiply(src, c, out=out if m == 0 else tmp)
            if m:
                out += tmp
        return out
    js, coeffs = rules.alt[eps]
    if js.size == 0:
        return None
    lo, hi = rules.reach
    return _alt_combine(ops, Vx[:, b0:b1, i0: i0 + ncols + left + hi + 1], left, ncols,
                        js, coeffs)


def _tangent_pair(ops, rules, variant, Vx, left, b0, b1, i0, ncols):
    """:func:`_tangents` for both kinds of new points over the same columns.

    T~ shares its differences ``v_{ij}`` between them: with the chains
    ``C_j(i) = log(exp(v_i) ... exp(v_{i+j-1}))`` (each nearest the sum of its links),
    ``v_{ij} = C_j(i)`` and ``v_{i,-j} = -C_j(i-j)``, so each chain's logarithm is taken once.
    """
    if variant == "difference":
        return tuple(_tangents(ops, rules, variant, Vx, left, eps, b0, b1, i0, ncols)
                     for eps in (0, 1))
    js_all = [int(j) for eps in (0, 1) for j in rules.alt[eps][0]]
    if not js_all:
        return None, None
    back = max(0, -min(js_all))  # chains start this far before i0
    longest = max(abs(j) for j in js_all)
    width = ncols + back
    base = left + i0 - back  # Vx column of v_{i0 - back}
    V = Vx[:, b0:b1]
    chains = {1: V[..., base: base + width]}
    if longest > 1:
        L = _LIE[ops.G.name]
        nb = b1 - b0
        we = width + longest - 1
        xs = np.ascontiguousarray(V[..., base: base + we])
        E = np.empty((L.rows, nb * we))
        L.exp(_rows_of(xs, (nb * we,)), list(E))
        E = E.reshape(L.rows, nb, we)
        g, pred = E[..., :width], chains[1]
        tmp, acc = np.empty((nb, width)), np.empty((nb, width))
        for j in range(2, longest + 1):
            h = np.empty((L.rows, nb, width))
            L.mul(list(g), list(E[..., j - 1: j - 1 + width]), list(h), tmp, acc)
            g = h
            pred = pred + V[..., base + j - 1: base + j - 1 + width]
            if j in {abs(x) for x in js_all}:
                c = np.empty((L.dof, nb * width))
                L.log_near(_rows_of(g, (nb * width,)), _rows_of(pred, (nb * width,)), list(c))
                chains[j] = c.reshape(L.dof, nb, width)
    out = []
    for eps in (0, 1):
        js, coeffs = rules.alt[eps]
        if js.size == 0:
            out.append(None)
            continue
        x = np.zeros((V.shape[0], b1 - b0, ncols))
        for j, c in zip(js, coeffs, strict=True):
            j = int(j)
            if j > 0:
                x += c * chains[j][..., back: back + ncols]
            else:
                x -= c * chains[-j][..., back + j: back + j + ncols]
        out.append(x)
    return tuple(out)


def _rows_of(A, shape):
    """The rows of the block ``A`` (first axis), each viewed with ``shape``."""
    return [r.reshape(shape) for r in A]


def _store_block(L, Q, dest, final):
    """Points ``Q`` (rows, nb, m) into ``dest``: a block view (rows, nb, m), or in the last
    round an output view (nb, m, width), bottom rows included."""
    if not final:
        dest[...] = Q
        return
    nb, m = Q.shape[1:]
    buf = np.empty((L.width, nb, m))
    if L.width == 16:
        buf[12:15] = 0.0
        buf[15] = 1.0
    buf[list(L.order)] = Q
    dest[...] = buf.transpose(1, 2, 0)


def _lie_round(L, ops, rules, P, V, closed, variant, want_w, final, ext=None):
    """One round of T (or T~) on the blocks ``P`` (rows, B, n), ``V`` (dof, B, n or n-1)
    (or only their extension ``ext`` from :func:`_extend`, in a last round without
    differences).

    Returns the new points, a block (rows, B, M) or, when ``final``, the (B, M, width)
    output, and the new differences (dof, B, M or M-1) when ``want_w`` (else None).
    """
    rows, B, n = P.shape
    dof = L.dof
    lo, hi = rules.reach
    # ``ext``: the extended differences, given when ``V`` itself is no longer needed
    Vx, left = _extend(V, lo, hi + 1, n, closed) if ext is None else ext
    a, b, off, M, at_start, at_end = _layout(rules, n, closed)
    if final:  # every store below writes whole elements, bottom rows included
        out = np.empty((B, M, L.width))
    else:
        out = np.empty((rows, B, M))
    W = np.empty((dof, B, M if closed else M - 1)) if want_w else None
    bL = min(n, _FUSED_CHUNK)
    bB = max(1, _FUSED_CHUNK // (n + 1)) if n <= _FUSED_CHUNK else 1
    if final and not want_w:
        _final_round(L, ops, rules, P, Vx, left, variant, out, a, b, off, bB, bL)
    for b0 in range(0, 0 if final and not want_w else B, bB):
        b1 = min(B, b0 + bB)
        nb = b1 - b0
        for i0 in range(0, n, bL):
            i1 = min(n, i0 + bL)
            nc = i1 - i0
            e = i1 + 1 if (closed or i1 < n) else i1  # even columns (x^0_{i+1} for across)
            ne = e - i0
            if e <= n:
                Pc = P[:, b0:b1, i0:e]
            else:  # closed: the first point again after the last
                Pc = np.concatenate((P[:, b0:b1, i0:n], P[:, b0:b1, :1]), axis=2)
            tmp = np.empty(nb * max(ne, 1))
            dsc = np.empty((3, nb * max(ne, 1)))
            X = []
            E = []
            Q = []
            if variant == "difference":
                pair = [_tangents(ops, rules, variant, Vx, left, eps, b0, b1, i0, ncol)
                        for eps, ncol in ((0, ne), (1, nc))]
            else:
                pair = list(_tangent_pair(ops, rules, variant, Vx, left, b0, b1, i0, ne))
                if pair[1] is not None:
                    pair[1] = np.ascontiguousarray(pair[1][:, :, :nc])
            for eps, ncol in ((0, ne), (1, nc)):
                x = pair[eps]
                X.append(x)
                if x is None:  # the rule keeps p_i
                    E.append(None)
                    Q.append(Pc[:, :, :ncol])
                    continue
                Ex = np.empty((rows, nb * ncol))
                L.exp(_rows_of(x, (nb * ncol,)), list(Ex))
                Ex = Ex.reshape(rows, nb, ncol)
                Qx = np.empty((rows, nb, ncol))
                L.mul(list(Pc[:, :, :ncol]), list(Ex), list(Qx), tmp[: nb * ncol].reshape(nb, ncol))
                E.append(Ex)
                Q.append(Qx)
            for eps in (0, 1):
                k0, k1 = _kept(a, b, eps, i0, i1)
                if k1 > k0:
                    p0 = 2 * k0 + eps - a + off
                    p1 = 2 * k1 + eps - a + off
                    src = Q[eps][:, :, k0 - i0: k1 - i0]
                    if final:
                        _store_block(L, src, out[b0:b1, p0:p1:2], True)
                    else:
                        out[:, b0:b1, p0:p1:2] = src
            if not want_w:
                continue
            # in a base: log(exp(-x^0_i) exp(x^1_i)), nearest x^1_i - x^0_i
            x0 = X[0][:, :, :nc] if X[0] is not None else None
            if E[0] is None:
                w_in = X[1] if X[1] is not None else np.zeros((dof, nb, nc))
            else:
                E1 = E[1] if E[1] is not None else None
                g = np.empty((rows, nb * nc))
                gr = _rows_of(g, (nb, nc))
                e0 = _rows_of(E[0][:, :, :nc], (nb, nc))
                if E1 is None:  # identity: the inverse of exp(x^0_i)
                    e1 = _rows_of(_identity_rows(L, nb, nc), (nb, nc))
                else:
                    e1 = _rows_of(E1, (nb, nc))
                L.invmul(e0, e1, gr, tmp[: nb * nc].reshape(nb, nc),
                         [r[: nb * nc].reshape(nb, nc) for r in dsc])
                pred = -x0 if X[1] is None else X[1] - x0
                w_in = np.empty((dof, nb * nc))
                L.log_near(list(g), list(pred.reshape(dof, nb * nc)), list(w_in))
                w_in = w_in.reshape(dof, nb, nc)
            # across: log(q^1_i^-1 q^0_{i+1}), nearest x^0_{i+1} - x^1_i + v_i
            na = nc if closed else min(i1, n - 1) - i0
            if na > 0:
                g = np.empty((rows, nb * na))
                L.invmul(_rows_of(Q[1][:, :, :na], (nb, na)),
                         _rows_of(Q[0][:, :, 1:na + 1], (nb, na)),
                         _rows_of(g, (nb, na)), tmp[: nb * na].reshape(nb, na),
                         [r[: nb * na].reshape(nb, na) for r in dsc])
                pred = np.array(V[:, b0:b1, i0:i0 + na])
                if X[0] is not None:
                    pred += X[0][:, :, 1:na + 1]
                if X[1] is not None:
                    pred -= X[1][:, :, :na]
                w_ac = np.empty((dof, nb * na))
                L.log_near(list(g), list(pred.reshape(dof, nb * na)), list(w_ac))
                w_ac = w_ac.reshape(dof, nb, na)
            # W's index j (2 i: in a base, 2 i + 1: across) kept in [a, b - 1) (closed: all),
            # at j - a + off
            for par, wv, cnt in ((0, w_in, nc), (1, w_ac if na > 0 else None, na)):
                if wv is None:
                    continue
                k0, k1 = _kept(a, b if closed else b - 1, par, i0, i0 + cnt)
                if k1 > k0:
                    p0 = 2 * k0 + par - a + off
                    p1 = 2 * k1 + par - a + off
                    W[:, b0:b1, p0:p1:2] = wv[:, :, k0 - i0: k1 - i0]
    if closed:
        return out, W
    # Open curves: the old end points at both ends; differences next to them recomputed
    # unless the rule left the new point there in place.
    first, last = P[:, :, :1], P[:, :, -1:]
    if final:
        _store_block(L, first, out[:, :1], True)
        _store_block(L, last, out[:, -1:], True)
    else:
        out[:, :, :1], out[:, :, -1:] = first, last
    if not want_w:
        return out, None

    def x_at(p):
        """The tangent vector of the new point at output index ``p`` (zero for an added end)."""
        if p < off or p >= off + (b - a):
            return np.zeros((dof, B, 1))
        j = p - off + a
        x = _tangents(ops, rules, variant, Vx, left, j % 2, 0, B, j // 2, 1)
        return np.zeros((dof, B, 1)) if x is None else x

    stale = []
    if not (at_start and not np.any(x_at(0))):
        stale.append((0, x_at(1)))
    if not (at_end and not np.any(x_at(M - 1))):
        stale.append((M - 2, V[..., -1:] - x_at(M - 2)))
    if stale:
        idx = np.array([i for i, _ in stale])
        pred = _cat(*(p for _, p in stale))
        W[..., idx] = _boundary(ops, _points_at(L, out, idx, final),
                                _points_at(L, out, idx + 1, final), pred)
    return out, W


def _final_round(L, ops, rules, P, Vx, left, variant, out, a, b, off, bB, bL):
    """The new points of the last round, straight into the (B, M, width) output ``out``: the
    products ``p_i exp(x^eps_i)`` of a chunk go into the rows of a buffer (bottom rows set
    once), copied into the strided view of their places with one transpose."""
    rows, B, n = P.shape
    order = list(L.order)
    c = bB * bL
    tmp = np.empty(c)
    buf = np.empty((L.width, c))  # a chunk of the output in row order, then one transpose
    if L.width == 16:
        buf[12:15] = 0.0
        buf[15] = 1.0
    for b0 in range(0, B, bB):
        b1 = min(B, b0 + bB)
        nb = b1 - b0
        for i0 in range(0, n, bL):
            i1 = min(n, i0 + bL)
            kept = [_kept(a, b, eps, i0, i1) for eps in (0, 1)]
            u0 = min(k0 for k0, k1 in kept if k1 > k0) if any(k1 > k0 for k0, k1 in kept) else 0
            u1 = max(k1 for k0, k1 in kept)
            pair = (None if variant == "difference" or u1 <= u0 else
                    _tangent_pair(ops, rules, variant, Vx, left, b0, b1, u0, u1 - u0))
            for eps in (0, 1):
                k0, k1 = kept[eps]
                if k1 <= k0:
                    continue
                cnt = k1 - k0
                p0 = 2 * k0 + eps - a + off
                dst = out[b0:b1, p0: p0 + 2 * cnt: 2]
                pc = P[:, b0:b1, k0:k1]
                if pair is None:
                    x = _tangents(ops, rules, variant, Vx, left, eps, b0, b1, k0, cnt)
                else:
                    x = pair[eps]
                    if x is not None:
                        x = np.ascontiguousarray(x[:, :, k0 - u0: k1 - u0])
                if x is None:  # the rule keeps p_i
                    _store_block(L, pc, dst, True)
                    continue
                ex = np.empty((rows, nb * cnt))
                L.exp(_rows_of(x, (nb * cnt,)), list(ex))
                L.mul(list(pc), _rows_of(ex, (nb, cnt)),
                      [buf[j, : nb * cnt].reshape(nb, cnt) for j in order],
                      tmp[: nb * cnt].reshape(nb, cnt))
                dst[...] = buf[:, : nb * cnt].T.reshape(nb, cnt, L.width)


def _principal(L, Pb, closed):
    """The principal logarithms ``log(p_i^-1 p_{i+1})`` of one sequence ``Pb`` (rows, 1, n)
    as a (dof, 1, k) block (closed: the last one from ``p_{n-1}`` to ``p_0``)."""
    rows, _, n = Pb.shape
    A = Pb[:, 0]
    k = n if closed else n - 1
    V = np.empty((L.dof, 1, k))
    c = min(k, _FUSED_CHUNK)
    g, tmp, d = np.empty((rows, c)), np.empty(c), np.empty((3, c))
    for s in range(0, k, c):
        e = min(k, s + c)
        m = e - s
        nxt = A[:, s + 1: e + 1] if e < n else np.concatenate((A[:, s + 1:], A[:, :1]), axis=1)
        gm = [r[:m] for r in g]
        L.invmul(list(A[:, s:e]), list(nxt), gm, tmp[:m], [r[:m] for r in d])
        L.log(gm, list(V[:, 0, s:e]))
    return V


def _identity_rows(L, nb, m):
    e = np.zeros((L.rows, nb, m))
    e[[0, 4, 8]] = 1.0
    return e


def _points_at(L, out, idx, final):
    """The points at output indices ``idx`` as a block (rows, B, len(idx))."""
    if not final:
        return out[..., idx]
    return np.moveaxis(out[:, idx][..., list(L.order)], 2, 0)


def _run_lie(G, rules, P, V, rounds, closed, variant, need_w):
    """:func:`_run` for the matrix groups: the fused rounds."""
    L = _LIE[G.name]
    ops = _blocks(G, P)
    Pb = ops.pack(P)
    Vb = _principal(L, Pb, closed) if V is None else ops.pack_tangent(V)
    B = P.shape[0]
    for r in range(rounds):
        final = r == rounds - 1
        if final and not need_w:  # the last round reads only the extended differences
            lo, hi = rules.reach
            ext = _extend(Vb, lo, hi + 1, Pb.shape[-1], closed)
            Vb = None
            Pb, _ = _lie_round(L, ops, rules, Pb, None, closed, variant, False, True, ext)
            break
        Pb, Vb = _lie_round(L, ops, rules, Pb, Vb, closed, variant, need_w or not final, final)
    Q = Pb.reshape((B, -1) + G.point_shape)
    return Q, (ops.unpack_tangent(Vb) if need_w else None)


# ----------------------------------------------------------------------------- linear rule
# In R^n the rule is applied in point form (3.1), ``Sp_{2i+eps} = sum_k a_{eps-2k} p_{i+k}``,
# on the (B, n, D) points themselves: chunks of the kept new points are written straight into
# the output through strided views, from views of the points (ghost points built only for the
# chunks at the ends). Closed data may be lifted (``p_{i+n} = p_i + lift``, such as key times
# whose cycle closes one period later); open data is extended by point reflection, which is
# the mirrored difference sequence of the difference form.
_LINEAR_CHUNK = 16384  # numbers per chunk of the linear rule (B * points * D)


@functools.lru_cache(maxsize=64)
def _point_rows(scheme):
    """``[(ks, coeffs)]`` for eps = 0, 1: ``Sp_{2i+eps} = sum c p_{i+k}``."""
    out = []
    for eps in (0, 1):
        ks = [k for k in scheme._coarse_range(eps) if scheme.coefficient(eps - 2 * k) != 0]
        out.append((tuple(ks), tuple(float(scheme.coefficient(eps - 2 * k)) for k in ks)))
    return tuple(out)


def _window(P, lo, hi, closed, lift):
    """Points ``lo .. hi - 1`` of the extended sequence (axis 1 of ``P`` (B, n, D))."""
    n = P.shape[1]
    if 0 <= lo and hi <= n:
        return P[:, lo:hi]
    idx = np.arange(lo, hi)
    if closed:
        W = P[:, idx % n]
        if lift is not None:
            W = W + (idx // n)[None, :, None] * lift[:, None, :]
        return W
    k = n - 1
    W = P[:, np.clip(idx, 0, k)]
    for j in np.flatnonzero((idx < 0) | (idx > k)):  # the ghost points: a few at either end
        W[:, j] = _reflect(P, int(idx[j]), k)
    return W


def _reflect(P, x, k):
    """The ghost point ``x`` (outside ``0 .. k``) of the point-reflected sequence."""
    if 0 <= x <= k:
        return P[:, x]
    if x < 0:
        return 2 * P[:, 0] - _reflect(P, -x, k)
    return 2 * P[:, k] - _reflect(P, 2 * k - x, k)


def _linear_round(rules, P, closed, lift, final_shape=None):
    """One round of the linear rule on points ``P`` (B, n, D); returns (B, M, D)."""
    B, n, D = P.shape
    a, b, off, M, _, _ = _layout(rules, n, closed)
    out = np.empty((B, M, D))
    prow = _point_rows(rules.scheme)
    bL = max(1, min(n, _LINEAR_CHUNK // max(1, B * D)))
    tmp = np.empty((B, bL, D))
    for i0 in range(0, n, bL):
        i1 = min(n, i0 + bL)
        for eps in (0, 1):
            k0, k1 = _kept(a, b, eps, i0, i1)
            if k1 <= k0:
                continue
            cnt = k1 - k0
            p0 = 2 * k0 + eps - a + off
            dst = out[:, p0: p0 + 2 * cnt: 2]
            ks, cs = prow[eps]
            src = _window(P, k0 + ks[0], k1 + ks[-1], closed, lift)
            t = tmp[:, :cnt]
            for m, (k, c) in enumerate(zip(ks, cs, strict=True)):
                s = src[:, k - ks[0]: k - ks[0] + cnt]
                if c == 1.0:
                    if m == 0:
                        dst[...] = s
                    else:
                        dst += s
                    continue
                np.multiply(s, c, out=dst if m == 0 else t)
                if m:
                    dst += t
    if not closed:
        out[:, :1], out[:, -1:] = P[:, :1], P[:, -1:]
    return out


def _run_linear(rules, P, V, rounds, closed, need_w):
    """:func:`_run` for ``Rn``: the point form. ``V`` (B, k, ...) sets the lift of closed
    data (``p_{n-1} + v_{n-1} - p_0``); None: none."""
    B, n = P.shape[:2]
    shape = P.shape[2:]
    X = P.reshape(B, n, -1)
    lift = None
    if closed and V is not None:
        lift = (X[:, -1] + V.reshape(B, n, -1)[:, -1]) - X[:, 0]
    for _ in range(rounds):
        X = _linear_round(rules, X, closed, lift)
    Q = X.reshape((B, -1) + shape)
    if not need_w:
        return Q, None
    W = np.diff(X, axis=1)
    if closed:
        last = X[:, :1] - X[:, -1:]
        if lift is not None:
            last = last + lift[:, None]
        W = np.concatenate((W, last), axis=1)
    return Q, W.reshape((B, -1) + shape)


def _run(G, rules, P, V, rounds, closed, variant, need_w=True):
    """``rounds`` rounds on batches ``P`` (B, n, *shape), ``V`` (B, k, *tangent).

    Returns the refined points and their differences (None unless ``need_w``).
    """
    if rounds and G.name in _LIE:
        return _run_lie(G, rules, P, V, rounds, closed, variant, need_w)
    if rounds and G is Rn:
        return _run_linear(rules, P, V, rounds, closed, need_w)
    ops = _blocks(G, P)
    Pb, Vb = ops.pack(P), ops.pack_tangent(V)
    for _ in range(rounds):
        Pb, Vb = _round(ops, rules, Pb, Vb, closed, variant)
    return ops.unpack(Pb), ops.unpack_tangent(Vb)


def _run1(G, rules, P, V, rounds, closed, variant, need_w=True):
    """:func:`_run` for one sequence."""
    Q, W = _run(G, rules, P[None], None if V is None else V[None], rounds, closed, variant,
                need_w)
    return Q[0], (W[0] if W is not None else None)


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
    if differences is None and rounds and (G.name in _LIE or G is Rn):
        V = None  # principal logarithms on the engine's blocks; in Rn the points suffice
    else:
        V = _initial_differences(G, P, bool(closed), differences,
                                 what[:-1] if what.endswith("s") else what)
    return G, _rules(sch), P, V, rounds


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
        In ``Rn`` the points determine the result (closed data: the last difference sets how
        far the sequence moves per period, zero for the principal one).
    return_differences : bool
        Also return the difference vectors of the refined sequence.
    """
    G, rules, P, V, rounds = _prepare(points, scheme, rounds, group, closed, variant, differences)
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
