"""What the animator keyed is what gets refined: quaternion sign flips, F-modifiers, NLA
strips, mirrored (negative) scale and drivers, through the operator (and the batch entry
once), checked against Blender's own playback (``scene.frame_set`` + ``matrix_basis``), the
keys Blender stores and scipy's rotations."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import bpy
import helpers as h
import numpy as np
import pytest
from channel_checks import rotation_angle
from mathutils import Quaternion

from liesub_addon.blender.items import ChannelError
from liesub_addon.blender.read import keys as read_module
from liesub_addon.blender.read.keys import read_item

pytestmark = pytest.mark.bpy

ATOL = 2e-5  # F-curves store single precision


@pytest.fixture
def scene():
    return h.reset_scene()


def refine(**kw):
    return bpy.ops.anim.liesub_subdivide("EXEC_DEFAULT", **kw)


def quaternions(item):
    """(times, (n, 4)) of the item's rotation_quaternion keys: the key times of its
    densest component curve (a static component keeps its few keys) and every component's
    value there."""
    fcs = [h.item_fcurve(item, "rotation_quaternion", j) for j in range(4)]
    times = max((h.key_coords(fc)[:, 0] for fc in fcs), key=len)
    return times, np.array([[fc.evaluate(t) for fc in fcs] for t in times.tolist()])


def no_sampling(monkeypatch):
    """Make the per-interval F-curve sampling (the played motion) fail if it is used."""
    def refuse(*args, **kwargs):
        raise AssertionError("the played motion was sampled")
    monkeypatch.setattr(read_module, "spin_samples", refuse)


# ------------------------------------------------------------------ quaternion sign flips


FLIP_FRAMES = [1.0, 9.0, 17.0, 25.0, 33.0, 41.0]


def flipped_pair(rng):
    """Two quaternion objects keyed with the same poses: "Clean" with sign-continuous
    quaternions, "Flipped" with the signs of keys 1, 2 and 4 negated (3 flips, as keys
    written from matrices have them)."""
    Rs = h.random_rotations(rng, len(FLIP_FRAMES), max_step=0.9)
    locs = np.cumsum(rng.uniform(-1, 1, (len(FLIP_FRAMES), 3)), axis=0)
    clean_q = []
    for R in Rs:
        clean_q.append(h.rotation_value(R, "QUATERNION", clean_q[-1] if clean_q else None))
    flip = np.array([1, -1, -1, 1, -1, -1.0])
    flipped_q = [tuple(np.array(q) * f) for q, f in zip(clean_q, flip, strict=True)]
    clean = h.new_object("Clean", "QUATERNION")
    h.insert_keys(clean, FLIP_FRAMES, location=locs, rotation=clean_q)
    flipped = h.new_object("Flipped", "QUATERNION")
    h.insert_keys(flipped, FLIP_FRAMES, location=locs, rotation=flipped_q)
    return clean, flipped


def test_sign_flips_are_read_as_poses(scene, monkeypatch):
    """AUTO (the default): a quaternion and its negative are one pose; the flipped object
    is refined exactly as its sign-continuous twin, without sampling, and the report counts
    the flips. The written quaternions are sign-continuous."""
    clean, flipped = flipped_pair(np.random.default_rng(1))
    P0, _ = h.evaluated_poses(flipped, FLIP_FRAMES)
    no_sampling(monkeypatch)
    h.select_objects([clean, flipped])
    assert refine(scheme="FOUR_POINT", rounds=2) == {"FINISHED"}
    run = h.last_run()
    assert run.sign_flips == 3
    assert "3 quaternion sign flips read as poses" in run.message and "Flipped 3" in run.message
    t_clean, q_clean = quaternions(clean)
    t_flip, q_flip = quaternions(flipped)
    np.testing.assert_array_equal(t_flip, t_clean)
    P_clean, _ = h.evaluated_poses(clean, t_clean)
    P_flip, _ = h.evaluated_poses(flipped, t_flip)
    np.testing.assert_allclose(P_flip, P_clean, atol=ATOL)
    # Interpolatory: the original poses are kept at their frames, the short way between.
    np.testing.assert_allclose(P_flip[::4], P0, atol=ATOL)
    assert np.all(np.einsum("ij,ij->i", q_flip[1:], q_flip[:-1]) > 0)
    # Key steps are at most 0.9 rad the short way (2 pi - 0.9 the long way): a quarter of
    # that between dense keys, with the scheme's overshoot, stays far below the long way's.
    steps = rotation_angle(P_flip[:-1, :3, :3], P_flip[1:, :3, :3])
    assert steps.max() < 0.5
    # The played motion agrees with the written keys between them too (LINEAR keys).
    played, _ = h.played(flipped, t_flip)
    np.testing.assert_allclose(played, P_flip, atol=ATOL)


@pytest.mark.parametrize("path, turn", [("KEYED", 2 * math.pi - 0.8), ("SHORTEST", 0.8),
                                        ("AUTO", 0.8)])
def test_keyed_rotation_path_follows_the_long_way(scene, path, turn):
    """KEYED: what Blender plays between flipped keys (nearly a whole turn); SHORTEST and
    AUTO: the short way."""
    obj = h.new_object("Long", "QUATERNION")
    q1 = Quaternion((0, 0, 1), 0.8)
    h.insert_keys(obj, [1.0, 9.0, 17.0], rotation=[(1, 0, 0, 0), tuple(-q1), tuple(-q1)],
                  interpolation="LINEAR")
    h.select_objects([obj])
    assert refine(scheme="FOUR_POINT", rounds=2, rotation_path=path) == {"FINISHED"}
    t, q = quaternions(obj)
    P, _ = h.evaluated_poses(obj, t)
    first = t <= 9.0
    turned = rotation_angle(P[first][:-1, :3, :3], P[first][1:, :3, :3]).sum()
    assert turned == pytest.approx(turn, abs=1e-3)
    assert np.all(np.einsum("ij,ij->i", q[1:], q[:-1]) > 0)
    assert h.last_run().sign_flips == (0 if path == "KEYED" else 1)
    # What Blender plays between the written keys is the refined motion.
    played, _ = h.played(obj, t)
    np.testing.assert_allclose(played, P, atol=ATOL)


@pytest.mark.parametrize("mode", ["XYZ", "AXIS_ANGLE"])
def test_keyed_spins_follow_the_keyed_values_without_sampling(scene, monkeypatch, mode):
    """AUTO: an Euler (or axis-angle) spin keyed 0, 360, 720 degrees with Bezier keys stays
    a spin, from the keyed values alone (no F-curve sampling): the same refined keys as the
    same spin keyed LINEAR, where the keyed values are what Blender plays."""
    frames = [1.0, 21.0, 41.0]
    values = {"XYZ": [(0.0, 0.0, a) for a in (0.0, 2 * math.pi, 4 * math.pi)],
              "AXIS_ANGLE": [(a, 0.0, 0.0, 1.0) for a in (0.0, 2 * math.pi, 4 * math.pi)]}
    bez = h.new_object("Bezier", mode)
    h.insert_keys(bez, frames, rotation=values[mode], location=[(0, 0, 0), (1, 0, 0), (2, 0, 0)])
    lin = h.new_object("Linear", mode)
    h.insert_keys(lin, frames, rotation=values[mode], location=[(0, 0, 0), (1, 0, 0), (2, 0, 0)],
                  interpolation="LINEAR")
    no_sampling(monkeypatch)
    h.select_objects([bez, lin])
    assert refine(scheme="CUBIC_BSPLINE", rounds=2) == {"FINISHED"}
    assert h.last_run().sign_flips == 0
    attr = h.rot_path(mode)
    comp = 2 if mode == "XYZ" else 0
    co_b = h.key_coords(h.item_fcurve(bez, attr, comp))
    co_l = h.key_coords(h.item_fcurve(lin, attr, comp))
    np.testing.assert_allclose(co_b, co_l, atol=1e-5)
    # A uniform spin, one turn per 20 frames, reproduced exactly; the angle keeps growing.
    np.testing.assert_allclose(co_b[:, 1], 2 * math.pi * (co_b[:, 0] - 1.0) / 20.0, atol=1e-4)


# ---------------------------------------------------------------------------- F-modifiers


def test_noise_modifier_is_not_read_into_the_keys(scene):
    """A camera shake: Noise on location (and an additive Generator on a rotation curve),
    refined by an interpolatory scheme: the played pose at every original key frame is the
    same before and after (the modifiers act once, on the refined keys), the modifiers are
    kept with their settings, and nothing else changed."""
    rng = np.random.default_rng(3)
    obj = h.new_object("Camera", "XYZ")
    frames = [1.0, 9.0, 17.0, 25.0, 33.0]
    locs = np.cumsum(rng.uniform(-1, 1, (5, 3)), axis=0)
    rots = [tuple(rng.uniform(-0.4, 0.4, 3)) for _ in frames]
    h.insert_keys(obj, frames, location=locs, rotation=rots)
    for j in range(3):
        noise = h.item_fcurve(obj, "location", j).modifiers.new("NOISE")
        noise.strength, noise.scale, noise.phase = 0.8, 3.0, 1.0 + j
    gen = h.item_fcurve(obj, "rotation_euler", 1).modifiers.new("GENERATOR")
    gen.use_additive = True
    gen.coefficients = (0.1, 0.02)
    settings = [(m.type, m.mute, getattr(m, "strength", None), getattr(m, "phase", None))
                for fc in h.curves(obj) for m in fc.modifiers]
    before, _ = h.played(obj, frames)
    h.select_objects([obj])
    assert refine(scheme="FOUR_POINT", rounds=2) == {"FINISHED"}
    after, _ = h.played(obj, frames)
    np.testing.assert_allclose(after, before, atol=ATOL)
    assert [(m.type, m.mute, getattr(m, "strength", None), getattr(m, "phase", None))
            for fc in h.curves(obj) for m in fc.modifiers] == settings
    # The dense keys hold the original key values at the key frames (no noise in them).
    x = h.key_coords(h.item_fcurve(obj, "location", 0))
    np.testing.assert_allclose(x[::4, 1], locs[:, 0], atol=1e-5)
    assert len(x) == 17


# ---------------------------------------------------------------------------------- NLA


def nla_object(scale=1.5, start=100.0):
    """An object whose keys (action frames 1, 9, 17, 25) were pushed into an NLA strip that
    starts at scene frame ``start`` and plays ``scale`` times slower."""
    rng = np.random.default_rng(4)
    obj = h.new_object("Actor", "QUATERNION")
    frames = [1.0, 9.0, 17.0, 25.0]
    Rs = h.random_rotations(rng, 4)
    q = []
    for R in Rs:
        q.append(h.rotation_value(R, "QUATERNION", q[-1] if q else None))
    h.insert_keys(obj, frames, location=np.cumsum(rng.uniform(-1, 1, (4, 3)), axis=0),
                  rotation=q)
    ad = obj.animation_data
    action = ad.action
    track = ad.nla_tracks.new()
    strip = track.strips.new("Walk", int(start), action)
    strip.name = "Walk"                 # 4.4 names a new strip after its action
    strip.scale = scale
    ad.action = None
    return obj, track, strip


def tweak(obj, track, strip):
    ad = obj.animation_data
    strip.select = True
    ad.nla_tracks.active = track
    ad.use_tweak_mode = True
    assert ad.use_tweak_mode and ad.action == strip.action


def test_nla_strip_outside_tweak_mode_is_skipped_with_how_to(scene):
    obj, _, strip = nla_object()
    before = h.snapshot_curves(h.action_fcurves(strip.action))
    h.select_objects([obj])
    assert refine() == {"CANCELLED"}
    run = h.last_run()
    assert len(run.skipped) == 1
    msg = run.skipped[0]
    assert msg.startswith("Actor: ") and "NLA strip 'Walk'" in msg and "Tab" in msg
    assert "Start Tweaking Strip Actions" in msg
    assert f"to fit it (a fit is not made in tweak mode), make '{strip.action.name}' its " \
        "active action" in msg
    with pytest.raises(ChannelError) as err:
        read_item(obj)
    assert err.value.reason == "nla_strips" and err.value.too_few_keys
    assert h.snapshot_curves(h.action_fcurves(strip.action)) == before


def test_nla_tweak_mode_refines_the_strip_on_whole_scene_frames(scene):
    """Tweaking a strip that starts at frame 100 and plays 1.5 times slower: the keys are
    read in scene time (100, 112, 124, 136), whole-frame placement writes one key per
    scene frame 100..136 (in action time: fractional frames), and what the scene plays at
    the original key frames is unchanged (interpolatory scheme)."""
    obj, track, strip = nla_object()
    scene_keys = [100.0, 112.0, 124.0, 136.0]
    before, _ = h.played(obj, scene_keys)
    tweak(obj, track, strip)
    keys = read_item(obj)
    np.testing.assert_allclose(keys.times, scene_keys, atol=1e-5)
    assert (keys.time_offset, keys.time_scale) == pytest.approx((98.5, 1.5))
    h.select_objects([obj])
    assert refine(scheme="FOUR_POINT", rounds=2, key_placement="FRAMES") == {"FINISHED"}
    t = h.key_coords(h.item_fcurve(obj, "location", 0))[:, 0]
    scene_t = 98.5 + 1.5 * t
    np.testing.assert_allclose(scene_t, np.arange(100.0, 137.0), atol=1e-4)
    assert np.abs(t - np.round(t)).max() > 0.1          # action frames are not whole
    after, _ = h.played(obj, scene_keys)
    np.testing.assert_allclose(after, before, atol=ATOL)
    # The strip's own action holds the refined keys after tweak mode ends.
    obj.animation_data.use_tweak_mode = False
    assert not obj.animation_data.use_tweak_mode and obj.animation_data.action is None
    assert len(h.key_coords([fc for fc in h.action_fcurves(strip.action)
                             if fc.data_path == "location"][0])) == 37


def test_reversed_tweaked_strip_is_refused(scene):
    obj, track, strip = nla_object()
    strip.use_reverse = True
    tweak(obj, track, strip)
    with pytest.raises(ChannelError) as err:
        read_item(obj)
    assert err.value.reason == "reversed_strip" and "Actor" in str(err.value)


# ------------------------------------------------------------------------ mirrored props


def test_mirrored_scale_keeps_its_sign_and_refines_the_magnitude(scene):
    """Scale x keyed at -1, -2, -4, -2 (a mirrored prop): the written scale x is the
    positive twin's, negated; the played pose at the keys is kept (interpolatory)."""
    frames = [1.0, 9.0, 17.0, 25.0]
    objs = {}
    for name, sx in (("Mirror", -1.0), ("Twin", 1.0)):
        ob = h.new_object(name, "XYZ")
        h.insert_keys(ob, frames, location=[(0, 0, 0), (1, 0, 0), (1, 1, 0), (2, 1, 1)],
                      rotation=[(0, 0, 0), (0.2, 0, 0.1), (0.4, 0.3, 0.1), (0.5, 0.2, 0)],
                      scale=[(sx * m, 1.0, 2.0) for m in (1.0, 2.0, 4.0, 2.0)])
        objs[name] = ob
    before, _ = h.played(objs["Mirror"], frames)
    assert np.linalg.det(np.array(objs["Mirror"].matrix_basis)[:3, :3]) < 0
    h.select_objects(list(objs.values()))
    assert refine(scheme="FOUR_POINT", rounds=2) == {"FINISHED"}
    mx = h.key_coords(h.item_fcurve(objs["Mirror"], "scale", 0))
    tx = h.key_coords(h.item_fcurve(objs["Twin"], "scale", 0))
    np.testing.assert_array_equal(mx[:, 0], tx[:, 0])
    np.testing.assert_allclose(mx[:, 1], -tx[:, 1], rtol=1e-6)
    assert np.all(mx[:, 1] < 0)
    # Geometric: between -1 and -2 ... the four-point rule on log |s|, sign kept.
    np.testing.assert_allclose(mx[::4, 1], [-1.0, -2.0, -4.0, -2.0], rtol=1e-6)
    for path in ("location", "rotation_euler"):
        for j in range(3):
            np.testing.assert_allclose(h.key_coords(h.item_fcurve(objs["Mirror"], path, j)),
                                       h.key_coords(h.item_fcurve(objs["Twin"], path, j)),
                                       atol=1e-6)
    after, _ = h.played(objs["Mirror"], frames)
    np.testing.assert_allclose(after, before, atol=ATOL)


