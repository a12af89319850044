"""Transform F-curves as read: their keys in bulk, their modifiers, values at given frames.

:func:`read_curve` takes a curve's keys with one ``foreach_get("co")``; its interpolation
and handles are read later only when the spin bounds or the evaluation need them
(:meth:`Curve.shape`, :meth:`Curve.handles`). :func:`key_values` gives a curve's values at
the item's key times: a key's own value where the time is one of the curve's keys, the keys'
own motion (:func:`curve_values`) everywhere else.

The keys are the control poses; the F-modifiers act on top of them. A modifier that changes
values (Noise, Generator, Built-In Function, Envelope, Stepped, Limits) stays on the curve
and keeps acting on the refined keys, so it is not read into them (it would act twice on
playback). A Cycles modifier keeps acting: it makes the keys periodic, which is part of what
they mean.

Where values come from, between and beyond the keys (:func:`curve_values`):

- numpy (:func:`segment_values`), for frames strictly inside a curve's key range on a curve
  without value-changing modifiers, in CONSTANT, LINEAR and BEZIER segments: Blender's own
  evaluation of a key segment redone in float32, all samples of all curves in one pass (the
  handles shortened to the segment, BKE_fcurve_correct_bezpart; the cubic's root found as
  Blender's findzero finds it; the value evaluated at that root; a frame within 0.0001 of a
  key takes the key's value). It gives what ``FCurve.evaluate`` gives, bit for bit in the
  tests (random Bezier, LINEAR and CONSTANT curves; the test suite allows float32 rounding).
  A Cycles modifier changes no time inside the key range, so it plays no part there.
- ``FCurve.evaluate`` for everything else: frames at or outside the key range
  (extrapolation, cycling), easing interpolations (SINE, BACK, ELASTIC, ...), curves with
  value-changing modifiers, keys closer than Blender's search threshold, the rare frame
  whose cubic has no root in range. The value-changing modifiers are muted for the call and
  unmuted right after (:func:`without_modifiers`), so the call gives the keys' own motion
  with Blender's own interpolation. Muting's only trace is the mute flag, set back to what
  it was in a ``finally``, and the animation update tag that setting the flag gives the
  action (the next evaluation gives what it gave before).
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass

import bpy
import numpy as np

__all__ = ["Curve", "bezier_parameter", "curve_values", "evaluate", "find_fcurves", "finite",
           "get_floats", "key_values", "read_curve", "segment_values", "without_modifiers"]

# Blender clamps an infinite value set through RNA to the largest float32: treat as infinite.
FLT_MAX = float(np.finfo(np.float32).max)
# Keys closer than 0.01 frame are one key to Blender: FCurve.update() merges them (the later
# one wins) and a key inserted that close replaces the other. Keys at least this far apart
# (0.01 with a margin) are safe from both, and FCurve.evaluate returns a key's own value at
# its frame, so reading takes the key values directly instead of evaluating.
KEY_GAP = 0.02

_KEY_PROPS = bpy.types.Keyframe.bl_rna.properties
LINEAR = _KEY_PROPS["interpolation"].enum_items["LINEAR"].value
CONSTANT = _KEY_PROPS["interpolation"].enum_items["CONSTANT"].value
BEZIER = _KEY_PROPS["interpolation"].enum_items["BEZIER"].value


def get_floats(collection, name: str, size: int, out=None) -> np.ndarray:
    """``collection.foreach_get(name)`` of a float property as float64 (``size`` values,
    into ``out`` when given). Read through a float32 buffer, the properties' own type:
    Blender copies that in bulk, while a float64 buffer takes a per-value path several
    times slower on long F-curves; float32 to float64 is exact."""
    buf = np.empty(size, dtype=np.float32)
    collection.foreach_get(name, buf)
    if out is None:
        return buf.astype(np.float64)
    out[:] = buf
    return out


def finite(x) -> np.ndarray:
    """Elementwise: finite and below float32's largest value (NaN fails too)."""
    return np.isfinite(x) & (np.abs(x) < FLT_MAX)


