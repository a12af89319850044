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

Where values come from, between and beyond the keys (:func:`sample_values`, any frames of
any curves in one call; :func:`curve_values`, :func:`evaluate`):

- numpy (:func:`numpy_values`), for frames strictly inside a curve's key range on a curve
  without value-changing modifiers, in CONSTANT, LINEAR and BEZIER segments: Blender's own
  evaluation of a key segment redone in float32 (:mod:`.segments`), all frames of all curves
  in one pass, no Python loop per frame or key (per segment once: the handles shortened to
  the segment, BKE_fcurve_correct_bezpart, and the frame cubic's coefficients; per frame:
  the cubic's root found as Blender's findzero finds it, the value cubic evaluated there; a
  frame within 0.0001 of a key takes the key's value). It gives what ``FCurve.evaluate``
  gives: bit for bit on bpy 4.2, 4.4 and 5.0 in the tests (random Bezier curves of every
  handle type, LINEAR and CONSTANT curves), which allow float32 rounding (relative 1e-6). A
  Cycles modifier changes no time inside the key range, so it plays no part there. Frames at
  or beyond the end keys of such a curve with constant extrapolation and no Cycles take the
  end key's value (Blender's constant extrapolation returns it as stored).
- ``FCurve.evaluate`` for everything else: frames at or outside the key range with linear
  extrapolation or Cycles, easing interpolations (SINE, BACK, ELASTIC, ...), curves with
  value-changing modifiers, keys closer than Blender's search threshold, the rare frame
  whose cubic has no root in range. The value-changing modifiers are muted for the call and
  unmuted right after (:func:`without_modifiers`), so the call gives the keys' own motion
  with Blender's own interpolation. Muting's only trace is the mute flag, set back to what
  it was in a ``finally``, and the animation update tag that setting the flag gives the
  action (the next evaluation gives what it gave before).

:class:`Sampler` does the same for a fixed list of curves evaluated many times (the rounds
of the spin sampling): their keys, handles and segments tabled once; frames of curves with
the same frame geometry (curves keyed at the same frames with automatic handles) sharing
the Bezier parameter search; and :meth:`Sampler.finite_everywhere`, curves proven finite at
every frame without evaluating them.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from . import segments
from .segments import BEZIER, EXACT_GAP, SEGMENT_BEZIER, SEGMENT_BLENDER

__all__ = ["Curve", "Sampler", "curve_values", "evaluate", "find_fcurves", "finite",
           "finite_rows", "get_floats", "key_values", "numpy_values", "read_curve", "sample_values",
           "without_modifiers"]

# Blender clamps an infinite value set through RNA to the largest float32: treat as infinite.
FLT_MAX = float(np.finfo(np.float32).max)
# Keys closer than 0.01 frame are one key to Blender: FCurve.update() merges them (the later
# one wins) and a key inserted that close replaces the other. Keys at least this far apart
# (0.01 with a margin) are safe from both, and FCurve.evaluate returns a key's own value at
# its frame, so reading takes the key values directly instead of evaluating.
KEY_GAP = 0.02

_BEZIER_BYTE = bytes([BEZIER])      # a key's interpolation byte (a bytes search is fast)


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
    """Elementwise: finite and below float32's largest value (NaN fails too: it compares
    false; one pass)."""
    return np.abs(x) < FLT_MAX


def finite_rows(x) -> np.ndarray:
    """Per row of ``x`` (n, w): every value :func:`finite`; column by column (a reduction
    over a short last axis is many times slower than w elementwise passes)."""
    out = finite(x[:, 0])
    for c in range(1, x.shape[1]):
        out &= finite(x[:, c])
    return out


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
            if _BEZIER_BYTE in ipo.tobytes():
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


# Samples per numpy block in sample_values.
_BLOCK = 8192


