"""Fitted controls past the ends of the dense keys (``fit_overhang``, on by default).

A smooth motion keyed on every frame is fitted with free control poses before its first and
after its last dense key; the refinement plays over the dense keys' frames only. Every
expectation is checked against what Blender plays (``frame_set``, ``matrix_world``), its
F-curves and custom properties, or the dense keys recorded before the fit.
"""

from __future__ import annotations

import sys

import bpy
import helpers as h
import numpy as np
import pytest
from test_fitting import batch_fit, errors, reopened, transform_keys, world

from liesub_addon import api

pytestmark = pytest.mark.bpy

FRAMES = np.arange(1, 122, dtype=np.float64)       # one key per frame, 1..121
SLACK_T, SLACK_R = 2e-5, 2e-3                      # float32 keys and matrices


@pytest.fixture
def scene():
    return h.reset_scene()


def smooth_path(name, mode="XYZ"):
    """A camera-like path keyed on every frame: a curved flight that turns smoothly."""
    ob = h.new_object(name, mode)
    u = (FRAMES - 1.0) / (len(FRAMES) - 1.0)
    loc = np.stack([4.0 * np.sin(2.5 * u) + 0.3 * np.sin(9.0 * u), 3.0 * np.cos(2.0 * u),
                    1.5 + 0.4 * u * u], axis=1)
    rot = np.stack([0.3 * np.sin(3.0 * u), 0.2 * np.cos(4.0 * u), 2.0 * u], axis=1)
    if mode == "QUATERNION":
        rot = np.array([h.rotation_value(h.Euler(r).to_matrix(), mode) for r in rot])
    h.insert_keys(ob, list(FRAMES), location=loc, rotation=rot)
    return ob


def fit_action_of(ob):
    return ob.animation_data.action["liesub_source"]


def control_times(ob):
    times = {tuple(k[:, 0]) for k in transform_keys(fit_action_of(ob)).values()}
    assert len(times) == 1                          # every channel keyed at the controls
    return np.array(next(iter(times)))


@pytest.mark.parametrize("mode", ["XYZ", "QUATERNION"])
def test_controls_reach_past_the_ends_and_the_motion_plays_over_the_dense_frames(scene,
                                                                                 mode):
    ob = smooth_path("Cam", mode)
    before = world(ob, FRAMES)
    report = api.fit([ob], scheme="cubic_bspline")
    rep = report.items[0]
    assert report.ok and rep.fit_met
    t = control_times(ob)
    assert len(t) == rep.fit_controls
    assert t[0] < FRAMES[0] and t[-1] > FRAMES[-1]   # one control past each end
    assert np.all((t[1:-1] >= FRAMES[0]) & (t[1:-1] <= FRAMES[-1]))
    # the generated action keys the dense frames only, and plays within the tolerance
    assert np.array_equal(h.key_frames(ob), FRAMES)
    played = ob.animation_data.action
    assert {tuple(k[:, 0]) for k in transform_keys(played).values()} == {tuple(FRAMES)}
    dt, dr = errors(world(ob, FRAMES), before)
    assert dt <= 1e-3 + SLACK_T and dr <= 0.5 + SLACK_R
    # before the first and after the last frame the motion holds (as the dense keys did),
    # not moving on towards the controls out there
    np.testing.assert_allclose(world(ob, [-20, 140]), world(ob, FRAMES[[0, -1]]), atol=1e-6)
    record = fit_action_of(ob)["liesub_fits"]
    (entry,) = [record[k] for k in record.keys()]
    assert list(entry["crop"]) == [FRAMES[0], FRAMES[-1]] and entry["fit_overhang"] == 1


def test_the_status_box_says_where_the_motion_plays(scene):
    ui = sys.modules["liesub_addon.blender.ui.panels"]
    texts = {}
    for flag in (True, False):
        ob = smooth_path(f"Box{int(flag)}")
        assert api.fit([ob], scheme="cubic_bspline", fit_overhang=flag).ok
        h.select_objects([ob])
        layout = h.FakeLayout()
        ui.draw_status(layout, bpy.context)
        texts[flag] = [e[1] for e in layout.log if e[0] == "label"]
    assert "Controls past the ends, played from 1 to 121" in texts[True]
    assert not any("past the ends" in str(t) for t in texts[False])
    assert any(str(t).startswith("Fitted to 121 dense keys") for t in texts[False])


