"""The fused rounds of the matrix groups (SE3, SO3xR3, SO3).

Each round runs chunk by chunk: the new points' tangent vectors, their exponentials, the
products with the base points and the new differences of a chunk are computed while its
columns are in cache, with scratch rows allocated once per round, and the new points go
straight into their places in the next round's block (even and odd points through strided
views) or, in the last round, into the (B, M, 4, 4) output. The last round computes no
differences unless they are returned.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ._blocks import alt_combine, block_ops, concat, extend_tangents, kept_mask, round_layout
from ._kernels import (
    _RIGID_ORDER,
    _dp_log_rows,
    _dp_rows,
    _log_rows,
    _rot_rows,
    _se3_log_rows,
    _se3_rows,
)
from ._row_kernels import (
    dp_invmul_into,
    dp_log_near_into,
    dp_mul_into,
    se3_invmul_into,
    se3_log_near_into,
    se3_mul_into,
    so3_invmul_into,
    so3_log_near_into,
    so3_mul_into,
)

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


LIE_KERNELS = {
    "SE3": _Lie(12, 6, _se3_rows, se3_mul_into, se3_invmul_into, se3_log_near_into,
                _se3_log_rows, _RIGID_ORDER, 16),
    "SO3xR3": _Lie(12, 6, _dp_rows, dp_mul_into, dp_invmul_into, dp_log_near_into,
                   _dp_log_rows, _RIGID_ORDER, 16),
    "SO3": _Lie(9, 3, _rot_rows, so3_mul_into, so3_invmul_into, so3_log_near_into,
                _log_rows, tuple(range(9)), 9),
}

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
    return alt_combine(ops, Vx[:, b0:b1, i0: i0 + ncols + left + hi + 1], left, ncols,
                        js, coeffs)


def _tangent_pair(ops, rules, Vx, left, b0, b1, i0, ncols):
    """:func:`_tangents` of T~ for both kinds of new points over the same columns.

    T~ shares its differences ``v_{ij}`` between them: with the chains
    ``C_j(i) = log(exp(v_i) ... exp(v_{i+j-1}))`` (each nearest the sum of its links),
    ``v_{ij} = C_j(i)`` and ``v_{i,-j} = -C_j(i-j)``, so each chain's logarithm is taken once.
    """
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
        L = LIE_KERNELS[ops.G.name]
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


def _store_block(L, Q, dest):
    """Points ``Q`` (rows, nb, m) into ``dest``, a view (nb, m, width) of the last round's
    output, bottom rows included."""
    nb, m = Q.shape[1:]
    buf = np.empty((L.width, nb, m))
    if L.width == 16:
        buf[12:15] = 0.0
        buf[15] = 1.0
    buf[list(L.order)] = Q
    dest[...] = buf.transpose(1, 2, 0)


def _lie_round(L, ops, rules, P, V, closed, variant, want_w, final, ext=None):
    """One round of T (or T~) on the blocks ``P`` (rows, B, n), ``V`` (dof, B, n or n-1)
    (or only their extension ``ext`` from :func:`extend_tangents`, in a last round without
    differences).

    Returns the new points, a block (rows, B, M) or, when ``final``, the (B, M, width)
    output, and the new differences (dof, B, M or M-1) when ``want_w`` (else None).
    """
    rows, B, n = P.shape
    dof = L.dof
    lo, hi = rules.reach
    # ``ext``: the extended differences, given when ``V`` itself is no longer needed
    Vx, left = extend_tangents(V, lo, hi + 1, n, closed, rules.ends) if ext is None else ext
    a, b, off, M, at_start, at_end = round_layout(rules, n, closed)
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
                pair = list(_tangent_pair(ops, rules, Vx, left, b0, b1, i0, ne))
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
                k0, k1 = kept_mask(a, b, eps, i0, i1)
                if k1 > k0:
                    p0 = 2 * k0 + eps - a + off
                    p1 = 2 * k1 + eps - a + off
                    src = Q[eps][:, :, k0 - i0: k1 - i0]
                    if final:
                        _store_block(L, src, out[b0:b1, p0:p1:2])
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
                k0, k1 = kept_mask(a, b if closed else b - 1, par, i0, i0 + cnt)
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
        _store_block(L, first, out[:, :1])
        _store_block(L, last, out[:, -1:])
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
        pred = concat(*(p for _, p in stale))
        # the difference from each point to the next, nearest its prediction
        qa, qb = _points_at(L, out, idx, final), _points_at(L, out, idx + 1, final)
        W[..., idx] = ops.log_near(ops.mul(ops.inv(qa), qb), pred)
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
            kept = [kept_mask(a, b, eps, i0, i1) for eps in (0, 1)]
            u0 = min(k0 for k0, k1 in kept if k1 > k0) if any(k1 > k0 for k0, k1 in kept) else 0
            u1 = max(k1 for k0, k1 in kept)
            pair = (None if variant == "difference" or u1 <= u0 else
                    _tangent_pair(ops, rules, Vx, left, b0, b1, u0, u1 - u0))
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
                    _store_block(L, pc, dst)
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


def run_lie(G, rules, P, V, rounds, closed, variant, need_w):
    """:func:`run_rounds` for the matrix groups: the fused rounds."""
    L = LIE_KERNELS[G.name]
    ops = block_ops(G, P)
    Pb = ops.pack(P)
    Vb = _principal(L, Pb, closed) if V is None else ops.pack_tangent(V)
    B = P.shape[0]
    for r in range(rounds):
        final = r == rounds - 1
        if final and not need_w:  # the last round reads only the extended differences
            lo, hi = rules.reach
            ext = extend_tangents(Vb, lo, hi + 1, Pb.shape[-1], closed, rules.ends)
            Vb = None
            Pb, _ = _lie_round(L, ops, rules, Pb, None, closed, variant, False, True, ext)
            break
        Pb, Vb = _lie_round(L, ops, rules, Pb, Vb, closed, variant, need_w or not final, final)
    Q = Pb.reshape((B, -1) + G.point_shape)
    return Q, (ops.unpack_tangent(Vb) if need_w else None)
