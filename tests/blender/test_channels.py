"""Key I/O of blender/channels.py and the rotation conversions against mathutils.

Oracles: mathutils (Euler.to_matrix, Matrix.to_euler(order, compat), Quaternion) and
Blender's own evaluation (``scene.frame_set`` then ``matrix_basis``). F-curve values are
float32 in Blender, so values are compared at about 1e-6.
"""

import math

import bpy
import numpy as np
import pytest
from mathutils import Euler, Matrix, Quaternion, Vector
from scipy.spatial.transform import Rotation

from liesub_addon.blender import channels
from liesub_addon.core import conversions as conv

pytestmark = pytest.mark.bpy

F32 = 2e-6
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


# ----------------------------------------------------------- conversions vs mathutils


@pytest.mark.parametrize("order", EULER_ORDERS)
def test_euler_to_matrix_matches_mathutils(order):
    rng = np.random.default_rng(1)
    e = rng.uniform(-7, 7, (300, 3))
    want = np.array([np.array(Euler(v, order).to_matrix()) for v in e])
    np.testing.assert_allclose(conv.euler_to_matrix(e, order), want, atol=F32)


@pytest.mark.parametrize("order", EULER_ORDERS)
def test_matrix_to_euler_matches_mathutils(order):
    rng = np.random.default_rng(2)
    r = Rotation.random(300, random_state=3).as_matrix()
    want = np.array([np.array(Matrix(m.tolist()).to_euler(order)) for m in r])
    np.testing.assert_allclose(conv.matrix_to_euler(r, order), want, atol=2e-5)
    # Compatible Euler: nearest equivalent triple to a reference, as to_euler(order, compat).
    e = rng.uniform(-9, 9, (300, 3))
    r = conv.euler_to_matrix(e, order)
    ref = e + rng.normal(0, 0.4, e.shape)
    want = np.array([np.array(Matrix(m.tolist()).to_euler(order, Euler(c, order)))
                     for m, c in zip(r, ref, strict=True)])
    got = conv.matrix_to_euler(r, order, reference=ref)
    np.testing.assert_allclose(got, want, atol=2e-5)
    np.testing.assert_allclose(got, e, atol=1e-10)


def test_quaternion_and_axis_angle_match_mathutils():
    rng = np.random.default_rng(4)
    q = rng.normal(size=(200, 4))
    want = np.array([np.array(Quaternion(v).normalized().to_matrix()) for v in q])
    np.testing.assert_allclose(conv.quaternion_to_matrix(q), want, atol=F32)
    r = Rotation.random(200, random_state=5).as_matrix()
    mq = np.array([np.array(Matrix(m.tolist()).to_quaternion()) for m in r])
    got = conv.matrix_to_quaternion(r, reference=mq)
    np.testing.assert_allclose(got, mq, atol=F32)
    aa = np.column_stack([rng.uniform(-12, 12, 200), rng.normal(size=(200, 3))])
    want = np.array([np.array(Matrix.Rotation(a[0], 3, Vector(a[1:]).normalized()))
                     for a in aa])
    np.testing.assert_allclose(conv.axis_angle_to_matrix(aa), want, atol=2e-6)
    back = conv.matrix_to_axis_angle(want)
    for m, b in zip(want, back, strict=True):
        # mathutils works in float32 with acos (about 2e-5 off at small angles).
        ax, ang = Matrix(m.tolist()).to_quaternion().to_axis_angle()
        assert abs(ang - b[0]) < 1e-4 and np.allclose(np.array(ax), b[1:], atol=1e-3)


# ----------------------------------------------------------------------------- reading


@pytest.mark.parametrize("mode", ROTATION_MODES)
def test_read_object_every_mode_matches_blender(kit, mode):
    rng = np.random.default_rng(10)
    ob = kit.empty("Cube", mode)
    frames = [1.0, 4.0, 11.0, 13.5]
    loc = [tuple(rng.normal(size=3)) for _ in frames]
    rot = random_values(mode, rng, 4, 0.6)
    scl = [tuple(rng.uniform(0.5, 2, 3)) for _ in frames]
    kit.key(ob, frames, location=loc, rotation=rot, scale=scl)
    keys = channels.read_item(ob)
    assert keys.label == "Cube" and keys.rotation_mode == mode
    np.testing.assert_array_equal(keys.times, frames)
    poses, scales = kit.played(ob, frames)
    np.testing.assert_allclose(keys.poses, poses, atol=5e-6)
    np.testing.assert_allclose(keys.scales, scales, rtol=5e-6)
    assert keys.poses.shape == (4, 4, 4) and keys.scales.shape == (4, 3)
    assert not keys.cyclic and keys.period is None
    # Random keys may turn far between keys: when sampled, the samples are what Blender plays.
    if keys.segment_samples is not None:
        m = keys.segment_samples.shape[1]
        s = np.linspace(0, 1, m)
        for i in range(3):
            t = frames[i] + s * (frames[i + 1] - frames[i])
            played, _ = kit.played(ob, t)
            assert rotation_angle(keys.segment_samples[i, :, :3, :3],
                                  played[:, :3, :3]).max() < 1e-5
    assert keys.keyed == {"location": (True,) * 3, "rotation": (True,) * len(rot[0]),
                          "scale": (True,) * 3}


