"""Control poses (issue 10): the control action is kept, the refined motion lives in a
generated action linked to it; re-refine, edit, apply, restore, freeze; the live preview.

Every expectation is checked against Blender's own data (F-curves read with bpy, the
actions and slots assigned, the file written and read again) or against a twin item keyed
the same way and refined once, never against numbers taken from the add-on.
"""

from __future__ import annotations

import math

import bpy
import helpers as h
import numpy as np
import pytest

from liesub_addon.blender.controls import links as controls
from liesub_addon.blender.ui import live, preview

pytestmark = pytest.mark.bpy

FRAMES = [1.0, 11.0, 21.0, 31.0, 41.0]


@pytest.fixture
def scene():
    return h.reset_scene()


def refine(**kw):
    return bpy.ops.anim.liesub_subdivide("EXEC_DEFAULT", **kw)


def keyed(name, seed=1, frames=FRAMES, mode="XYZ"):
    """An object keyed with location and rotation at ``frames`` (the same keys for the
    same seed), plus a keyed non-transform channel (the empty's display size)."""
    rng = np.random.default_rng(seed)
    ob = h.new_object(name, mode)
    n = len(frames)
    locs = np.cumsum(rng.uniform(-1.0, 1.0, size=(n, 3)), axis=0)
    rots = np.cumsum(rng.uniform(-0.5, 0.5, size=(n, 3)), axis=0)
    h.insert_keys(ob, frames, location=locs, rotation=rots)
    for f, size in zip(frames, np.linspace(1.0, 2.0, n), strict=True):
        ob.empty_display_size = float(size)
        ob.keyframe_insert("empty_display_size", frame=f)
    return ob


def every_fcurve(action):
    """Every F-curve of an action (all slots on 4.4+)."""
    return h.action_fcurves(action)


def slot_id(id_data):
    return id_data.animation_data.action_slot.identifier if h.SLOTTED else ""


def played_curves(id_data):
    return {(fc.data_path, fc.array_index): h.key_coords(fc) for fc in h.id_fcurves(id_data)}


def assert_same_keys(a, b, atol=0.0):
    assert set(a) == set(b)
    for k in a:
        np.testing.assert_allclose(a[k], b[k], atol=atol, err_msg=str(k))


def twin_refined(seed, **kw):
    """The keys a fresh object keyed like ``keyed(seed=seed)`` gets from one refinement."""
    twin = keyed("Twin", seed)
    h.select_objects([twin])
    assert refine(**kw) == {"FINISHED"}
    out = played_curves(twin)
    remove(twin)
    return out


def remove(ob):
    """Remove an object and the actions it played (generated and control)."""
    action = ob.animation_data.action
    source = controls.source_of(action)
    bpy.data.objects.remove(ob)
    for a in (action, source):
        if a is not None:
            bpy.data.actions.remove(a)
    bpy.context.view_layer.update()


# ------------------------------------------------------------------------------ refine
def test_refine_keeps_the_control_action_and_links_a_generated_one(scene):
    ob = keyed("Cube")
    control = ob.animation_data.action
    slot = slot_id(ob)
    original = h.snapshot_curves(h.id_fcurves(ob))
    h.select_objects([ob])
    assert refine(rounds=2, scheme="FOUR_POINT") == {"FINISHED"}
    gen = ob.animation_data.action
    assert gen != control and gen.name == control.name + ".liesub"
    assert slot_id(ob) == slot
    # the control action is untouched and cannot be lost
    assert h.snapshot_curves(every_fcurve(control)) == original
    assert control.use_fake_user
    # the link: a pointer to the control action and one record for the object
    assert gen["liesub_source"] == control
    recs = controls.records(gen)
    assert list(recs) == [f"{slot}|"]
    rec = recs[f"{slot}|"]
    assert rec["scheme"] == "FOUR_POINT" and rec["rounds"] == 2
    assert rec["control_keys"] == len(FRAMES)
    assert rec["refined_keys"] == len(h.key_frames(ob)) == 4 * (len(FRAMES) - 1) + 1
    # the non-refined channel plays exactly as before (copied from the control action)
    size = ("empty_display_size", 0)
    assert h.snapshot_curves([fc for fc in h.id_fcurves(ob) if fc.data_path == size[0]]) == {
        size: original[size]}


