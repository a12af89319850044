"""Transform F-curves as read: their keys in bulk, their modifiers, values at given frames.

:func:`read_curve` takes a curve's keys with one ``foreach_get("co")``; its interpolation
and handles are read later only when the spin bounds need them (:meth:`Curve.shape`).
:func:`key_values` gives a curve's values at the item's key times: a key's own value where
the time is one of the curve's keys, an ``FCurve.evaluate`` call everywhere else.

The keys are the control poses; the F-modifiers act on top of them. A modifier that changes
values (Noise, Generator, Built-In Function, Envelope, Stepped, Limits) stays on the curve
and keeps acting on the refined keys, so it is not read into them (it would act twice on
playback). Where a curve is evaluated (times between its keys, spin samples), those
modifiers are muted for the call and unmuted right after (:func:`without_modifiers`), so
``FCurve.evaluate`` gives the keys' own motion with Blender's own interpolation (every
interpolation and easing type, handle correction, extrapolation). A Cycles modifier keeps
acting: it makes the keys periodic, which is part of what they mean. Muting was chosen over
evaluating the key segments here because it is Blender's evaluation, exactly; its only
trace is the mute flag, set back to what it was in a ``finally``, and the animation update
tag that setting the flag gives the action (the next evaluation gives what it gave before).
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass

import bpy
import numpy as np

__all__ = ["Curve", "evaluate", "find_fcurves", "finite", "get_floats", "key_values",
           "read_curve", "without_modifiers"]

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
                hl, hr = get_floats(kp, "handle_left", 2 * k), get_floats(kp, "handle_right",
                                                                          2 * k)
                hl, hr = hl[1::2], hr[1::2]
            else:                # handles play no part without Bezier segments
                hl = hr = self.co[:, 1]
            self._shape = (hl, hr, ipo)
        return self._shape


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


def key_values(curve: Curve, times, out) -> None:
    """Write the keys' values at ``times`` into ``out`` (len(times),).

    Where ``times`` hits one of the curve's own keys and ``curve.keys_exact``, that is the
    key's value (what ``FCurve.evaluate`` returns there without modifiers); every other
    time is evaluated with the value-changing modifiers muted.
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
        ev = curve.fcurve.evaluate
        with without_modifiers((curve,)):
            out[miss] = [ev(t) for t in times[miss].tolist()]


def evaluate(curve_of_col, static_values, times) -> np.ndarray:
    """Channel values (len(times), columns) at ``times``: ``FCurve.evaluate`` of the keyed
    columns (``curve_of_col[c]`` a :class:`Curve` or None) with their value-changing
    modifiers muted, the static value elsewhere."""
    out = np.empty((len(times), len(curve_of_col)))
    tl = [float(t) for t in times]
    with without_modifiers([c for c in curve_of_col if c is not None]):
        for col, c in enumerate(curve_of_col):
            if c is None:
                out[:, col] = static_values[col]
            else:
                ev = c.fcurve.evaluate
                out[:, col] = [ev(t) for t in tl]
    return out
