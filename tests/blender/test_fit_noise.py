"""Captured and simulated input to the fit: the noise of a capture (Above the Noise) and
bodies that Blender's rigid-body simulation moves.

The noisy dense keys are a known smooth motion plus seeded white noise, keyed on every
frame; what plays is read back from Blender (``matrix_world``) and compared with the motion
under the noise, and the report's noise with the noise that was added.
"""

from __future__ import annotations

import math
import sys

import bpy
import helpers as h
import numpy as np
import pytest
import schema_check
from mathutils import Matrix
from test_fitting import TOL_DEG, TOL_MM, batch_fit, errors, world

from liesub_addon import api
from liesub_addon.core import refine_keys
from liesub_addon.core.groups import SE3
from liesub_addon.core.noise import chi3_quantile

pytestmark = pytest.mark.bpy

FRAMES = np.arange(1, 241, dtype=np.float64)
NOISE_MM, NOISE_DEG = 0.5, 0.15


@pytest.fixture
def scene():
    return h.reset_scene()


def smooth(frames):
    """The motion under the noise: poses (n, 4, 4) along a loop, turning about z."""
    u = (frames - frames[0]) / (frames[-1] - frames[0])
    P = np.tile(np.eye(4), (len(u), 1, 1))
    P[:, :3, 3] = np.stack([2 * np.sin(2 * np.pi * u), np.cos(2 * np.pi * u), 0.3 * u], axis=1)
    for k, a in enumerate(2.0 * u):
        P[k, :3, :3] = np.array(Matrix.Rotation(a, 3, "Z") @ Matrix.Rotation(0.3 * u[k], 3, "X"))
    return P


def tracked(name="Tracked", seed=5, mm=NOISE_MM, deg=NOISE_DEG, mode="QUATERNION"):
    """An empty keyed on every frame with the smooth motion plus white noise (``mm`` per
    axis, ``deg`` per axis of rotation)."""
    rng = np.random.default_rng(seed)
    ob = h.new_object(name, mode)
    P = smooth(FRAMES)
    loc = P[:, :3, 3] + rng.normal(0.0, mm * 1e-3, (len(P), 3))
    rots, prev = [], None
    for R, e in zip(P[:, :3, :3], rng.normal(0.0, np.radians(deg), (len(P), 3)), strict=True):
        a = float(np.linalg.norm(e))
        turn = Matrix.Rotation(a, 3, e / a) if a > 0 else Matrix.Identity(3)
        prev = h.rotation_value(Matrix(R.tolist()) @ turn, mode, prev)
        rots.append(prev)
    h.insert_keys(ob, list(FRAMES), location=loc, rotation=rots)
    return ob, P


def noise_lines(report):
    return [m for m in report.items[0].notes + report.items[0].warnings if "noise" in m]


# ----------------------------------------------------------------------------- capture
def test_a_noisy_capture_is_fitted_above_its_noise(scene):
    ob, under = tracked()
    report = api.fit([ob])
    rep = report.items[0]
    assert report.ok and rep.status == "refined" and rep.fit_met
    # the noise measured is the noise added, within the 30 % claimed of one seed (the
    # core's tests hold the mean over many seeds to a few per cent)
    assert rep.fit_noise_distance == pytest.approx(NOISE_MM, rel=0.3)
    assert rep.fit_noise_angle == pytest.approx(NOISE_DEG, rel=0.3)
    # the tolerance counts from it: about four standard deviations over 240 frames
    assert 1.0 + 3 * NOISE_MM < rep.fit_tolerance_distance < 1.0 + 5 * NOISE_MM
    assert 0.5 + 3 * NOISE_DEG < rep.fit_tolerance_angle < 0.5 + 5 * NOISE_DEG
    # the note and the message give the tolerance asked for and the one used
    used = (f"{rep.fit_tolerance_distance:.3g} mm and {rep.fit_tolerance_angle:.3g} degrees")
    (note,) = noise_lines(report)
    assert note in rep.notes and note.startswith("Tracked: ")
    assert note.endswith(f"the tolerance counts from it: raised from the 1 mm and 0.5 degrees "
                         f"asked to {used}")
    assert (f"(tolerance raised from the 1 mm and 0.5 degrees asked to {used}, above its "
            "noise)") in report.message
    # a few control poses, whose motion plays within the tolerance used of every dense key
    # and near the motion under the noise
    assert rep.fit_controls < 30
    played = world(ob, FRAMES)
    dist, ang = errors(played, under)
    assert dist * 1e3 < rep.fit_tolerance_distance and ang < rep.fit_tolerance_angle
    # the panel's status box says the tolerance was counted from the noise
    h.select_objects([ob])
    labels = [e[1] for e in h.draw_panels().log if e[0] == "label"]
    assert any(t.startswith("Noise counted: within ") for t in labels), labels