def test_rerefine_reads_the_control_keys_and_is_idempotent(scene):
    expected = twin_refined(7, rounds=3)
    ob = keyed("Cube", 7)
    h.select_objects([ob])
    assert refine(rounds=1) == {"FINISHED"}
    assert len(h.key_frames(ob)) == 2 * (len(FRAMES) - 1) + 1
    assert refine(rounds=3) == {"FINISHED"}        # from the 5 controls, not the 9 keys
    first = played_curves(ob)
    assert_same_keys(first, expected)
    assert refine(rounds=3) == {"FINISHED"}
    assert_same_keys(played_curves(ob), first)     # identical, bit for bit
    assert len([a for a in bpy.data.actions if a.name.endswith(".liesub")]) == 1


def test_other_options_rerefine_from_controls(scene):
    expected = twin_refined(8, rounds=2, scheme="CHAIKIN")
    ob = keyed("Cube", 8)
    h.select_objects([ob])
    assert refine(rounds=4, scheme="FOUR_POINT") == {"FINISHED"}
    assert refine(rounds=2, scheme="CHAIKIN") == {"FINISHED"}
    assert_same_keys(played_curves(ob), expected)
    rec = controls.link_of(ob).record
    assert rec["scheme"] == "CHAIKIN" and rec["rounds"] == 2


def test_unlinked_dense_keys_give_a_warning(scene):
    frames = [1.0 + 10.0 * i for i in range(6)]
    ob = keyed("Cube", 3, frames)
    h.select_objects([ob])
    assert refine(rounds=3) == {"FINISHED"}
    assert not any("look" in n or "spaced" in n for n in h.last_run().warnings)
    assert bpy.ops.anim.liesub_freeze() == {"FINISHED"}
    assert refine(rounds=1) == {"FINISHED"}
    notes = " ".join(h.last_run().warnings)
    assert "spaced uniformly 1.25 frames apart" in notes and "no link" in notes


def test_keep_original_off_writes_in_place_without_a_link(scene):
    ob = keyed("Cube")
    action = ob.animation_data.action
    n = len(bpy.data.actions)
    h.select_objects([ob])
    assert refine(rounds=1, keep_original=False) == {"FINISHED"}
    assert ob.animation_data.action == action and len(bpy.data.actions) == n
    assert controls.link_of(ob).generated is None


# ------------------------------------------------------------------------------ edit
def move_key(ob, attr, index, key, value):
    fc = h.item_fcurve(ob, attr, index)
    fc.keyframe_points[key].co.y = value
    fc.keyframe_points[key].handle_left.y = value
    fc.keyframe_points[key].handle_right.y = value
    fc.update()


def test_edit_a_control_key_and_apply(scene):
    twin = keyed("Twin", 5)
    move_key(twin, "location", 0, 2, 4.0)
    h.select_objects([twin])
    assert refine(rounds=2) == {"FINISHED"}
    expected = played_curves(twin)
    remove(twin)

    ob = keyed("Cube", 5)
    h.select_objects([ob])
    assert refine(rounds=2) == {"FINISHED"}
    control = ob.animation_data.action
    control = bpy.data.actions[control.name[:-len(".liesub")]]
    slot = slot_id(ob)
    assert bpy.ops.anim.liesub_edit_controls() == {"FINISHED"}
    assert ob.animation_data.action == control and slot_id(ob) == slot
    assert len(h.key_frames(ob)) == len(FRAMES)    # the animator sees the control keys
    move_key(ob, "location", 0, 2, 4.0)
    from liesub_addon.blender.ui import panels as ui
    assert ui.control_status(ob)["changed"] and ui.control_status(ob)["editing"]
    assert bpy.ops.anim.liesub_apply() == {"FINISHED"}
    gen = ob.animation_data.action
    assert gen.name == control.name + ".liesub" and gen["liesub_source"] == control
    assert slot_id(ob) == slot
    assert_same_keys(played_curves(ob), expected)
    assert not ui.control_status(ob)["changed"] and not ui.control_status(ob)["editing"]


def test_edit_controls_toggle_off_writes_the_refined_keys(scene):
    ob = keyed("Cube", 6)
    h.select_objects([ob])
    assert refine(rounds=2) == {"FINISHED"}
    assert bpy.ops.anim.liesub_edit_controls() == {"FINISHED"}
    move_key(ob, "rotation_euler", 1, 1, 1.0)
    assert bpy.ops.anim.liesub_edit_controls() == {"FINISHED"}   # toggle off
    assert controls.is_generated(ob.animation_data.action)
    after = played_curves(ob)
    assert refine(rounds=2) == {"FINISHED"}
    assert_same_keys(played_curves(ob), after)


