"""Block kernels of the matrix Lie groups of :mod:`.groups` (structure of arrays, float64;
conventions and accuracy there); the core's internal kernel interface: the one module
others import private names from, and only those of :data:`__all__`.

A batch of N elements is a block with one contiguous row per matrix entry: (9, N) for
rotations (row-major), (12, N) for rigid motions (R row-major, then t), (d, N) for tangents.
``_*_rows`` forms write into given rows; the others return new blocks. The interface:
layouts (``_rot_pack`` / ``_unpack`` / ``_views``, ``_rigid_pack`` / ``_unpack`` / ``_views``
/ ``_store``, ``_tangent_block``, the row orders ``_RIGID_ORDER`` and ``_ORDER``); chunking
(``_CHUNK``, :func:`chunked`); per group (SO(3) ``_rot``/``_so3``, SE(3) ``_se3``, SO(3) x
R3 ``_dp``) exp (``_*_rows``; ``_rodrigues``, ``_se3_exp``, ``_dp_exp``), log (``_log_rows``,
``_se3_log_rows``, ``_dp_log_rows``), the logarithm nearest a prediction (``_*_log_near``),
products (``_*_mul``) and inverses (``_rot_transpose``, ``_se3_inv``, ``_dp_inv``); and what
the row kernels of :mod:`._row_kernels` build on (``_dot3``, ``_coeff_d``, ``_jinv_rows``).
"""


from __future__ import annotations

__all__ = ["_CHUNK", "_ORDER", "_RIGID_ORDER", "chunked", "_rot_pack", "_rot_unpack",
           "_rot_views", "_rigid_pack", "_rigid_unpack", "_rigid_views", "_rigid_store",
           "_tangent_block", "_rot_rows", "_rodrigues", "_log_rows", "_so3_log_near",
           "_rot_mul", "_rot_transpose", "_se3_rows", "_se3_exp", "_se3_log_rows",
           "_se3_log_near", "_se3_mul", "_se3_inv", "_dp_rows", "_dp_exp", "_dp_log_rows",
           "_dp_log_near", "_dp_mul", "_dp_inv", "_dot3", "_coeff_d", "_jinv_rows"]

import numpy as np

_TWO_PI = 2.0 * np.pi


# ----------------------------------------------------------------------------- layouts
# Entries of a flattened 4x4 rigid motion in the block order: R row-major, then t.
_RIGID_ORDER = (0, 1, 2, 4, 5, 6, 8, 9, 10, 3, 7, 11)
# The transposes between (N, ...) elements and (rows, N) blocks go chunk by chunk: the rows of
# a chunk are copied while its elements are in cache.


def _rot_pack(R):
    """(N, 3, 3) -> (9, N)."""
    F = R.reshape(-1, 9)
    out = np.empty((9, F.shape[0]))
    for s in range(0, F.shape[0], _CHUNK):
        out[:, s: s + _CHUNK] = F[s: s + _CHUNK].T
    return out


def _rot_unpack(S):
    """(9, N) -> (N, 3, 3)."""
    return S.T.reshape(-1, 3, 3)


def _rigid_pack(T):
    """(N, 4, 4) -> (12, N): R row-major, then t."""
    F = T.reshape(-1, 16)
    out = np.empty((12, F.shape[0]))
    for s in range(0, F.shape[0], _CHUNK):
        Fs = F[s: s + _CHUNK]
        for k, j in enumerate(_RIGID_ORDER):
            out[k, s: s + _CHUNK] = Fs[:, j]
    return out


def _rigid_views(T):
    """(N, 4, 4) -> a list of 12 strided rows (no copy), in the block order."""
    F = T.reshape(-1, 16).T
    return [F[i] for i in _RIGID_ORDER]


def _rot_views(R):
    F = R.reshape(-1, 9).T
    return [F[i] for i in range(9)]


def _rigid_unpack(S):
    out = np.empty((S.shape[1], 4, 4))
    _rigid_store(S, out)
    return out


def _rigid_store(S, out):
    """(12, N) block -> the (N, 4, 4) C-contiguous ``out``, bottom rows included."""
    n = out.shape[0]
    fout = out.reshape(n, 16)
    c = max(1, min(n, _CHUNK))
    buf = np.empty((16, c))  # the chunk in memory order, then one transpose
    buf[12:15] = 0.0
    buf[15] = 1.0
    for s in range(0, n, c):
        m = min(c, n - s)
        buf[:12, :m].reshape(3, 4, m)[:, :3] = S[:9, s: s + m].reshape(3, 3, m)
        buf[3:12:4, :m] = S[9:, s: s + m]
        fout[s: s + m] = buf[:, :m].T


