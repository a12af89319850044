"""Matrix Lie groups for log-exponential subdivision: batched, closed-form, float64.

Every group is a class of static methods acting on arrays with any leading batch shape:

``exp(x)``, ``log(g)``, ``compose(a, b)`` (the product ``a b``), ``inverse(g)`` and
``log_near(g, prediction)``, the logarithm on the branch nearest a predicted tangent vector
(rotations of pi or more: spins).

Groups and their element / tangent shapes:

=========  ======================  ==========================================================
``SO3``    (3, 3) / (3,)           rotations; rotation vectors ``omega``
``SE3``    (4, 4) / (6,)           rigid motions ``[[R, t], [0, 1]]``; twists ``(omega, v)``
``SO3xR3`` (4, 4) / (6,)           the direct product: ``(R1, t1)(R2, t2) = (R1 R2, t1 + t2)``
``Scale``  (d,) / (d,)             positive scales under multiplication, per axis
``Rn``     any / same              a vector space under addition (the linear rule)
=========  ======================  ==========================================================

The twist convention of ``SE3`` puts the rotation first, as pytransform3d and Murray, Li and
Sastry do: ``exp((omega, v)) = [[exp(omega^), J(omega) v], [0, 1]]`` with the left Jacobian
``J``. ``log`` returns the rotation angle in ``[0, pi]``; ``exp`` takes any angle.

Accuracy: the rotation log goes through a unit quaternion built with the largest-component
branch and takes the angle with ``atan2``, so it is accurate at every angle, exactly pi
included; the coefficient functions use series where their closed forms cancel.
"""

from __future__ import annotations

import numpy as np

__all__ = ["SO3", "SE3", "SO3xR3", "Scale", "Rn", "get_group", "GROUPS"]

_TWO_PI = 2.0 * np.pi


# ----------------------------------------------------------------------------- helpers
def _cross(a, b):
    return np.stack(
        (
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ),
        axis=-1,
    )


def _dot(a, b):
    return np.einsum("...i,...i->...", a, b)


def _matmul3(a, b):
    """Batched 3x3 (or 3x3 @ 3-vector) products, faster than np.matmul for small stacks."""
    return np.einsum("...ij,...jk->...ik", a, b)


def _matvec3(a, v):
    return np.einsum("...ij,...j->...i", a, v)


def _series_or(theta, small, series, closed):
    """``series(theta)`` where ``theta < small``, ``closed(theta)`` elsewhere, without warnings."""
    out = np.empty_like(theta)
    tiny = theta < small
    if np.any(tiny):
        out[tiny] = series(theta[tiny])
    big = ~tiny
    if np.any(big):
        out[big] = closed(theta[big])
    return out


def _coeff_a(theta):
    """sin(theta) / theta."""
    return np.sinc(theta / np.pi)


def _coeff_b(theta):
    """(1 - cos(theta)) / theta^2, written as 2 sin^2(theta/2) / theta^2 (no cancellation)."""
    s = np.sinc(theta / _TWO_PI)
    return 0.5 * s * s


def _coeff_c(theta):
    """(theta - sin(theta)) / theta^3."""

    def series(t):
        t2 = t * t
        return 1 / 6 - t2 / 120 * (1 - t2 / 42 * (1 - t2 / 72 * (1 - t2 / 110)))

    return _series_or(theta, 0.1, series, lambda t: (t - np.sin(t)) / (t * t * t))


def _coeff_e(theta):
    """(theta/2) cot(theta/2): 1 - theta^2/12 - theta^4/720 - ...; singular at 2 pi k, k != 0."""

    def series(t):
        t2 = t * t
        return 1 - t2 / 12 * (1 + t2 / 60 * (1 + t2 / 42 * (1 + t2 / 40)))

    def closed(t):
        h = 0.5 * t
        return h * np.cos(h) / np.sin(h)

    return _series_or(theta, 0.1, series, closed)


