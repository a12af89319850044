"""A capture fitted whole, held in the armature: a BVH written here, imported with
Blender's own importer, fitted at the defaults; what Blender plays is measured at every
dense frame (the heads, tails and orientations of the bones in the world) against the
capture. Bad input is refused naming the item, with nothing written; a long fit run
modally is cancelled with Esc, with nothing written."""

from __future__ import annotations

import math
from types import SimpleNamespace

import bpy
import bvh_rig as rig
import helpers as h
import numpy as np
import pytest
import schema_check

from liesub_addon import api
from liesub_addon.blender import compat
from liesub_addon.blender.ui import operators

pytestmark = pytest.mark.bpy

FRAMES = range(1, 301)          # the capture's 300 frames (the importer keys 1 to 300)
SLACK_MM = 0.05                 # world matrices are single precision


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    return rig.write_bvh(tmp_path_factory.mktemp("bvh") / "walk.bvh", jitter=0.01)


@pytest.fixture
def scene():
    return h.reset_scene()


def snapshot():
    """Every action's F-curves' keys, and the actions by name (what a fit may write)."""
    out = {}
    for action in bpy.data.actions:
        curves = h.action_fcurves(action)
        out[action.name] = sorted((fc.data_path, fc.array_index,
                                   tuple(np.nan_to_num(np.round(
                                       [k.co[1] for k in fc.keyframe_points], 9), nan=9e99)))
                                  for fc in curves)
    return out


def rig_curves(arm):
    """The F-curves of the armature's action (its slot's)."""
    return compat.action_fcurves(arm.animation_data.action,
                                 compat.assigned_slot(arm))[0]


def test_a_capture_fitted_whole_holds_the_tolerance_in_the_armature(scene, capture):
    arm = rig.import_bvh(capture)
    bones = list(arm.pose.bones)
    assert len(bones) == 6
    before = rig.played(arm, FRAMES)
    report = api.fit(bones)
    assert report.ok, report.message
    after = rig.played(arm, FRAMES)
    dist, ang = rig.armature_errors(before, after)
    for rep, d, a in zip(report.items, dist, ang, strict=True):
        # held where the joints are: heads, tails and orientations, under the parents'
        # fits, within the tolerance used (the one asked for plus the capture's noise)
        assert d * 1e3 <= rep.fit_tolerance_distance + SLACK_MM, rep.label
        assert a <= rep.fit_tolerance_angle + 1e-3, rep.label
        assert rep.fit_armature_met, rep.label
        # the report's figure is what plays
        assert rep.fit_armature_distance == pytest.approx(d * 1e3, abs=SLACK_MM), rep.label
        assert rep.fit_armature_angle == pytest.approx(a, abs=2e-3), rep.label
        # the little jitter raises the tolerance a little only
        assert rep.fit_tolerance_distance < 2.5 and rep.fit_tolerance_angle < 0.7
    schema_check.assert_valid(report.to_dict(), api.REPORT_SCHEMA)


def test_channels_alone_leaves_the_bones_off_in_the_armature_and_says_so(scene, capture):
    """The option that fits each bone's channels alone stays (and the old name, its
    opposite, still works): the far bones then drift by more than the tolerance."""
    arm = rig.import_bvh(capture)
    before = rig.played(arm, FRAMES)
    report = api.fit(list(arm.pose.bones), fit_in_armature=False)
    assert report.ok and report.options["fit_channels_alone"] is True
    dist, ang = rig.armature_errors(before, rig.played(arm, FRAMES))
    toe = report.items[4]
    assert dist[4] * 1e3 > 2 * toe.fit_tolerance_distance
    assert toe.fit_armature_distance == pytest.approx(dist[4] * 1e3, abs=SLACK_MM)
    assert not toe.fit_armature_met or toe.fit_armature_met is None
    assert any("in the armature" in w and "Channels Alone" in w for w in toe.warnings)


def test_the_deprecated_name_and_the_new_one_must_agree(scene):
    with pytest.raises(ValueError, match="fit_in_armature"):
        api.make_options(operation="fit", fit_in_armature=True, fit_channels_alone=True)
    assert api.make_options(operation="fit", fit_in_armature=True).fit_channels_alone is False


# ----------------------------------------------------------------------------- bad input
def refused(report, label, *words):
    """The run failed naming ``label`` with ``words`` in its error."""
    assert report.status == "failed"
    (rep,) = [r for r in report.items if r.label == label]
    assert rep.status == "failed" and rep.errors, rep
    text = " ".join(rep.errors)
    assert text.startswith(f"{label}: ") and all(w in text for w in words), text
    assert label in report.message


def test_a_bone_without_keys_is_refused_with_nothing_written(scene, capture):
    arm = rig.import_bvh(capture)
    action = arm.animation_data.action
    curves = rig_curves(arm)
    for fc in [fc for fc in curves if '"Foot"' in fc.data_path]:
        curves.remove(fc)
    keys = snapshot()
    report = api.fit(list(arm.pose.bones))
    refused(report, f"{arm.name}: Foot", "no keys", "Channels Alone")
    assert snapshot() == keys and arm.animation_data.action == action