# ----------------------------------------------------------------------------- chunks
_CHUNK = 8192  # columns per kernel call: the temporaries of a chunk stay in cache


def chunked(kernel, rows, *blocks):
    """Apply a column-wise block ``kernel`` chunk by chunk; ``rows`` output rows."""
    n = blocks[0].shape[1]
    if n <= _CHUNK:
        return kernel(*blocks)
    out = np.empty((rows, n))
    for s in range(0, n, _CHUNK):
        out[:, s: s + _CHUNK] = kernel(*(b[:, s: s + _CHUNK] for b in blocks))
    return out


# ----------------------------------------------------------------------------- kernels
# The kernels compute row by row with a few reused temporaries; the ``_*_rows`` forms write
# their results into given rows (a block's, or strided views of the caller's output).
_TINY = 1e-300  # stands in for a zero angle where only a quotient's limit matters


def _dot3(a, b):
    """``a0 b0 + a1 b1 + a2 b2`` over rows, and the scratch row it used (free for reuse)."""
    out = a[0] * b[0]
    tmp = a[1] * b[1]
    out += tmp
    np.multiply(a[2], b[2], out=tmp)
    out += tmp
    return out, tmp


def _rot_rows(w, R):
    """Rodrigues' formula for the rotation vectors ``w`` (3 rows) into the 9 rows ``R``.

    Returns ``(a, b, bw, theta, t2, p, ch)``: ``A = sin(theta) / theta``,
    ``B = (1 - cos theta) / theta^2``, the rows ``B w``, ``theta``, ``theta^2``,
    ``sin(theta/2) / theta`` and ``cos(theta/2)``. The half-angle sine and cosine come from
    one tangent ``tau = tan(theta/4)`` (numpy's float64 tan is SIMD-vectorized, its sin and
    cos are several times slower):
    ``sin(theta/2) = 2 tau / (1 + tau^2)``, ``cos(theta/2) = (1 - tau^2) / (1 + tau^2)``, free
    of cancellation at every angle; ``1 - cos theta = 2 sin^2(theta/2)`` keeps ``B`` accurate
    in relative terms.
    """
    x, y, z = w[0], w[1], w[2]
    t2, tmp = _dot3(w, w)
    theta = np.sqrt(t2)
    ts = np.maximum(theta, _TINY)  # theta = 0 takes the limits of the quotients below
    tau = np.multiply(ts, 0.25)
    np.tan(tau, out=tau)
    s = np.multiply(tau, tau)
    den = s + 1.0
    ch = np.subtract(1.0, s, out=s)
    ch /= den  # cos(theta/2)
    sh = np.add(tau, tau, out=tau)
    sh /= den  # sin(theta/2)
    c = np.multiply(sh, sh, out=den)
    c += c
    np.subtract(1.0, c, out=c)  # cos theta = 1 - 2 sin^2(theta/2)
    p = np.divide(sh, ts, out=sh)  # sin(theta/2) / theta
    p2 = p + p
    a = np.multiply(p2, ch, out=ts)  # sin(theta) / theta
    b = np.multiply(p2, p, out=p2)  # (1 - cos theta) / theta^2
    bx, by, bz = b * x, b * y, b * z
    np.multiply(bx, x, out=tmp)
    np.add(tmp, c, out=R[0])
    np.multiply(by, y, out=tmp)
    np.add(tmp, c, out=R[4])
    np.multiply(bz, z, out=tmp)
    np.add(tmp, c, out=R[8])
    aw = np.multiply(a, z, out=c)
    np.multiply(bx, y, out=tmp)
    np.subtract(tmp, aw, out=R[1])
    np.add(tmp, aw, out=R[3])
    np.multiply(a, y, out=aw)
    np.multiply(bx, z, out=tmp)
    np.add(tmp, aw, out=R[2])
    np.subtract(tmp, aw, out=R[6])
    np.multiply(a, x, out=aw)
    np.multiply(by, z, out=tmp)
    np.subtract(tmp, aw, out=R[5])
    np.add(tmp, aw, out=R[7])
    return a, b, (bx, by, bz), theta, t2, p, ch


