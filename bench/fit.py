"""Fitting control poses to dense motion: ``fit_controls`` against Blender's own Decimate.

Five dense motions, one pose per frame: (a) a die thrown onto a table, simulated by
Blender's rigid-body world (``demo_scenes/rigid_die.py``: an active cube, animated for the
first frames and then dynamic, bouncing on a passive table; the simulation stepped frame by
frame, ``matrix_world`` read on every frame), 250 frames; (b) a smooth camera path, 1000
frames; (c) a spinning (10 turns), translating prop, 1000 frames: its rotation is Euler XYZ
with a linear Z angle (the spin about the world's z axis, after a small wobble about x and
y), so that in Euler channels the spin is one straight F-curve; (d) the same prop spinning
about its own, wobbling axis (the wobble after the spin), which every rotation channel
sees; (e) the camera path (b) captured, with seeded white noise of 0.3 mm and 0.1 degrees
per axis on every frame. Tolerance 1 mm (the motions are in metres) and 0.5 degrees.

- LieSub: ``fit_controls`` (the core, bpy-free), in SE(3) and in SO(3) x R^3, 3 rounds: the
  cubic B-spline with reflected ends and every control within the dense frames (uniform and
  adaptive control times), the four-point scheme with extrapolated ends and one control past
  each end (the Blender fit's defaults); in SO(3) x R^3 also the cubic B-spline with one
  control past each end (3 rounds) and the B-spline of degree 5 with two (5 rounds); (d) only
  the Blender fit's defaults and the cubic B-spline with one control past each end; (e)
  only the Blender fit's defaults, above the noise (``above_noise=True``) and not;
  impacts on (the default; only the die has any): control poses (one pose = a key on every
  channel; the controls past the ends counted), worst translation and rotation errors over
  every dense frame, fit time (min of k interleaved repeats).
- Blender's Decimate: ``bpy.ops.graph.decimate(mode='ERROR', remove_error_margin=e)``, the
  Graph Editor operator itself, run in this process (the bpy module) with
  ``context.temp_override`` on the window's largest area switched to the Graph Editor. The
  dense motion is keyed on an empty, one key per frame on each channel (location x, y, z and
  rotation: quaternion w, x, y, z, or Euler XYZ made continuous as Blender's Bake to
  Keyframes does), Bezier keys with auto-clamped handles as ``keyframe_insert`` makes them.
  The location and the rotation F-curves are decimated each with its own margin, searched by
  bisection (on a log scale, 16 steps) for the largest margin whose worst error, measured as a
  rigid motion from the decimated F-curves evaluated at every dense frame (the quaternion
  normalized), stays within the target: the tolerance itself (the same requirement as the fit)
  and the worst errors the fit reached (the same error). Reported: the keys left on each
  channel (the most on one channel, the mean per channel, the total), the numbers they store
  (5 per Decimate key: frame, value and the aligned handles Decimate refits, a slope and two
  lengths; 7 per control pose: its frame and 6 degrees of freedom) and the time of the two
  operator calls at the margins found.

Run alone: ``.venv/bin/python bench/fit.py`` (``LIESUB_BENCH_QUICK=1``: one repeat).
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
# The die simulation is shared with the demo scene (appended: bench/common.py comes first).
sys.path.append(str(Path(__file__).resolve().parents[1] / "demo_scenes"))

from common import QUICK, Section, fit_exponent, interleaved, load, sig, table  # noqa: E402

from liesub_addon.core import fit_controls, get_scheme  # noqa: E402
from liesub_addon.core.conversions import (  # noqa: E402
    euler_continuous,
    euler_to_matrix,
    quaternion_continuous,
    quaternion_to_matrix,
)

TOL = (1e-3, np.radians(0.5))
REPEATS = 1 if QUICK else 3
ROUNDS = 3
#: (scheme, end rule, spacing, controls past each end, rounds) of the fits in both groups:
#: the cubic B-spline with the reflected ends (uniform and adaptive control times) and the
#: four-point scheme with the extrapolated ends and one control past each end (the Blender
#: fit's defaults) ...
CONFIGS = (("cubic_bspline", "reflect", "uniform", 0, ROUNDS),
           ("cubic_bspline", "reflect", "adaptive", 0, ROUNDS),
           ("four_point", "extrapolate", "uniform", 1, ROUNDS))
#: ... and in SO(3) x R3 only, B-splines with controls past the ends (smooth motion).
OVERHANG_CONFIGS = (("cubic_bspline", "reflect", "uniform", 1, ROUNDS),
                    ("bspline5", "reflect", "uniform", 2, 5))
FITS = [(g, c) for c in CONFIGS for g in ("SE3", "SO3xR3")] + [
    ("SO3xR3", c) for c in OVERHANG_CONFIGS]
#: (d), the prop about its own axis: the Blender fit's defaults and the best fit of (c)
OWN_AXIS_FITS = [("SO3xR3", CONFIGS[2]), ("SO3xR3", OVERHANG_CONFIGS[0])]
#: (e), the camera path captured with noise: the Blender fit's defaults, above the noise
#: (its default) and not
CAPTURE_NOISE = (0.3e-3, np.radians(0.1))  # standard deviation per axis (metres, radians)
CAPTURE_FITS = [("SO3xR3", CONFIGS[2] + (True,)), ("SO3xR3", CONFIGS[2])]
ROTATION_MODES = ("QUATERNION", "XYZ")
SEARCH_STEPS = 8 if QUICK else 16


def _rigid(R, p):
    P = np.zeros((len(p), 4, 4))
    P[:, :3, :3], P[:, :3, 3], P[:, 3, 3] = R, p, 1.0
    return P


def die():
    """The simulated die (Blender's rigid-body world in a fresh scene): frames, poses."""
    import bpy
    import rigid_die

    bpy.ops.wm.read_factory_settings(use_empty=True)
    thrown = rigid_die.throw(frames=250)
    return thrown.frames, thrown.poses


def camera(n=1000):
    u = np.linspace(0.0, 1.0, n)
    p = np.stack([4 * np.sin(2 * np.pi * u) + 0.5 * np.sin(6 * np.pi * u),
                  3 * np.cos(2 * np.pi * u), 1.5 + 0.3 * np.sin(4 * np.pi * u)], axis=1)
    ang = np.stack([0.3 * np.sin(2 * np.pi * u), 0.2 * np.cos(4 * np.pi * u),
                    1.6 * np.pi * u], axis=1)
    return np.arange(n, dtype=np.float64), _rigid(Rotation.from_euler("xyz", ang).as_matrix(), p)


def captured(n=1000, seed=2026):
    """(e): the camera path (b) with seeded white noise of ``CAPTURE_NOISE`` per axis, as a
    tracker gives it; returns frames, the noisy poses and the clean ones."""
    t, P = camera(n)
    rng = np.random.default_rng(seed)
    D = P.copy()
    D[:, :3, 3] += rng.normal(0.0, CAPTURE_NOISE[0], (n, 3))
    turn = Rotation.from_rotvec(rng.normal(0.0, CAPTURE_NOISE[1], (n, 3))).as_matrix()
    D[:, :3, :3] = np.matmul(P[:, :3, :3], turn)
    return t, D, P


def prop(n=1000, turns=10, own_axis=False):
    """(c): a wobble about x and y, then the spin about the world's z axis (Euler XYZ with a
    linear Z angle); ``own_axis`` (d): the spin first, then the wobble, so that the prop
    spins about its own axis."""
    u = np.linspace(0.0, 1.0, n)
    wobble = Rotation.from_euler("xyz", np.stack([0.2 * np.sin(2 * np.pi * u),
                                                  0.1 * np.cos(2 * np.pi * u), 0 * u], axis=1))
    spin = Rotation.from_rotvec(np.outer(2 * np.pi * turns * u, [0.0, 0.0, 1.0]))
    p = np.stack([5 * u, np.sin(2 * np.pi * u), 0.5 * u * u], axis=1)
    R = wobble * spin if own_axis else spin * wobble
    return np.arange(n, dtype=np.float64), _rigid(R.as_matrix(), p)


def pose_errors(A, B):
    """Worst translation (metres) and rotation (radians) distance between pose arrays."""
    dt = np.linalg.norm(A[:, :3, 3] - B[:, :3, 3], axis=1)
    rel = np.einsum("nji,njk->nik", A[:, :3, :3], B[:, :3, :3])
    cos = np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)
    # acos loses precision near 0: the sine from the skew part
    skew = np.stack([rel[:, 2, 1] - rel[:, 1, 2], rel[:, 0, 2] - rel[:, 2, 0],
                     rel[:, 1, 0] - rel[:, 0, 1]], axis=1)
    ang = np.arctan2(0.5 * np.linalg.norm(skew, axis=1), cos)
    return float(dt.max()), float(ang.max())