@pytest.mark.parametrize("mode", ["QUATERNION", "AXIS_ANGLE", "ZXY"])
def test_read_pose_bone_only_its_channels(kit, mode):
    rng = np.random.default_rng(11)
    arm = kit.armature("Rig")
    hand = arm.pose.bones['Hand "L"']
    other = arm.pose.bones["Arm"]
    hand.rotation_mode = mode
    kit.key(hand, [1, 5, 9], location=[tuple(rng.normal(size=3)) for _ in range(3)],
            rotation=random_values(mode, rng, 3, 0.5))
    # Another bone keyed at other frames must not add key times.
    kit.key(other, [2, 3, 7], location=[(0, 0, i) for i in range(3)])
    keys = channels.read_item(hand)
    assert keys.label == 'Rig: Hand "L"'
    np.testing.assert_array_equal(keys.times, [1, 5, 9])
    assert keys.keyed["scale"] == (False, False, False)
    poses, scales = kit.played(hand, [1, 5, 9])
    np.testing.assert_allclose(keys.poses, poses, atol=5e-6)
    np.testing.assert_allclose(keys.scales, 1.0)


def test_unkeyed_channels_contribute_static_values(kit):
    ob = kit.empty("Partial", "XYZ", location=(5.0, -2.0, 7.0))
    ob.scale = (2.0, 3.0, 4.0)
    # Only location x and rotation z keyed, at uneven times, plus scale y at other times.
    kit.key(ob, [1, 2, 10], location={0: [0.0, 1.0, 3.0]})
    kit.key(ob, [1, 6], rotation={2: [0.0, 1.0]})
    kit.key(ob, [3, 10], scale={1: [1.0, 2.0]})
    ob.location = (5.0, -2.0, 7.0)        # static values of the unkeyed components
    ob.rotation_euler = (0.25, -0.5, 0.0)
    ob.scale = (2.0, 3.0, 4.0)
    keys = channels.read_item(ob)
    np.testing.assert_array_equal(keys.times, [1, 2, 3, 6, 10])
    assert keys.keyed == {"location": (True, False, False), "rotation": (False, False, True),
                          "scale": (False, True, False)}
    np.testing.assert_allclose(keys.poses[:, 1, 3], -2.0)
    np.testing.assert_allclose(keys.poses[:, 2, 3], 7.0)
    np.testing.assert_allclose(keys.scales[:, [0, 2]], [[2.0, 4.0]] * 5)
    poses, scales = kit.played(ob, keys.times)
    np.testing.assert_allclose(keys.poses, poses, atol=5e-6)
    np.testing.assert_allclose(keys.scales, scales, rtol=5e-6)


def test_f_modifiers_are_included(kit):
    ob = kit.empty("Mod")
    kit.key(ob, [1, 11], location={0: [0.0, 1.0]})
    fc = kit.fcurve(ob, "location", 0)
    gen = fc.modifiers.new("GENERATOR")
    gen.coefficients = (2.0, 0.5)          # value -> 2 + 0.5 * frame (additive off)
    keys = channels.read_item(ob)
    poses, _ = kit.played(ob, [1, 11])
    np.testing.assert_allclose(keys.poses[:, 0, 3], poses[:, 0, 3], atol=1e-6)
    np.testing.assert_allclose(keys.poses[:, 0, 3], [2.5, 7.5], atol=1e-6)


def test_too_few_keys(kit):
    ob = kit.empty("Lonely")
    with pytest.raises(channels.ChannelError) as err:
        channels.read_item(ob)
    assert err.value.too_few_keys and "Lonely" in str(err.value)
    kit.key(ob, [4], location=[(1, 2, 3)])
    kit.key(ob, [4], rotation=[(0, 0, 1)])
    with pytest.raises(channels.ChannelError) as err:
        channels.read_item(ob)
    assert err.value.too_few_keys and "one key" in str(err.value)


@pytest.mark.parametrize("bad", ["nan", "inf", "clamped_inf", "zero_scale", "negative_scale",
                                 "zero_quat"])
def test_bad_keys_raise_and_change_nothing(kit, bad):
    ob = kit.empty("Broken", "QUATERNION" if bad == "zero_quat" else "XYZ")
    kit.key(ob, [1, 5, 9], location=[(0, 0, 0), (1, 0, 0), (2, 0, 0)],
            scale=[(1, 1, 1)] * 3)
    if bad == "zero_quat":
        kit.key(ob, [1, 5, 9], rotation=[(1, 0, 0, 0), (0, 0, 0, 0), (1, 0, 0, 0)])
    fc_loc = kit.fcurve(ob, "location", 1)
    fc_scl = kit.fcurve(ob, "scale", 2)
    if bad == "nan":
        fc_loc.keyframe_points[1].co = (5.0, float("nan"))
    elif bad == "inf":
        co = kit.coords(fc_loc)
        co[2, 1] = np.inf
        fc_loc.keyframe_points.foreach_set("co", co.ravel())
    elif bad == "clamped_inf":
        fc_loc.keyframe_points[2].co = (9.0, float("inf"))   # RNA clamps to FLT_MAX
    elif bad == "zero_scale":
        fc_scl.keyframe_points[1].co = (5.0, 0.0)
    elif bad == "negative_scale":
        fc_scl.keyframe_points[2].co = (9.0, -1.0)
    before = kit.snapshot(ob)
    with pytest.raises(channels.ChannelError) as err:
        channels.read_item(ob)
    assert not err.value.too_few_keys
    msg = str(err.value)
    assert msg.startswith("Broken: ")
    expect = {"nan": "not finite", "inf": "not finite", "clamped_inf": "not finite",
              "zero_scale": "scale Z is 0",
              "negative_scale": "scale Z is -1", "zero_quat": "quaternion is zero"}[bad]
    assert expect in msg
    assert kit.snapshot(ob) == before


