"""The fit's model chosen for the user (option ``fit_model``, default AUTO): the report and
the redo panel show what Auto chose, and the controls played are the chosen model's.

The dense keys are LieSub's own refinement of known controls (keyed on whole frames and
frozen: plain keys, nothing linked), so the model, its count and its control poses are
known; what plays is measured with ``frame_set`` and ``matrix_world``.
"""

from __future__ import annotations

import sys
import types

import bpy
import helpers as h
import numpy as np
import pytest
import schema_check

from liesub_addon import api, batch
from liesub_addon import options as table

pytestmark = pytest.mark.bpy

KEYS = np.arange(1, 58, 8, dtype=np.float64)   # 8 controls, 8 frames apart
DENSE = np.arange(1, 58, dtype=np.float64)      # 3 rounds on whole frames: 57 dense keys
SLACK_T, SLACK_R = 2e-5, 2e-3                   # float32 keys and matrices


def blender_module(name):
    return sys.modules[f"liesub_addon.blender.{name}"]


@pytest.fixture
def scene():
    return h.reset_scene()


def known_refinement(name, scheme, group, seed=5):
    """An object keyed at 8 random controls, refined (3 rounds) on every whole frame and
    frozen: dense keys only. Returns the object and the controls' world matrices."""
    rng = np.random.default_rng(seed)
    ob = h.new_object(name, "QUATERNION")
    locs = rng.normal(0.0, 1.0, (len(KEYS), 3))
    rots, prev = [], None
    for r in rng.normal(0.0, 0.5, (len(KEYS), 3)):
        prev = h.rotation_value(h.Euler(r).to_matrix(), "QUATERNION", prev)
        rots.append(prev)
    h.insert_keys(ob, list(KEYS), location=locs, rotation=rots)
    controls = h.world_matrices(ob, KEYS)
    assert api.refine([ob], scheme=scheme, rounds=3, group=group, key_placement="FRAMES",
                      keep_holds=False).ok
    api.control_step("freeze", [ob])
    bpy.data.actions.remove(bpy.data.actions[f"{name}.controls"])   # only the dense keys
    np.testing.assert_array_equal(h.key_frames(ob), DENSE)
    return ob, controls


