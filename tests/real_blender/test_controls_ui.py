"""Control poses in a real Blender window: Edit Controls, the live preview, Ctrl+Z.

Debian's Blender runs with its normal UI on an Xvfb display (the set-up of
``test_ui_screenshot.py``). A script in the window builds a keyed cube, opens the
sidebar's Animation tab, and then, each step from a timer so that Blender's event loop
(depsgraph handlers, timers, redraws) runs in between:

1. refines the cube (``anim.liesub_subdivide``) and undoes it with ``ed.undo`` (Ctrl+Z);
2. refines it again and turns Edit Controls on (``anim.liesub_edit_controls``);
3. moves one control key with the UI's own operators (frame change, ``transform.translate``
   in the viewport, ``anim.keyframe_insert_by_name``), then waits: the add-on's
   ``depsgraph_update_post`` handler and its debounced timer refresh the preview;
4. grabs the screen (``xwd``) before and after the edit, and turns Edit Controls off.

The test checks the keys after the undo, that the refresh ran on its own, and the
pictures: the refined path's tripods appear where the refined poses after the edit project
to, and were not there before. With ``LIESUB_CONTROLS_DOCS=DIR`` it copies the pictures of
the panel in its three states and of the live preview (the README's) to DIR.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from realblender import describe
from window import WINDOW_HELPERS, WINDOW_TAIL, axis_hits, run_in_window

pytestmark = pytest.mark.real_blender

#: Keyed poses of the test cube: (frame, location, XYZ Euler rotation).
POSES = (
    (1, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
    (11, (2.0, 1.0, 0.5), (0.3, 0.2, 1.0)),
    (21, (3.0, -1.0, 1.5), (0.8, -0.4, 2.0)),
    (31, (5.0, 0.5, 1.0), (1.2, 0.1, 3.0)),
    (41, (6.0, 2.5, 0.0), (1.5, 0.6, 4.2)),
)
#: The control key moved in the window: frame, and the move (world units, view plane).
EDIT_FRAME = 21
EDIT_MOVE = (0.0, -2.0, 0.0)

#: Runs inside Blender's window (``--python``); argv after ``--``: output directory, poses.
GUI_SCRIPT = r'''
import json
import os
import subprocess
import sys
import traceback

import bpy
import numpy as np

OUT = sys.argv[sys.argv.index("--") + 1]
POSES = json.loads(sys.argv[sys.argv.index("--") + 2])
EDIT_FRAME = int(sys.argv[sys.argv.index("--") + 3])
EDIT_MOVE = json.loads(sys.argv[sys.argv.index("--") + 4])
MODULE = "bl_ext.user_default.liesub"
report = {"errors": [], "clicks": 0}
bpy.context.preferences.view.show_splash = False
''' + WINDOW_HELPERS + r'''

def key_count():
    ob = bpy.data.objects["Mover"]
    ad = ob.animation_data
    fcs = sys.modules[MODULE + ".blender.compat"].item_fcurves(ob)
    fc = next(fc for fc in fcs if fc.data_path == "location" and fc.array_index == 0)
    return ad.action.name, len(fc.keyframe_points)


def regions_box(region):
    """(x0, y0, x1, y1) of a region in screen pixels, top row 0."""
    win = viewport()[0]
    return [region.x, win.height - region.y - region.height, region.x + region.width,
            win.height - region.y]


crops = {}


def panel_crop(img, name):
    """The sidebar's top part (the LieSub panel), kept for the README picture."""
    x0, y0, x1, y1 = regions_box(viewport()[3])
    crops[name] = img[y0:min(y1, y0 + 560), x0:x1]


