"""The operator anim.liesub_subdivide on scenes built here, checked against Blender's own
F-curve evaluation, an independent expm/logm computation (scipy) and the core."""

from __future__ import annotations

import math
import sys
from fractions import Fraction

import bpy
import helpers as h
import numpy as np
import pytest
from mathutils import Matrix

from liesub_addon import core
from liesub_addon.core.analysis import verdict

pytestmark = pytest.mark.bpy

ATOL = 2e-5  # F-curves store single precision


@pytest.fixture
def scene():
    return h.reset_scene()


def refine(**kw):
    return bpy.ops.anim.liesub_subdivide("EXEC_DEFAULT", **kw)


def keyed_object(name, mode, frames, rng, *, scale=False, max_step=0.6):
    """An object keyed at ``frames`` with location, rotation (in ``mode``) and optional scale;
    returns it and the intended rigid poses."""
    obj = h.new_object(name, mode)
    n = len(frames)
    Rs = h.random_rotations(rng, n, max_step)
    locs = np.cumsum(rng.uniform(-1.0, 1.0, size=(n, 3)), axis=0)
    rot_values = []
    for R in Rs:
        rot_values.append(h.rotation_value(R, mode, rot_values[-1] if rot_values else None))
    scales = np.exp(rng.uniform(-0.5, 0.5, size=(n, 3))) if scale else None
    h.insert_keys(obj, frames, location=locs, rotation=rot_values, scale=scales)
    return obj


def dense_frames(obj):
    return h.key_frames(obj)


# --------------------------------------------------------------------------- rotation modes
@pytest.mark.parametrize("mode", h.ROTATION_MODES)
def test_every_rotation_mode_matches_expm_logm_and_core(scene, mode):
    rng = np.random.default_rng(100 + h.ROTATION_MODES.index(mode))
    frames = [1.0, 9.0, 17.0, 25.0, 33.0]
    obj = keyed_object("Body", mode, frames, rng, scale=True)
    P0, S0 = h.evaluated_poses(obj, frames)  # the keyed poses, through mathutils
    h.select_objects([obj])

    assert refine(scheme="FOUR_POINT", rounds=2, group="SE3") == {"FINISHED"}

    times = dense_frames(obj)
    # 5 keys -> 9 -> 17, uniform spacing 8 / 2^2 = 2 frames
    np.testing.assert_allclose(times, np.arange(1.0, 33.5, 2.0))
    P, S = h.evaluated_poses(obj, times)

    expected = h.oracle(P0, "four_point", 2)
    np.testing.assert_allclose(P, expected, atol=ATOL)

    ref = core.refine_keys(frames, P0, S0, "four_point", 2, group="SE3")
    np.testing.assert_allclose(times, ref.times, atol=1e-9)
    np.testing.assert_allclose(P, ref.poses, atol=ATOL)
    np.testing.assert_allclose(S, ref.scales, rtol=ATOL)
    # the scale is refined geometrically: the linear four-point rule on log-scale
    np.testing.assert_allclose(np.log(S), h.oracle_linear(np.log(S0), "four_point", 2),
                               atol=ATOL)
    # every written curve is linear
    for fc in h.id_fcurves(obj):
        assert {k.interpolation for k in fc.keyframe_points} == {"LINEAR"}


def test_cubic_bspline_se3_against_expm_logm_three_rounds(scene):
    rng = np.random.default_rng(7)
    frames = [0.0, 8.0, 16.0, 24.0]
    obj = keyed_object("Arm", "XYZ", frames, rng)
    P0, _ = h.evaluated_poses(obj, frames)
    h.select_objects([obj])
    assert refine(scheme="CUBIC_BSPLINE", rounds=3) == {"FINISHED"}
    times = dense_frames(obj)
    assert len(times) == 2 ** 3 * (len(frames) - 1) + 1
    np.testing.assert_allclose(times, np.arange(0.0, 24.5, 1.0))
    P, _ = h.evaluated_poses(obj, times)
    np.testing.assert_allclose(P, h.oracle(P0, "cubic_bspline", 3), atol=ATOL)
    # open animation: first and last key keep their pose
    np.testing.assert_allclose(P[0], P0[0], atol=ATOL)
    np.testing.assert_allclose(P[-1], P0[-1], atol=ATOL)