def test_linked_object_is_rejected(kit, tmp_path):
    ob = kit.empty("Shared")
    kit.key(ob, [1, 5], location=[(0, 0, 0), (1, 1, 1)])
    path = str(tmp_path / "lib.blend")
    bpy.data.libraries.write(path, {ob})
    bpy.ops.wm.read_factory_settings(use_empty=True)
    with bpy.data.libraries.load(path, link=True) as (src, dst):
        dst.objects = ["Shared"]
    linked = bpy.data.objects["Shared"]
    assert linked.library is not None
    with pytest.raises(channels.ChannelError, match="Shared: is linked from the library"):
        channels.read_item(linked)
    # An override whose action still lives in the library cannot be written either.
    bpy.context.scene.collection.objects.link(linked)
    over = linked.override_create(remap_local_usages=True)
    with pytest.raises(channels.ChannelError, match="action .* is linked"):
        channels.read_item(over)


# ----------------------------------------------------------------------------- cyclic


def test_cyclic_with_closing_key(kit):
    ob = kit.empty("Loop", "QUATERNION")
    frames = [1, 6, 11, 21]
    rot = [(1, 0, 0, 0), tuple(Quaternion((0, 0, 1), 2.0)), tuple(Quaternion((0, 1, 0), 1.0)),
           (1, 0, 0, 0)]
    kit.key(ob, frames, location=[(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 0, 0)], rotation=rot)
    kit.add_cycles(ob)
    keys = channels.read_item(ob)
    assert keys.cyclic and keys.period == 20.0
    np.testing.assert_array_equal(keys.times, [1, 6, 11])
    assert keys.poses.shape == (3, 4, 4)
    # Forced open: all four keys.
    keys_open = channels.read_item(ob, cyclic="OFF")
    assert not keys_open.cyclic and keys_open.period is None and len(keys_open.times) == 4


def test_cyclic_without_closing_key_uses_mean_spacing(kit):
    ob = kit.empty("Open")
    kit.key(ob, [0, 4, 12], location=[(0, 0, 0), (1, 0, 0), (1, 1, 0)])
    keys = channels.read_item(ob)
    assert not keys.cyclic
    kit.add_cycles(ob)
    keys = channels.read_item(ob)
    assert keys.cyclic and keys.period == pytest.approx(12 * 3 / 2)
    assert len(keys.times) == 3
    # cyclic="ON" without any modifier: the same rule.
    for fc in kit.curves(ob):
        fc.modifiers.remove(fc.modifiers[0])
    keys = channels.read_item(ob, cyclic="ON")
    assert keys.cyclic and keys.period == pytest.approx(18.0)


def test_cyclic_action_frame_range(kit):
    ob = kit.empty("Range")
    kit.key(ob, [1, 5, 9], location=[(0, 0, 0), (1, 0, 0), (1, 1, 0)])
    act = ob.animation_data.action
    act.use_frame_range = True
    act.frame_start, act.frame_end = 1, 13
    act.use_cyclic = True
    keys = channels.read_item(ob)
    assert keys.cyclic and keys.period == pytest.approx(12.0)


def test_cycle_of_one_distinct_pose_is_read_open(kit):
    ob = kit.empty("Rotor", "XYZ")
    kit.key(ob, [1, 21], rotation=[(0, 0, 0), (0, 0, 2 * math.pi)], interpolation="LINEAR")
    kit.add_cycles(ob)
    keys = channels.read_item(ob)
    assert not keys.cyclic and keys.period is None
    np.testing.assert_array_equal(keys.times, [1, 21])
    turned = rotation_angle(keys.segment_samples[0, :-1, :3, :3],
                            keys.segment_samples[0, 1:, :3, :3]).sum()
    assert turned == pytest.approx(2 * math.pi, abs=1e-4)


# ------------------------------------------------------------------------------ spins


def test_euler_spin_is_sampled_along_the_played_motion(kit):
    ob = kit.empty("Propeller", "XYZ")
    frames = [1, 11, 21, 31]
    z = [0.0, 2 * math.pi, 4 * math.pi, 4 * math.pi + 0.5]
    kit.key(ob, frames, rotation=[(0.0, 0.0, v) for v in z],
            location=[(0, 0, f / 10) for f in frames])
    keys = channels.read_item(ob)
    samples = keys.segment_samples
    assert samples is not None and samples.shape[0] == 3 and samples.shape[2:] == (4, 4)
    m = samples.shape[1]
    assert m >= 16
    # Every sample is the pose Blender plays at that time.
    s = np.linspace(0, 1, m)
    for i in range(3):
        t = frames[i] + s * (frames[i + 1] - frames[i])
        played, _ = kit.played(ob, t)
        assert rotation_angle(samples[i, :, :3, :3], played[:, :3, :3]).max() < 1e-5
        np.testing.assert_allclose(samples[i, :, :3, 3], played[:, :3, 3], atol=1e-5)
    # End points are the key poses; the first two intervals turn by 2 pi each.
    np.testing.assert_allclose(samples[:, 0], keys.poses[:-1])
    np.testing.assert_allclose(samples[:, -1], keys.poses[1:])
    steps = rotation_angle(samples[:, :-1, :3, :3], samples[:, 1:, :3, :3]).sum(axis=1)
    np.testing.assert_allclose(steps[:2], 2 * math.pi, atol=1e-4)
    assert channels.read_item(ob, sample_spins=False).segment_samples is None