def test_scale_changing_sign_is_refused_naming_the_frame(scene):
    ob = h.new_object("Flipper", "XYZ")
    h.insert_keys(ob, [1.0, 9.0, 17.0], location=[(0, 0, 0), (1, 0, 0), (2, 0, 0)],
                  scale=[(1, -1, 1), (1, -2, 1), (1, 0.5, 1)])
    before = h.snapshot(ob)
    h.select_objects([ob])
    with pytest.raises(RuntimeError, match="scale Y changes sign at frame 17"):
        refine()
    assert h.snapshot(ob) == before
    with pytest.raises(ChannelError) as err:
        read_item(ob)
    assert err.value.reason == "scale_sign"


# ---------------------------------------------------------------------------- drivers


def test_drivers_on_keyed_channels_are_named_in_the_report(scene):
    rng = np.random.default_rng(6)
    ob = h.new_object("Driven", "XYZ")
    h.insert_keys(ob, [1.0, 9.0, 17.0], location=np.cumsum(rng.uniform(-1, 1, (3, 3)), axis=0),
                  rotation={2: [0.0, 0.3, 0.5]})
    ob.driver_add("location", 1).driver.expression = "0.5"
    ob.driver_add("rotation_euler", 0).driver.expression = "0.1"   # not keyed: not named
    muted = ob.driver_add("location", 2)
    muted.driver.expression = "1.0"
    muted.mute = True                                             # muted: does not override
    arm = h.new_armature("Rig", ["A", "B"])
    for pb in arm.pose.bones:
        pb.rotation_mode = "QUATERNION"
        h.insert_keys(pb, [1.0, 9.0, 17.0], rotation=[(1, 0, 0, 0), (0.9, 0.3, 0, 0),
                                                      (0.8, 0.3, 0.3, 0.1)])
    arm.driver_add('pose.bones["B"].rotation_quaternion', 3).driver.expression = "0.0"
    bpy.ops.object.mode_set(mode="OBJECT")
    h.select_objects([ob])
    assert refine(rounds=1) == {"FINISHED"}
    run = h.last_run()
    assert run.warnings == ["drivers override the refined keys of Driven: location[1]"]
    assert run.warnings[0] in run.message
    assert len(h.key_coords(h.item_fcurve(ob, "location", 1))) == 5
    h.select_objects([arm])
    bpy.ops.object.mode_set(mode="POSE")
    h.select_bones(arm, ["A", "B"])
    assert refine(rounds=1) == {"FINISHED"}
    assert h.last_run().warnings == [
        "drivers override the refined keys of Rig: B: rotation_quaternion[3]"]


