"""Playback between the written keys: option ``interpolation`` LINEAR or BEZIER.

The deviation measured is the one the README states: between the written keys, the motion
Blender plays (``scene.frame_set`` at sub-frame times, ``matrix_basis``) against the refined
motion of a 4x finer subdivision (rounds + 2, the same interpolatory scheme, so its extra
points lie between the written keys, on the same limit motion), translation in scene units
and rotation in degrees.

Bound on the BEZIER deviation, derived from the written keys. On a key interval of length
h a Bezier key pair with handles at a third of the steps on the slopes d is the cubic
Hermite interpolant of the keys' values and d. Against a channel curve c through the keys
with third derivative at most M3 its error is the exact-slope Hermite error (h^4 M4 / 384:
higher order, left out) plus h (H10(s) e_i + H11(s) e_{i+1}), with |H10|, |H11| <= 4/27
and e the slope errors; the three-point rule errs by at most h^2 M3 / 6 inside and
h^2 M3 / 3 at an open end. So the deviation is at most (4/27) h (h^2/6 + h^2/3) M3 =
(2/27) h^3 M3 per channel group, M3 taken as 6 x the largest third divided difference of
the written keys' values (the norm over the group's channels). A rotation differs by at
most L times its channel error: L = 2 for unit quaternions, sqrt 3 for Euler angles
(|dx| + |dy| + |dz|), sqrt(1 + min(angle, 2)^2) for axis-angle. Below the bound LINEAR
stays far above it (asserted too), so the bound separates the two.
"""

from __future__ import annotations

import math

import bpy
import helpers as h
import numpy as np
import pytest
from channel_checks import rotation_angle
from mathutils import Matrix
from scipy.spatial.transform import Rotation

from liesub_addon import api
from liesub_addon.blender.refine import plan as steps

pytestmark = pytest.mark.bpy

ROUNDS = 3
SCHEME = "four_point"
F32 = float(np.finfo(np.float32).eps)


def open_motion(t):
    """A smooth motion: a curved path, a turning and tilting rotation, a changing scale."""
    u = (t - 1.0) / 48.0
    loc = np.stack([3 * np.sin(2.1 * u), 2 * np.cos(1.7 * u), 1.5 * u ** 2], axis=1)
    rot = Rotation.from_rotvec(np.stack([0.9 * np.sin(1.3 * u), 1.8 * u,
                                         0.5 * np.cos(2.2 * u)], axis=1)).as_matrix()
    scale = np.exp(0.3 * np.stack([np.sin(u), np.cos(1.5 * u), u], axis=1))
    return loc, rot, scale


PERIOD = 40.0


def cyclic_motion(t):
    """One period of a loop: a whole turn about z per period (Euler angles grow by 2 pi,
    quaternions come back with the other sign) with a wobble, along a closed path."""
    ph = 2 * np.pi * (t - 1.0) / PERIOD
    loc = np.stack([2 * np.cos(ph), 1.5 * np.sin(ph), 0.3 * np.sin(2 * ph)], axis=1)
    rot = (Rotation.from_rotvec(np.outer(ph, [0.0, 0.0, 1.0]))
           * Rotation.from_rotvec(np.stack([0.3 * np.sin(ph), 0.2 * np.cos(2 * ph),
                                            0 * ph], axis=1))).as_matrix()
    scale = np.exp(0.2 * np.stack([np.sin(ph), np.cos(ph), np.sin(2 * ph)], axis=1))
    return loc, rot, scale


def keyed(kit, name, mode, frames, motion):
    ob = kit.empty(name, mode)
    loc, rot, scale = motion(np.asarray(frames, dtype=np.float64))
    values, previous = [], None
    for r in rot:
        previous = h.rotation_value(Matrix(r.tolist()), mode, previous)
        values.append(previous)
    kit.key(ob, frames, location=[tuple(x) for x in loc], rotation=values,
            scale=[tuple(x) for x in scale])
    return ob


def refined(ob, rounds):
    """The refined motion of ``ob`` at ``rounds`` (nothing written)."""
    options = api.make_options(scheme=SCHEME, rounds=rounds)
    plans, skipped = steps.plan_items([ob], options)
    assert not skipped
    return plans[0].refined


