"""What a run refines and what it writes: shared actions (refused, or single_user copies),
holds, static channels, the frame range and key types (the operator and the batch entry)."""

from __future__ import annotations

import os
import subprocess
import sys
import types

import bpy
import helpers as h
import numpy as np
import pytest

from liesub_addon import core
from liesub_addon.blender.read import scope

pytestmark = pytest.mark.bpy

FRAMES = [1.0 + 4.0 * i for i in range(11)]          # 1, 5, ..., 41


@pytest.fixture
def scene():
    return h.reset_scene()


def refine(**kw):
    return bpy.ops.anim.liesub_subdivide("EXEC_DEFAULT", **kw)


def refused(**kw) -> str:
    """Run the operator, which must refuse; returns its error message."""
    with pytest.raises(RuntimeError) as info:
        refine(**kw)
    return str(info.value)


def moving(name, frames=FRAMES, seed=3, hold=None):
    """An XYZ Euler object keyed on location and rotation at ``frames`` (Bezier); with
    ``hold=(a, e)`` keys a..e are one pose."""
    rng = np.random.default_rng(seed)
    n = len(frames)
    loc = np.cumsum(rng.uniform(-1.0, 1.0, size=(n, 3)), axis=0)
    rot = np.cumsum(rng.uniform(-0.3, 0.3, size=(n, 3)), axis=0)
    if hold is not None:
        a, e = hold
        loc[a:e + 1] = loc[a]
        rot[a:e + 1] = rot[a]
    obj = h.new_object(name, "XYZ")
    h.insert_keys(obj, frames, location=[tuple(v) for v in loc],
                  rotation=[tuple(v) for v in rot])
    return obj


def share(src, *others):
    """Make ``others`` play ``src``'s action (on 4.4+ on its slot)."""
    for other in others:
        ad = other.animation_data_create()
        ad.action = src.animation_data.action
        if h.SLOTTED:
            ad.action_slot = src.animation_data.action_slot


KEY_PROPS = ("co", "handle_left", "handle_right", "interpolation", "type",
             "handle_left_type", "handle_right_type", "easing")


def key_state(fc):
    """Every kept property of every key of an F-curve."""
    return [tuple(tuple(getattr(k, p)) if p in ("co", "handle_left", "handle_right")
                  else getattr(k, p) for p in KEY_PROPS) for k in fc.keyframe_points]


def states(obj):
    return {(fc.data_path, fc.array_index): key_state(fc) for fc in h.id_fcurves(obj)}


# ------------------------------------------------------------------------ shared actions
def test_shared_action_is_refused_naming_the_other_user(scene):
    a, b = moving("A"), h.new_object("B")
    share(a, b)
    before = states(a)
    h.select_objects([a])
    assert "also played by 'B'" in refused()
    assert states(a) == before
    # the reason and the message, from the refine step itself
    from liesub_addon.blender.items import ChannelError
    from liesub_addon.blender.refine import plan as refine_step

    with pytest.raises(ChannelError) as info:
        refine_step.plan_items([a], refine_step.Options(), prepare=True)
    err = info.value
    assert err.reason == "shared_action" and err.label == "A"
    assert "'B'" in err.message and "Single User" in err.message


def test_single_user_gives_the_selected_object_its_own_copy(scene):
    a, b = moving("A"), h.new_object("B")
    share(a, b)
    action = a.animation_data.action
    slot = a.animation_data.action_slot.identifier if h.SLOTTED else None
    before = states(b)
    h.select_objects([a])
    assert refine(single_user=True, keep_original=False) == {"FINISHED"}
    assert b.animation_data.action == action and states(b) == before
    copy = a.animation_data.action
    assert copy != action and copy.name == f"{action.name}.A"
    if h.SLOTTED:
        assert a.animation_data.action_slot.identifier == slot
    assert len(h.key_frames(a)) > len(FRAMES)