# ----------------------------------------------------------------------------- Decimate
class Decimate:
    """Blender's Graph Editor Decimate (by error) on one keyed empty, restorable.

    ``available`` is False (and ``reason`` says why) when the operator cannot run here.
    """

    def __init__(self, frames, poses, rotation_mode):
        import bpy

        from liesub_addon.blender import compat

        self.bpy, self.frames, self.poses, self.mode = bpy, frames, poses, rotation_mode
        bpy.ops.wm.read_factory_settings(use_empty=True)
        scene = bpy.context.scene
        obj = bpy.data.objects.new("Dense", None)
        scene.collection.objects.link(obj)
        obj.rotation_mode = rotation_mode
        R = poses[:, :3, :3]
        if rotation_mode == "QUATERNION":
            from liesub_addon.core.conversions import matrix_to_quaternion

            rot, attr = quaternion_continuous(matrix_to_quaternion(R)), "rotation_quaternion"
        else:
            rot, attr = euler_continuous(R, rotation_mode), "rotation_euler"
        for f, loc, r in zip(frames, poses[:, :3, 3], rot, strict=True):
            obj.location = loc
            setattr(obj, attr, r)
            obj.keyframe_insert("location", frame=float(f))
            obj.keyframe_insert(attr, frame=float(f))
        fcurves = list(compat.item_fcurves(obj))
        self.loc = sorted((fc for fc in fcurves if fc.data_path == "location"),
                          key=lambda fc: fc.array_index)
        self.rot = sorted((fc for fc in fcurves if fc.data_path == attr),
                          key=lambda fc: fc.array_index)
        self.saved = [self._save(fc) for fc in self.loc + self.rot]
        for o in scene.objects:
            o.select_set(o is obj)
        bpy.context.view_layer.objects.active = obj
        self.available, self.reason = self._context()

    def _context(self):
        bpy = self.bpy
        self.override, reason = _graph_override(bpy)
        if self.override is None:
            return False, reason
        with bpy.context.temp_override(**self.override):
            if not bpy.ops.graph.decimate.poll():
                return False, "graph.decimate.poll() fails in the Graph Editor override"
        return True, ""

    @staticmethod
    def _save(fc):
        kp = fc.keyframe_points
        n = len(kp)
        out = {}
        for prop, size, dtype in (("co", 2, np.float32), ("handle_left", 2, np.float32),
                                  ("handle_right", 2, np.float32)):
            a = np.empty(n * size, dtype=dtype)
            kp.foreach_get(prop, a)
            out[prop] = a
        out["types"] = [(k.interpolation, k.handle_left_type, k.handle_right_type) for k in kp]
        return out

    @staticmethod
    def _restore(fc, saved):
        kp = fc.keyframe_points
        kp.clear()
        kp.add(len(saved["types"]))
        for prop in ("co", "handle_left", "handle_right"):
            kp.foreach_set(prop, saved[prop])
        for k, (interp, hl, hr) in zip(kp, saved["types"], strict=True):
            k.interpolation, k.handle_left_type, k.handle_right_type = interp, hl, hr
        fc.update()

    def _select(self, chosen):
        for fc in self.loc + self.rot:
            on = fc in chosen
            fc.select = on
            n = len(fc.keyframe_points)
            fc.keyframe_points.foreach_set("select_control_point", [on] * n)
            fc.keyframe_points.foreach_set("select_left_handle", [on] * n)
            fc.keyframe_points.foreach_set("select_right_handle", [on] * n)

    def run(self, margin_t, margin_r):
        """Restore the dense keys, decimate location with ``margin_t`` and rotation with
        ``margin_r``; returns (seconds in the two operator calls, keys per channel, worst
        translation error, worst rotation error)."""
        bpy = self.bpy
        for fc, saved in zip(self.loc + self.rot, self.saved, strict=True):
            self._restore(fc, saved)
        secs = 0.0
        with bpy.context.temp_override(**self.override):
            for chosen, margin in ((self.loc, margin_t), (self.rot, margin_r)):
                self._select(chosen)
                t0 = time.perf_counter()
                result = bpy.ops.graph.decimate(mode="ERROR", remove_error_margin=margin)
                secs += time.perf_counter() - t0
                if result != {"FINISHED"}:
                    raise RuntimeError(f"graph.decimate returned {result}")
        keys = [len(fc.keyframe_points) for fc in self.loc + self.rot]
        et, er = pose_errors(self.evaluate(), self.poses)
        return secs, keys, et, er

    def evaluate(self):
        """The decimated F-curves as rigid poses at every dense frame."""
        f = self.frames
        loc = np.array([[fc.evaluate(x) for x in f] for fc in self.loc]).T
        rot = np.array([[fc.evaluate(x) for x in f] for fc in self.rot]).T
        R = (quaternion_to_matrix(rot) if self.mode == "QUATERNION"
             else euler_to_matrix(rot, self.mode))
        return _rigid(R, loc)

    def search(self, target):
        """Largest margins (location, rotation) whose worst errors stay within ``target``
        (translation, rotation radians): bisection on log(margin) for each, the two searched
        in the same runs (location and rotation errors do not interact). Returns the run at
        the margins found and the margins."""
        lo, hi = np.array([1e-7, 1e-7]), np.array([10.0, 10.0])
        best = [None, None]
        for _ in range(SEARCH_STEPS):
            mid = np.sqrt(lo * hi)
            secs, keys, et, er = self.run(*mid)
            for i, (err, want) in enumerate(((et, target[0]), (er, target[1]))):
                if err <= want:
                    lo[i] = mid[i]
                    k = keys[:3] if i == 0 else keys[3:]
                    if best[i] is None or sum(k) <= best[i][1]:
                        best[i] = (mid[i], sum(k))
                else:
                    hi[i] = mid[i]
        margins = [b[0] if b is not None else 0.0 for b in best]
        return self.run(*margins), margins