# ------------------------------------------------------------------------- batch entry


BUILD = r"""
import math, os, sys
sys.path.insert(0, sys.argv[2])
import bpy
import helpers as h
from mathutils import Quaternion
h.reset_scene()
flip = h.new_object("Flip", "QUATERNION")
q1 = Quaternion((0, 0, 1), 0.8)
h.insert_keys(flip, [1, 9, 17], rotation=[(1, 0, 0, 0), tuple(-q1), tuple(-q1)],
              interpolation="LINEAR")
shaky = h.new_object("Shaky", "XYZ")
h.insert_keys(shaky, [1, 9, 17, 25], location=[(0, 0, 0), (1, 2, 0), (3, 0, 1), (4, 4, 2)])
for j in range(3):
    h.item_fcurve(shaky, "location", j).modifiers.new("NOISE").strength = 0.7
bpy.ops.wm.save_as_mainfile(filepath=sys.argv[1])
h._unregister_at_exit()
sys.stdout.flush()
os._exit(0)
"""


@pytest.mark.bpy_module
def test_batch_rotation_path_and_noise(tmp_path):
    src = tmp_path / "in.blend"
    proc = subprocess.run([sys.executable, "-c", BUILD, str(src), str(h.REPO / "tests" /
                                                                      "blender")],
                          capture_output=True, text=True, cwd=h.REPO,
                          env=dict(os.environ, PYTHONPATH=str(h.REPO)))
    assert src.is_file(), proc.stdout + proc.stderr
    turned = {}
    for path in ("auto", "keyed"):
        out = tmp_path / f"{path}.blend"
        proc = h.run_python(["-m", "liesub_addon.batch", str(src), "--objects", "Flip",
                             "Shaky", "--scheme", "four_point", "--rounds", "2",
                             "--rotation-path", path, "--output", str(out)], module=True)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert ("1 quaternion sign flip read as poses" in proc.stdout) == (path == "auto")
        data = h.dump_keys(out)
        # a component that is the same at every key keeps its keys (static channel)
        curves = [np.array(data["Flip"][f"rotation_quaternion[{j}]"]) for j in range(4)]
        t = max((c[:, 0] for c in curves), key=len)
        q = np.stack([np.interp(t, c[:, 0], c[:, 1]) for c in curves], axis=1)
        assert np.all(np.einsum("ij,ij->i", q[1:], q[:-1]) > 0)
        R = np.array([np.array(Quaternion(v).normalized().to_matrix()) for v in q[:5]])
        turned[path] = rotation_angle(R[:-1], R[1:]).sum()
        # Noise is not baked into the keys: the original key values at the key frames.
        x = np.array(data["Shaky"]["location[1]"])
        np.testing.assert_allclose(x[::4, 1], [0, 2, 0, 4], atol=1e-6)
    assert turned["auto"] == pytest.approx(0.8, abs=1e-3)
    assert turned["keyed"] == pytest.approx(2 * math.pi - 0.8, abs=1e-3)