def test_quaternion_sign_flip_plays_the_long_way(kit):
    ob = kit.empty("Flip", "QUATERNION")
    q1 = Quaternion((0, 0, 1), 1.0)
    kit.key(ob, [1, 9, 17], rotation=[(1, 0, 0, 0), tuple(-q1), tuple(-q1)],
            interpolation="LINEAR")
    keys = channels.read_item(ob)
    samples = keys.segment_samples
    assert samples is not None and samples.shape[0] == 2
    t = np.linspace(1, 9, samples.shape[1])
    played, _ = kit.played(ob, t)
    assert rotation_angle(samples[0, :, :3, :3], played[:, :3, :3]).max() < 1e-5
    # The played path from 1 to 9 turns by 2 pi - 1 (the long way).
    turned = rotation_angle(samples[0, :-1, :3, :3], samples[0, 1:, :3, :3]).sum()
    assert turned == pytest.approx(2 * math.pi - 1.0, abs=1e-3)
    # The second interval does not move: its samples stay at the key pose.
    assert rotation_angle(samples[1, :, :3, :3], samples[1, :1, :3, :3]).max() < 1e-6


@pytest.mark.parametrize("mode", ["XYZ", "QUATERNION"])
def test_small_steps_need_no_samples(kit, mode):
    ob = kit.empty("Calm", mode)
    r = Rotation.from_rotvec(np.outer([0.0, 0.5, 1.2, 1.9], [0.6, 0.0, 0.8])).as_matrix()
    vals = [tuple(conv.matrix_to_rotation(r, mode)[i]) for i in range(4)]
    kit.key(ob, [1, 5, 9, 13], rotation=vals)
    assert channels.read_item(ob).segment_samples is None


def test_axis_angle_spin_and_small_steps(kit):
    ob = kit.empty("AA", "AXIS_ANGLE")
    kit.key(ob, [1, 5, 9], rotation=[(0.0, 0, 0, 1), (0.5, 0, 0, 1), (1.0, 0, 0.1, 1)])
    assert channels.read_item(ob).segment_samples is None
    ob2 = kit.empty("AASpin", "AXIS_ANGLE")
    kit.key(ob2, [1, 5], rotation=[(0.0, 1, 0, 0), (4 * math.pi, 1, 0, 0)])
    samples = channels.read_item(ob2).segment_samples
    assert samples is not None
    turned = rotation_angle(samples[0, :-1, :3, :3], samples[0, 1:, :3, :3]).sum()
    assert turned == pytest.approx(4 * math.pi, abs=1e-3)


def test_cyclic_spin_samples_every_interval_including_closing(kit):
    ob = kit.empty("Wheel", "XYZ")
    kit.key(ob, [1, 11, 21], rotation=[(0, 0, 0), (0, 0, math.pi), (0, 0, 2 * math.pi)],
            interpolation="LINEAR")
    kit.add_cycles(ob)
    keys = channels.read_item(ob)
    assert keys.cyclic and keys.period == 20.0 and len(keys.times) == 2
    samples = keys.segment_samples
    assert samples is not None and samples.shape[0] == 2     # closed: one per distinct key
    turned = rotation_angle(samples[:, :-1, :3, :3], samples[:, 1:, :3, :3]).sum(axis=1)
    np.testing.assert_allclose(turned, [math.pi, math.pi], atol=1e-4)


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
    first = channels.read_item(ob)
    n = channels.write_item(first, first.times, first.poses, first.scales, keep_original=False)
    assert n == 5 * (6 + len(first.keyed["rotation"]))
    again = channels.read_item(ob)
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
    keys = channels.read_item(ob)
    n = 117
    times = np.linspace(1, 30, n)
    r = _dense_rotations(mode, n, turns=2.3)          # 2.3 turns: a spin
    loc = np.column_stack([np.sin(times), np.cos(times), times / 10])
    poses = conv.compose_rigid(loc, r)
    scales = np.column_stack([1 + times / 30, 2 - times / 30, np.full(n, 1.5)])
    written = channels.write_item(keys, times, poses, scales, keep_original=False)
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
    keys = channels.read_item(ob)
    s = keys.segment_samples
    assert s is not None
    times = np.linspace(1, 11, s.shape[1])
    channels.write_item(keys, times, s[0], np.ones((len(times), 3)), keep_original=False)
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
    keys = channels.read_item(ob)
    assert keys.cyclic                                   # Cycles on the transform curves
    times = np.linspace(1, 9, 9)[:-1]
    poses = np.tile(keys.poses[0], (len(times), 1, 1))
    poses[:, 0, 3] = np.linspace(0, 2, 9)[:-1]
    channels.write_item(keys, times, poses, np.ones((len(times), 3)), keep_original=False)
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
    keys = channels.read_item(ob)
    times = np.linspace(1, 9, 17)
    poses = np.tile(np.eye(4), (17, 1, 1))
    poses[:, 0, 3] = np.interp(times, [1, 4, 9], [0, 1, 3])
    backups = {}
    channels.write_item(keys, times, poses, np.ones((17, 3)), backups=backups)
    channels.write_item(keys, times, poses, np.ones((17, 3)), backups=backups)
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
    channels.write_item(keys, times, poses, np.ones((17, 3)), keep_original=False)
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
    keys = channels.read_item(b)
    times = np.linspace(1, 9, 5)
    r = Rotation.from_rotvec(np.outer(np.linspace(0, 0.8, 5), [0, 1, 0])).as_matrix()
    poses = conv.compose_rigid(np.outer(np.linspace(0, 1, 5), [0, 1, 0]), r)
    channels.write_item(keys, times, poses, np.ones((5, 3)), keep_original=False)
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
    keys = channels.read_item(a)
    np.testing.assert_array_equal(keys.times, [1, 9])   # B's keys are not A's
    times = np.linspace(1, 9, 9)
    poses = np.tile(np.eye(4), (9, 1, 1))
    poses[:, 0, 3] = np.linspace(0, 4, 9)
    channels.write_items([(keys, times, poses, np.ones((9, 3)))])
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
    keys = channels.ItemKeys(
        item=ob, label="Fresh", times=times, poses=poses, scales=np.ones((4, 3)),
        segment_samples=None, cyclic=False, period=None, rotation_mode="ZYX",
        keyed={"location": (True, True, True), "rotation": (True, True, True),
               "scale": (False, False, False)})
    assert channels.write_item(keys, times, poses, np.ones((4, 3))) == 24
    ad = ob.animation_data
    assert ad.action is not None
    if existing_action:
        assert ad.action.name == "Given"
    if SLOTTED:
        assert ad.action_slot is not None and ad.action_slot.target_id_type == "OBJECT"
    back = channels.read_item(ob)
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
    keys = channels.read_item(ob)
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
    with pytest.raises(channels.ChannelError, match="^Strict: "):
        channels.write_item(keys, times, poses, scales)
    assert kit.snapshot(ob) == before
    with pytest.raises(channels.ChannelError):
        channels.write_items([(keys, np.array([1.0, 5.0]), np.tile(np.eye(4), (2, 1, 1)),
                               np.ones((2, 3))), (keys, times, poses, scales)])
    assert kit.snapshot(ob) == before


