"""The sidebar panel, the viewport preview and the menu entries in a real Blender window.

Each Debian Blender binary (4.3, 5.2) runs with its normal UI on an Xvfb display (Mesa
llvmpipe, OpenGL 4.5).
A script in the window builds a keyed cube, opens the sidebar's Animation tab by clicking
it, switches the preview on and grabs the X screen with ``xwd`` before and after
(``screen.screenshot`` reads the front buffer, which is black under Xvfb). The test checks
the pictures: tripod colors appear where the keys' and the refined poses' axes project
to, and only once the preview is on.

The X server and ``xwd`` are installed into the chroot on first use.
``LIESUB_UI_SCREENSHOT=docs/ui.png`` keeps the picture after the preview (``{suite}`` and
``{version}`` in the path are replaced, e.g. ``ui-{version}.png``; without them the last
binary's picture is kept).
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from realblender import EXTENSION_MODULE, describe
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

#: Runs inside Blender's window (``--python``); argv after ``--``: output directory.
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
MODULE = "bl_ext.user_default.liesub"
report = {"errors": [], "panel_draws": 0, "clicks": 0}
bpy.context.preferences.view.show_splash = False
''' + WINDOW_HELPERS + r'''

def count_panel_draws():
    cls = bpy.types.VIEW3D_PT_liesub
    draw = cls.draw

    def counted(self, context):
        report["panel_draws"] += 1
        return draw(self, context)

    cls.draw = counted


def steps(s):
    win, area, region, ui = viewport()
    if s == 0:
        count_panel_draws()
        build_scene()
        top_view((3.0, 0.6, 0.75), 9.0)
        return 0.3
    wait = open_animation_tab(win, ui)
    if wait is not None:
        return wait
    if s == 1:
        # Park the pointer off the panels, wait for a redraw of the Animation tab.
        win.event_simulate(type="MOUSEMOVE", value="NOTHING", x=region.x + 20, y=region.y + 20)
        return 0.3
    if s == 2:
        report["category"] = ui.active_panel_category
        report["panel_draws_before_preview"] = report["panel_draws"]
        capture("before")
        with override():
            report["preview_op"] = sorted(bpy.ops.anim.liesub_preview())
        return 0.5
    if s == 3:
        preview = sys.modules[MODULE + ".blender.ui.preview"]
        settings = sys.modules[MODULE + ".blender.ui.preferences"].settings(bpy.context)
        batch = preview._state["batch"]
        report["drawn"] = batch is not None
        report["segments"] = len(preview._state["geometry"][0]) // 2
        report["shader"] = None if batch is None else batch[0]
        size = settings.preview_size
        report["preview_size"] = size
        refine = sys.modules[MODULE + ".blender.refine.plan"]
        (item,) = preview.compute(bpy.context, refine.Options.from_settings(settings))
        report["n_refined"] = len(item.refined)
        # The key tripods: the object's own world matrix at each key frame.
        keys = []
        ob = bpy.data.objects["Mover"]
        for frame, _loc, _rot in POSES:
            bpy.context.scene.frame_set(frame)
            keys.append(np.array(ob.matrix_world))
        bpy.context.scene.frame_set(1)
        report["key_probes"] = [project(p) for p in axis_probes(keys, 2.0 * size)]
        report["refined_probes"] = [project(p) for p in axis_probes(item.refined, size)]
        report["menus"] = {
            m: [f.__module__ + "." + f.__name__
                for f in getattr(getattr(bpy.types, m).draw, "_draw_funcs", [])]
            for m in ("GRAPH_MT_key", "DOPESHEET_MT_key", "VIEW3D_MT_object_animation")
        }
        # The panel grew by the preview's options: its Fit Dense Keys sub-panel slides down
        # over a few redraws; the picture waits for them.
        ui.tag_redraw()
        return 1.0
    if s == 4:
        save_png(capture("after"), "after")
        report["ok"] = True
''' + WINDOW_TAIL


@pytest.fixture(scope="session")
def gui_run(gui_ready, installed, blender, workdir):
    """One windowed Blender session: its process, its report and the two screen grabs."""
    out = workdir / "gui"
    proc, report = run_in_window(blender, out, "gui_shot.py", GUI_SCRIPT, json.dumps(POSES))
    before = np.load(out / "before.npy")
    after = np.load(out / "after.npy")
    keep = os.environ.get("LIESUB_UI_SCREENSHOT")
    if keep:
        import shutil

        shutil.copy2(out / "after.png", keep.format(suite=blender.suite, version=blender.version))
    return proc, report, before, after


def test_no_python_errors_in_the_window(gui_run):
    proc, report, _before, _after = gui_run
    for stream in (proc.stdout, proc.stderr):
        assert "Traceback" not in stream, describe(proc)
        assert "Error" not in stream, describe(proc)
    assert report["ok"]


def test_sidebar_animation_tab_draws_the_panel(gui_run):
    _proc, report, _before, _after = gui_run
    assert report["category"] == "Animation"
    assert report["panel_draws_before_preview"] > 0
    assert report["panel_draws"] > report["panel_draws_before_preview"]  # redrawn by the toggle


def test_menus_hold_the_refine_entry(gui_run):
    _proc, report, _before, _after = gui_run
    entry = EXTENSION_MODULE + ".blender.ui.panels.menu_func"
    for menu, funcs in report["menus"].items():
        assert entry in funcs, menu


def test_preview_is_drawn_with_the_polyline_shader(gui_run):
    _proc, report, _before, _after = gui_run
    assert report["preview_op"] == ["FINISHED"]
    assert report["drawn"]
    assert report["shader"] == "POLYLINE_SMOOTH_COLOR"
    # 5 keys, cubic B-spline, 3 rounds: 4 * 2**3 + 1 refined poses.
    n = 4 * 2**3 + 1
    assert report["n_refined"] == n
    assert report["segments"] == (n - 1) + 3 * n + 3 * len(POSES)


def test_screen_grab_is_not_blank(gui_run):
    _proc, _report, before, after = gui_run
    assert after.shape == (900, 1600, 3)
    assert after.std() > 10
    assert len(np.unique(after.reshape(-1, 3), axis=0)) > 100


def test_key_tripods_appear_at_the_keys(gui_run):
    _proc, report, before, after = gui_run
    # The first key sits inside the cube (depth test): the other four are in the open.
    probes = report["key_probes"][1:]
    hits_after = axis_hits(after, probes)
    hits_before = axis_hits(before, probes)
    assert hits_after.all(), hits_after
    assert not hits_before.any(), hits_before


def test_refined_tripods_appear_along_the_refined_path(gui_run):
    _proc, report, before, after = gui_run
    probes = report["refined_probes"]
    hits_after = axis_hits(after, probes).any(axis=1)
    hits_before = axis_hits(before, probes).any(axis=1)
    # Poses overlapping the cube or a key tripod may be hidden: most must show.
    assert hits_after.mean() > 0.8, hits_after
    assert hits_before.mean() < 0.2, hits_before
