"""Writing dense keys (blender/write.py), read back from the F-curves and played by
Blender."""

from __future__ import annotations

import math

import bpy
import numpy as np
import pytest
from channel_checks import (
    EULER_ORDERS,
    F32,
    ROTATION_MODES,
    SLOTTED,
    evaluated,
    random_values,
    rot_attr,
    rotation_angle,
)
from mathutils import Euler, Quaternion
from scipy.spatial.transform import Rotation

from liesub_addon.blender.items import ChannelError
from liesub_addon.blender.read.keys import ItemKeys, read_item
from liesub_addon.blender.write.keys import ChannelWrites, plan_writes, write_item, write_items
from liesub_addon.core import conversions as conv

pytestmark = pytest.mark.bpy


# ----------------------------------------------------------------------------- writing


def _dense_rotations(mode, n, turns=0.3):
    t = np.linspace(0, 1, n)
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    rot = Rotation.from_rotvec(np.outer(2 * np.pi * turns * t, axis))
    return rot.as_matrix()


@pytest.mark.parametrize("mode", ROTATION_MODES)
def test_round_trip_read_write_read(kit, mode):
    rng = np.random.default_rng(20)
    ob = kit.empty("RT", mode)
    frames = [1.0, 3.0, 8.0, 9.0, 20.0]
    kit.key(ob, frames, location=[tuple(rng.normal(size=3)) for _ in frames],
            rotation=random_values(mode, rng, 5, 0.4),
            scale=[tuple(rng.uniform(0.5, 2, 3)) for _ in frames])
    first = read_item(ob)
    n = write_item(first, first.times, first.poses, first.scales, keep_original=False)
    assert n == 5 * (6 + len(first.keyed["rotation"]))
    again = read_item(ob)
    np.testing.assert_array_equal(again.times, first.times)
    np.testing.assert_allclose(again.poses, first.poses, atol=5e-6)
    np.testing.assert_allclose(again.scales, first.scales, rtol=5e-6)
    # Written values stay the channel values of the first key's representation.
    attr = rot_attr(mode)
    v0 = [kit.fcurve(ob, attr, i).keyframe_points[0].co[1] for i in range(len(first.keyed[
        "rotation"]))]
    if mode == "QUATERNION":
        q = np.array(first.rotation_values[0])
        np.testing.assert_allclose(v0, q / np.linalg.norm(q), atol=F32)
    elif mode == "AXIS_ANGLE":
        a = np.array(first.rotation_values[0])
        np.testing.assert_allclose(v0, [a[0], *(a[1:] / np.linalg.norm(a[1:]))], atol=F32)
    else:
        np.testing.assert_allclose(v0, first.rotation_values[0], atol=F32)
    for fc in kit.curves(ob):
        ipo = [k.interpolation for k in fc.keyframe_points]
        assert set(ipo) == {"LINEAR"}