# --------------------------------------------------------------------------- selection


def test_selected_items_objects_and_pose_bones(kit):
    c, a = kit.empty("C"), kit.empty("A")
    kit.empty("B")                      # not selected
    for o in (c, a):
        o.select_set(True)
    bpy.context.view_layer.objects.active = c
    assert [o.name for o in channels.selected_items(bpy.context)] == ["A", "C"]
    arm = kit.armature("Rig", bones=("Root", "Arm", 'Hand "L"'))
    kit.select_bones(arm, {'Hand "L"', "Root"})
    assert bpy.context.mode == "POSE"
    got = channels.selected_items(bpy.context)
    assert [channels.item_label(pb) for pb in got] == ["Rig: Root", 'Rig: Hand "L"']
    assert all(isinstance(pb, bpy.types.PoseBone) for pb in got)


# ------------------------------------------------------- key values read vs evaluated


def _evaluated(fc, times):
    return np.array([fc.evaluate(float(t)) for t in times])


def test_values_at_union_times_are_what_the_fcurves_evaluate_to(kit):
    """Curves keyed at different frames, modifiers, near-duplicate keys: every channel value
    at the union key times is Blender's FCurve.evaluate there."""
    ob = kit.empty("Mixed", "XYZ")
    kit.key(ob, [1, 5, 9, 13], location={0: [0.0, 1.0, -2.0, 0.5]})
    kit.key(ob, [3, 5, 20], location={1: [1.0, 2.0, 0.0]})           # outside loc x's range
    kit.key(ob, [1, 13], location={2: [4.0, -4.0]}, interpolation="LINEAR")
    kit.key(ob, [1, 5, 9, 13], rotation={0: [0.0, 0.2, 0.4, 0.1]})
    kit.key(ob, [1, 5, 9, 13], rotation={1: [0.3, 0.1, 0.0, 0.2]})
    kit.key(ob, [1, 5.005, 9, 13], rotation={2: [0.0, 0.5, 0.4, 0.2]})  # keys 0.005 apart
    kit.key(ob, [1, 5, 9, 13], scale={0: [1.0, 2.0, 1.5, 1.0]})
    kit.key(ob, [2, 13], scale={1: [1.0, 3.0]})
    kit.key(ob, [1, 5, 9, 13], scale={2: [1.0, 1.2, 1.1, 1.0]})
    kit.fcurve(ob, "location", 1).modifiers.new("CYCLES")     # cycles outside 3..20
    noise = kit.fcurve(ob, "scale", 0).modifiers.new("NOISE")  # changes values at keys
    noise.strength = 0.3
    gen = kit.fcurve(ob, "location", 0).modifiers.new("GENERATOR")
    gen.coefficients = (0.5, 0.25)
    gen.mute = True                                            # muted: no effect
    # Location z: keys 0.00005 frame apart, set without update() (Blender would merge them);
    # FCurve.evaluate at 5.0 gives the value of one of the two.
    kp = kit.fcurve(ob, "location", 2).keyframe_points
    kp.clear()
    kp.add(4)
    kp.foreach_set("co", np.float32([1, 4.0, 5, 1.0, 5.00005, 3.0, 13, -4.0]))
    keys = channels.read_item(ob)
    np.testing.assert_array_equal(keys.times,
                                  np.float32([1, 2, 3, 5, 5.00005, 5.005, 9, 13, 20]))
    for col, (attr, index) in enumerate([("location", 0), ("location", 1), ("location", 2)]):
        want = _evaluated(kit.fcurve(ob, attr, index), keys.times)
        np.testing.assert_array_equal(keys.poses[:, col, 3], want)
    for index in range(3):
        want = _evaluated(kit.fcurve(ob, "rotation_euler", index), keys.times)
        np.testing.assert_array_equal(keys.rotation_values[:, index], want)
        want = _evaluated(kit.fcurve(ob, "scale", index), keys.times)
        np.testing.assert_array_equal(keys.scales[:, index], want)
    # The noise moves scale x away from its key values, the Cycles modifier repeats loc y.
    sx = kit.coords(kit.fcurve(ob, "scale", 0))
    assert np.abs(keys.scales[[0, 3, 6, 7], 0] - sx[:, 1]).max() > 1e-3
    assert keys.poses[0, 1, 3] == pytest.approx(kit.fcurve(ob, "location", 1).evaluate(18.0))
    poses, scales = kit.played(ob, keys.times)
    np.testing.assert_allclose(keys.poses, poses, atol=5e-6)
    np.testing.assert_allclose(keys.scales, scales, rtol=5e-6)


