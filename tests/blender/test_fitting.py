"""Fitting control poses to dense keys (issue 13, the Blender side): ``anim.liesub_fit``,
``api.fit`` and ``batch --fit`` on the control-pose model.

The dense keys are made by refining known controls (LieSub's own refinement, frozen into
plain keys on every frame) or keyed from a formula on every frame. Every expectation is
checked against what Blender plays (``frame_set`` and ``matrix_world`` / ``matrix_basis``),
against Blender's own data (F-curves, actions, custom properties, the file written and read
again) or against the dense keys recorded before the fit, never against numbers taken from
the add-on.
"""

from __future__ import annotations

import json
import math

import bpy
import helpers as h
import numpy as np
import pytest
import schema_check

from liesub_addon import api

pytestmark = pytest.mark.bpy

DENSE = np.arange(1, 102, dtype=np.float64)        # one key per frame, 1..101
TOL_MM, TOL_DEG = 1.0, 0.5
SLACK_T, SLACK_R = 2e-5, 2e-3                      # float32 keys and matrices


@pytest.fixture
def scene():
    return h.reset_scene()


def controls_motion(name, seed=3, mode="XYZ", frames=(1, 21, 41, 61, 81, 101)):
    """An object keyed at a few controls, refined on every whole frame and frozen: plain
    dense keys (one per frame) of a smooth rigid motion."""
    rng = np.random.default_rng(seed)
    ob = h.new_object(name, mode)
    n = len(frames)
    locs = np.cumsum(rng.uniform(-1.0, 1.0, (n, 3)), axis=0)
    rots = np.cumsum(rng.uniform(-0.6, 0.6, (n, 3)), axis=0)
    if mode == "QUATERNION":
        rots = [h.rotation_value(h.Euler(r).to_matrix(), mode) for r in rots]
    h.insert_keys(ob, list(frames), location=locs, rotation=rots)
    assert api.refine([ob], scheme="four_point", rounds=5, key_placement="FRAMES").ok
    api.control_step("freeze", [ob])
    bpy.data.actions.remove(bpy.data.actions[f"{name}.controls"])   # only the dense keys
    assert len(h.key_frames(ob)) == len(DENSE)
    return ob


world = h.world_matrices