def test_strip_fcurves_are_the_strips_own(scene):
    """compat.strip_fcurves: the F-curves a strip plays (4.4+: of its slot only)."""
    from liesub_addon.blender import compat

    a = h.new_object("A")
    h.insert_keys(a, [1, 5], location=[(0, 0, 0), (1, 2, 3)])
    b = h.new_object("B")
    if compat.SLOTTED_ACTIONS:                   # B on another slot of A's action
        b.animation_data_create()
        b.animation_data.action = a.animation_data.action
    h.insert_keys(b, [1, 5], rotation=[(0, 0, 0), (0, 0, 1)])
    strips = {}
    for ob in (a, b):
        want = {(fc.data_path, fc.array_index) for fc in h.id_fcurves(ob)}
        ad = ob.animation_data
        strips[ob.name] = ad.nla_tracks.new().strips.new("S", 1, ad.action)
        ad.action = None
        got = {(fc.data_path, fc.array_index) for fc in compat.strip_fcurves(strips[ob.name])}
        assert got == want and got
    assert {fc.data_path for fc in compat.strip_fcurves(strips["B"])} == {"rotation_euler"}


def test_spin_differences_are_the_cores_path_differences(scene):
    """item_groups computes the differences of all spin items together (rotation sub-steps
    once): the same as core.path_differences of each item in its group, SE(3) for a spin in
    place, SO(3) x R3 (with a note) for a spin with sideways travel."""
    from liesub_addon.blender.refine import plan as refine_module
    from liesub_addon.core import path_differences

    frames = [1.0, 11.0, 21.0, 31.0]
    items = []
    for name, travel, mode in (("InPlace", 0.0, "XYZ"), ("Travel", 3.0, "XYZ"),
                               ("InPlace2", 0.0, "ZXY"), ("AA", 1.0, "AXIS_ANGLE")):
        ob = h.new_object(name, mode)
        if mode == "AXIS_ANGLE":
            rot = [(a, 0.2, 0.1, 1.0) for a in (0.0, 7.0, 13.0, 20.0)]
        else:
            rot = [(0.1 * i, 0.05 * i, a) for i, a in enumerate((0.0, 7.0, 13.0, 20.0))]
        h.insert_keys(ob, frames, rotation=rot,
                      location=[(travel * i, 0.0, 0.1 * i) for i in range(4)])
        items.append(ob)
    keys = [read_item(ob) for ob in items]
    assert all(k.segment_samples is not None for k in keys)
    options = refine_module.Options()
    got = refine_module.item_groups(keys, options)
    assert [g for g, _, _ in got] == ["SE3", "SO3xR3", "SE3", "SO3xR3"]
    assert got[1][2] and "Travel" in got[1][2] and got[0][2] is None
    for k, (group, diffs, _) in zip(keys, got, strict=True):
        np.testing.assert_allclose(diffs, path_differences(k.segment_samples, group),
                                   atol=1e-9)
        assert refine_module.item_group(k, options)[0] == group