def test_without_overhang_the_controls_stay_within_the_frames_and_are_more(scene):
    counts = {}
    for flag in (True, False):
        ob = smooth_path(f"Cam{int(flag)}")
        before = world(ob, FRAMES)
        rep = api.fit([ob], scheme="cubic_bspline", fit_overhang=flag).items[0]
        assert rep.fit_met
        t = control_times(ob)
        counts[flag] = len(t)
        inside = t[0] >= FRAMES[0] and t[-1] <= FRAMES[-1]
        assert inside != flag
        dt, dr = errors(world(ob, FRAMES), before)
        assert dt <= 1e-3 + SLACK_T and dr <= 0.5 + SLACK_R
        if not flag:
            record = fit_action_of(ob)["liesub_fits"]
            assert all(list(record[k]["crop"]) == [] for k in record.keys())
    # the reflected end rule bends a B-spline's ends: it needs many more controls there
    assert counts[True] < 0.75 * counts[False]


def test_editing_a_control_past_the_end_moves_the_start_only(scene):
    ob = smooth_path("Edit")
    assert api.fit([ob], scheme="cubic_bspline").ok
    fit_action = fit_action_of(ob)
    before = world(ob, FRAMES)
    h.select_objects([ob])
    assert bpy.ops.anim.liesub_edit_controls() == {"FINISHED"}
    fc = next(fc for fc in h.action_fcurves(fit_action)
              if fc.data_path == "location" and fc.array_index == 2)
    first = fc.keyframe_points[0]
    assert first.co.x < FRAMES[0]
    first.co.y += 0.5
    fc.update()
    assert bpy.ops.anim.liesub_apply() == {"FINISHED"}
    assert ob.animation_data.action["liesub_source"] == fit_action
    after = world(ob, FRAMES)
    change = np.abs(after[:, 2, 3] - before[:, 2, 3])
    assert change[0] > 0.01                          # the start follows the edited control
    spacing = float(np.diff(control_times(ob))[0])
    far = FRAMES > FRAMES[0] + 3 * spacing           # beyond that control's reach
    assert far.any() and change[far].max() < 1e-5
    assert np.array_equal(h.key_frames(ob), FRAMES)  # still played over the dense frames


def test_restore_and_save_reopen_with_controls_past_the_ends(scene, tmp_path):
    ob = smooth_path("Saved")
    dense_name = ob.animation_data.action.name
    snap = h.snapshot(ob)
    assert api.fit([ob], scheme="cubic_bspline").ok
    played = world(ob, FRAMES)
    ob = reopened(tmp_path, "Saved")
    np.testing.assert_allclose(world(ob, FRAMES), played, atol=1e-6)
    # refreshed from its controls after reopening: still cropped to the dense frames
    h.select_objects([ob])
    assert bpy.ops.anim.liesub_edit_controls() == {"FINISHED"}
    assert bpy.ops.anim.liesub_apply() == {"FINISHED"}
    assert np.array_equal(h.key_frames(ob), FRAMES)
    np.testing.assert_allclose(world(ob, FRAMES), played, atol=1e-6)
    assert api.control_step("restore", [ob]).changed == ["Saved"]
    assert h.snapshot(ob) == snap and ob.animation_data.action.name == dense_name


@pytest.mark.bpy_module
def test_batch_no_fit_overhang(scene, tmp_path):
    smooth_path("Shot")
    src = tmp_path / "in.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(src))
    found = {}
    for name, flags in (("on", []), ("off", ["--no-fit-overhang"])):
        dst = tmp_path / f"{name}.blend"
        data = batch_fit(src, dst, "--scheme", "cubic_bspline", *flags)
        item = data["files"][0]["report"]["items"][0]
        assert item["fit_met"]
        found[name] = (data["options"]["fit_overhang"], item["fit_controls"])
        dump = h.dump_keys(dst)
        assert len(dump["Shot"]["location[0]"]) == len(FRAMES)
    assert found["on"][0] is True and found["off"][0] is False
    assert found["on"][1] < found["off"][1]