# ----------------------------------------------------------------------------- run
def _scheme(name):
    return get_scheme("bspline", degree=5) if name == "bspline5" else name


def _fit(t, D, group, config):
    scheme, ends, spacing, overhang, rounds, *noise = config
    return fit_controls(t, D, _scheme(scheme), rounds, group, tolerance=TOL, spacing=spacing,
                        ends=ends, overhang=overhang, above_noise=bool(noise and noise[0]))


def _label(group, config):
    scheme, ends, spacing, overhang, rounds, *noise = config
    past = f" +{overhang}" if overhang else ""
    above = " above the noise" if noise and noise[0] else ""
    return f"{scheme} {ends}{past} {group} {spacing}{above}, {rounds} rounds"


def run(results=None):
    sec = Section("Fitting control poses to dense motion: fit_controls against Blender's "
                  "Decimate")
    sec.say(f"{load()} (start); tolerance 1 mm and 0.5 degrees; {ROUNDS} rounds unless named; "
            f"fit times min of {REPEATS} interleaved repeats.")
    import bpy

    sec.say(f"Decimate: Blender {bpy.app.version_string} (the bpy module, in the background; "
            "the operator under a Graph Editor override of the session's window).")
    rows, data, notes = [], {}, []
    t_e, D_e, clean_e = captured()
    for name, make, fits in (("(a) die", die, FITS), ("(b) camera", camera, FITS),
                             ("(c) prop", prop, FITS),
                             ("(d) prop, own axis", lambda: prop(own_axis=True), OWN_AXIS_FITS),
                             ("(e) camera, captured", lambda: (t_e, D_e), CAPTURE_FITS)):
        t, D = make()
        alts = {_label(g, c): (lambda t=t, D=D, g=g, c=c: _fit(t, D, g, c)) for g, c in fits}
        keep = {}
        secs = interleaved(alts, REPEATS, keep=keep)
        entry = dict(frames=len(t), seconds=secs, fit={}, decimate={})
        for label, r in keep.items():
            rows.append([name, len(t), f"LieSub {label}", f"{r.count} poses",
                         f"{r.count}", f"{r.count * 7}", f"{r.count * 7}",
                         f"{len(r.splits)} ({len(r.rests)})",
                         sig(r.error_translation * 1e3), sig(np.degrees(r.error_rotation)),
                         "yes" if r.met else "no", sig(secs[label])])
            entry["fit"][label] = dict(count=r.count, splits=len(r.splits), rests=len(r.rests),
                                       error_translation=r.error_translation,
                                       error_rotation=r.error_rotation, met=r.met,
                                       tolerance=r.tolerance)
            if name.startswith("(e)"):
                ct, cr = pose_errors(r.refined, clean_e)
                notes.append(
                    f"(e) LieSub {label}: noise measured {sig(r.noise.translation * 1e3)} mm "
                    f"and {sig(np.degrees(r.noise.rotation))} degrees per axis (added: "
                    f"{sig(CAPTURE_NOISE[0] * 1e3)}, {sig(np.degrees(CAPTURE_NOISE[1]))}); "
                    f"tolerance used {sig(r.tolerance[0] * 1e3)} mm, "
                    f"{sig(np.degrees(r.tolerance[1]))} degrees; worst against the path "
                    f"under the noise {sig(ct * 1e3)} mm, {sig(np.degrees(cr))} degrees.")
        targets = [("tolerance", TOL)]
        targets += [(f"= {label}", (keep[label].error_translation, keep[label].error_rotation))
                    for label in keep]
        # Decimate's rows are within the tolerance, or (e) within the largest one used
        within = max((r.tolerance for r in keep.values()), key=lambda x: x[0])
        for mode in ROTATION_MODES:
            dec = Decimate(t, D, mode)
            if not dec.available:
                note = f"Decimate not available here: {dec.reason}"
                if note not in notes:
                    notes.append(note)
                rows.append([name, len(t), f"Decimate ({mode})", "not run", "-", "-", "-",
                             "-", "-", "-", "-", "-"])
                continue
            for what, target in targets:
                (dsecs, keys, et, er), margins = dec.search(target)
                ok = et <= within[0] * (1 + 1e-9) and er <= within[1] * (1 + 1e-9)
                rows.append([name, len(t), f"Decimate {mode.lower()}, at {what}",
                             f"{max(keys)} on one channel", sig(sum(keys) / len(keys)),
                             sum(keys), 5 * sum(keys), "-", sig(et * 1e3), sig(np.degrees(er)),
                             "yes" if ok else "no", sig(dsecs)])
                entry["decimate"][(mode, what)] = dict(
                    keys=keys, error_translation=et, error_rotation=er, seconds=dsecs,
                    margins=margins)
        data[name] = entry
    sec.say(table(["motion", "frames", "method", "keys", "keys per channel", "keys in all",
                   "numbers", "splits (rests)", "worst mm", "worst deg", "within tol.", "seconds"],
                  rows, ["l", "r", "l", "l", "r", "r", "r", "r", "r", "r", "l", "r"]))
    sec.say()
    for note in notes:
        sec.say(note)
    sec.say("A LieSub control pose is one key on every channel (7 with a quaternion), all on "
            "the same frame ('+k': k control poses past each end of the motion, counted, the "
            "refinement played over the dense frames only); Decimate keeps each F-curve on "
            "its own, so its keys fall on different frames per channel. 'keys per channel' "
            "is the mean over the channels "
            "(Decimate) or the control count (LieSub); 'keys in all' counts every channel's "
            "keys (LieSub: quaternion channels). 'numbers': what the keys store, 7 per "
            "control pose (its frame and 6 degrees of freedom) against 5 per Decimate key "
            "(frame, value and the aligned handles it refits: a slope and two lengths). "
            "Decimate rows "
            "'at tolerance' use the largest margins whose worst errors stay within 1 mm and "
            "0.5 degrees; rows '= LieSub ...' stay within that fit's own worst errors. "
            "Decimate's seconds: the two operator calls (location, rotation) at the margins "
            "found. 'splits (rests)': the impacts where the fit split the motion and the "
            "rests fitted as pieces of their own. (e): the camera path (b) with seeded white "
            "noise per axis; 'above the noise' counts the tolerance from the noise (the "
            "Blender fit's default, its 'within tol.' against the tolerance used), the other "
            "fit holds every noisy frame within 1 mm and 0.5 degrees; no smooth motion can "
            "follow noise, Decimate's neither (its 'within tol.' against the larger of the "
            "two).")
    sec.say(f"{load()} (end)")
    if results is not None:
        results["fit"] = data
    return sec.text()