def test_preview_draws_a_mirrored_prop_where_blender_puts_it(scene):
    from liesub_addon.blender.refine import plan as refine_module
    from liesub_addon.blender.ui import preview

    ob = h.new_object("Mirror", "XYZ")
    frames = [1.0, 9.0, 17.0]
    h.insert_keys(ob, frames, location=[(0, 0, 0), (1, 0, 0), (1, 1, 0)],
                  scale=[(-1, 1, 1), (-2, 1, 1), (-1.5, 1, 1)])
    h.select_objects([ob])
    (item,) = preview.compute(bpy.context, refine_module.Options(scheme="FOUR_POINT"))
    for frame, M in zip(frames, item.keys, strict=True):
        bpy.context.scene.frame_set(int(frame))
        bpy.context.view_layer.update()
        np.testing.assert_allclose(M, np.array(ob.matrix_world), atol=1e-5)
    assert np.all(np.linalg.det(item.refined[:, :3, :3]) < 0)


def test_report_names_a_few_items_and_counts_the_rest(scene):
    q1 = Quaternion((0, 0, 1), 0.5)
    objs = []
    for i in range(5):
        ob = h.new_object(f"F{i}", "QUATERNION")
        h.insert_keys(ob, [1.0, 9.0], rotation=[(1, 0, 0, 0), tuple(-q1)],
                      location=[(0, 0, 0), (1, 0, 0)])
        if i < 4:
            ob.driver_add("location", 2 - i % 3).driver.expression = "0.0"
        objs.append(ob)
    h.select_objects(objs)
    assert refine(rounds=1) == {"FINISHED"}
    run = h.last_run()
    assert run.sign_flips == 5
    assert "5 quaternion sign flips read as poses, the short way (F0 1, F1 1, F2 1 and 2 " \
           "more items)" in run.message
    assert len(run.warnings) == 4 and run.warnings[3].endswith("F3: location[2]")
    assert run.message.endswith("; and 1 more warnings")