def pose_deviation(played, reference):
    """Largest translation distance and rotation angle (degrees) between pose stacks."""
    dt = np.linalg.norm(played[:, :3, 3] - reference[:, :3, 3], axis=1)
    da = np.degrees(rotation_angle(played[:, :3, :3], reference[:, :3, :3]))
    return dt.max(), da.max()


def between_keys(fine):
    """The 4x finer refinement's points that are not written keys (every fourth is one)."""
    inner = np.ones(len(fine.times), dtype=bool)
    inner[::4] = False
    return fine.times[inner], fine.poses[inner]


def deviation(kit, name, mode, frames, motion, interpolation, *, cycles=False, shift=0.0):
    """(translation, degrees) deviation between keys, and the object written."""
    ob = keyed(kit, name, mode, frames, motion)
    if cycles:
        kit.add_cycles(ob)
    fine = refined(ob, ROUNDS + 2)
    written = refined(ob, ROUNDS)
    np.testing.assert_allclose(fine.times[::4], written.times)   # the keys are kept
    report = api.refine([ob], scheme=SCHEME, rounds=ROUNDS, interpolation=interpolation,
                        keep_original=False)
    assert report.ok and report.options["interpolation"] == interpolation
    times, poses = between_keys(fine)
    played, _ = kit.played(ob, times + shift)
    return pose_deviation(played, poses), ob


def channel_groups(ob):
    """Written key times and values (location, rotation channels, scale) from the
    F-curves."""
    mode = ob.rotation_mode
    size = 4 if mode in ("QUATERNION", "AXIS_ANGLE") else 3
    groups = []
    for attr, n in (("location", 3), (h.rot_path(mode), size), ("scale", 3)):
        cols = [h.key_coords(h.item_fcurve(ob, attr, i)) for i in range(n)]
        groups.append(np.stack([c[:, 1] for c in cols], axis=1))
    return cols[0][:, 0], groups


def third_derivative(t, v):
    """6 x the largest third divided difference (vector norm over the columns)."""
    d = v
    for k in (1, 2, 3):
        d = np.diff(d, axis=0) / (t[k:] - t[:-k])[:, None]
    return 6 * np.linalg.norm(d, axis=1).max()


def derived_bounds(ob):
    """(translation, degrees) bound of the BEZIER deviation (see the module text)."""
    t, (loc, rot, _) = channel_groups(ob)
    step = np.diff(t).max()
    c = 2.0 / 27.0 * step ** 3
    mode = ob.rotation_mode
    if mode == "QUATERNION":
        lip = 2.0
    elif mode == "AXIS_ANGLE":
        lip = math.sqrt(1.0 + min(np.abs(rot[:, 0]).max(), 2.0) ** 2)
    else:
        lip = math.sqrt(3.0)
    floor_t = 8 * F32 * np.abs(loc).max()        # float32 keys and matrix_basis
    floor_r = math.degrees(8 * F32)
    return (c * third_derivative(t, loc) + floor_t,
            math.degrees(lip * c * third_derivative(t, rot)) + floor_r)


def velocity_jumps(kit, ob, times, eps=0.03):
    """At each of ``times``: the change of the played velocity across it (translation per
    frame, rotation in radians per frame), from one-sided second-order differences over
    ``eps`` and ``2 eps`` on either side (inside the neighbouring key intervals). 0.03
    frame: Blender evaluates in single precision (a few 1e-7 relative), which larger
    steps divide by less, while the differences' own error grows as eps^2."""
    offsets = (-2 * eps, -eps, 0.0, eps, 2 * eps)
    played, _ = kit.played(ob, np.concatenate([times + o for o in offsets]))
    p = np.split(played, 5)
    mid = p[2]
    loc = [q[:, :3, 3] - mid[:, :3, 3] for q in p]
    rot = [Rotation.from_matrix(np.swapaxes(mid[:, :3, :3], 1, 2) @ q[:, :3, :3]).as_rotvec()
           for q in p]
    jumps = []
    for x in (loc, rot):
        before = (-4 * x[1] + x[0]) / (2 * eps)
        after = (4 * x[3] - x[4]) / (2 * eps)
        jumps.append(np.linalg.norm(after - before, axis=1))
    return jumps