@pytest.mark.parametrize("mode", ROTATION_MODES)
def test_write_dense_keys_play_back_exactly(kit, mode):
    ob = kit.empty("Dense", mode)
    kit.key(ob, [1, 30], location=[(0, 0, 0), (1, 2, 3)], rotation=random_values(
        mode, np.random.default_rng(3), 2, 0.2), scale=[(1, 1, 1), (2, 2, 2)])
    keys = read_item(ob)
    n = 117
    times = np.linspace(1, 30, n)
    r = _dense_rotations(mode, n, turns=2.3)          # 2.3 turns: a spin
    loc = np.column_stack([np.sin(times), np.cos(times), times / 10])
    poses = conv.compose_rigid(loc, r)
    scales = np.column_stack([1 + times / 30, 2 - times / 30, np.full(n, 1.5)])
    written = write_item(keys, times, poses, scales, keep_original=False)
    assert written == n * (6 + conv.rotation_size(mode))
    played, pscales = kit.played(ob, times)
    assert rotation_angle(played[:, :3, :3], r).max() < 2e-6
    np.testing.assert_allclose(played[:, :3, 3], loc, atol=2e-6)
    np.testing.assert_allclose(pscales, scales, rtol=2e-6)
    # Between the written keys Blender interpolates linearly: check the midpoints too.
    mids = 0.5 * (times[1:] + times[:-1])
    pm, _ = kit.played(ob, mids)
    assert rotation_angle(pm[:, :3, :3], r[:-1]).max() < 0.2     # no long-way detour
    # Continuity of the written channel values: the spin keeps growing.
    vals = np.array([[k.co[1] for k in kit.fcurve(ob, rot_attr(mode), i).keyframe_points]
                     for i in range(conv.rotation_size(mode))]).T
    if mode == "QUATERNION":
        assert np.all(np.sum(vals[1:] * vals[:-1], axis=1) > 0)
    elif mode == "AXIS_ANGLE":
        assert vals[-1, 0] - vals[0, 0] == pytest.approx(2 * np.pi * 2.3, abs=1e-4)
    else:
        assert np.abs(np.diff(vals, axis=0)).max() < 1.0


def test_euler_spin_written_from_samples_keeps_turning(kit):
    ob = kit.empty("Spin", "XYZ")
    kit.key(ob, [1, 11], rotation=[(0, 0, 0), (0, 0, 4 * math.pi)], interpolation="LINEAR")
    keys = read_item(ob)
    s = keys.segment_samples
    assert s is not None
    times = np.linspace(1, 11, s.shape[1])
    write_item(keys, times, s[0], np.ones((len(times), 3)), keep_original=False)
    z = kit.coords(kit.fcurve(ob, "rotation_euler", 2))[:, 1]
    np.testing.assert_allclose(z, np.linspace(0, 4 * math.pi, len(times)), atol=1e-5)


def test_write_only_keyed_components_and_keep_everything_else(kit):
    ob = kit.empty("Keep", "XYZ", location=(0, 5, 6))
    kit.key(ob, [1, 5, 9], location={0: [0.0, 1.0, 2.0]}, rotation={2: [0.0, 0.3, 0.6]})
    # Other animation on the same action: a non-transform channel, a modifier, a driver.
    ob["weight"] = 1.0
    ob.keyframe_insert('["weight"]', frame=3)
    ob["weight"] = 4.0
    ob.keyframe_insert('["weight"]', frame=7)
    kit.add_cycles(ob)
    drv = ob.driver_add("hide_render").driver
    drv.expression = "0"
    track = ob.animation_data.nla_tracks.new()
    track.name = "Extra"
    weight_before = kit.coords(kit.fcurve(ob, '["weight"]', 0)).tolist()
    keys = read_item(ob)
    assert keys.cyclic                                   # Cycles on the transform curves
    times = np.linspace(1, 9, 9)[:-1]
    poses = np.tile(keys.poses[0], (len(times), 1, 1))
    poses[:, 0, 3] = np.linspace(0, 2, 9)[:-1]
    write_item(keys, times, poses, np.ones((len(times), 3)), keep_original=False)
    paths = {(fc.data_path, fc.array_index) for fc in kit.all_fcurves(ob)}
    assert ("location", 1) not in paths and ("rotation_euler", 0) not in paths
    assert ("scale", 0) not in paths
    assert len(kit.fcurve(ob, "location", 0).keyframe_points) == 8
    assert kit.coords(kit.fcurve(ob, '["weight"]', 0)).tolist() == weight_before
    for path, idx in (("location", 0), ("rotation_euler", 2)):
        assert [m.type for m in kit.fcurve(ob, path, idx).modifiers] == ["CYCLES"]
    assert len(ob.animation_data.drivers) == 1
    assert [t.name for t in ob.animation_data.nla_tracks] == ["Extra"]


