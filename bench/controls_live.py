"""Edit Controls: the cost of one live refresh of the preview after a control key edit.

Scene: one empty with 50 control keys (location, rotation_euler XYZ and scale, 9
F-curves, 4 frames apart, Blender's default Bezier keys), refined by the operator
(cubic_bspline, 3 rounds), then switched to Edit Controls (``anim.liesub_edit_controls``).
Timed, min of k interleaved repeats, after a control key was moved (untimed):

- ``handler``: what ``depsgraph_update_post`` does per update (the fingerprint of the
  edited item's control keys compared with the last one seen);
- ``refresh``: what the debounced timer runs (:func:`liesub_addon.blender.ui.live.refresh`):
  read the control keys, refine them with the recorded options, build the preview geometry
  (the parent samples are cached: no frame is evaluated);
- ``refine``: the read + refine part of it alone (``refine.plan_items``).

The target is at most 10 ms of computation for ``refresh`` (issue 10).

Run alone: ``.venv/bin/python bench/controls_live.py``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common import QUICK, Section, interleaved, load, sig, table  # noqa: E402

KEYS = 50
SPACING = 4
ROUNDS = 3
REPEATS = 5 if QUICK else 25
TARGET_MS = 10.0


def build():
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    if getattr(bpy.types, "ANIM_OT_liesub_subdivide", None) is None:
        import liesub_addon

        liesub_addon.register()
    rng = np.random.default_rng(5)
    ob = bpy.data.objects.new("Live", None)
    bpy.context.scene.collection.objects.link(ob)
    locs = np.cumsum(rng.uniform(-1.0, 1.0, (KEYS, 3)), axis=0)
    rots = np.cumsum(rng.uniform(-0.4, 0.4, (KEYS, 3)), axis=0)
    scales = np.exp(rng.uniform(-0.3, 0.3, (KEYS, 3)))
    for i in range(KEYS):
        f = 1 + SPACING * i
        ob.location, ob.rotation_euler, ob.scale = locs[i], rots[i], scales[i]
        for path in ("location", "rotation_euler", "scale"):
            ob.keyframe_insert(path, frame=f)
    ob.select_set(True)
    bpy.context.view_layer.objects.active = ob
    assert bpy.ops.anim.liesub_subdivide(rounds=ROUNDS) == {"FINISHED"}
    assert bpy.ops.anim.liesub_edit_controls() == {"FINISHED"}
    return ob


def run(results=None):
    import bpy

    from liesub_addon.blender import compat
    from liesub_addon.blender.controls import derive
    from liesub_addon.blender.refine import plan as refine
    from liesub_addon.blender.ui import live

    sec = Section("Edit Controls: one live refresh after a control key edit")
    ob = build()
    fc = next(fc for fc in compat.item_fcurves(ob) if fc.data_path == "location")
    options = derive.record_options(live.edited_items()[0][1].record)
    live.refresh()
    step = [0.0]

    def edit(_name):
        step[0] += 0.01
        fc.keyframe_points[10].co.y += step[0]
        fc.update()

    times = interleaved({
        "handler": lambda: live.changed(),
        "refresh": lambda: live.refresh(),
        "refine": lambda: refine.plan_items([ob], options),
    }, REPEATS, setup=edit)
    sec.say(f"{load()}; Blender {bpy.app.version_string} (bpy module); {KEYS} control keys "
            f"on 9 F-curves, cubic_bspline, {ROUNDS} rounds -> {(KEYS - 1) * 8 + 1} refined "
            f"poses; min of {REPEATS} interleaved repeats.")
    sec.say()
    rows = [[name, sig(t * 1e3)] for name, t in times.items()]
    sec.say(table(["step", "ms"], rows, align=["l", "r"]))
    sec.say()
    ms = times["refresh"] * 1e3
    sec.say(f"- live refresh of one item with {KEYS} control keys: {sig(ms)} ms "
            f"({'met' if ms <= TARGET_MS else 'MISSED'}, target <= {TARGET_MS:g} ms)")
    if results is not None:
        results["controls_live"] = {name: t for name, t in times.items()}
    return sec


if __name__ == "__main__":
    run()
