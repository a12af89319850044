"""The end rule of open curves (option ``ends``) in the Blender layer: Refine Keys, the link
to the control keys (Apply, the live preview), Fit Control Poses and the API.

EXTRAPOLATE continues the difference sequence past each end by the quadratic through the
three nearest differences, so the four-point scheme reproduces cubics up to the ends;
REFLECT (the default) gives the refined motion no acceleration at its ends. Expectations
come from what Blender plays (``frame_set``), from a polynomial the refinement must
reproduce, from the core called on the keys Blender holds, or from a twin item refined
once, never from numbers taken from the add-on.
"""

from __future__ import annotations

import bpy
import helpers as h
import numpy as np
import pytest

from liesub_addon import api
from liesub_addon import options as table
from liesub_addon.blender.controls import links as controls
from liesub_addon.blender.refine import plan as steps
from liesub_addon.blender.ui import live, preview
from liesub_addon.core import get_scheme
from liesub_addon.core.keys import refine_keys

pytestmark = pytest.mark.bpy

FRAMES = [1.0, 11.0, 21.0, 31.0, 41.0]


@pytest.fixture
def scene():
    return h.reset_scene()


def refine(**kw):
    return bpy.ops.anim.liesub_subdivide("EXEC_DEFAULT", **kw)


def keyed(name, seed=1, frames=FRAMES):
    """An object keyed with location and rotation at ``frames`` (same keys per seed)."""
    rng = np.random.default_rng(seed)
    ob = h.new_object(name, "XYZ")
    n = len(frames)
    h.insert_keys(ob, frames, location=np.cumsum(rng.uniform(-1.0, 1.0, (n, 3)), axis=0),
                  rotation=np.cumsum(rng.uniform(-0.5, 0.5, (n, 3)), axis=0))
    return ob


def played_curves(ob):
    return {(fc.data_path, fc.array_index): h.key_coords(fc) for fc in h.id_fcurves(ob)}


def twin_refined(seed, edit=None, **kw):
    """The keys an object keyed like ``keyed(seed=seed)`` (then ``edit(ob)``) gets from one
    refinement with ``kw``."""
    twin = keyed("Twin", seed)
    if edit is not None:
        edit(twin)
    h.select_objects([twin])
    assert refine(**kw) == {"FINISHED"}
    out = played_curves(twin)
    action = twin.animation_data.action
    source = controls.source_of(action)
    bpy.data.objects.remove(twin)
    for a in (action, source):
        bpy.data.actions.remove(a)
    bpy.context.view_layer.update()
    return out


def assert_same_keys(a, b):
    assert set(a) == set(b)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=str(k))


def differ(a, b) -> float:
    return max(float(np.abs(a[k] - b[k]).max()) for k in a)


# ------------------------------------------------------------------------------ refine
@pytest.mark.parametrize("hold", [False, True], ids=["whole", "before_a_hold"])
def test_extrapolated_ends_reproduce_a_cubic_up_to_the_ends(scene, hold):
    # Location on a cubic in the frame, refined by the linear four-point rule (SO(3) x R3):
    # with EXTRAPOLATE every refined key lies on the cubic; the reflection bends the
    # motion straight next to the ends. With a hold after the last key the motion is
    # refined piece by piece (the stretch before the hold is an open curve of its own).
    def cubic(f):
        s = (np.asarray(f) - 1.0) / 10.0
        return np.stack([0.5 * s ** 3 - s ** 2 + 2.0 * s, 0.2 * s ** 3, s - 0.3 * s ** 2],
                        axis=-1)

    frames = FRAMES + ([51.0] if hold else [])
    locations = cubic(frames)
    locations[-1] = locations[len(FRAMES) - 1]
    got = {}
    for ends in ("REFLECT", "EXTRAPOLATE"):
        ob = h.new_object(f"Cubic{ends}", "XYZ")
        h.insert_keys(ob, frames, location=locations, rotation=[(0.0, 0.0, 0.0)] * len(frames))
        h.select_objects([ob])
        assert refine(scheme="FOUR_POINT", rounds=3, group="SO3_R3", ends=ends) == {
            "FINISHED"}
        refined = h.key_frames(ob)
        assert len(refined) == 8 * (len(FRAMES) - 1) + 1 + hold
        refined = refined[refined <= FRAMES[-1]]
        got[ends] = h.channel_values(ob, "location", refined, 3) - cubic(refined)
    np.testing.assert_allclose(got["EXTRAPOLATE"], 0.0, atol=2e-6)
    assert np.abs(got["REFLECT"][1:8]).max() > 1e-3          # next to the first key
    assert np.abs(got["REFLECT"][-8:-1]).max() > 1e-3        # next to the last key


