"""Section 5: playback between the written keys, option interpolation LINEAR against BEZIER.

Measured: the largest deviation, between the written keys, of the motion Blender plays
(``scene.frame_set`` at sub-frame times, then ``matrix_basis``) from the refined motion of a
4x finer subdivision (rounds + 2, the same scheme; for the interpolatory schemes its extra
points lie between the written keys, on the same limit motion), in scene units and degrees.
Every written key interval is sampled at the finer refinement's 3 inner points.

Motions (the ones of ``tests/blender/test_playback.py``):

- open: 9 keys at uneven frames 1, 6, 12, 19, 25, 30, 37, 43, 49 on a curved path (about 3
  units across), turning by up to 120 degrees and tilting, with changing scale; in the
  QUATERNION, XYZ Euler and AXIS_ANGLE rotation modes;
- cycle: 8 keys per 40-frame period (frames 1, 5, 11, 16, 21, 27, 31, 36, closing at 41)
  with Cycles modifiers, a whole turn about z per period with a wobble along a closed path,
  measured over the second period (played through the modifier).

Run alone: ``.venv/bin/python bench/playback.py``. No timing: the figures do not depend on
the machine's load.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common import QUICK, Section, sig, table  # noqa: E402

OPEN_FRAMES = (1, 6, 12, 19, 25, 30, 37, 43, 49)
CYCLE_FRAMES = (1, 5, 11, 16, 21, 27, 31, 36, 41)
PERIOD = 40.0
WANTED = 5.0    # BEZIER at least this many times closer than LINEAR (interpolatory schemes)
INTERPOLATORY = ("four_point", "six_point")


def open_motion(t):
    u = (t - 1.0) / 48.0
    loc = np.stack([3 * np.sin(2.1 * u), 2 * np.cos(1.7 * u), 1.5 * u ** 2], axis=1)
    rot = Rotation.from_rotvec(np.stack([0.9 * np.sin(1.3 * u), 1.8 * u,
                                         0.5 * np.cos(2.2 * u)], axis=1)).as_matrix()
    scale = np.exp(0.3 * np.stack([np.sin(u), np.cos(1.5 * u), u], axis=1))
    return loc, rot, scale


def cycle_motion(t):
    ph = 2 * np.pi * (t - 1.0) / PERIOD
    loc = np.stack([2 * np.cos(ph), 1.5 * np.sin(ph), 0.3 * np.sin(2 * ph)], axis=1)
    rot = (Rotation.from_rotvec(np.outer(ph, [0.0, 0.0, 1.0]))
           * Rotation.from_rotvec(np.stack([0.3 * np.sin(ph), 0.2 * np.cos(2 * ph),
                                            0 * ph], axis=1))).as_matrix()
    scale = np.exp(0.2 * np.stack([np.sin(ph), np.cos(ph), np.sin(2 * ph)], axis=1))
    return loc, rot, scale


def build(mode, frames, motion, cycles):
    import bpy

    from liesub_addon.blender import compat
    from liesub_addon.core import conversions as conv

    bpy.ops.wm.read_factory_settings(use_empty=True)
    ob = bpy.data.objects.new("Mover", None)
    bpy.context.scene.collection.objects.link(ob)
    ob.rotation_mode = mode
    path = {"QUATERNION": "rotation_quaternion",
            "AXIS_ANGLE": "rotation_axis_angle"}.get(mode, "rotation_euler")
    t = np.asarray(frames, dtype=np.float64)
    loc, rot, scale = motion(t)
    values = conv.matrix_to_rotation(rot, mode)
    for f, x, r, s in zip(t, loc, values, scale, strict=True):
        ob.location, ob.scale = x, s
        setattr(ob, path, r)
        for p in ("location", path, "scale"):
            ob.keyframe_insert(p, frame=float(f))
    if cycles:
        for fc in compat.item_fcurves(ob):
            fc.modifiers.new("CYCLES")
    return ob


def played(ob, times):
    import bpy

    scene = bpy.context.scene
    out = np.empty((len(times), 4, 4))
    for i, t in enumerate(times):
        f = math.floor(t)
        scene.frame_set(int(f), subframe=float(t - f))
        m = np.array(ob.matrix_basis)
        out[i] = m
        out[i, :3, :3] = m[:3, :3] / np.linalg.norm(m[:3, :3], axis=0)
    return out


def deviation(mode, scheme, rounds, frames, motion, cycles, interpolation):
    """(translation, degrees): largest deviation between the written keys."""
    from liesub_addon import api
    from liesub_addon.blender.refine import plan as steps

    ob = build(mode, frames, motion, cycles)
    plans, _ = steps.plan_items([ob], api.make_options(scheme=scheme, rounds=rounds + 2))
    fine = plans[0].refined
    report = api.refine([ob], scheme=scheme, rounds=rounds, interpolation=interpolation,
                        keep_original=False)
    assert report.ok, report.message
    inner = np.ones(len(fine.times), dtype=bool)
    inner[::4] = False
    shift = PERIOD if cycles else 0.0
    got = played(ob, fine.times[inner] + shift)
    want = fine.poses[inner]
    dt = np.linalg.norm(got[:, :3, 3] - want[:, :3, 3], axis=1).max()
    rel = np.swapaxes(got[:, :3, :3], 1, 2) @ want[:, :3, :3]
    return dt, float(np.degrees(Rotation.from_matrix(rel).magnitude()).max())


def cases():
    modes = ("QUATERNION", "XYZ") if QUICK else ("QUATERNION", "XYZ", "AXIS_ANGLE")
    for mode in modes:
        for scheme in ("four_point", "six_point", "cubic_bspline"):
            yield "open", mode, scheme, 3
    for rounds in (2, 4):
        yield "open", "QUATERNION", "four_point", rounds
    for mode in ("QUATERNION", "XYZ"):
        yield "cycle", mode, "four_point", 3


def run(results=None):
    sec = Section("Playback between the written keys: LINEAR against BEZIER")
    rows, out = [], []
    for motion, mode, scheme, rounds in cases():
        frames, fn, cycles = ((OPEN_FRAMES, open_motion, False) if motion == "open"
                              else (CYCLE_FRAMES, cycle_motion, True))
        lin = deviation(mode, scheme, rounds, frames, fn, cycles, "LINEAR")
        bez = deviation(mode, scheme, rounds, frames, fn, cycles, "BEZIER")
        ratio = (lin[0] / bez[0], lin[1] / bez[1])
        out.append(dict(motion=motion, mode=mode, scheme=scheme, rounds=rounds, linear=lin,
                        bezier=bez, ratio=ratio))
        rows.append([motion, mode, scheme, rounds, sig(lin[0] * 1e3), sig(bez[0] * 1e3),
                     f"{ratio[0]:.1f}x", sig(lin[1] * 1e3), sig(bez[1] * 1e3),
                     f"{ratio[1]:.1f}x"])
    sec.say(table(["motion", "rotation mode", "scheme", "rounds", "LINEAR 1e-3 units",
                   "BEZIER 1e-3 units", "closer", "LINEAR 1e-3 deg", "BEZIER 1e-3 deg",
                   "closer"], rows, align=["l", "l", "l"] + ["r"] * 7))
    sec.say()
    sec.say("Deviation: largest distance (scene units) and rotation angle (degrees) between "
            "the played motion and the refined motion of rounds + 2, at the finer "
            "refinement's points between the written keys. closer: LINEAR / BEZIER. "
            "cubic_bspline approximates: its written keys themselves still move under two "
            "more rounds, by about as much as LINEAR's chords miss, so BEZIER there makes "
            "the playback C1 without bringing it closer to the finer refinement.")
    sec.say()
    inter = [r for r in out if r["scheme"] in INTERPOLATORY]
    worst = min(min(r["ratio"]) for r in inter)
    sec.say(f"- interpolatory schemes: BEZIER at least {worst:.1f}x closer than LINEAR "
            f"(translation and rotation, every case) ({'met' if worst >= WANTED else 'MISSED'}"
            f", wanted >= {WANTED:g}x)")
    sec.say()
    if results is not None:
        results["playback"] = {"cases": out, "worst_ratio": worst}
    return sec.text()


if __name__ == "__main__":
    run()