def test_so3_r3_refines_rotation_and_translation_separately(scene):
    rng = np.random.default_rng(11)
    frames = [1.0, 11.0, 21.0, 31.0]
    obj = keyed_object("Sep", "QUATERNION", frames, rng)
    P0, _ = h.evaluated_poses(obj, frames)
    h.select_objects([obj])
    assert refine(scheme="CUBIC_BSPLINE", rounds=2, group="SO3_R3") == {"FINISHED"}
    times = dense_frames(obj)
    P, _ = h.evaluated_poses(obj, times)
    R = h.oracle(P0[:, :3, :3], "cubic_bspline", 2)
    t = h.oracle_linear(P0[:, :3, 3], "cubic_bspline", 2)
    np.testing.assert_allclose(P[:, :3, :3], R, atol=ATOL)
    np.testing.assert_allclose(P[:, :3, 3], t, atol=ATOL)
    # and it differs from the SE(3) result (screw motion couples the two)
    se3 = h.oracle(P0, "cubic_bspline", 2)
    assert np.max(np.abs(se3[:, :3, 3] - t)) > 1e-3


# --------------------------------------------------------------------------- pose bones
def test_only_selected_pose_bones_change(scene):
    arm = h.new_armature("Rig", ["A", "B", "C"])
    rng = np.random.default_rng(3)
    frames = [1.0, 11.0, 21.0, 31.0]
    keyed = {}
    for pb, mode in zip(arm.pose.bones, ("QUATERNION", "XYZ", "ZYX"), strict=True):
        pb.rotation_mode = mode
        Rs = h.random_rotations(rng, len(frames))
        vals = []
        for R in Rs:
            vals.append(h.rotation_value(R, mode, vals[-1] if vals else None))
        h.insert_keys(pb, frames, location=rng.uniform(-1, 1, (4, 3)), rotation=vals)
        keyed[pb.name] = h.evaluated_poses(pb, frames)[0]
    # an object-level channel of the armature must stay untouched as well
    arm.location = (0, 0, 0)
    arm.keyframe_insert("location", frame=1)
    arm.location = (1, 0, 0)
    arm.keyframe_insert("location", frame=31)
    before = h.snapshot_curves(h.id_fcurves(arm))
    h.select_bones(arm, ["A", "C"])

    assert refine(scheme="FOUR_POINT", rounds=1, keep_original=False) == {"FINISHED"}

    after = h.snapshot_curves(h.id_fcurves(arm))
    untouched = [k for k in before if '"B"' in k[0] or not k[0].startswith("pose.")]
    assert untouched
    for key in untouched:
        assert after[key] == before[key], key
    for name in ("A", "C"):
        pb = arm.pose.bones[name]
        times = h.key_frames(pb)
        np.testing.assert_allclose(times, np.arange(1.0, 31.5, 5.0))
        P, _ = h.evaluated_poses(pb, times)
        np.testing.assert_allclose(P, h.oracle(keyed[name], "four_point", 1), atol=ATOL)
    assert set(h.last_run().items) == {"Rig: A", "Rig: C"}


def test_pose_bones_of_two_armatures_in_pose_mode(scene):
    rigs = []
    for name in ("RigA", "RigB"):
        arm = h.new_armature(name, ["Bone", "Other"])
        for pb in arm.pose.bones:
            h.insert_keys(pb, [1.0, 11.0, 21.0], location=[(0, 0, 0), (1, 0, 0), (1, 1, 0)])
        bpy.ops.object.mode_set(mode="OBJECT")
        rigs.append(arm)
    h.select_objects(rigs, rigs[0])
    bpy.ops.object.mode_set(mode="POSE")
    assert all(r.mode == "POSE" for r in rigs)
    before = {r.name: h.snapshot_curves(h.id_fcurves(r)) for r in rigs}
    for r in rigs:
        h.select_bones(r, ["Bone"])
    n_actions = len(bpy.data.actions)
    assert refine(scheme="CUBIC_BSPLINE", rounds=1) == {"FINISHED"}
    assert h.last_run().items == ["RigA: Bone", "RigB: Bone"]
    assert len(bpy.data.actions) == n_actions + 2  # one kept copy per armature action
    for r in rigs:
        assert len(h.key_frames(r.pose.bones["Bone"])) == 5
        after = h.snapshot_curves(h.id_fcurves(r))
        for key, value in before[r.name].items():
            if '"Other"' in key[0]:
                assert after[key] == value