def test_below_the_noise_the_fit_follows_it_and_warns(scene):
    ob, _ = tracked()
    above = api.fit([ob]).items[0]
    api.control_step("restore", [ob])
    report = api.fit([ob], fit_above_noise=False)
    rep = report.items[0]
    assert (rep.fit_tolerance_distance, rep.fit_tolerance_angle) == (1.0, 0.5)
    assert "above its noise" not in report.message
    assert rep.fit_noise_distance == pytest.approx(above.fit_noise_distance)
    (warning,) = noise_lines(report)
    assert warning in rep.warnings and "turn on Above the Noise" in warning
    assert rep.fit_controls > 2 * above.fit_controls
    h.select_objects([ob])
    labels = [e[1] for e in h.draw_panels().log if e[0] == "label"]
    assert not any(t.startswith("Noise counted") for t in labels)


def test_clean_dense_keys_say_nothing_of_noise(scene):
    ob, _ = tracked("Clean", mm=0.0, deg=0.0)
    report = api.fit([ob])
    rep = report.items[0]
    assert report.ok and not noise_lines(report)
    assert rep.fit_noise_distance < 0.01 and rep.fit_noise_angle < 0.01
    assert rep.fit_tolerance_distance < 1.1 and rep.fit_tolerance_angle < 0.55
    ui = sys.modules["liesub_addon.blender.ui.panels"]
    assert ui.noise_raised(ui.control_status(ob)["fit"]) is None
    # a fit record saved before the noise was measured has no noise to show
    assert ui.noise_raised({"fit_distance": 1.0, "fit_angle": 0.5}) is None


def test_the_report_has_the_noise_fields_and_its_schema(scene):
    ob, _ = tracked(seed=6)
    data = api.fit([ob]).to_dict()
    schema_check.assert_valid(data, api.REPORT_SCHEMA)
    item = data["items"][0]
    assert {"fit_noise_distance", "fit_noise_angle", "fit_tolerance_distance",
            "fit_tolerance_angle"} <= set(api.FIT_FIELDS) <= set(item)
    assert data["options"]["fit_above_noise"] is True
    refined = api.refine([h.new_object("Other")]).to_dict()
    assert refined["items"][0]["fit_noise_distance"] is None


@pytest.mark.bpy_module
def test_batch_no_fit_above_noise(scene, tmp_path):
    tracked("Shot", seed=7, mm=0.3, deg=0.1)
    src, dst = tmp_path / "in.blend", tmp_path / "out.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(src))
    data = batch_fit(src, dst, "--no-fit-above-noise", "--fit-distance", "2")
    item = data["files"][0]["report"]["items"][0]
    assert data["options"]["fit_above_noise"] is False
    assert item["fit_tolerance_distance"] == 2.0 and item["fit_tolerance_angle"] == 0.5
    assert item["fit_noise_distance"] == pytest.approx(0.3, rel=0.3)
    schema_check.assert_valid(data["files"][0]["report"], api.REPORT_SCHEMA)


# ----------------------------------------------------------------------------- rigid bodies
def rigid_body(name, body_type="ACTIVE"):
    """A mesh cube in the scene's rigid-body world."""
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([(x, y, z) for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], [], [])
    ob = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(ob)
    h.select_objects([ob])
    with bpy.context.temp_override(object=ob, active_object=ob, selected_objects=[ob]):
        bpy.ops.rigidbody.object_add(type=body_type)
    assert ob.rigid_body is not None
    return ob


