"""Rotation conversions for Blender's rotation modes (pure numpy, vectorized, float64).

Conventions (the same as Blender's ``mathutils``):

- Matrices act on column vectors; a rigid pose is ``[[R, t], [0, 0, 0, 1]]``.
- Euler angles are always stored as ``(x, y, z)``; the order names the sequence in which
  the axis rotations are applied: order ``"XYZ"`` means ``R = Rz(z) @ Ry(y) @ Rx(x)``
  (``mathutils.Euler((x, y, z), "XYZ").to_matrix()``). All six orders are supported.
- Quaternions are ``(w, x, y, z)``; a quaternion channel need not be normalized, it is
  normalized before use (as Blender does).
- Axis-angle is ``(angle, x, y, z)`` as in Blender's ``rotation_axis_angle``; the axis need
  not be normalized; a zero axis means the identity.

Every function takes arrays with any leading batch shape (the ``...`` below). The
``*_continuous`` functions take a sequence ``(n, ...)`` and pick, for every element, the
representation nearest to the previous one (Euler angles without 360 degree jumps, a spin
keeps growing; quaternion signs continuous); they are vectorized (pairwise decisions
accumulated with ``cumsum``), without a Python loop over the sequence.

Matrix -> quaternion uses the largest-component branch (Shepperd's method), so it is
accurate at every angle including exactly pi; angles come from ``atan2``, never from
``arccos``.
"""

from __future__ import annotations

import numpy as np

from ._euler import (
    EULER_ORDERS,
    euler_continuous,
    euler_to_matrix,
    matrix_to_euler,
)
from ._euler import as_float as _asfloat
from ._euler import nearest_wrap as _nearest_wrap
from ._euler import order_axes as _order_axes
from ._euler import rotation_sequence as _rotation_sequence
from ._euler import wrap as _wrap

__all__ = [
    "EULER_ORDERS",
    "ROTATION_MODES",
    "axis_angle_continuous",
    "axis_angle_to_matrix",
    "compose_rigid",
    "compose_trs",
    "decompose_rigid",
    "decompose_trs",
    "euler_continuous",
    "euler_to_matrix",
    "matrix_to_axis_angle",
    "matrix_to_euler",
    "matrix_to_quaternion",
    "matrix_to_rotation",
    "quaternion_continuous",
    "quaternion_nlerp",
    "quaternion_to_matrix",
    "rotation_size",
    "rotation_to_matrix",
]

ROTATION_MODES = (*EULER_ORDERS, "QUATERNION", "AXIS_ANGLE")

_TWO_PI = 2.0 * np.pi
# Below this value of sin(angle / 2) the axis of a rotation is undetermined.
_AXIS_EPS = 1e-12




# ------------------------------------------------------------------------ quaternions


def quaternion_to_matrix(q) -> np.ndarray:
    """Quaternions (..., 4) = (w, x, y, z), normalized first -> rotation matrices (..., 3, 3).

    A zero quaternion gives the identity.
    """
    q = _asfloat(q)
    if q.shape[-1:] != (4,):
        raise ValueError(f"quaternions must have shape (..., 4), got {q.shape}")
    # The norm component by component (the sum np.linalg.norm takes, in its order): a
    # reduction over a last axis of 4 is several times slower.
    w, x, y, z = np.moveaxis(q, -1, 0)
    norm = np.sqrt(w * w + x * x + y * y + z * z)
    some = norm > 0
    if not np.all(some):
        norm = np.where(some, norm, 1.0)
        w = np.where(some, w, 1.0)
        x, y, z = (np.where(some, c, 0.0) for c in (x, y, z))
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    out = np.empty((*q.shape[:-1], 3, 3))
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - w * z)
    out[..., 0, 2] = 2 * (x * z + w * y)
    out[..., 1, 0] = 2 * (x * y + w * z)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - w * x)
    out[..., 2, 0] = 2 * (x * z - w * y)
    out[..., 2, 1] = 2 * (y * z + w * x)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out