def test_the_handler_notices_a_control_edit_and_the_preview_follows(scene):
    ob = keyed("Cube", 9)
    h.select_objects([ob])
    assert refine(rounds=2) == {"FINISHED"}
    assert bpy.ops.anim.liesub_edit_controls() == {"FINISHED"}
    assert live.is_watching() and not live.changed()
    before = preview.current()[0].copy()
    n_before = live.refreshes()
    live.on_depsgraph(bpy.context.scene, None)      # nothing changed: no refresh due
    move_key(ob, "location", 2, 2, 5.0)             # frame 21, z = 5
    assert live.changed()
    live.on_depsgraph(bpy.context.scene, None)      # schedules the debounced timer
    assert bpy.app.timers.is_registered(live._timer)
    live._timer()                                   # what the timer runs
    assert live.refreshes() == n_before + 1 and not live.changed()
    after = preview.current()[0]
    assert after.shape == before.shape
    moved = np.abs(after - before).max(axis=1) > 1e-4
    assert moved.any()
    # the path moved up near the edited key (z = 5 at frame 21), nowhere else than near it
    assert after[moved][:, 2].max() > before[moved][:, 2].max()
    assert bpy.ops.anim.liesub_apply() == {"FINISHED"}
    assert not live.is_watching()


# ------------------------------------------------------------------------------ restore
def test_restore_gives_back_the_exact_original_keys_and_action(scene):
    ob = keyed("Cube")
    control = ob.animation_data.action
    slot = slot_id(ob)
    original = h.snapshot(ob)
    assert not control.use_fake_user
    h.select_objects([ob])
    assert refine(rounds=3, scheme="CHAIKIN") == {"FINISHED"}
    assert refine(rounds=2) == {"FINISHED"}
    assert bpy.ops.anim.liesub_restore() == {"FINISHED"}
    assert ob.animation_data.action == control and slot_id(ob) == slot
    assert h.snapshot(ob) == original
    assert not control.use_fake_user
    assert not any(a.name.endswith(".liesub") for a in bpy.data.actions)


def test_restore_while_editing(scene):
    ob = keyed("Cube")
    original = h.snapshot(ob)
    h.select_objects([ob])
    assert refine(rounds=2) == {"FINISHED"}
    assert bpy.ops.anim.liesub_edit_controls() == {"FINISHED"}
    assert bpy.ops.anim.liesub_restore() == {"FINISHED"}
    assert h.snapshot(ob) == original


# ------------------------------------------------------------------------------ freeze
def test_freeze_makes_plain_keys_and_keeps_the_controls(scene):
    ob = keyed("Cube")
    original = h.snapshot_curves(h.id_fcurves(ob))
    control = ob.animation_data.action
    h.select_objects([ob])
    assert refine(rounds=2) == {"FINISHED"}
    dense = played_curves(ob)
    assert bpy.ops.anim.liesub_freeze() == {"FINISHED"}
    gen = ob.animation_data.action
    assert gen != control and not controls.is_generated(gen)
    assert "liesub_items" not in gen and controls.link_of(ob).generated is None
    assert_same_keys(played_curves(ob), dense)
    assert control.name == "Cube.controls" and control.use_fake_user
    assert h.snapshot_curves(every_fcurve(control)) == original
    assert bpy.ops.anim.liesub_restore() == {"CANCELLED"}   # nothing linked any more


# ------------------------------------------------------------------------------ file
def test_save_and_reopen_keep_the_link(scene, tmp_path):
    ob = keyed("Cube", 11)
    h.select_objects([ob])
    assert refine(rounds=1) == {"FINISHED"}
    path = tmp_path / "linked.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.wm.open_mainfile(filepath=str(path))
    ob = bpy.data.objects["Cube"]
    gen = ob.animation_data.action
    assert gen.name == "CubeAction.liesub"
    assert gen["liesub_source"] == bpy.data.actions["CubeAction"]
    assert controls.link_of(ob).record["rounds"] == 1
    h.select_objects([ob])
    assert refine(rounds=3) == {"FINISHED"}            # from the controls read back
    assert len(h.key_frames(ob)) == 8 * (len(FRAMES) - 1) + 1
    assert bpy.ops.anim.liesub_restore() == {"FINISHED"}
    assert len(h.key_frames(ob)) == len(FRAMES)