# ------------------------------------------------------------------ constraints, drivers
def path_camera():
    """A camera empty moved by a Follow Path constraint along a curve animated over frames
    1 .. 100 (no keys of its own)."""
    curve = bpy.data.curves.new("Track", "CURVE")
    curve.dimensions = "3D"
    spline = curve.splines.new("BEZIER")
    spline.bezier_points.add(3)
    for i, p in enumerate(spline.bezier_points):
        p.co = (3.0 * i, 2.0 * (i % 2), 0.5 * i)
        p.handle_left_type = p.handle_right_type = "AUTO"
    track = bpy.data.objects.new("Track", curve)
    bpy.context.scene.collection.objects.link(track)
    curve.use_path = True
    curve.path_duration = 100
    curve.resolution_u = 64     # Blender follows the path as a polyline of this resolution
    curve.eval_time = 0.0
    curve.keyframe_insert("eval_time", frame=1)
    curve.eval_time = 100.0
    curve.keyframe_insert("eval_time", frame=100)
    cam = h.new_object("PathCam", "XYZ")
    c = cam.constraints.new("FOLLOW_PATH")
    c.name = "Along"
    c.target = track
    c.use_curve_follow = True
    return cam


def test_an_item_moved_by_constraints_is_skipped_with_how_to_bake_it(scene):
    """No keys, a Follow Path constraint: the run skips it, naming the constraint and the
    bake; baked as the message says, it fits and plays the path within the tolerance."""
    from liesub_addon import api

    cam = path_camera()
    frames = np.arange(1, 101)
    path = h.world_matrices(cam, frames)
    for run in (api.refine([cam]), api.fit([cam])):
        assert run.items[0].status == "skipped"
        (msg,) = run.items[0].warnings
        assert "constraints act on it ('Along')" in msg
        assert "Object > Animation > Bake Action, with Visual Keying and Clear Constraints" in msg
    with pytest.raises(ChannelError) as err:
        read_item(cam)
    assert err.value.reason == "constrained" and err.value.too_few_keys
    h.select_objects([cam])
    assert bpy.ops.nla.bake(frame_start=1, frame_end=100, visual_keying=True,
                            clear_constraints=True, bake_types={"OBJECT"}) == {"FINISHED"}
    assert len(cam.constraints) == 0
    rep = api.fit([cam]).items[0]
    assert rep.status == "refined" and rep.fit_met and rep.fit_dense_keys == 100
    assert rep.fit_controls < 60
    played = h.world_matrices(cam, frames)
    gap = np.linalg.norm(played[:, :3, 3] - path[:, :3, 3], axis=1).max()
    assert gap <= rep.fit_error_distance * 1e-3 + 2e-5 <= rep.fit_tolerance_distance * 1e-3 + 2e-5


