"""Faithful input in Debian's real Blender binary (4.3, the installed extension): keys with
quaternion sign flips are refined as poses (and the long way with ``rotation_path='KEYED'``),
and a Noise modifier on location is not read into the keys (the played pose at every
original key frame is the same before and after an interpolatory refinement).

The scene is built and refined by a script written here and run by the binary
(``blender -b --factory-startup --addons bl_ext.user_default.liesub --python SCRIPT``); the
script reports what Blender stores and plays as JSON. The expected values are independent:
quaternion products written out below, and Blender's own playback before the run.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from realblender import EXTENSION_MODULE

pytestmark = pytest.mark.real_blender

SCRIPT = r'''
import json, math, sys
import bpy
from mathutils import Quaternion

out_path = sys.argv[sys.argv.index("--") + 1]
scene = bpy.context.scene
for ob in list(scene.objects):
    bpy.data.objects.remove(ob)

def new(name, mode):
    ob = bpy.data.objects.new(name, None)
    scene.collection.objects.link(ob)
    ob.rotation_mode = mode
    return ob

def fcurves(ob):
    # Blender 4.4+: the F-curves of the object's slot (5.0 has no Action.fcurves).
    ad = ob.animation_data
    if getattr(ad, "action_slot", None) is not None and hasattr(ad.action, "layers"):
        from bpy_extras import anim_utils
        bag = anim_utils.action_get_channelbag_for_slot(ad.action, ad.action_slot)
        return list(bag.fcurves) if bag is not None else []
    return list(ad.action.fcurves)

def key(ob, attr, frames, values, interpolation=None):
    for f, v in zip(frames, values):
        setattr(ob, attr, v)
        ob.keyframe_insert(attr, frame=f)
    if interpolation:
        for fc in fcurves(ob):
            for k in fc.keyframe_points:
                k.interpolation = interpolation

def curves(ob, attr):
    return [fc for fc in fcurves(ob) if fc.data_path == attr]

def coords(fc):
    co = [0.0] * (2 * len(fc.keyframe_points))
    fc.keyframe_points.foreach_get("co", co)
    return co

def played(ob, frames):
    out = []
    for f in frames:
        scene.frame_set(int(f))
        out.append([list(row) for row in ob.matrix_basis])
    return out

def select(*objs):
    for o in scene.objects:
        o.select_set(o in objs)
    bpy.context.view_layer.objects.active = objs[0]

q1 = Quaternion((0, 0, 1), 0.8)
flips = {}
for name in ("Flip", "FlipKeyed"):
    ob = new(name, "QUATERNION")
    key(ob, "rotation_quaternion", [1, 9, 17], [(1, 0, 0, 0), tuple(-q1), tuple(-q1)],
        "LINEAR")
    flips[name] = ob
shaky = new("Shaky", "XYZ")
shaky_frames = [1, 9, 17, 25]
key(shaky, "location", shaky_frames, [(0, 0, 0), (1, 2, 0), (3, 0, 1), (4, 4, 2)])
for j, fc in enumerate(curves(shaky, "location")):
    noise = fc.modifiers.new("NOISE")
    noise.strength, noise.phase = 0.7, 1.0 + j
before = played(shaky, shaky_frames)

ops = sys.modules[bpy.types.ANIM_OT_liesub_subdivide.__module__]
select(flips["Flip"], shaky)
result = bpy.ops.anim.liesub_subdivide(scheme="FOUR_POINT", rounds=2)
message = ops.LAST_RUN.message
select(flips["FlipKeyed"])
keyed_result = bpy.ops.anim.liesub_subdivide(scheme="FOUR_POINT", rounds=2,
                                             rotation_path="KEYED")
data = {
    "version": list(bpy.app.version),
    "results": [sorted(result), sorted(keyed_result)],
    "message": message,
    "quaternions": {name: [coords(fc) for fc in curves(ob, "rotation_quaternion")]
                    for name, ob in flips.items()},
    "before": before,
    "after": played(shaky, shaky_frames),
    "shaky_x": coords(curves(shaky, "location")[0]),
    "modifiers": [[(m.type, m.mute, round(m.strength, 6)) for m in fc.modifiers]
                  for fc in curves(shaky, "location")],
}
with open(out_path, "w") as fh:
    json.dump(data, fh)
'''


def z_angles(q):
    """The unwrapped rotation angle about z of quaternions (w, 0, 0, z): each turn about z
    counts, the sign says which way."""
    assert np.abs(q[:, 1:3]).max() < 1e-6
    return np.unwrap(2 * np.arctan2(q[:, 3], q[:, 0]))


@pytest.fixture(scope="session")
def faithful(installed, blender, workdir):
    script = workdir / "faithful_input.py"
    script.write_text(SCRIPT)
    out = workdir / "faithful_input.json"
    _, data = blender.run_json(
        "-b", "--factory-startup", "--addons", EXTENSION_MODULE, "--python-exit-code", "1",
        "--python", script, "--", out, out=out,
    )
    return data


def quaternions(data, name):
    """Key times of the densest quaternion curve and all four components there (a
    component equal at every key keeps its keys: LINEAR between them, so interpolated)."""
    curves = [np.array(c).reshape(-1, 2) for c in data["quaternions"][name]]
    assert len(curves) == 4
    t = max((c[:, 0] for c in curves), key=len)
    return t, np.stack([np.interp(t, c[:, 0], c[:, 1]) for c in curves], axis=1)


def test_sign_flips_are_poses_and_keyed_follows_the_long_way(faithful, blender):
    assert ".".join(map(str, faithful["version"][:2])) == blender.version
    assert faithful["results"] == [["FINISHED"], ["FINISHED"]]
    assert "1 quaternion sign flip read as poses" in faithful["message"]
    for name, turn in (("Flip", 0.8), ("FlipKeyed", 0.8 - 2 * math.pi)):
        t, q = quaternions(faithful, name)
        # frames 9 and 17 hold one pose: a hold keeps its own keys only (keep_holds)
        np.testing.assert_allclose(t, [1, 3, 5, 7, 9, 17], atol=1e-5)
        # Written sign-continuous; from the first key to the second the short way (AUTO,
        # +0.8 about z) or the long way Blender played (KEYED, 0.8 - 2 pi); the third key
        # repeats the second pose, with no turn in between.
        assert np.all(np.einsum("ij,ij->i", q[1:], q[:-1]) > 0), name
        angle = z_angles(q)
        assert angle[4] - angle[0] == pytest.approx(turn, abs=1e-4), name
        assert angle[5] - angle[4] == pytest.approx(0.0, abs=1e-4), name


def test_noise_modifier_is_not_read_into_the_keys(faithful):
    before = np.array(faithful["before"])
    after = np.array(faithful["after"])
    np.testing.assert_allclose(after, before, atol=2e-5)
    # The noise acts on playback (the played locations are off the keys), not in the keys.
    x = np.array(faithful["shaky_x"]).reshape(-1, 2)
    np.testing.assert_allclose(x[::4, 1], [0, 1, 3, 4], atol=1e-6)
    assert np.abs(before[:, 0, 3] - [0, 1, 3, 4]).max() > 1e-3
    assert faithful["modifiers"] == [[["NOISE", False, 0.7]]] * 3