def matrix_to_quaternion(matrix, reference=None) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4) = (w, x, y, z).

    Largest-component branch (Shepperd): the component of largest magnitude is computed
    from a square root of a quantity >= 1/4 and the others from off-diagonal sums, so the
    result is accurate at every angle, including exactly pi. Sign: w >= 0, or, with
    ``reference`` (..., 4), the sign with a non-negative dot product with it.
    """
    r = _asfloat(matrix)
    if r.shape[-2:] != (3, 3):
        raise ValueError(f"rotation matrices must have shape (..., 3, 3), got {r.shape}")
    shape = r.shape[:-2]
    flat = r.reshape(-1, 9)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = (flat[:, k] for k in range(9))
    tr = r00 + r11 + r22
    # 4 * (w^2, x^2, y^2, z^2) for a unit quaternion.
    d0, d1, d2, d3 = 1 + tr, 1 + 2 * r00 - tr, 1 + 2 * r11 - tr, 1 + 2 * r22 - tr
    # The branch: the first largest of d0..d3 (np.argmax's choice), by comparisons (a
    # reduction over a last axis of 4 is several times slower; so are the norm and the
    # dot product below, taken component by component in the order a reduction adds).
    b0 = (d0 >= d1) & (d0 >= d2) & (d0 >= d3)
    b1 = ~b0 & (d1 >= d2) & (d1 >= d3)
    b2 = ~b0 & ~b1 & (d2 >= d3)
    # Row b of the (symmetric) table below is 4 * q_b * q for branch b, a scaled copy of q;
    # component k of each quaternion is taken from its chosen row.
    wx, wy, wz = r21 - r12, r02 - r20, r10 - r01
    xy, xz, yz = r01 + r10, r02 + r20, r12 + r21
    q = np.empty((len(flat), 4))
    for k, row in enumerate(((d0, wx, wy, wz), (wx, d1, xy, xz), (wy, xy, d2, yz),
                             (wz, xz, yz, d3))):
        q[:, k] = np.where(b0, row[0], np.where(b1, row[1], np.where(b2, row[2], row[3])))
    norm = np.sqrt(q[:, 0] * q[:, 0] + q[:, 1] * q[:, 1] + q[:, 2] * q[:, 2]
                   + q[:, 3] * q[:, 3])
    q /= norm[:, None]
    q = q.reshape(*shape, 4)
    if reference is None:
        sign = np.where(q[..., 0] < 0, -1.0, 1.0)
    else:
        ref = _asfloat(reference)
        sign = np.where(_dot4(q, ref) < 0, -1.0, 1.0)
    return q * sign[..., None]


def _dot4(a, b) -> np.ndarray:
    """``np.sum(a * b, axis=-1)`` of (..., 4) arrays, component by component (the same
    sum, in the same order)."""
    return (a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]
            + a[..., 3] * b[..., 3])


def quaternion_continuous(q, start=None) -> np.ndarray:
    """A sequence of quaternions (n, 4) with sign flips removed.

    Each ``q_k`` is put on the side of ``q_{k-1}`` (non-negative dot product); element 0 on
    the side of ``start`` when given. Vectorized: the pairwise sign decisions do not change
    when both neighbours flip, so the sign of element k is the cumulative product of the
    pairwise signs. Magnitudes are left as they are.
    """
    q = _asfloat(q)
    if q.ndim != 2 or q.shape[1] != 4:
        raise ValueError(f"expected a sequence of quaternions (n, 4), got {q.shape}")
    if q.shape[0] == 0:
        return q.copy()
    pair = np.where(_dot4(q[1:], q[:-1]) < 0, -1.0, 1.0)
    sign = np.concatenate([[1.0], np.cumprod(pair)])
    if start is not None and np.dot(q[0], _asfloat(start)) < 0:
        sign = -sign
    return q * sign[:, None]


def quaternion_nlerp(q0, q1, s) -> np.ndarray:
    """Normalized linear interpolation along the short way.

    ``q0``, ``q1`` (..., 4); ``s`` (m,) parameters in [0, 1]. Returns (..., m, 4). The sign
    of ``q1`` is chosen to have a non-negative dot product with ``q0``.
    """
    q0 = _asfloat(q0)
    q1 = _asfloat(q1)
    s = _asfloat(s)
    q1 = np.where((np.sum(q0 * q1, axis=-1) < 0)[..., None], -q1, q1)
    out = (1 - s)[:, None] * q0[..., None, :] + s[:, None] * q1[..., None, :]
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


# ------------------------------------------------------------------------- axis-angle


def axis_angle_to_matrix(axis_angle) -> np.ndarray:
    """Axis-angle (..., 4) = (angle, x, y, z) -> rotation matrices (..., 3, 3).

    The axis is normalized first; a zero axis gives the identity (as in Blender). Rodrigues'
    formula, valid for any angle (a spin of angle 2 pi k + phi is the rotation by phi).
    """
    aa = _asfloat(axis_angle)
    if aa.shape[-1:] != (4,):
        raise ValueError(f"axis-angle must have shape (..., 4), got {aa.shape}")
    angle = aa[..., 0]
    axis = aa[..., 1:]
    norm = np.linalg.norm(axis, axis=-1)
    ok = norm > 0
    n = axis / np.where(ok, norm, 1.0)[..., None]
    angle = np.where(ok, angle, 0.0)
    x, y, z = np.moveaxis(n, -1, 0)
    kmat = np.zeros((*aa.shape[:-1], 3, 3))
    kmat[..., 0, 1] = -z
    kmat[..., 0, 2] = y
    kmat[..., 1, 0] = z
    kmat[..., 1, 2] = -x
    kmat[..., 2, 0] = -y
    kmat[..., 2, 1] = x
    s = np.sin(angle)[..., None, None]
    c1 = (1 - np.cos(angle))[..., None, None]
    return np.eye(3) + s * kmat + c1 * (kmat @ kmat)


def _quaternion_to_axis_angle(q: np.ndarray, default_axis: np.ndarray):
    """Unit quaternions (..., 4) -> angle (...,) in [0, 2 pi] and unit axis (..., 3).

    Where the axis is undetermined (angle 0 or 2 pi) ``default_axis`` is used.
    """
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    angle = 2.0 * np.arctan2(s, q[..., 0])
    small = s < _AXIS_EPS
    axis = np.where(small[..., None], default_axis, v / np.where(small, 1.0, s)[..., None])
    return angle, axis


def matrix_to_axis_angle(matrix, reference=None) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> axis-angle (..., 4) = (angle, x, y, z), unit axis.

    Without ``reference``: angle in [0, pi] (axis (0, 1, 0) for the identity, as Blender).
    With ``reference`` (..., 4): the axis on the side of the reference axis (the pair
    (angle, axis) and (-angle, -axis) are the same rotation) and the angle shifted by a
    multiple of 2 pi nearest to the reference angle, so angles beyond pi are returned when
    the reference asks for them; an undetermined axis (angle 0) takes the reference axis.
    """
    r = _asfloat(matrix)
    q = matrix_to_quaternion(r)
    if reference is None:
        angle, axis = _quaternion_to_axis_angle(q, np.array([0.0, 1.0, 0.0]))
        return np.concatenate([angle[..., None], axis], axis=-1)
    ref = np.broadcast_to(_asfloat(reference), (*r.shape[:-2], 4))
    ref_axis = ref[..., 1:]
    rn = np.linalg.norm(ref_axis, axis=-1, keepdims=True)
    ref_unit = np.where(rn > 0, ref_axis / np.where(rn > 0, rn, 1.0), np.array([0.0, 1.0, 0.0]))
    angle, axis = _quaternion_to_axis_angle(q, ref_unit)
    flip = np.sum(axis * ref_unit, axis=-1) < 0
    angle = np.where(flip, -angle, angle)
    axis = np.where(flip[..., None], -axis, axis)
    angle = _nearest_wrap(angle, ref[..., 0])
    return np.concatenate([angle[..., None], axis], axis=-1)


