"""Reading keyed transforms (blender/read.py) against Blender's own data and evaluation.

Oracles: ``scene.frame_set`` then ``matrix_basis`` (what Blender plays) and
``FCurve.evaluate``. F-curve values are float32 in Blender, so values are compared at
about 1e-6.
"""

from __future__ import annotations

import math

import bpy
import numpy as np
import pytest
from channel_checks import (
    ROTATION_MODES,
    evaluated,
    modifiers_muted,
    random_values,
    rot_attr,
    rotation_angle,
    same_keys,
)
from mathutils import Quaternion

from liesub_addon.blender.items import ChannelError, item_label
from liesub_addon.blender.read.keys import ItemKeys, read_item, read_items

pytestmark = pytest.mark.bpy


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
    keys = read_item(ob)
    assert keys.label == "Cube" and keys.rotation_mode == mode
    np.testing.assert_array_equal(keys.times, frames)
    poses, scales = kit.played(ob, frames)
    np.testing.assert_allclose(keys.poses, poses, atol=5e-6)
    np.testing.assert_allclose(keys.scales, scales, rtol=5e-6)
    assert keys.poses.shape == (4, 4, 4) and keys.scales.shape == (4, 3)
    assert not keys.cyclic and keys.period is None
    # Random keys may turn far between keys: when sampled for the played motion (KEYED),
    # the samples are what Blender plays.
    played_path = read_item(ob, rotation_path="KEYED").segment_samples
    if played_path is not None:
        m = played_path.shape[1]
        s = np.linspace(0, 1, m)
        for i in range(3):
            t = frames[i] + s * (frames[i + 1] - frames[i])
            played, _ = kit.played(ob, t)
            assert rotation_angle(played_path[i, :, :3, :3], played[:, :3, :3]).max() < 1e-5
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
    keys = read_item(hand)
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
    keys = read_item(ob)
    np.testing.assert_array_equal(keys.times, [1, 2, 3, 6, 10])
    assert keys.keyed == {"location": (True, False, False), "rotation": (False, False, True),
                          "scale": (False, True, False)}
    np.testing.assert_allclose(keys.poses[:, 1, 3], -2.0)
    np.testing.assert_allclose(keys.poses[:, 2, 3], 7.0)
    np.testing.assert_allclose(keys.scales[:, [0, 2]], [[2.0, 4.0]] * 5)
    poses, scales = kit.played(ob, keys.times)
    np.testing.assert_allclose(keys.poses, poses, atol=5e-6)
    np.testing.assert_allclose(keys.scales, scales, rtol=5e-6)


def test_value_changing_modifiers_are_not_read(kit):
    """The keys are the control poses: a Generator on location x (played 2 + 0.5 frame) is
    not read into them, at the curve's own keys and at a frame keyed only on another
    curve; the modifier and every flag are left as they were."""
    ob = kit.empty("Mod")
    kit.key(ob, [1, 11], location={0: [0.0, 1.0]}, interpolation="LINEAR")
    kit.key(ob, [6], scale={1: [2.0]})
    fc = kit.fcurve(ob, "location", 0)
    gen = fc.modifiers.new("GENERATOR")
    gen.coefficients = (2.0, 0.5)          # value -> 2 + 0.5 * frame (additive off)
    before = kit.snapshot(ob)
    played, _ = kit.played(ob, [1, 6, 11])
    np.testing.assert_allclose(played[:, 0, 3], [2.5, 5.0, 7.5], atol=1e-6)
    keys = read_item(ob)
    np.testing.assert_array_equal(keys.times, [1, 6, 11])
    np.testing.assert_allclose(keys.poses[:, 0, 3], [0.0, 0.5, 1.0], atol=1e-6)
    assert kit.snapshot(ob) == before and not gen.mute
    np.testing.assert_allclose(kit.played(ob, [6])[0][0, 0, 3], 5.0, atol=1e-6)