def targets(res) -> list[list[str]]:
    """Wanted / measured / met rows of the fit section (printed by run_all.py): per motion,
    the fewest control poses of a fit within the tolerance against the keys per channel
    Blender's Decimate leaves at that fit's worst errors (quaternion / Euler channels), and
    the fit times on 1000 dense frames."""
    rows = []
    for name, f in res.get("fit", {}).items():
        met = {k: v for k, v in f["fit"].items() if v["met"]}
        if met:
            label = min(met, key=lambda k: met[k]["count"])
            per = []
            for mode in ROTATION_MODES:
                d = f["decimate"].get((mode, f"= {label}"))
                if d is not None:
                    per.append(sum(d["keys"]) / len(d["keys"]))
            if per:
                count = met[label]["count"]
                rows.append([f"{name}: control poses ({label}) < Decimate keys per channel "
                             "at equal error (quaternion / Euler)",
                             "< " + " / ".join(f"{p:.1f}" for p in per), f"{count}",
                             "met" if count < min(per) else "missed"])
            else:
                rows.append([f"{name}: control poses vs Decimate", "-", "Decimate not run",
                             "-"])
        if f["frames"] >= 1000:
            for label, secs in f["seconds"].items():
                rows.append([f"fit_controls {label}, {name} ({f['frames']} frames)", "< 1 s",
                             f"{secs:.2f} s", "met" if secs < 1 else "missed"])
    return rows