def steps(s):
    win, area, region, ui = viewport()
    x, y = region.x + region.width // 2, region.y + region.height // 2
    if s == 0:
        build_scene()
        top_view((3.0, 0.0, 0.75), 11.0)
        with override():
            bpy.ops.ed.undo_push(message="Keyed cube")
        return 0.3
    wait = open_animation_tab(win, ui)
    if wait is not None:
        return wait
    if s == 1:
        # Refine as a user does: F3 menu search, type the entry's name, Enter (an
        # operator run from the UI pushes its undo step; one called from Python does
        # not).
        win.event_simulate(type="MOUSEMOVE", value="NOTHING", x=x, y=y)
        report["category"] = ui.active_panel_category
        report["before_refine"] = key_count()
        press(win, "F3", x, y)
        return 0.5
    if s == 2:
        type_text(win, "refine keys (liesub", x, y)
        return 0.5
    if s == 3:
        press(win, "RET", x, y)
        return 0.8
    if s == 4:
        report["after_refine"] = key_count()
        with override():
            report["undo"] = sorted(bpy.ops.ed.undo())
        return 0.3
    if s == 5:
        report["after_undo"] = key_count()
        report["actions_after_undo"] = sorted(a.name for a in bpy.data.actions)
        ob = bpy.data.objects["Mover"]
        ob.select_set(True)
        bpy.context.view_layer.objects.active = ob
        with override():
            report["refine_again"] = sorted(bpy.ops.anim.liesub_subdivide("EXEC_DEFAULT"))
            report["edit_on"] = sorted(bpy.ops.anim.liesub_edit_controls())
        report["editing"] = key_count()
        return 0.8
    if s == 6:
        live = sys.modules[MODULE + ".blender.ui.live"]
        preview = sys.modules[MODULE + ".blender.ui.preview"]
        report["refreshes_before_edit"] = live.refreshes()
        report["drawn"] = preview._state["batch"] is not None
        panel_crop(capture("before"), "editing")
        # Move the control key at EDIT_FRAME with the UI's operators.
        bpy.context.scene.frame_set(EDIT_FRAME)
        with override():
            report["translate"] = sorted(bpy.ops.transform.translate(value=EDIT_MOVE))
            report["insert"] = sorted(bpy.ops.anim.keyframe_insert_by_name(
                type="Location"))
        bpy.context.scene.frame_set(1)
        return 1.0
    if s == 7:
        live = sys.modules[MODULE + ".blender.ui.live"]
        preview = sys.modules[MODULE + ".blender.ui.preview"]
        report["refreshes_after_edit"] = live.refreshes()
        derive = sys.modules[MODULE + ".blender.controls.derive"]
        (item, link) = live.edited_items()[0]
        options = derive.record_options(link.record)
        (shown,) = preview.compute(bpy.context, options)
        settings = sys.modules[MODULE + ".blender.ui.preferences"].settings(bpy.context)
        report["refined_probes"] = [project(p) for p in
                                    axis_probes(shown.refined, settings.preview_size)]
        report["refined_origins"] = [list(m[:3, 3]) for m in shown.refined]
        report["ui_box"] = regions_box(ui)
        report["view_box"] = regions_box(region)
        after = capture("after")
        save_png(after, "after")
        panel_crop(after, "changed")
        keys = [project(p) for p in axis_probes(shown.keys, 2 * settings.preview_size)]
        pts = np.array([p for t in report["refined_probes"] + keys for p in t
                        if p is not None])
        vx0, vy0, vx1, vy1 = report["view_box"]
        lo = np.maximum(pts.min(axis=0) - 40, [vx0, vy0]).astype(int)
        hi = np.minimum(pts.max(axis=0) + 40, [vx1, vy1]).astype(int)
        save_png(after[lo[1]:hi[1], lo[0]:hi[0]], "controls_live")
        return 0.1
    if s == 8:
        with override():
            report["edit_off"] = sorted(bpy.ops.anim.liesub_edit_controls())
        return 0.5
    if s == 9:
        report["applied"] = key_count()
        panel_crop(capture("applied"), "refined")
        parts = [crops[k] for k in ("refined", "editing", "changed")]
        height = min(p.shape[0] for p in parts)
        gap = np.full((height, 8, 3), 255, np.uint8)
        save_png(np.hstack([parts[0][:height], gap, parts[1][:height], gap,
                            parts[2][:height]]), "controls_panel")
        report["ok"] = True
''' + WINDOW_TAIL


@pytest.fixture(scope="session")
def controls_run(gui_ready, installed, blender, workdir):
    out = workdir / "controls_gui"
    proc, report = run_in_window(blender, out, "controls_gui.py", GUI_SCRIPT, json.dumps(POSES),
                                 str(EDIT_FRAME), json.dumps(EDIT_MOVE))
    before = np.load(out / "before.npy")
    after = np.load(out / "after.npy")
    docs = os.environ.get("LIESUB_CONTROLS_DOCS")
    if docs and blender.suite == "trixie":     # the README's pictures: Blender 4.3
        for name in ("controls_panel", "controls_live"):
            shutil.copy2(out / f"{name}.png", Path(docs) / f"{name}.png")
    return proc, report, before, after


def test_no_python_errors_in_the_window(controls_run):
    proc, report, _before, _after = controls_run
    for stream in (proc.stdout, proc.stderr):
        assert "Traceback" not in stream, describe(proc)
    assert report["ok"]


def test_undo_after_a_refine_restores_the_keys(controls_run):
    _proc, report, _before, _after = controls_run
    assert report["undo"] == ["FINISHED"]
    assert report["before_refine"] == ["MoverAction", len(POSES)]
    assert report["after_refine"] == ["MoverAction.liesub", 4 * 2**3 + 1]
    assert report["after_undo"] == ["MoverAction", len(POSES)]
    assert report["actions_after_undo"] == ["MoverAction"]


def test_edit_controls_plays_the_control_keys_then_writes_the_refined_ones(controls_run):
    _proc, report, _before, _after = controls_run
    assert report["refine_again"] == ["FINISHED"] and report["edit_on"] == ["FINISHED"]
    assert report["editing"] == ["MoverAction", len(POSES)]
    assert report["translate"] == ["FINISHED"] and report["insert"] == ["FINISHED"]
    assert report["edit_off"] == ["FINISHED"]
    assert report["applied"] == ["MoverAction.liesub", 4 * 2**3 + 1]


def test_the_handler_refreshes_the_preview_by_itself(controls_run):
    _proc, report, _before, _after = controls_run
    assert report["drawn"]
    assert report["refreshes_after_edit"] > report["refreshes_before_edit"]


def test_screenshots_differ_where_the_path_moved(controls_run):
    _proc, report, before, after = controls_run
    x0, y0, x1, y1 = report["view_box"]
    changed = np.abs(after[y0:y1, x0:x1].astype(int) - before[y0:y1, x0:x1].astype(int))
    assert (changed.max(axis=2) > 40).sum() > 200
    # the refined poses near the moved key (the middle of the path) are drawn where they
    # project to after the edit, and were not there before it
    origins = np.array(report["refined_origins"])
    n = len(origins)
    middle = [i for i in range(n) if abs(i - n // 2) <= 3]
    probes = [report["refined_probes"][i] for i in middle]
    hits_after = axis_hits(after, probes).any(axis=1)
    hits_before = axis_hits(before, probes).any(axis=1)
    assert hits_after.mean() >= 0.7, hits_after
    assert hits_before.mean() <= 0.3, hits_before