def test_keep_original_copies_the_action_once(kit):
    ob = kit.empty("Orig")
    kit.key(ob, [1, 4, 9], location=[(0, 0, 0), (1, 0, 0), (3, 0, 0)])
    before = kit.coords(kit.fcurve(ob, "location", 0)).tolist()
    keys = read_item(ob)
    times = np.linspace(1, 9, 17)
    poses = np.tile(np.eye(4), (17, 1, 1))
    poses[:, 0, 3] = np.interp(times, [1, 4, 9], [0, 1, 3])
    backups = {}
    write_item(keys, times, poses, np.ones((17, 3)), backups=backups)
    write_item(keys, times, poses, np.ones((17, 3)), backups=backups)
    names = sorted(a.name for a in bpy.data.actions)
    assert names == ["OrigAction", "OrigAction.liesub_orig"]
    copy = bpy.data.actions["OrigAction.liesub_orig"]
    assert copy.use_fake_user and ob.animation_data.action.name == "OrigAction"
    if SLOTTED:
        slot = copy.slots[0]
        bag = copy.layers[0].strips[0].channelbag(slot)
        fc = [f for f in bag.fcurves if f.data_path == "location" and f.array_index == 0][0]
    else:
        fc = copy.fcurves.find("location", index=0)
    assert kit.coords(fc).tolist() == before
    assert len(kit.fcurve(ob, "location", 0).keyframe_points) == 17
    write_item(keys, times, poses, np.ones((17, 3)), keep_original=False)
    assert len(bpy.data.actions) == 2


def test_pose_bones_write_only_their_curves(kit):
    arm = kit.armature("Rig")
    a, b = arm.pose.bones["Arm"], arm.pose.bones['Hand "L"']
    b.rotation_mode = "QUATERNION"
    kit.key(a, [1, 9], rotation=[(1, 0, 0, 0), tuple(Quaternion((1, 0, 0), 0.5))])
    kit.key(b, [1, 9], rotation=[(1, 0, 0, 0), tuple(Quaternion((0, 1, 0), 0.8))],
            location=[(0, 0, 0), (0, 1, 0)])
    a_before = {k: v for k, v in kit.snapshot(arm).items()
                if isinstance(k, tuple) and '"Arm"' in k[0]}
    keys = read_item(b)
    times = np.linspace(1, 9, 5)
    r = Rotation.from_rotvec(np.outer(np.linspace(0, 0.8, 5), [0, 1, 0])).as_matrix()
    poses = conv.compose_rigid(np.outer(np.linspace(0, 1, 5), [0, 1, 0]), r)
    write_item(keys, times, poses, np.ones((5, 3)), keep_original=False)
    a_after = {k: v for k, v in kit.snapshot(arm).items()
               if isinstance(k, tuple) and '"Arm"' in k[0]}
    assert a_after == a_before
    fc = kit.fcurve(b, "rotation_quaternion", 2)
    assert fc.data_path == 'pose.bones["Hand \\"L\\""].rotation_quaternion'
    assert len(fc.keyframe_points) == 5
    played, _ = kit.played(b, times)
    assert rotation_angle(played[:, :3, :3], r).max() < 2e-6


def test_objects_sharing_an_action_keep_each_other(kit):
    a = kit.empty("A")
    b = kit.empty("B")
    kit.key(a, [1, 9], location=[(0, 0, 0), (4, 0, 0)])
    if SLOTTED:
        # B on another slot of A's action.
        b.animation_data_create()
        b.animation_data.action = a.animation_data.action
    kit.key(b, [2, 6], rotation=[(0, 0, 0), (0, 0, 1)])
    if SLOTTED:
        act = a.animation_data.action
        assert b.animation_data.action == act and len(act.slots) == 2
    b_before = kit.snapshot(b)
    keys = read_item(a)
    np.testing.assert_array_equal(keys.times, [1, 9])   # B's keys are not A's
    times = np.linspace(1, 9, 9)
    poses = np.tile(np.eye(4), (9, 1, 1))
    poses[:, 0, 3] = np.linspace(0, 4, 9)
    write_items([(keys, times, poses, np.ones((9, 3)))])
    after = kit.snapshot(b)
    assert {k: v for k, v in after.items() if isinstance(k, tuple)} == \
        {k: v for k, v in b_before.items() if isinstance(k, tuple)}
    assert len(kit.fcurve(a, "location", 0).keyframe_points) == 9
    played, _ = kit.played(b, [2, 6])
    np.testing.assert_allclose(played[1, :3, :3], np.array(Euler((0, 0, 1)).to_matrix()),
                               atol=1e-6)