# ----------------------------------------------------------------------------- capture
#: A real capture of a person walking: CMU Graphics Lab Motion Capture Database, subject
#: 131, trial 01 ("Start Walk Stop"), 994 frames at 120 fps, 31 joints, gzipped as it is
#: (bench/data/README.md: source and licence).
CAPTURE = Path(__file__).resolve().parent / "data" / "cmu_131_01_walk.bvh.gz"
#: CMU's units to metres: (1 / 0.45) inches (mocap.cs.cmu.edu, FAQ).
CMU_SCALE = (1.0 / 0.45) * 2.54 / 100.0
#: The coarser tolerance of the key-reduction literature's figure (10 % of the frames kept
#: for full-body capture): (millimetres, degrees).
COARSE = (5.0, 1.0)
#: Frames of the capture used (None: all); a QUICK run fits a shorter take.
CAPTURE_FRAMES = 240 if QUICK else None
#: Frames of the synthetic clips of the scaling table.
SCALING_FRAMES = (120, 500, 2000, 5000) if QUICK else (120, 500, 1000, 2000, 5000, 10000,
                                                       20000)


def _bvh_file(frames=None):
    """The capture as a plain BVH file (a temporary copy), its first ``frames`` frames only
    when given (trimmed here, the stored file is the original)."""
    import gzip
    import tempfile

    text = gzip.decompress(CAPTURE.read_bytes()).decode("ascii")
    if frames is not None:
        head, motion = text.split("MOTION", 1)
        lines = motion.strip().splitlines()
        body = [ln for ln in lines[2:] if ln.strip()][:frames]
        text = "\n".join([head + "MOTION", f"Frames: {len(body)}", lines[1]] + body) + "\n"
    out = tempfile.NamedTemporaryFile("w", suffix=".bvh", delete=False)
    out.write(text)
    out.close()
    return out.name


