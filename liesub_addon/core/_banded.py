"""Block-banded normal equations of the fit, and their solve (numpy only).

A refined pose at a dense frame depends on a few consecutive controls only: the free
controls ``i`` and ``j`` share a dense frame only when ``|i - j| < s`` (``s``, the span of
the scheme's basis over the control indices). ``J^T J`` is then block-banded: its
``dof x dof`` blocks ``(i, j)`` vanish for ``|i - j| >= s``. It is kept as
``B (..., nf, s, dof, dof)``, ``B[i, o] = A(i, i + o)`` (zero past the last control), and
solved as a block-tridiagonal system of super-blocks of ``s`` controls each (block
Cholesky by Schur complements, one small batched solve per super-block): ``O(nf s^2 dof^3)``
work, linear in the number of controls, where the dense system takes ``O((nf dof)^3)``.
Every function takes leading batch axes (many items solved in one pass).
"""

from __future__ import annotations

import numpy as np

#: Dense frames per chunk of the normal equations' accumulation (bounds the memory of the
#: per-frame block products, ``chunk * colours^2 * dof^2`` numbers).
_CHUNK = 2048


def banded_normal_equations(Jl, cols, r, nf, s):
    """``B (nf, s, dof, dof)`` and ``g (nf * dof,)`` of ``J^T J`` and ``J^T r``.

    ``Jl (n, nc, dof, k)``: the Jacobian of frame ``j``'s ``k`` residuals along axis ``d``
    of the free control ``cols[j, c]`` (``cols (n, nc)``; -1: none for that colour);
    ``r (n, k)`` the residuals. The controls behind one frame lie fewer than ``s`` apart.
    """
    n, nc, dof, k = Jl.shape
    live = cols >= 0
    J = Jl * live[:, :, None, None]
    g = np.zeros(nf * dof + 1)
    at = np.where(live[:, :, None], cols[:, :, None] * dof + np.arange(dof), nf * dof)
    g += np.bincount(at.ravel(), np.matmul(J, r[:, None, :, None]).ravel(),
                     minlength=nf * dof + 1)
    B = np.zeros(nf * s * dof * dof + 1)
    cell = np.arange(dof * dof)
    for a in range(0, n, _CHUNK):
        b = min(n, a + _CHUNK)
        Jc, cc = J[a:b], cols[a:b]
        o = cc[:, None, :] - cc[:, :, None]  # (frames, c1, c2): offset of c2's control
        ok = (cc[:, :, None] >= 0) & (cc[:, None, :] >= 0) & (o >= 0)
        F = Jc.reshape(b - a, nc * dof, k)
        M = np.matmul(F, np.swapaxes(F, -1, -2)).reshape(b - a, nc, dof, nc, dof)
        M = np.swapaxes(M, 2, 3)  # (frames, c1, c2, dof, dof)
        row = np.where(ok, cc[:, :, None] * s + o, nf * s)  # out of range: dropped
        idx = (row[..., None] * (dof * dof) + cell).ravel()
        keep = idx < nf * s * dof * dof
        B[: nf * s * dof * dof] += np.bincount(idx[keep], M.reshape(-1)[keep],
                                              minlength=nf * s * dof * dof)
    return B[:-1].reshape(nf, s, dof, dof), g[:-1]


def banded_diagonal(B):
    """The diagonal of the banded matrix ``B (..., nf, s, dof, dof)``: ``(..., nf * dof)``."""
    d = np.diagonal(B[..., 0, :, :], axis1=-2, axis2=-1)
    return d.reshape(d.shape[:-2] + (-1,))


def banded_matvec(B, x):
    """``A x`` for the symmetric banded ``B (..., nf, s, dof, dof)`` and ``x (..., nf*dof)``."""
    *lead, nf, s, dof, _ = B.shape
    X = x.reshape(tuple(lead) + (nf, dof))
    out = np.einsum("...ide,...ie->...id", B[..., 0, :, :], X)
    for o in range(1, s):
        up = B[..., : nf - o, o, :, :]  # A(i, i + o)
        out[..., : nf - o, :] += np.einsum("...ide,...ie->...id", up, X[..., o:, :])
        out[..., o:, :] += np.einsum("...ied,...ie->...id", up, X[..., : nf - o, :])
    return out.reshape(x.shape)


