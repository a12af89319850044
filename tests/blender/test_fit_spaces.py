"""The fit's distance tolerance holds in the scene, also for items whose channels are in a
scaled space: a child of a scaled parent, a bone of a scaled armature (an FBX import at
0.01, a rig scaled up).

Scaling a motion and its tolerance together changes no fit, so an item under a parent
scaled by ``s`` must fit as the same motion in the world does: the same control count and
the same errors in millimetres, and what plays (``matrix_world``) within the tolerance.
"""

from __future__ import annotations

import bpy
import helpers as h
import numpy as np
import pytest
import schema_check
from mathutils import Matrix
from test_fit_noise import FRAMES, smooth
from test_fitting import errors, world

from liesub_addon import api
from liesub_addon.blender.controls import links as controls

pytestmark = pytest.mark.bpy

SLACK_MM = 0.05   # world matrices are single precision


@pytest.fixture
def scene():
    return h.reset_scene()


def keyed(item, P, stretch=(1.0, 1.0, 1.0)):
    """Key ``item`` on every frame of FRAMES with the poses P, the locations divided by
    ``stretch`` (the scale of the space the channels are in)."""
    item.rotation_mode = "QUATERNION"
    rots, prev = [], None
    for R in P[:, :3, :3]:
        prev = h.rotation_value(Matrix(R.tolist()), "QUATERNION", prev)
        rots.append(prev)
    h.insert_keys(item, list(FRAMES), location=P[:, :3, 3] / np.asarray(stretch),
                  rotation=rots)


def scaled_notes(rep):
    return [n for n in rep.notes if "space scaled by" in n]


@pytest.mark.parametrize("scale", [0.01, 100.0])
def test_a_child_of_a_scaled_parent_fits_as_the_same_motion_in_the_scene(scene, scale):
    P = smooth(FRAMES)
    plain = h.new_object("Plain", "QUATERNION")
    keyed(plain, P)
    parent = h.new_object("Parent")
    parent.scale = (scale,) * 3
    child = h.new_object("Child", "QUATERNION")
    child.parent = parent
    keyed(child, P, (scale,) * 3)
    bpy.context.view_layer.update()
    before = world(child, FRAMES)
    assert errors(before, P)[0] < 1e-5 * max(1.0, scale)   # the same motion in the scene
    report = api.fit([plain, child])
    assert report.ok
    ref, rep = report.items
    assert rep.fit_met and rep.fit_controls == ref.fit_controls
    assert rep.fit_error_distance == pytest.approx(ref.fit_error_distance, rel=1e-3)
    assert rep.fit_error_angle == pytest.approx(ref.fit_error_angle, rel=1e-3)
    assert rep.fit_tolerance_distance == pytest.approx(1.0, rel=1e-3)
    # what plays is within the tolerance in the scene, and uses it (not 1 mm of the channels)
    dt, dr = errors(world(child, FRAMES), before)
    assert dt * 1e3 <= 1.0 + SLACK_MM and dr <= 0.5 + 1e-3
    assert dt * 1e3 > 0.2
    (note,) = scaled_notes(rep)
    assert note.startswith("Child: ") and f"scaled by {scale:.4g}" in note
    assert f"{1 / scale:.4g} mm of its channels" in note
    assert not scaled_notes(ref)


def test_a_bone_of_an_armature_imported_at_one_hundredth_fits_in_the_scene(scene):
    """An FBX from a centimetre application: the armature object at scale 0.01, the bones
    keyed in its units."""
    P = smooth(FRAMES)
    rigs = []
    for name, scale in (("Metres", 1.0), ("Imported", 0.01)):
        arm = h.new_armature(name, ["Hips"])
        bpy.ops.object.mode_set(mode="OBJECT")
        arm.scale = (scale,) * 3
        keyed(arm.pose.bones["Hips"], P, (scale,) * 3)
        rigs.append(arm)
    bpy.context.view_layer.update()
    report = api.fit([r.pose.bones["Hips"] for r in rigs])
    assert report.ok
    ref, rep = report.items
    assert rep.fit_met and rep.fit_controls == ref.fit_controls
    assert rep.fit_error_distance == pytest.approx(ref.fit_error_distance, rel=1e-3)
    (note,) = scaled_notes(rep)
    assert note.startswith("Imported: Hips: ") and "scaled by 0.01" in note
    assert not scaled_notes(ref)