def test_extrapolated_keys_are_the_cores_and_keep_the_end_keys(scene):
    ob = keyed("Cube", 4)
    poses, scales = h.evaluated_poses(ob, FRAMES)          # the keys Blender holds
    h.select_objects([ob])
    assert refine(scheme="FOUR_POINT", rounds=2) == {"FINISHED"}
    reflect = played_curves(ob)
    assert refine(scheme="FOUR_POINT", rounds=2, ends="EXTRAPOLATE") == {"FINISHED"}
    extrapolate = played_curves(ob)
    rec = controls.link_of(ob).record
    assert rec["ends"] == "EXTRAPOLATE" and rec["scheme"] == "FOUR_POINT"
    # the core on the same keys, and what Blender plays at the refined times
    core = refine_keys(np.array(FRAMES), poses, scales, get_scheme("four_point"), 2,
                       group="SE3", ends="extrapolate")
    np.testing.assert_allclose(h.key_frames(ob), core.times)
    got, _ = h.played(ob, core.times)
    np.testing.assert_allclose(got, core.poses, atol=2e-5)
    reflected = refine_keys(np.array(FRAMES), poses, scales, get_scheme("four_point"), 2,
                            group="SE3")
    assert np.abs(got - reflected.poses).max() > 1e-3
    for key, values in extrapolate.items():
        other = reflect[key]
        # the first and the last key are the control keys, whatever the end rule
        np.testing.assert_array_equal(values[[0, -1]], other[[0, -1]])
        # every control key is kept (interpolatory), at its frame
        np.testing.assert_array_equal(values[::4, 0], FRAMES)
    assert max(float(np.abs(extrapolate[k][1:4, 1] - reflect[k][1:4, 1]).max())
               for k in extrapolate) > 1e-3                # next to the first key
    assert max(float(np.abs(extrapolate[k][-4:-1, 1] - reflect[k][-4:-1, 1]).max())
               for k in extrapolate) > 1e-3                # next to the last key
    keys = transform_keys(controls.link_of(ob).control)
    for key, values in extrapolate.items():
        np.testing.assert_allclose(values[[0, -1]], keys[key][[0, -1]], atol=1e-6)


def test_a_stale_extrapolate_with_an_approximating_scheme_reflects(scene):
    expected = twin_refined(5, rounds=2)
    ob = keyed("Cube", 5)
    h.select_objects([ob])
    # what a redo panel left at EXTRAPOLATE gives after switching to a B-spline scheme
    assert refine(rounds=2, ends="EXTRAPOLATE") == {"FINISHED"}
    assert_same_keys(played_curves(ob), expected)
    assert h.last_run().report.options["ends"] == "REFLECT"
    assert steps.Options(scheme="CHAIKIN", ends="EXTRAPOLATE").core_ends() == "reflect"
    assert steps.Options(scheme="SIX_POINT", ends="EXTRAPOLATE").core_ends() == "extrapolate"
    assert steps.Options(scheme="SIX_POINT").core_ends() == "reflect"


def test_the_api_refuses_extrapolate_with_an_approximating_scheme(scene):
    ob = keyed("Cube", 6)
    with pytest.raises(ValueError, match="'ends'.*FOUR_POINT or SIX_POINT.*CUBIC_BSPLINE") as exc:
        api.refine([ob], ends="extrapolate")
    assert exc.value.name == "ends"
    assert len(h.key_frames(ob)) == len(FRAMES)             # nothing written
    assert api.make_options(scheme="dfh", ends="reflect").core_ends() == "reflect"
    report = api.refine([ob], scheme="six_point", rounds=1, ends="extrapolate")
    assert report.ok and report.options["ends"] == "EXTRAPOLATE"


def test_the_table_names_the_interpolatory_schemes_of_the_core():
    core = {item.identifier for item in table.SCHEME_ITEMS
            if steps.make_scheme(item.identifier).is_interpolatory}
    assert set(table.INTERPOLATORY_SCHEMES) == core == {"FOUR_POINT", "SIX_POINT"}


