"""Fitting control poses to dense motion: ``fit_controls`` against per-channel decimation.

Three dense motions, one pose per frame: (a) a die thrown onto a table (tumbling parabolic
arcs between contacts, then at rest; generated here, not by Blender's rigid-body world),
(b) a smooth camera path of 1000 frames, (c) a spinning (10 turns), translating prop of 1000
frames. The tolerance is 1 mm (the motions are in metres) and 0.5 degrees.

- LieSub: ``fit_controls`` with the cubic B-spline and the four-point scheme, 3 rounds, in
  SE(3) and SO(3) x R^3, uniform control times (and the cubic B-spline with
  ``spacing="adaptive"``): the number of control poses (one pose = all channels), the worst
  translation and rotation errors over every frame, the fit time.
- Baseline: per-channel decimation, as a curve editor does it: each of the 7 channels
  (location x, y, z and the sign-continuous quaternion w, x, y, z) alone keeps the fewest
  frames whose cubic spline (``scipy.interpolate.CubicSpline``, not-a-knot) stays within the
  channel's share of the tolerance (1 mm / sqrt 3 per location channel, 0.5 degrees / 4 per
  quaternion component, since the angle is about twice the quaternion distance); keys are
  added at the worst frame of every failing gap until no gap fails. Reported: the most keys
  any channel keeps, the keys of all channels together, and the worst pose errors of the
  decimated channels put back together (quaternion normalized).

Times are the minimum of k interleaved repeats (``common.interleaved``) on a machine whose
load is printed with the table: on a shared machine they are only indicative.

Run alone: ``.venv/bin/python bench/fit.py`` (``LIESUB_BENCH_QUICK=1``: one repeat).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common import QUICK, Section, interleaved, load, sig, table  # noqa: E402

from liesub_addon.core import fit_controls  # noqa: E402

TOL = (1e-3, np.radians(0.5))
REPEATS = 1 if QUICK else 3


def _rigid(R, p):
    P = np.zeros((len(p), 4, 4))
    P[:, :3, :3], P[:, :3, 3], P[:, 3, 3] = R, p, 1.0
    return P


def die(n=250, fps=24.0):
    """A die thrown onto a table: arcs under gravity between contacts, restitution 0.5, the
    tumbling axis and rate changing at every contact, at rest after the last one."""
    g = 9.81 / fps**2  # metres per frame^2
    t = np.arange(n, dtype=np.float64)
    contacts, vz = [30.0], 0.2  # first contact; upward speed after it (m / frame)
    while round(2 * vz / g) >= 6:  # then it settles
        contacts.append(contacts[-1] + round(2 * vz / g))
        vz *= 0.5
    rest = contacts[-1]
    edges = np.concatenate(([-contacts[0]], contacts))
    k = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, len(edges) - 2)
    z = np.where(t < rest, 0.5 * g * (t - edges[k]) * (edges[k + 1] - t), 0.0) + 0.01
    x = np.where(t < rest, 0.04 * t - 0.00004 * t * t, 0.04 * rest - 0.00004 * rest**2)
    rng = np.random.default_rng(7)
    axes = rng.normal(size=(len(edges), 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    rates = 0.3 * 0.6 ** np.arange(len(edges))
    steps = np.where((t[:-1] < rest)[:, None], axes[k[:-1]] * rates[k[:-1], None], 0.0)
    R = [np.eye(3)]
    for s in Rotation.from_rotvec(steps).as_matrix():  # generating the data only
        R.append(R[-1] @ s)
    return t, _rigid(np.array(R), np.stack([x, 0 * t, z], axis=1))


def camera(n=1000):
    u = np.linspace(0.0, 1.0, n)
    p = np.stack([4 * np.sin(2 * np.pi * u) + 0.5 * np.sin(6 * np.pi * u),
                  3 * np.cos(2 * np.pi * u), 1.5 + 0.3 * np.sin(4 * np.pi * u)], axis=1)
    ang = np.stack([0.3 * np.sin(2 * np.pi * u), 0.2 * np.cos(4 * np.pi * u),
                    1.6 * np.pi * u], axis=1)
    return np.arange(n, dtype=np.float64), _rigid(Rotation.from_euler("xyz", ang).as_matrix(), p)


def prop(n=1000, turns=10):
    u = np.linspace(0.0, 1.0, n)
    rv = np.stack([0.2 * np.sin(2 * np.pi * u), 0.1 * np.cos(2 * np.pi * u),
                   2 * np.pi * turns * u], axis=1)
    p = np.stack([5 * u, np.sin(2 * np.pi * u), 0.5 * u * u], axis=1)
    return np.arange(n, dtype=np.float64), _rigid(Rotation.from_euler("xyz", rv).as_matrix(), p)


def pose_errors(A, B):
    dt = np.linalg.norm(A[:, :3, 3] - B[:, :3, 3], axis=1)
    rel = Rotation.from_matrix(A[:, :3, :3]).inv() * Rotation.from_matrix(B[:, :3, :3])
    return dt.max(), np.degrees(rel.magnitude().max())


def decimate_channel(t, y, tol):
    """Kept frame indices of one channel: greedy insertion at the worst frame of each gap."""
    keep = np.array([0, len(t) - 1])
    while True:
        if len(keep) == 2:
            fit = y[0] + (y[-1] - y[0]) * (t - t[0]) / (t[-1] - t[0])
        else:
            fit = CubicSpline(t[keep], y[keep])(t)
        err = np.abs(fit - y)
        gap = np.searchsorted(keep, np.arange(len(t)), side="right") - 1
        gap[-1] = len(keep) - 2
        worst = np.full(len(keep) - 1, -1.0)
        where = np.full(len(keep) - 1, -1)
        order = np.lexsort((err, gap))  # by gap, then by error: the last of a gap is its worst
        last = np.flatnonzero(np.diff(np.append(gap[order], len(keep))) != 0)
        worst[gap[order][last]] = err[order][last]
        where[gap[order][last]] = order[last]
        add = where[worst > tol]
        if add.size == 0:
            return keep, fit
        keep = np.union1d(keep, add)


def decimate(t, P, tol=TOL):
    q = Rotation.from_matrix(P[:, :3, :3]).as_quat(scalar_first=True)
    flips = np.cumsum(np.sum(q[1:] * q[:-1], axis=1) < 0) % 2  # sign-continuous channels
    q[1:] *= np.where(flips, -1.0, 1.0)[:, None]
    channels = [(P[:, i, 3], tol[0] / np.sqrt(3)) for i in range(3)]
    channels += [(q[:, i], tol[1] / 4) for i in range(4)]
    kept, fits = [], []
    for y, tc in channels:
        k, f = decimate_channel(t, y, tc)
        kept.append(len(k))
        fits.append(f)
    qf = np.stack(fits[3:], axis=1)
    R = Rotation.from_quat(qf / np.linalg.norm(qf, axis=1, keepdims=True),
                           scalar_first=True).as_matrix()
    return kept, _rigid(R, np.stack(fits[:3], axis=1))


def run(results=None):
    sec = Section("Fitting control poses to dense motion: fit_controls against per-channel "
                  "decimation")
    sec.say(f"{load()} (start); tolerance 1 mm and 0.5 degrees; 3 rounds; min of "
            f"{REPEATS} interleaved repeats.")
    rows, data = [], {}
    for name, (t, D) in (("(a) die", die()), ("(b) camera", camera()), ("(c) prop", prop())):
        alts = {"decimate": lambda t=t, D=D: decimate(t, D)}
        for scheme, spacing in (("cubic_bspline", "uniform"), ("four_point", "uniform"),
                                ("cubic_bspline", "adaptive")):
            for group in ("SE3", "SO3xR3"):
                alts[f"{scheme} {group} {spacing}"] = (
                    lambda t=t, D=D, s=scheme, g=group, sp=spacing:
                    fit_controls(t, D, s, 3, g, tolerance=TOL, spacing=sp))
        keep = {}
        secs = interleaved(alts, REPEATS, keep=keep)
        kept, Pd = keep["decimate"]
        et, er = pose_errors(Pd, D)
        rows.append([name, len(t), "per-channel decimation (scipy)",
                     f"{max(kept)} per channel ({sum(kept)} keys)", "-", sig(et * 1e3),
                     sig(er), sig(secs["decimate"])])
        for label, r in keep.items():
            if label == "decimate":
                continue
            rows.append([name, len(t), f"fit_controls {label}", f"{r.count} poses",
                         len(r.splits), sig(r.error_translation * 1e3),
                         sig(np.degrees(r.error_rotation)), sig(secs[label])])
        data[name] = dict(seconds=secs, decimate=kept,
                          fit={k: (v.count, v.error_translation, v.error_rotation)
                               for k, v in keep.items() if k != "decimate"})
    sec.say(table(["motion", "frames", "method", "keys", "splits", "worst mm", "worst deg",
                   "seconds"], rows, ["l", "r", "l", "l", "r", "r", "r", "r"]))
    sec.say()
    sec.say("A control pose carries all six degrees of freedom; decimation keeps each channel "
            "on its own, so its keys fall on different frames per channel.")
    sec.say(f"{load()} (end)")
    if results is not None:
        results["fit"] = data
    return sec.text()


if __name__ == "__main__":
    run()