@pytest.mark.parametrize("existing_action", [False, True])
def test_write_object_without_keys_creates_action_and_slot(kit, existing_action):
    ob = kit.empty("Fresh", "ZYX")
    if existing_action:
        ob.animation_data_create()
        ob.animation_data.action = bpy.data.actions.new("Given")
    times = np.array([1.0, 2.0, 4.0, 8.0])
    r = _dense_rotations("ZYX", 4, 0.4)
    poses = conv.compose_rigid(np.outer(times, [1, 0, 0]), r)
    keys = ItemKeys(
        item=ob, label="Fresh", times=times, poses=poses, scales=np.ones((4, 3)),
        segment_samples=None, cyclic=False, period=None, rotation_mode="ZYX",
        keyed={"location": (True, True, True), "rotation": (True, True, True),
               "scale": (False, False, False)})
    assert write_item(keys, times, poses, np.ones((4, 3))) == 24
    ad = ob.animation_data
    assert ad.action is not None
    if existing_action:
        assert ad.action.name == "Given"
    if SLOTTED:
        assert ad.action_slot is not None and ad.action_slot.target_id_type == "OBJECT"
    back = read_item(ob)
    np.testing.assert_array_equal(back.times, times)
    np.testing.assert_allclose(back.poses, poses, atol=5e-6)
    played, _ = kit.played(ob, times)
    np.testing.assert_allclose(played, poses, atol=5e-6)
    groups = {fc.group.name for fc in kit.all_fcurves(ob) if fc.group is not None}
    assert groups <= {"Object Transforms"}


@pytest.mark.parametrize("bad", ["nan_pose", "times", "scale", "shape"])
def test_write_rejects_bad_output_and_changes_nothing(kit, bad):
    ob = kit.empty("Strict")
    kit.key(ob, [1, 5], location=[(0, 0, 0), (1, 0, 0)], scale=[(1, 1, 1), (2, 2, 2)])
    keys = read_item(ob)
    times = np.array([1.0, 3.0, 5.0])
    poses = np.tile(np.eye(4), (3, 1, 1))
    scales = np.ones((3, 3))
    if bad == "nan_pose":
        poses[1, 0, 3] = np.nan
    elif bad == "times":
        times = np.array([1.0, 3.0, 3.0])
    elif bad == "scale":
        scales[2, 1] = 0.0
    else:
        poses = poses[:2]
    before = kit.snapshot(ob)
    with pytest.raises(ChannelError, match="^Strict: "):
        write_item(keys, times, poses, scales)
    assert kit.snapshot(ob) == before
    with pytest.raises(ChannelError):
        write_items([(keys, np.array([1.0, 5.0]), np.tile(np.eye(4), (2, 1, 1)),
                               np.ones((2, 3))), (keys, times, poses, scales)])
    assert kit.snapshot(ob) == before


# ---------------------------------------------------------- writing many items at once