def test_a_stretched_parent_holds_the_tolerance_along_its_longest_axis(scene):
    P = smooth(FRAMES)
    parent = h.new_object("Parent")
    parent.scale = (3.0, 1.0, 0.5)
    child = h.new_object("Child", "QUATERNION")
    child.parent = parent
    keyed(child, P, parent.scale)
    bpy.context.view_layer.update()
    before = world(child, FRAMES)
    rep = api.fit([child]).items[0]
    assert rep.fit_met and rep.fit_error_distance <= 1.0
    dt, _ = errors(world(child, FRAMES), before)
    assert dt * 1e3 <= 1.0 + SLACK_MM
    (note,) = scaled_notes(rep)
    assert "scaled by 3" in note


def test_a_parent_scaled_after_the_last_evaluation_counts(scene):
    """A script that scales the parent and fits at once: the world matrices are evaluated
    before the scale is read."""
    P = smooth(FRAMES)
    parent = h.new_object("Parent")
    child = h.new_object("Child", "QUATERNION")
    child.parent = parent
    keyed(child, P, (0.01,) * 3)
    bpy.context.view_layer.update()
    parent.scale = (0.01,) * 3          # no update before the fit
    rep = api.fit([child]).items[0]
    (note,) = scaled_notes(rep)
    assert "scaled by 0.01" in note


# ------------------------------------------------------------------------ bone chains
def chain_rig(name="Rig", scale=1.0, bones=("Root", "Arm", "Hand"), locations=True):
    """A chain of bones one unit apart (the armature object at ``scale``), each keyed on
    every frame with its own turning, the root with a travel (and the others with their
    location keyed at 0 unless not ``locations``)."""
    arm = h.new_armature(name, list(bones), axis=1)
    bpy.ops.object.mode_set(mode="POSE")
    u = (FRAMES - FRAMES[0]) / (FRAMES[-1] - FRAMES[0])
    for k, pb in enumerate(arm.pose.bones):
        pb.rotation_mode = "XYZ"
        rot = np.stack([0.3 * np.sin(2 * np.pi * u * (k + 1)), 0.2 * np.cos(2 * np.pi * u),
                        0.5 * np.sin(np.pi * u * (k + 2))], axis=1)
        loc = np.zeros((len(u), 3)) if locations else None
        if k == 0:
            loc = np.stack([0.1 * np.sin(2 * np.pi * u), 0 * u, 0.05 * u], axis=1) / scale
        h.insert_keys(pb, list(FRAMES), location=loc, rotation=rot)
    arm.scale = (scale,) * 3
    bpy.context.view_layer.update()
    return arm


def armature_poses(arm):
    """``pose_bone.matrix`` (frames, bones, 4, 4) over FRAMES, with the armature object's
    world matrix (the scene)."""
    out, sc = [], bpy.context.scene
    for f in FRAMES:
        sc.frame_set(int(f))
        out.append([np.array(arm.matrix_world) @ np.array(pb.matrix)
                    for pb in arm.pose.bones])
    return np.array(out)


def chain_warnings(rep):
    return [w for w in rep.warnings if "in the armature" in w]


@pytest.mark.parametrize("scale", [1.0, 0.01])
def test_a_bone_fitted_with_its_parents_reports_its_error_in_the_armature(scene, scale):
    arm = chain_rig(scale=scale)
    before = armature_poses(arm)
    report = api.fit(list(arm.pose.bones), fit_channels_alone=True)
    assert report.ok
    after = armature_poses(arm)
    root, mid, hand = report.items
    assert root.fit_chain_distance is None and root.fit_chain_angle is None
    for i, rep in ((1, mid), (2, hand)):
        dt, dr = errors(after[:, i], before[:, i])
        assert rep.fit_chain_distance == pytest.approx(dt * 1e3, rel=1e-3, abs=SLACK_MM)
        assert rep.fit_chain_angle == pytest.approx(dr, abs=2e-3)
        assert rep.fit_met and rep.fit_error_distance <= 1.0    # its own channels
    # the hand, two bones down, turns and (over one metre of chain) moves by more than
    # the tolerance, and says so
    assert hand.fit_chain_angle > 0.5
    if scale == 1.0:
        assert hand.fit_chain_distance > 2.0
    (warning,) = chain_warnings(hand)
    assert warning.startswith(f"{hand.label}: ")
    assert f"({mid.label}, {root.label})" in warning
    schema_check.assert_valid(report.to_dict(), api.REPORT_SCHEMA)
    # the fit record keeps the figures, and the panel's status box of the bone shows them
    h.select_bones(arm, ["Hand"])
    labels = [e[1] for e in h.draw_panels().log if e[0] == "label"]
    assert (f"In the armature: {hand.fit_chain_distance:.3g} mm, "
            f"{hand.fit_chain_angle:.3g} deg") in labels
    h.select_bones(arm, ["Root"])
    labels = [e[1] for e in h.draw_panels().log if e[0] == "label"]
    assert not any(t.startswith("In the armature") for t in labels)