@pytest.mark.parametrize("run", [api.fit, api.refine])
def test_an_unbaked_simulated_body_is_skipped_with_how_to_bake_it(scene, run):
    ob = rigid_body("Falling")
    report = run([ob])
    rep = report.items[0]
    assert rep.status == "skipped" and report.status == "nothing"
    (warning,) = rep.warnings
    assert warning.startswith("Falling: has no keys: Blender's rigid-body simulation moves it")
    assert "Bake To Keyframes" in warning
    assert ob.animation_data is None                       # nothing written


def test_keys_that_the_simulation_overrides_are_warned_of(scene):
    ob = rigid_body("Keyed")
    h.insert_keys(ob, [1, 10, 20], location=[(0, 0, 0), (1, 0, 1), (2, 0, 0)])
    rep = api.refine([ob]).items[0]
    assert rep.status == "refined"
    assert any("rigid-body simulation moves Keyed" in w for w in rep.warnings), rep.warnings
    api.control_step("restore", [ob])
    ob.rigid_body.kinematic = True                         # Animated: its keys play
    assert not [w for w in api.refine([ob]).items[0].warnings if "rigid-body" in w]
    passive = rigid_body("Floor", "PASSIVE")
    h.insert_keys(passive, [1, 10, 20], location=[(0, 0, 0), (1, 0, 0), (2, 0, 0)])
    assert not [w for w in api.refine([passive]).items[0].warnings if "rigid-body" in w]


def baked_die(step):
    """A die thrown onto a floor by Blender's rigid-body world and baked by its own Bake To
    Keyframes (``step``: a key every so many frames), which keys the frames, removes the
    keys of the rests from each F-curve and makes every key LINEAR."""
    scene = bpy.context.scene
    floor = rigid_body("Floor", "PASSIVE")
    floor.scale = (10.0, 10.0, 0.1)
    die = rigid_body("Die")
    die.scale = (0.25,) * 3
    # thrown: keyed (Animated) for two frames, then dynamic
    die.rigid_body.kinematic = True
    for f, loc, rot in ((1, (-3.0, 0.0, 4.0), (0.4, 0.7, 0.1)),
                        (3, (-2.7, 0.1, 4.1), (0.6, 0.8, 0.3))):
        die.location, die.rotation_euler = loc, rot
        die.keyframe_insert("location", frame=f)
        die.keyframe_insert("rotation_euler", frame=f)
    die.rigid_body.keyframe_insert("kinematic", frame=3)
    die.rigid_body.kinematic = False
    die.rigid_body.keyframe_insert("kinematic", frame=4)
    scene.frame_start, scene.frame_end = 1, 150
    scene.rigidbody_world.point_cache.frame_end = 150
    for f in range(1, 151):
        scene.frame_set(f)
    scene.frame_set(1)
    window = bpy.context.window_manager.windows[0]
    area = max(window.screen.areas, key=lambda a: a.width * a.height)
    area.type = "VIEW_3D"
    region = next(r for r in area.regions if r.type == "WINDOW")
    h.select_objects([die])
    with bpy.context.temp_override(window=window, area=area, region=region, object=die,
                                   active_object=die, selected_objects=[die]):
        assert bpy.ops.rigidbody.bake_to_keyframes(frame_start=1, frame_end=150,
                                                   step=step) == {"FINISHED"}
    assert die.rigid_body is None
    return die


@pytest.mark.parametrize("step", [1, pytest.param(3, marks=pytest.mark.xfail(
    strict=True, reason="baked every third frame (24 keys), the die's rolling after its "
    "impact spans few keys and reads as 0.07 mm of noise"))])
def test_the_contacts_of_a_baked_simulation_are_no_noise(scene, step):
    """Bake To Keyframes leaves the die's flight and contacts (its rests' keys removed):
    few keys, many of them at contacts. Simulated keys have no noise: it reads at most
    0.05 mm and 0.01 degrees, so the tolerance stays the one asked for, short of the worst
    such a noise could reach, and the fitted motion plays within it of the keys."""
    die = baked_die(step)
    times = h.key_frames(die)
    assert len(times) < 150 // step               # the rests' keys are gone
    before = world(die, times)
    report = api.fit([die])
    rep = report.items[0]
    assert rep.status == "refined" and rep.fit_met and rep.fit_splits
    assert rep.fit_noise_distance <= 0.05 and rep.fit_noise_angle <= 0.01
    reach = chi3_quantile(1.0 / len(times))
    assert rep.fit_tolerance_distance <= TOL_MM + reach * 0.05
    assert rep.fit_tolerance_angle <= TOL_DEG + reach * 0.01
    dt, dr = errors(world(die, times), before)
    assert dt * 1e3 <= TOL_MM + reach * 0.05 + 0.02 and dr <= TOL_DEG + reach * 0.01 + 2e-3