def test_too_few_keys(kit):
    ob = kit.empty("Lonely")
    with pytest.raises(ChannelError) as err:
        read_item(ob)
    assert err.value.too_few_keys and "Lonely" in str(err.value)
    kit.key(ob, [4], location=[(1, 2, 3)])
    kit.key(ob, [4], rotation=[(0, 0, 1)])
    with pytest.raises(ChannelError) as err:
        read_item(ob)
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
    with pytest.raises(ChannelError) as err:
        read_item(ob)
    assert not err.value.too_few_keys
    msg = str(err.value)
    assert msg.startswith("Broken: ")
    expect = {"nan": "not finite", "inf": "not finite", "clamped_inf": "not finite",
              "zero_scale": "scale Z is 0",
              "negative_scale": "scale Z changes sign at frame 9 (from 1 to -1)",
              "zero_quat": "quaternion is zero"}[bad]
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
    with pytest.raises(ChannelError, match="Shared: is linked from the library"):
        read_item(linked)
    # An override whose action still lives in the library cannot be written either.
    bpy.context.scene.collection.objects.link(linked)
    over = linked.override_create(remap_local_usages=True)
    with pytest.raises(ChannelError, match="action .* is linked"):
        read_item(over)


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
        keys = read_item(pb)
        np.testing.assert_array_equal(keys.times, [f + i for f in frames])
        poses, scales = kit.played(pb, keys.times)
        np.testing.assert_allclose(keys.poses, poses, atol=5e-6)
        np.testing.assert_allclose(keys.scales, scales, rtol=5e-6)


# ------------------------------------------------------------------------------ cyclic


def test_cyclic_with_closing_key(kit):
    ob = kit.empty("Loop", "QUATERNION")
    frames = [1, 6, 11, 21]
    rot = [(1, 0, 0, 0), tuple(Quaternion((0, 0, 1), 2.0)), tuple(Quaternion((0, 1, 0), 1.0)),
           (1, 0, 0, 0)]
    kit.key(ob, frames, location=[(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 0, 0)], rotation=rot)
    kit.add_cycles(ob)
    keys = read_item(ob)
    assert keys.cyclic and keys.period == 20.0
    np.testing.assert_array_equal(keys.times, [1, 6, 11])
    assert keys.poses.shape == (3, 4, 4)
    # Forced open: all four keys.
    keys_open = read_item(ob, cyclic="OFF")
    assert not keys_open.cyclic and keys_open.period is None and len(keys_open.times) == 4


def test_cyclic_without_closing_key_uses_mean_spacing(kit):
    ob = kit.empty("Open")
    kit.key(ob, [0, 4, 12], location=[(0, 0, 0), (1, 0, 0), (1, 1, 0)])
    keys = read_item(ob)
    assert not keys.cyclic
    kit.add_cycles(ob)
    keys = read_item(ob)
    assert keys.cyclic and keys.period == pytest.approx(12 * 3 / 2)
    assert len(keys.times) == 3
    # cyclic="ON" without any modifier: the same rule.
    for fc in kit.curves(ob):
        fc.modifiers.remove(fc.modifiers[0])
    keys = read_item(ob, cyclic="ON")
    assert keys.cyclic and keys.period == pytest.approx(18.0)


def test_cyclic_action_frame_range(kit):
    ob = kit.empty("Range")
    kit.key(ob, [1, 5, 9], location=[(0, 0, 0), (1, 0, 0), (1, 1, 0)])
    act = ob.animation_data.action
    act.use_frame_range = True
    act.frame_start, act.frame_end = 1, 13
    act.use_cyclic = True
    keys = read_item(ob)
    assert keys.cyclic and keys.period == pytest.approx(12.0)


def test_cycle_of_one_distinct_pose_is_read_open(kit):
    ob = kit.empty("Rotor", "XYZ")
    kit.key(ob, [1, 21], rotation=[(0, 0, 0), (0, 0, 2 * math.pi)], interpolation="LINEAR")
    kit.add_cycles(ob)
    keys = read_item(ob)
    assert not keys.cyclic and keys.period is None
    np.testing.assert_array_equal(keys.times, [1, 21])
    turned = rotation_angle(keys.segment_samples[0, :-1, :3, :3],
                            keys.segment_samples[0, 1:, :3, :3]).sum()
    assert turned == pytest.approx(2 * math.pi, abs=1e-4)


# -------------------------------------------------------- key values read vs evaluated