def _super_blocks(B, add):
    """The block-tridiagonal form of ``B + diag(add)``: diagonal super-blocks
    ``Dk (..., nb, s*dof, s*dof)`` and upper ones ``Uk (..., nb - 1, s*dof, s*dof)``
    (``Uk[k]`` couples super-block ``k`` to ``k + 1``); the controls padded to ``nb * s``
    with identity rows."""
    *lead, nf, s, dof, _ = B.shape
    lead = tuple(lead)
    nb = -(-nf // s)
    pad = nb * s
    full = np.zeros(lead + (pad, s, dof, dof))  # A(i, i + o), o in 0 .. s - 1
    full[..., :nf, :, :, :] = B
    Dk = np.zeros(lead + (nb, s, s, dof, dof))
    Uk = np.zeros(lead + (nb, s, s, dof, dof))
    a = np.arange(s)
    for o in range(s):  # A(i, i + o), i = k s + a: column a + o of the pair (k, k + 1)
        blk = full[..., :, o, :, :].reshape(lead + (nb, s, dof, dof))
        inside = a + o < s
        ai = a[inside]
        Dk[..., :, ai, ai + o, :, :] = blk[..., :, ai, :, :]
        if o:
            Dk[..., :, ai + o, ai, :, :] = np.swapaxes(blk[..., :, ai, :, :], -1, -2)
        ao = a[~inside]
        Uk[..., :, ao, ao + o - s, :, :] = blk[..., :, ao, :, :]
    Dk = np.swapaxes(Dk, -3, -2).reshape(lead + (nb, s * dof, s * dof))
    Uk = np.swapaxes(Uk, -3, -2).reshape(lead + (nb, s * dof, s * dof))[..., :-1, :, :]
    dd = np.ones(lead + (pad * dof,))  # padded controls: identity rows
    dd[..., : nf * dof] = add
    idx = np.arange(s * dof)
    Dk[..., idx, idx] += dd.reshape(lead + (nb, s * dof))
    return Dk, Uk, nb, pad


def solve_banded(B, add, g):
    """``x`` with ``(A + diag(add)) x = g`` for the symmetric positive definite banded
    ``A`` of ``B (..., nf, s, dof, dof)``; ``add``, ``g`` ``(..., nf * dof)``. Block
    elimination over super-blocks of ``s`` controls (the Schur complements of a positive
    definite matrix stay positive definite: no pivoting). Raises
    ``numpy.linalg.LinAlgError`` when a super-block is singular."""
    *lead, nf, s, dof, _ = B.shape
    lead = tuple(lead)
    Dk, Uk, nb, pad = _super_blocks(B, add)
    bs = s * dof
    y = np.zeros(lead + (pad * dof,))
    y[..., : nf * dof] = g
    y = y.reshape(lead + (nb, bs))
    # forward: S_k = D_k - U_{k-1}^T S_{k-1}^{-1} U_{k-1}; keep W_k = S_k^{-1} [U_k, y_k]
    W = np.empty(lead + (nb, bs, bs))
    z = np.empty(lead + (nb, bs))
    S, rhs = Dk[..., 0, :, :], y[..., 0, :]
    for k in range(nb):
        if k:
            Ut = np.swapaxes(Uk[..., k - 1, :, :], -1, -2)
            S = Dk[..., k, :, :] - Ut @ W[..., k - 1, :, :]
            rhs = y[..., k, :] - (Ut @ z[..., k - 1, :, None])[..., 0]
        if k < nb - 1:
            sol = np.linalg.solve(S, np.concatenate((Uk[..., k, :, :], rhs[..., None]),
                                                    axis=-1))
            W[..., k, :, :], z[..., k, :] = sol[..., :bs], sol[..., bs]
        else:
            z[..., k, :] = np.linalg.solve(S, rhs[..., None])[..., 0]
    # back: x_k = z_k - W_k x_{k+1}
    x = np.empty(lead + (nb, bs))
    x[..., nb - 1, :] = z[..., nb - 1, :]
    for k in range(nb - 2, -1, -1):
        x[..., k, :] = z[..., k, :] - (W[..., k, :, :] @ x[..., k + 1, :, None])[..., 0]
    return x.reshape(lead + (pad * dof,))[..., : nf * dof]


#: Per (scheme, rounds, ends): how far an impulse reaches; per (m, ...): the refined
#: parameters and the impulses' refinement (they do not depend on the dense frames).
_REACH: dict = {}
_IMPULSES: dict = {}
_IMPULSES_MAX = 32


def impulse_band(subdivide, m, scheme, rounds, ends, idx, s, key=None):
    """The linear refinement of ``m`` open controls at the dense frames, banded:
    ``(lo (n,), weights (n, W), dep (n, W))``, frame ``j``'s weight on control
    ``lo[j] + k`` (zero outside ``0 .. m-1``) and whether it depends on it (a nonzero
    basis at either refined point around it), from refined points ``idx`` and
    ``idx + 1`` mixed by ``s``. Unit impulses ``q`` controls apart share one refinement
    (their responses do not overlap), so ``q`` refinements of ``m`` points give every
    basis function: linear in ``m``, where the dense basis takes ``m`` refinements.
    ``None`` when ``m`` is too small to gain (the caller takes the dense basis). ``key``:
    a cheap stand-in for ``scheme`` in the caches (default ``repr(scheme)``)."""
    key = (repr(scheme) if key is None else key, rounds, ends)
    w = _REACH.get(key)
    if w is None:
        probe = 24
        u_probe = subdivide(np.arange(probe, dtype=np.float64)[:, None], scheme, rounds,
                            "Rn", False, ends=ends)[:, 0]
        basis = subdivide(np.eye(probe), scheme, rounds, "Rn", False, ends=ends)
        p, i = np.nonzero(np.abs(basis) > 0)
        w = int(np.ceil(np.abs(u_probe[p] - i).max())) + 1  # an impulse reaches w controls
        _REACH[key] = w = w if probe >= 4 * w + 4 else -1
    q = 2 * w + 2
    if w < 0 or m < max(3 * q, 32):
        return None
    hit = _IMPULSES.get((m,) + key)
    if hit is None:
        u = subdivide(np.arange(m, dtype=np.float64)[:, None], scheme, rounds, "Rn", False,
                      ends=ends)[:, 0]
        E = (np.arange(m)[:, None] % q == np.arange(q)[None]).astype(np.float64)
        R = subdivide(E, scheme, rounds, "Rn", False, ends=ends)  # (M, q)
        if len(_IMPULSES) >= _IMPULSES_MAX:
            _IMPULSES.pop(next(iter(_IMPULSES)))
        _IMPULSES[(m,) + key] = hit = (u, R)
    u, R = hit
    c = np.arange(q)
    W = 2 * w + 4
    n = len(idx)
    lo = np.floor(u[idx]).astype(np.intp) - w - 1
    weights = np.zeros(n * W + 1)
    dep = np.zeros(n * W + 1, dtype=bool)
    for rows, mix in ((idx, 1.0 - s), (idx + 1, s)):
        ctrl = c[None] + q * np.round((u[rows][:, None] - c[None]) / q).astype(np.intp)
        val = R[rows]  # (n, q): column c is the impulse of control ctrl
        k = ctrl - lo[:, None]
        nz = np.abs(val) > 1e-14
        ok = (k >= 0) & (k < W) & (ctrl >= 0) & (ctrl < m)
        if np.any(nz & ~ok):
            return None  # not local as measured: the dense basis decides
        at = np.where(ok, np.arange(n)[:, None] * W + k, n * W)
        weights += np.bincount(at.ravel(), (val * mix[:, None]).ravel(), minlength=n * W + 1)
        dep[at[nz]] = True
    return lo, weights[:-1].reshape(n, W), dep[:-1].reshape(n, W)