def import_capture(path):
    """A fresh scene with the capture imported by Blender's own BVH importer (its defaults,
    the scene's frame rate and range taken from the file), scaled to metres; returns the
    armature object."""
    import bpy  # first: it puts Blender's modules (addon_utils) on the path

    addon_utils = __import__("addon_utils")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon_utils.enable("io_anim_bvh", default_set=True)
    bpy.ops.import_anim.bvh(filepath=path, global_scale=CMU_SCALE, update_scene_fps=True,
                            update_scene_duration=True)
    return bpy.context.object


def _graph_override(bpy, every_object=False):
    """A Graph Editor override of the session's first window (its largest area), and ""; or
    None and the reason there is none. ``every_object``: the editor shows the curves of
    unselected objects too."""
    wm = bpy.context.window_manager
    if not wm.windows:
        return None, "no window in this Blender session"
    win = wm.windows[0]
    area = max(win.screen.areas, key=lambda a: a.width * a.height)
    area.type = "GRAPH_EDITOR"
    if every_object:
        area.spaces.active.dopesheet.show_only_selected = False
    region = next((r for r in area.regions if r.type == "WINDOW"), None)
    if region is None:
        return None, "the Graph Editor area has no main region"
    return dict(window=win, screen=win.screen, area=area, region=region), ""


def decimate_armature(arm, margin_t, margin_r):
    """Blender's Decimate (by error) on every F-curve of the armature's action: location
    F-curves with ``margin_t``, rotation F-curves with ``margin_r`` (two operator calls);
    returns (seconds, F-curves, keys before, keys after) or a reason it did not run."""
    import bpy

    from liesub_addon.blender import compat

    override, reason = _graph_override(bpy, every_object=True)
    if override is None:
        return reason
    fcurves = list(compat.item_fcurves(arm))
    before = sum(len(fc.keyframe_points) for fc in fcurves)
    groups = ([fc for fc in fcurves if fc.data_path.endswith("location")],
              [fc for fc in fcurves if not fc.data_path.endswith("location")])
    secs = 0.0
    with bpy.context.temp_override(**override):
        for chosen, margin in zip(groups, (margin_t, margin_r), strict=True):
            for fc in fcurves:
                on = fc in chosen
                fc.select = on
                n = len(fc.keyframe_points)
                for prop in ("select_control_point", "select_left_handle",
                             "select_right_handle"):
                    fc.keyframe_points.foreach_set(prop, [on] * n)
            t0 = time.perf_counter()
            result = bpy.ops.graph.decimate(mode="ERROR", remove_error_margin=margin)
            secs += time.perf_counter() - t0
            if result != {"FINISHED"}:
                return f"graph.decimate returned {result}"
    after = sum(len(fc.keyframe_points) for fc in fcurves)
    return secs, len(fcurves), before, after


def _keyed_channels(arm, bone) -> int:
    """The F-curves of one pose bone in the armature's action (the values of one of its
    control poses as written)."""
    from liesub_addon.blender import compat

    head = f'pose.bones["{bone}"].'
    return sum(1 for fc in compat.item_fcurves(arm) if fc.data_path.startswith(head))


def fit_armature(arm, bones=None, **options):
    """``api.fit`` of the armature's pose bones (all, or those named) at the Blender fit's
    defaults (or ``options``); returns (wall seconds, report)."""
    from liesub_addon import api

    chosen = [pb for pb in arm.pose.bones if bones is None or pb.name in bones]
    t0 = time.perf_counter()
    report = api.fit(chosen, **options)
    return time.perf_counter() - t0, report


