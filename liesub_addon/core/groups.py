"""Matrix Lie groups for log-exponential subdivision: batched, closed-form, float64.

Every group is a class of static methods acting on arrays with any leading batch shape:
``exp(x)``, ``log(g)``, ``compose(a, b)`` (the product ``a b``), ``inverse(g)`` and
``log_near(g, prediction)``, the logarithm on the branch nearest a predicted tangent vector
(rotations of pi or more: spins).

=========  ======================  ==========================================================
group      element / tangent       notes
=========  ======================  ==========================================================
``SO3``    (3, 3) / (3,)           rotations; rotation vectors ``omega``
``SE3``    (4, 4) / (6,)           rigid motions ``[[R, t], [0, 1]]``; twists ``(omega, v)``
``SO3xR3`` (4, 4) / (6,)           the direct product: ``(R1, t1)(R2, t2) = (R1 R2, t1 + t2)``
``Scale``  (...) / (...)           positive scales under multiplication, componentwise
``Rn``     (...) / (...)           a vector space under addition (the linear rule)
=========  ======================  ==========================================================

The twist convention of ``SE3`` puts the rotation first, as pytransform3d and Murray, Li and
Sastry do: ``exp((omega, v)) = [[exp(omega^), J(omega) v], [0, 1]]`` with the left Jacobian
``J``. ``log`` returns the rotation angle in ``[0, pi]``; ``exp`` takes any angle.

Accuracy: the rotation log goes through an (unnormalized) quaternion built on the branch of
its largest component (Shepperd's method) and takes the half angle with ``atan2``, so it is
accurate at every angle, exactly pi included; ``1 - cos`` is written with half angles and
``theta - sin theta`` and ``1 - (theta/2) cot(theta/2)`` switch to series at small angles.

Speed: the kernels work on "structure of arrays" blocks, one contiguous row per matrix
entry (a batch of rigid motions is a (12, N) array: R row-major, then t). The public
functions convert from and to the usual (..., 4, 4) layout; subdivision keeps the blocks
between rounds.
"""

from __future__ import annotations

import numpy as np

__all__ = ["SO3", "SE3", "SO3xR3", "Scale", "Rn", "get_group", "GROUPS"]

_TWO_PI = 2.0 * np.pi
_IDX3 = [(i, j) for i in range(3) for j in range(3)]


# ----------------------------------------------------------------------------- input checks
def _as_float_array(x, what):
    try:
        return np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{what} must be an array of numbers") from exc


def _check_finite(arr, what):
    ok = np.isfinite(arr)
    if not np.all(ok):
        idx = np.unravel_index(np.argmin(ok), arr.shape)
        raise ValueError(
            f"{what} contain NaN or infinite values (first at index "
            f"{tuple(int(i) for i in idx)})"
        )


def _check_trailing(arr, shape, what):
    if arr.ndim < len(shape) or arr.shape[arr.ndim - len(shape):] != tuple(shape):
        want = "(..., " + ", ".join(str(s) for s in shape) + ")"
        raise ValueError(f"{what} must have shape {want}, got {arr.shape}")


def _check_rotation(R, what, tol):
    """``R``: (..., 3, 3). Orthonormal to ``tol`` and determinant +1."""
    err = np.abs(np.einsum("...ki,...kj->...ij", R, R) - np.eye(3)).max(axis=(-1, -2))
    if np.any(err > tol):
        idx = np.unravel_index(np.argmax(err), err.shape)
        raise ValueError(
            f"{what} are not rigid: the rotation part at index {tuple(int(i) for i in idx)} is "
            f"not orthonormal (|R^T R - I| = {err.max():.3g})"
        )
    det = np.linalg.det(R)
    if np.any(det < 0):
        idx = np.unravel_index(np.argmin(det), det.shape)
        raise ValueError(
            f"{what} are not rigid: the rotation part at index {tuple(int(i) for i in idx)} has "
            f"determinant {det[idx]:.3g} (a reflection)"
        )


