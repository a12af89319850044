"""Fitting control poses to dense keys in Debian's Blender binaries (4.3 and 5.2), with the
installed extension: the operator ``anim.liesub_fit`` in background mode, a fitted control
edited (Edit Controls, a key moved, Apply), Restore, and the batch script's ``--fit`` flags
with the JSON report.

The dense motion is keyed on every frame from a formula by the script below; what Blender
plays (``frame_set`` + ``matrix_world``) is compared with it, before and after the fit.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from realblender import EXTENSION_MODULE, describe

pytestmark = pytest.mark.real_blender

#: Runs in the binary (``--python``); argv after ``--``: output JSON, the .blend to save.
FIT_SCRIPT = r'''
import json
import math
import sys

import bpy
import numpy as np

OUT, BLEND = sys.argv[sys.argv.index("--") + 1:][:2]
FRAMES = list(range(1, 121))


def world(ob):
    out = []
    for f in FRAMES:
        bpy.context.scene.frame_set(f)
        out.append([list(row) for row in ob.matrix_world])
    return out


def keys(action):
    fcurves = action.fcurves if hasattr(action, "fcurves") and bpy.app.version < (4, 4) \
        else [fc for layer in action.layers for strip in layer.strips
              for bag in strip.channelbags for fc in bag.fcurves]
    out = {}
    for fc in fcurves:
        co = [0.0] * (2 * len(fc.keyframe_points))
        fc.keyframe_points.foreach_get("co", co)
        out[f"{fc.data_path}[{fc.array_index}]"] = co
    return out


for other in bpy.context.scene.objects:          # the factory scene's: not selected
    other.select_set(False)
ob = bpy.data.objects.new("Dense", None)
bpy.context.scene.collection.objects.link(ob)
ob.rotation_mode = "XYZ"
for f in FRAMES:
    t = (f - 1) / 119.0
    ob.location = (3.0 * math.cos(2.0 * t), 3.0 * math.sin(2.0 * t), 1.5 * t)
    ob.rotation_euler = (0.3 * math.sin(3.0 * t), 0.2 * t, 2.0 * t)
    ob.keyframe_insert("location", frame=f)
    ob.keyframe_insert("rotation_euler", frame=f)
dense_action = ob.animation_data.action
dense_keys = keys(dense_action)
bpy.ops.wm.save_as_mainfile(filepath=BLEND)
ob = bpy.data.objects["Dense"]
bpy.context.view_layer.objects.active = ob
ob.select_set(True)
before = world(ob)
result = {"fit": sorted(bpy.ops.anim.liesub_fit(fit_distance=1.0, fit_angle=0.5))}
ops_module = sys.modules[bpy.types.ANIM_OT_liesub_fit.__module__]
report = ops_module.LAST_FIT.to_dict()
result["report"] = report
result["fitted"] = world(ob)
played = ob.animation_data.action
fit_action = played["liesub_source"]
result["played"] = played.name
result["fit_action"] = fit_action.name
result["dense_of_fit"] = fit_action["liesub_dense"].name
result["fit_keys"] = keys(fit_action)
# Edit Controls: move the middle control key of location z up by one unit, Apply
result["edit"] = sorted(bpy.ops.anim.liesub_edit_controls())
result["editing_plays"] = ob.animation_data.action.name
fcs = fit_action.fcurves if bpy.app.version < (4, 4) else [
    fc for layer in fit_action.layers for strip in layer.strips for bag in strip.channelbags
    for fc in bag.fcurves]
fc = next(fc for fc in fcs if fc.data_path == "location" and fc.array_index == 2)
k = fc.keyframe_points[len(fc.keyframe_points) // 2]
result["moved_frame"] = k.co.x
k.co.y += 1.0
fc.update()
result["apply"] = sorted(bpy.ops.anim.liesub_apply())
result["edited"] = world(ob)
result["restore"] = sorted(bpy.ops.anim.liesub_restore())
result["restored_plays"] = ob.animation_data.action.name
result["restored"] = world(ob)
result["restored_keys"] = keys(ob.animation_data.action)
result["dense_keys"] = dense_keys
result["dense_name"] = dense_action.name
result["actions"] = sorted(a.name for a in bpy.data.actions)
result["before"] = before
with open(OUT, "w") as f:
    json.dump(result, f)
'''


def _errors(a, b):
    a, b = np.asarray(a), np.asarray(b)
    dt = np.linalg.norm(a[:, :3, 3] - b[:, :3, 3], axis=1).max()
    rel = np.einsum("nji,njk->nik", a[:, :3, :3], b[:, :3, :3])
    cos = np.clip((np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    return dt, np.degrees(np.arccos(cos)).max()


@pytest.fixture(scope="module")
def fitted(installed, blender, workdir):
    script = workdir / "fit_script.py"
    script.write_text(FIT_SCRIPT)
    out, blend = workdir / "fit.json", workdir / "dense.blend"
    _, data = blender.run_json(
        "-b", "--factory-startup", "--addons", EXTENSION_MODULE, "--python-exit-code", "1",
        "--python", script, "--", out, blend, out=out)
    return data, blend


def test_fit_edit_restore_in_the_binary(fitted):
    data, _ = fitted
    assert data["fit"] == ["FINISHED"]
    item = data["report"]["items"][0]
    assert data["report"]["operation"] == "fit" and item["fit_met"]
    dt, dr = _errors(data["fitted"], data["before"])
    assert dt <= 1e-3 + 2e-5 and dr <= 0.5 + 2e-3
    assert data["fit_action"] == data["dense_name"] + ".fit"
    assert data["played"] == data["fit_action"] + ".liesub"
    assert data["dense_of_fit"] == data["dense_name"]
    counts = {len(co) // 2 for co in data["fit_keys"].values()}
    assert counts == {item["fit_controls"]} and item["fit_controls"] < 40
    # a fitted control edited: the motion follows near it
    assert (data["edit"], data["apply"]) == (["FINISHED"], ["FINISHED"])
    assert data["editing_plays"] == data["fit_action"]
    frames = np.arange(1, 121)
    j = int(np.argmin(np.abs(frames - data["moved_frame"])))
    dz = np.abs(np.asarray(data["edited"])[:, 2, 3] - np.asarray(data["fitted"])[:, 2, 3])
    assert dz[j] > 0.1 and dz[0] < 1e-5
    # Restore: the dense keys play again, exactly, and nothing else is left
    assert data["restore"] == ["FINISHED"]
    assert data["restored_plays"] == data["dense_name"]
    assert data["restored_keys"] == data["dense_keys"]
    np.testing.assert_array_equal(data["restored"], data["before"])
    assert data["actions"] == [data["dense_name"]]


def test_batch_fit_flags_and_json_report(fitted, blender, workdir):
    _, blend = fitted
    out_blend, report = workdir / "fit_out.blend", workdir / "fit_report.json"
    proc = blender.run("-b", blend, "--python", blender.extension_dir / "batch.py", "--",
                       "--objects", "Dense", "--fit", "--fit-distance", "0.5",
                       "--fit-angle", "0.25", "--no-fit-impacts", "--output", out_blend,
                       "--report", report)
    assert proc.returncode == 0, describe(proc)
    data = json.loads(report.read_text())
    assert (data["schema"], data["version"], data["exit_code"]) == ("liesub.batch", 1, 0)
    assert data["options"]["fit_distance"] == 0.5 and data["options"]["fit_impacts"] is False
    record = data["files"][0]
    assert (record["status"], record["written"]) == ("refined", True)
    assert record["report"]["operation"] == "fit"
    item = record["report"]["items"][0]
    assert item["label"] == "Dense" and item["fit_met"] and item["fit_dense_keys"] == 120
    assert item["fit_error_distance"] <= 0.5 and item["fit_error_angle"] <= 0.25
    assert item["fit_splits"] == [] and 2 <= item["fit_controls"] < 120
    assert out_blend.is_file()