# ------------------------------------------------------------------------------- tests
FRAMES = [1, 6, 12, 19, 25, 30, 37, 43, 49]     # uneven: written keys between frames


@pytest.mark.parametrize("mode", ["QUATERNION", "XYZ", "AXIS_ANGLE"])
def test_bezier_follows_the_refined_motion_between_keys(kit, mode):
    (lin_t, lin_r), _ = deviation(kit, "Lin", mode, FRAMES, open_motion, "LINEAR")
    (bez_t, bez_r), ob = deviation(kit, "Bez", mode, FRAMES, open_motion, "BEZIER")
    bound_t, bound_r = derived_bounds(ob)
    assert bez_t * 5 <= lin_t and bez_r * 5 <= lin_r, (lin_t, bez_t, lin_r, bez_r)
    assert bez_t <= bound_t and bez_r <= bound_r, (bez_t, bound_t, bez_r, bound_r)
    assert lin_t > bound_t and lin_r > bound_r     # the bound tells the two apart


@pytest.mark.parametrize("mode", ["QUATERNION", "XYZ"])
def test_bezier_cycle_is_smooth_across_the_seam(kit, mode):
    """A cyclic item (Cycles modifiers) with a whole turn per period: the deviation bound
    holds over the period and the next one (played through the modifier), and the played
    velocity has no jump at the keys, the seam included."""
    frames = [1, 5, 11, 16, 21, 27, 31, 36, 41]        # the last key closes the cycle
    (lin_t, lin_r), lin = deviation(kit, "Lin", mode, frames, cyclic_motion, "LINEAR",
                                    cycles=True)
    for shift in (0.0, PERIOD):
        (bez_t, bez_r), bez = deviation(kit, f"Bez{shift:g}", mode, frames, cyclic_motion,
                                        "BEZIER", cycles=True, shift=shift)
        bound_t, bound_r = derived_bounds(bez)
        assert bez_t * 5 <= lin_t and bez_r * 5 <= lin_r, (lin_t, bez_t, lin_r, bez_r)
        assert bez_t <= bound_t and bez_r <= bound_r, (bez_t, bound_t, bez_r, bound_r)
    keys = h.key_coords(h.item_fcurve(bez, "location", 0))[:, 0]
    at = np.concatenate([keys[1:-1], [keys[-1]], [keys[0] + 2 * PERIOD]])   # seam twice
    jump_t, jump_r = velocity_jumps(kit, bez, at)
    lin_jt, lin_jr = velocity_jumps(kit, lin, at)
    # A LINEAR key's corner is small where the motion turns evenly: compare with the
    # typical corner (the median).
    assert jump_t.max() * 20 < np.median(lin_jt) and jump_r.max() * 20 < np.median(lin_jr), (
        jump_t.max(), np.median(lin_jt), jump_r.max(), np.median(lin_jr))


def test_bezier_keys_have_free_handles_on_one_tangent(kit):
    """Every written F-curve: BEZIER keys, FREE handles a third of the way to the
    neighbouring keys, the left and right handle on one line through the key."""
    ob = keyed(kit, "Handles", "QUATERNION", FRAMES, open_motion)
    api.refine([ob], scheme=SCHEME, rounds=2, interpolation="BEZIER", keep_original=False)
    curves = list(h.curves(ob))
    assert len(curves) == 10
    for fc in curves:
        kp = fc.keyframe_points
        assert {k.interpolation for k in kp} == {"BEZIER"}
        assert {(k.handle_left_type, k.handle_right_type) for k in kp} == {("FREE", "FREE")}
        co = h.key_coords(fc)
        hl, hr = (np.empty(2 * len(kp)) for _ in range(2))
        kp.foreach_get("handle_left", hl)
        kp.foreach_get("handle_right", hr)
        hl, hr = hl.reshape(-1, 2), hr.reshape(-1, 2)
        step = np.diff(co[:, 0])
        np.testing.assert_allclose(co[1:, 0] - hl[1:, 0], step / 3, rtol=1e-5)
        np.testing.assert_allclose(hr[:-1, 0] - co[:-1, 0], step / 3, rtol=1e-5)
        left = (co[:, 1] - hl[:, 1]) / (co[:, 0] - hl[:, 0])
        right = (hr[:, 1] - co[:, 1]) / (hr[:, 0] - co[:, 0])
        np.testing.assert_allclose(left, right, rtol=1e-3, atol=1e-5)