def test_values_at_union_times_are_what_the_fcurves_evaluate_to(kit):
    """Curves keyed at different frames, modifiers, near-duplicate keys: every channel value
    at the union key times is Blender's FCurve.evaluate there with the value-changing
    modifiers muted (the keys' own values); Cycles keeps acting."""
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
    stepped = kit.fcurve(ob, "scale", 1).modifiers.new("STEPPED")   # changes them between
    stepped.frame_step = 4.0
    gen = kit.fcurve(ob, "location", 0).modifiers.new("GENERATOR")
    gen.coefficients = (0.5, 0.25)
    gen.mute = True                                            # muted: no effect
    # Location z: keys 0.00005 frame apart, set without update() (Blender would merge them);
    # FCurve.evaluate at 5.0 gives the value of one of the two.
    kp = kit.fcurve(ob, "location", 2).keyframe_points
    kp.clear()
    kp.add(4)
    kp.foreach_set("co", np.float32([1, 4.0, 5, 1.0, 5.00005, 3.0, 13, -4.0]))
    before = kit.snapshot(ob)
    keys = read_item(ob)
    assert kit.snapshot(ob) == before
    assert (noise.mute, stepped.mute, gen.mute) == (False, False, True)
    np.testing.assert_array_equal(keys.times,
                                  np.float32([1, 2, 3, 5, 5.00005, 5.005, 9, 13, 20]))
    with modifiers_muted(kit.curves(ob)):
        for col, (attr, index) in enumerate([("location", 0), ("location", 1),
                                             ("location", 2)]):
            want = evaluated(kit.fcurve(ob, attr, index), keys.times)
            np.testing.assert_array_equal(keys.poses[:, col, 3], want)
        for index in range(3):
            want = evaluated(kit.fcurve(ob, "rotation_euler", index), keys.times)
            np.testing.assert_array_equal(keys.rotation_values[:, index], want)
            want = evaluated(kit.fcurve(ob, "scale", index), keys.times)
            np.testing.assert_array_equal(keys.scales[:, index], want)
        bare = kit.played(ob, keys.times)
    # Scale x holds its key values (the noise would move them); the Stepped modifier would
    # hold scale y at frame 1's value until frame 5; the Cycles modifier repeats loc y.
    sx = kit.coords(kit.fcurve(ob, "scale", 0))
    np.testing.assert_array_equal(keys.scales[[0, 3, 6, 7], 0], sx[:, 1])
    with_noise = evaluated(kit.fcurve(ob, "scale", 0), sx[:, 0])
    assert np.abs(with_noise - sx[:, 1]).max() > 1e-3
    assert keys.scales[2, 1] != pytest.approx(kit.fcurve(ob, "scale", 1).evaluate(3.0))
    assert keys.poses[0, 1, 3] == pytest.approx(kit.fcurve(ob, "location", 1).evaluate(18.0))
    np.testing.assert_allclose(keys.poses, bare[0], atol=5e-6)
    np.testing.assert_allclose(keys.scales, bare[1], rtol=5e-6)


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
    keys = read_item(ob)
    np.testing.assert_array_equal(keys.times, frames)
    attr = rot_attr(mode)
    for index in range(len(keys.keyed["rotation"])):
        want = evaluated(kit.fcurve(ob, attr, index), frames)
        np.testing.assert_array_equal(keys.rotation_values[:, index], want)
    for index in range(3):
        np.testing.assert_array_equal(keys.poses[:, index, 3],
                                      evaluated(kit.fcurve(ob, "location", index), frames))
        np.testing.assert_array_equal(keys.scales[:, index],
                                      evaluated(kit.fcurve(ob, "scale", index), frames))
    # Easing interpolations bound nothing: followed as played (KEYED), the intervals are
    # sampled, as Blender plays them.
    samples = read_item(ob, rotation_path="KEYED").segment_samples
    assert samples is not None
    s = np.linspace(0, 1, samples.shape[1])
    for i in range(len(frames) - 1):
        played, _ = kit.played(ob, frames[i] + s * (frames[i + 1] - frames[i]))
        assert rotation_angle(samples[i, :, :3, :3], played[:, :3, :3]).max() < 1e-5


