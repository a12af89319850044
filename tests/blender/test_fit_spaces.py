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
from mathutils import Matrix
from test_fit_noise import FRAMES, smooth
from test_fitting import errors, world

from liesub_addon import api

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