def test_linear_stays_the_default(kit):
    ob = keyed(kit, "Default", "XYZ", FRAMES, open_motion)
    report = api.refine([ob], rounds=1, keep_original=False)
    assert report.options["interpolation"] == "LINEAR"
    for fc in h.curves(ob):
        assert {k.interpolation for k in fc.keyframe_points} == {"LINEAR"}


def test_bezier_on_bones_and_with_keys_closer_than_a_hundredth_of_a_frame(kit):
    """Bones get Bezier keys too; 8 rounds on keys a frame apart put keys 1/256 frame apart,
    where FCurve.update() would merge them: all are kept, with their handles."""
    arm = kit.armature("Rig", ("Root", "Arm"))
    pb = arm.pose.bones["Arm"]
    kit.key(pb, [1, 2, 3], location=[(0, 0, 0), (1, 0.5, 0), (1.5, 2, 1)])
    report = api.refine([(arm, "Arm")], rounds=8, interpolation="bezier",
                        keep_original=False)
    assert report.ok, report.message
    fc = h.item_fcurve(pb, "location", 1)
    co = h.key_coords(fc)
    assert len(co) == 2 * 256 + 1
    assert {k.interpolation for k in fc.keyframe_points} == {"BEZIER"}
    hl = np.empty(2 * len(co))
    fc.keyframe_points.foreach_get("handle_left", hl)
    np.testing.assert_allclose(co[1:, 0] - hl.reshape(-1, 2)[1:, 0], np.diff(co[:, 0]) / 3,
                               rtol=1e-3)
    mids = 0.5 * (co[1:, 0] + co[:-1, 0])
    vals = np.array([fc.evaluate(float(x)) for x in mids[::16]])
    lo = np.minimum(co[:-1:16, 1], co[1::16, 1]) - 1e-3
    hi = np.maximum(co[:-1:16, 1], co[1::16, 1]) + 1e-3
    assert np.all((vals > lo) & (vals < hi))


def test_a_bad_interpolation_is_refused_naming_the_option(kit):
    ob = keyed(kit, "Bad", "XYZ", FRAMES, open_motion)
    with pytest.raises(ValueError, match="option 'interpolation'"):
        api.refine([ob], interpolation="CUBIC")


def test_operator_writes_bezier_keys(kit):
    h.ensure_registered()
    ob = keyed(kit, "Op", "XYZ", FRAMES[:4], open_motion)
    h.select_objects([ob])
    assert bpy.ops.anim.liesub_subdivide(rounds=1, interpolation="BEZIER") == {"FINISHED"}
    for fc in h.curves(ob):
        assert {k.interpolation for k in fc.keyframe_points} == {"BEZIER"}


def test_bezier_cycle_on_whole_frames_shares_the_seam_tangent(kit):
    """key_placement FRAMES on a cycle of whole frames: the closing frame is a key, and the
    first and the closing key of every location and scale F-curve have one slope."""
    frames = [1, 5, 11, 16, 21, 27, 31, 36, 41]
    ob = keyed(kit, "Frames", "XYZ", frames, cyclic_motion)
    kit.add_cycles(ob)
    report = api.refine([ob], scheme=SCHEME, rounds=2, key_placement="frames",
                        interpolation="BEZIER", keep_original=False)
    assert report.ok and report.items[0].cyclic
    for attr in ("location", "scale"):
        for index in range(3):
            fc = h.item_fcurve(ob, attr, index)
            co = h.key_coords(fc)
            np.testing.assert_array_equal(co[[0, -1], 0], [1.0, 41.0])
            kp = fc.keyframe_points
            first, last = kp[0], kp[len(kp) - 1]
            right = (first.handle_right[1] - first.co[1]) / (first.handle_right[0] - 1.0)
            left = (last.co[1] - last.handle_left[1]) / (41.0 - last.handle_left[0])
            assert abs(right - left) < 1e-5, (attr, index, right, left)