def errors(a, b):
    """Largest translation and rotation (degrees) between two pose arrays (the angle by
    atan2 of the sine and the cosine: acos alone reads single-precision matrices 0.03
    degrees apart where they agree)."""
    dt = np.linalg.norm(a[:, :3, 3] - b[:, :3, 3], axis=1).max()
    rel = np.einsum("nji,njk->nik", a[:, :3, :3], b[:, :3, :3])
    cos = (np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0
    skew = np.stack([rel[:, 2, 1] - rel[:, 1, 2], rel[:, 0, 2] - rel[:, 2, 0],
                     rel[:, 1, 0] - rel[:, 0, 1]], axis=1)
    angle = np.arctan2(0.5 * np.linalg.norm(skew, axis=1), cos)
    return float(dt), float(np.degrees(angle).max())


def redo_panel(report):
    """What the fit's redo panel draws after ``report`` (at Auto): the draw of the operator
    class on its default properties, with the run's report as the last one."""
    ops = h.operators_module()
    op_cls = bpy.types.ANIM_OT_liesub_fit
    fake = types.SimpleNamespace(**{o.name: o.default_for(table.FIT) for o in table.OPTIONS})
    fake.tension = float(fake.tension)
    fake.fit_model = "AUTO"
    fake.tension_scheme, fake.layout, fake.operation = "", h.FakeLayout(), table.FIT
    fake.properties = types.SimpleNamespace(is_property_set=lambda name: False)
    fake.gather_options = lambda update=True: op_cls.gather_options(fake, update)
    assert ops.LAST_FIT is report
    op_cls.draw(fake, bpy.context)
    return fake.layout.log


CASES = [("FOUR_POINT", "SE3", "four_point"), ("CUBIC_BSPLINE", "SO3_R3", "cubic_bspline")]


@pytest.mark.parametrize("scheme,group,core", CASES)
def test_auto_recovers_known_controls_and_says_so(scene, scheme, group, core):
    ob, controls = known_refinement("Known", scheme, group)
    dense = h.world_matrices(ob, DENSE)
    h.select_objects([ob])
    # Above the Noise off: the noise estimate may read the sharp exact motion as jitter
    assert bpy.ops.anim.liesub_fit("EXEC_DEFAULT", fit_model="AUTO",
                                   fit_above_noise=False) == {"FINISHED"}
    report = h.operators_module().LAST_FIT
    rep = report.items[0]
    assert report.options["fit_model"] == "AUTO" and rep.status == "refined"
    choice = rep.fit_model_choice
    assert choice is not None and choice["exact"]
    want_group = "SE3" if group == "SE3" else "SO3xR3"
    assert (choice["scheme"], choice["group"], choice["rounds"], choice["overhang"]) == (
        core, want_group, 3, 0)
    assert rep.fit_controls == choice["count"] == len(KEYS)
    assert choice["numbers"] == len(KEYS) * (1 + 4 + 3)   # frame, quaternion, location
    assert any(c["count"] == len(KEYS) for c in choice["candidates"])
    assert any(f"Auto chose {choice['reason']}" in n for n in rep.notes)
    schema_check.assert_valid(report.to_dict(), api.REPORT_SCHEMA)
    # the control keys are the known controls, at their frames
    fit_action = ob.animation_data.action["liesub_source"]
    assert fit_action.name.endswith(".fit")
    ob.animation_data.action = fit_action
    np.testing.assert_array_equal(h.key_frames(ob), KEYS)
    dt, dr = errors(h.world_matrices(ob, KEYS), controls)
    assert dt <= 1e-5 and dr <= 1e-3
    api.control_step("restore", [ob])   # plays the dense keys again
    h.select_objects([ob])
    assert api.fit([ob], fit_model="AUTO", fit_above_noise=False).ok
    # what plays is the chosen model's refinement of them: the dense keys again
    dt, dr = errors(h.world_matrices(ob, DENSE), dense)
    assert dt <= SLACK_T and dr <= SLACK_R
    # the refinement is recorded with the chosen model (Apply and Edit derive it again)
    link = blender_module("controls.links").link_of(ob)
    assert link.record["scheme"] == scheme and link.record["rounds"] == 3
    assert link.record["group"] == ("SE3" if group == "SE3" else "SO3_R3")


def test_the_redo_panel_shows_autos_choice(scene):
    ob, _ = known_refinement("Panel", "FOUR_POINT", "SE3")
    h.select_objects([ob])
    assert bpy.ops.anim.liesub_fit("EXEC_DEFAULT", fit_model="AUTO",
                                   fit_above_noise=False) == {"FINISHED"}
    report = h.operators_module().LAST_FIT
    assert report.options["fit_model"] == "AUTO"
    log = redo_panel(report)
    labels = [e[1] for e in log if e[0] == "label"]
    assert "Panel: Four-point, SE(3), reflected, 3 rounds, 8 controls" in labels
    props = [e[1] for e in log if e[0] == "prop"]
    assert props[0] == "fit_model"
    # the model options sit in the Override sub-panel, closed at Auto
    at = log.index(("panel", "LIESUB_fit_model_override", True))
    after = [e[1] for e in log[at:] if e[0] == "prop"]
    assert after[:4] == ["scheme", "tension", "ends", "rounds"]  # four-point: its tension


def test_manual_fits_the_given_model(scene):
    ob, _ = known_refinement("Manual", "FOUR_POINT", "SE3")
    h.select_objects([ob])
    report = api.fit([ob], fit_model="MANUAL", scheme="CUBIC_BSPLINE", group="SO3_R3",
                     fit_above_noise=False)
    rep = report.items[0]
    assert report.ok and rep.fit_model_choice is None
    assert not any("Auto chose" in n for n in rep.notes)
    link = blender_module("controls.links").link_of(ob)
    assert link.record["scheme"] == "CUBIC_BSPLINE" and link.record["group"] == "SO3_R3"
    # another model than the keys' own: it takes more controls than the known 8
    assert rep.fit_controls > len(KEYS)


def test_auto_stores_fewer_numbers_than_the_old_defaults_on_smooth_motion(scene):
    """A smooth path keyed on every frame: Auto against the Manual defaults (four-point,
    SO(3) x R3, extrapolated ends, past the ends, 3 rounds), both played within the
    tolerance."""
    ob = h.new_object("Path", "QUATERNION")
    u = np.linspace(0.0, 1.0, 161)
    frames = np.arange(1, 162, dtype=np.float64)
    locs = np.stack([4 * np.sin(2 * np.pi * u) + 0.5 * np.sin(6 * np.pi * u),
                     3 * np.cos(2 * np.pi * u), 1.5 + 0.3 * np.sin(4 * np.pi * u)], 1)
    rots, prev = [], None
    for a in np.stack([0.3 * np.sin(2 * np.pi * u), 0.2 * np.cos(4 * np.pi * u),
                       1.6 * np.pi * u], 1):
        prev = h.rotation_value(h.Euler(a).to_matrix(), "QUATERNION", prev)
        rots.append(prev)
    h.insert_keys(ob, list(frames), location=locs, rotation=rots)
    dense = h.world_matrices(ob, frames)
    h.select_objects([ob])
    counts = {}
    for model in ("MANUAL", "AUTO"):
        report = api.fit([ob], fit_model=model)
        rep = report.items[0]
        assert report.ok and rep.fit_met
        dt, dr = errors(h.world_matrices(ob, frames), dense)
        assert dt <= 1e-3 + SLACK_T and dr <= 0.5 + SLACK_R, model
        counts[model] = rep.fit_controls
        api.control_step("restore", [ob])
    assert counts["AUTO"] < counts["MANUAL"]


@pytest.mark.parametrize("flags,model", [
    ([], "MANUAL"), (["--fit-model", "auto"], "AUTO"), (["--scheme", "cubic_bspline"], "MANUAL"),
    (["--rounds", "4"], "MANUAL"),
    (["--no-fit-overhang"], "MANUAL"), (["--group", "se3"], "MANUAL"),
    (["--scheme", "cubic_bspline", "--fit-model", "auto"], "AUTO"),
    (["--fit-model", "manual"], "MANUAL")])
def test_batch_fit_model_is_manual_when_a_model_is_given(flags, model):
    args = batch.parse_args(["--objects", "A", "--output", "o.blend", "--fit", *flags])
    assert batch.operator_kwargs(args)["fit_model"] == model
    # and the API does the same from the options given
    given = {"scheme": "CUBIC_BSPLINE"} if "--scheme" in flags else {}
    opts = api.make_options(operation="fit", **given)
    assert opts.fit_model == "MANUAL"   # the default, and a model given is Manual
    opts = api.make_options(operation="fit", fit_model="AUTO")
    assert opts.fit_model == "AUTO"