def walk_clip(n, fps=120.0):
    """A synthetic hips-like walk of ``n`` frames at ``fps``: forward travel with a bob,
    sway and yaw over a 1.1 s stride (as much motion per second at every length)."""
    s = np.arange(n, dtype=np.float64) / fps
    w = 2 * np.pi / 1.1
    p = np.stack([1.3 * s + 0.02 * np.sin(w * s), 0.03 * np.sin(0.5 * w * s + 0.3),
                  0.95 + 0.02 * np.cos(2 * w * s)], axis=1)
    ang = np.stack([0.05 * np.sin(w * s), 0.04 * np.cos(0.5 * w * s),
                    0.1 * np.sin(0.5 * w * s + 1.0)], axis=1)
    return np.arange(n, dtype=np.float64), _rigid(Rotation.from_euler("xyz", ang).as_matrix(), p)


def _blender_defaults_fit(t, D):
    """``fit_controls`` with the Blender fit's defaults (four-point, extrapolated ends, one
    control past each end, SO(3) x R3, above the noise)."""
    return fit_controls(t, D, "four_point", ROUNDS, "SO3xR3", tolerance=TOL,
                        ends="extrapolate", overhang=1, above_noise=True)


def run_fast(results=None):
    """The fast fit: a real capture, every bone, against Decimate in the same run; and the
    fit's time from 120 to 20 000 frames."""
    import bpy

    sec = Section("Fast fit: a captured walk, every bone, against Decimate; time against "
                  "frames")
    sec.say(f"{load()} (start); Blender {bpy.app.version_string} (the bpy module); wall time "
            "(time.perf_counter), one run each.")
    path = _bvh_file(CAPTURE_FRAMES)
    arm = import_capture(path)
    hips = arm.pose.bones[0].name
    secs_hips, rep_hips = fit_armature(arm, {hips})
    frames = rep_hips.items[0].fit_dense_keys  # one key per frame of the file
    arm = import_capture(path)
    secs_all, rep_all = fit_armature(arm)
    arm = import_capture(path)
    dec = decimate_armature(arm, TOL[0], TOL[1])
    fitted = [r for r in rep_all.items if r.fit_controls is not None]
    controls = sum(r.fit_controls for r in fitted)
    dense = sum(r.fit_dense_keys for r in fitted)
    rows = [["LieSub fit, the hips alone", 1, rep_hips.items[0].fit_controls,
             rep_hips.items[0].fit_dense_keys, sig(secs_hips), "-"],
            ["LieSub fit, every bone", len(fitted), controls, dense, sig(secs_all), "-"]]
    entry = dict(frames=frames, bones=len(arm.pose.bones), fitted=len(fitted),
                 hips_seconds=secs_hips, all_seconds=secs_all, controls=controls,
                 dense=dense, status=rep_all.status)
    if isinstance(dec, str):
        rows.append(["Decimate", "-", "not run", "-", "-", "-"])
        sec.say(f"Decimate not available here: {dec}")
    else:
        dsecs, ncurves, before, after = dec
        rows.append([f"Decimate (by error) of the same action's {ncurves} F-curves", "-",
                     f"{after} keys", f"{before} keys", sig(dsecs), "-"])
        rows[1][5] = f"{secs_all / dsecs:.2f}"
        entry.update(decimate_seconds=dsecs, fcurves=ncurves, decimate_keys=after,
                     ratio=secs_all / dsecs)
    # the key-reduction literature's figure for full-body capture: 10 % at 5 mm, 1 degree
    arm = import_capture(path)
    secs_5, rep_5 = fit_armature(arm, fit_distance=COARSE[0], fit_angle=COARSE[1])
    coarse = [r for r in rep_5.items if r.fit_controls is not None]
    controls_5 = sum(r.fit_controls for r in coarse)
    numbers_5 = sum(r.fit_controls * (1 + _keyed_channels(arm, r.bone)) for r in coarse)
    rows.append([f"LieSub fit, every bone, at {COARSE[0]:g} mm and {COARSE[1]:g} degree",
                 len(coarse), controls_5, dense, sig(secs_5), "-"])
    arm = import_capture(path)
    dec_5 = decimate_armature(arm, COARSE[0] * 1e-3, math.radians(COARSE[1]))
    if not isinstance(dec_5, str):
        rows.append([f"Decimate at {COARSE[0]:g} mm and {COARSE[1]:g} degree (each channel)",
                     "-", f"{dec_5[3]} keys", f"{dec_5[2]} keys", sig(dec_5[0]), "-"])
    entry.update(coarse_controls=controls_5, coarse_share=controls_5 / max(dense, 1),
                 coarse_numbers=numbers_5,
                 coarse_seconds=secs_5,
                 coarse_decimate_keys=None if isinstance(dec_5, str) else dec_5[3])
    sec.say(f"The capture: CMU subject 131, trial 01 (a walk), {frames} frames at "
            f"{bpy.context.scene.render.fps} fps, {len(arm.pose.bones)} bones, imported by "
            "Blender's BVH importer at its defaults, scaled to metres.")
    sec.say(table(["what", "bones", "control poses / keys left", "dense keys", "seconds",
                   "fit / Decimate"], rows, ["l", "r", "r", "r", "r", "r"]))
    sec.say()
    sec.say("LieSub: `api.fit` at the Blender fit's defaults (four-point, extrapolated ends, "
            "one control past each end, SO(3) x R3, 1 mm and 0.5 degrees, above the noise), "
            "its whole run timed: reading the dense keys, fitting, writing the control and "
            "the refined keys. Decimate: `graph.decimate(mode='ERROR')` in a fresh import of "
            "the same file, location F-curves with a margin of 1 mm (0.001) and rotation "
            "F-curves with 0.5 degrees (in radians), its two calls timed. At "
            f"{COARSE[0]:g} mm and {COARSE[1]:g} degree the fit holds every bone in the "
            "armature, Decimate each F-curve on its own (its error in the armature is not "
            "held); numbers stored: per control pose its frame and a value per channel the "
            "bone keys (the capture keys rotation only, 3 Euler channels, on every bone but "
            "the hips, which keys location too), 5 per Decimate key (frame, value and the "
            f"handles it refits): {numbers_5} against "
            f"{'-' if isinstance(dec_5, str) else 5 * dec_5[3]}.")
    # scaling: synthetic clips, the core fit alone (no Blender)
    srows, sizes, times = [], [], []
    for n in SCALING_FRAMES:
        t, D = walk_clip(n)
        t0 = time.perf_counter()
        r = _blender_defaults_fit(t, D)
        dt = time.perf_counter() - t0
        sizes.append(n)
        times.append(dt)
        srows.append([n, r.count, "yes" if r.met else "no", sig(dt), sig(dt / n * 1e3)])
    expo = fit_exponent(sizes[1:], times[1:])
    sec.say()
    sec.say(f"Time against frames: `fit_controls` (the core) with the Blender fit's "
            f"defaults on a synthetic hips-like walk at 120 fps (the same motion per second "
            f"at every length); fitted exponent of time against frames from "
            f"{sizes[1]} frames: {expo:.2f} (1 is linear).")
    sec.say(table(["frames", "control poses", "within tol.", "seconds", "ms per frame"],
                  srows, ["r", "r", "l", "r", "r"]))
    entry["scaling"] = dict(frames=sizes, seconds=times, exponent=expo)
    sec.say()
    sec.say(f"{load()} (end)")
    if results is not None:
        results["fast_fit"] = entry
    return sec.text()