def _coeff_d(theta, e):
    """(1 - (theta/2) cot(theta/2)) / theta^2 = 1/12 + theta^2/720 + theta^4/30240 + ..."""

    def series(t):
        t2 = t * t
        return 1 / 12 + t2 / 720 * (1 + t2 / 42 * (1 + t2 / 40))

    out = np.empty_like(theta)
    tiny = theta < 0.1
    out[tiny] = series(theta[tiny])
    big = ~tiny
    out[big] = (1.0 - e[big]) / (theta[big] * theta[big])
    return out


def _as_float_array(x, what):
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{what} must be an array of numbers") from exc
    return arr


def _check_finite(arr, what):
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr.reshape(arr.shape[0], -1) if arr.ndim else arr))
        where = f" (first at index {bad[0][0]})" if arr.ndim and bad.size else ""
        raise ValueError(f"{what} contain NaN or infinite values{where}")


def _check_trailing(arr, shape, what):
    if arr.shape[arr.ndim - len(shape):] != tuple(shape) or arr.ndim < len(shape):
        want = "(..., " + ", ".join(str(s) for s in shape) + ")"
        raise ValueError(f"{what} must have shape {want}, got {arr.shape}")


# ----------------------------------------------------------------------------- SO(3)
class SO3:
    """The rotation group SO(3): 3x3 rotation matrices, rotation vectors as tangents."""

    name = "SO3"
    dof = 3
    point_shape = (3, 3)
    tangent_shape = (3,)

    @staticmethod
    def exp(omega):
        """Rodrigues' formula ``R = cos(t) I + sin(t)/t [w] + (1-cos t)/t^2 w w^T``, any angle."""
        w = _as_float_array(omega, "rotation vectors")
        _check_trailing(w, (3,), "rotation vectors")
        theta = np.sqrt(_dot(w, w))
        a = _coeff_a(theta)
        b = _coeff_b(theta)
        c = np.cos(theta)
        x, y, z = w[..., 0], w[..., 1], w[..., 2]
        bx, by, bz = b * x, b * y, b * z
        ax, ay, az = a * x, a * y, a * z
        R = np.empty(w.shape[:-1] + (3, 3))
        R[..., 0, 0] = c + bx * x
        R[..., 1, 1] = c + by * y
        R[..., 2, 2] = c + bz * z
        bxy, bxz, byz = bx * y, bx * z, by * z
        R[..., 0, 1] = bxy - az
        R[..., 1, 0] = bxy + az
        R[..., 0, 2] = bxz + ay
        R[..., 2, 0] = bxz - ay
        R[..., 1, 2] = byz - ax
        R[..., 2, 1] = byz + ax
        return R

    @staticmethod
    def quaternion(R):
        """Unit quaternions ``(w, x, y, z)`` with ``w >= 0`` (largest-component branch)."""
        R = _as_float_array(R, "rotation matrices")
        _check_trailing(R, (3, 3), "rotation matrices")
        m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
        tr = m00 + m11 + m22
        diag = np.stack((m00, m11, m22, tr), axis=-1)
        choice = np.argmax(diag, axis=-1)
        q = np.empty(R.shape[:-2] + (4,))
        # Branch on the largest of (m00, m11, m22, trace), as Shepperd's method does.
        for k in range(3):
            sel = choice == k
            if not np.any(sel):
                continue
            i, j, m = k, (k + 1) % 3, (k + 2) % 3
            Rs = R[sel]
            qi = 1 + 2 * Rs[:, i, i] - tr[sel]
            qs = np.empty((Rs.shape[0], 4))
            qs[:, 1 + i] = qi
            qs[:, 1 + j] = Rs[:, j, i] + Rs[:, i, j]
            qs[:, 1 + m] = Rs[:, m, i] + Rs[:, i, m]
            qs[:, 0] = Rs[:, m, j] - Rs[:, j, m]
            q[sel] = qs
        sel = choice == 3
        if np.any(sel):
            Rs = R[sel]
            qs = np.empty((Rs.shape[0], 4))
            qs[:, 0] = 1 + tr[sel]
            qs[:, 1] = Rs[:, 2, 1] - Rs[:, 1, 2]
            qs[:, 2] = Rs[:, 0, 2] - Rs[:, 2, 0]
            qs[:, 3] = Rs[:, 1, 0] - Rs[:, 0, 1]
            q[sel] = qs
        q /= np.sqrt(_dot(q, q))[..., None]
        q *= np.where(q[..., :1] < 0, -1.0, 1.0)
        return q

    @staticmethod
    def log(R):
        """Rotation vectors with angle in ``[0, pi]``, through the quaternion and ``atan2``."""
        q = SO3.quaternion(R)
        return SO3._rotvec_from_quaternion(q)

    @staticmethod
    def _rotvec_from_quaternion(q):
        w = q[..., 0]
        v = q[..., 1:]
        s = np.sqrt(_dot(v, v))

        # 2 atan2(s, w) / s; for small s a series in (s/w)^2 (w is then close to 1).
        scale = np.empty_like(s)
        tiny = s < 1e-3
        if np.any(tiny):
            wt = w[tiny]
            x2 = (s[tiny] / wt) ** 2
            scale[tiny] = 2.0 / wt * (1 - x2 / 3 * (1 - 3 * x2 / 5 * (1 - 5 * x2 / 7)))
        big = ~tiny
        if np.any(big):
            scale[big] = 2.0 * np.arctan2(s[big], w[big]) / s[big]
        return v * scale[..., None]

    @staticmethod
    def compose(a, b):
        return _matmul3(a, b)

    @staticmethod
    def inverse(R):
        return np.swapaxes(np.asarray(R, dtype=np.float64), -1, -2)

    @staticmethod
    def log_near(R, prediction):
        """The logarithm of ``R`` nearest ``prediction`` among ``axis (theta + 2 pi k)``.

        Where ``R`` is the identity to rounding and the prediction is a spin, the result is
        the multiple of a full turn about the predicted axis.
        """
        w0 = SO3.log(R)
        return _rotvec_near(w0, np.asarray(prediction, dtype=np.float64))

    @staticmethod
    def validate(points, what="rotations", tol=1e-6):
        arr = _as_float_array(points, what)
        _check_trailing(arr, (3, 3), what)
        _check_finite(arr, what)
        _check_rotation(arr, what, tol)
        return arr