# --------------------------------------------------------------------------- cyclic
def cyclic_object(with_modifier=True):
    rng = np.random.default_rng(5)
    obj = h.new_object("Loop", "XYZ")
    frames = [1.0, 11.0, 21.0, 31.0, 41.0]
    Rs = h.random_rotations(rng, 4)
    Rs.append(Rs[0])
    locs = list(rng.uniform(-2, 2, (4, 3)))
    locs.append(locs[0])
    vals = []
    for R in Rs:
        vals.append(h.rotation_value(R, "XYZ", vals[-1] if vals else None))
    vals[-1] = vals[0]
    h.insert_keys(obj, frames, location=locs, rotation=vals)
    if with_modifier:
        for fc in h.id_fcurves(obj):
            fc.modifiers.new("CYCLES")
    return obj, frames


@pytest.mark.parametrize("cyclic, modifier", [("AUTO", True), ("ON", False)])
def test_cyclic_animation_stays_seamless(scene, cyclic, modifier):
    obj, frames = cyclic_object(with_modifier=modifier)
    P0, _ = h.evaluated_poses(obj, frames[:-1])
    h.select_objects([obj])
    assert refine(scheme="CUBIC_BSPLINE", rounds=2, cyclic=cyclic) == {"FINISHED"}
    times = dense_frames(obj)
    # 4 distinct keys -> 16 per period, plus the closing key one period after the first
    assert len(times) == 4 * 2 ** 2 + 1
    assert times[-1] - times[0] == pytest.approx(40.0)
    P, _ = h.evaluated_poses(obj, times)
    np.testing.assert_allclose(P[-1], P[0], atol=ATOL)
    expected = h.oracle(P0, "cubic_bspline", 2, closed=True)
    np.testing.assert_allclose(P[:-1], expected, atol=ATOL)
    np.testing.assert_allclose(
        times[:-1], h.linear_times(frames[:-1], "cubic_bspline", 2, closed=True, period=40.0),
        atol=1e-6,
    )
    for fc in h.id_fcurves(obj):
        assert [m.type for m in fc.modifiers] == (["CYCLES"] if modifier else [])


def test_cyclic_off_treats_a_looping_animation_as_open(scene):
    obj, frames = cyclic_object(with_modifier=True)
    P0, _ = h.evaluated_poses(obj, frames)
    h.select_objects([obj])
    assert refine(scheme="CUBIC_BSPLINE", rounds=1, cyclic="OFF") == {"FINISHED"}
    times = dense_frames(obj)
    assert len(times) == 2 * len(frames) - 1
    P, _ = h.evaluated_poses(obj, times)
    np.testing.assert_allclose(P, h.oracle(P0, "cubic_bspline", 1), atol=ATOL)


# --------------------------------------------------------------------------- spins
def spin_object(mode="XYZ"):
    obj = h.new_object("Prop", mode)
    h.insert_keys(
        obj,
        [1.0, 21.0, 41.0],
        rotation=[(0.0, 0.0, 0.0), (0.0, 0.0, 2 * math.pi), (0.0, 0.0, 4 * math.pi)],
    )
    return obj


def test_euler_spin_stays_a_spin(scene):
    obj = spin_object()
    h.select_objects([obj])
    assert refine(scheme="CUBIC_BSPLINE", rounds=2) == {"FINISHED"}
    fc = h.fcurve(obj, "rotation_euler", 2)
    co = h.key_coords(fc)
    # a uniform spin (one full turn per 20 frames) is reproduced exactly, keys keep growing
    np.testing.assert_allclose(co[:, 1], 2 * math.pi * (co[:, 0] - 1.0) / 20.0, atol=1e-4)
    assert np.all(np.diff(co[:, 1]) > 0)
    # x and y were keyed at 0: still 0
    for j in (0, 1):
        np.testing.assert_allclose(h.key_coords(h.fcurve(obj, "rotation_euler", j))[:, 1], 0.0,
                                   atol=1e-6)