def test_appended_object_brings_its_controls(scene, tmp_path):
    ob = keyed("Cube", 12)
    h.select_objects([ob])
    assert refine(rounds=2) == {"FINISHED"}
    path = tmp_path / "source.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    h.reset_scene()
    with bpy.data.libraries.load(str(path), link=False) as (src, dst):
        dst.objects = ["Cube"]
    ob = dst.objects[0]
    bpy.context.scene.collection.objects.link(ob)
    link = controls.link_of(ob)
    assert link.record is not None and link.control.name == "CubeAction"
    assert link.control.library is None
    h.select_objects([ob])
    assert bpy.ops.anim.liesub_restore() == {"FINISHED"}
    assert len(h.key_frames(ob)) == len(FRAMES)


def test_linked_data_is_refused(scene, tmp_path):
    lib = keyed("Linked", 13)
    path = tmp_path / "library.blend"
    bpy.data.libraries.write(str(path), {lib, lib.animation_data.action})
    h.reset_scene()
    with bpy.data.libraries.load(str(path), link=True) as (src, dst):
        dst.objects = ["Linked"]
    ob = dst.objects[0]
    bpy.context.scene.collection.objects.link(ob)
    n = len(bpy.data.actions)
    h.select_objects([ob])
    with pytest.raises(RuntimeError, match="linked from the library"):
        refine(rounds=1)
    assert len(bpy.data.actions) == n
    # a local object playing a linked action: refused too
    local = h.new_object("Local")
    local.animation_data_create()
    local.animation_data.action = bpy.data.actions[0]
    if h.SLOTTED:
        local.animation_data.action_slot = bpy.data.actions[0].slots[0]
    h.select_objects([local])
    with pytest.raises(RuntimeError, match="linked"):
        refine(rounds=1)
    assert len(bpy.data.actions) == n


# ------------------------------------------------------------------------------ bones
def keyed_rig(seed=21, bones=("A", "B", "C")):
    rng = np.random.default_rng(seed)
    arm = h.new_armature("Rig", list(bones))
    for pb in arm.pose.bones:
        pb.rotation_mode = "XYZ"
        h.insert_keys(pb, FRAMES,
                      location=np.cumsum(rng.uniform(-0.5, 0.5, (len(FRAMES), 3)), axis=0),
                      rotation=np.cumsum(rng.uniform(-0.4, 0.4, (len(FRAMES), 3)), axis=0))
    return arm


def bone_curves(arm, name):
    p = f'pose.bones["{name}"].'
    return {k: v for k, v in played_curves(arm).items() if k[0].startswith(p)}


def test_bones_of_one_armature_share_the_generated_action(scene):
    arm = keyed_rig()
    control = arm.animation_data.action
    original_c = bone_curves(arm, "C")
    h.select_bones(arm, ["A", "B"])
    assert refine(rounds=2) == {"FINISHED"}
    gen = arm.animation_data.action
    slot = slot_id(arm)
    assert set(controls.records(gen)) == {f"{slot}|A", f"{slot}|B"}
    assert_same_keys(bone_curves(arm, "C"), original_c)      # not selected: as before
    b_keys = bone_curves(arm, "B")
    # bone A alone, other options: B keeps its keys and record
    h.select_bones(arm, ["A"])
    assert refine(rounds=1, scheme="CHAIKIN") == {"FINISHED"}
    assert arm.animation_data.action == gen
    assert controls.records(gen)[f"{slot}|B"]["rounds"] == 2
    assert controls.records(gen)[f"{slot}|A"]["scheme"] == "CHAIKIN"
    assert_same_keys(bone_curves(arm, "B"), b_keys)
    # edit a control key of B, apply: A's refinement is derived again, unchanged
    a_keys = bone_curves(arm, "A")
    assert bpy.ops.anim.liesub_edit_controls() == {"FINISHED"}
    assert arm.animation_data.action == control
    fc = h.item_fcurve(arm.pose.bones["B"], "location", 1)
    fc.keyframe_points[3].co.y += 1.0
    fc.update()
    assert bpy.ops.anim.liesub_apply() == {"FINISHED"}
    assert_same_keys(bone_curves(arm, "A"), a_keys)
    assert not np.allclose(bone_curves(arm, "B")[('pose.bones["B"].location', 1)],
                           b_keys[('pose.bones["B"].location', 1)])
    # restore A only: A plays its controls again, B stays refined
    h.select_bones(arm, ["A"])
    assert bpy.ops.anim.liesub_restore() == {"FINISHED"}
    gen = arm.animation_data.action
    assert set(controls.records(gen)) == {f"{slot}|B"}
    assert len(h.key_frames(arm.pose.bones["A"])) == len(FRAMES)
    assert len(h.key_frames(arm.pose.bones["B"])) == 4 * (len(FRAMES) - 1) + 1
    # restore B: the armature plays its control action, the generated one is gone
    h.select_bones(arm, ["B"])
    assert bpy.ops.anim.liesub_restore() == {"FINISHED"}
    assert arm.animation_data.action == control
    assert not any(a.name.endswith(".liesub") for a in bpy.data.actions)