@dataclass(slots=True, eq=False)
class Curve:
    """One transform F-curve as read: its keys (k, 2) and what its modifiers do."""

    fcurve: object           # bpy.types.FCurve
    col: int                 # its column in the item's channel table
    co: np.ndarray           # (k, 2) frame, value of each key
    cycles: bool             # an unmuted Cycles modifier
    modifiers: tuple = ()    # its unmuted modifiers other than Cycles (they change values:
    #                          not read, muted while the curve is evaluated)
    aligned: bool = False    # its key times are exactly the item's key times
    keys_exact: bool = False  # its keys are its values at the key frames: keys more than
    #                           KEY_GAP apart (set by the reader)
    _shape: tuple | None = None

    def shape(self):
        """(handle_left values, handle_right values, interpolation) of the keys, read once."""
        if self._shape is None:
            kp = self.fcurve.keyframe_points
            k = len(self.co)
            ipo = np.empty(k, dtype=np.uint8)          # Blender's own byte: a bulk copy
            kp.foreach_get("interpolation", ipo)
            if np.any(ipo == BEZIER):
                hl = get_floats(kp, "handle_left", 2 * k).reshape(k, 2)
                hr = get_floats(kp, "handle_right", 2 * k).reshape(k, 2)
            else:                # handles play no part without Bezier segments
                hl = hr = self.co
            self._shape = (hl, hr, ipo)
        hl, hr, ipo = self._shape
        return hl[:, 1], hr[:, 1], ipo

    def handles(self):
        """(handle_left (k, 2), handle_right (k, 2)) frame, value of each key's handles (the
        keys themselves when the curve has no Bezier segment), read once."""
        self.shape()
        return self._shape[0], self._shape[1]


def find_fcurves(fcurves, table) -> dict:
    """{(data_path, index): F-curve} for the channels of ``table`` present in ``fcurves``."""
    if fcurves is None:
        return {}
    found = {}
    if len(fcurves) <= 2 * len(table):
        keys = {(path, index) for _, _, path, index in table}
        for fc in fcurves:
            key = (fc.data_path, fc.array_index)
            if key in keys:
                found[key] = fc
        return found
    # Many F-curves (an armature's action): Blender's own search, not a Python loop.
    find = fcurves.find
    for _, _, path, index in table:
        fc = find(path, index=index)
        if fc is not None:
            found[(path, index)] = fc
    return found


def read_curve(fc, col: int) -> Curve | None:
    """A :class:`Curve`, or None for a muted F-curve or one without keys."""
    if fc.mute:
        return None
    kp = fc.keyframe_points
    k = len(kp)
    if k == 0:
        return None
    co = get_floats(kp, "co", 2 * k)
    cycles = False
    others = []
    mods = fc.modifiers
    if len(mods):
        for m in mods:
            if not m.mute:
                if m.type == "CYCLES":
                    cycles = True
                else:
                    others.append(m)
    return Curve(fc, col, co.reshape(k, 2), cycles, tuple(others))


@contextmanager
def without_modifiers(curves):
    """Mute the value-changing modifiers of ``curves`` while the block runs.

    Only modifiers that were unmuted when the curves were read are muted, and each is
    unmuted again when the block ends (also when it raises), so every flag is back as it
    was.
    """
    muted = []
    try:
        for c in curves:
            for m in c.modifiers:
                m.mute = True
                muted.append(m)
        yield
    finally:
        for m in muted:
            m.mute = False


# Blender's evaluation of a key segment (BKE fcurve_eval_keyframes_interpolate), in float32
# as Blender computes it. A time within EXACT_GAP of a key takes that key's value (Blender's
# binary search threshold); the cubic root search accepts roots in [ROOT_LO, ROOT_HI].
_F32 = np.float32
EXACT_GAP = _F32(0.0001)
_FLAT = _F32(np.finfo(np.float32).eps)
ROOT_LO = _F32(-1.0e-10)
ROOT_HI = _F32(1.000001)


