"""Build the production-like scene of the older-files suite and save it, in the Python of
an older bpy (4.2 LTS, 4.4): ``python make_scene.py <out.blend> <out.npz>``, or in an older
Blender binary: ``blender -b --python make_scene.py -- <out.blend> <out.npz>``.

- ``Tumbler``: an empty keyed on every frame (quaternion keys, the sign flipped on every
  seventh key, as exporters write them): dense keys to fit;
- ``Shaker``: an empty with five Euler keys and a Noise modifier on its z location: keys
  to refine, the modifier on top;
- ``Imported``: an armature object at scale 0.01 (a centimetre file) whose bone ``Hips`` is
  keyed on every frame in the armature's units;
- LieSub's own data, made by the older version: ``Fitted``, dense Euler keys fitted
  (``api.fit``: a dense, a fit and a generated action), and ``Refined``, five Euler keys
  refined with the four-point scheme (a control and a generated action).

The npz holds what the older Blender plays at every frame (``matrix_world``; the bone's
world matrix; ``Shaker keys``: the Shaker with its Noise modifier muted) and its version.
"""

import math
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the add-on, in a binary too
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "blender"))

import bpy  # noqa: E402
import helpers as h  # noqa: E402
import numpy as np  # noqa: E402
from mathutils import Matrix  # noqa: E402

from liesub_addon import api  # noqa: E402

FRAMES = list(range(1, 121))
REFINED_KEYS = [1, 31, 61, 91, 120]


def smooth(u):
    """A smooth rigid motion at parameters ``u`` in [0, 1]: (location, rotation matrix)."""
    loc = (2.0 * math.sin(2 * math.pi * u), math.cos(2 * math.pi * u), 0.5 * u)
    R = Matrix.Rotation(3.0 * u, 3, "Z") @ Matrix.Rotation(0.4 * math.sin(math.pi * u), 3, "X")
    return loc, R


def main(blend, npz):
    h.reset_scene()
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = FRAMES[0], FRAMES[-1]
    u = [(f - FRAMES[0]) / (FRAMES[-1] - FRAMES[0]) for f in FRAMES]
    tumbler = h.new_object("Tumbler", "QUATERNION")
    locs, rots = [], []
    for k, x in enumerate(u):
        loc, R = smooth(x)
        q = tuple(R.to_quaternion())
        if q[0] < 0:
            q = tuple(-c for c in q)
        locs.append(loc)
        rots.append(tuple(-c for c in q) if k % 7 == 3 else q)
    h.insert_keys(tumbler, FRAMES, location=locs, rotation=rots)

    shaker = h.new_object("Shaker", "XYZ")
    h.insert_keys(shaker, [1, 31, 61, 91, 120],
                  location=[(0, 0, 0), (1, 2, 0), (3, 0, 1), (4, 4, 2), (5, 1, 0)],
                  rotation=[(0, 0, 0), (0.3, 0, 0.5), (0.6, 0.2, 1.4), (0.2, 0.4, 2.0),
                            (0, 0, 2.6)])
    noise = h.item_fcurve(shaker, "location", 2).modifiers.new("NOISE")
    noise.strength, noise.scale, noise.phase = 0.3, 8.0, 4.0

    arm = h.new_armature("Imported", ["Hips"])
    bpy.ops.object.mode_set(mode="OBJECT")
    arm.scale = (0.01, 0.01, 0.01)
    hips = arm.pose.bones["Hips"]
    hips.rotation_mode = "XYZ"
    locs, rots, prev = [], [], None
    for x in u:
        loc, R = smooth(x)
        locs.append(tuple(100.0 * c for c in loc))
        prev = h.rotation_value(R, "XYZ", prev)
        rots.append(prev)
    h.insert_keys(hips, FRAMES, location=locs, rotation=rots)

    fitted = h.new_object("Fitted", "XYZ")
    locs, rots, prev = [], [], None
    for x in u:
        loc, R = smooth(1.0 - 0.8 * x)
        locs.append(loc)
        prev = h.rotation_value(R, "XYZ", prev)
        rots.append(prev)
    h.insert_keys(fitted, FRAMES, location=locs, rotation=rots)
    refined = h.new_object("Refined", "XYZ")
    h.insert_keys(refined, REFINED_KEYS,
                  location=[(0, 0, 0), (2, 1, 0), (3, -1, 1), (5, 0, 2), (6, 2, 1)],
                  rotation=[(0, 0, 0), (0.4, 0.1, 0.8), (0.2, 0.5, 1.6), (0.6, 0.2, 2.2),
                            (0.1, 0, 3.0)])
    before = {name: [] for name in ("Fitted dense", "Refined keys")}
    for f in FRAMES:
        scene.frame_set(f)
        before["Fitted dense"].append(np.array(fitted.matrix_world))
        before["Refined keys"].append(np.array(refined.matrix_world))
    dense_keys = {f"keys:{fc.data_path}:{fc.array_index}": h.key_coords(fc)
                  for fc in h.id_fcurves(fitted)}
    h.ensure_registered()
    fit = api.fit([fitted])
    assert fit.ok and fit.items[0].fit_met, fit.message
    assert api.refine([refined], scheme="four_point", rounds=3).ok

    played = {"Tumbler": [], "Shaker": [], "Imported: Hips": [], "Shaker keys": [],
              "Fitted": [], "Refined": [], **before}
    for f in FRAMES:
        scene.frame_set(f)
        played["Tumbler"].append(np.array(tumbler.matrix_world))
        played["Shaker"].append(np.array(shaker.matrix_world))
        played["Imported: Hips"].append(np.array(arm.matrix_world) @ np.array(hips.matrix))
        played["Fitted"].append(np.array(fitted.matrix_world))
        played["Refined"].append(np.array(refined.matrix_world))
    noise.mute = True        # the keys' own motion, under the modifier
    for f in FRAMES:
        scene.frame_set(f)
        played["Shaker keys"].append(np.array(shaker.matrix_world))
    noise.mute = False
    scene.frame_set(FRAMES[0])
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    np.savez(npz, frames=np.array(FRAMES, dtype=np.float64),
             version=np.array(bpy.app.version), fitted_controls=fit.items[0].fit_controls,
             **{k: np.array(v) for k, v in played.items()}, **dense_keys)


if __name__ == "__main__":
    args = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    main(Path(args[0]), Path(args[1]))
    sys.stdout.flush()
    os._exit(0)  # the bpy module of some versions crashes as Python exits