def test_a_bone_fitted_without_its_parent_has_no_chain_figure(scene):
    arm = chain_rig()
    report = api.fit([arm.pose.bones["Hand"]])
    (hand,) = report.items
    assert hand.fit_met and hand.fit_chain_distance is None and not chain_warnings(hand)


def test_a_chain_with_a_constraint_is_not_followed(scene):
    """A Copy Rotation constraint makes Blender's pose differ from the product of the
    channels: no figure, rather than a wrong one."""
    arm = chain_rig()
    hand = arm.pose.bones["Hand"]
    copy = hand.constraints.new("COPY_ROTATION")
    copy.target, copy.subtarget, copy.influence = arm, "Root", 0.5
    bpy.context.view_layer.update()
    report = api.fit(list(arm.pose.bones))
    assert report.ok
    assert report.items[1].fit_chain_distance is not None     # Arm: no constraint
    assert report.items[2].fit_chain_distance is None and not chain_warnings(report.items[2])


def test_bones_in_the_armature_hold_each_bone_there(scene):
    arm = chain_rig()
    own = api.fit(list(arm.pose.bones), fit_channels_alone=True).items
    api.control_step("restore", list(arm.pose.bones))
    before = armature_poses(arm)
    report = api.fit(list(arm.pose.bones), fit_in_armature=True)
    assert report.ok
    after = armature_poses(arm)
    root, mid, hand = report.items
    # a root has no parents, but carries the arm's head: it is held there too
    assert root.fit_controls >= own[0].fit_controls and root.fit_armature_met
    for i, rep in ((1, mid), (2, hand)):
        dt, dr = errors(after[:, i], before[:, i])
        assert dt * 1e3 <= 1.0 + SLACK_MM and dr <= 0.5 + 1e-3, rep.label
        assert rep.fit_met and rep.fit_chain_distance <= 1.0 + SLACK_MM
        assert not chain_warnings(rep)
        assert rep.fit_controls > own[i].fit_controls      # it makes up for its parents
        assert f"{rep.label}: fitted to its pose in the armature under the fits of " in \
            " ".join(rep.notes)
        # the noise counted is the dense keys' (the correction's kinks are not noise)
        assert rep.fit_noise_distance == pytest.approx(own[i].fit_noise_distance, abs=1e-3)
    assert own[2].fit_chain_distance > 5 * hand.fit_chain_distance
    link = controls.link_of(arm.pose.bones["Hand"])
    assert controls.fit_record(link.control, link.key)["fit_in_armature"] == 1
    api.control_step("restore", list(arm.pose.bones))
    assert errors(armature_poses(arm)[:, 2], before[:, 2])[0] < 1e-9


def test_without_location_keys_only_the_rotation_makes_up_for_the_parents(scene):
    """Bones keyed by rotation alone (a capture's skeleton): held in the armature, a bone
    keeps its orientation there, and the distance its parents' fits move it is warned of."""
    arm = chain_rig(locations=False)
    before = armature_poses(arm)
    report = api.fit(list(arm.pose.bones), fit_in_armature=True)
    assert report.ok
    after = armature_poses(arm)
    hand = report.items[2]
    _, dr = errors(after[:, 2], before[:, 2])
    assert dr <= 0.5 + 1e-3 and hand.fit_chain_angle <= 0.5 + 1e-3
    # its head is where its parents' fits put it: held there, or the warning says so
    assert hand.fit_armature_met or any("not held in the armature" in w
                                        for w in hand.warnings)


def test_the_chain_warning_names_the_option_that_holds_it(scene):
    arm = chain_rig()
    (warning,) = chain_warnings(api.fit(list(arm.pose.bones),
                                        fit_channels_alone=True).items[2])
    assert "turn Channels Alone off to hold it there" in warning