def _rotvec_near(w0, pred):
    """Among the rotation vectors of the same rotation as ``w0``, the one nearest ``pred``."""
    theta0 = np.sqrt(_dot(w0, w0))
    out = w0.copy()
    safe = theta0 > 1e-9
    if np.any(safe):
        axis = w0[safe] / theta0[safe, None]
        k = np.round((_dot(axis, pred[safe]) - theta0[safe]) / _TWO_PI)
        out[safe] = axis * (theta0[safe] + _TWO_PI * k)[:, None]
    ident = ~safe
    if np.any(ident):
        p = pred[ident]
        plen = np.sqrt(_dot(p, p))
        k = np.round(plen / _TWO_PI)
        factor = _TWO_PI * k / np.where(plen > 0, plen, 1.0)
        turn = np.where((k > 0)[:, None], p * factor[:, None], 0.0)
        out[ident] = w0[ident] + turn
    return out


def _check_rotation(arr, what, tol):
    R = arr[..., :3, :3]
    err = np.abs(_matmul3(np.swapaxes(R, -1, -2), R) - np.eye(3)).max(axis=(-1, -2))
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


# ----------------------------------------------------------------------------- SE(3)
class SE3:
    """Rigid motions SE(3) as 4x4 matrices; twists ``(omega, v)``, rotation first."""

    name = "SE3"
    dof = 6
    point_shape = (4, 4)
    tangent_shape = (6,)

    @staticmethod
    def exp(xi):
        """``[[exp(omega), J(omega) v], [0, 1]]``; J the left Jacobian of SO(3), any angle."""
        xi = _as_float_array(xi, "twists")
        _check_trailing(xi, (6,), "twists")
        w, u = xi[..., :3], xi[..., 3:]
        theta = np.sqrt(_dot(w, w))
        T = np.zeros(xi.shape[:-1] + (4, 4))
        T[..., :3, :3] = SO3.exp(w)
        a = _coeff_a(theta)
        b = _coeff_b(theta)
        c = _coeff_c(theta)
        # J u = u + B (w x u) + C w x (w x u) = A u + B (w x u) + C (w . u) w
        wu = (c * _dot(w, u))[..., None]
        T[..., :3, 3] = a[..., None] * u + b[..., None] * _cross(w, u) + wu * w
        T[..., 3, 3] = 1.0
        return T

    @staticmethod
    def log(T):
        """Twists ``(omega, v)`` with rotation angle in ``[0, pi]``."""
        T = _as_float_array(T, "rigid transforms")
        _check_trailing(T, (4, 4), "rigid transforms")
        w = SO3.log(T[..., :3, :3])
        return np.concatenate((w, _jinv_apply(w, T[..., :3, 3])), axis=-1)

    @staticmethod
    def log_near(T, prediction):
        """The twist of ``T`` whose rotation part is nearest the predicted one (spins)."""
        T = _as_float_array(T, "rigid transforms")
        pred = np.asarray(prediction, dtype=np.float64)
        w = SO3.log_near(T[..., :3, :3], pred[..., :3])
        return np.concatenate((w, _jinv_apply(w, T[..., :3, 3], pred[..., 3:])), axis=-1)

    @staticmethod
    def compose(a, b):
        a = np.asarray(a, dtype=np.float64)
        b = np.asarray(b, dtype=np.float64)
        shape = np.broadcast_shapes(a.shape, b.shape)
        out = np.zeros(shape)
        Ra = a[..., :3, :3]
        out[..., :3, :3] = _matmul3(Ra, b[..., :3, :3])
        out[..., :3, 3] = _matvec3(Ra, b[..., :3, 3]) + a[..., :3, 3]
        out[..., 3, 3] = 1.0
        return out

    @staticmethod
    def inverse(T):
        T = np.asarray(T, dtype=np.float64)
        out = np.zeros(T.shape)
        Rt = np.swapaxes(T[..., :3, :3], -1, -2)
        out[..., :3, :3] = Rt
        out[..., :3, 3] = -_matvec3(Rt, T[..., :3, 3])
        out[..., 3, 3] = 1.0
        return out

    @staticmethod
    def validate(points, what="poses", tol=1e-6):
        arr = _as_float_array(points, what)
        _check_trailing(arr, (4, 4), what)
        _check_finite(arr, what)
        _check_bottom_row(arr, what)
        _check_rotation(arr, what, tol)
        return arr