def test_a_bone_keyed_on_some_frames_only_is_refused(scene, capture):
    arm = rig.import_bvh(capture)
    for fc in rig_curves(arm):
        if '"Leg"' in fc.data_path:
            for k in reversed(range(150, len(fc.keyframe_points))):
                fc.keyframe_points.remove(fc.keyframe_points[k])
    keys = snapshot()
    report = api.fit(list(arm.pose.bones))
    refused(report, f"{arm.name}: Leg", "keys on some frames only", "150 frames")
    assert snapshot() == keys
    # on its channels alone, each bone is fitted on its own frames
    assert api.fit(list(arm.pose.bones), fit_channels_alone=True).ok


def test_frames_with_nan_are_refused(scene, tmp_path, monkeypatch):
    """Refused before any bone is fitted (the run would write nothing): the bone with the
    bad frames fails, naming them, and the others are not written."""
    from liesub_addon.blender.fit import plan

    arm = rig.import_bvh(rig.write_bvh(tmp_path / "nan.bvh", n=120, missing=[40]))
    keys = snapshot()
    fitted = []
    real = plan.fit_controls
    monkeypatch.setattr(plan, "fit_controls", lambda *a, **k: fitted.append(1) or real(*a, **k))
    report = api.fit(list(arm.pose.bones))
    assert report.status == "failed"
    bad = [r for r in report.items if r.status == "failed"]
    assert bad and all(any("not finite" in e for e in r.errors) for r in bad), report.message
    assert {r.status for r in report.items} - {"failed"} == {"not_written"}
    assert fitted == []
    assert snapshot() == keys and not any(a.name.endswith(".fit") for a in bpy.data.actions)


def test_a_bone_is_first_fitted_at_the_angle_its_tail_and_joints_allow(scene, capture,
                                                                        monkeypatch):
    """Held in the armature, each bone's first fit takes the asked angle, or less where
    that angle would move its tail or a child's head (at its lever, the farthest of them)
    out of its share of the distance tolerance; its own distance stays the asked one."""
    from liesub_addon.blender.fit import chains, hold, plan

    arm = rig.import_bvh(capture)
    first = {}
    real = plan.fit_controls

    def spy(times, poses, *a, **k):
        first.setdefault(len(first), k["tolerance"])
        return real(times, poses, *a, **k)

    asked = math.radians(0.5)                         # the default angle
    tighter = []
    for pb in arm.pose.bones:
        first.clear()
        monkeypatch.setattr(plan, "fit_controls", spy)
        api.fit([pb])
        distance, angle = first[0]
        share = hold.AIM * hold.JOINT_SHARE * distance / chains.lever(pb)
        assert angle == pytest.approx(min(asked, share)), pb.name
        tighter.append(share < asked)
    assert any(tighter) and not all(tighter)            # long bones only


def test_a_refit_to_hold_a_bone_starts_from_its_last_fit(scene, capture, monkeypatch):
    """Every refit that tightens a bone's own tolerance to hold it in the armature is given
    the bone's fit before it as the count search's warm start."""
    from liesub_addon.blender.fit import plan

    arm = rig.import_bvh(capture)
    calls = []
    real = plan.fit_controls

    def spy(times, poses, *a, **k):
        fit = real(times, poses, *a, **k)
        calls.append((k.get("warm_start"), fit, k["tolerance"]))
        return fit

    monkeypatch.setattr(plan, "fit_controls", spy)
    report = api.fit(list(arm.pose.bones))
    assert report.ok
    refits = [(i, c) for i, c in enumerate(calls) if c[0] is not None]
    assert len(refits) == sum(r.fit_tightened for r in report.items) > 0
    for i, (warm, fit, tol) in refits:
        assert warm is calls[i - 1][1]                  # the same bone's fit just before
        assert tol[0] < calls[i - 1][2][0] and fit.met  # at a tighter tolerance, met


def test_a_tolerance_below_the_noise_without_above_the_noise_ends_and_says_so(scene,
                                                                              tmp_path):
    """A capture jittering by far more than the tolerance, Above the Noise off: the fit
    follows the noise (a control pose per key), ends (no endless tightening in the
    armature) and names each bone and what would hold it."""
    from liesub_addon.blender.fit import hold

    arm = rig.import_bvh(rig.write_bvh(tmp_path / "noisy.bvh", n=120, jitter=1.0,
                                       bones=rig.CHAIN[:3]))
    report = api.fit(list(arm.pose.bones), fit_above_noise=False, fit_distance=0.01,
                     fit_angle=0.001, scheme="CUBIC_BSPLINE")
    for rep in report.items:
        assert rep.fit_tightened <= hold.MAX_TIGHTEN
        assert any(w.startswith(f"{rep.label}: ") and "turn on Above the Noise" in w
                   for w in rep.warnings), rep.warnings


