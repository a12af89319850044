"""What the windowed real-Blender tests share: the X tools in the chroot, the helpers their
scripts run inside Blender's window, and the pixel checks of their screen grabs.

Each test writes its own script: its header (imports, arguments, ``report``), then
:data:`WINDOW_HELPERS`, its own steps (a function ``steps(s)``), then :data:`WINDOW_TAIL`,
which runs them on a timer.
"""

from __future__ import annotations

import json

import numpy as np
from realblender import EXTENSION_MODULE, SUITES, describe

GUI_PACKAGES = "xvfb xauth x11-apps libgl1-mesa-dri libglx-mesa0"

#: Functions for a script inside Blender's window: ``capture`` (the X screen through xwd),
#: ``save_png``, ``viewport``, ``build_scene`` (the cube "Mover" keyed at ``POSES``),
#: ``project`` (world points to window pixels), ``axis_probes``, ``finish`` (the report
#: written, Blender quit), ``override`` (a context of the viewport), ``top_view``, ``press`` and
#: ``type_text`` (simulated keys), ``click_tab_strip`` and ``open_animation_tab`` (towards
#: the sidebar's Animation tab). They use the script's ``OUT``, ``POSES``, ``report``, ``np``
#: and the timer's ``state``.
WINDOW_HELPERS = r'''
def capture(name):
    """The X screen (xwd) as an (h, w, 3) uint8 array saved as .npy, top row first."""
    raw = subprocess.run(["xwd", "-root", "-silent", "-display", os.environ["DISPLAY"]],
                         check=True, capture_output=True).stdout
    hdr = np.frombuffer(raw[:100], ">u4").astype(np.int64)
    header_size, width, height, byte_order = hdr[0], hdr[4], hdr[5], hdr[7]
    bpp, bpl, ncolors = hdr[11], hdr[12], hdr[19]
    assert bpp == 32, f"xwd: {bpp} bits per pixel"
    start = header_size + 12 * ncolors
    px = np.frombuffer(raw[start:start + bpl * height], "<u4" if byte_order == 0 else ">u4")
    px = px.reshape(height, bpl // 4)[:, :width]
    rgb = []
    for mask in hdr[14:17]:
        shift = (int(mask) & -int(mask)).bit_length() - 1
        rgb.append(((px & int(mask)) >> shift).astype(np.uint8))
    img = np.dstack(rgb)
    np.save(os.path.join(OUT, name + ".npy"), img)
    return img


def save_png(img, name):
    h, w = img.shape[:2]
    rgba = np.ones((h, w, 4), np.float32)
    rgba[..., :3] = img[::-1] / 255.0
    image = bpy.data.images.new(name, w, h)
    image.pixels.foreach_set(rgba.ravel())
    image.filepath_raw = os.path.join(OUT, name + ".png")
    image.file_format = "PNG"
    image.save()
    bpy.data.images.remove(image)


def viewport():
    win = bpy.context.window_manager.windows[0]
    area = next(a for a in win.screen.areas if a.type == "VIEW_3D")
    regions = {r.type: r for r in area.regions}
    return win, area, regions["WINDOW"], regions["UI"]


def build_scene():
    for ob in list(bpy.context.scene.objects):
        bpy.data.objects.remove(ob, do_unlink=True)
    bpy.ops.mesh.primitive_cube_add(size=0.5)
    ob = bpy.context.active_object
    ob.name = "Mover"
    for frame, loc, rot in POSES:
        ob.location = loc
        ob.rotation_euler = rot
        ob.keyframe_insert("location", frame=frame)
        ob.keyframe_insert("rotation_euler", frame=frame)
    bpy.context.scene.frame_set(1)
    ob.select_set(True)
    bpy.context.view_layer.objects.active = ob


def project(points):
    """Window pixel coordinates (x right, y down from the top) of world points."""
    from bpy_extras.view3d_utils import location_3d_to_region_2d

    win, area, region, _ui = viewport()
    r3d = area.spaces.active.region_3d
    out = []
    for p in points:
        co = location_3d_to_region_2d(region, r3d, p)
        out.append(None if co is None else
                   [region.x + co.x, win.height - 1 - (region.y + co.y)])
    return out


def finish():
    """Write ``report`` to ``OUT/report.json`` and quit Blender."""
    with open(os.path.join(OUT, "report.json"), "w") as f:
        json.dump(report, f)
    bpy.ops.wm.quit_blender()


def override():
    """A context override of the window's 3D viewport (its main region)."""
    win, area, region, _ui = viewport()
    return bpy.context.temp_override(window=win, area=area, region=region)


def top_view(location, distance):
    """The viewport seen from the top, centred on ``location`` at ``distance``, with its
    sidebar open."""
    _win, area, _region, _ui = viewport()
    area.spaces.active.show_region_ui = True
    with override():
        bpy.ops.view3d.view_axis(type="TOP")
    r3d = area.spaces.active.region_3d
    r3d.view_location = location
    r3d.view_distance = distance


def press(win, kind, x, y):
    """Press and release ``kind`` (an event type) with the pointer at ``x, y``."""
    win.event_simulate(type=kind, value="PRESS", x=x, y=y)
    win.event_simulate(type=kind, value="RELEASE", x=x, y=y)


def type_text(win, text, x, y):
    """Type ``text`` (lower-case letters, spaces and '(') as key events."""
    for ch in text:
        kind = "SPACE" if ch == " " else {"(": "NINE"}.get(ch, ch.upper())
        win.event_simulate(type=kind, value="PRESS", unicode=ch, x=x, y=y, shift=ch == "(")
        win.event_simulate(type=kind, value="RELEASE", x=x, y=y)


def click_tab_strip(win, ui):
    """Click the next tab down the sidebar's tab strip (``Region.active_panel_category`` is
    read-only), counted in ``report["clicks"]``; raises after 60 clicks."""
    if report["clicks"] >= 60:
        raise RuntimeError(f"no Animation tab (at {ui.active_panel_category})")
    scale = bpy.context.preferences.system.ui_scale
    x = ui.x + ui.width - round(12 * scale)
    y = ui.y + ui.height - round((10 + 12 * report["clicks"]) * scale)
    report["clicks"] += 1
    win.event_simulate(type="MOUSEMOVE", value="NOTHING", x=x, y=y)
    press(win, "LEFTMOUSE", x, y)


def open_animation_tab(win, ui):
    """None once the sidebar shows the Animation tab; else the next tab is clicked, the
    script goes back to step 1 and the delay before it is returned."""
    if ui.active_panel_category == "Animation":
        return None
    click_tab_strip(win, ui)
    state["step"] = 1  # (state: the timer's, defined by WINDOW_TAIL)
    return 0.1


def axis_probes(matrices, length):
    """World points at 60% along each tripod axis (x, y, z) of (n, 4, 4) matrices."""
    m = np.asarray(matrices, dtype=np.float64)
    axes = m[:, :3, :3] / np.linalg.norm(m[:, :3, :3], axis=1, keepdims=True)
    return m[:, None, :3, 3] + 0.6 * length * np.swapaxes(axes, 1, 2)
'''