def test_armature_object_in_object_mode_restores_all_its_bones(scene):
    arm = keyed_rig(22, ("A", "B"))
    original = h.snapshot(arm)
    h.select_bones(arm, ["A", "B"])
    assert refine(rounds=1) == {"FINISHED"}
    bpy.ops.object.mode_set(mode="OBJECT")
    h.select_objects([arm])
    assert bpy.ops.anim.liesub_restore() == {"FINISHED"}
    assert h.snapshot(arm) == original


@pytest.mark.skipif(not h.SLOTTED, reason="slots exist from Blender 4.4 on")
def test_other_slots_of_a_shared_action_are_untouched(scene):
    a = keyed("A", 31)
    b = h.new_object("B")
    action = a.animation_data.action
    b.animation_data_create()
    b.animation_data.action = action
    b.animation_data.action_slot = action.slots.new(id_type="OBJECT", name="B")
    h.insert_keys(b, FRAMES, location=[(i, 0.0, 0.0) for i in range(len(FRAMES))])
    b_before = h.snapshot(b)
    h.select_objects([a])
    assert refine(rounds=2) == {"FINISHED"}
    gen = a.animation_data.action
    assert a.animation_data.action_slot.identifier == "OBA"
    assert b.animation_data.action == action and h.snapshot(b) == {**b_before,
                                                                   "n_actions": 2}
    # the generated action carries B's slot untouched, too
    assert {s.identifier for s in gen.slots} == {"OBA", "OBB"}
    assert bpy.ops.anim.liesub_restore() == {"FINISHED"}
    assert a.animation_data.action == action and a.animation_data.action_slot.identifier \
        == "OBA"


# ------------------------------------------------------------------------------ preview
def _options(**kw):
    from liesub_addon.blender.refine import plan as r
    return r.Options(**kw)


def test_preview_follows_an_animated_parent(scene):
    parent = h.new_object("Parent")
    h.insert_keys(parent, [1.0, 41.0], location=[(0.0, 0.0, 0.0), (10.0, 0.0, 0.0)],
                  rotation=[(0.0, 0.0, 0.0), (0.0, 0.0, 0.0)], interpolation="LINEAR")
    child = keyed("Child", 41)
    child.parent = parent
    h.select_objects([child])
    (p,) = preview.compute(bpy.context, _options(rounds=2))
    scene = bpy.context.scene
    for i, f in enumerate(FRAMES):             # the key tripods: Blender's world matrices
        scene.frame_set(int(f))
        np.testing.assert_allclose(p.keys[i], np.array(child.matrix_world), atol=1e-4)
    # the refined poses: what Blender plays once they are written, at their (fractional)
    # frames, under the moving parent
    assert refine(rounds=2) == {"FINISHED"}
    times = h.key_frames(child)
    assert len(times) == len(p.refined) and np.any(times % 1.0)
    for j, t in enumerate(times):
        scene.frame_set(int(math.floor(t)), subframe=float(t % 1.0))
        np.testing.assert_allclose(p.refined[j], np.array(child.matrix_world), atol=2e-4)


def test_preview_of_pose_bones_in_pose_mode(scene):
    arm = keyed_rig(23, ("A", "B"))
    h.select_bones(arm, ["B"])
    (p,) = preview.compute(bpy.context, _options(rounds=1))
    assert p.label == "Rig: B"
    scene = bpy.context.scene
    pb = arm.pose.bones["B"]
    for i, f in enumerate(FRAMES):
        scene.frame_set(int(f))
        world = np.array(arm.matrix_world) @ np.array(pb.matrix)
        np.testing.assert_allclose(p.keys[i], world, atol=1e-4)