def fast_targets(res) -> list[list[str]]:
    """Wanted / measured / met rows of the fast fit (printed by run_all.py)."""
    f = res.get("fast_fit")
    if not f:
        return []
    rows = []
    if "ratio" in f:
        rows.append([f"fit every bone of a captured walk ({f['fitted']} bones, {f['frames']} "
                     "frames) / Decimate of its F-curves", "<= 1", f"{f['ratio']:.2f}",
                     "met" if f["ratio"] <= 1 else "missed"])
    if "coarse_share" in f:
        share = f["coarse_share"]
        rows.append([f"control poses of a captured walk at {COARSE[0]:g} mm and "
                     f"{COARSE[1]:g} degree in the armature / its dense keys", "<= 10 %",
                     f"{100 * share:.1f} %", "met" if share <= 0.10 else "missed"])
    e = f["scaling"]["exponent"]
    rows.append(["fit time against frames (120 to "
                 f"{f['scaling']['frames'][-1]} frames): exponent", "~ 1 (linear)",
                 f"{e:.2f}", "met" if e <= 1.15 else "missed"])
    return rows


if __name__ == "__main__":
    t0 = time.perf_counter()
    out = {}
    if "--fast" in sys.argv:
        print(run_fast(out))
    else:
        run(out)
        print(run_fast(out))
    print()
    print(table(["target", "wanted", "measured", ""], targets(out) + fast_targets(out)))
    print(f"{time.perf_counter() - t0:.0f} s in all")
    sys.stdout.flush()
    import os

    os._exit(0)  # the bpy module can crash while the interpreter shuts down
