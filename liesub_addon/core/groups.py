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
def _rot_pack(R):
    """(N, 3, 3) -> (9, N)."""
    return np.ascontiguousarray(R.reshape(-1, 9).T)


def _rot_unpack(S, shape=None):
    return S.T.reshape(-1, 3, 3)


def _rigid_pack(T):
    """(N, 4, 4) -> (12, N): R row-major, then t."""
    N = T.shape[0]
    out = np.empty((12, N))
    out[:9] = T[:, :3, :3].reshape(N, 9).T
    out[9:] = T[:, :3, 3].T
    return out


def _rigid_views(T):
    """(N, 4, 4) -> a list of 12 strided rows (no copy), in the block order."""
    F = T.reshape(-1, 16).T
    return [F[i] for i in (0, 1, 2, 4, 5, 6, 8, 9, 10, 3, 7, 11)]


def _rot_views(R):
    F = R.reshape(-1, 9).T
    return [F[i] for i in range(9)]


def _rigid_unpack(S, shape=None):
    N = S.shape[1]
    out = np.zeros((N, 4, 4))
    out[:, :3, :3] = S[:9].T.reshape(N, 3, 3)
    out[:, :3, 3] = S[9:].T
    out[:, 3, 3] = 1.0
    return out


# ----------------------------------------------------------------------------- chunks
_CHUNK = 16384  # columns per kernel call: the temporaries of a chunk stay in cache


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
def _cross(a, b):
    """Cross product of (3, N) blocks."""
    return np.stack(
        (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
    )


def _rodrigues(w):
    """(3, N) rotation vectors -> (9, N) rotations and the coefficients A, B, theta."""
    x, y, z = w
    theta = np.sqrt(x * x + y * y + z * z)
    half = 0.5 * theta
    sh, ch = np.sin(half), np.cos(half)
    safe = np.where(half > 0, half, 1.0)
    r = np.where(half > 0, sh / safe, 1.0)  # sin(theta/2) / (theta/2)
    a = r * ch  # sin(theta) / theta
    b = 0.5 * r * r  # (1 - cos theta) / theta^2
    c = ch * ch - sh * sh  # cos theta
    bx, by, bz = b * x, b * y, b * z
    ax, ay, az = a * x, a * y, a * z
    bxy, bxz, byz = bx * y, bx * z, by * z
    R = np.empty((9,) + x.shape)
    R[0] = c + bx * x
    R[1] = bxy - az
    R[2] = bxz + ay
    R[3] = bxy + az
    R[4] = c + by * y
    R[5] = byz - ax
    R[6] = bxz - ay
    R[7] = byz + ax
    R[8] = c + bz * z
    return R, a, b, theta, sh, ch


def _coeff_c(theta, sh, ch):
    """(theta - sin theta) / theta^3, with a series below 0.1."""
    with np.errstate(invalid="ignore", divide="ignore"):
        out = (theta - 2 * sh * ch) / (theta * theta * theta)
    small = np.flatnonzero(theta < 0.1)
    if small.size:
        t2 = theta[small] ** 2
        out[small] = 1 / 6 - t2 / 120 * (1 - t2 / 42 * (1 - t2 / 72 * (1 - t2 / 110)))
    return out


def _se3_exp(xi):
    """(6, N) twists -> (12, N) rigid motions."""
    w, u = xi[:3], xi[3:]
    R, a, b, theta, sh, ch = _rodrigues(w)
    c = _coeff_c(theta, sh, ch)
    out = np.empty((12,) + w.shape[1:])
    out[:9] = R
    # J u = A u + B (w x u) + C (w . u) w
    cwu = c * (w[0] * u[0] + w[1] * u[1] + w[2] * u[2])
    out[9:] = a * u + b * _cross(w, u) + cwu * w
    return out


def _so3_log(R):
    """(9, N) rotations -> rotation vectors (3, N), and E = (theta/2) cot(theta/2), theta."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    tr = r00 + r11 + r22
    d0, d1, d2 = r21 - r12, r02 - r20, r10 - r01
    s0, s1, s2 = r21 + r12, r02 + r20, r10 + r01
    choice = np.argmax(np.stack((r00, r11, r22, tr)), axis=0)
    c0, c1, c3 = choice == 0, choice == 1, choice == 3
    # Unnormalized quaternion (w, x, y, z) on the branch of its largest component.
    qw = np.where(c3, 1 + tr, np.where(c0, d0, np.where(c1, d1, d2)))
    qx = np.where(c3, d0, np.where(c0, 1 + 2 * r00 - tr, np.where(c1, s2, s1)))
    qy = np.where(c3, d1, np.where(c0, s2, np.where(c1, 1 + 2 * r11 - tr, s0)))
    qz = np.where(c3, d2, np.where(c0, s1, np.where(c1, s0, 1 + 2 * r22 - tr)))
    aw = np.abs(qw)
    vn = np.sqrt(qx * qx + qy * qy + qz * qz)
    half = np.arctan2(vn, aw)  # theta / 2 in [0, pi/2]
    with np.errstate(invalid="ignore", divide="ignore"):
        f = half / vn  # (theta / 2) / |v|
    small = np.flatnonzero(vn < 1e-3 * aw)
    if small.size:  # a series in x = |v| / w where |v| is small against w
        ws = aw[small]
        x2 = (vn[small] / ws) ** 2
        f[small] = (1 - x2 / 3 * (1 - 3 * x2 / 5 * (1 - 5 * x2 / 7))) / ws
    scale = f * np.copysign(2.0, qw)
    w = np.stack((qx * scale, qy * scale, qz * scale))
    return w, f * aw, 2 * half


def _coeff_d(theta, e):
    """(1 - E) / theta^2 with E = (theta/2) cot(theta/2); series below 0.1."""
    with np.errstate(invalid="ignore", divide="ignore"):
        out = (1 - e) / (theta * theta)
    small = np.flatnonzero(theta < 0.1)
    if small.size:
        t2 = theta[small] ** 2
        out[small] = 1 / 12 + t2 / 720 * (1 + t2 / 42 * (1 + t2 / 40 * (1 + t2 / 39.6)))
    return out


def _jinv(w, t, e, d):
    """J(w)^-1 t = E t - (w x t) / 2 + D (w . t) w; ``t`` any sequence of 3 rows."""
    t0, t1, t2 = t
    w0, w1, w2 = w
    wt = d * (w0 * t0 + w1 * t1 + w2 * t2)
    return np.stack((
        e * t0 - 0.5 * (w1 * t2 - w2 * t1) + wt * w0,
        e * t1 - 0.5 * (w2 * t0 - w0 * t2) + wt * w1,
        e * t2 - 0.5 * (w0 * t1 - w1 * t0) + wt * w2,
    ))


def _se3_log(S):
    w, e, theta = _so3_log(S[:9])
    out = np.empty((6,) + w.shape[1:])
    out[:3] = w
    out[3:] = _jinv(w, S[9:], e, _coeff_d(theta, e))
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
            out[s: s + _CHUNK] = unpack(kernel(*blocks), out_shape)
        return out.reshape(lead + out_shape)

    @classmethod
    def exp(cls, x):
        return cls._map(cls._exp, [x], [cls.tangent_shape], cls.point_shape, cls.point_rows)

    @classmethod
    def log(cls, g):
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

    @staticmethod
    def quaternion(R):
        """Unit quaternions ``(w, x, y, z)``, ``w >= 0``, of rotation matrices (..., 3, 3)."""
        w = SO3.log(R)
        theta = np.linalg.norm(w, axis=-1)
        half = 0.5 * theta
        s = np.where(theta > 0, np.sin(half) / np.where(theta > 0, theta, 1.0), 0.5)
        return np.concatenate((np.cos(half)[..., None], w * s[..., None]), axis=-1)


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