def test_single_user_copies_are_undone_when_the_run_fails(scene):
    a, b = moving("A"), h.new_object("B")
    share(a, b)
    bad = moving("Bad", seed=4)
    h.fcurve(bad, "location", 0).keyframe_points[2].co.y = float("nan")
    action = a.animation_data.action
    names = set(bpy.data.actions.keys())
    h.select_objects([a, bad])
    assert "Bad" in refused(single_user=True)
    assert a.animation_data.action == action
    assert set(bpy.data.actions.keys()) == names


def test_single_user_makes_no_copy_when_nothing_is_refined(scene):
    a, b = moving("A"), h.new_object("B")
    share(a, b)
    action = a.animation_data.action
    names = set(bpy.data.actions.keys())
    h.select_objects([a])
    assert refine(single_user=True, frame_range="CUSTOM", frame_start=2,
                  frame_end=4) == {"CANCELLED"}
    assert a.animation_data.action == action
    assert set(bpy.data.actions.keys()) == names


def test_all_users_selected_are_refined_once(scene):
    a, b = moving("A"), h.new_object("B")
    share(a, b)
    h.select_objects([a, b])
    assert refine(scheme="FOUR_POINT", rounds=2) == {"FINISHED"}
    run = h.last_run()
    assert run.items == ["A", "B"]
    assert run.keys_written == 6 * (4 * (len(FRAMES) - 1) + 1)   # one item's keys
    assert a.animation_data.action == b.animation_data.action
    np.testing.assert_array_equal(h.key_frames(a), h.key_frames(b))


def test_bones_of_one_armature_are_not_shared_but_two_armatures_are(scene):
    arm = h.new_armature("RigA", ["Root", "Arm"])
    for pb in arm.pose.bones:
        h.insert_keys(pb, [1, 11, 21], location=[(0, 0, 0), (1, 0, 0), (1, 1, 0)])
    bpy.ops.object.mode_set(mode="POSE")
    h.select_bones(arm, ["Root"])
    assert refine(rounds=1) == {"FINISHED"}
    bpy.ops.object.mode_set(mode="OBJECT")
    other = h.new_armature("RigB", ["Root", "Arm"])
    share(arm, other)
    from liesub_addon.blender.items import ChannelError
    from liesub_addon.blender.refine import plan as refine_step

    with pytest.raises(ChannelError) as info:
        refine_step.plan_items([arm.pose.bones["Arm"]], refine_step.Options(), prepare=True)
    assert info.value.reason == "shared_action" and "'RigB'" in info.value.message
    # the same bone of both armatures: one set of F-curves, refined once
    plans, _ = refine_step.plan_items([arm.pose.bones["Arm"], other.pose.bones["Arm"]],
                                      refine_step.Options(), prepare=True)
    assert [p.keys.label for p in plans] == ["RigA: Arm"]
    assert plans[0].shared_with == ["RigB: Arm"]


# ------------------------------------------------------------------------------- holds
def test_a_hold_stays_exactly_still(scene):
    obj = moving("Holder", hold=(3, 6))                  # frames 13 .. 25
    keyed, _ = h.evaluated_poses(obj, FRAMES)
    h.select_objects([obj])
    assert refine(scheme="CUBIC_BSPLINE", rounds=3) == {"FINISHED"}
    frames = h.key_frames(obj)
    inside = frames[(frames >= 13) & (frames <= 25)]
    assert set(FRAMES[3:7]) <= set(inside.tolist())
    for attr in ("location", "rotation_euler"):
        for j in range(3):
            fc = h.fcurve(obj, attr, j)
            values = [fc.evaluate(t) for t in np.linspace(13, 25, 25)]
            assert values == [values[0]] * len(values)
    # the moving stretch before the hold: refined on its own, ending at the hold's pose
    alone = core.refine_keys(FRAMES[:4], keyed[:4], np.ones((4, 3)), "cubic_bspline", 3)
    P, _ = h.evaluated_poses(obj, alone.times)
    np.testing.assert_allclose(P, alone.poses, atol=2e-5)


def test_without_keep_holds_a_bspline_drifts_through_the_hold(scene):
    obj = moving("Drifter", hold=(3, 6))
    h.select_objects([obj])
    assert refine(scheme="CUBIC_BSPLINE", rounds=3, keep_holds=False) == {"FINISHED"}
    fc = h.fcurve(obj, "location", 0)
    values = np.array([fc.evaluate(t) for t in np.linspace(13, 25, 25)])
    assert np.ptp(values) > 1e-3