def _rotation_sequence(rng, n, kind, mode):
    if kind == "spin":
        ang = np.linspace(0, rng.uniform(5, 20), n)
        axis = rng.normal(size=3)
        return Rotation.from_rotvec(np.outer(ang, axis / np.linalg.norm(axis))).as_matrix()
    if kind == "gimbal":
        # Starts exactly in gimbal lock for ``order`` (middle angle pi/2), then moves away.
        order = mode if mode in EULER_ORDERS else "XYZ"
        e = np.empty((n, 3))
        first, middle, last = ("XYZ".index(a) for a in order)
        e[:, first] = np.linspace(rng.uniform(-3, 3), 1.0, n)
        e[:, middle] = np.linspace(np.pi / 2, 0.5, n)
        e[:, last] = np.linspace(rng.uniform(-3, 3), 0.4, n)
        return conv.euler_to_matrix(e, order)
    steps = rng.normal(0, 0.4, (n, 3))
    return (Rotation.random(random_state=int(rng.integers(1 << 30)))
            * Rotation.from_rotvec(np.cumsum(steps, axis=0))).as_matrix()


def test_write_items_matches_one_by_one_conversion(kit):
    """Many items of every rotation mode written together: each F-curve holds what the
    item's own continuous conversion gives, as if written alone."""
    rng = np.random.default_rng(32)
    entries, expect = [], []
    kinds = ("random", "spin", "gimbal", "random", "gimbal", "spin")
    for i in range(8 * len(kinds)):
        mode = ROTATION_MODES[i % len(ROTATION_MODES)]
        if kinds[i // len(ROTATION_MODES)] == "spin" and i % 2:
            mode = "QUATERNION"           # long runs of quaternion spins: signs to choose
        ob = kit.empty(f"W{i:02d}", mode)
        start = random_values(mode, rng, 1, 2.0)[0]
        if mode not in ("QUATERNION", "AXIS_ANGLE"):
            start = tuple(np.array(start) + 2 * np.pi * rng.integers(-2, 3, 3))
        kit.key(ob, [1, 9], location=[(0, 0, 0), (1, 1, 1)], rotation=[start, start])
        keys = read_item(ob)
        n = int(rng.integers(1, 40))
        times = 1.0 + np.arange(n) * 0.5
        r = _rotation_sequence(rng, n, kinds[i // len(ROTATION_MODES)], mode)
        if mode == "QUATERNION" and i % 3 == 0:
            r = np.concatenate([r, r[::-1]])[:n]       # turn back: quaternion signs
        poses = conv.compose_rigid(rng.normal(size=(n, 3)), r)
        entries.append((keys, times, poses, np.ones((n, 3))))
        expect.append(conv.matrix_to_rotation(r, mode, start=keys.rotation_values[0]))
    total = write_items(entries, keep_original=False)
    assert total == sum(len(t) * (3 + len(k.keyed["rotation"])) for k, t, _, _ in entries)
    for (keys, times, poses, _), want in zip(entries, expect, strict=True):
        ob = keys.item
        attr = rot_attr(keys.rotation_mode)
        got = np.column_stack([kit.coords(kit.fcurve(ob, attr, c))[:, 1]
                               for c in range(want.shape[1])])
        np.testing.assert_allclose(got, want.astype(np.float32), atol=2e-6, rtol=1e-6,
                                   err_msg=f"{ob.name} {keys.rotation_mode}")
        np.testing.assert_array_equal(kit.coords(kit.fcurve(ob, attr, 0))[:, 0], times)
        played, _ = kit.played(ob, times[:3])
        assert rotation_angle(played[:, :3, :3], poses[:3, :3, :3]).max() < 5e-6


def test_written_keys_have_placed_auto_clamped_handles(kit):
    """update() ran: handles placed (not at the origin), so switching the written keys to
    Bezier gives a smooth curve through them."""
    ob = kit.empty("Handles")
    kit.key(ob, [10, 30], location=[(5, 5, 5), (9, 9, 9)])
    keys = read_item(ob)
    times = np.linspace(10, 30, 11)
    poses = np.tile(np.eye(4), (11, 1, 1))
    poses[:, :3, 3] = 5 + 4 * ((times - 10) / 20)[:, None] ** 2
    write_items([(keys, times, poses, np.ones((11, 3)))], keep_original=False)
    fc = kit.fcurve(ob, "location", 0)
    kp = fc.keyframe_points
    assert {(k.handle_left_type, k.handle_right_type) for k in kp} == {
        ("AUTO_CLAMPED", "AUTO_CLAMPED")}
    hl = np.empty(2 * len(kp))
    kp.foreach_get("handle_left", hl)
    hl = hl.reshape(-1, 2)
    co = kit.coords(fc)
    assert np.all(hl[:, 0] < co[:, 0]) and np.all(hl[:, 0] > co[:, 0] - 2)
    for k in kp:
        k.interpolation = "BEZIER"
    fc.update()
    mids = 0.5 * (times[1:] + times[:-1])
    vals = evaluated(fc, mids)
    assert np.all(vals > co[:-1, 1] - 1e-6) and np.all(vals < co[1:, 1] + 1e-6)


def test_write_items_checks_every_item_is_editable_first(kit, tmp_path):
    ob = kit.empty("Shared")
    kit.key(ob, [1, 5], location=[(0, 0, 0), (1, 1, 1)])
    path = str(tmp_path / "lib.blend")
    bpy.data.libraries.write(path, {ob})
    bpy.ops.wm.read_factory_settings(use_empty=True)
    with bpy.data.libraries.load(path, link=True) as (src, dst):
        dst.objects = ["Shared"]
    linked = bpy.data.objects["Shared"]
    kit.scene = bpy.context.scene
    local = kit.empty("Local")
    kit.key(local, [1, 5], location=[(0, 0, 0), (2, 0, 0)])
    good = read_item(local)
    bad = ItemKeys(
        item=linked, label="Shared", times=good.times, poses=good.poses, scales=good.scales,
        segment_samples=None, cyclic=False, period=None, rotation_mode=linked.rotation_mode,
        keyed=good.keyed)
    before = kit.snapshot(local)
    out = (np.array([1.0, 3.0, 5.0]), np.tile(np.eye(4), (3, 1, 1)), np.ones((3, 3)))
    with pytest.raises(ChannelError, match="Shared: is linked from the library"):
        write_items([(good, *out), (bad, *out)])
    assert kit.snapshot(local) == before


def test_keys_closer_than_a_hundredth_of_a_frame_are_all_written(kit):
    """FCurve.update() would merge keys within 0.01 frame: 8 rounds on keys a frame apart."""
    ob = kit.empty("Fine")
    kit.key(ob, [1, 2], location=[(0, 0, 0), (1, 2, 3)])
    bpy.context.scene.frame_set(2)
    keys = read_item(ob)
    times = 1 + np.arange(257) / 256
    poses = np.tile(np.eye(4), (257, 1, 1))
    poses[:, :3, 3] = np.outer(np.sin(3 * times), [1, 2, 3])
    assert write_items([(keys, times, poses, np.ones((257, 3)))],
                                keep_original=False) == 3 * 257
    for index in range(3):
        fc = kit.fcurve(ob, "location", index)
        co = kit.coords(fc)
        np.testing.assert_array_equal(co[:, 0], times.astype(np.float32))
        np.testing.assert_allclose(co[:, 1], poses[:, index, 3], atol=1e-6)
        np.testing.assert_allclose(evaluated(fc, times), poses[:, index, 3], atol=1e-6)
        hl = np.empty(2 * len(co))
        fc.keyframe_points.foreach_get("handle_left", hl)
        np.testing.assert_array_equal(hl.reshape(-1, 2), co)
    # The new keys show at the current frame without a frame change.
    bpy.context.view_layer.update()
    np.testing.assert_allclose(ob.location[:], np.sin(6.0) * np.array([1, 2, 3]), atol=1e-6)
    played, _ = kit.played(ob, times[::16])
    np.testing.assert_allclose(played[:, :3, 3], poses[::16, :3, 3], atol=1e-6)


# --------------------------------------------------------- bad items in one batch (masks)


def test_bad_outputs_in_one_batch_each_get_their_first_problem(kit):
    rng = np.random.default_rng(60)
    entries, expect = [], {}
    for i, mode in enumerate(("XYZ", "QUATERNION", "AXIS_ANGLE", "ZXY") * 3):
        ob = kit.empty(f"O{i:02d}", mode)
        kit.key(ob, [1, 9], location=[(0, 0, 0), (1, 1, 1)],
                rotation=random_values(mode, rng, 2, 0.5), scale=[(1, 1, 1), (2, 2, 2)])
        keys = read_item(ob)
        n = 5 + i
        times = 1.0 + np.arange(n) * 0.75
        poses = conv.compose_rigid(rng.normal(size=(n, 3)),
                                   Rotation.random(n, random_state=i).as_matrix())
        scales = rng.uniform(0.5, 2.0, (n, 3))
        entries.append([keys, times, poses, scales])
    # Problems, some items with two: the first in the order shape, finite, times, scale.
    e = entries[1]
    e[2] = e[2][:-1]
    expect[1] = ("refined data has inconsistent shapes", "bad_shape")
    e = entries[3]
    e[1], e[2], e[3] = e[1][:0], e[2][:0], e[3][:0]
    expect[3] = ("no refined keys to write", "no_keys")
    e = entries[4]
    e[2][3, 1, 3] = np.nan
    e[1][2] = e[1][1]                    # also not increasing: not finite comes first
    expect[4] = ("refined keys contain values that are not finite", "not_finite")
    e = entries[6]
    e[1][-1] = e[1][-2] - 0.1
    e[3][0, 2] = -1.0                    # also bad scale: the times come first
    expect[6] = ("refined key times are not strictly increasing", "not_increasing")
    e = entries[9]
    e[3][2, 0] = 0.0
    expect[9] = ("refined scale is not positive", "bad_scale")
    e = entries[10]
    e[1][0] = np.inf
    expect[10] = ("refined keys contain values that are not finite", "not_finite")
    plans = plan_writes([tuple(e) for e in entries])
    for i, (e, plan) in enumerate(zip(entries, plans, strict=True)):
        alone = plan_writes([tuple(e)])[0]
        if i in expect:
            text, reason = expect[i]
            assert isinstance(plan, ChannelError), i
            assert plan.label == e[0].label and plan.reason == reason, (i, plan)
            assert plan.message.startswith(text) and str(plan) == str(alone)
            with pytest.raises(ChannelError, match=f"^{e[0].label}: "):
                write_item(*e)
            continue
        # A good item plans exactly as alone: the same float32 keys for the same channels.
        assert isinstance(plan, ChannelWrites), (i, plan)
        assert plan.channels == alone.channels and plan.close == alone.close
        assert plan.group == "Object Transforms"
        for a, b in zip(plan.cos, alone.cos, strict=True):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(plan.cos[0][0::2], e[1].astype(np.float32))
    # write_items raises the first bad item's error and writes nothing.
    before = {e[0].label: kit.snapshot(e[0].item) for e in entries}
    with pytest.raises(ChannelError, match=f"^{entries[1][0].label}: refined data has"):
        write_items([tuple(e) for e in entries])
    assert {e[0].label: kit.snapshot(e[0].item) for e in entries} == before
    # Without the bad items, the rest is written as planned.
    good = [tuple(e) for i, e in enumerate(entries) if i not in expect]
    assert write_items(good, keep_original=False) == sum(
        len(e[1]) * (6 + len(e[0].keyed["rotation"])) for e in good)
    for e in good:
        played, scales = kit.played(e[0].item, e[1][:3])
        assert rotation_angle(played[:, :3, :3], e[2][:3, :3, :3]).max() < 5e-6
        np.testing.assert_allclose(scales, e[3][:3], rtol=5e-6)