def test_shortest_rotation_path_takes_the_short_way(scene):
    obj = spin_object()
    h.select_objects([obj])
    # The keys are one pose the short way: a hold, unless keep_holds is off.
    assert refine(scheme="CUBIC_BSPLINE", rounds=2, rotation_path="SHORTEST",
                  keep_holds=False) == {"FINISHED"}
    co = h.key_coords(h.fcurve(obj, "rotation_euler", 2))
    assert len(co) == 9
    # every key is the same orientation: no turn at all
    P, _ = h.evaluated_poses(obj, co[:, 0])
    np.testing.assert_allclose(P[:, :3, :3], np.broadcast_to(np.eye(3), (9, 3, 3)), atol=1e-5)


def test_quaternion_half_turn_steps_follow_the_played_motion(scene):
    # (1,0,0,0) -> (0,0,0,1) -> (-1,0,0,0): Blender plays a full turn about +z; each step is
    # exactly 180 degrees, where the logarithm alone cannot choose the direction.
    obj = h.new_object("Quat", "QUATERNION")
    h.insert_keys(obj, [1.0, 11.0, 21.0],
                  rotation=[(1, 0, 0, 0), (0, 0, 0, 1), (-1, 0, 0, 0)], interpolation="LINEAR")
    h.select_objects([obj])
    # As poses (AUTO) the two half turns have no direction; KEYED follows the played one.
    assert refine(scheme="FOUR_POINT", rounds=2, rotation_path="KEYED") == {"FINISHED"}
    times = dense_frames(obj)
    P, _ = h.evaluated_poses(obj, times)
    for t, M in zip(times, P, strict=True):
        angle = math.pi * (t - 1.0) / 10.0
        np.testing.assert_allclose(M[:3, :3], np.array(Matrix.Rotation(angle, 3, "Z")),
                                   atol=1e-5)
    # written quaternions are sign-continuous (x and y stay 0: static, their keys are kept)
    assert len(h.key_coords(h.fcurve(obj, "rotation_quaternion", 1))) == 3
    q = np.stack([[h.fcurve(obj, "rotation_quaternion", j).evaluate(t) for j in range(4)]
                  for t in times])
    assert np.all(np.sum(q[1:] * q[:-1], axis=1) > 0)


# --------------------------------------------------------------------------- times, scale
def test_uneven_key_times_follow_the_linear_rule(scene):
    rng = np.random.default_rng(9)
    frames = [1.0, 3.0, 10.0, 30.0, 33.0]
    obj = keyed_object("Uneven", "XYZ", frames, rng)
    h.select_objects([obj])
    assert refine(scheme="CUBIC_BSPLINE", rounds=2) == {"FINISHED"}
    times = dense_frames(obj)
    np.testing.assert_allclose(times, h.linear_times(frames, "cubic_bspline", 2), atol=1e-6)
    assert times[0] == 1.0 and times[-1] == 33.0
    assert not any("monotone" in n for n in h.last_run().notes)


def test_very_uneven_times_use_the_monotone_fallback(scene):
    rng = np.random.default_rng(10)
    frames = [1.0, 2.0, 101.0, 102.0]
    obj = keyed_object("Jumpy", "XYZ", frames, rng)
    P0, _ = h.evaluated_poses(obj, frames)
    # the four-point rule would put the first new key before frame 1
    assert h.linear_times(frames, "four_point", 1)[1] < 1.0
    h.select_objects([obj])
    assert refine(scheme="FOUR_POINT", rounds=1) == {"FINISHED"}
    times = dense_frames(obj)
    assert np.all(np.diff(times) > 0)
    assert times[0] == 1.0 and times[-1] == 102.0
    assert any("monotone" in n and "Jumpy" in n for n in h.last_run().notes)
    assert "monotone" in h.last_run().message
    # the interpolatory scheme still keeps the keyed poses at their frames
    P, _ = h.evaluated_poses(obj, frames)
    np.testing.assert_allclose(P, P0, atol=ATOL)