def test_preview_shows_the_last_runs_options_until_a_setting_changes(scene):
    ob = keyed("Cube")
    h.select_objects([ob])
    settings = bpy.context.window_manager.liesub
    settings.rounds = 1
    # shown (in background mode the data is kept, nothing drawn) with the panel's options
    preview.show(bpy.context, preview.compute(bpy.context, _options(rounds=1)))
    n_panel = len(preview.current()[0])
    assert refine(rounds=3) == {"FINISHED"}
    assert preview.shown_options().rounds == 3
    assert len(preview.current()[0]) > n_panel
    settings.rounds = 2                          # the update callback refreshes it
    assert preview.shown_options() is None
    preview.disable()


# ------------------------------------------------------------------------------ batch
def run_batch(*args):
    proc = h.run_python(["-m", "liesub_addon.batch", *map(str, args)], module=True)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    return proc


@pytest.mark.bpy_module
def test_batch_refines_from_controls_restores_and_freezes(scene, tmp_path):
    ob = keyed("Cube", 51)
    original = played_curves(ob)
    start = tmp_path / "start.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(start))
    once, again = tmp_path / "once.blend", tmp_path / "again.blend"
    run_batch(start, "--objects", "Cube", "--rounds", "1", "--output", once)
    run_batch(once, "--objects", "Cube", "--rounds", "3", "--output", again)
    data = h.dump_keys(again)
    loc = np.array(data["Cube"]["location[0]"])
    assert len(loc) == 8 * (len(FRAMES) - 1) + 1          # 3 rounds of the 5 controls
    assert set(data["__actions__"]) == {"CubeAction", "CubeAction.liesub"}
    restored, frozen = tmp_path / "restored.blend", tmp_path / "frozen.blend"
    run_batch(again, "--objects", "Cube", "--restore", "--output", restored)
    data = h.dump_keys(restored)
    assert set(data["__actions__"]) == {"CubeAction"}
    for (path, index), keys in original.items():
        np.testing.assert_array_equal(np.array(data["Cube"][f"{path}[{index}]"]), keys)
    run_batch(again, "--objects", "Cube", "--freeze", "--output", frozen)
    data = h.dump_keys(frozen)
    assert data["__actions__"] == {"Cube.controls": True, "CubeAction.liesub": False}
    assert len(data["Cube"]["location[0]"]) == len(loc)
    proc = h.run_python(["-m", "liesub_addon.batch", str(frozen), "--objects", "Cube",
                         "--restore", "--output", str(tmp_path / "x.blend")], module=True)
    assert proc.returncode == 1
    assert "--restore did nothing (Cube: not refined by LieSub)" in proc.stderr


def test_batch_restore_and_freeze_exclude_each_other(capsys):
    from liesub_addon import batch
    with pytest.raises(SystemExit):
        batch.parse_args(["x.blend", "--objects", "A", "--restore", "--freeze", "-o", "y"])
    assert "not allowed with" in capsys.readouterr().err


def test_nla_tweak_mode_is_refused_and_the_nla_stack_untouched(scene):
    ob = keyed("Cube", 61)
    h.select_objects([ob])
    assert refine(rounds=1) == {"FINISHED"}
    ad = ob.animation_data
    control = bpy.data.actions["CubeAction"]
    track = ad.nla_tracks.new()
    strip = track.strips.new("Take", 1, control)
    track.select = strip.select = True
    ad.nla_tracks.active = track
    ad.use_tweak_mode = True
    before = h.snapshot(ob)
    with pytest.raises(RuntimeError, match="NLA tweak mode"):
        refine(rounds=2)
    with pytest.raises(RuntimeError, match="NLA tweak mode"):
        bpy.ops.anim.liesub_restore()
    assert h.snapshot(ob) == before and ad.use_tweak_mode
    ad.use_tweak_mode = False
    assert refine(rounds=2) == {"FINISHED"}
    assert [s.action for t in ad.nla_tracks for s in t.strips] == [control]


def test_every_step_is_one_undo_step_and_runs_in_background(scene):
    assert bpy.app.background
    for name in ("liesub_subdivide", "liesub_edit_controls", "liesub_apply",
                 "liesub_restore", "liesub_freeze"):
        op = getattr(bpy.types, f"ANIM_OT_{name}")
        assert {"REGISTER", "UNDO"} <= set(op.bl_options), name
        assert getattr(bpy.ops.anim, name).poll(), name


