"""Fit Control Poses in a real Blender window, undone with Ctrl+Z and redone.

Debian's Blender runs with its normal UI on an Xvfb display (as ``test_controls_ui.py``).
A script in the window keys a thrown die on every frame, pushes an undo step, then, each
step from a timer so that Blender's event loop runs in between:

1. runs **Fit Control Poses** as a user does: F3 menu search, the entry's name, Enter (an
   operator run from the UI pushes its own undo step);
2. undoes it with ``ed.undo`` (Ctrl+Z): the die plays its dense keys again, and the fit
   action and the generated action are gone;
3. redoes it with ``ed.redo`` (Ctrl+Shift+Z): the fit is back.

The test checks the action the die plays, its keys and the actions in the file after each
step; the dense keys must come back bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest
from realblender import describe
from window import WINDOW_HELPERS, WINDOW_TAIL, run_in_window

pytestmark = pytest.mark.real_blender

#: Dense frames of the die (one key per frame).
FRAMES = 48

GUI_SCRIPT = r'''
import json
import os
import subprocess
import sys
import traceback

import bpy
import numpy as np

OUT = sys.argv[sys.argv.index("--") + 1]
FRAMES = int(sys.argv[sys.argv.index("--") + 2])
POSES = []
MODULE = "bl_ext.user_default.liesub"
report = {"errors": []}
bpy.context.preferences.view.show_splash = False
''' + WINDOW_HELPERS + r'''

def build_die():
    for ob in list(bpy.context.scene.objects):
        bpy.data.objects.remove(ob, do_unlink=True)
    bpy.ops.mesh.primitive_cube_add(size=0.3)
    ob = bpy.context.active_object
    ob.name = "Die"
    ob.rotation_mode = "QUATERNION"
    axis = np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])
    for f in range(1, FRAMES + 1):
        s = (f - 1) / 24.0
        ob.location = (2.0 * s, 0.5 * s, 3.0 * s - 0.5 * 9.81 * s * s + 1.0)
        half = 2.0 * s
        ob.rotation_quaternion = (np.cos(half), *(np.sin(half) * axis))
        ob.keyframe_insert("location", frame=f)
        ob.keyframe_insert("rotation_quaternion", frame=f)
    bpy.context.scene.frame_set(1)
    ob.select_set(True)
    bpy.context.view_layer.objects.active = ob


def state_of():
    ob = bpy.data.objects["Die"]
    fcs = sys.modules[MODULE + ".blender.compat"].item_fcurves(ob)
    keys = {}
    for fc in fcs:
        co = np.zeros(2 * len(fc.keyframe_points), np.float32)
        fc.keyframe_points.foreach_get("co", co)
        keys[f"{fc.data_path}[{fc.array_index}]"] = co.tolist()
    fit = [a for a in bpy.data.actions if a.name.endswith(".fit")]
    controls = None
    if fit:
        compat = sys.modules[MODULE + ".blender.compat"]
        slot = compat.assigned_slot(ob)
        fcs, _bag = compat.action_fcurves(fit[0], slot)
        controls = len(next(fc for fc in fcs if fc.data_path == "location").keyframe_points)
    return {"action": ob.animation_data.action.name,
            "actions": sorted(a.name for a in bpy.data.actions), "keys": keys,
            "controls": controls}


def steps(s):
    win, area, region, ui = viewport()
    x, y = region.x + region.width // 2, region.y + region.height // 2
    if s == 0:
        build_die()
        with override():
            bpy.ops.ed.undo_push(message="Keyed die")
        report["dense"] = state_of()
        return 0.3
    if s == 1:
        win.event_simulate(type="MOUSEMOVE", value="NOTHING", x=x, y=y)
        press(win, "F3", x, y)
        return 0.5
    if s == 2:
        type_text(win, "fit control poses (liesub", x, y)
        return 0.5
    if s == 3:
        press(win, "RET", x, y)
        return 1.0
    if s == 4:
        if sys.modules[MODULE + ".blender.ui.operators"].LAST_FIT is None:
            state["step"] -= 1      # the fit runs modally (a timer step per item): wait
            return 0.5
        report["fitted"] = state_of()
        with override():
            report["undo"] = sorted(bpy.ops.ed.undo())
        return 0.5
    if s == 5:
        report["undone"] = state_of()
        with override():
            report["redo"] = sorted(bpy.ops.ed.redo())
        return 0.5
    if s == 6:
        report["redone"] = state_of()
        report["ok"] = True
''' + WINDOW_TAIL


@pytest.fixture(scope="session")
def fit_run(gui_ready, installed, blender, workdir):
    proc, report = run_in_window(blender, workdir / "fit_gui", "fit_gui.py", GUI_SCRIPT,
                                 str(FRAMES))
    assert report.get("ok"), describe(proc)
    return proc, report


def test_the_fit_from_the_menu_search_plays_its_control_poses(fit_run):
    _proc, report = fit_run
    dense, fitted = report["dense"], report["fitted"]
    assert fitted["action"] == dense["action"] + ".fit.liesub"
    assert dense["action"] + ".fit" in fitted["actions"]
    assert len(dense["keys"]["location[0]"]) == 2 * FRAMES  # (frame, value) per key
    assert dense["controls"] is None
    assert 2 <= fitted["controls"] < FRAMES // 4  # a few control keys for the dense ones


def test_undo_of_a_fit_brings_the_dense_keys_back(fit_run):
    _proc, report = fit_run
    dense, undone = report["dense"], report["undone"]
    assert report["undo"] == ["FINISHED"]
    assert undone["action"] == dense["action"]
    assert undone["actions"] == dense["actions"]
    assert undone["keys"].keys() == dense["keys"].keys()
    for name, values in dense["keys"].items():
        np.testing.assert_array_equal(undone["keys"][name], values, err_msg=name)


def test_redo_of_a_fit_plays_the_fit_again(fit_run):
    _proc, report = fit_run
    assert report["redo"] == ["FINISHED"]
    redone, fitted = report["redone"], report["fitted"]
    assert redone["action"] == fitted["action"]
    assert redone["actions"] == fitted["actions"]
    for name, values in fitted["keys"].items():
        np.testing.assert_array_equal(redone["keys"][name], values, err_msg=name)