def test_scale_is_refined_geometrically(scene):
    obj = h.new_object("Grow", "XYZ")
    h.insert_keys(obj, [1.0, 11.0, 21.0],
                  scale=[(1.0, 1.0, 1.0), (4.0, 4.0, 4.0), (16.0, 16.0, 16.0)])
    h.select_objects([obj])
    assert refine(scheme="FOUR_POINT", rounds=1) == {"FINISHED"}
    for j in range(3):
        co = h.key_coords(h.fcurve(obj, "scale", j))
        np.testing.assert_allclose(co[:, 0], [1, 6, 11, 16, 21])
        np.testing.assert_allclose(co[:, 1], [1, 2, 4, 8, 16], rtol=1e-6)
    # only scale was keyed: location and rotation stay unkeyed
    assert h.fcurve(obj, "location", 0) is None
    assert h.fcurve(obj, "rotation_euler", 0) is None


def test_frames_placement_puts_keys_on_whole_frames(scene):
    rng = np.random.default_rng(12)
    frames = [1.0, 4.0, 10.0, 13.0]
    obj = keyed_object("Frames", "YZX", frames, rng)
    P0, _ = h.evaluated_poses(obj, frames)
    h.select_objects([obj])
    assert refine(scheme="SIX_POINT", rounds=3, key_placement="FRAMES") == {"FINISHED"}
    for fc in h.id_fcurves(obj):
        np.testing.assert_array_equal(h.key_coords(fc)[:, 0], np.arange(1.0, 14.0))
    # interpolatory scheme: the keys are still hit at their frames
    P, _ = h.evaluated_poses(obj, frames)
    np.testing.assert_allclose(P, P0, atol=ATOL)


# --------------------------------------------------------------------------- unkeyed
def test_unkeyed_location_stays_static_and_unkeyed(scene):
    obj = h.new_object("Turn", "XYZ", location=(1.0, 2.0, 3.0))
    h.insert_keys(obj, [1.0, 11.0, 21.0, 31.0],
                  rotation=[(0, 0, 0), (0.5, 0.1, 0), (0.9, 0.4, 0.2), (1.2, 0.3, 0.5)])
    h.select_objects([obj])
    assert refine(scheme="CUBIC_BSPLINE", rounds=2) == {"FINISHED"}
    assert all(h.fcurve(obj, "location", j) is None for j in range(3))
    assert all(h.fcurve(obj, "scale", j) is None for j in range(3))
    assert len(h.key_coords(h.fcurve(obj, "rotation_euler", 0))) == 13
    for frame in (1, 4, 17, 31):
        bpy.context.scene.frame_set(frame)
        assert tuple(obj.location) == pytest.approx((1.0, 2.0, 3.0), abs=1e-7)


def test_partly_keyed_location_uses_so3_r3_and_keeps_the_rest(scene):
    obj = h.new_object("Slide", "XYZ", location=(0.0, 5.0, -2.0))
    frames = [1.0, 11.0, 21.0, 31.0]
    xs = [0.0, 1.0, 3.0, 4.0]
    rot = [(0, 0, 0), (0, 0, 0.6), (0, 0, 1.4), (0, 0, 1.8)]
    for f, x, r in zip(frames, xs, rot, strict=True):
        obj.location.x = x
        obj.keyframe_insert("location", index=0, frame=f)
        obj.rotation_euler = r
        obj.keyframe_insert("rotation_euler", frame=f)
    P0, _ = h.evaluated_poses(obj, frames)
    h.select_objects([obj])
    assert refine(scheme="FOUR_POINT", rounds=1, group="SE3") == {"FINISHED"}
    assert h.fcurve(obj, "location", 1) is None and h.fcurve(obj, "location", 2) is None
    assert any("Slide" in n and "partly keyed" in n for n in h.last_run().notes)
    co = h.key_coords(h.fcurve(obj, "location", 0))
    np.testing.assert_allclose(co[:, 1], h.oracle_linear(np.array(xs)[:, None],
                                                         "four_point", 1)[:, 0], atol=1e-6)
    times = co[:, 0]
    P, _ = h.evaluated_poses(obj, times)
    np.testing.assert_allclose(P[:, :3, :3], h.oracle(P0[:, :3, :3], "four_point", 1),
                               atol=ATOL)
    np.testing.assert_allclose(P[:, 1:3, 3], np.broadcast_to([5.0, -2.0], (len(times), 2)))


