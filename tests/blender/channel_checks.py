"""Checks shared by the key I/O tests (test_read, test_spins, test_write, ...).

Independent of the add-on's code: rotation angles from scipy, F-curve values from Blender's
own ``FCurve.evaluate``.
"""

from __future__ import annotations

from contextlib import contextmanager

import bpy
import numpy as np
from scipy.spatial.transform import Rotation

F32 = 2e-6            # F-curve values are float32 in Blender
SLOTTED = bpy.app.version >= (4, 4, 0)
EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
ROTATION_MODES = (*EULER_ORDERS, "QUATERNION", "AXIS_ANGLE")


def rot_attr(mode):
    return {"QUATERNION": "rotation_quaternion",
            "AXIS_ANGLE": "rotation_axis_angle"}.get(mode, "rotation_euler")


def rotation_angle(ra, rb):
    """Angle of ra^T rb for (..., 3, 3) stacks (scipy)."""
    rel = np.swapaxes(np.asarray(ra), -1, -2) @ np.asarray(rb)
    return Rotation.from_matrix(rel.reshape(-1, 3, 3)).magnitude().reshape(rel.shape[:-2])


def random_values(mode, rng, n, spread=1.0):
    """Channel values in ``mode`` for n random rotations (moderate steps)."""
    rot = Rotation.from_rotvec(rng.normal(0, spread, (n, 3)))
    if mode == "QUATERNION":
        q = rot.as_quat(scalar_first=True) * rng.uniform(0.5, 2.0, (n, 1))   # not unit
        return [tuple(v) for v in q]
    if mode == "AXIS_ANGLE":
        rv = rot.as_rotvec()
        ang = np.linalg.norm(rv, axis=1)
        ax = rv / ang[:, None] * rng.uniform(0.5, 2.0, (n, 1))               # not unit
        return [(a, *x) for a, x in zip(ang, ax, strict=True)]
    return [tuple(rng.uniform(-1.2, 1.2, 3)) for _ in range(n)]


def evaluated(fc, times):
    """Blender's own values of an F-curve at ``times``."""
    return np.array([fc.evaluate(float(t)) for t in times])


@contextmanager
def modifiers_muted(fcurves):
    """Mute every unmuted F-modifier but Cycles of ``fcurves`` for the block (Blender then
    evaluates and plays the keys' own motion); unmuted again afterwards."""
    mods = [m for fc in fcurves for m in fc.modifiers if m.type != "CYCLES" and not m.mute]
    for m in mods:
        m.mute = True
    try:
        yield
    finally:
        for m in mods:
            m.mute = False


def same_keys(a, b):
    """Two ItemKeys hold the same reading (to 1e-12)."""
    assert a.item == b.item and a.label == b.label and a.rotation_mode == b.rotation_mode
    assert (a.cyclic, a.period, a.keyed, a.static) == (b.cyclic, b.period, b.keyed, b.static)
    for name in ("times", "poses", "scales", "rotation_values"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-12,
                                   err_msg=f"{a.label} {name}")
    assert (a.segment_samples is None) == (b.segment_samples is None), a.label
    if a.segment_samples is not None:
        np.testing.assert_allclose(a.segment_samples, b.segment_samples, atol=1e-12)
