"""The rounds of the abelian groups, where every round is exactly the linear rule.

``Rn`` runs the point form (3.1) on the points themselves; ``scale`` runs the difference form
on blocks of log-ratios (:func:`block_round`).
"""

from __future__ import annotations

import functools

import numpy as np

from ._blocks import alt_combine, concat, continued_points, extend_tangents, kept_mask, round_layout


# ----------------------------------------------------------------------------- block rounds
def _combine(Vx, left, n, offs, coeffs):
    """(3.6)-(3.7): ``sum_k c_k v_{i+k}`` for ``i = 0 .. n-1`` (last axis)."""
    out = np.zeros(Vx.shape[:-1] + (n,))
    for k, c in zip(offs, coeffs, strict=True):
        out += c * Vx[..., left + k: left + k + n]
    return out


def _interleave(A, B):
    """Along the last axis: a_0, b_0, a_1, b_1, ... (B may have one entry fewer)."""
    out = np.empty(A.shape[:-1] + (A.shape[-1] + B.shape[-1],))
    out[..., 0::2], out[..., 1::2] = A, B
    return out


def _split(A, n):
    """The first ``n`` entries along the last axis and the rest."""
    return A[..., :n], A[..., n:]


def block_round(ops, rules, P, V, closed, variant):
    """One round in ``scale`` on blocks: points ``P`` (D, B, n), differences ``V``
    (D, B, n or n-1).

    Every base point ``p_i`` gets an even and an odd new point ``p_i exp(x^eps_i)``; the new
    differences ``log(exp(-x^0_i) exp(x^1_i))`` inside a base and ``log(q^1_i^-1 q^0_{i+1})``
    across are their first-order predictions, exact in an abelian group. Open curves then keep
    the run of new points with parameters in ``[0, n-1]`` and put the old end points at the
    ends.
    """
    n = P.shape[-1]
    lo, hi = rules.reach
    Vx, left = extend_tangents(V, lo, hi, n, closed, rules.ends)
    if variant == "difference":
        X0 = _combine(Vx, left, n, *rules.rows[0])
        X1 = _combine(Vx, left, n, *rules.rows[1])
    else:
        X0 = alt_combine(ops, Vx, left, n, *rules.alt[0])
        X1 = alt_combine(ops, Vx, left, n, *rules.alt[1])
    # Even and odd points go through each kernel in one call: fewer, larger array operations.
    E0, E1 = _split(ops.exp(concat(X0, X1)), n)
    Q0, Q1 = _split(ops.mul(concat(P, P), concat(E0, E1)), n)
    k = n if closed else n - 1  # differences across bases: o_i -> e_{i+1}
    X0n = concat(X0[..., 1:], X0[..., :1]) if closed else X0[..., 1:]
    W_in, W_across = X1 - X0, X0n - X1[..., :k] + V[..., :k]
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
        Q, X = concat(first, Q), concat(np.zeros_like(X[..., :1]), X)
        W = concat(np.zeros_like(W[..., :1]), W)
    if not at_end:
        Q, X = concat(Q, last), concat(X, np.zeros_like(X[..., :1]))
        W = concat(W, np.zeros_like(W[..., :1]))
    stale = []  # differences to recompute
    if not (at_start and not np.any(X[..., 0])):
        stale.append(0)
    if not (at_end and not np.any(X[..., -1])):
        stale.append(W.shape[-1] - 1)
    Q[..., :1], Q[..., -1:] = first, last
    if stale:
        idx = np.array(stale)
        W[..., idx] = np.log(Q[..., idx + 1] / Q[..., idx])
    return Q, W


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


def _window(P, lo, hi, closed, lift, ends="reflect"):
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
    if ends == "extrapolate":  # the cubic through the four end points
        left = max(0, -lo)
        X = continued_points(np.moveaxis(P, 1, -1), left, max(0, hi - n), 3)
        return np.moveaxis(X, -1, 1)[:, idx + left]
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


def _linear_round(rules, P, closed, lift):
    """One round of the linear rule on points ``P`` (B, n, D); returns (B, M, D)."""
    B, n, D = P.shape
    a, b, off, M, _, _ = round_layout(rules, n, closed)
    out = np.empty((B, M, D))
    prow = _point_rows(rules.scheme)
    bL = max(1, min(n, _LINEAR_CHUNK // max(1, B * D)))
    tmp = np.empty((B, bL, D))
    for i0 in range(0, n, bL):
        i1 = min(n, i0 + bL)
        for eps in (0, 1):
            k0, k1 = kept_mask(a, b, eps, i0, i1)
            if k1 <= k0:
                continue
            cnt = k1 - k0
            p0 = 2 * k0 + eps - a + off
            dst = out[:, p0: p0 + 2 * cnt: 2]
            ks, cs = prow[eps]
            src = _window(P, k0 + ks[0], k1 + ks[-1], closed, lift, rules.ends)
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


def run_linear(rules, P, V, rounds, closed, need_w):
    """:func:`run_rounds` for ``Rn``: the point form. ``V`` (B, k, ...) sets the lift of closed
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