# --------------------------------------------------------------------------- bad inputs
def _two_objects():
    rng = np.random.default_rng(21)
    good = keyed_object("Good", "XYZ", [1.0, 11.0, 21.0], rng, scale=True)
    bad = keyed_object("Bad", "QUATERNION", [1.0, 11.0, 21.0], rng, scale=True)
    return good, bad


def _assert_cancelled_unchanged(objs, match):
    before = [h.snapshot(o) for o in objs]
    h.select_objects(objs)
    with pytest.raises(RuntimeError, match=match):
        refine(scheme="CUBIC_BSPLINE", rounds=2)
    assert [h.snapshot(o) for o in objs] == before


def test_nan_key_cancels_and_changes_nothing(scene):
    good, bad = _two_objects()
    h.fcurve(bad, "location", 1).keyframe_points[1].co.y = float("nan")
    _assert_cancelled_unchanged([good, bad], "Bad")


def test_negative_scale_cancels_and_changes_nothing(scene):
    good, bad = _two_objects()
    h.fcurve(bad, "scale", 2).keyframe_points[2].co.y = -1.0
    _assert_cancelled_unchanged([good, bad], "Bad")


def test_zero_scale_cancels_and_changes_nothing(scene):
    good, bad = _two_objects()
    h.fcurve(bad, "scale", 0).keyframe_points[0].co.y = 0.0
    _assert_cancelled_unchanged([good, bad], "Bad")


def test_linked_object_cancels_and_changes_nothing(scene, tmp_path):
    rng = np.random.default_rng(22)
    keyed_object("Linked", "XYZ", [1.0, 11.0, 21.0], rng)
    lib_path = tmp_path / "library.blend"
    bpy.data.libraries.write(str(lib_path), {bpy.data.objects["Linked"]})
    h.reset_scene()
    good = keyed_object("Good", "XYZ", [1.0, 11.0, 21.0], rng)
    with bpy.data.libraries.load(str(lib_path), link=True) as (src, dst):
        dst.objects = ["Linked"]
    linked = dst.objects[0]
    assert linked.library is not None
    bpy.context.scene.collection.objects.link(linked)
    _assert_cancelled_unchanged([good, linked], "Linked")


def test_too_few_keys_is_skipped_with_a_warning(scene):
    rng = np.random.default_rng(23)
    good = keyed_object("Good", "XYZ", [1.0, 11.0, 21.0], rng)
    lonely = keyed_object("Lonely", "XYZ", [5.0], rng)
    before = h.snapshot(lonely)
    h.select_objects([good, lonely])
    assert refine(scheme="CUBIC_BSPLINE", rounds=1) == {"FINISHED"}
    assert h.snapshot(lonely)["curves"] == before["curves"]
    assert len(h.key_frames(good)) == 5
    run = h.last_run()
    assert run.items == ["Good"]
    assert any("Lonely" in s for s in run.skipped)


def test_only_items_with_too_few_keys_cancels(scene):
    rng = np.random.default_rng(24)
    lonely = keyed_object("Lonely", "XYZ", [5.0], rng)
    h.select_objects([lonely])
    assert refine() == {"CANCELLED"}


def test_nothing_selected_is_a_clear_error(scene):
    h.new_object("Idle", "XYZ")
    h.select_objects([])
    with pytest.raises(RuntimeError, match="Nothing selected"):
        refine()


# --------------------------------------------------------------------------- keep original
def test_keep_original_keeps_a_copy_of_the_action(scene):
    rng = np.random.default_rng(31)
    obj = keyed_object("Keep", "XYZ", [1.0, 11.0, 21.0], rng, scale=True)
    action = obj.animation_data.action
    original = h.snapshot_curves(h.id_fcurves(obj))
    names_before = {a.name for a in bpy.data.actions}
    h.select_objects([obj])
    assert refine(rounds=2, keep_original=True) == {"FINISHED"}
    new = [a for a in bpy.data.actions if a.name not in names_before]
    assert len(new) == 1
    copy = new[0] if obj.animation_data.action == action else action
    assert copy.use_fake_user
    assert copy != obj.animation_data.action
    assert h.snapshot_curves(h.action_fcurves(copy)) == original
    # the object's own action holds the dense keys
    assert len(h.key_frames(obj)) == 9