# ------------------------------------------------------------------------------ link
def move_key(ob, attr, index, key, value):
    fc = h.item_fcurve(ob, attr, index)
    for point in ("co", "handle_left", "handle_right"):
        getattr(fc.keyframe_points[key], point).y = value
    fc.update()


def edit(ob):
    move_key(ob, "location", 0, 1, 3.0)                    # frame 11, next to the first key


def test_the_link_keeps_the_end_rule(scene):
    opts = {"scheme": "FOUR_POINT", "rounds": 2}
    extrapolated = twin_refined(7, edit, ends="EXTRAPOLATE", **opts)
    reflected = twin_refined(7, edit, **opts)
    assert differ(extrapolated, reflected) > 1e-3
    ob = keyed("Cube", 7)
    h.select_objects([ob])
    assert refine(ends="EXTRAPOLATE", **opts) == {"FINISHED"}
    assert bpy.ops.anim.liesub_edit_controls() == {"FINISHED"}
    edit(ob)
    # the live preview refines with the recorded end rule
    assert live.changed()
    assert live.refresh() == 1
    shown = preview.current()[0].copy()
    ctx = bpy.context
    for ends, same in (("EXTRAPOLATE", True), ("REFLECT", False)):
        preview.show(ctx, preview.compute(ctx, steps.Options(ends=ends, **opts), [ob]))
        assert np.array_equal(preview.current()[0], shown) == same, ends
    preview.disable()
    # Apply derives the refined keys again with it
    assert bpy.ops.anim.liesub_apply() == {"FINISHED"}
    assert_same_keys(played_curves(ob), extrapolated)
    assert controls.link_of(ob).record["ends"] == "EXTRAPOLATE"


def test_a_record_without_the_end_rule_reads_as_reflect(scene):
    opts = {"scheme": "FOUR_POINT", "rounds": 2}
    reflected = twin_refined(8, edit, **opts)
    ob = keyed("Cube", 8)
    h.select_objects([ob])
    assert refine(ends="EXTRAPOLATE", **opts) == {"FINISHED"}
    link = controls.link_of(ob)
    del link.generated[controls.RECORDS][link.key]["ends"]   # a record of an older version
    assert "ends" not in controls.link_of(ob).record
    assert bpy.ops.anim.liesub_edit_controls() == {"FINISHED"}
    edit(ob)
    assert bpy.ops.anim.liesub_apply() == {"FINISHED"}
    assert_same_keys(played_curves(ob), reflected)
    assert controls.link_of(ob).record["ends"] == "REFLECT"


# ------------------------------------------------------------------------------ fit
DENSE = np.arange(1, 61, dtype=np.float64)                  # one key per frame
TOL_MM, TOL_DEG = 1.0, 0.5


def free_fall(name):
    """A thrown die: a free-fall parabola (24 frames a second, g = 9.81) turning at a
    constant rate about a tilted axis, one key per frame."""
    ob = h.new_object(name, "QUATERNION")
    s = (DENSE - 1.0) / 24.0
    loc = np.stack([2.0 * s, 0.5 * s, 5.0 * s - 0.5 * 9.81 * s ** 2], axis=1)
    axis = np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])
    half = 1.5 * s
    rot = np.concatenate([np.cos(half)[:, None], np.sin(half)[:, None] * axis], axis=1)
    h.insert_keys(ob, DENSE.tolist(), location=loc, rotation=rot)
    return ob


def transform_keys(action):
    return {(fc.data_path, fc.array_index): h.key_coords(fc) for fc in h.action_fcurves(action)}


world = h.world_matrices