def _rodrigues(w):
    """(3, N) rotation vectors -> (9, N) rotations."""
    R = np.empty((9,) + w[0].shape)
    _rot_rows(w, R)
    return R


def _se3_rows(xi, out):
    """(6 rows) twists -> the 12 rows ``out`` of the rigid motions.

    ``J u = A u + B (w x u) + C (w . u) w`` with ``C = (1 - A) / theta^2``; the cancellation
    in ``1 - A`` costs nothing here, since ``C (w . u) w`` carries the absolute error of ``A``
    only; below 0.1 a series gives ``C`` itself accurately.
    """
    x, y, z = xi[0], xi[1], xi[2]
    u0, u1, u2 = xi[3], xi[4], xi[5]
    a, b, (bx, by, bz), theta, t2, p, ch = _rot_rows(xi[:3], out)
    with np.errstate(invalid="ignore", divide="ignore"):
        cf = np.subtract(1.0, a, out=p)
        cf /= t2  # (theta - sin theta) / theta^3
    small = np.flatnonzero(theta < 0.1)
    if small.size:
        s2 = t2[small]
        cf[small] = 1 / 6 - s2 / 120 * (1 - s2 / 42 * (1 - s2 / 72 * (1 - s2 / 110)))
    wu = x * u0
    tmp = np.multiply(y, u1, out=ch)
    wu += tmp
    np.multiply(z, u2, out=tmp)
    wu += tmp
    wu *= cf  # C (w . u)
    acc = cf
    for r, ui, wi, bj, uk, bk, uj in (
        (9, u0, x, by, u2, bz, u1), (10, u1, y, bz, u0, bx, u2), (11, u2, z, bx, u1, by, u0)
    ):
        np.multiply(a, ui, out=acc)
        np.multiply(bj, uk, out=tmp)
        acc += tmp
        np.multiply(bk, uj, out=tmp)
        acc -= tmp
        np.multiply(wu, wi, out=tmp)
        np.add(acc, tmp, out=out[r])
    return out


def _se3_exp(xi):
    """(6, N) twists -> (12, N) rigid motions."""
    return _se3_rows(xi, np.empty((12,) + xi[0].shape))


def _log_rows(R, w):
    """The rotation vectors of the rotations ``R`` (9 rows) into the 3 rows ``w``.

    Returns ``E = (theta/2) cot(theta/2)`` and ``theta``. Shepperd's method: the
    unnormalized quaternion ``4 q_k q`` of the largest of ``q_w^2 .. q_z^2`` (the largest of
    ``r00, r11, r22, tr``, the first on ties); the trace branch is computed for all columns
    and the other three are written over it on their columns.
    """
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    tr = r00 + r11
    tr += r22
    qw = tr + 1.0
    qx = r21 - r12
    qy = r02 - r20
    qz = r10 - r01
    m = np.maximum(r00, r11)
    np.maximum(m, r22, out=m)
    other = tr <= m
    if other.any():
        first = r00 == m
        sel0 = other & first
        rest = np.logical_xor(other, sel0, out=other)
        sel1 = r11 == m
        sel1 &= rest
        rest ^= sel1
        for k, sel in enumerate((sel0, sel1, rest)):
            i = np.flatnonzero(sel)
            if not i.size:
                continue
            t = tr[i]
            if k == 0:
                d = qx[i]
                v0 = 1 + 2 * r00[i] - t
                v1 = r10[i] + r01[i]
                v2 = r02[i] + r20[i]
            elif k == 1:
                d = qy[i]
                v0 = r10[i] + r01[i]
                v1 = 1 + 2 * r11[i] - t
                v2 = r21[i] + r12[i]
            else:
                d = qz[i]
                v0 = r02[i] + r20[i]
                v1 = r21[i] + r12[i]
                v2 = 1 + 2 * r22[i] - t
            sg = np.copysign(1.0, d)  # the sign that makes the w component positive
            qw[i] = np.abs(d)
            qx[i] = v0 * sg
            qy[i] = v1 * sg
            qz[i] = v2 * sg
    vn = qx * qx
    tmp = qy * qy
    vn += tmp
    np.multiply(qz, qz, out=tmp)
    vn += tmp
    np.sqrt(vn, out=vn)
    half = np.arctan2(vn, qw)  # theta / 2 in [0, pi/2]
    with np.errstate(invalid="ignore", divide="ignore"):
        f = np.divide(half, vn, out=tmp)  # (theta / 2) / |v|
    np.multiply(qw, 1e-3, out=m)
    small = np.flatnonzero(vn < m)
    if small.size:  # a series in x = |v| / w where |v| is small against w
        ws = qw[small]
        x2 = (vn[small] / ws) ** 2
        f[small] = (1 - x2 / 3 * (1 - 3 * x2 / 5 * (1 - 5 * x2 / 7))) / ws
    e = np.multiply(f, qw, out=qw)
    f += f
    np.multiply(qx, f, out=w[0])
    np.multiply(qy, f, out=w[1])
    np.multiply(qz, f, out=w[2])
    half += half
    return e, half


