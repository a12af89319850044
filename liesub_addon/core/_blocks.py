"""Blocks and the layout of a round, shared by the rounds of every group.

A block is a (D, B, N) array: one row per component, B sequences of N points (or difference
vectors). :func:`extend_tangents` extends the differences of a round past the ends (periodic, or
mirrored for open curves), :func:`alt_combine` forms the tangent vectors of T~ (section 6),
:func:`round_layout` and :func:`kept_mask` say which new points of a round are kept and where
they go.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ._kernels import chunked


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

    def log_near(self, g, pred):
        if self.abelian:  # the first-order prediction is exact in an abelian group
            return pred
        return _folded(self.G._log_near, self.G.dof, g, pred)


def block_ops(G, sample):
    """The block operations of group ``G`` for batches shaped like ``sample`` (B, N, ...)."""
    if G.abelian:
        return _Blocks(G, sample.shape[2:], G.block_exp, G.block_mul, G.block_inv)
    rows = G.point_rows
    return _Blocks(G, G.point_shape, lambda x: _folded(G._exp, rows, x),
                   lambda a, b: _folded(G._mul, rows, a, b),
                   lambda g: _folded(G._inv, rows, g))


def _folded(kernel, rows, *blocks):
    """A column kernel on (D, B, N) blocks: batch and sequence folded into the columns."""
    shape = blocks[0].shape[1:]
    flat = [b.reshape(b.shape[0], -1) for b in blocks]
    return chunked(kernel, rows, *flat).reshape((rows,) + shape)


# ----------------------------------------------------------------------------- rounds
def extend_tangents(V, lo, hi, n, closed, ends="reflect"):
    """Differences for indices ``lo .. n - 1 + hi`` (last axis): periodic, mirrored, or
    (``ends="extrapolate"``, open) continued by the quadratic through the three nearest
    (:func:`continued_points`)."""
    left = max(0, -lo)
    right = max(0, hi) + (0 if closed else 1)  # entries after the last difference
    k = n if closed else n - 1
    if not closed and ends == "extrapolate":  # differences: quadratic; points: cubic
        return continued_points(V, left, right, 2), left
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


def continued_points(X, left, right, degree):
    """``X`` (last axis) with ``left`` entries before and ``right`` after, each continuing the
    polynomial of ``degree`` through the ``degree + 1`` nearest entries (at most as many as
    there are): ``x_{-1} = sum_j (-1)^j C(d+1, j+1) x_j``."""
    k = X.shape[-1]
    d = min(degree, k - 1)
    coeffs = [(-1) ** j * math.comb(d + 1, j + 1) for j in range(d + 1)]
    parts = []
    for count, step in ((left, 1), (right, -1)):
        near = [X[..., j if step > 0 else k - 1 - j] for j in range(d + 1)]
        ghosts = []
        for _ in range(count):
            g = sum(c * near[j] for j, c in enumerate(coeffs))
            ghosts.append(g)
            near.insert(0, g)
        if ghosts:  # outward order: reversed before the first entry
            parts.append(np.stack(ghosts[::-1] if step > 0 else ghosts, axis=-1))
        else:
            parts.append(None)
    return np.concatenate([p for p in (parts[0], X, parts[1]) if p is not None], axis=-1)


def alt_combine(ops, Vx, left, n, js, coeffs):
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

def concat(*parts):
    return np.concatenate(parts, axis=-1)


def round_layout(rules, n, closed):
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


def kept_mask(a, b, eps, i0, i1):
    """The ``i`` in ``[i0, i1)`` whose new point ``2 i + eps`` lies in ``[a, b)``."""
    lo = max(i0, -((eps - a) // 2))  # ceil((a - eps) / 2)
    hi = min(i1, -((eps - b) // 2))
    return lo, max(lo, hi)