def _jinv_apply(w, t, pred_v=None):
    """``J(w)^-1 t = E t - (w x t)/2 + D (w . t) w`` with ``E = (th/2) cot(th/2)``.

    At angles ``2 pi k`` (k != 0) J is singular; there the component of ``t`` along the axis
    is kept and the perpendicular part of the twist is taken from ``pred_v`` (or zero).
    """
    theta = np.sqrt(_dot(w, w))
    sing = (theta > np.pi) & (np.abs(np.sin(0.5 * theta)) < 1e-9)
    if np.any(sing):
        theta_s = np.where(sing, 1.0, theta)  # placeholder angle, fixed up below
    else:
        theta_s = theta
    e = _coeff_e(theta_s)
    d = _coeff_d(theta_s, e)
    u = e[..., None] * t - 0.5 * _cross(w, t) + (d * _dot(w, t))[..., None] * w
    if np.any(sing):
        axis = w[sing] / theta[sing, None]
        ts = t[sing]
        par = _dot(axis, ts)[:, None] * axis
        if pred_v is None:
            perp = 0.0
        else:
            pv = pred_v[sing]
            perp = pv - _dot(axis, pv)[:, None] * axis
        u[sing] = par + perp
    return u


def _check_bottom_row(arr, what):
    bottom = arr[..., 3, :]
    bad = np.abs(bottom - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=-1) > 1e-9
    if np.any(bad):
        idx = np.unravel_index(np.argmax(bad), bad.shape)
        raise ValueError(
            f"{what} are not rigid: the bottom row at index {tuple(int(i) for i in idx)} is "
            f"{arr[idx][3].tolist()}, expected [0, 0, 0, 1]"
        )