def _so3_log(R):
    """(9, N) rotations -> rotation vectors (3, N), and E = (theta/2) cot(theta/2), theta."""
    w = np.empty((3,) + R[0].shape)
    e, theta = _log_rows(R, w)
    return w, e, theta


def _coeff_d(theta, e):
    """(1 - E) / theta^2 with E = (theta/2) cot(theta/2); series below 0.1."""
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.subtract(1.0, e)
        out /= theta * theta
    small = np.flatnonzero(theta < 0.1)
    if small.size:
        t2 = theta[small] ** 2
        out[small] = 1 / 12 + t2 / 720 * (1 + t2 / 42 * (1 + t2 / 40 * (1 + t2 / 39.6)))
    return out


def _jinv_rows(w, t, e, d, out):
    """``J(w)^-1 t = E t - (w x t) / 2 + D (w . t) w`` into the 3 rows ``out``."""
    t0, t1, t2 = t[0], t[1], t[2]
    w0, w1, w2 = w[0], w[1], w[2]
    wt, tmp = _dot3(w, t)
    wt *= d
    acc = np.empty_like(tmp)
    cr = np.empty_like(tmp)
    for i, (ti, wi, wj, tk, wk, tj) in enumerate(
        ((t0, w0, w1, t2, w2, t1), (t1, w1, w2, t0, w0, t2), (t2, w2, w0, t1, w1, t0))
    ):
        np.multiply(wj, tk, out=cr)
        np.multiply(wk, tj, out=tmp)
        cr -= tmp
        cr *= 0.5
        np.multiply(e, ti, out=acc)
        acc -= cr
        np.multiply(wt, wi, out=tmp)
        np.add(acc, tmp, out=out[i])
    return out


def _jinv(w, t, e, d):
    """J(w)^-1 t = E t - (w x t) / 2 + D (w . t) w; ``t`` any sequence of 3 rows."""
    return _jinv_rows(w, t, e, d, np.empty((3,) + np.shape(w[0])))


def _se3_log_rows(S, out):
    """Twists of the rigid motions ``S`` (12 rows) into the 6 rows ``out``."""
    w = out[:3]
    e, theta = _log_rows(S[:9], w)
    _jinv_rows(w, S[9:], e, _coeff_d(theta, e), out[3:])
    return out


def _near(w, theta, pred):
    """Indices and rotation vectors of the other branches: ``axis (theta + 2 pi k)``.

    Returns ``(idx, w_new)`` for the columns where the branch nearest ``pred`` is not the
    principal one. Where the rotation is the identity to rounding and ``pred`` is a spin,
    the result is a whole number of turns about the predicted axis.
    """
    pos = theta > 1e-9
    safe = np.where(pos, theta, 1.0)
    along = (w[0] * pred[0] + w[1] * pred[1] + w[2] * pred[2]) / safe
    k = np.where(pos, np.round((along - theta) / _TWO_PI), 0.0)
    plen = np.sqrt(pred[0] ** 2 + pred[1] ** 2 + pred[2] ** 2)
    turns = np.where(pos, 0.0, np.round(plen / _TWO_PI))
    idx = np.flatnonzero((k != 0) | (turns != 0))
    if idx.size == 0:
        return idx, None
    wi, ti, ki = w[:, idx], theta[idx], k[idx]
    pi_, pl, tu = pred[:, idx], plen[idx], turns[idx]
    grow = np.where(ti > 1e-9, (ti + _TWO_PI * ki) / np.where(ti > 1e-9, ti, 1.0), 1.0)
    spin = np.where(tu != 0, _TWO_PI * tu / np.where(pl > 0, pl, 1.0), 0.0)
    return idx, wi * grow + pi_ * spin