def _cube_root(d):
    """Blender's real cube root (exp(log(|d|) / 3) with the sign of d; 0 at 0), float64."""
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.exp(np.log(np.abs(d)) / 3.0)
    return np.where(d == 0.0, 0.0, np.where(d < 0.0, -r, r))


def bezier_parameter(x, q0, q1, q2, q3):
    """(u, found): the parameter u (float32) of a Bezier segment whose frames are the
    control values q0..q3 (float32, handles corrected) where it reaches frame ``x``, as
    Blender's root search finds it: the cubic's coefficients in float32, its roots in
    float64 by Cardano's formulas (one branch by the sign of the discriminant, a quadratic,
    linear or constant equation when the leading terms vanish), rounded to float32, the first
    root in [ROOT_LO, ROOT_HI] in Blender's order. ``found`` is False where no root lies
    there (Blender then returns 0.0; the callers evaluate those through Blender)."""
    f3 = _F32(3.0)
    c0 = (q0 - x).astype(np.float64)
    c1 = (f3 * (q1 - q0)).astype(np.float64)
    c2 = (f3 * (q0 - _F32(2.0) * q1 + q2)).astype(np.float64)
    c3 = (q3 - q0 + f3 * (q1 - q2)).astype(np.float64)
    n = len(c0)
    roots = np.full((n, 3), np.nan)
    with np.errstate(all="ignore"):
        cubic = c3 != 0.0
        a = c2 / c3
        b = c1 / c3
        c = c0 / c3
        a = a / 3
        p = b / 3 - a * a
        q = (2 * a * a * a - a * b + c) / 2
        d = q * q + p * p * p
        # d > 0: one real root.
        t = np.sqrt(d)
        one = _cube_root(-q + t) + _cube_root(-q - t) - a
        # d == 0: two.
        t0 = _cube_root(-q)
        # d < 0: three (trigonometric form).
        phi = np.arccos(-q / np.sqrt(-(p * p * p)))
        tt = np.sqrt(-p)
        pc = np.cos(phi / 3)
        qc = np.sqrt(3 - 3 * pc * pc)
        pos, zero = cubic & (d > 0.0), cubic & (d == 0.0)
        neg = cubic & ~(d > 0.0) & ~(d == 0.0)
        roots[pos, 0] = one[pos]
        roots[zero, 0] = (2 * t0 - a)[zero]
        roots[zero, 1] = (-t0 - a)[zero]
        roots[neg, 0] = (2 * tt * pc - a)[neg]
        roots[neg, 1] = (-tt * (pc + qc) - a)[neg]
        roots[neg, 2] = (-tt * (pc - qc) - a)[neg]
        # Not cubic: a c2 u^2 + c1 u + c0 = 0.
        quad = ~cubic & (c2 != 0.0)
        disc = c1 * c1 - 4 * c2 * c0
        sq = np.sqrt(disc)
        two = quad & (disc > 0)
        roots[two, 0] = ((-c1 - sq) / (2 * c2))[two]
        roots[two, 1] = ((-c1 + sq) / (2 * c2))[two]
        double = quad & (disc == 0)
        roots[double, 0] = (-c1 / (2 * c2))[double]
        lin = ~cubic & (c2 == 0.0) & (c1 != 0.0)
        roots[lin, 0] = (-c0 / c1)[lin]
        roots[~cubic & (c2 == 0.0) & (c1 == 0.0) & (c0 == 0.0), 0] = 0.0
        r32 = roots.astype(np.float32)
        ok = (r32 >= ROOT_LO) & (r32 <= ROOT_HI)
    first = np.argmax(ok, axis=1)
    rows = np.arange(n)
    return r32[rows, first], ok[rows, first]


