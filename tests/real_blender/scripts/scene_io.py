"""Scene building and key dumping shared by the scripts that run inside the real Blender.

Imported by the scripts in this directory (never by pytest): they run as
``blender -b ... --python tests/real_blender/scripts/<script>.py -- ARGS``.
"""

import json
import math

import bpy

# Mover: location keyed at four uniform frames, rotation and scale unkeyed (static).
MOVER_FRAMES = (1.0, 11.0, 21.0, 31.0)
MOVER_LOCATIONS = ((0.0, 0.0, 0.0), (1.0, 2.0, 0.0), (3.0, 0.0, 1.0), (4.0, 4.0, 2.0))
MOVER_ROTATION = (0.1, 0.2, 0.3)
MOVER_SCALE = (2.0, 2.0, 2.0)
# Spinner: two full turns about Z keyed in Euler (0, 360, 720 degrees), location static.
SPINNER_FRAMES = (1.0, 11.0, 21.0)
SPINNER_ANGLES = (0.0, 2.0 * math.pi, 4.0 * math.pi)
SPINNER_LOCATION = (1.0, 2.0, 3.0)


def build_scene():
    """Empty scene with the objects "Mover" and "Spinner", both selected."""
    scene = bpy.context.scene
    for ob in list(scene.objects):
        bpy.data.objects.remove(ob)
    mesh = bpy.data.meshes.new("LieSubTestMesh")

    mover = bpy.data.objects.new("Mover", mesh)
    scene.collection.objects.link(mover)
    mover.rotation_mode = "XYZ"
    mover.rotation_euler = MOVER_ROTATION
    mover.scale = MOVER_SCALE
    for frame, loc in zip(MOVER_FRAMES, MOVER_LOCATIONS, strict=True):
        mover.location = loc
        mover.keyframe_insert("location", frame=frame)

    spinner = bpy.data.objects.new("Spinner", mesh)
    scene.collection.objects.link(spinner)
    spinner.rotation_mode = "XYZ"
    spinner.location = SPINNER_LOCATION
    for frame, angle in zip(SPINNER_FRAMES, SPINNER_ANGLES, strict=True):
        spinner.rotation_euler = (0.0, 0.0, angle)
        spinner.keyframe_insert("rotation_euler", frame=frame)

    for ob in (mover, spinner):
        ob.select_set(True)
    bpy.context.view_layer.objects.active = mover
    scene.frame_start, scene.frame_end = 1, 31
    return mover, spinner


def fcurves(ob):
    """The F-curves of the object's assigned action (slotted actions where the API has them)."""
    ad = ob.animation_data
    if ad is None or ad.action is None:
        return []
    action = ad.action
    if getattr(ad, "action_slot", None) is not None and hasattr(action, "layers"):
        from bpy_extras import anim_utils

        bag = anim_utils.action_get_channelbag_for_slot(action, ad.action_slot)
        return list(bag.fcurves) if bag is not None else []
    return list(action.fcurves)


def dump(path, extra=None):
    """Write {object: {"data_path[index]": {"co": [...], "interpolation": [...]}}} as JSON."""
    out = {"version": list(bpy.app.version), "objects": {}, "actions": sorted(
        a.name for a in bpy.data.actions)}
    for ob in bpy.data.objects:
        curves = {}
        for fc in fcurves(ob):
            n = len(fc.keyframe_points)
            co = [0.0] * (2 * n)
            fc.keyframe_points.foreach_get("co", co)
            curves[f"{fc.data_path}[{fc.array_index}]"] = {
                "co": co,
                "interpolation": sorted({k.interpolation for k in fc.keyframe_points}),
            }
        out["objects"][ob.name] = curves
    out.update(extra or {})
    with open(path, "w") as fh:
        json.dump(out, fh)