def _check_bottom_row(arr, what):
    bad = np.abs(arr[..., 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=-1) > 1e-9
    if np.any(bad):
        idx = np.unravel_index(np.argmax(bad), bad.shape)
        raise ValueError(
            f"{what} are not rigid: the bottom row at index {tuple(int(i) for i in idx)} is "
            f"{arr[idx][3].tolist()}, expected [0, 0, 0, 1]"
        )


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


def _rot_unpack(S, shape=None):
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


def _rigid_unpack(S, shape=None):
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
    t2 = x * x
    tmp = y * y
    t2 += tmp
    np.multiply(z, z, out=tmp)
    t2 += tmp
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
    """(3, N) rotation vectors -> (9, N) rotations and the coefficients A, B, theta, and
    sin(theta/2), cos(theta/2)."""
    R = np.empty((9,) + w[0].shape)
    a, b, _, theta, _, p, ch = _rot_rows(w, R)
    return R, a, b, theta, p * theta, ch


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
    wt = w0 * t0
    tmp = w1 * t1
    wt += tmp
    np.multiply(w2, t2, out=tmp)
    wt += tmp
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


def _se3_log(S):
    return _se3_log_rows(S, np.empty((6,) + S[0].shape))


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
    out[:9] = _rodrigues(x[:3])[0]
    out[9:] = x[3:]
    return out


def _dp_log(S):
    return np.concatenate((_so3_log(S[:9])[0], np.asarray(S[9:])))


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


# ----------------------------------------------------------------------------- group classes
class _MatrixGroup:
    """Shared wrappers: the public functions fold the batch and call the block kernels.

    Inputs are converted to blocks and back chunk by chunk, so that the transposes and the
    kernels' temporaries stay in cache.
    """

    name = ""
    dof = 0
    point_shape: tuple = ()
    tangent_shape: tuple = ()
    abelian = False
    point_rows = 0

    @classmethod
    def _map(cls, kernel, inputs, shapes, out_shape, out_rows, views=False):
        """``kernel`` on blocks of the flattened ``inputs`` (each with trailing ``shapes``).

        ``views``: the kernel reads its point input as a list of strided rows (no copy).
        """
        arrays = []
        for x, shape in zip(inputs, shapes, strict=True):
            x = _as_float_array(x, "inputs")
            _check_trailing(x, shape, "inputs")
            arrays.append(x)
        lead = np.broadcast_shapes(*(a.shape[: a.ndim - len(sh)]
                                     for a, sh in zip(arrays, shapes, strict=True)))
        flat = [np.broadcast_to(a, lead + sh).reshape((-1,) + sh)
                for a, sh in zip(arrays, shapes, strict=True)]
        n = flat[0].shape[0]
        out = np.empty((n,) + out_shape)
        pack_points = cls._views if views else cls._pack
        packers = [pack_points if sh == cls.point_shape else _pack_tangent for sh in shapes]
        unpack = cls._unpack if out_shape == cls.point_shape else _unpack_tangent
        for s in range(0, max(n, 1), _CHUNK):
            blocks = [p(f[s: s + _CHUNK]) for p, f in zip(packers, flat, strict=True)]
            res = kernel(*blocks)
            o = out[s: s + _CHUNK]
            if unpack is _rigid_unpack:  # straight into the output, no temporary
                _rigid_store(res, o)
            else:
                o[...] = unpack(res, out_shape)
        return out.reshape(lead + out_shape)

    @classmethod
    def exp(cls, x):
        rows = _ROW_KERNELS.get(cls)
        if rows is not None:
            return _map_rows(rows[0], x, cls.tangent_shape, cls.point_shape, pack=True,
                             block=True)
        return cls._map(cls._exp, [x], [cls.tangent_shape], cls.point_shape, cls.point_rows)

    @classmethod
    def log(cls, g):
        rows = _ROW_KERNELS.get(cls)
        if rows is not None:
            return _map_rows(rows[1], g, cls.point_shape, cls.tangent_shape,
                             pack=cls.point_shape == (4, 4), block=False)
        return cls._map(cls._log, [g], [cls.point_shape], cls.tangent_shape, cls.dof,
                        views=True)

    @classmethod
    def log_near(cls, g, prediction):
        """The logarithm of ``g`` nearest ``prediction`` among its branches (spins)."""
        return cls._map(cls._log_near, [g, prediction], [cls.point_shape, cls.tangent_shape],
                        cls.tangent_shape, cls.dof, views=True)

    @classmethod
    def compose(cls, a, b):
        return cls._map(cls._mul, [a, b], [cls.point_shape, cls.point_shape], cls.point_shape,
                        cls.point_rows)

    @classmethod
    def inverse(cls, g):
        return cls._map(cls._inv, [g], [cls.point_shape], cls.point_shape, cls.point_rows)

    @classmethod
    def validate(cls, points, what="poses", tol=1e-6):
        arr = _as_float_array(points, what)
        _check_trailing(arr, cls.point_shape, what)
        _check_finite(arr, what)
        if cls.point_shape == (4, 4):
            _check_bottom_row(arr, what)
            _check_rotation(arr[..., :3, :3], what, tol)
        else:
            _check_rotation(arr, what, tol)
        return arr


def _pack_tangent(x):
    return x.T


# Entries of a flattened element in the block order.
_ORDER = {(4, 4): _RIGID_ORDER, (3, 3): tuple(range(9))}


def _map_rows(write, x, in_shape, out_shape, pack, block):
    """``write(in_rows, out_rows)`` chunk by chunk on the flattened ``x``.

    ``pack``: the kernel reads a chunk of the input copied row by row into a block
    (otherwise strided rows of the input itself); ``block``: the kernel writes into a block
    that is then copied into the output with one transpose (otherwise straight into strided
    rows of the output). A block is allocated once per call and reused for every chunk.
    """
    x = _as_float_array(x, "inputs")
    _check_trailing(x, in_shape, "inputs")
    lead = x.shape[: x.ndim - len(in_shape)]
    flat = x.reshape(-1, int(np.prod(in_shape)))
    n = flat.shape[0]
    out = np.empty((n,) + out_shape)
    fout = out.reshape(n, int(np.prod(out_shape)))
    cols_in = _ORDER.get(in_shape, range(flat.shape[1]))
    cols_out = _ORDER.get(out_shape, range(fout.shape[1]))
    rigid = out_shape == (4, 4)
    c = max(1, min(n, _CHUNK))
    if pack:
        ib = np.empty((len(cols_in), c))
    if block:
        ob = np.empty((fout.shape[1], c))
        if rigid:
            ob[12:15] = 0.0
            ob[15] = 1.0
    for s in range(0, n, c):
        xs = flat[s: s + c]
        os = fout[s: s + c]
        m = xs.shape[0]
        if pack:
            for k, j in enumerate(cols_in):
                ib[k, :m] = xs[:, j]
            rows_in = [r[:m] for r in ib]
        else:
            rows_in = [xs[:, j] for j in cols_in]
        if block:
            write(rows_in, [ob[j, :m] for j in cols_out])
            os[...] = ob[:, :m].T
        else:
            if rigid:
                os[:, 12:15] = 0.0
                os[:, 15] = 1.0
            write(rows_in, [os[:, j] for j in cols_out])
    return out.reshape(lead + out_shape)


def _unpack_tangent(S, shape=None):
    return S.T


class SO3(_MatrixGroup):
    """The rotation group SO(3): 3x3 rotation matrices, rotation vectors as tangents."""

    name = "SO3"
    dof = 3
    point_shape = (3, 3)
    tangent_shape = (3,)
    point_rows = 9
    _pack = staticmethod(_rot_pack)
    _views = staticmethod(_rot_views)
    _unpack = staticmethod(_rot_unpack)
    _exp = staticmethod(lambda w: _rodrigues(w)[0])
    _log = staticmethod(lambda R: _so3_log(R)[0])
    _log_near = staticmethod(_so3_log_near)
    _mul = staticmethod(_rot_mul)
    _inv = staticmethod(_rot_transpose)


class _Rigid(_MatrixGroup):
    """Groups on 4x4 rigid transforms with 6-vectors (rotation first) as tangents."""

    dof = 6
    point_shape = (4, 4)
    tangent_shape = (6,)
    point_rows = 12
    _pack = staticmethod(_rigid_pack)
    _views = staticmethod(_rigid_views)
    _unpack = staticmethod(_rigid_unpack)


class SE3(_Rigid):
    """Rigid motions SE(3) as 4x4 matrices; twists ``(omega, v)``, rotation first."""

    name = "SE3"
    _exp = staticmethod(_se3_exp)
    _log = staticmethod(_se3_log)
    _log_near = staticmethod(_se3_log_near)
    _mul = staticmethod(_se3_mul)
    _inv = staticmethod(_se3_inv)

    @staticmethod
    def stretch(xi):
        """How much a twist's translational part exceeds the translation it produces.

        ``|v| / |J(omega) v|`` for twists ``(omega, v)`` (1 for no translation). It stays
        below pi/2 for angles up to pi and grows without bound near a whole number of turns
        with sideways travel: a full turn that also moves sideways has no reasonable screw
        motion (its axis lies far away), and such keys are better refined in SO3xR3.
        """
        xi = _as_float_array(xi, "twists")
        _check_trailing(xi, (6,), "twists")
        u = np.linalg.norm(xi[..., 3:], axis=-1)
        t = np.linalg.norm(SE3.exp(xi)[..., :3, 3], axis=-1)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(u > 0, u / np.maximum(t, 1e-300), 1.0)


class SO3xR3(_Rigid):
    """The direct product SO(3) x R^3 on 4x4 matrices: rotation and translation apart.

    Tangent vectors are ``(omega, dt)``; ``exp`` gives ``[[exp(omega), dt], [0, 1]]`` and the
    product is ``(R1, t1)(R2, t2) = (R1 R2, t1 + t2)``.
    """

    name = "SO3xR3"
    _exp = staticmethod(_dp_exp)
    _log = staticmethod(_dp_log)
    _log_near = staticmethod(_dp_log_near)
    _mul = staticmethod(_dp_mul)
    _inv = staticmethod(_dp_inv)


class _VectorGroup:
    """Abelian groups on arrays of any shape; blocks are (D, N) with one row per component."""

    name = ""
    dof = None
    point_shape = None
    tangent_shape = None
    abelian = True

    @classmethod
    def validate(cls, points, what="points", tol=None):
        arr = _as_float_array(points, what)
        if arr.ndim < 1:
            raise ValueError(f"{what} must have shape (n, ...), got a scalar")
        _check_finite(arr, what)
        return arr


class Scale(_VectorGroup):
    """Positive scales (R+)^d under componentwise multiplication; tangents are log-scales."""

    name = "scale"

    @staticmethod
    def exp(x):
        return np.exp(_as_float_array(x, "log-scales"))

    @staticmethod
    def log(s):
        return np.log(_as_float_array(s, "scales"))

    @staticmethod
    def log_near(s, prediction):
        return Scale.log(s)

    @staticmethod
    def compose(a, b):
        return np.multiply(a, b, dtype=np.float64)

    @staticmethod
    def inverse(s):
        return 1.0 / _as_float_array(s, "scales")

    @classmethod
    def validate(cls, points, what="scales", tol=None):
        arr = super().validate(points, what)
        if np.any(arr <= 0):
            idx = np.unravel_index(np.argmax(arr <= 0), arr.shape)
            raise ValueError(
                f"{what} must be positive: value {arr[idx]:.6g} at index "
                f"{tuple(int(i) for i in idx)}"
            )
        return arr


class Rn(_VectorGroup):
    """A vector space under addition: log-exp subdivision here is the linear rule S (3.1)."""

    name = "Rn"

    @staticmethod
    def exp(x):
        return _as_float_array(x, "vectors").copy()

    @staticmethod
    def log(p):
        return _as_float_array(p, "vectors").copy()

    @staticmethod
    def log_near(p, prediction):
        return _as_float_array(p, "vectors").copy()

    @staticmethod
    def compose(a, b):
        return np.add(a, b, dtype=np.float64)

    @staticmethod
    def inverse(p):
        return -_as_float_array(p, "vectors")


def _dp_rows(x, out):
    """SO3xR3 exp into 12 rows: the rotation, and the translation as it is."""
    _rot_rows(x[:3], out)
    for i in range(3):
        out[9 + i][...] = x[3 + i]
    return out


def _dp_log_rows(S, out):
    _log_rows(S[:9], out[:3])
    for i in range(3):
        out[3 + i][...] = S[9 + i]
    return out


# Row kernels of the public exp and log: they write straight into the output's rows.
_ROW_KERNELS = {
    SO3: (_rot_rows, _log_rows),
    SE3: (_se3_rows, _se3_log_rows),
    SO3xR3: (_dp_rows, _dp_log_rows),
}


GROUPS = {"SE3": SE3, "SO3": SO3, "SO3xR3": SO3xR3, "scale": Scale, "Rn": Rn}
_ALIASES = {
    "se3": "SE3",
    "so3": "SO3",
    "so3xr3": "SO3xR3",
    "so3_r3": "SO3xR3",
    "scale": "scale",
    "rn": "Rn",
    "linear": "Rn",
}


def get_group(group):
    """A group class from its name (``"SE3"``, ``"SO3"``, ``"SO3xR3"``, ``"scale"``, ``"Rn"``)."""
    if isinstance(group, type) and group in GROUPS.values():
        return group
    if not isinstance(group, str):
        raise TypeError(f"group must be a name, got {type(group).__name__}")
    key = _ALIASES.get(group.strip().lower())
    if key is None:
        raise ValueError(f"unknown group {group!r}; known groups: {', '.join(GROUPS)}")
    return GROUPS[key]