class Sampler:
    """:func:`sample_values` of a fixed list of curves, their keys and key segments tabled
    once (float32 keys and handles, :func:`.segments.segment_table`), for callers that evaluate the
    same curves again and again (the rounds of :func:`.spins.spin_samples`). A frame's
    value depends on its curve and frame only, not on the other curves or frames."""

    __slots__ = ("curves", "fast_curve", "kt", "y", "start", "count", "table", "_holds",
                 "_geom")

    def __init__(self, curves):
        self.curves = list(curves)
        # Curves numpy may evaluate, their keys and handles as float32, all in one table.
        cand = [i for i, c in enumerate(self.curves) if not c.modifiers and len(c.co) >= 2]
        self.fast_curve = np.zeros(len(self.curves), dtype=bool)
        self.table = None
        self._holds = np.full(len(self.curves), -1, dtype=np.int8)   # see _end_holds
        self._geom = None                                              # see _geometry
        if not cand:
            return
        sel = [self.curves[i] for i in cand]
        handles = [c.handles() for c in sel]
        lens = np.array([len(c.co) for c in sel], dtype=np.intp)
        co = np.concatenate([c.co for c in sel]).astype(np.float32)
        kt, y = co[:, 0], co[:, 1]
        hl = np.concatenate([hh[0] for hh in handles]).astype(np.float32)
        hr = np.concatenate([hh[1] for hh in handles]).astype(np.float32)
        ipo = np.concatenate([c.shape()[2] for c in sel])
        first_key = np.cumsum(lens) - lens
        # Keys closer than twice the threshold: which one Blender's search meets is not
        # known here, so such a curve is left to Blender.
        apart = np.ones(len(kt), dtype=bool)
        apart[1:] = np.diff(kt) > 2 * EXACT_GAP
        apart[first_key] = True
        self.fast_curve[cand] = np.logical_and.reduceat(apart, first_key)
        self.kt, self.y = kt, y
        self.start = np.zeros(len(self.curves), dtype=np.intp)
        self.start[cand] = first_key
        self.count = np.zeros(len(self.curves), dtype=np.intp)
        self.count[cand] = lens
        if self.fast_curve.any():
            self.table = segments.segment_table(kt[:-1], y[:-1], kt[1:], y[1:], hr[:-1], hl[1:],
                                        ipo[:-1])

    def finite_everywhere(self) -> np.ndarray:
        """(len(curves),) bool: True where every value the curve takes at any frame (the
        keys' own motion, what ``FCurve.evaluate`` gives) is proven finite and below
        float32's largest value (:func:`finite`) without evaluating it.

        Proven for a curve numpy evaluates, without modifiers (Cycles neither), with
        constant extrapolation (the end keys' values outside the key range), whose key
        segments are CONSTANT, LINEAR or BEZIER, when for every segment the float32
        quantities Blender's evaluation combines are finite and their magnitudes sum (in
        float64) to less than FLT_MAX / (1 + 1e-5): the two key values, the value change
        times max(duration, 1) (a LINEAR segment multiplies the change by the time into the
        segment before dividing by the duration), and the value cubic's three other
        coefficients (of the handles as Blender corrects them; evaluated at a parameter in
        [-1e-10, 1.000001], a root not found giving 0). Any value Blender computes there is
        then at most that sum times (1 + 1e-5) in magnitude: float32 rounding adds a few
        parts in 1e7. False where not proven (the curve may still be finite).
        """
        ok = np.zeros(len(self.curves), dtype=bool)
        if self.table is None:
            return ok
        tb = self.table
        with np.errstate(all="ignore"):
            size = (np.abs(tb["y0"].astype(np.float64)) + np.abs(tb["y1"].astype(np.float64))
                    + np.abs(tb["change"].astype(np.float64))
                    * np.maximum(tb["dur"].astype(np.float64), 1.0))
            for c in tb["y"][1:]:
                size = size + np.abs(c.astype(np.float64))
            good = ((tb["kind"] != SEGMENT_BLENDER) & np.isfinite(size)
                    & (size * (1 + 1e-5) < FLT_MAX))
        # Segment g joins keys g and g + 1 of the concatenated keys: a curve's segments are
        # start .. start + count - 2 (the pairs across two curves are never used).
        bad = np.concatenate([[0], np.cumsum(~good)])
        first, count = self.start, self.count
        last = np.maximum(first + count - 1, first)
        ok = self.fast_curve & (bad[last] - bad[first] == 0)
        for i in np.flatnonzero(ok).tolist():
            c = self.curves[i]
            ok[i] = not c.modifiers and not c.cycles and c.fcurve.extrapolation == "CONSTANT"
        return ok

    def numpy_values(self, which, times, segment=None, lead=None):
        """(values (N,), done (N,)): :func:`numpy_values` of these curves.

        ``lead`` (N,), optional: for each frame, the index of a frame whose Bezier
        parameter it may take (itself when none). It is taken only where it is the same:
        the same frame, both in Bezier segments of the same frame geometry (bit for bit)
        and the lead's own parameter searched; anywhere else the frame's own is searched.
        (The curves of one item keyed at the same frames with the same handle frames, as
        Blender's automatic handles are, share the parameter of every frame.)"""
        times = np.asarray(times, dtype=np.float64)
        which = np.asarray(which, dtype=np.intp)
        out = np.empty(len(times))
        done = np.zeros(len(times), dtype=bool)
        if not len(times) or self.table is None:
            return out, done
        kt, y, start, count, table = self.kt, self.y, self.start, self.count, self.table
        segment = None if segment is None else np.asarray(segment, dtype=np.intp)
        candidates = np.flatnonzero(self.fast_curve[which])
        w_all, t_all = which[candidates], times[candidates].astype(np.float32)
        g_all = self._segments(w_all, t_all, None if segment is None else segment[candidates])
        shared = None
        if lead is not None:
            shared = self._shared_parameters(candidates, w_all, t_all, g_all,
                                             np.asarray(lead, dtype=np.intp))
        every = len(candidates) == len(times)     # then the rows of a block are a slice
        # In blocks: the many temporaries of a block stay in the processor's cache.
        for lo in range(0, len(candidates), _BLOCK):
            rows = slice(lo, lo + _BLOCK) if every else candidates[lo:lo + _BLOCK]
            w, tr, g = w_all[lo:lo + _BLOCK], t_all[lo:lo + _BLOCK], g_all[lo:lo + _BLOCK]
            first, n_keys = start[w], count[w]
            last = first + n_keys - 1
            k_first, k_last = kt[first], kt[last]
            g1 = g + 1
            x0, x1 = kt[g], kt[g1]
            inside = (tr > k_first) & (tr < k_last) & (x0 <= tr) & (tr <= x1)
            near0, near1 = (tr - x0) <= EXACT_GAP, (x1 - tr) <= EXACT_GAP
            given = None if shared is None else (
                lambda i, lo=lo: (shared[0][lo + i], shared[1][lo + i]))
            values, ok = segments.table_values(table, g, tr, given)
            values = np.where(near0, y[g], np.where(near1, y[g1], values))
            # Both keys within the threshold: which one Blender's search meets is not known.
            ok = inside & (ok | near0 | near1) & ~(near0 & near1)
            # At or beyond the end keys: constant extrapolation holds the end key's value.
            before, after = tr <= k_first, tr >= k_last
            ends = np.flatnonzero(before | after)
            if ends.size:
                held = ends[self._end_holds(w[ends])]
                values[held] = np.where(before[held], y[first[held]], y[last[held]])
                ok[held] = True
            out[rows] = values
            done[rows] = ok
        return out, done

    def _segments(self, w, tr, seg):
        """The key segment (row of the table) holding each frame ``tr`` (float32) of curve
        ``w``: ``seg`` where given (>= 0), else searched (one searchsorted per curve);
        clipped to the curve's segments."""
        kt, start, count = self.kt, self.start, self.count
        seg = np.full(len(w), -1, dtype=np.intp) if seg is None else seg.copy()
        unknown = np.flatnonzero(seg < 0)
        if unknown.size:
            order = unknown[np.argsort(w[unknown], kind="stable")]
            for part in np.split(order, np.flatnonzero(np.diff(w[order])) + 1):
                c = int(w[part[0]])
                seg[part] = np.searchsorted(kt[start[c]:start[c] + count[c]], tr[part]) - 1
        return start[w] + np.clip(seg, 0, count[w] - 2)

    def _shared_parameters(self, candidates, w, tr, g, lead):
        """(u, found) per candidate frame (valid for those in Bezier segments): searched
        for the frames that lead, taken from the lead for the frames that may share it
        (:meth:`numpy_values`)."""
        table = self.table
        n = len(candidates)
        bez = table["kind"][g] == SEGMENT_BEZIER
        if n == len(lead):                    # every frame a candidate (the usual case)
            ld, has = lead, bez
        else:
            pos = np.full(len(lead), -1, dtype=np.intp)
            pos[candidates] = np.arange(n)
            ld = pos[lead[candidates]]
            has = bez & (ld >= 0)
            ld = np.where(has, ld, 0)
        geometry = self._geometry()
        follow = (has & bez[ld] & (ld != np.arange(n)) & (tr == tr[ld])
                  & (geometry[g] == geometry[g[ld]]))
        follow &= ~follow[ld]                 # the lead searches its own parameter
        u = np.zeros(n, dtype=np.float32)
        found = np.zeros(n, dtype=bool)
        solve = np.flatnonzero(bez & ~follow)
        for lo in range(0, len(solve), _BLOCK):
            r = solve[lo:lo + _BLOCK]
            u[r], found[r] = segments.bezier_parameters(table, g[r], tr[r])
        f = np.flatnonzero(follow)
        u[f], found[f] = u[ld[f]], found[ld[f]]
        return u, found

    def _geometry(self) -> np.ndarray:
        """Per table row (key segment): an id equal for segments whose corrected frames
        (``table["q"]``, the only inputs of the parameter search besides the frame) are
        equal bit for bit."""
        if self._geom is None:
            bits = [c.view(np.uint32) for c in self.table["q"]]
            order = np.lexsort(bits[::-1])
            rows = np.stack([b[order] for b in bits], axis=1)
            step = np.ones(len(order), dtype=bool)
            step[1:] = (rows[1:] != rows[:-1]).any(axis=1)
            self._geom = np.empty(len(order), dtype=np.intp)
            self._geom[order] = np.cumsum(step)
        return self._geom

    def values(self, which, times, segment=None, lead=None) -> np.ndarray:
        """(N,): :func:`sample_values` of these curves (``lead``: :meth:`numpy_values`)."""
        times = np.asarray(times, dtype=np.float64)
        which = np.asarray(which, dtype=np.intp)
        out, done = self.numpy_values(which, times, segment, lead)
        rest = np.flatnonzero(~done)
        if rest.size:
            order = rest[np.argsort(which[rest], kind="stable")]
            groups = np.split(order, np.flatnonzero(np.diff(which[order])) + 1)
            slow = [self.curves[int(which[grp[0]])] for grp in groups]
            with without_modifiers(slow):
                for c, grp in zip(slow, groups, strict=True):
                    ev = c.fcurve.evaluate
                    out[grp] = [ev(x) for x in times[grp].tolist()]
        return out

    def _end_holds(self, which) -> np.ndarray:
        """Per entry of ``which`` (curve indices of fast curves): the curve holds its end
        keys' values at and beyond them in ``FCurve.evaluate`` (constant extrapolation, no
        modifiers, Cycles neither). Read from Blender once per curve, when first asked."""
        need = np.unique(which[self._holds[which] < 0])
        for i in need.tolist():
            c = self.curves[i]
            self._holds[i] = (not c.modifiers and not c.cycles
                              and c.fcurve.extrapolation == "CONSTANT")
        return self._holds[which] == 1