def axis_angle_continuous(matrices, start=None) -> np.ndarray:
    """A sequence of rotation matrices (n, 3, 3) -> continuous axis-angle (n, 4).

    Element 0 is ``matrix_to_axis_angle(R_0, start)``; later elements keep the axis on the
    side of the previous axis and the angle nearest to the previous angle (2 pi shifts), so
    a spin about a fixed axis gives a steadily growing angle. Where the axis is undetermined
    (angle 0 mod 2 pi) the previous axis is kept. Vectorized (cumulative products and sums).
    """
    r = _rotation_sequence(matrices)
    n = r.shape[0]
    if n == 0:
        return np.zeros((0, 4))
    q = matrix_to_quaternion(r)
    v = q[:, 1:]
    s = np.linalg.norm(v, axis=-1)
    angle = 2.0 * np.arctan2(s, q[:, 0])
    small = s < _AXIS_EPS
    axis = v / np.where(small, 1.0, s)[:, None]
    if start is not None:
        st = _asfloat(start)
        sn = np.linalg.norm(st[1:])
        start_axis = st[1:] / sn if sn > 0 else np.array([0.0, 1.0, 0.0])
    else:
        start_axis = None
    if np.any(small):
        good = ~small
        if np.any(good):
            idx = np.maximum.accumulate(np.where(good, np.arange(n), -1))
            lead = start_axis if start_axis is not None else axis[int(np.argmax(good))]
            axis = np.where((idx >= 0)[:, None], axis[np.maximum(idx, 0)], lead)
        else:
            lead = start_axis if start_axis is not None else np.array([0.0, 1.0, 0.0])
            axis = np.broadcast_to(lead, (n, 3)).copy()
    pair = np.where(np.sum(axis[1:] * axis[:-1], axis=-1) < 0, -1.0, 1.0)
    sign = np.concatenate([[1.0], np.cumprod(pair)])
    if start_axis is not None and np.dot(axis[0], start_axis) < 0:
        sign = -sign
    elif start_axis is None and sign[0] < 0:
        sign = -sign
    angle = angle * sign
    axis = axis * sign[:, None]
    first = angle[0] if start is None else _nearest_wrap(angle[0], _asfloat(start)[0])
    if start is None and first > np.pi:
        # Same rotation with the angle in [-pi, pi]: keep the first element canonical.
        first = first - _TWO_PI
    steps = _wrap(np.diff(angle))
    angle = np.concatenate([[first], first + np.cumsum(steps)])
    return np.concatenate([angle[:, None], axis], axis=-1)