# ---------------------------------------------------------------------- static channels
def test_static_channels_keep_their_keys(scene):
    obj = moving("Keyed")
    h.insert_keys(obj, FRAMES, scale=[(1.0, 1.0, 1.0)] * len(FRAMES))
    before = {j: key_state(h.fcurve(obj, "scale", j)) for j in range(3)}
    h.select_objects([obj])
    assert refine(rounds=2) == {"FINISHED"}
    for j in range(3):
        assert key_state(h.fcurve(obj, "scale", j)) == before[j]
    assert len(h.key_coords(h.fcurve(obj, "location", 0))) > len(FRAMES)


# --------------------------------------------------------------------------- key types
def test_keys_at_the_key_times_keep_their_type_and_new_keys_are_generated(scene):
    obj = moving("Typed")
    for fc in h.curves(obj):
        fc.keyframe_points[2].type = "BREAKDOWN"
        fc.keyframe_points[5].type = "EXTREME"
    h.select_objects([obj])
    assert refine(scheme="FOUR_POINT", rounds=2) == {"FINISHED"}
    for fc in h.curves(obj):
        kinds = {k.co.x: k.type for k in fc.keyframe_points}
        assert kinds[FRAMES[2]] == "BREAKDOWN" and kinds[FRAMES[5]] == "EXTREME"
        assert kinds[FRAMES[0]] == "KEYFRAME"
        others = {t for t in kinds if t not in FRAMES}
        assert others and {kinds[t] for t in others} == {"GENERATED"}


# ------------------------------------------------------------------------- frame range
def _check_range(obj, before, lo, hi, rounds=3):
    for fc in h.curves(obj):
        old = before[(fc.data_path, fc.array_index)]
        new = key_state(fc)
        kept_old = [k for k in old if k[0][0] < lo or k[0][0] > hi]
        kept_new = [k for k in new if k[0][0] < lo or k[0][0] > hi]
        assert kept_new == kept_old                          # outside: exactly as they were
        ends_old = [k[0] for k in old if k[0][0] in (lo, hi)]
        ends_new = [k[0] for k in new if k[0][0] in (lo, hi)]
        assert ends_new == ends_old                          # the range's ends: exactly
        inside = [k for k in new if lo <= k[0][0] <= hi]
        assert len(inside) == 2 ** rounds * (hi - lo) / 4 + 1
        assert {k[3] for k in inside[:-1]} == {"LINEAR"}
    # continuous joins: the played motion near each end stays near the end's pose
    P, _ = h.evaluated_poses(obj, [lo - 0.25, lo, lo + 0.25, hi - 0.25, hi, hi + 0.25])
    step = np.abs(np.diff(P[:, :3, 3], axis=0)).max(axis=1)
    assert max(step[[0, 1, 3, 4]]) < 0.2


def test_custom_range_replaces_only_the_keys_inside(scene):
    obj = moving("Ranged")
    before = states(obj)
    h.select_objects([obj])
    assert refine(frame_range="CUSTOM", frame_start=9, frame_end=29) == {"FINISHED"}
    _check_range(obj, before, 9, 29)


def test_custom_range_with_an_interpolatory_scheme_and_whole_frames(scene):
    obj = moving("Framed")
    before = states(obj)
    h.select_objects([obj])
    assert refine(scheme="FOUR_POINT", key_placement="FRAMES", frame_range="CUSTOM",
                  frame_start=10, frame_end=30) == {"FINISHED"}   # keys 13 .. 29 inside
    _check_range(obj, before, 13, 29, rounds=2)                   # every frame: 4 per gap


def test_selected_keys_range(scene):
    obj = moving("Selected")
    for fc in h.curves(obj):
        for k in fc.keyframe_points:
            k.select_control_point = False
    fc = h.fcurve(obj, "location", 1)
    fc.keyframe_points[3].select_control_point = True      # frame 13
    fc.keyframe_points[7].select_control_point = True      # frame 29
    before = states(obj)
    h.select_objects([obj])
    assert refine(frame_range="SELECTED_KEYS") == {"FINISHED"}
    # the selection is part of the kept state; the outside keys stayed unselected
    _check_range(obj, before, 13, 29)