def numpy_values(curves, which, times, segment=None):
    """(values (N,), done (N,)): the numpy part of :func:`sample_values` (same arguments);
    values are valid where done, the frames Blender must evaluate are not done."""
    return Sampler(curves).numpy_values(which, times, segment)


def sample_values(curves, which, times, segment=None) -> np.ndarray:
    """(N,): the keys' own motion of curve ``curves[which[i]]`` at frame ``times[i]``, what
    ``FCurve.evaluate`` gives with the value-changing modifiers muted.

    ``segment`` (N,), optional: the index of the key starting the segment that holds each
    frame, where the caller knows it (a curve keyed at the item's key times, a frame in an
    interval of those), else -1; the others are searched, one ``searchsorted`` per curve.

    Computed in numpy (:func:`.segments.segment_values`, all frames of all curves at once) on curves
    without value-changing modifiers whose keys lie more than twice Blender's search
    threshold apart, at the frames strictly inside the key range (a Cycles modifier changes
    no time there); a frame within the threshold of a key takes the key's value, as
    Blender's search gives it; at and beyond the end keys with constant extrapolation and
    no Cycles, the end key's value. ``FCurve.evaluate`` (value-changing modifiers muted) for
    the rest: frames at or outside the key range otherwise (linear extrapolation, cycling),
    easing interpolations, curves with value-changing modifiers or keys that close, the rare
    frame whose cubic has no root in range. Evaluating the same curves many times:
    :class:`Sampler`.
    """
    return Sampler(curves).values(which, times, segment)


def curve_values(curves, times) -> np.ndarray:
    """(len(curves), len(times)): the keys' own motion of each :class:`Curve` at every one
    of ``times`` (:func:`sample_values`)."""
    times = np.asarray(times, dtype=np.float64)
    n = len(times)
    which = np.repeat(np.arange(len(curves)), n)
    return sample_values(curves, which, np.tile(times, len(curves))).reshape(len(curves), n)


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