def test_linked_data_is_refused(scene, capture, tmp_path):
    rig.import_bvh(capture)
    lib = tmp_path / "lib.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(lib))
    h.reset_scene()
    with bpy.data.libraries.load(str(lib), link=True) as (src, dst):
        dst.objects = [n for n in src.objects]
    arm = next(ob for ob in dst.objects if ob.type == "ARMATURE")
    bpy.context.scene.collection.objects.link(arm)
    report = api.fit([arm])
    assert report.status == "failed" or not report.refined
    text = " ".join(e for r in report.items for e in (*r.errors, *r.warnings))
    assert arm.name in text and ("linked" in text or "not editable" in text), text


# ------------------------------------------------------------------------ cancel (Esc)
def test_a_long_fit_run_modally_is_cancelled_with_esc_and_nothing_is_written(scene,
                                                                              capture):
    """The operator's modal run, driven by hand in background mode (no window here: its
    ``modal`` is called with timer events and then a fake Esc event): it fits one item per
    step, shows its progress and, cancelled, writes nothing."""
    arm = rig.import_bvh(capture)
    keys = snapshot()
    cls = operators.ANIM_OT_liesub_fit
    messages = []
    op = SimpleNamespace(report=lambda kind, text: messages.append((kind, text)))
    for name in ("begin", "modal", "_end", "_result", "report_run"):
        setattr(op, name, getattr(cls, name).__get__(op))
    options = api.make_options(operation="fit")
    ctx = bpy.context
    op.begin(ctx, options, list(arm.pose.bones))
    for _ in range(3):      # three items fitted, the others not yet
        assert op.modal(ctx, SimpleNamespace(type="TIMER", value="NOTHING")) == \
            {"RUNNING_MODAL"}
    assert op.modal(ctx, SimpleNamespace(type="ESC", value="PRESS")) == {"CANCELLED"}
    assert ({"WARNING"}, "Fit cancelled: nothing changed") in messages
    assert snapshot() == keys
    assert not any(a.name.endswith(".fit") for a in bpy.data.actions)
    assert all(pb.matrix_basis == arm.pose.bones[pb.name].matrix_basis
               for pb in arm.pose.bones)
    # the same run stepped to its end writes the fit
    op.begin(ctx, options, list(arm.pose.bones))
    result = None
    for _ in range(10000):
        result = op.modal(ctx, SimpleNamespace(type="TIMER", value="NOTHING"))
        if result != {"RUNNING_MODAL"}:
            break
    assert result == {"FINISHED"}
    assert operators.LAST_FIT.ok and len(operators.LAST_FIT.items) == 6
    assert any(a.name.endswith(".fit") for a in bpy.data.actions)


# ------------------------------------------------------------------------ child objects
def test_an_object_fitted_with_its_parent_object_is_held_in_the_world(scene):
    """Object parenting: a child one metre from a turning parent, both fitted, plays
    within the tolerance in the world; on its channels alone it is off by more."""
    u = np.linspace(0.0, 1.0, 240)
    frames = list(range(1, 241))
    parent = h.new_object("Parent")
    child = h.new_object("Child")
    child.parent = parent
    h.insert_keys(parent, frames, location=np.stack([0.3 * u, 0.1 * np.sin(6 * u), 0 * u], 1),
                  rotation=np.stack([0.4 * np.sin(5 * u), 0.3 * np.cos(4 * u),
                                     1.5 * np.sin(3 * u)], 1))
    h.insert_keys(child, frames, location=np.stack([1.0 + 0 * u, 0.05 * np.sin(7 * u),
                                                    0 * u], 1),
                  rotation=np.stack([0.5 * np.sin(4 * u), 0.2 * u, 0.3 * np.cos(5 * u)], 1))
    bpy.context.view_layer.update()

    def world():
        out = []
        for f in frames:
            bpy.context.scene.frame_set(f)
            out.append(np.array(child.matrix_world, dtype=np.float64))
        return np.array(out)

    def off(a, b):
        R = np.einsum("nki,nkj->nij", a[:, :3, :3], b[:, :3, :3])
        cos = np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1, 1)
        return (np.linalg.norm(a[:, :3, 3] - b[:, :3, 3], axis=1).max() * 1e3,
                np.degrees(np.arccos(cos)).max())

    before = world()
    report = api.fit([parent, child], fit_channels_alone=True)
    alone = off(world(), before)
    assert report.ok and report.items[1].fit_armature_distance == pytest.approx(
        alone[0], abs=SLACK_MM)
    api.control_step("restore", [parent, child])
    report = api.fit([parent, child])
    assert report.ok, report.message
    held = off(world(), before)
    rep = report.items[1]
    assert held[0] <= rep.fit_tolerance_distance + SLACK_MM
    assert held[1] <= rep.fit_tolerance_angle + 0.01
    assert rep.fit_armature_met and alone[0] > 1.5 * held[0]