@pytest.mark.parametrize("mode", ["XYZ", "QUATERNION"])
def test_values_at_every_interpolation_and_extrapolation_are_blenders(kit, mode):
    rng = np.random.default_rng(30)
    ob = kit.empty("Kinds", mode)
    frames = [1.0, 4.0, 6.5, 11.0, 12.0, 19.0]
    kit.key(ob, frames, location=[tuple(rng.normal(size=3)) for _ in frames],
            rotation=random_values(mode, rng, len(frames), 0.3),
            scale=[tuple(rng.uniform(0.5, 2, 3)) for _ in frames])
    kinds = [e.identifier for e in bpy.types.Keyframe.bl_rna.properties[
        "interpolation"].enum_items]
    for i, fc in enumerate(kit.curves(ob)):
        for j, k in enumerate(fc.keyframe_points):
            k.interpolation = kinds[(i + 3 * j) % len(kinds)]
        fc.extrapolation = ("CONSTANT", "LINEAR")[i % 2]
        fc.update()
    keys = channels.read_item(ob)
    np.testing.assert_array_equal(keys.times, frames)
    attr = rot_attr(mode)
    for index in range(len(keys.keyed["rotation"])):
        want = _evaluated(kit.fcurve(ob, attr, index), frames)
        np.testing.assert_array_equal(keys.rotation_values[:, index], want)
    for index in range(3):
        np.testing.assert_array_equal(keys.poses[:, index, 3],
                                      _evaluated(kit.fcurve(ob, "location", index), frames))
        np.testing.assert_array_equal(keys.scales[:, index],
                                      _evaluated(kit.fcurve(ob, "scale", index), frames))
    # Easing interpolations bound nothing: the intervals are sampled, as Blender plays them.
    samples = keys.segment_samples
    assert samples is not None
    s = np.linspace(0, 1, samples.shape[1])
    for i in range(len(frames) - 1):
        played, _ = kit.played(ob, frames[i] + s * (frames[i + 1] - frames[i]))
        assert rotation_angle(samples[i, :, :3, :3], played[:, :3, :3]).max() < 1e-5


def test_bezier_handle_overshoot_is_sampled(kit):
    """Keys 0.1 rad apart, one handle dragged far: Blender swings past pi in between."""
    ob = kit.empty("Swing", "XYZ")
    kit.key(ob, [1, 11, 21], rotation=[(0, 0, 0.0), (0, 0, 0.1), (0, 0, 0.2)])
    calm = channels.read_item(ob)
    assert calm.segment_samples is None
    k = kit.fcurve(ob, "rotation_euler", 2).keyframe_points[0]
    k.handle_left_type = k.handle_right_type = "FREE"
    k.handle_right = (4.0, 9.0)
    keys = channels.read_item(ob)
    samples = keys.segment_samples
    assert samples is not None and samples.shape[0] == 2
    s = np.linspace(0, 1, samples.shape[1])
    played, _ = kit.played(ob, 1 + 10 * s)
    assert rotation_angle(samples[0, :, :3, :3], played[:, :3, :3]).max() < 1e-5
    turned = rotation_angle(samples[0, :-1, :3, :3], samples[0, 1:, :3, :3]).sum()
    assert turned > math.pi


@pytest.mark.parametrize("mode", ["XYZ", "QUATERNION"])
def test_easing_interpolation_is_sampled(kit, mode):
    """Small key steps, one elastic segment: easing is not bounded by the keys."""
    ob = kit.empty("Elastic", mode)
    r = Rotation.from_rotvec(np.outer([0.0, 0.2, 0.4], [0.0, 0.6, 0.8])).as_matrix()
    vals = [tuple(conv.matrix_to_rotation(r, mode)[i]) for i in range(3)]
    kit.key(ob, [1, 9, 17], rotation=vals)
    assert channels.read_item(ob).segment_samples is None
    kit.fcurve(ob, rot_attr(mode), 2).keyframe_points[1].interpolation = "ELASTIC"
    samples = channels.read_item(ob).segment_samples
    assert samples is not None and samples.shape[0] == 2
    played, _ = kit.played(ob, np.linspace(9, 17, samples.shape[1]))
    assert rotation_angle(samples[1, :, :3, :3], played[:, :3, :3]).max() < 1e-5


@pytest.mark.parametrize("mode", ["XYZ", "QUATERNION"])
def test_modifier_on_a_rotation_curve_is_sampled(kit, mode):
    """Small key steps, but a noise modifier may turn anywhere: sampled as played."""
    ob = kit.empty("Shaky", mode)
    r = Rotation.from_rotvec(np.outer([0.0, 0.2, 0.4], [0.0, 0.6, 0.8])).as_matrix()
    vals = [tuple(conv.matrix_to_rotation(r, mode)[i]) for i in range(3)]
    kit.key(ob, [1, 9, 17], rotation=vals)
    assert channels.read_item(ob).segment_samples is None
    noise = kit.fcurve(ob, rot_attr(mode), 1).modifiers.new("NOISE")
    noise.strength = 4.0
    keys = channels.read_item(ob)
    samples = keys.segment_samples
    assert samples is not None and samples.shape[0] == 2
    s = np.linspace(0, 1, samples.shape[1])
    for i, t0 in enumerate((1, 9)):
        played, _ = kit.played(ob, t0 + 8 * s)
        assert rotation_angle(samples[i, 1:-1, :3, :3], played[1:-1, :3, :3]).max() < 1e-5