def test_no_keep_original_makes_no_copy(scene):
    rng = np.random.default_rng(32)
    obj = keyed_object("NoKeep", "XYZ", [1.0, 11.0, 21.0], rng)
    n = len(bpy.data.actions)
    h.select_objects([obj])
    assert refine(rounds=1, keep_original=False) == {"FINISHED"}
    assert len(bpy.data.actions) == n


def test_bones_of_one_armature_share_one_copy(scene):
    arm = h.new_armature("Rig", ["A", "B"])
    for pb in arm.pose.bones:
        h.insert_keys(pb, [1.0, 11.0, 21.0],
                      location=[(0, 0, 0), (1, 0, 0), (1, 1, 0)])
    original = h.snapshot_curves(h.id_fcurves(arm))
    n = len(bpy.data.actions)
    h.select_bones(arm, ["A", "B"])
    assert refine(rounds=1, keep_original=True) == {"FINISHED"}
    assert len(bpy.data.actions) == n + 1
    copy = next(a for a in bpy.data.actions if a != arm.animation_data.action)
    assert h.snapshot_curves(h.action_fcurves(copy)) == original


# --------------------------------------------------------------------------- operator
def test_operator_registers_with_undo_and_a_redo_panel(scene):
    op = bpy.types.ANIM_OT_liesub_subdivide
    assert {"REGISTER", "UNDO"} <= set(op.bl_options)
    assert callable(getattr(op, "draw", None))
    rng = np.random.default_rng(41)
    obj = keyed_object("Undo", "XYZ", [1.0, 11.0, 21.0], rng)
    h.select_objects([obj])
    bpy.ops.ed.undo_push(message="before refine")
    assert refine(rounds=1) == {"FINISHED"}
    assert len(h.key_frames(obj)) == 5


def test_properties_and_defaults():
    h.ensure_registered()
    props = bpy.ops.anim.liesub_subdivide.get_rna_type().properties
    assert {i.identifier for i in props["scheme"].enum_items} == {
        "CUBIC_BSPLINE", "BSPLINE", "CHAIKIN", "FOUR_POINT", "DFH", "SIX_POINT"}
    assert props["rounds"].default == 3
    assert (props["rounds"].hard_min, props["rounds"].hard_max) == (1, 8)
    assert props["group"].default == "SE3"
    assert {i.identifier for i in props["group"].enum_items} == {"SE3", "SO3_R3"}
    assert {i.identifier for i in props["cyclic"].enum_items} == {"AUTO", "ON", "OFF"}
    assert {i.identifier for i in props["key_placement"].enum_items} == {"SUBDIVISION",
                                                                         "FRAMES"}
    assert props["keep_original"].default is True
    assert props["rotation_path"].default == "AUTO"
    assert [i.identifier for i in props["rotation_path"].enum_items] == ["AUTO", "KEYED",
                                                                        "SHORTEST"]


def test_runs_in_pose_mode_poll_refuses_edit_mode(scene):
    arm = h.new_armature("Rig", ["A"])
    bpy.ops.object.mode_set(mode="EDIT")
    assert not bpy.ops.anim.liesub_subdivide.poll()
    bpy.ops.object.mode_set(mode="POSE")
    assert bpy.ops.anim.liesub_subdivide.poll()
    assert arm.mode == "POSE"


@pytest.mark.parametrize(
    "scheme, kw, label",
    [
        ("FOUR_POINT", {}, "four_point (w = 1/16)"),
        ("FOUR_POINT", {"tension": 0.05}, "four_point (w = 1/20)"),
        ("DFH", {}, "dfh (w = 1/128)"),
        ("DFH", {"tension": 0.01}, "dfh (w = 1/100)"),
        ("BSPLINE", {"degree": 5}, "bspline (degree 5)"),
        ("SIX_POINT", {}, "six_point"),
        ("CHAIKIN", {}, "chaikin"),
    ],
)
def test_report_names_the_scheme_and_its_theorem5_verdict(scene, scheme, kw, label):
    rng = np.random.default_rng(51)
    obj = keyed_object("Rep", "XYZ", [1.0, 11.0, 21.0, 31.0], rng)
    h.select_objects([obj])
    assert refine(scheme=scheme, rounds=1, **kw) == {"FINISHED"}
    msg = h.last_run().message
    assert msg.startswith("Refined 1 item, ")
    assert f"; {label} " in msg
    steps = sys.modules[h.operators_module().__package__.rpartition(".")[0] + ".refine.plan"]
    w = kw.get("tension")
    s = steps.make_scheme(scheme, kw.get("degree", 3),
                          None if w is None else Fraction(str(w)))
    assert msg.split(f"{label} ", 1)[1].startswith(verdict(s))
    n_keys = sum(len(fc.keyframe_points) for fc in h.id_fcurves(obj))
    assert f"{n_keys} keys written" in msg