def test_a_tolerance_raised_on_a_sparse_bake_says_both_values(scene):
    """Baked every third frame the die reads some noise (see above): where the tolerance
    is raised the note says the one asked for and the one used, and the fitted motion plays
    within the one used of the keys."""
    die = baked_die(3)
    times = h.key_frames(die)
    before = world(die, times)
    report = api.fit([die])
    rep = report.items[0]
    assert rep.status == "refined" and rep.fit_met
    dt, dr = errors(world(die, times), before)
    assert dt * 1e3 <= rep.fit_tolerance_distance + 0.02
    assert dr <= rep.fit_tolerance_angle + 2e-3
    raised = rep.fit_tolerance_distance > 1.1 * TOL_MM or rep.fit_tolerance_angle > 1.1 * TOL_DEG
    lines = noise_lines(report)
    assert bool(lines) == raised
    for line in lines:
        assert (f"raised from the 1 mm and 0.5 degrees asked to "
                f"{rep.fit_tolerance_distance:.3g} mm and {rep.fit_tolerance_angle:.3g} "
                "degrees") in line


def test_an_exact_refinement_of_random_poses_keeps_the_tolerance_asked(scene):
    """The four-point SE(3) refinement (3 rounds) of 8 random poses, keyed on every frame:
    sharp at each of the 8 poses, exact everywhere. Fitted at the defaults (Above the Noise
    on), no noise is read into it: the tolerance asked for holds where Blender plays it,
    measured against the keys."""
    rng = np.random.default_rng(11)
    C = [np.eye(4)]
    for v in rng.normal(size=(7, 6)) * [0.25, 0.25, 0.25, 1.0, 1.0, 1.0]:
        C.append(C[-1] @ SE3.exp(v))
    keys = refine_keys(8.0 * np.arange(8) + 1, np.array(C), np.ones((8, 3)), "four_point", 3,
                       "SE3", placement="frames")
    frames = keys.times
    assert len(frames) == 57 and np.allclose(np.diff(frames), 1.0)
    ob = h.new_object("Refined", "QUATERNION")
    rots, prev = [], None
    for R in keys.poses[:, :3, :3]:
        prev = h.rotation_value(Matrix(R.tolist()), "QUATERNION", prev)
        rots.append(prev)
    h.insert_keys(ob, list(frames), location=keys.poses[:, :3, 3], rotation=rots)
    before = world(ob, frames)
    report = api.fit([ob])
    rep = report.items[0]
    assert report.ok and rep.fit_met and not noise_lines(report)
    assert rep.fit_noise_distance <= 0.05 and rep.fit_noise_angle <= 0.01
    assert rep.fit_tolerance_distance == pytest.approx(TOL_MM, abs=1e-3)
    assert rep.fit_tolerance_angle == pytest.approx(TOL_DEG, abs=1e-3)
    assert "above its noise" not in report.message
    dt, dr = errors(world(ob, frames), before)
    assert dt * 1e3 <= TOL_MM + 0.02 and dr <= TOL_DEG + 2e-3


# ----------------------------------------------------------------------------- wraps
def wrapped(name="Mocap", n=200, rate=3.0, start=1.75):
    """An Euler XYZ item keyed on every frame whose Z angle (from ``start`` radians, 100
    degrees) passes 180 degrees, written within +-180 as exporters do (one 360 degree jump);
    its frames and Z angles."""
    ob = h.new_object(name, "XYZ")
    frames = np.arange(1, n + 1, dtype=np.float64)
    u = (frames - 1) / (n - 1)
    z = (start + rate * u + math.pi) % (2 * math.pi) - math.pi
    rot = np.stack([0.2 * np.sin(4 * u), 0.1 + 0 * u, z], axis=1)
    h.insert_keys(ob, list(frames), location=np.stack([2 * u, np.sin(3 * u), 0 * u], axis=1),
                  rotation=rot)
    return ob, frames, z