def segment_values(t, x0, y0, x1, y1, hr, hl, ipo):
    """(values, done): Blender's values of key segments at frames ``t`` (float32 arrays of
    one length: the frames, each segment's start key (x0, y0), end key (x1, y1), the start
    key's right handle ``hr`` and the end key's left handle ``hl`` ((.., 2) frame, value),
    and the start key's interpolation ``ipo``), for frames strictly between the two keys.

    CONSTANT holds the start value; LINEAR is ``change * time / duration + begin``; BEZIER
    holds the start value when keys and handles are flat (within float32 epsilon), else the
    handles are shortened to the segment's duration (BKE_fcurve_correct_bezpart: a handle
    reaching past the other key is scaled about its key, frame and value), the curve's
    parameter at ``t`` is found (:func:`bezier_parameter`) and its value evaluated there,
    all in float32 as Blender computes it. ``done`` is False where Blender's own
    evaluation must be asked: other interpolations (the easings), no root found.
    """
    const = (ipo == CONSTANT) | (x1 - x0 == 0)
    lin = (ipo == LINEAR) & ~const
    bez = (ipo == BEZIER) & ~const
    values = y0.copy()
    done = const | lin | bez
    if lin.any():
        values[lin] = ((y1 - y0) * (t - x0) / (x1 - x0) + y0)[lin]
    b = np.flatnonzero(bez)
    if b.size:
        v1x, v1y, v4x, v4y, tb = x0[b], y0[b], x1[b], y1[b], t[b]
        v2x, v2y, v3x, v3y = hr[b, 0], hr[b, 1], hl[b, 0], hl[b, 1]
        flat = ((np.abs(v1y - v4y) < _FLAT) & (np.abs(v2y - v3y) < _FLAT)
                & (np.abs(v3y - v4y) < _FLAT))
        # Handle correction: no handle longer (in frames) than the segment.
        h1x, h1y, h2x, h2y = v1x - v2x, v1y - v2y, v4x - v3x, v4y - v3y
        span, len1, len2 = v4x - v1x, np.abs(h1x), np.abs(h2x)
        some = (len1 + len2) != 0
        with np.errstate(divide="ignore", invalid="ignore"):
            long1, long2 = some & (len1 > span), some & (len2 > span)
            fac1, fac2 = span / len1, span / len2
            v2x = np.where(long1, v1x - fac1 * h1x, v2x)
            v2y = np.where(long1, v1y - fac1 * h1y, v2y)
            v3x = np.where(long2, v4x - fac2 * h2x, v3x)
            v3y = np.where(long2, v4y - fac2 * h2y, v3y)
        u, found = bezier_parameter(tb, v1x, v2x, v3x, v4x)
        f3 = _F32(3.0)
        c0 = v1y
        c1 = f3 * (v2y - v1y)
        c2 = f3 * (v1y - _F32(2.0) * v2y + v3y)
        c3 = v4y - v1y + f3 * (v2y - v3y)
        uu = u * u
        y = c0 + u * c1 + uu * c2 + uu * u * c3
        values[b] = np.where(flat, v1y, y)
        done[b] = flat | found
    return values, done


def _fast_values(curves, t):
    """(values (len(curves), n) float32, done (len(curves), n)) of ``curves`` at frames
    ``t`` (float32) by :func:`segment_values`, every curve's samples at once: done where a
    frame lies strictly inside the curve's key range and away from keys closer than
    Blender's threshold to it (a key within the threshold gives its own value)."""
    n = len(t)
    pos, inside, start = [], [], 0
    kt_all, y_all, hl_all, hr_all, ipo_all = [], [], [], [], []
    for c in curves:
        kt = c.co[:, 0].astype(np.float32)
        k = len(kt)
        hl, hr = c.handles()
        pos.append(np.clip(np.searchsorted(kt, t), 1, k - 1) + start)
        # Keys closer than twice the threshold: which one Blender's search meets is not
        # known here, so the curve is left to Blender.
        spaced = bool(np.all(np.diff(kt) > 2 * EXACT_GAP))
        inside.append((t > kt[0]) & (t < kt[-1]) & spaced)
        kt_all.append(kt)
        y_all.append(c.co[:, 1])
        hl_all.append(hl)
        hr_all.append(hr)
        ipo_all.append(c.shape()[2])
        start += k
    g1 = np.concatenate(pos)
    g = g1 - 1
    inside = np.concatenate(inside)
    kt = np.concatenate(kt_all)
    y = np.concatenate(y_all).astype(np.float32)
    hl = np.concatenate(hl_all).astype(np.float32)
    hr = np.concatenate(hr_all).astype(np.float32)
    ipo = np.concatenate(ipo_all)
    tt = np.tile(t, len(curves))
    x0, x1 = kt[g], kt[g1]
    near0, near1 = (tt - x0) <= EXACT_GAP, (x1 - tt) <= EXACT_GAP
    values, done = segment_values(tt, x0, y[g], x1, y[g1], hr[g], hl[g1], ipo[g])
    values = np.where(near0, y[g], np.where(near1, y[g1], values))
    # Both keys within the threshold: which one Blender's search meets first is not known.
    done = inside & (done | near0 | near1) & ~(near0 & near1)
    return values.reshape(len(curves), n), done.reshape(len(curves), n)