def test_many_bones_read_only_their_channels(kit):
    """An armature whose action holds many F-curves (looked up by Blender's search)."""
    rng = np.random.default_rng(31)
    names = [f"B{i}" for i in range(6)]
    arm = kit.armature("Big", bones=names)
    frames = [1, 4, 9]
    for i, name in enumerate(names):
        pb = arm.pose.bones[name]
        pb.rotation_mode = ("QUATERNION", "XYZ")[i % 2]
        kit.key(pb, [f + i for f in frames],
                location=[tuple(rng.normal(size=3)) for _ in frames],
                rotation=random_values(pb.rotation_mode, rng, 3, 0.4),
                scale=[tuple(rng.uniform(0.5, 2, 3)) for _ in frames])
    assert len(kit.all_fcurves(arm)) > 40
    for i, name in enumerate(names):
        pb = arm.pose.bones[name]
        keys = channels.read_item(pb)
        np.testing.assert_array_equal(keys.times, [f + i for f in frames])
        poses, scales = kit.played(pb, keys.times)
        np.testing.assert_allclose(keys.poses, poses, atol=5e-6)
        np.testing.assert_allclose(keys.scales, scales, rtol=5e-6)


# ------------------------------------------------------------ writing many items at once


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
        keys = channels.read_item(ob)
        n = int(rng.integers(1, 40))
        times = 1.0 + np.arange(n) * 0.5
        r = _rotation_sequence(rng, n, kinds[i // len(ROTATION_MODES)], mode)
        if mode == "QUATERNION" and i % 3 == 0:
            r = np.concatenate([r, r[::-1]])[:n]       # turn back: quaternion signs
        poses = conv.compose_rigid(rng.normal(size=(n, 3)), r)
        entries.append((keys, times, poses, np.ones((n, 3))))
        expect.append(conv.matrix_to_rotation(r, mode, start=keys.rotation_values[0]))
    total = channels.write_items(entries, keep_original=False)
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
    keys = channels.read_item(ob)
    times = np.linspace(10, 30, 11)
    poses = np.tile(np.eye(4), (11, 1, 1))
    poses[:, :3, 3] = 5 + 4 * ((times - 10) / 20)[:, None] ** 2
    channels.write_items([(keys, times, poses, np.ones((11, 3)))], keep_original=False)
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
    vals = _evaluated(fc, mids)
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
    good = channels.read_item(local)
    bad = channels.ItemKeys(
        item=linked, label="Shared", times=good.times, poses=good.poses, scales=good.scales,
        segment_samples=None, cyclic=False, period=None, rotation_mode=linked.rotation_mode,
        keyed=good.keyed)
    before = kit.snapshot(local)
    out = (np.array([1.0, 3.0, 5.0]), np.tile(np.eye(4), (3, 1, 1)), np.ones((3, 3)))
    with pytest.raises(channels.ChannelError, match="Shared: is linked from the library"):
        channels.write_items([(good, *out), (bad, *out)])
    assert kit.snapshot(local) == before


def test_keys_closer_than_a_hundredth_of_a_frame_are_all_written(kit):
    """FCurve.update() would merge keys within 0.01 frame: 8 rounds on keys a frame apart."""
    ob = kit.empty("Fine")
    kit.key(ob, [1, 2], location=[(0, 0, 0), (1, 2, 3)])
    bpy.context.scene.frame_set(2)
    keys = channels.read_item(ob)
    times = 1 + np.arange(257) / 256
    poses = np.tile(np.eye(4), (257, 1, 1))
    poses[:, :3, 3] = np.outer(np.sin(3 * times), [1, 2, 3])
    assert channels.write_items([(keys, times, poses, np.ones((257, 3)))],
                                keep_original=False) == 3 * 257
    for index in range(3):
        fc = kit.fcurve(ob, "location", index)
        co = kit.coords(fc)
        np.testing.assert_array_equal(co[:, 0], times.astype(np.float32))
        np.testing.assert_allclose(co[:, 1], poses[:, index, 3], atol=1e-6)
        np.testing.assert_allclose(_evaluated(fc, times), poses[:, index, 3], atol=1e-6)
        hl = np.empty(2 * len(co))
        fc.keyframe_points.foreach_get("handle_left", hl)
        np.testing.assert_array_equal(hl.reshape(-1, 2), co)
    # The new keys show at the current frame without a frame change.
    bpy.context.view_layer.update()
    np.testing.assert_allclose(ob.location[:], np.sin(6.0) * np.array([1, 2, 3]), atol=1e-6)
    played, _ = kit.played(ob, times[::16])
    np.testing.assert_allclose(played[:, :3, 3], poses[::16, :3, 3], atol=1e-6)


# ------------------------------------------------------------- reading many items at once


def _same_keys(a, b):
    assert a.item == b.item and a.label == b.label and a.rotation_mode == b.rotation_mode
    assert (a.cyclic, a.period, a.keyed, a.static) == (b.cyclic, b.period, b.keyed, b.static)
    for name in ("times", "poses", "scales", "rotation_values"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-12,
                                   err_msg=f"{a.label} {name}")
    assert (a.segment_samples is None) == (b.segment_samples is None), a.label
    if a.segment_samples is not None:
        np.testing.assert_allclose(a.segment_samples, b.segment_samples, atol=1e-12)


def test_read_items_gives_what_read_item_gives_for_each(kit):
    """A mixed selection: modes, key counts, partial keys, cycles, a spin, pose bones, a
    broken item and one with too few keys; each result is the item's own read_item."""
    rng = np.random.default_rng(40)
    items = []
    for i, mode in enumerate(ROTATION_MODES * 2):
        ob = kit.empty(f"M{i:02d}", mode)
        frames = [1.0, 5.0, 9.0, 14.0][: 3 + i % 2]
        kit.key(ob, frames, location=[tuple(rng.normal(size=3)) for _ in frames],
                rotation=random_values(mode, rng, len(frames), 0.4 + 0.8 * (i % 3 == 0)),
                scale=[tuple(rng.uniform(0.5, 2, 3)) for _ in frames])
        if i % 5 == 1:
            kit.add_cycles(ob)
        if i % 4 == 2:
            kit.key(ob, [2.0], location={1: [7.0]})       # one curve keyed elsewhere too
        items.append(ob)
    spin = kit.empty("Spin", "XYZ")
    kit.key(spin, [1, 11, 21], rotation=[(0, 0, 0), (0, 0, 7), (0, 0, 14)])
    lonely = kit.empty("Lonely")
    kit.key(lonely, [3], location=[(1, 2, 3)])
    broken = kit.empty("Broken")
    kit.key(broken, [1, 5], location=[(0, 0, 0), (1, 0, 0)])
    kit.fcurve(broken, "location", 0).keyframe_points[1].co = (5.0, float("nan"))
    negative = kit.empty("Negative")
    kit.key(negative, [1, 5, 9], scale=[(1, 1, 1), (1, -1, 1), (1, 1, 1)])
    # Same channels and key counts as the 3-key Euler objects: a value-changing modifier,
    # keys 0.00005 frame apart (set directly: keyframe_insert would merge them).
    noisy = kit.empty("Noisy", "XYZ")
    kit.key(noisy, [1, 5, 9], location=[tuple(rng.normal(size=3)) for _ in range(3)],
            rotation=random_values("XYZ", rng, 3, 0.4),
            scale=[tuple(rng.uniform(0.5, 2, 3)) for _ in range(3)])
    kit.fcurve(noisy, "scale", 1).modifiers.new("NOISE").strength = 0.5
    close = kit.empty("Close", "XYZ")
    kit.key(close, [1, 5, 9], location=[tuple(rng.normal(size=3)) for _ in range(3)],
            rotation=random_values("XYZ", rng, 3, 0.4),
            scale=[tuple(rng.uniform(0.5, 2, 3)) for _ in range(3)])
    for fc in kit.curves(close):
        co = kit.coords(fc)
        co[2, 0] = 5.00005
        fc.keyframe_points.foreach_set("co", co.ravel())
    items[3:3] = [spin, lonely, broken, negative, noisy, close]
    arm = kit.armature("Rig")
    for j, pb in enumerate(arm.pose.bones):
        pb.rotation_mode = ("QUATERNION", "ZXY", "AXIS_ANGLE")[j]
        kit.key(pb, [1, 4, 9], rotation=random_values(pb.rotation_mode, rng, 3, 0.5),
                location=[tuple(rng.normal(size=3)) for _ in range(3)])
        items.append(pb)
    got = channels.read_items(items)
    assert len(got) == len(items)
    wanted = []                    # read before any frame change (static values)
    for item in items:
        try:
            wanted.append(channels.read_item(item))
        except channels.ChannelError as err:
            wanted.append(err)
    for item, res, want in zip(items, got, wanted, strict=True):
        if isinstance(want, channels.ChannelError):
            assert isinstance(res, channels.ChannelError), channels.item_label(item)
            assert str(res) == str(want) and res.too_few_keys == want.too_few_keys
            continue
        assert isinstance(res, channels.ItemKeys), channels.item_label(item)
        _same_keys(res, want)
        poses, scales = kit.played(item, want.times)
        np.testing.assert_allclose(res.poses, poses, atol=5e-6)
        np.testing.assert_allclose(res.scales, scales, rtol=5e-6)
    errors = {channels.item_label(i): r for i, r in zip(items, got, strict=True)
              if isinstance(r, channels.ChannelError)}
    assert set(errors) == {"Lonely", "Broken", "Negative"}
    assert errors["Lonely"].too_few_keys and not errors["Broken"].too_few_keys
    assert "scale Y is -1" in str(errors["Negative"])
    assert got[3].segment_samples is not None                 # the spin
    np.testing.assert_array_equal(got[8].times, np.float32([1, 5, 5.00005]))
    noise = got[7].scales[:, 1] - kit.coords(kit.fcurve(noisy, "scale", 1))[:, 1]
    assert np.abs(noise).max() > 1e-3
    with pytest.raises(ValueError, match="cyclic"):
        channels.read_items(items, cyclic="SOMETIMES")


def test_read_items_of_many_bones_of_one_action(kit):
    """Enough bones that their F-curves are looked up in one pass over the action."""
    rng = np.random.default_rng(41)
    names = [f"Bone{i:02d}" for i in range(40)]
    arm = kit.armature("Many", bones=names)
    for i, name in enumerate(names[:-1]):                  # the last bone stays unkeyed
        pb = arm.pose.bones[name]
        pb.rotation_mode = "XYZ"
        kit.key(pb, [1 + i % 3, 6, 11], location=[tuple(rng.normal(size=3)) for _ in range(3)],
                rotation={1: list(rng.normal(0, 0.3, 3))})
    bones = list(arm.pose.bones)
    got = channels.read_items(bones)
    assert isinstance(got[-1], channels.ChannelError) and got[-1].too_few_keys
    assert str(got[-1]).startswith("Many: Bone39: ")
    for i, (pb, keys) in enumerate(zip(bones[:-1], got[:-1], strict=True)):
        assert keys.label == f"Many: {pb.name}"
        np.testing.assert_array_equal(keys.times, [1 + i % 3, 6, 11])
        assert keys.keyed == {"location": (True,) * 3, "rotation": (False, True, False),
                              "scale": (False,) * 3}
        poses, _ = kit.played(pb, keys.times)
        np.testing.assert_allclose(keys.poses, poses, atol=5e-6)