# ---------------------------------------------------------- reading many items at once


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
    got = read_items(items)
    assert len(got) == len(items)
    wanted = []                    # read before any frame change (static values)
    for item in items:
        try:
            wanted.append(read_item(item))
        except ChannelError as err:
            wanted.append(err)
    for item, res, want in zip(items, got, wanted, strict=True):
        if isinstance(want, ChannelError):
            assert isinstance(res, ChannelError), item_label(item)
            assert str(res) == str(want) and res.too_few_keys == want.too_few_keys
            continue
        assert isinstance(res, ItemKeys), item_label(item)
        same_keys(res, want)
        with modifiers_muted(kit.curves(item)):         # the keys' own motion
            poses, scales = kit.played(item, want.times)
        np.testing.assert_allclose(res.poses, poses, atol=5e-6)
        np.testing.assert_allclose(res.scales, scales, rtol=5e-6)
    errors = {item_label(i): r for i, r in zip(items, got, strict=True)
              if isinstance(r, ChannelError)}
    assert set(errors) == {"Lonely", "Broken", "Negative"}
    assert errors["Lonely"].too_few_keys and not errors["Broken"].too_few_keys
    assert "scale Y changes sign at frame 5" in str(errors["Negative"])
    assert got[3].segment_samples is not None                 # the spin
    np.testing.assert_array_equal(got[8].times, np.float32([1, 5, 5.00005]))
    # The noise is not read: the keys' own values (played, it moves them).
    sy = kit.coords(kit.fcurve(noisy, "scale", 1))
    np.testing.assert_array_equal(got[7].scales[:, 1], sy[:, 1])
    assert np.abs(kit.played(noisy, sy[:, 0])[1][:, 1] - sy[:, 1]).max() > 1e-3
    with pytest.raises(ValueError, match="cyclic"):
        read_items(items, cyclic="SOMETIMES")
    with pytest.raises(ValueError, match="rotation_path"):
        read_items(items, rotation_path="LONGEST")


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
    got = read_items(bones)
    assert isinstance(got[-1], ChannelError) and got[-1].too_few_keys
    assert str(got[-1]).startswith("Many: Bone39: ")
    for i, (pb, keys) in enumerate(zip(bones[:-1], got[:-1], strict=True)):
        assert keys.label == f"Many: {pb.name}"
        np.testing.assert_array_equal(keys.times, [1 + i % 3, 6, 11])
        assert keys.keyed == {"location": (True,) * 3, "rotation": (False, True, False),
                              "scale": (False,) * 3}
        poses, _ = kit.played(pb, keys.times)
        np.testing.assert_allclose(keys.poses, poses, atol=5e-6)


# --------------------------------------------------------- bad items in one batch (masks)


def _bad_batch(kit):
    """Items with one or two problems each, and good items between them:
    {name: (item, expected message part, reason)} and the good items."""
    rng = np.random.default_rng(50)

    def keyed(name, mode="XYZ", frames=(1, 5, 9)):
        ob = kit.empty(name, mode)
        kit.key(ob, list(frames), location=[tuple(rng.normal(size=3)) for _ in frames],
                rotation=random_values(mode, rng, len(frames), 0.4),
                scale=[tuple(rng.uniform(0.5, 2, 3)) for _ in frames])
        return ob

    bad = {}
    good = [keyed("Good0"), keyed("Good1", "QUATERNION"), keyed("Good2", "ZXY", (2, 4, 7, 9))]
    ob = keyed("NanKey")                        # two bad keys: the first curve's counts
    kit.fcurve(ob, "scale", 0).keyframe_points[0].co = (1.0, float("nan"))
    kit.fcurve(ob, "location", 2).keyframe_points[2].co = (9.0, float("inf"))
    bad["NanKey"] = (ob, "the F-curve location[2] has a key that is not finite "
                     "(frame 9.0, value", "not_finite")
    ob = keyed("TwoKeysBad")                    # within one curve: its first bad key
    co = kit.coords(kit.fcurve(ob, "rotation_euler", 1))
    co[1, 1], co[2, 1] = np.inf, np.nan
    kit.fcurve(ob, "rotation_euler", 1).keyframe_points.foreach_set("co", co.ravel())
    bad["TwoKeysBad"] = (ob, "rotation_euler[1] has a key that is not finite (frame 5.0, "
                         "value inf)", "not_finite")
    ob = keyed("Flat")                          # scale X and Z bad: the first frame's first
    kit.fcurve(ob, "scale", 2).keyframe_points[1].co = (5.0, 0.0)
    kit.fcurve(ob, "scale", 0).keyframe_points[2].co = (9.0, 0.0)
    kit.fcurve(ob, "scale", 0).keyframe_points[1].co = (5.0, -1.0)
    bad["Flat"] = (ob, "scale X changes sign at frame 5 (from", "scale_sign")
    ob = keyed("Thin")                          # a mirrored axis (kept) and a zero scale
    kit.fcurve(ob, "scale", 2).keyframe_points[1].co = (5.0, 0.0)
    for k in kit.fcurve(ob, "scale", 1).keyframe_points:
        k.co.y = -k.co.y
    bad["Thin"] = (ob, "scale Z is 0 at frame 5; scale must not be zero", "bad_scale")
    ob = keyed("ZeroQ", "QUATERNION")           # zero quaternion and bad scale: scale first
    for i in range(4):
        kit.fcurve(ob, "rotation_quaternion", i).keyframe_points[1].co = (5.0, 0.0)
    kit.fcurve(ob, "scale", 1).keyframe_points[2].co = (9.0, 0.0)
    bad["ZeroQ"] = (ob, "scale Y is 0 at frame 9", "bad_scale")
    ob = keyed("OnlyZeroQ", "QUATERNION")
    for i in range(4):
        kit.fcurve(ob, "rotation_quaternion", i).keyframe_points[2].co = (9.0, 0.0)
    bad["OnlyZeroQ"] = (ob, "the rotation quaternion is zero at frame 9", "zero_quaternion")
    ob = kit.empty("One")
    kit.key(ob, [3], location=[(1, 2, 3)])
    bad["One"] = (ob, "has only one key on its transform channels", "too_few_keys")
    bad["None"] = (kit.empty("None"), "has no keys on its transform channels",
                   "too_few_keys")
    ob = kit.empty("NanStatic")                 # an unkeyed channel that is not finite
    kit.key(ob, [1, 5], location={0: [0.0, 1.0]})
    ob.rotation_euler[1] = float("nan")
    bad["NanStatic"] = (ob, "rotation[1] is not a finite number", "not_finite")
    ob = kit.empty("Between", "XYZ")            # fine keys, not finite between two of them
    kit.key(ob, [1, 11], rotation=[(0, 0, 0), (0, 0, 7.0)])
    k0, k1 = kit.fcurve(ob, "rotation_euler", 2).keyframe_points
    k0.handle_right_type = k1.handle_left_type = "FREE"
    k0.handle_right, k1.handle_left = (4.0, 3e38), (8.0, 3e38)   # overflow float32 between
    gen = kit.fcurve(ob, "rotation_euler", 2).modifiers.new("GENERATOR")
    gen.coefficients = (1.0, 1.0)               # muted while read: no part in it
    bad["Between"] = (ob, "evaluates to a value that is not finite between two keys",
                      "not_finite")
    return bad, good