def z_values(ob, frames):
    fc = next(c for c in h.curves(ob) if c.data_path == "rotation_euler" and c.array_index == 2)
    return np.array([fc.evaluate(f) for f in frames])


def test_euler_wraps_of_a_capture_are_read_the_short_way(scene):
    ob, frames, z = wrapped()
    jump = int(np.flatnonzero(np.abs(np.diff(z)) > math.pi)[0])  # frames[jump] -> next
    before = world(ob, frames)
    report = api.fit([ob])
    rep = report.items[0]
    assert report.ok and rep.fit_met and rep.fit_splits == []
    (note,) = [m for m in rep.notes if "whole turn" in m]
    assert note.startswith("Mocap: 1 key ") and f"frame {frames[jump + 1]:g}:" in note
    dist, ang = errors(world(ob, frames), before)
    assert dist * 1e3 <= 1.0 + 2e-2 and ang <= 0.5 + 2e-3
    # the played Euler angle no longer turns the long way between the two keys
    between = np.linspace(frames[jump], frames[jump + 1], 9)
    assert np.ptp(z_values(ob, between)) < math.radians(5)
    api.control_step("restore", [ob])
    # followed as Blender plays the keys, the jump stays: the motion is split there
    rep = api.fit([ob], rotation_path="KEYED").items[0]
    assert not [m for m in rep.notes if "whole turn" in m] and rep.fit_splits


def test_a_fast_spin_is_no_wrap(scene):
    """A spin of 200 degrees a frame turns the long way at every key: it stays a spin."""
    ob = h.new_object("Rotor", "XYZ")
    frames = np.arange(1, 61, dtype=np.float64)
    spin = math.radians(200) * (frames - 1)
    h.insert_keys(ob, list(frames), location=np.stack([0.05 * frames, 0 * frames, 0 * frames],
                                                      axis=1),
                  rotation=np.stack([0 * frames, 0 * frames, spin], axis=1))
    rep = api.fit([ob]).items[0]
    assert rep.status == "refined" and not [m for m in rep.notes if "whole turn" in m]
    played = z_values(ob, frames)
    np.testing.assert_allclose(played, spin, atol=math.radians(0.5))


# ----------------------------------------------------------------------------- F-modifiers
def test_a_noise_modifier_on_dense_keys_stays_on_top_of_the_fit(scene):
    """A camera shake added as a Noise modifier over tracked keys: the fit fits the keys
    (not the shake, which would need a control every few frames), keeps the modifier on
    the fitted and the refined curves, and the shake plays over the fitted motion as it
    played over the keys; Restore gives the keys and the modifier back."""
    ob, _ = tracked("Shaky", mm=0.0, deg=0.0)
    keys_fc = next(fc for fc in h.id_fcurves(ob)
                   if fc.data_path == "location" and fc.array_index == 1)
    shake = keys_fc.modifiers.new("NOISE")
    shake.strength, shake.scale, shake.phase = 0.2, 3.0, 7.0
    before = world(ob, FRAMES)
    shake.mute = True
    keys_only = world(ob, FRAMES)
    shake.mute = False
    assert errors(before, keys_only)[0] > 0.05            # the shake moves it by cm
    dense_action = ob.animation_data.action
    report = api.fit([ob])
    rep = report.items[0]
    assert report.ok and rep.fit_met
    assert rep.fit_controls < 20                         # the keys' motion, not the shake
    assert rep.fit_noise_distance < 0.01                 # the shake is not read as noise
    for action in (ob.animation_data.action, ob.animation_data.action["liesub_source"]):
        (fc,) = [fc for fc in h.action_fcurves(action)
                 if fc.data_path == "location" and fc.array_index == 1]
        assert [(m.type, m.strength, m.scale, m.phase) for m in fc.modifiers] == [
            ("NOISE", pytest.approx(0.2), pytest.approx(3.0), pytest.approx(7.0))]
    dist, ang = errors(world(ob, FRAMES), before)         # the shake on the fitted motion
    assert dist * 1e3 <= 1.0 + 0.01 and ang <= 0.5 + 1e-3
    api.control_step("restore", [ob])
    assert ob.animation_data.action == dense_action
    assert errors(world(ob, FRAMES), before)[0] < 1e-9
