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

EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
ROTATION_MODES = (*EULER_ORDERS, "QUATERNION", "AXIS_ANGLE")

_TWO_PI = 2.0 * np.pi
# Below this value of cos(middle angle) an Euler triple is in gimbal lock: only the sum
# (or difference) of the first and the last angle is determined.
_GIMBAL_EPS = 1e-10
# Below this value of sin(angle / 2) the axis of a rotation is undetermined.
_AXIS_EPS = 1e-12


def _asfloat(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


def _wrap(x: np.ndarray) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    return (x + np.pi) % _TWO_PI - np.pi


def _order_axes(order: str) -> tuple[int, int, int]:
    try:
        idx = EULER_ORDERS.index(order.upper())
    except (ValueError, AttributeError):
        raise ValueError(f"unknown Euler order {order!r}; expected one of {EULER_ORDERS}") from None
    o = EULER_ORDERS[idx]
    return "XYZ".index(o[0]), "XYZ".index(o[1]), "XYZ".index(o[2])


def _axis_rotation(axis: int, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) about a coordinate axis."""
    c = np.cos(angle)
    s = np.sin(angle)
    out = np.zeros((*np.shape(angle), 3, 3))
    p, q = (axis + 1) % 3, (axis + 2) % 3
    out[..., axis, axis] = 1.0
    out[..., p, p] = c
    out[..., q, q] = c
    out[..., q, p] = s
    out[..., p, q] = -s
    return out


def _axis_angle_of(axis: int, m: np.ndarray) -> np.ndarray:
    """Angle of a rotation matrix (..., 3, 3) that is (close to) a rotation about ``axis``."""
    p, q = (axis + 1) % 3, (axis + 2) % 3
    return np.arctan2(m[..., q, p] - m[..., p, q], m[..., p, p] + m[..., q, q])


# ----------------------------------------------------------------------------- Euler


def euler_to_matrix(angles, order: str = "XYZ") -> np.ndarray:
    """Euler angles (..., 3) = (x, y, z) -> rotation matrices (..., 3, 3).

    ``order`` "XYZ" gives ``Rz @ Ry @ Rx`` (the first letter is applied first), exactly
    as ``mathutils.Euler(angles, order).to_matrix()``.
    """
    a = _asfloat(angles)
    if a.shape[-1:] != (3,):
        raise ValueError(f"Euler angles must have shape (..., 3), got {a.shape}")
    i, j, k = _order_axes(order)
    # rk @ rj @ ri entry by entry over the axis rotations' nonzero entries (each entry of
    # the product a sum of at most two products): a few elementwise operations instead of
    # two stacked 3 x 3 matrix products.
    m = _sparse_product(_sparse_axis(k, a[..., k]), _sparse_axis(j, a[..., j]))
    m = _sparse_product(m, _sparse_axis(i, a[..., i]))
    out = np.empty((*a.shape[:-1], 3, 3))
    for r in range(3):
        for c in range(3):
            e = m[r][c]
            out[..., r, c] = 0.0 if e is None else 1.0 if e is _ONE else e
    return out


_ONE = object()          # the entry 1 of an axis rotation (:func:`_sparse_axis`)


def _sparse_axis(axis: int, angle: np.ndarray) -> list:
    """:func:`_axis_rotation` as a 3 x 3 list of entries: None (zero), _ONE or arrays."""
    c, s = np.cos(angle), np.sin(angle)
    p, q = (axis + 1) % 3, (axis + 2) % 3
    m = [[None] * 3 for _ in range(3)]
    m[axis][axis] = _ONE
    m[p][p] = m[q][q] = c
    m[q][p] = s
    m[p][q] = -s
    return m


def _sparse_product(a: list, b: list) -> list:
    """The product of two 3 x 3 lists of entries (:func:`_sparse_axis`), zeros skipped."""
    out = [[None] * 3 for _ in range(3)]
    for r in range(3):
        for c in range(3):
            terms = [x if y is _ONE else y if x is _ONE else x * y
                     for x, y in ((a[r][t], b[t][c]) for t in range(3))
                     if x is not None and y is not None]
            if terms:
                total = terms[0]
                for t in terms[1:]:
                    total = total + t
                out[r][c] = total
    return out


def _euler_candidates(r: np.ndarray, order: str, last_angle=None):
    """Both Euler solutions of rotation matrices ``r`` (..., 3, 3).

    Returns ``(e1, e2, degenerate)``: ``e1`` with the middle angle in [-pi/2, pi/2],
    ``e2 = (a + pi, pi - b, c + pi)`` in the same axis slots (first applied, middle, last),
    each stored as (x, y, z). In gimbal lock (``degenerate``) the last angle is taken from
    ``last_angle`` when given (else 0) and the first absorbs the rest. The first angle is
    always recomputed from the residual rotation ``Rj(b)^T Rk(c)^T R``, so the triple
    reproduces ``r`` to rounding accuracy even close to gimbal lock.
    """
    i, j, k = _order_axes(order)
    parity = 1.0 if (i, j, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0
    cy = np.hypot(r[..., i, i], r[..., j, i])
    b = np.arctan2(-parity * r[..., k, i], cy)
    c = np.arctan2(parity * r[..., j, i], r[..., i, i])
    degenerate = cy < _GIMBAL_EPS
    if np.any(degenerate):
        fill = 0.0 if last_angle is None else np.broadcast_to(_asfloat(last_angle), c.shape)
        c = np.where(degenerate, fill, c)
    residual = (
        np.swapaxes(_axis_rotation(j, b), -1, -2) @ np.swapaxes(_axis_rotation(k, c), -1, -2) @ r
    )
    a = _axis_angle_of(i, residual)
    e1 = np.empty((*r.shape[:-2], 3))
    e1[..., i] = a
    e1[..., j] = b
    e1[..., k] = c
    e2 = np.empty_like(e1)
    e2[..., i] = a + np.pi
    e2[..., j] = np.pi - b
    e2[..., k] = c + np.pi
    return e1, e2, degenerate


def _nearest_wrap(e: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Each angle shifted by a multiple of 2 pi to lie nearest to ``ref``."""
    return ref + _wrap(e - ref)


def matrix_to_euler(matrix, order: str = "XYZ", reference=None) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> Euler angles (..., 3) = (x, y, z).

    Without ``reference``: the angles in [-pi, pi] of the two solutions with the smaller sum
    of absolute values (as ``Matrix.to_euler(order)``). With ``reference`` (..., 3): the
    equivalent triple nearest to it (L1 distance) among all 2 pi shifts of both solutions,
    as ``Matrix.to_euler(order, compat)``; in gimbal lock the last-applied angle is kept at
    the reference's value.
    """
    r = _asfloat(matrix)
    if r.shape[-2:] != (3, 3):
        raise ValueError(f"rotation matrices must have shape (..., 3, 3), got {r.shape}")
    i, j, k = _order_axes(order)
    if reference is None:
        e1, e2, _ = _euler_candidates(r, order)
        e1 = _wrap(e1)
        e2 = _wrap(e2)
        # Keep +pi rather than -pi for values that wrap exactly (as atan2 returns).
        e1 = np.where(np.isclose(e1, -np.pi, atol=0, rtol=1e-15), np.pi, e1)
        e2 = np.where(np.isclose(e2, -np.pi, atol=0, rtol=1e-15), np.pi, e2)
        d1 = np.abs(e1).sum(axis=-1)
        d2 = np.abs(e2).sum(axis=-1)
    else:
        ref = np.broadcast_to(_asfloat(reference), (*r.shape[:-2], 3))
        e1, e2, _ = _euler_candidates(r, order, last_angle=ref[..., k])
        e1 = _nearest_wrap(e1, ref)
        e2 = _nearest_wrap(e2, ref)
        d1 = np.abs(e1 - ref).sum(axis=-1)
        d2 = np.abs(e2 - ref).sum(axis=-1)
    return np.where((d2 < d1)[..., None], e2, e1)


def _rotation_sequence(matrices) -> np.ndarray:
    """``matrices`` as a float64 (n, 3, 3) array, or a ValueError."""
    r = _asfloat(matrices)
    if r.ndim != 3 or r.shape[1:] != (3, 3):
        raise ValueError(f"expected a sequence of rotation matrices (n, 3, 3), got {r.shape}")
    return r


def euler_continuous(matrices, order: str = "XYZ", start=None) -> np.ndarray:
    """A sequence of rotation matrices (n, 3, 3) -> continuous Euler angles (n, 3).

    Element 0 is ``matrix_to_euler(R_0, order, start)``; every later element is the
    equivalent triple nearest to its predecessor, so there are no 360 degree jumps and a
    spin keeps growing past 2 pi. Vectorized: the choice between the two solutions is a
    pairwise decision (it does not depend on which solution the predecessor took), summed
    with ``cumsum``; the 2 pi shifts are an unwrap. Frames in gimbal lock keep the last
    angle of the preceding frame.
    """
    r = _rotation_sequence(matrices)
    n = r.shape[0]
    if n == 0:
        return np.zeros((0, 3))
    i, j, k = _order_axes(order)
    # Last-applied angle for frames in gimbal lock: carried over from the preceding frame
    # that is not in gimbal lock (forward fill), or from ``start``, or the next such frame.
    parity = 1.0 if (i, j, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0
    cy = np.hypot(r[:, i, i], r[:, j, i])
    degenerate = cy < _GIMBAL_EPS
    last = np.arctan2(parity * r[:, j, i], r[:, i, i])
    if np.any(degenerate):
        good = ~degenerate
        if np.any(good):
            idx = np.where(good, np.arange(n), -1)
            idx = np.maximum.accumulate(idx)
            first_good = int(np.argmax(good))
            lead = _asfloat(start)[k] if start is not None else last[first_good]
            last = np.where(idx >= 0, last[np.maximum(idx, 0)], lead)
        else:
            last = np.full(n, 0.0 if start is None else float(_asfloat(start)[k]))
    e1, e2, _ = _euler_candidates(r, order, last_angle=last)
    if n > 1:
        d_same = np.abs(_wrap(e1[1:] - e1[:-1])).sum(axis=-1)
        d_switch = np.abs(_wrap(e2[1:] - e1[:-1])).sum(axis=-1)
        switch = (d_switch < d_same).astype(np.int64)
        family = np.concatenate([[0], np.cumsum(switch) % 2])
    else:
        family = np.zeros(1, dtype=np.int64)
    # Choice of the family of element 0.
    if start is None:
        f0_alt = np.abs(_wrap(e2[0])).sum() < np.abs(_wrap(e1[0])).sum()
    else:
        s = _asfloat(start)
        f0_alt = (
            np.abs(_nearest_wrap(e2[0], s) - s).sum() < np.abs(_nearest_wrap(e1[0], s) - s).sum()
        )
    if f0_alt:
        family = 1 - family
    chosen = np.where((family == 1)[:, None], e2, e1)
    first = _wrap(chosen[0]) if start is None else _nearest_wrap(chosen[0], _asfloat(start))
    steps = _wrap(np.diff(chosen, axis=0))
    return np.concatenate([first[None], first[None] + np.cumsum(steps, axis=0)])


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