def test_bad_items_in_one_batch_each_get_their_first_problem(kit):
    bad, good = _bad_batch(kit)
    items = [good[0], *[b[0] for b in list(bad.values())[:5]], good[1],
             *[b[0] for b in list(bad.values())[5:]], good[2]]
    alone = {}
    for item in items:                          # KEYED: the played motion is sampled
        try:
            alone[item.name] = read_item(item, rotation_path="KEYED")
        except ChannelError as err:
            alone[item.name] = err
    got = read_items(items, rotation_path="KEYED")
    for item, res in zip(items, got, strict=True):
        want = alone[item.name]
        if item.name in bad:
            _, text, reason = bad[item.name]
            assert isinstance(res, ChannelError), item.name
            assert res.label == item.name and res.reason == reason, (item.name, res)
            assert text in res.message, (item.name, res.message)
            assert str(res) == f"{item.name}: {res.message}" == str(want)
            assert res.too_few_keys == (reason == "too_few_keys")
        else:
            assert isinstance(res, ItemKeys), (item.name, res)
            same_keys(res, want)
    # The good items read exactly as in a batch of their own, in any order.
    for res, want in zip(read_items(good[::-1], rotation_path="KEYED"),
                         [alone[g.name] for g in good[::-1]], strict=True):
        same_keys(res, want)
    for g, res in zip(good, [r for i, r in zip(items, got, strict=True) if i in good],
                      strict=True):
        poses, scales = kit.played(g, res.times)
        np.testing.assert_allclose(res.poses, poses, atol=5e-6)
        np.testing.assert_allclose(res.scales, scales, rtol=5e-6)


def test_linked_item_in_a_batch_is_named_and_the_others_read(kit, tmp_path):
    ob = kit.empty("Shared")
    kit.key(ob, [1, 5], location=[(0, 0, 0), (1, 1, 1)])
    path = str(tmp_path / "lib.blend")
    bpy.data.libraries.write(path, {ob})
    bpy.ops.wm.read_factory_settings(use_empty=True)
    with bpy.data.libraries.load(path, link=True) as (_, dst):
        dst.objects = ["Shared"]
    kit.scene = bpy.context.scene
    local = kit.empty("Local")
    kit.key(local, [1, 5, 9], location=[(0, 0, 0), (2, 0, 0), (2, 1, 0)])
    got = read_items([bpy.data.objects["Shared"], local])
    assert got[0].reason == "linked" and str(got[0]).startswith("Shared: is linked")
    same_keys(got[1], read_item(local))