def test_selected_keys_range_skips_items_without_selected_keys(scene):
    a, b = moving("WithKeys"), moving("NoKeys", seed=5)
    for obj in (a, b):
        for fc in h.curves(obj):
            for k in fc.keyframe_points:
                k.select_control_point = False
    h.fcurve(a, "location", 0).keyframe_points[2].select_control_point = True
    h.fcurve(a, "location", 0).keyframe_points[6].select_control_point = True
    before = states(b)
    h.select_objects([a, b])
    assert refine(frame_range="SELECTED_KEYS") == {"FINISHED"}
    run = h.last_run()
    assert run.items == ["WithKeys"]
    assert any("NoKeys" in m and "no selected keys" in m for m in run.skipped)
    assert states(b) == before


def test_preview_range(scene):
    obj = moving("Previewed")
    before = states(obj)
    h.select_objects([obj])
    scene.use_preview_range = False
    assert "no preview range" in refused(frame_range="PREVIEW")
    assert states(obj) == before
    scene.use_preview_range = True
    scene.frame_preview_start, scene.frame_preview_end = 17, 33
    assert refine(frame_range="PREVIEW") == {"FINISHED"}
    _check_range(obj, before, 17, 33)


def test_no_preview_range_message(scene):
    from liesub_addon.blender.refine import plan as refine_step

    obj = moving("Previewed")
    scene.use_preview_range = False
    with pytest.raises(refine_step.PlanError, match="no preview range"):
        refine_step.plan_items([obj], refine_step.Options(frame_range="PREVIEW"),
                               scene=scene)


def test_range_with_fewer_than_two_keys_is_skipped(scene):
    obj = moving("Sparse")
    before = states(obj)
    h.select_objects([obj])
    assert refine(frame_range="CUSTOM", frame_start=6, frame_end=8) == {"CANCELLED"}
    assert states(obj) == before
    assert "fewer than two keys in the frame range" in h.last_run().skipped[0]


def test_menus_default_to_selected_keys_when_keys_are_selected(scene):
    obj = moving("Menu")
    h.select_objects([obj])
    for fc in h.curves(obj):
        for k in fc.keyframe_points:
            k.select_control_point = False

    def context(area):
        return types.SimpleNamespace(area=None if area is None else types.SimpleNamespace(
            type=area), mode="OBJECT", selected_objects=[obj])

    assert scope.menu_frame_range(context("GRAPH_EDITOR"), "ALL") == "ALL"
    h.fcurve(obj, "location", 0).keyframe_points[1].select_control_point = True
    for area in ("GRAPH_EDITOR", "DOPESHEET_EDITOR"):
        assert scope.menu_frame_range(context(area), "ALL") == "SELECTED_KEYS"
    assert scope.menu_frame_range(context("VIEW_3D"), "ALL") == "ALL"
    assert scope.menu_frame_range(context(None), "CUSTOM") == "CUSTOM"


# ------------------------------------------------------------------------ batch entry
BUILD = r"""
import os, sys
sys.path.insert(0, sys.argv[2])
import bpy
import helpers as h
import test_refine_scope as t
h.reset_scene()
a, b = t.moving("SharedA"), h.new_object("SharedB")
t.share(a, b)
t.moving("Ranged", seed=7)
bpy.ops.wm.save_as_mainfile(filepath=sys.argv[1])
h._unregister_at_exit()
sys.stdout.flush()
os._exit(0)
"""