def test_a_bone_moved_by_a_constraint_names_the_pose_bake(scene):
    arm = h.new_armature("Rig", ["Arm"])
    target = h.new_object("Target")
    h.insert_keys(target, [1, 50], location=[(0, 0, 0), (1, 2, 3)])
    pb = arm.pose.bones["Arm"]
    c = pb.constraints.new("COPY_LOCATION")
    c.target = target
    with pytest.raises(ChannelError) as err:
        read_item(pb)
    assert err.value.reason == "constrained"
    assert "Pose > Animation > Bake Action" in err.value.message
    assert f"constraints act on it ('{c.name}')" in err.value.message


def test_an_item_whose_transform_channels_are_driven_is_skipped_with_how_to_bake_it(scene):
    ob = h.new_object("Driven")
    fc = ob.driver_add("location", 2)
    fc.driver.expression = "frame * 0.1"
    other = ob.driver_add("hide_render")       # not a transform channel: not named
    other.driver.expression = "0"
    with pytest.raises(ChannelError) as err:
        read_item(ob)
    assert err.value.reason == "driven" and err.value.too_few_keys
    assert "drivers set them (location[2])" in err.value.message
    assert "Bake Action, with Visual Keying)" in err.value.message
    # an unkeyed item with neither: the plain message
    plain = h.new_object("Still")
    with pytest.raises(ChannelError) as err:
        read_item(plain)
    assert err.value.reason not in ("driven", "constrained")