def curve_values(curves, times) -> np.ndarray:
    """(len(curves), len(times)): the keys' own motion of each :class:`Curve` at ``times``,
    what ``FCurve.evaluate`` gives with the value-changing modifiers muted.

    Computed in numpy (:func:`segment_values`) for every curve without value-changing
    modifiers, at the frames strictly inside its key range (a Cycles modifier changes no
    time there); ``FCurve.evaluate`` (value-changing modifiers muted) for the rest: frames
    at or outside the key range (extrapolation, cycling), easing interpolations, curves with
    value-changing modifiers, the rare frame the numpy root search rejects.
    """
    times = np.asarray(times, dtype=np.float64)
    out = np.empty((len(curves), len(times)))
    fast = [i for i, c in enumerate(curves) if not c.modifiers and len(c.co) >= 2]
    done = np.zeros(out.shape, dtype=bool)
    if fast and len(times):
        values, ok = _fast_values([curves[i] for i in fast], times.astype(np.float32))
        out[fast] = values
        done[fast] = ok
    rest = [i for i in range(len(curves)) if not done[i].all()]
    if rest:
        with without_modifiers([curves[i] for i in rest]):
            for i in rest:
                miss = np.flatnonzero(~done[i])
                ev = curves[i].fcurve.evaluate
                out[i, miss] = [ev(t) for t in times[miss].tolist()]
    return out


def key_values(curve: Curve, times, out) -> None:
    """Write the keys' values at ``times`` into ``out`` (len(times),).

    Where ``times`` hits one of the curve's own keys and ``curve.keys_exact``, that is the
    key's value (what ``FCurve.evaluate`` returns there without modifiers); every other
    time is the keys' own motion there (:func:`curve_values`).
    """
    co = curve.co
    kt = co[:, 0]
    if not curve.keys_exact:
        hit = np.zeros(len(times), dtype=bool)
    else:
        pos = np.minimum(np.searchsorted(kt, times), len(kt) - 1)
        hit = kt[pos] == times
        out[hit] = co[pos[hit], 1]
    miss = np.flatnonzero(~hit)
    if miss.size:
        out[miss] = curve_values([curve], times[miss])[0]


def evaluate(curve_of_col, static_values, times) -> np.ndarray:
    """Channel values (len(times), columns) at ``times``: the keys' own motion of the keyed
    columns (``curve_of_col[c]`` a :class:`Curve` or None; :func:`curve_values`, what
    ``FCurve.evaluate`` gives with the value-changing modifiers muted), the static value
    elsewhere."""
    out = np.empty((len(times), len(curve_of_col)))
    keyed = [col for col, c in enumerate(curve_of_col) if c is not None]
    for col, c in enumerate(curve_of_col):
        if c is None:
            out[:, col] = static_values[col]
    if keyed:
        out[:, keyed] = curve_values([curve_of_col[col] for col in keyed], times).T
    return out