@pytest.mark.bpy_module
def test_batch_single_user_and_frame_range(tmp_path):
    src = tmp_path / "in.blend"
    proc = subprocess.run([sys.executable, "-c", BUILD, str(src), str(h.REPO / "tests/blender")],
                          capture_output=True, text=True, cwd=h.REPO,
                          env=dict(os.environ, PYTHONPATH=str(h.REPO)))
    assert src.is_file(), proc.stdout + proc.stderr
    original = h.dump_keys(src)
    refused = h.run_python(["-m", "liesub_addon.batch", str(src), "--objects", "SharedA",
                            "--output", str(tmp_path / "no.blend")], module=True)
    assert refused.returncode == 1
    assert "SharedB" in refused.stdout + refused.stderr
    assert not (tmp_path / "no.blend").exists()
    out = tmp_path / "out.blend"
    done = h.run_python(["-m", "liesub_addon.batch", str(src), "--objects", "SharedA",
                         "Ranged", "--single-user", "--frame-range", "custom",
                         "--frame-start", "9", "--frame-end", "29", "--output", str(out)],
                        module=True)
    assert done.returncode == 0, done.stdout + done.stderr
    data = h.dump_keys(out)
    assert data["SharedB"] == original["SharedB"]
    assert any(name.endswith(".SharedA") for name in data["__actions__"])
    for name in ("SharedA", "Ranged"):
        for path, keys in data[name].items():
            old = np.array(original[name][path])
            new = np.array(keys)
            outside_old = old[(old[:, 0] < 9) | (old[:, 0] > 29)]
            outside_new = new[(new[:, 0] < 9) | (new[:, 0] > 29)]
            np.testing.assert_array_equal(outside_new, outside_old)
            assert np.sum((new[:, 0] >= 9) & (new[:, 0] <= 29)) == 8 * 5 + 1


# ---------------------------------------------------------------- cycles, modes, bones
def test_a_cyclic_item_with_a_hold_stays_periodic(scene):
    obj = moving("Looper", frames=FRAMES[:6], hold=(1, 2))       # frames 5 .. 9 held
    last = FRAMES[5]
    for fc in h.curves(obj):                                     # the last key closes it
        fc.keyframe_points[5].co.y = fc.keyframe_points[0].co.y
        fc.modifiers.new("CYCLES")
    h.select_objects([obj])
    assert refine(rounds=2) == {"FINISHED"}
    for fc in h.curves(obj):
        co = h.key_coords(fc)
        assert co[0, 0] == FRAMES[0] and co[-1, 0] == last
        assert co[0, 1] == co[-1, 1]
        held = co[(co[:, 0] >= 5) & (co[:, 0] <= 9), 1]
        assert np.all(held == held[0])


def test_range_on_a_cyclic_item_keeps_the_keys_outside(scene):
    obj = moving("Cycler")
    for fc in h.curves(obj):
        fc.modifiers.new("CYCLES")
    before = states(obj)
    h.select_objects([obj])
    assert refine(frame_range="CUSTOM", frame_start=9, frame_end=29) == {"FINISHED"}
    _check_range(obj, before, 9, 29)


def test_quaternion_range_continues_the_keyed_signs(scene):
    obj = h.new_object("Quat", "QUATERNION")
    rng = np.random.default_rng(11)
    Rs = h.random_rotations(rng, len(FRAMES), 0.5)
    qs = []
    for R in Rs:
        q = np.array(R.to_quaternion())
        qs.append(-q)                                   # the keyed sign: w < 0 here
    h.insert_keys(obj, FRAMES, rotation=[tuple(q) for q in qs],
                  location=[(float(i), 0.0, 0.0) for i in range(len(FRAMES))])
    before = states(obj)
    h.select_objects([obj])
    assert refine(frame_range="CUSTOM", frame_start=13, frame_end=33) == {"FINISHED"}
    _check_range(obj, before, 13, 33)
    w = h.key_coords(h.fcurve(obj, "rotation_quaternion", 0))[:, 1]
    assert np.all(w < 0)