def _coeff_e_any(theta):
    """(theta/2) cot(theta/2) for any angle (used off the principal branch)."""
    h = 0.5 * theta
    t2 = theta * theta
    series = 1 - t2 / 12 * (1 + t2 / 60 * (1 + t2 / 42 * (1 + t2 / 40)))
    s = np.sin(h)
    safe = np.where(np.abs(s) > 0, s, 1.0)
    return np.where(theta < 0.1, series, h * np.cos(h) / safe)


def _se3_log_near(S, pred):
    w, e, theta = _so3_log(S[:9])
    t = np.asarray(S[9:])
    out = np.empty((6,) + w.shape[1:])
    out[:3] = w
    out[3:] = _jinv(w, t, e, _coeff_d(theta, e))
    idx, wn = _near(w, theta, pred[:3])
    if idx.size:
        th = np.sqrt((wn * wn).sum(axis=0))
        en = _coeff_e_any(th)
        u = _jinv(wn, t[:, idx], en, _coeff_d(th, en))
        # At 2 pi k (k != 0) J is singular: keep t along the axis, take the rest from pred.
        sing = (th > np.pi) & (np.abs(np.sin(0.5 * th)) < 1e-9)
        if np.any(sing):
            ax = wn[:, sing] / th[sing]
            ts, pv = t[:, idx[sing]], pred[3:, idx[sing]]
            u[:, sing] = (ax * ts).sum(0) * ax + pv - (ax * pv).sum(0) * ax
        out[:3, idx] = wn
        out[3:, idx] = u
    return out


def _rot_mul(A, B):
    """(9, N) x (9, N) -> (9, N) rotation products."""
    out = np.empty(np.broadcast_shapes(A.shape, B.shape))
    for i in range(3):
        a0, a1, a2 = A[3 * i], A[3 * i + 1], A[3 * i + 2]
        for j in range(3):
            out[3 * i + j] = a0 * B[j] + a1 * B[3 + j] + a2 * B[6 + j]
    return out


def _rot_vec(A, v):
    return np.stack([A[3 * i] * v[0] + A[3 * i + 1] * v[1] + A[3 * i + 2] * v[2]
                     for i in range(3)])


def _rot_transpose(A):
    return A[[0, 3, 6, 1, 4, 7, 2, 5, 8]]


def _se3_mul(A, B):
    out = np.empty(np.broadcast_shapes(A.shape, B.shape))
    out[:9] = _rot_mul(A[:9], B[:9])
    out[9:] = _rot_vec(A[:9], B[9:]) + A[9:]
    return out


def _se3_inv(A):
    out = np.empty(A.shape)
    out[:9] = _rot_transpose(A[:9])
    out[9:] = -_rot_vec(out[:9], A[9:])
    return out


def _dp_exp(x):
    out = np.empty((12,) + x.shape[1:])
    out[:9] = _rodrigues(x[:3])
    out[9:] = x[3:]
    return out


def _so3_log_near(R, pred):
    w, _, theta = _so3_log(R)
    idx, wn = _near(w, theta, pred)
    if idx.size:
        w[:, idx] = wn
    return w


def _dp_log_near(S, pred):
    return np.concatenate((_so3_log_near(S[:9], pred[:3]), np.asarray(S[9:])))


def _dp_mul(A, B):
    out = np.empty(np.broadcast_shapes(A.shape, B.shape))
    out[:9] = _rot_mul(A[:9], B[:9])
    out[9:] = A[9:] + B[9:]
    return out


def _dp_inv(A):
    out = np.empty(A.shape)
    out[:9] = _rot_transpose(A[:9])
    out[9:] = -A[9:]
    return out


def _dp_rows(x, out):
    """SO3xR3 exp into 12 rows: the rotation, and the translation as it is."""
    _rot_rows(x[:3], out)
    for i in range(3):
        out[9 + i][...] = x[3 + i]
    return out


def _dp_log_rows(S, out):
    """SO3xR3 log into 6 rows: the rotation vector, and the translation as it is."""
    _log_rows(S[:9], out[:3])
    for i in range(3):
        out[3 + i][...] = S[9 + i]
    return out


# Entries of a flattened element in the block order.
_ORDER = {(4, 4): _RIGID_ORDER, (3, 3): tuple(range(9))}


def _tangent_block(x):
    """(N, d) tangents <-> (d, N) blocks: one transpose either way (no reordering)."""
    return x.T
