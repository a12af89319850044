"""Transform F-curves as read: their keys in bulk, their modifiers, values at given frames.

:func:`read_curve` takes a curve's keys with one ``foreach_get("co")``; its interpolation
and handles are read later only when the spin bounds need them (:meth:`Curve.shape`).
:func:`key_values` gives a curve's values at the item's key times: a key's own value where
the time is one of the curve's keys (what ``FCurve.evaluate`` returns there), an
``FCurve.evaluate`` call everywhere else.
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np

__all__ = ["Curve", "evaluate", "find_fcurves", "finite", "key_values", "read_curve"]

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
    other_modifiers: bool    # an unmuted modifier of another type (values change anywhere)
    aligned: bool = False    # its key times are exactly the item's key times
    keys_exact: bool = False  # its key values are its values at the key frames: no
    #                           modifier but Cycles (which acts only outside the key
    #                           range), keys more than KEY_GAP apart (set by the reader)
    _shape: tuple | None = None

    def shape(self):
        """(handle_left values, handle_right values, interpolation) of the keys, read once."""
        if self._shape is None:
            kp = self.fcurve.keyframe_points
            k = len(self.co)
            ipo = np.empty(k, dtype=np.int32)
            kp.foreach_get("interpolation", ipo)
            if np.any(ipo == BEZIER):
                hl = np.empty(2 * k)
                kp.foreach_get("handle_left", hl)
                hr = np.empty(2 * k)
                kp.foreach_get("handle_right", hr)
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
    co = np.empty(2 * k)
    kp.foreach_get("co", co)
    cycles = other = False
    mods = fc.modifiers
    if len(mods):
        for m in mods:
            if not m.mute:
                if m.type == "CYCLES":
                    cycles = True
                else:
                    other = True
    return Curve(fc, col, co.reshape(k, 2), cycles, other)


def key_values(curve: Curve, times, out) -> None:
    """Write the F-curve's values at ``times`` into ``out`` (len(times),).

    Where ``times`` hits one of the curve's own keys and ``curve.keys_exact``, that is the
    key's value, which is exactly what ``FCurve.evaluate`` returns there; every other time
    is evaluated.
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
        out[miss] = [ev(t) for t in times[miss].tolist()]


def evaluate(curve_of_col, static_values, times) -> np.ndarray:
    """Channel values (len(times), columns) at ``times``: ``FCurve.evaluate`` of the keyed
    columns (``curve_of_col[c]`` a :class:`Curve` or None), the static value elsewhere."""
    out = np.empty((len(times), len(curve_of_col)))
    tl = [float(t) for t in times]
    for col, c in enumerate(curve_of_col):
        if c is None:
            out[:, col] = static_values[col]
        else:
            ev = c.fcurve.evaluate
            out[:, col] = [ev(t) for t in tl]
    return out