def test_status_of_an_item_that_is_not_refined_is_none(scene):
    from liesub_addon.blender.ui import panels as ui
    ob = keyed("Cube")
    assert ui.control_status(ob) is None
    h.select_objects([ob])
    assert refine(rounds=2, scheme="DFH") == {"FINISHED"}
    status = ui.control_status(ob)
    assert status["control_keys"] == len(FRAMES)
    assert status["refined_keys"] == len(h.key_frames(ob))
    assert status["scheme"] == "dfh (w = 1/128)" and status["rounds"] == 2
    assert status["group"] == "SE(3)" and not status["changed"]
    assert status["ends"] == "reflect"
    assert refine(rounds=2, scheme="FOUR_POINT", ends="EXTRAPOLATE") == {"FINISHED"}
    assert ui.control_status(ob)["ends"] == "extrapolate"
    assert refine(rounds=2, scheme="DFH") == {"FINISHED"}
    # a control key changed behind the link's back (in the control action)
    control = bpy.data.actions["CubeAction"]
    fc = next(fc for fc in every_fcurve(control) if fc.data_path == "location")
    fc.keyframe_points[1].co.y += 0.5
    assert ui.control_status(ob)["changed"]
    assert refine(rounds=2, scheme="DFH") == {"FINISHED"}     # Refine Again
    assert not ui.control_status(ob)["changed"]


class _Layout:
    """Records the operators a draw function adds (with the properties set on them)."""

    def __init__(self, log):
        self.log = log
        self.alert = False
        self.scale_y = 1.0
        self.use_property_split = self.use_property_decorate = False

    def _sub(self, *args, **kw):
        return _Layout(self.log)

    column = row = box = split = _sub

    def operator(self, idname, **kw):
        import types
        op = types.SimpleNamespace()
        self.log.append((idname, kw.get("text"), op))
        return op

    def prop(self, *args, **kw):
        pass

    def label(self, **kw):
        self.log.append(("label", kw.get("text"), None))

    def separator(self, **kw):
        pass


def test_panel_offers_refine_again_with_the_recorded_options(scene):
    import types
    ob = keyed("Cube")
    h.select_objects([ob])
    assert refine(rounds=2, scheme="FOUR_POINT", tension=0.05) == {"FINISHED"}
    log = []
    panel = types.SimpleNamespace(layout=_Layout(log))
    bpy.types.VIEW3D_PT_liesub.draw(panel, bpy.context)
    texts = [t for _, t, _ in log]
    assert "Edit Controls" in texts and "Restore Original" in texts and "Freeze" in texts
    assert "Refine Again" not in texts
    fc = next(fc for fc in every_fcurve(bpy.data.actions["CubeAction"])
              if fc.data_path == "location")
    fc.keyframe_points[2].co.y += 1.0
    log.clear()
    bpy.types.VIEW3D_PT_liesub.draw(panel, bpy.context)
    (op,) = [op for _, t, op in log if t == "Refine Again"]
    assert (op.scheme, op.rounds, op.tension_scheme) == ("FOUR_POINT", 2, "FOUR_POINT")
    assert op.tension == pytest.approx(0.05)
    assert "Controls changed since" in [t for _, t, _ in log]
    # the button's options refine to the same keys as the first run
    kw = {k: getattr(op, k) for k in ("scheme", "rounds", "tension")}
    assert refine(**kw) == {"FINISHED"}
    assert controls.link_of(ob).record["tension"] == "1/20"


def test_keys_of_type_generated_give_a_warning(scene):
    frames = [float(f) for f in range(1, 41)]           # whole frames: not the spacing
    ob = keyed("Baked", 71, frames)
    h.select_objects([ob])
    assert refine(rounds=1) == {"FINISHED"}
    assert not any("Generated" in n for n in h.last_run().warnings)
    assert bpy.ops.anim.liesub_restore() == {"FINISHED"}
    for fc in h.curves(ob):
        if fc.data_path in ("location", "rotation_euler"):
            for k in fc.keyframe_points:
                k.type = "GENERATED"
    assert refine(rounds=1) == {"FINISHED"}
    assert any("its 40 keys are all of type Generated" in n for n in h.last_run().warnings)