def test_selected_keys_of_a_pose_bone(scene):
    arm = h.new_armature("Rig", ["Root", "Arm"])
    rng = np.random.default_rng(2)
    for pb in arm.pose.bones:
        pb.rotation_mode = "XYZ"
        h.insert_keys(pb, FRAMES, location=[tuple(v) for v in rng.uniform(-1, 1, (11, 3))],
                      rotation=[tuple(v) for v in rng.uniform(-0.5, 0.5, (11, 3))])
    bone = arm.pose.bones["Arm"]
    for fc in h.id_fcurves(arm):
        for k in fc.keyframe_points:
            k.select_control_point = False
    h.item_fcurve(bone, "location", 2).keyframe_points[2].select_control_point = True
    h.item_fcurve(bone, "location", 2).keyframe_points[6].select_control_point = True
    root_before = {j: key_state(h.item_fcurve(arm.pose.bones["Root"], "location", j))
                   for j in range(3)}
    before = {(fc.data_path, fc.array_index): key_state(fc) for fc in h.curves(bone)}
    bpy.ops.object.mode_set(mode="POSE")
    h.select_bones(arm, ["Root", "Arm"])
    assert refine(frame_range="SELECTED_KEYS") == {"FINISHED"}
    assert h.last_run().items == ["Rig: Arm"]              # Root has no selected keys
    for j in range(3):
        assert key_state(h.item_fcurve(arm.pose.bones["Root"], "location", j)) == \
            root_before[j]
    _check_range(bone, before, 9, 25)


def test_invoke_from_the_graph_editor_refines_the_selected_keys(scene):
    """invoke() as the Key menu of the Graph Editor runs it (a stand-in operator and
    context: background mode has no editors)."""
    obj = moving("Invoked")
    for fc in h.curves(obj):
        for k in fc.keyframe_points:
            k.select_control_point = k.co.x in (9.0, 21.0)
    h.select_objects([obj])
    op = types.SimpleNamespace(frame_range="ALL", scheme="CUBIC_BSPLINE")
    op.properties = types.SimpleNamespace(is_property_set=lambda name: name != "frame_range"
                                          and name != "tension")
    op.tension, op.tension_scheme = 0.0625, ""
    op.execute = lambda context: {"ran": op.frame_range}
    ctx = types.SimpleNamespace(preferences=bpy.context.preferences,
                                window_manager=bpy.context.window_manager, mode="OBJECT",
                                selected_objects=[obj],
                                area=types.SimpleNamespace(type="GRAPH_EDITOR"))
    assert bpy.types.ANIM_OT_liesub_subdivide.invoke(op, ctx, None) == {"ran": "SELECTED_KEYS"}
    op.frame_range = "ALL"
    ctx.area = types.SimpleNamespace(type="VIEW_3D")
    assert bpy.types.ANIM_OT_liesub_subdivide.invoke(op, ctx, None) == {"ran": "ALL"}


def test_a_hold_after_a_keyed_spin_keeps_the_spun_angle(scene):
    obj = h.new_object("Spin", "XYZ")
    turn = 2 * np.pi
    h.insert_keys(obj, [1, 11, 21, 31, 41],
                  rotation=[(0, 0, 0), (0, 0, turn), (0, 0, turn), (0, 0, 2 * turn),
                            (0, 0, 2.5 * turn)])
    h.select_objects([obj])
    assert refine(scheme="CUBIC_BSPLINE", rounds=2) == {"FINISHED"}
    co = h.key_coords(h.fcurve(obj, "rotation_euler", 2))
    held = co[(co[:, 0] >= 11) & (co[:, 0] <= 21), 1]
    np.testing.assert_allclose(held, turn, atol=1e-5)
    assert np.all(held == held[0])
    assert np.all(np.diff(co[:, 1]) >= -1e-6)            # the spins still turn one way
    assert co[-1, 1] == pytest.approx(2.5 * turn, abs=1e-5)


def test_a_range_over_every_key_of_a_cyclic_item_refines_the_cycle(scene):
    a, b = moving("CycleAll", frames=FRAMES[:6]), moving("CycleRef", frames=FRAMES[:6])
    for obj in (a, b):
        for fc in h.curves(obj):
            fc.modifiers.new("CYCLES")
    h.select_objects([a])
    assert refine(frame_range="CUSTOM", frame_start=1, frame_end=21) == {"FINISHED"}
    h.select_objects([b])
    assert refine() == {"FINISHED"}
    for fa, fb in zip(h.curves(a), h.curves(b), strict=True):
        np.testing.assert_array_equal(h.key_coords(fa), h.key_coords(fb))
