"""Euler angles for Blender's six rotation orders, and the helpers the other conversions of
:mod:`.conversions` share (its conventions hold here). Private: use :mod:`.conversions`.
"""

from __future__ import annotations

import numpy as np

__all__ = ["EULER_ORDERS", "as_float", "euler_continuous", "euler_to_matrix",
           "matrix_to_euler", "nearest_wrap", "order_axes", "rotation_sequence", "wrap"]

EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")

_TWO_PI = 2.0 * np.pi

# Below this value of cos(middle angle) an Euler triple is in gimbal lock: only the sum
# (or difference) of the first and the last angle is determined.
_GIMBAL_EPS = 1e-10


def as_float(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


def wrap(x: np.ndarray) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    return (x + np.pi) % _TWO_PI - np.pi


def order_axes(order: str) -> tuple[int, int, int]:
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
    a = as_float(angles)
    if a.shape[-1:] != (3,):
        raise ValueError(f"Euler angles must have shape (..., 3), got {a.shape}")
    i, j, k = order_axes(order)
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
    i, j, k = order_axes(order)
    parity = 1.0 if (i, j, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0
    cy = np.hypot(r[..., i, i], r[..., j, i])
    b = np.arctan2(-parity * r[..., k, i], cy)
    c = np.arctan2(parity * r[..., j, i], r[..., i, i])
    degenerate = cy < _GIMBAL_EPS
    if np.any(degenerate):
        fill = 0.0 if last_angle is None else np.broadcast_to(as_float(last_angle), c.shape)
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


def nearest_wrap(e: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Each angle shifted by a multiple of 2 pi to lie nearest to ``ref``."""
    return ref + wrap(e - ref)


def matrix_to_euler(matrix, order: str = "XYZ", reference=None) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> Euler angles (..., 3) = (x, y, z).

    Without ``reference``: the angles in [-pi, pi] of the two solutions with the smaller sum
    of absolute values (as ``Matrix.to_euler(order)``). With ``reference`` (..., 3): the
    equivalent triple nearest to it (L1 distance) among all 2 pi shifts of both solutions,
    as ``Matrix.to_euler(order, compat)``; in gimbal lock the last-applied angle is kept at
    the reference's value.
    """
    r = as_float(matrix)
    if r.shape[-2:] != (3, 3):
        raise ValueError(f"rotation matrices must have shape (..., 3, 3), got {r.shape}")
    i, j, k = order_axes(order)
    if reference is None:
        e1, e2, _ = _euler_candidates(r, order)
        e1 = wrap(e1)
        e2 = wrap(e2)
        # Keep +pi rather than -pi for values that wrap exactly (as atan2 returns).
        e1 = np.where(np.isclose(e1, -np.pi, atol=0, rtol=1e-15), np.pi, e1)
        e2 = np.where(np.isclose(e2, -np.pi, atol=0, rtol=1e-15), np.pi, e2)
        d1 = np.abs(e1).sum(axis=-1)
        d2 = np.abs(e2).sum(axis=-1)
    else:
        ref = np.broadcast_to(as_float(reference), (*r.shape[:-2], 3))
        e1, e2, _ = _euler_candidates(r, order, last_angle=ref[..., k])
        e1 = nearest_wrap(e1, ref)
        e2 = nearest_wrap(e2, ref)
        d1 = np.abs(e1 - ref).sum(axis=-1)
        d2 = np.abs(e2 - ref).sum(axis=-1)
    return np.where((d2 < d1)[..., None], e2, e1)


def rotation_sequence(matrices) -> np.ndarray:
    """``matrices`` as a float64 (n, 3, 3) array, or a ValueError."""
    r = as_float(matrices)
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
    r = rotation_sequence(matrices)
    n = r.shape[0]
    if n == 0:
        return np.zeros((0, 3))
    i, j, k = order_axes(order)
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
            lead = as_float(start)[k] if start is not None else last[first_good]
            last = np.where(idx >= 0, last[np.maximum(idx, 0)], lead)
        else:
            last = np.full(n, 0.0 if start is None else float(as_float(start)[k]))
    e1, e2, _ = _euler_candidates(r, order, last_angle=last)
    if n > 1:
        d_same = np.abs(wrap(e1[1:] - e1[:-1])).sum(axis=-1)
        d_switch = np.abs(wrap(e2[1:] - e1[:-1])).sum(axis=-1)
        switch = (d_switch < d_same).astype(np.int64)
        family = np.concatenate([[0], np.cumsum(switch) % 2])
    else:
        family = np.zeros(1, dtype=np.int64)
    # Choice of the family of element 0.
    if start is None:
        f0_alt = np.abs(wrap(e2[0])).sum() < np.abs(wrap(e1[0])).sum()
    else:
        s = as_float(start)
        f0_alt = (
            np.abs(nearest_wrap(e2[0], s) - s).sum() < np.abs(nearest_wrap(e1[0], s) - s).sum()
        )
    if f0_alt:
        family = 1 - family
    chosen = np.where((family == 1)[:, None], e2, e1)
    first = wrap(chosen[0]) if start is None else nearest_wrap(chosen[0], as_float(start))
    steps = wrap(np.diff(chosen, axis=0))
    return np.concatenate([first[None], first[None] + np.cumsum(steps, axis=0)])