# ----------------------------------------------------------------------------- SO(3) x R^3
class SO3xR3:
    """The direct product SO(3) x R^3 on 4x4 matrices: rotation and translation apart.

    Tangent vectors are ``(omega, dt)``; ``exp`` gives ``[[exp(omega), dt], [0, 1]]`` and the
    product is ``(R1, t1)(R2, t2) = (R1 R2, t1 + t2)``.
    """

    name = "SO3xR3"
    dof = 6
    point_shape = (4, 4)
    tangent_shape = (6,)

    @staticmethod
    def exp(x):
        x = _as_float_array(x, "tangent vectors")
        _check_trailing(x, (6,), "tangent vectors")
        T = np.zeros(x.shape[:-1] + (4, 4))
        T[..., :3, :3] = SO3.exp(x[..., :3])
        T[..., :3, 3] = x[..., 3:]
        T[..., 3, 3] = 1.0
        return T

    @staticmethod
    def log(T):
        T = _as_float_array(T, "rigid transforms")
        _check_trailing(T, (4, 4), "rigid transforms")
        return np.concatenate((SO3.log(T[..., :3, :3]), T[..., :3, 3]), axis=-1)

    @staticmethod
    def log_near(T, prediction):
        T = _as_float_array(T, "rigid transforms")
        pred = np.asarray(prediction, dtype=np.float64)
        w = SO3.log_near(T[..., :3, :3], pred[..., :3])
        return np.concatenate((w, T[..., :3, 3]), axis=-1)

    @staticmethod
    def compose(a, b):
        a = np.asarray(a, dtype=np.float64)
        b = np.asarray(b, dtype=np.float64)
        out = np.zeros(np.broadcast_shapes(a.shape, b.shape))
        out[..., :3, :3] = _matmul3(a[..., :3, :3], b[..., :3, :3])
        out[..., :3, 3] = a[..., :3, 3] + b[..., :3, 3]
        out[..., 3, 3] = 1.0
        return out

    @staticmethod
    def inverse(T):
        T = np.asarray(T, dtype=np.float64)
        out = np.zeros(T.shape)
        out[..., :3, :3] = np.swapaxes(T[..., :3, :3], -1, -2)
        out[..., :3, 3] = -T[..., :3, 3]
        out[..., 3, 3] = 1.0
        return out

    validate = staticmethod(SE3.validate)


# ----------------------------------------------------------------------------- scale, R^n
class Scale:
    """Positive scales (R+)^d under componentwise multiplication; tangents are log-scales."""

    name = "scale"
    dof = None
    point_shape = None
    tangent_shape = None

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
        return np.multiply(a, b)

    @staticmethod
    def inverse(s):
        return 1.0 / np.asarray(s, dtype=np.float64)

    @staticmethod
    def validate(points, what="scales", tol=None):
        arr = _as_float_array(points, what)
        if arr.ndim < 1:
            raise ValueError(f"{what} must have shape (n, ...), got a scalar")
        _check_finite(arr, what)
        if np.any(arr <= 0):
            idx = np.unravel_index(np.argmax(arr <= 0), arr.shape)
            raise ValueError(
                f"{what} must be positive: value {arr[idx]:.6g} at index "
                f"{tuple(int(i) for i in idx)}"
            )
        return arr


class Rn:
    """A vector space under addition: log-exp subdivision here is the linear rule S (3.1)."""

    name = "Rn"
    dof = None
    point_shape = None
    tangent_shape = None

    @staticmethod
    def exp(x):
        return _as_float_array(x, "vectors")

    @staticmethod
    def log(p):
        return _as_float_array(p, "vectors")

    @staticmethod
    def log_near(p, prediction):
        return _as_float_array(p, "vectors")

    @staticmethod
    def compose(a, b):
        return np.add(a, b)

    @staticmethod
    def inverse(p):
        return -np.asarray(p, dtype=np.float64)

    @staticmethod
    def validate(points, what="points", tol=None):
        arr = _as_float_array(points, what)
        if arr.ndim < 1:
            raise ValueError(f"{what} must have shape (n, ...), got a scalar")
        _check_finite(arr, what)
        return arr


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