# ---------------------------------------------------------------- rotation-mode dispatch


def rotation_size(mode: str) -> int:
    """Number of channels of a rotation mode: 3 for Euler orders, 4 otherwise."""
    if mode in ("QUATERNION", "AXIS_ANGLE"):
        return 4
    _order_axes(mode)
    return 3


def rotation_to_matrix(values, mode: str) -> np.ndarray:
    """Channel values (..., 3 or 4) in a Blender rotation mode -> matrices (..., 3, 3)."""
    if mode == "QUATERNION":
        return quaternion_to_matrix(values)
    if mode == "AXIS_ANGLE":
        return axis_angle_to_matrix(values)
    return euler_to_matrix(values, mode)


def matrix_to_rotation(matrices, mode: str, start=None) -> np.ndarray:
    """A sequence of matrices (n, 3, 3) -> continuous channel values in a rotation mode.

    Euler: :func:`euler_continuous`; quaternion: :func:`matrix_to_quaternion` made
    sign-continuous (element 0 on the side of ``start``); axis-angle:
    :func:`axis_angle_continuous`.
    """
    if mode == "QUATERNION":
        q = matrix_to_quaternion(matrices)
        return quaternion_continuous(q, start=start)
    if mode == "AXIS_ANGLE":
        return axis_angle_continuous(matrices, start=start)
    return euler_continuous(matrices, mode, start=start)


# ------------------------------------------------------------------ rigid transforms


def compose_rigid(location, rotation) -> np.ndarray:
    """Location (..., 3) and rotation matrices (..., 3, 3) -> rigid poses (..., 4, 4)."""
    t = _asfloat(location)
    r = _asfloat(rotation)
    shape = np.broadcast_shapes(t.shape[:-1], r.shape[:-2])
    out = np.zeros((*shape, 4, 4))
    out[..., :3, :3] = r
    out[..., :3, 3] = t
    out[..., 3, 3] = 1.0
    return out


def decompose_rigid(poses):
    """Rigid poses (..., 4, 4) -> (location (..., 3), rotation (..., 3, 3))."""
    p = _asfloat(poses)
    return p[..., :3, 3].copy(), p[..., :3, :3].copy()


def compose_trs(location, rotation, scale) -> np.ndarray:
    """``T @ R @ S`` (Blender's ``matrix_basis``) from (..., 3), (..., 3, 3), (..., 3)."""
    out = compose_rigid(location, rotation)
    out[..., :3, :3] = out[..., :3, :3] * _asfloat(scale)[..., None, :]
    return out


def decompose_trs(matrix):
    """Inverse of :func:`compose_trs` for matrices without shear and with positive scale.

    Returns (location (..., 3), rotation (..., 3, 3), scale (..., 3)); the scale is the
    length of each column of the linear part.
    """
    m = _asfloat(matrix)
    lin = m[..., :3, :3]
    scale = np.linalg.norm(lin, axis=-2)
    return m[..., :3, 3].copy(), lin / scale[..., None, :], scale