#: The end of a script: the timer that runs the script's ``steps(s)`` for s = 0, 1, ...
#: (each returns the seconds until the next, or None when done, and may set
#: ``state["step"]`` to go back; an exception is reported; either way the report is
#: written and Blender quits), and a watchdog that reports a stuck step and quits.
WINDOW_TAIL = r'''
state = {"step": 0}


def step():
    try:
        s = state["step"]
        state["step"] += 1
        wait = steps(s)
        if wait is not None:
            return wait
    except Exception:
        report["errors"].append(traceback.format_exc())
        print(report["errors"][-1], file=sys.stderr)
    finish()
    return None


def watchdog():
    report["errors"].append(f"stuck at step {state['step']}")
    finish()


bpy.app.timers.register(step, first_interval=1.0)
bpy.app.timers.register(watchdog, first_interval=300.0)
'''


def run_in_window(blender, out, name: str, script: str, *args):
    """Run ``script`` (saved as ``out/name``) in a windowed Blender on an Xvfb display, with
    the extension enabled and ``out`` and ``args`` after ``--``; returns (process, report)
    once it exited cleanly and its ``report.json`` lists no errors."""
    out.mkdir()
    (out / name).write_text(script)
    # TMPDIR: xvfb-run's auth file and Blender's quit.blend stay in the test's directory.
    env = {"BLENDER_USER_RESOURCES": str(blender.user_resources), "TMPDIR": str(out)}
    # Each suite looks for a free display from its own number on (the suites' tests may run
    # at once, and the chroots share the host's /tmp, where the displays' lock files are).
    first = 99 + 100 * list(SUITES).index(blender.suite)
    proc = blender.tool(
        "run", "xvfb-run", "-a", "-n", str(first), "-s", "-screen 0 1600x900x24",
        "blender", "--factory-startup", "--enable-event-simulate",
        "--addons", EXTENSION_MODULE, "--python", str(out / name),
        "--", str(out), *args, env=env, cwd=out,
    )
    assert proc.returncode == 0, describe(proc)
    report_path = out / "report.json"
    assert report_path.is_file(), describe(proc)
    report = json.loads(report_path.read_text())
    assert not report["errors"], "\n".join(report["errors"]) + describe(proc)
    return proc, report


def is_axis_color(pixels: np.ndarray, axis: int) -> np.ndarray:
    """Pixels (..., 3) whose dominant channel is the axis's (x red, y green, z blue)."""
    p = pixels.astype(np.int32)
    others = [c for c in range(3) if c != axis]
    return (p[..., axis] > 120) & np.all(p[..., axis, None] > p[..., others] + 50, axis=-1)


def axis_hits(image: np.ndarray, probes, axes=(0, 1)) -> np.ndarray:
    """For each tripod, whether a pixel of each axis's color lies within 2 px of its probe."""
    h, w = image.shape[:2]
    hits = np.zeros((len(probes), len(axes)), bool)
    for i, tripod in enumerate(probes):
        for j, axis in enumerate(axes):
            co = tripod[axis]
            if co is None:
                continue
            x, y = round(co[0]), round(co[1])
            if not (2 <= x < w - 2 and 2 <= y < h - 2):
                continue
            patch = image[y - 2:y + 3, x - 2:x + 3]
            hits[i, j] = is_axis_color(patch, axis).any()
    return hits