def test_a_control_step_on_an_armature_object_says_its_bones_are_the_items(scene):
    arm = chain_rig()
    assert api.fit(list(arm.pose.bones)).ok
    out = api.control_step("restore", [arm])
    assert out.changed == []
    assert out.skipped == ["Rig: not refined by LieSub; its bones are: give the pose bones "
                           "(or (armature, bone name) pairs) as the items"]
    plain = h.new_object("Plain")
    assert api.control_step("freeze", [plain]).skipped == ["Plain: not refined by LieSub"]
    out = api.control_step("restore", [(arm, "Hand")])
    assert out.skipped == [] and "Rig: Hand" in out.changed
    # Freeze of an armature object makes its generated action (every bone's) plain
    assert api.fit(list(arm.pose.bones)).ok
    out = api.control_step("freeze", [arm])
    assert out.changed == ["Rig"] and out.skipped == []


def test_a_cycle_held_in_the_armature_counts_the_dense_keys_noise(scene):
    """A looping chain (the last key repeats the first pose): held in the armature, each
    bone is fitted as a cycle, and the noise counted is the dense keys' (none), not that of
    the correction's kinks."""
    arm = h.new_armature("Loop", ["Root", "Arm", "Hand"], axis=1)
    bpy.ops.object.mode_set(mode="POSE")
    u = (FRAMES - FRAMES[0]) / (FRAMES[-1] - FRAMES[0])
    for k, pb in enumerate(arm.pose.bones):
        pb.rotation_mode = "XYZ"
        rot = np.stack([0.3 * np.sin(2 * np.pi * u * (k + 1)), 0.2 * np.cos(2 * np.pi * u),
                        0.5 * np.sin(2 * np.pi * u * (k + 1))], axis=1)
        loc = np.stack([0.1 * np.sin(2 * np.pi * u), 0 * u, 0.05 * np.cos(2 * np.pi * u)],
                       axis=1) if k == 0 else np.zeros((len(u), 3))
        h.insert_keys(pb, list(FRAMES), location=loc, rotation=rot)
    bpy.context.view_layer.update()
    before = armature_poses(arm)
    report = api.fit(list(arm.pose.bones), fit_in_armature=True, cyclic="ON")
    assert report.ok
    after = armature_poses(arm)
    for i, rep in enumerate(report.items):
        assert rep.cyclic and rep.fit_met, rep.label
        assert rep.fit_noise_distance < 1e-3 and rep.fit_tolerance_distance < 1.001
        dt, dr = errors(after[:, i], before[:, i])
        assert dt * 1e3 <= 1.0 + SLACK_MM and dr <= 0.5 + 1e-3, rep.label