def test_extrapolated_fit_of_free_flight_takes_fewer_controls(scene):
    counts = {}
    for ends in ("REFLECT", "EXTRAPOLATE"):
        ob = free_fall(f"Die{ends}")
        dense_action = ob.animation_data.action
        dense_keys = transform_keys(dense_action)
        before = world(ob, DENSE)
        h.select_objects([ob])
        assert bpy.ops.anim.liesub_fit("EXEC_DEFAULT", scheme="FOUR_POINT", ends=ends,
                                       group="SE3", fit_distance=TOL_MM,
                                       fit_angle=TOL_DEG) == {"FINISHED"}
        rep = h.operators_module().LAST_FIT.items[0]
        assert rep.status == "refined" and rep.fit_met, rep
        fit_action = bpy.data.actions[dense_action.name + ".fit"]
        counts[ends] = len(h.key_coords(h.action_fcurves(fit_action)[0]))
        assert counts[ends] == rep.fit_controls
        # the controls are refined with the fit's end rule: within the tolerance everywhere
        after = world(ob, DENSE)
        assert np.linalg.norm(after[:, :3, 3] - before[:, :3, 3], axis=1).max() <= (
            TOL_MM * 1e-3 + 2e-5)
        assert controls.link_of(ob).record["ends"] == ends
        # restore plays the dense keys again
        assert bpy.ops.anim.liesub_restore() == {"FINISHED"}
        assert ob.animation_data.action == dense_action
        restored = transform_keys(dense_action)
        assert restored.keys() == dense_keys.keys()
        for key, values in dense_keys.items():
            np.testing.assert_array_equal(restored[key], values)
        np.testing.assert_allclose(world(ob, DENSE), before, atol=1e-6)
    assert counts["EXTRAPOLATE"] < counts["REFLECT"], counts


def fast_spin(name, mode):
    """A die in free flight turning 40 degrees a frame about a tilted axis (one key per
    frame; Euler keys continuous, as a simulation baked to Euler keys gives them)."""
    from scipy.spatial.transform import Rotation

    ob = h.new_object(name, mode)
    s = (DENSE - 1.0) / 24.0
    loc = np.stack([2.0 * s, 0.5 * s, 5.0 * s - 0.5 * 9.81 * s ** 2], axis=1)
    axis = np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])
    rot = Rotation.from_rotvec(np.outer(np.radians(40.0) * (DENSE - 1.0), axis))
    if mode == "QUATERNION":
        q = rot.as_quat()[:, [3, 0, 1, 2]]
        flips = np.concatenate(([1.0], np.where(np.sum(q[1:] * q[:-1], axis=1) < 0, -1.0,
                                                1.0)))
        rotation = q * np.cumprod(flips)[:, None]  # sign-continuous, as Blender bakes them
    else:
        rotation = np.unwrap(rot.as_euler("xyz"), axis=0)
    h.insert_keys(ob, DENSE.tolist(), location=loc, rotation=rotation)
    return ob


def turns(P):
    """Rotation angles (degrees) between consecutive poses (4x4)."""
    R = np.einsum("nji,njk->nik", P[:-1, :3, :3], P[1:, :3, :3])
    return np.degrees(np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1, 1)))


@pytest.mark.parametrize("mode", ["QUATERNION", "XYZ"])
def test_a_fast_spin_plays_as_fitted(scene, mode):
    """Few controls of a fast spin turn far between them. Quaternion control keys are read
    the short way, so the fit keeps each control step under half a turn there; the motion
    played is the dense one within the tolerance on every frame, rotation included."""
    ob = fast_spin(f"Spin{mode}", mode)
    before = world(ob, DENSE)
    h.select_objects([ob])
    assert bpy.ops.anim.liesub_fit("EXEC_DEFAULT", scheme="FOUR_POINT", ends="EXTRAPOLATE",
                                   group="SO3_R3", fit_distance=TOL_MM,
                                   fit_angle=TOL_DEG) == {"FINISHED"}
    rep = h.operators_module().LAST_FIT.items[0]
    assert rep.status == "refined" and rep.fit_met, rep
    after = world(ob, DENSE)
    assert np.linalg.norm(after[:, :3, 3] - before[:, :3, 3], axis=1).max() <= (
        TOL_MM * 1e-3 + 2e-5)
    rel = np.einsum("nji,njk->nik", before[:, :3, :3], after[:, :3, :3])
    angle = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    assert angle.max() <= TOL_DEG + 1e-3
    fit = bpy.data.actions[ob.animation_data.action.name.removesuffix(".liesub")]
    frames = h.key_coords(h.action_fcurves(fit)[0])[:, 0]
    assert len(frames) == rep.fit_controls
    # how far the dense path turns between consecutive control frames
    idx = np.searchsorted(DENSE, frames)
    path = np.add.reduceat(np.concatenate((turns(before), [0.0])), idx[:-1])[:len(idx) - 1]
    if mode == "QUATERNION":
        assert path.max() < 180.0
    else:  # Euler keys keep a spin: fewer controls, each turning further
        assert path.max() > 180.0