def errors(a, b):
    """Largest translation and rotation (degrees) between two pose arrays."""
    dt = np.linalg.norm(a[:, :3, 3] - b[:, :3, 3], axis=1).max()
    ra = a[:, :3, :3] / np.linalg.norm(a[:, :3, :3], axis=1, keepdims=True)
    rb = b[:, :3, :3] / np.linalg.norm(b[:, :3, :3], axis=1, keepdims=True)
    rel = np.einsum("nji,njk->nik", ra, rb)
    cos = np.clip((np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    return float(dt), float(np.degrees(np.arccos(cos)).max())


def transform_keys(action, item=None):
    """``{(path, index): (frame, value) array}`` of the transform F-curves in ``action``."""
    pre = h.prefix(item) if item is not None else ""
    out = {}
    for fc in h.action_fcurves(action):
        if fc.data_path in (pre + "location", pre + "rotation_euler",
                            pre + "rotation_quaternion", pre + "scale"):
            out[(fc.data_path, fc.array_index)] = h.key_coords(fc)
    return out


def reopened(tmp_path, name):
    """The object ``name`` after saving the file and opening it again."""
    path = tmp_path / "reopened.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    return bpy.data.objects[name]


def batch_fit(src, dst, *flags):
    """``batch --fit`` of the object "Shot" in ``src`` (extra ``flags``) saved to ``dst``:
    its JSON report, once the command exited with 0."""
    proc = h.run_python(["-m", "liesub_addon.batch", str(src), "--objects", "Shot", "--fit",
                         *flags, "--output", str(dst), "--report", "-"], module=True)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def fit_op(**kw):
    return bpy.ops.anim.liesub_fit("EXEC_DEFAULT", **kw)


# ------------------------------------------------------------------------ fit and play
def test_fit_plays_within_the_tolerance_on_every_dense_frame(scene):
    ob = controls_motion("Die")
    dense_action = ob.animation_data.action
    before = world(ob, DENSE)
    dense_keys = transform_keys(dense_action)
    h.select_objects([ob])
    assert fit_op(scheme="CUBIC_BSPLINE", group="SE3") == {"FINISHED"}
    report = h.operators_module().LAST_FIT
    rep = report.items[0]
    assert report.operation == "fit" and rep.status == "refined" and rep.fit_met
    # what plays is the refinement of the controls, within the tolerance at every frame
    dt, dr = errors(world(ob, DENSE), before)
    assert dt <= TOL_MM * 1e-3 + SLACK_T and dr <= TOL_DEG + SLACK_R
    assert rep.fit_error_distance <= TOL_MM and rep.fit_error_angle <= TOL_DEG
    assert rep.fit_frame_distance in DENSE and rep.fit_frame_angle in DENSE
    # the control action: a copy of the dense action holding the fitted keys
    fit_action = bpy.data.actions[dense_action.name + ".fit"]
    assert fit_action["liesub_dense"] == dense_action
    played = ob.animation_data.action
    assert played.name == fit_action.name + ".liesub" and played["liesub_source"] == fit_action
    keys = transform_keys(fit_action)
    assert set(keys) == set(dense_keys)
    times = {tuple(k[:, 0]) for k in keys.values()}
    assert len(times) == 1                          # every channel keyed at the controls
    count = len(next(iter(times)))
    assert count == rep.fit_controls and 2 <= count < len(DENSE) // 2
    assert rep.fit_dense_keys == len(DENSE) == rep.keys_read
    # the dense action is untouched and kept
    assert transform_keys(dense_action).keys() == dense_keys.keys()
    for k, v in dense_keys.items():
        np.testing.assert_array_equal(transform_keys(dense_action)[k], v)
    assert dense_action.use_fake_user
    # the refined keys play on every whole frame
    assert np.array_equal(h.key_frames(ob), DENSE)
    assert "control poses" in report.message and "mm at frame" in report.message


def test_a_fitted_control_edited_changes_the_motion(scene):
    ob = controls_motion("Cam", seed=5)
    h.select_objects([ob])
    assert api.fit([ob]).ok
    fit_action = bpy.data.actions[ob.animation_data.action["liesub_source"].name]
    before = world(ob, DENSE)
    assert bpy.ops.anim.liesub_edit_controls() == {"FINISHED"}
    assert ob.animation_data.action == fit_action            # the controls play
    fc = next(fc for fc in h.action_fcurves(fit_action)
              if fc.data_path == "location" and fc.array_index == 2)
    k = len(fc.keyframe_points) // 2
    moved = fc.keyframe_points[k].co.x
    fc.keyframe_points[k].co.y += 0.5
    fc.update()
    assert bpy.ops.anim.liesub_apply() == {"FINISHED"}
    assert ob.animation_data.action["liesub_source"] == fit_action
    after = world(ob, DENSE)
    change = np.abs(after[:, 2, 3] - before[:, 2, 3])
    j = int(np.argmin(np.abs(DENSE - moved)))
    assert change[j] > 0.05                                   # around the moved control
    assert change[0] < 1e-5 and change[-1] < 1e-5             # the end poses stay


def test_restore_gives_the_dense_keys_back_exactly(scene):
    ob = controls_motion("Prop", seed=7, mode="QUATERNION")
    dense_action = ob.animation_data.action
    fake = dense_action.use_fake_user
    snap = h.snapshot(ob)
    h.select_objects([ob])
    assert fit_op(fit_distance=0.5) == {"FINISHED"}
    assert ob.animation_data.action != dense_action
    assert bpy.ops.anim.liesub_restore() == {"FINISHED"}
    assert ob.animation_data.action == dense_action
    assert h.snapshot(ob) == snap
    assert [a.name for a in bpy.data.actions] == [dense_action.name]
    assert dense_action.use_fake_user == fake


def test_restore_while_editing_the_controls_plays_the_dense_keys(scene):
    ob = controls_motion("Edit", seed=8)
    dense_action = ob.animation_data.action
    snap = h.snapshot(ob)
    assert api.fit([ob]).ok
    h.select_objects([ob])
    assert bpy.ops.anim.liesub_edit_controls() == {"FINISHED"}
    assert api.control_step("restore", [ob]).changed == ["Edit"]
    assert ob.animation_data.action == dense_action and h.snapshot(ob) == snap
    assert len(bpy.data.actions) == 1


def test_freeze_keeps_the_refinement(scene):
    ob = controls_motion("Frz", seed=9)
    assert api.fit([ob]).ok
    played = world(ob, DENSE)
    assert api.control_step("freeze", [ob]).changed == ["Frz"]
    action = ob.animation_data.action
    assert "liesub_source" not in action and "liesub_dense" not in action
    np.testing.assert_allclose(world(ob, DENSE), played, atol=1e-6)


def test_fit_again_refits_from_the_dense_keys(scene):
    ob = controls_motion("Again", seed=10)
    dense_action = ob.animation_data.action
    assert api.fit([ob], fit_count=8).items[0].fit_controls == 8
    fit_action = ob.animation_data.action["liesub_source"]
    report = api.fit([ob], fit_count=12)
    assert report.items[0].fit_controls == 12 and report.items[0].fit_dense_keys == 101
    assert ob.animation_data.action["liesub_source"] == fit_action
    assert fit_action["liesub_dense"] == dense_action
    assert {len(k) for k in transform_keys(fit_action).values()} == {12}
    assert sorted(a.name for a in bpy.data.actions) == sorted(
        [dense_action.name, fit_action.name, fit_action.name + ".liesub"])


def test_save_and_reopen_keep_the_fit(scene, tmp_path):
    ob = controls_motion("Saved", seed=11)
    dense_name = ob.animation_data.action.name
    snap = h.snapshot(ob)
    assert api.fit([ob]).ok
    played = world(ob, DENSE)
    ob = reopened(tmp_path, "Saved")
    np.testing.assert_allclose(world(ob, DENSE), played, atol=1e-6)
    fit_action = ob.animation_data.action["liesub_source"]
    assert fit_action["liesub_dense"].name == dense_name
    record = fit_action["liesub_fits"]["|" if not h.SLOTTED else
                                       f"{ob.animation_data.action_slot.identifier}|"]
    assert record["dense_keys"] == 101
    assert api.control_step("restore", [ob]).changed == ["Saved"]
    assert h.snapshot(ob) == snap and ob.animation_data.action.name == dense_name


def test_the_operator_has_a_redo_panel_undo_and_polls_the_mode(scene):
    op = bpy.types.ANIM_OT_liesub_fit
    assert {"REGISTER", "UNDO"} <= set(op.bl_options) and callable(op.draw)
    assert bpy.ops.anim.liesub_fit.poll()
    h.select_objects([])
    with pytest.raises(RuntimeError, match="Nothing selected"):
        fit_op()


# ------------------------------------------------------------------------ bones, spins
def test_pose_bones_are_fitted_and_restored_together(scene):
    arm = h.new_armature("Rig", ["Root", "Arm"])
    rng = np.random.default_rng(4)
    for pb in arm.pose.bones:
        pb.rotation_mode = "XYZ"
        frames = [1, 26, 51, 76, 101]
        h.insert_keys(pb, frames, location=np.cumsum(rng.uniform(-0.3, 0.3, (5, 3)), axis=0),
                      rotation=np.cumsum(rng.uniform(-0.5, 0.5, (5, 3)), axis=0))
    assert api.refine(list(arm.pose.bones), key_placement="FRAMES", scheme="six_point").ok
    api.control_step("freeze", [arm])
    bpy.data.actions.remove(bpy.data.actions["Rig.controls"])
    dense_action = arm.animation_data.action
    snap = h.snapshot(arm)
    sc = bpy.context.scene

    def bones():
        out = []
        for f in DENSE:
            sc.frame_set(int(f))
            out.append([np.array(pb.matrix) for pb in arm.pose.bones])
        return np.array(out)

    before = bones()
    h.select_bones(arm, ["Root", "Arm"])
    assert fit_op(scheme="SIX_POINT", fit_distance=2.0) == {"FINISHED"}
    report = h.operators_module().LAST_FIT
    assert [r.label for r in report.items] == ["Rig: Root", "Rig: Arm"]
    assert all(r.fit_met for r in report.items)
    after = bones()
    dt, dr = errors(after[:, 0], before[:, 0])
    assert dt <= 2e-3 + SLACK_T and dr <= TOL_DEG + SLACK_R
    fit_action = arm.animation_data.action["liesub_source"]
    assert fit_action["liesub_dense"] == dense_action
    h.select_bones(arm, ["Arm"])
    assert bpy.ops.anim.liesub_restore() == {"FINISHED"}
    assert arm.animation_data.action == dense_action and h.snapshot(arm) == snap
    assert len(bpy.data.actions) == 1


def test_a_spin_stays_a_spin(scene):
    ob = h.new_object("Spinner", "XYZ")
    t = (DENSE - 1.0) / 100.0
    turns = 3.0
    z = 2.0 * math.pi * turns * t
    locs = np.stack([4.0 * t, np.sin(2.0 * t), 0.5 * t * t], axis=1)
    rots = np.stack([0.2 * np.sin(3.0 * t), np.zeros_like(t), z], axis=1)
    h.insert_keys(ob, DENSE.tolist(), location=locs, rotation=rots)
    before = world(ob, DENSE)
    report = api.fit([ob], group="so3_r3")
    rep = report.items[0]
    assert rep.status == "refined" and rep.fit_met and rep.group == "SO3xR3"
    assert rep.fit_controls < 40
    dt, dr = errors(world(ob, DENSE), before)
    assert dt <= TOL_MM * 1e-3 + SLACK_T and dr <= TOL_DEG + SLACK_R
    # the written Euler angles keep turning: three turns at the last frame
    fc = h.fcurve(ob, "rotation_euler", 2)
    assert fc.evaluate(101.0) == pytest.approx(2.0 * math.pi * turns, abs=1e-3)


def test_an_impact_splits_the_fit_and_is_reported(scene):
    ob = h.new_object("Ball", "QUATERNION")
    # falling, bouncing on the floor at frames 41 and 89 (the vertical velocity flips)
    g, f = 0.002, DENSE - 1.0
    z = np.where(f <= 40, 3.2 - g * f * f, 0.096 * (f - 40) - g * (f - 40) ** 2)
    z = np.where(f <= 88, z, 0.0576 * (f - 88) - g * (f - 88) ** 2)
    locs = np.stack([0.03 * f, np.zeros_like(f), z], axis=1)
    quats = [h.rotation_value(h.Euler((0.02 * k, 0.0, 0.0)).to_matrix(), "QUATERNION")
             for k in f]
    h.insert_keys(ob, DENSE.tolist(), location=locs, rotation=quats)
    before = world(ob, DENSE)
    report = api.fit([ob])
    rep = report.items[0]
    assert rep.fit_met and rep.fit_splits
    assert any(abs(s - 41.0) <= 1.0 for s in rep.fit_splits)
    assert "split at frame" in report.message
    dt, dr = errors(world(ob, DENSE), before)
    assert dt <= TOL_MM * 1e-3 + SLACK_T and dr <= TOL_DEG + SLACK_R
    fit_action = ob.animation_data.action["liesub_source"]
    key = "|" if not h.SLOTTED else f"{ob.animation_data.action_slot.identifier}|"
    assert list(fit_action["liesub_fits"][key]["splits"]) == rep.fit_splits
    # Apply (a rebuild from the controls) cuts the refinement at the split again
    h.select_objects([ob])
    assert bpy.ops.anim.liesub_edit_controls() == {"FINISHED"}
    assert bpy.ops.anim.liesub_apply() == {"FINISHED"}
    dt, dr = errors(world(ob, DENSE), before)
    assert dt <= TOL_MM * 1e-3 + SLACK_T
    # without splitting, the fit needs more control poses
    assert api.control_step("restore", [ob]).changed
    plain = api.fit([ob], fit_impacts=False).items[0]
    assert not plain.fit_splits and plain.fit_controls > rep.fit_controls


def test_a_rest_is_a_piece_of_its_own_and_plays_within_the_tolerance(scene):
    ob = h.new_object("Slide", "XYZ")
    # slides and turns for 40 frames, braking evenly (its speed falls to zero, no velocity
    # jump), then lies still to the end
    f = DENSE - 1.0
    s = np.where(f <= 40, 1.0 - (1.0 - np.minimum(f, 40) / 40) ** 2, 1.0)
    locs = np.stack([2.0 * s, 0.5 * s * s, np.zeros_like(s)], axis=1)
    rots = np.stack([np.zeros_like(s), np.zeros_like(s), 1.5 * s], axis=1)
    h.insert_keys(ob, DENSE.tolist(), location=locs, rotation=rots)
    before = world(ob, DENSE)
    rep = api.fit([ob]).items[0]
    assert rep.fit_met and not rep.fit_splits           # a rest is no impact
    dt, dr = errors(world(ob, DENSE), before)
    assert dt <= TOL_MM * 1e-3 + SLACK_T and dr <= TOL_DEG + SLACK_R
    # the still frames cost one control pose
    keys = next(iter(transform_keys(ob.animation_data.action["liesub_source"]).values()))
    assert keys[-1, 0] == DENSE[-1] and (keys[:, 0] > 45).sum() == 1
    # Apply (a rebuild from the controls) cuts at the rest again
    h.select_objects([ob])
    assert bpy.ops.anim.liesub_edit_controls() == {"FINISHED"}
    assert bpy.ops.anim.liesub_apply() == {"FINISHED"}
    dt, dr = errors(world(ob, DENSE), before)
    assert dt <= TOL_MM * 1e-3 + SLACK_T and dr <= TOL_DEG + SLACK_R


def test_a_cycle_is_fitted_as_a_cycle(scene):
    ob = h.new_object("Loop", "XYZ")
    frames = np.arange(1, 101, dtype=np.float64)
    t = (frames - 1.0) / 100.0
    locs = np.stack([3 * np.cos(2 * np.pi * t), 3 * np.sin(2 * np.pi * t),
                     0.3 * np.sin(4 * np.pi * t)], axis=1)
    rots = np.stack([0.0 * t, 0.0 * t, 2.0 * np.pi * t], axis=1)
    h.insert_keys(ob, frames.tolist(), location=locs, rotation=rots)
    h.add_cycles(ob)                               # loops with a period of 100 frames
    two = np.arange(1, 201)
    before = world(ob, two)
    rep = api.fit([ob]).items[0]
    assert rep.cyclic and rep.fit_met and rep.fit_controls < 30
    # the refined motion loops too: within the tolerance over two periods
    dt, dr = errors(world(ob, two), before)
    assert dt <= TOL_MM * 1e-3 + SLACK_T and dr <= TOL_DEG + SLACK_R


def test_a_cycle_keyed_with_its_closing_key_keeps_its_period(scene):
    """Dense keys 1 .. 121, the last repeating the first pose, under a Cycles modifier
    (Blender loops a curve over its keys' range: a period of 120 frames). The fitted
    control keys and the refined keys end on that closing frame too, so the fit loops with
    the same period."""
    ob = h.new_object("Closed", "XYZ")
    frames = np.arange(1, 122, dtype=np.float64)
    t = (frames - 1.0) / 120.0
    locs = np.stack([3 * np.cos(2 * np.pi * t), 3 * np.sin(2 * np.pi * t),
                     0.3 * np.sin(4 * np.pi * t)], axis=1)
    rots = np.stack([0.2 * np.sin(2 * np.pi * t), 0.0 * t, 2.0 * np.pi * t], axis=1)
    h.insert_keys(ob, frames.tolist(), location=locs, rotation=rots)
    h.add_cycles(ob)
    three = np.arange(1, 362)
    before = world(ob, three)
    rep = api.fit([ob]).items[0]
    assert rep.cyclic and rep.fit_met and rep.fit_dense_keys == 120
    fit_action = ob.animation_data.action["liesub_source"]
    for action in (fit_action, ob.animation_data.action):
        ends = {(k[0, 0], k[-1, 0]) for k in transform_keys(action).values()}
        assert ends == {(1.0, 121.0)}, action.name
    dt, dr = errors(world(ob, three), before)     # three periods
    assert dt <= TOL_MM * 1e-3 + SLACK_T and dr <= TOL_DEG + SLACK_R


def keyed_at(times, keyed) -> bool:
    """Every time of ``times`` has a key of ``keyed`` within float32 rounding."""
    i = np.clip(np.searchsorted(keyed, times), 1, len(keyed) - 1)
    near = np.minimum(np.abs(keyed[i] - times), np.abs(keyed[i - 1] - times))
    return bool(np.all(near <= 1e-4))


def fast_keys(name, times, period=None):
    """An object keyed at ``times`` (fractional frames allowed) with a motion fast on the
    scale of a frame (a metre and a half-turn in a few frames); ``period``: one loop."""
    ob = h.new_object(name, "XYZ")
    span = period if period is not None else times[-1] - times[0]
    u = (np.asarray(times) - times[0]) / span
    w = 2 * np.pi * u
    locs = np.stack([3 * np.sin(w), 2 * np.cos(w), 0.5 * np.sin(2 * w)], axis=1)
    rots = np.stack([0.3 * np.sin(w), 0.2 * np.cos(w), w], axis=1)
    h.insert_keys(ob, list(times), location=locs, rotation=rots)
    return ob


@pytest.mark.parametrize("step", [0.5, 0.4])
def test_dense_keys_between_whole_frames_play_through_every_key(scene, step):
    """Dense keys between whole frames (a capture at 48 or 60 keys a second in a 24 fps
    scene): the refinement is keyed at them too, so what plays at each dense key is the fit
    (whole frames alone would play the chord between two frames, off by more than the
    tolerance on this motion). Editing a control and applying keeps them."""
    times = 1.0 + step * np.arange(201)
    ob = fast_keys("Capture", times)
    before, _ = h.played(ob, times)
    rep = api.fit([ob]).items[0]
    assert rep.status == "refined" and rep.fit_met and rep.fit_dense_keys == len(times)
    keyed = h.key_frames(ob)
    assert keyed_at(times, keyed)                                       # every dense key
    between = np.abs(keyed - np.round(keyed)) > 1e-4
    assert between.sum() == np.sum(np.abs(times - np.round(times)) > 1e-4)
    assert np.array_equal(keyed[~between], np.arange(1.0, times[-1] + 1e-9))  # whole frames
    dt, dr = errors(h.played(ob, times)[0], before)
    assert dt <= TOL_MM * 1e-3 + SLACK_T and dr <= TOL_DEG + SLACK_R
    assert dt <= rep.fit_error_distance * 1e-3 + SLACK_T
    # whole frames alone would not do: LINEAR between the whole-frame samples of the fit
    frames = keyed[~between]
    fit_frames, _ = h.played(ob, frames)
    chord = np.array([np.interp(times, frames, fit_frames[:, i, 3]) for i in range(3)]).T
    assert np.linalg.norm(chord - before[:, :3, 3], axis=1).max() > 1.5 * TOL_MM * 1e-3
    # Edit Controls, a control moved and back, Apply: keyed at the dense keys again
    fit_action = ob.animation_data.action["liesub_source"]
    h.select_objects([ob])
    assert bpy.ops.anim.liesub_edit_controls() == {"FINISHED"}
    fc = next(fc for fc in h.action_fcurves(fit_action) if fc.data_path == "location")
    fc.keyframe_points[3].co.y += 0.25
    fc.update()
    assert bpy.ops.anim.liesub_apply() == {"FINISHED"}
    assert keyed_at(times, h.key_frames(ob))
    assert errors(h.played(ob, times)[0], before)[0] > 0.01           # the edit plays


def test_a_capture_keyed_a_rounding_off_whole_frames_is_keyed_once(scene):
    """Blender's BVH import of a 120 fps capture into a 24 fps scene (Scale FPS) keys every
    0.19999 frames: 1.99996 stands for frame 2. The refinement is keyed at each dense key
    and not again at the whole frame a rounding from it."""
    times = 1.0 + 0.19999 * np.arange(240)
    ob = fast_keys("Bvh", times)
    before, _ = h.played(ob, times)
    rep = api.fit([ob]).items[0]
    assert rep.status == "refined" and rep.fit_met
    keyed = h.key_frames(ob)
    assert keyed_at(times, keyed) and np.diff(keyed).min() > 0.1
    dt, dr = errors(h.played(ob, times)[0], before)
    assert dt <= TOL_MM * 1e-3 + SLACK_T and dr <= TOL_DEG + SLACK_R


def test_a_cycle_keyed_between_whole_frames_plays_through_every_key(scene):
    times = 1.0 + 0.5 * np.arange(200)                 # one loop of 100 frames
    ob = fast_keys("Spinner", times, period=100.0)
    h.add_cycles(ob)
    two = np.concatenate((times, times + 100.0))
    before, _ = h.played(ob, two)
    rep = api.fit([ob]).items[0]
    assert rep.cyclic and rep.fit_met
    keyed = h.key_frames(ob)
    assert keyed_at(times, keyed) and keyed[-1] == times[-1]   # loops as the dense keys
    dt, dr = errors(h.played(ob, two)[0], before)     # two periods, every dense key
    assert dt <= TOL_MM * 1e-3 + SLACK_T and dr <= TOL_DEG + SLACK_R


@pytest.mark.parametrize("last", [100, 120])
def test_a_cycle_keyed_without_its_closing_key_loops_as_its_keys(scene, last):
    """Keys 1 .. N, the pose of frame N + 1 left to the cycle: Blender loops them over their
    range (a period of N - 1 frames). The refined keys end on frame N too, whatever the
    rounding of the control keys' times makes of the period (they used to end on N + 1 for
    some N, a loop one frame longer)."""
    frames = np.arange(1.0, last + 1.0)
    ob = fast_keys("Loop", frames, period=float(last))
    h.add_cycles(ob)
    three = np.arange(1.0, 3 * last + 1.0)
    before, _ = h.played(ob, three)
    rep = api.fit([ob]).items[0]
    assert rep.cyclic and rep.fit_met
    assert h.key_frames(ob)[-1] == last
    dt, dr = errors(h.played(ob, three)[0], before)
    assert dt <= TOL_MM * 1e-3 + SLACK_T and dr <= TOL_DEG + SLACK_R


def test_dense_keys_in_an_nla_strip_are_fitted_as_the_message_says(scene):
    """Dense keys pushed down into an NLA strip: the fit skips the item and says how to fit
    them (a fit is not made in tweak mode); made the active action, they are fitted, and
    Restore plays them again with the strip untouched."""
    times = np.arange(1.0, 121.0)
    ob = fast_keys("Pushed", times)
    dense = ob.animation_data.action
    track = ob.animation_data.nla_tracks.new()
    track.strips.new("Take", 1, dense)
    ob.animation_data.action = None
    before, _ = h.played(ob, times)
    strip_keys = transform_keys(dense)
    rep = api.fit([ob])
    assert rep.items[0].status == "skipped"
    msg = " ".join(rep.items[0].warnings)
    assert f"make '{dense.name}' its active action" in msg and "then fit" in msg
    ob.animation_data.action = dense
    if h.SLOTTED and ob.animation_data.action_slot is None:
        ob.animation_data.action_slot = dense.slots[0]
    rep = api.fit([ob]).items[0]
    assert rep.status == "refined" and rep.fit_met
    dt, dr = errors(h.played(ob, times)[0], before)
    assert dt <= TOL_MM * 1e-3 + SLACK_T and dr <= TOL_DEG + SLACK_R
    assert [s.action for s in track.strips] == [dense]
    assert api.control_step("restore", [ob]).changed == ["Pushed"]
    assert ob.animation_data.action == dense and [s.action for s in track.strips] == [dense]
    for k, v in strip_keys.items():
        np.testing.assert_array_equal(transform_keys(dense)[k], v)


def test_a_cycle_over_a_manual_frame_range_keeps_its_closing_key(scene):
    """An action marked cyclic over a manual frame range longer than its keys (1 .. 120,
    keys 1 .. 100) loops over that range: a fit of five controls, all within the keys,
    keeps the refinement's closing key at frame 120 (the end of the range), where a cycle
    without a manual range ends on its last dense key."""
    frames = np.arange(1.0, 101.0)
    ob = fast_keys("Ranged", frames, period=119.0)
    action = ob.animation_data.action
    action.use_frame_range = True
    action.frame_start, action.frame_end = 1, 120
    action.use_cyclic = True
    h.add_cycles(ob)
    rep = api.fit([ob], fit_count=5).items[0]
    assert rep.cyclic and rep.fit_controls == 5
    assert h.key_frames(ob)[-1] == 120.0


def test_the_distance_tolerance_is_in_millimetres_at_the_unit_scale(scene):
    ob = controls_motion("Scaled", seed=13)
    bpy.context.scene.unit_settings.scale_length = 0.01     # 1 unit = 1 cm
    loose = api.fit([ob], fit_distance=20.0, fit_angle=45.0).items[0]   # 2 units
    assert loose.fit_error_distance <= 20.0
    api.control_step("restore", [ob])
    bpy.context.scene.unit_settings.scale_length = 1.0      # 1 unit = 1 m: 2 cm
    tight = api.fit([ob], fit_distance=20.0, fit_angle=45.0).items[0]
    assert tight.fit_controls > loose.fit_controls


# ------------------------------------------------------------------------ bad input
def nothing_changed(obs, snaps, actions):
    assert [h.snapshot(ob) for ob in obs] == snaps
    assert sorted(a.name for a in bpy.data.actions) == actions


def test_too_few_dense_keys_for_the_scheme_is_skipped(scene):
    few = h.new_object("Few", "XYZ")
    h.insert_keys(few, [1, 11, 21, 31], location=[(0, 0, 0), (1, 0, 0), (2, 1, 0), (3, 1, 1)])
    snap = h.snapshot(few)
    report = api.fit([few], scheme="cubic_bspline")    # the cubic B-spline needs 5
    assert report.status == "nothing" and report.items[0].status == "skipped"
    assert "Few: has 4 keys" in report.items[0].warnings[0]
    assert "at least 5" in report.items[0].warnings[0]
    nothing_changed([few], [snap], ["FewAction"])


def test_nan_keys_fail_and_change_nothing(scene):
    good = controls_motion("Good", seed=14)
    bad = controls_motion("Bad", seed=15)
    h.fcurve(bad, "location", 1).keyframe_points[30].co.y = float("nan")
    snaps = [h.snapshot(good), h.snapshot(bad)]
    actions = sorted(a.name for a in bpy.data.actions)
    h.select_objects([good, bad])
    with pytest.raises(RuntimeError, match="Nothing changed: Bad: .*not finite"):
        fit_op()
    report = h.operators_module().LAST_FIT
    assert report.status == "failed" and "Bad:" in report.message
    assert {r.label: r.status for r in report.items} == {"Good": "not_written",
                                                         "Bad": "failed"}
    nothing_changed([good, bad], snaps, actions)


@pytest.mark.parametrize("options", [{"fit_distance": 0.0}, {"fit_angle": -1.0},
                                     {"fit_distance": float("nan")}])
def test_a_tolerance_of_zero_or_below_is_refused(scene, options):
    ob = controls_motion("Tol", seed=16)
    snap, actions = h.snapshot(ob), sorted(a.name for a in bpy.data.actions)
    with pytest.raises(ValueError, match=f"'{next(iter(options))}'"):
        api.fit([ob], **options)
    nothing_changed([ob], [snap], actions)


def test_linked_data_is_refused(scene, tmp_path):
    controls_motion("Linked", seed=17)
    path = tmp_path / "library.blend"
    bpy.data.libraries.write(str(path), {bpy.data.objects["Linked"]})
    h.reset_scene()
    good = controls_motion("Local", seed=18)
    with bpy.data.libraries.load(str(path), link=True) as (src, dst):
        dst.objects = ["Linked"]
    linked = dst.objects[0]
    bpy.context.scene.collection.objects.link(linked)
    snaps = [h.snapshot(good), h.snapshot(linked)]
    actions = sorted(a.name for a in bpy.data.actions)
    report = api.fit([good, linked])
    assert report.status == "failed"
    assert any(e.startswith("Linked: ") for e in report.errors)
    nothing_changed([good, linked], snaps, actions)


def test_an_item_refined_from_its_controls_is_refused(scene):
    ob = controls_motion("Refined", seed=19)
    assert api.refine([ob], rounds=1).ok
    snap, actions = h.snapshot(ob), sorted(a.name for a in bpy.data.actions)
    report = api.fit([ob])
    assert report.status == "failed" and "Restore Original" in report.message
    nothing_changed([ob], [snap], actions)


def test_nla_tweak_mode_is_refused(scene):
    ob = controls_motion("Tweak", seed=23)
    ad = ob.animation_data
    dense_action = ad.action
    track = ad.nla_tracks.new()
    strip = track.strips.new("Take", 1, dense_action)
    track.select = strip.select = True
    ad.nla_tracks.active = track
    ad.use_tweak_mode = True
    snap, actions = h.snapshot(ob), sorted(a.name for a in bpy.data.actions)
    h.select_objects([ob])
    with pytest.raises(RuntimeError, match="Tweak: 'Tweak' is in NLA tweak mode"):
        fit_op()
    nothing_changed([ob], [snap], actions)
    assert ad.use_tweak_mode
    ad.use_tweak_mode = False


def test_a_shared_action_is_refused_unless_single_user(scene):
    a = controls_motion("A", seed=20)
    b = h.new_object("B", "XYZ")
    b.animation_data_create()
    b.animation_data.action = a.animation_data.action
    if h.SLOTTED:
        b.animation_data.action_slot = a.animation_data.action_slot
    snaps, actions = [h.snapshot(a)], sorted(x.name for x in bpy.data.actions)
    report = api.fit([a])
    assert report.status == "failed" and "'B'" in report.message
    nothing_changed([a], snaps, actions)
    assert api.fit([a], single_user=True).ok
    assert b.animation_data.action.name in actions           # B plays what it played


def test_every_user_of_one_action_selected_is_fitted_once(scene):
    a = controls_motion("A", seed=24)
    b = h.new_object("B", "XYZ")
    b.animation_data_create()
    b.animation_data.action = dense_action = a.animation_data.action
    if h.SLOTTED:
        b.animation_data.action_slot = a.animation_data.action_slot
    snap = h.snapshot(b)
    report = api.fit([a, b])
    assert report.ok and [r.status for r in report.items] == ["refined", "refined"]
    assert any("fitted once with A" in n for n in report.items[1].notes)
    assert a.animation_data.action == b.animation_data.action != dense_action
    np.testing.assert_allclose(world(b, DENSE), world(a, DENSE), atol=1e-6)
    assert sorted(api.control_step("restore", [a, b]).changed) == ["A", "B"]
    assert b.animation_data.action == dense_action and h.snapshot(b) == snap


# ------------------------------------------------------------------------ report, batch
def test_the_report_has_the_fit_fields_and_its_schema(scene):
    ob = controls_motion("Rep", seed=21)
    report = api.fit([ob], fit_count=9)
    data = report.to_dict()
    schema_check.assert_valid(data, api.REPORT_SCHEMA)
    item = data["items"][0]
    assert data["operation"] == "fit" and item["fit_controls"] == 9
    assert set(api.FIT_FIELDS) <= set(item)
    refined = api.refine([h.new_object("Other")]).to_dict()
    schema_check.assert_valid(refined, api.REPORT_SCHEMA)
    assert refined["operation"] == "refine"


@pytest.mark.bpy_module
def test_batch_fit_writes_the_json_report(scene, tmp_path):
    controls_motion("Shot", seed=22)
    src, dst = tmp_path / "in.blend", tmp_path / "out.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(src))
    data = batch_fit(src, dst, "--fit-distance", "0.5", "--fit-angle", "0.25")
    item = data["files"][0]["report"]["items"][0]
    assert data["options"]["fit_distance"] == 0.5 and data["options"]["fit_angle"] == 0.25
    assert data["files"][0]["report"]["operation"] == "fit"
    assert item["fit_met"] and item["fit_error_distance"] <= 0.5
    assert item["fit_error_angle"] <= 0.25 and item["fit_controls"] >= 2
    assert item["fit_dense_keys"] == 101 and item["fit_splits"] == []
    dump = h.dump_keys(dst)
    assert f"{'ShotAction.liesub'}.fit" in dump["__actions__"]
    assert len(dump["Shot"]["location[0]"]) == 101


def test_invoke_takes_the_fit_defaults_from_the_settings(scene):
    import types

    settings = bpy.context.window_manager.liesub
    settings.fit_distance, settings.rounds, settings.fit_impacts = 3.0, 2, False
    op = types.SimpleNamespace(scheme="CUBIC_BSPLINE", tension=0.0625, tension_scheme="",
                               fit_count=7)
    op.properties = types.SimpleNamespace(is_property_set=lambda name: name == "fit_count")
    op.execute = lambda context: {"FINISHED"}
    try:
        assert bpy.types.ANIM_OT_liesub_fit.invoke(op, bpy.context, None) == {"FINISHED"}
    finally:
        h.reset_scene()
    assert (op.fit_distance, op.rounds, op.fit_impacts, op.fit_count) == (3.0, 2, False, 7)
    assert not hasattr(op, "key_placement")       # a refine option: not the fit's


# ------------------------------------------------------------------------ the fit's defaults
FIT_DEFAULTS = {"scheme": "FOUR_POINT", "group": "SO3_R3", "ends": "EXTRAPOLATE"}
REFINE_DEFAULTS = {"scheme": "CUBIC_BSPLINE", "group": "SE3", "ends": "REFLECT"}


def thrown_spinner(name):
    """A body thrown up and spinning as it flies (a parabola, a steady spin about a tilted
    axis), keyed on every frame as a baked simulation is."""
    ob = h.new_object(name, "XYZ")
    s = (DENSE - 1.0) / 24.0                                   # seconds at 24 fps
    locs = np.stack([1.5 * s, 0.4 * s, 6.0 * s - 0.5 * 9.81 * s * s], axis=1)
    spin = np.radians(9.0) * (DENSE - 1.0)                      # 9 degrees a frame
    rots = np.stack([np.full_like(spin, 0.4), np.zeros_like(spin), spin], axis=1)  # tilted
    h.insert_keys(ob, DENSE.tolist(), location=locs, rotation=rots)
    return ob


def test_a_script_fit_with_no_options_takes_the_fit_defaults(scene):
    ob = thrown_spinner("Thrown")
    before = world(ob, DENSE)
    h.select_objects([ob])
    assert bpy.ops.anim.liesub_fit() == {"FINISHED"}
    report = h.operators_module().LAST_FIT
    rep = report.items[0]
    assert rep.status == "refined" and rep.fit_met
    assert {n: report.options[n] for n in FIT_DEFAULTS} == FIT_DEFAULTS
    assert rep.group == "SO3xR3"
    # the model is the one given (Manual, the default): Auto chose nothing
    assert report.options["fit_model"] == "MANUAL" and rep.fit_model_choice is None
    # the controls are refined with the fit's options: the link's record says so
    from liesub_addon.blender.controls import links as controls
    record = controls.link_of(ob).record
    assert (record["scheme"], record["group"], record["ends"]) == tuple(FIT_DEFAULTS.values())
    dt, dr = errors(world(ob, DENSE), before)
    assert dt <= TOL_MM * 1e-3 + SLACK_T and dr <= TOL_DEG + SLACK_R
    # the Refine Keys defaults need more control poses for the same tolerance
    assert bpy.ops.anim.liesub_restore() == {"FINISHED"}
    assert bpy.ops.anim.liesub_fit(scheme="CUBIC_BSPLINE", group="SE3") == {"FINISHED"}
    old = h.operators_module().LAST_FIT
    assert old.items[0].fit_met and old.options["scheme"] == "CUBIC_BSPLINE"
    assert old.options["ends"] == "REFLECT"
    assert rep.fit_controls < old.items[0].fit_controls, (rep.fit_controls,
                                                          old.items[0].fit_controls)


def test_the_fit_box_settings_are_apart_from_the_refine_ones(scene):
    import types

    settings = bpy.context.window_manager.liesub
    assert {n: getattr(settings, f"fit_{n}") for n in FIT_DEFAULTS} == FIT_DEFAULTS
    assert {n: getattr(settings, n) for n in REFINE_DEFAULTS} == REFINE_DEFAULTS
    settings.fit_scheme, settings.fit_group, settings.fit_ends = "DFH", "SE3", "REFLECT"
    assert {n: getattr(settings, n) for n in REFINE_DEFAULTS} == REFINE_DEFAULTS
    settings.scheme, settings.group, settings.ends = "SIX_POINT", "SO3_R3", "EXTRAPOLATE"
    assert (settings.fit_scheme, settings.fit_group, settings.fit_ends) == (
        "DFH", "SE3", "REFLECT")
    settings.dfh_tension = 0.01

    def fake(operator):
        op = types.SimpleNamespace(tension=0.0625, tension_scheme="")
        op.properties = types.SimpleNamespace(is_property_set=lambda name: False)
        op.execute = lambda context: {"FINISHED"}
        assert operator.invoke(op, bpy.context, None) == {"FINISHED"}
        return op

    try:
        fit = fake(bpy.types.ANIM_OT_liesub_fit)
        refine = fake(bpy.types.ANIM_OT_liesub_subdivide)
    finally:
        h.reset_scene()
    # each operator takes its own box's values, under the same keyword names
    assert (fit.scheme, fit.group, fit.ends) == ("DFH", "SE3", "REFLECT")
    assert fit.tension == pytest.approx(0.01) and fit.tension_scheme == "DFH"
    assert (refine.scheme, refine.group, refine.ends) == ("SIX_POINT", "SO3_R3", "EXTRAPOLATE")


def test_the_api_fit_takes_the_fit_defaults(scene):
    opts = api.make_options(operation="fit")
    assert (opts.scheme, opts.group, opts.ends) == tuple(FIT_DEFAULTS.values())
    opts = api.make_options()
    assert (opts.scheme, opts.group, opts.ends) == tuple(REFINE_DEFAULTS.values())
    # a fit with an approximating scheme and no end rule reflects its ends
    opts = api.make_options(operation="fit", scheme="cubic_bspline")
    assert (opts.scheme, opts.group, opts.ends) == ("CUBIC_BSPLINE", "SO3_R3", "REFLECT")
    opts = api.make_options(operation="fit", scheme="six_point", group="se3")
    assert (opts.scheme, opts.group, opts.ends) == ("SIX_POINT", "SE3", "EXTRAPOLATE")
    # an explicit extrapolation with an approximating scheme is refused, as for a refinement
    for operation in ("fit", "refine"):
        with pytest.raises(api.OptionError) as err:
            api.make_options(operation=operation, scheme="cubic_bspline", ends="extrapolate")
        assert err.value.name == "ends"
    with pytest.raises(api.OptionError):
        api.make_options(ends="extrapolate")                 # refine: a cubic B-spline
    assert api.make_options(operation="fit", ends="extrapolate").ends == "EXTRAPOLATE"
    with pytest.raises(ValueError, match="operation"):
        api.make_options(operation="bake")
    ob = thrown_spinner("Api")
    report = api.fit([ob])
    assert report.ok and {n: report.options[n] for n in FIT_DEFAULTS} == FIT_DEFAULTS
    api.control_step("restore", [ob])
    report = api.fit([ob], scheme="CUBIC_BSPLINE")
    assert report.ok and report.items[0].fit_met
    assert (report.options["scheme"], report.options["ends"]) == ("CUBIC_BSPLINE", "REFLECT")


@pytest.mark.bpy_module
def test_batch_fit_takes_the_fit_defaults_and_a_b_spline_reflects(scene, tmp_path):
    thrown_spinner("Shot")
    src = tmp_path / "in.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(src))
    used = {}
    for name, flags in (("default", []), ("bspline", ["--scheme", "cubic_bspline"])):
        dst = tmp_path / f"{name}.blend"
        data = batch_fit(src, dst, *flags)
        item = data["files"][0]["report"]["items"][0]
        assert item["fit_met"] and dst.is_file()
        used[name] = {n: data["options"][n] for n in FIT_DEFAULTS}
    assert used["default"] == FIT_DEFAULTS
    assert used["bspline"] == {"scheme": "CUBIC_BSPLINE", "group": "SO3_R3",
                               "ends": "REFLECT"}