def test_a_bone_fitted_again_alone_is_held_under_its_parents_as_they_play(scene):
    """Parents fitted in an earlier run count: the hand fitted again alone, In the Armature,
    is held under its parents' fits as they play (and its figure in the armature is theirs
    and its own together); after an edit of a parent's controls, fitting the hand again
    holds it under the edited motion."""
    arm = chain_rig()
    before = armature_poses(arm)
    assert api.fit([arm.pose.bones["Root"], arm.pose.bones["Arm"]],
                   fit_channels_alone=True).ok
    (hand,) = api.fit([arm.pose.bones["Hand"]], fit_in_armature=True).items
    assert hand.fit_met and "fitted to its pose in the armature under the fits of Rig: Arm, " \
        "Rig: Root" in " ".join(hand.notes)
    dt, dr = errors(armature_poses(arm)[:, 2], before[:, 2])
    assert dt * 1e3 <= 1.0 + SLACK_MM and dr <= 0.5 + 1e-3
    assert hand.fit_chain_distance == pytest.approx(dt * 1e3, rel=1e-3, abs=SLACK_MM)
    # the arm's controls edited (a control turned), refined again: the hand moves with it
    link = controls.link_of(arm.pose.bones["Arm"])
    h.select_bones(arm, ["Arm"])
    assert bpy.ops.anim.liesub_edit_controls() == {"FINISHED"}
    fc = next(fc for fc in h.action_fcurves(link.control)
              if fc.data_path.endswith('"Arm"].rotation_euler') and fc.array_index == 0)
    fc.keyframe_points[len(fc.keyframe_points) // 2].co.y += 0.2
    fc.update()
    assert bpy.ops.anim.liesub_apply() == {"FINISHED"}
    moved = errors(armature_poses(arm)[:, 2], before[:, 2])[0]
    assert moved > 0.02
    (hand,) = api.fit([arm.pose.bones["Hand"]], fit_in_armature=True).items
    dt, dr = errors(armature_poses(arm)[:, 2], before[:, 2])
    assert hand.fit_met and dt * 1e3 <= 1.0 + SLACK_MM and dr <= 0.5 + 1e-3


def test_a_bone_that_cannot_be_held_says_why(scene):
    arm = chain_rig()
    (hand,) = api.fit([arm.pose.bones["Hand"]], fit_in_armature=True).items
    assert hand.fit_met and hand.fit_chain_distance is None
    # no parent of it fitted: nothing to be held under (its own error in the armature)
    assert not any("not held in the armature" in n for n in hand.notes)
    # the root bone and objects have no parents to be held under: no note
    (root,) = api.fit([arm.pose.bones["Root"]], fit_in_armature=True).items
    assert not any("not held in the armature" in n for n in root.notes)
    # a fitted bone above an unfitted one
    api.control_step("restore", [arm.pose.bones["Root"]])
    assert api.fit([arm.pose.bones["Root"]]).ok
    (hand,) = api.fit([arm.pose.bones["Hand"]], fit_in_armature=True).items
    assert any("an unfitted item lies between it and a fitted parent" in n
               for n in hand.notes)


def bvh_capture(path, n=240, fps=120):
    """A BVH file of a two-joint capture (hips with a travel, a spine turning), ``n``
    frames at ``fps``, in centimetres."""
    lines = ["HIERARCHY", "ROOT Hips", "{", "  OFFSET 0 0 0",
             "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation",
             "  JOINT Spine", "  {", "    OFFSET 0 10 0",
             "    CHANNELS 3 Zrotation Xrotation Yrotation", "    End Site", "    {",
             "      OFFSET 0 10 0", "    }", "  }", "}", "MOTION", f"Frames: {n}",
             f"Frame Time: {1 / fps:.6f}"]
    for u in np.arange(n) / n:
        w = 2 * np.pi * u
        values = [30 * np.sin(w), 90 + 5 * np.sin(2 * w), 20 * u, 10 * np.sin(w),
                  5 * np.cos(w), 180 * u, 15 * np.sin(2 * w), 10 * np.cos(w), 5 * np.sin(3 * w)]
        lines.append(" ".join(f"{v:.4f}" for v in values))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_a_bvh_capture_at_another_frame_rate_plays_through_its_keys(scene, tmp_path):
    """Blender's own BVH import of a 120 fps capture into a 24 fps scene (Scale FPS, at
    0.01): five keys a frame, none on a whole frame but the first. Fitted, every bone plays
    through its dense keys as fitted: the hips within the tolerance, the spine (keyed by
    rotation) within its own and, in the armature, by the figure the report gives."""
    import addon_utils

    addon_utils.enable("io_anim_bvh", default_set=False)
    scene.render.fps = 24
    assert bpy.ops.import_anim.bvh(filepath=str(bvh_capture(tmp_path / "capture.bvh")),
                                   use_fps_scale=True, global_scale=0.01) == {"FINISHED"}
    arm = next(ob for ob in scene.objects if ob.type == "ARMATURE")
    bones = list(arm.pose.bones)
    times = h.key_frames(bones[0])
    assert len(times) == 240 and np.median(np.diff(times)) == pytest.approx(0.2, abs=1e-3)

    def poses():
        out = []
        for t in times:
            f = int(np.floor(t))
            scene.frame_set(f, subframe=float(t - f))
            out.append([np.array(arm.matrix_world) @ np.array(pb.matrix) for pb in bones])
        return np.array(out)

    before = poses()
    hips, spine = api.fit(bones).items
    after = poses()
    assert hips.fit_met and spine.fit_met
    dt, dr = errors(after[:, 0], before[:, 0])
    assert dt * 1e3 <= 1.0 + SLACK_MM and dr <= 0.5 + 1e-3
    dt, dr = errors(after[:, 1], before[:, 1])
    assert spine.fit_chain_distance == pytest.approx(dt * 1e3, rel=1e-3, abs=SLACK_MM)
    assert spine.fit_chain_angle == pytest.approx(dr, abs=2e-3)