def test_cubic_report_says_c2(scene):
    rng = np.random.default_rng(52)
    obj = keyed_object("C2", "XYZ", [1.0, 11.0, 21.0], rng)
    h.select_objects([obj])
    refine(scheme="CUBIC_BSPLINE", rounds=1)
    assert "cubic_bspline C2 for dense keys (Theorem 5, k = 1)" in h.last_run().message


def test_dual_scheme_chaikin_and_dfh_keep_the_ends(scene):
    rng = np.random.default_rng(53)
    frames = [1.0, 11.0, 21.0, 31.0]
    obj = keyed_object("Dual", "QUATERNION", frames, rng)
    P0, _ = h.evaluated_poses(obj, frames)
    h.select_objects([obj])
    assert refine(scheme="DFH", rounds=2) == {"FINISHED"}
    times = dense_frames(obj)
    # dual: 2n points per round
    assert len(times) == 2 * (2 * len(frames))
    P, _ = h.evaluated_poses(obj, times[[0, -1]])
    np.testing.assert_allclose(P, P0[[0, -1]], atol=ATOL)
    assert times[0] == 1.0 and times[-1] == 31.0


def test_full_turns_with_sideways_travel_fall_back_to_so3_r3(scene):
    # A propeller keyed at 0, 360 and 720 degrees while it travels along x: no screw motion
    # turns a whole turn and moves sideways, so SE(3) gives way to SO(3) x R3 for this item.
    obj = h.new_object("Prop", "XYZ")
    h.insert_keys(
        obj,
        [1.0, 21.0, 41.0],
        location=[(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (2.0, 0.0, 0.0)],
        rotation=[(0.0, 0.0, 0.0), (0.0, 0.0, 2 * math.pi), (0.0, 0.0, 4 * math.pi)],
        interpolation="LINEAR",
    )
    h.select_objects([obj])
    assert refine(scheme="CUBIC_BSPLINE", rounds=2, group="SE3") == {"FINISHED"}
    assert "sideways travel" in h.last_run().message
    x = h.key_coords(h.fcurve(obj, "location", 0))
    z = h.key_coords(h.fcurve(obj, "rotation_euler", 2))
    # linear data stay linear under the rule: x and the spin angle grow uniformly
    np.testing.assert_allclose(x[:, 1], (x[:, 0] - 1.0) / 20.0, atol=1e-5)
    np.testing.assert_allclose(z[:, 1], 2 * math.pi * (z[:, 0] - 1.0) / 20.0, atol=1e-4)


def test_a_bad_item_in_a_batch_is_named_with_the_core_message(scene):
    # refine_batch turns the core's KeysError into the item's label and the bare message.
    from types import SimpleNamespace

    ops = sys.modules[h.operators_module().__package__.rpartition(".")[0] + ".refine.plan"]
    options = ops.Options(scheme="CUBIC_BSPLINE", rounds=1)
    poses = np.tile(np.eye(4), (4, 1, 1))

    def item(label, times):
        keys = SimpleNamespace(label=label, times=np.array(times, dtype=np.float64),
                               poses=poses, scales=np.ones((4, 3)), cyclic=False, period=None)
        return ops.Entry(keys, "SE3", None, None)

    batch = [item("Good", [1, 2, 3, 4]), item("Bad", [1, 3, 3, 4]), item("Also", [1, 2, 5, 6])]
    with pytest.raises(ops.PlanError) as info:
        ops.refine_batch(batch, options, options.core_scheme())
    assert str(info.value) == "Bad: key times must increase: times[2] = 3.0 <= 3.0"
    plans = ops.refine_batch([batch[0], batch[2]], options, options.core_scheme())
    assert [p.keys.label for p in plans] == ["Good", "Also"]
