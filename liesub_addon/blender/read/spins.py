"""Spins: which key intervals may turn by pi or more, and the motion along them.

The logarithm of a relative rotation has one branch below pi; where the motion turns
farther between two keys (an Euler spin, a quaternion sign flip played the long way, a
Bezier handle overshoot, an easing interpolation), the refinement needs that motion to
choose the branch. Two motions, chosen by the ``rotation_path`` option:

- the keyed values' path (``AUTO``, Euler and axis-angle): each channel going linearly from
  key to key. :func:`interval_bounds` of the keyed values bounds each interval's rotation;
  :func:`keyed_paths` samples the items that reach 0.9 pi, numpy only (a keyed 0, 360, 720
  degree spin stays a spin at about the cost of plain keys);
- the played motion (``KEYED``): :func:`rotation_boxes` bounds each rotation channel on each
  key interval from the F-curve control values (Bezier convex hull, the key values for
  LINEAR and CONSTANT), all intervals of all items at once; :func:`interval_bounds` turns
  the boxes into a bound of the rotation angle; :func:`spin_samples` evaluates the
  F-curves' own motion (:func:`.curves.sample_values`: numpy for CONSTANT, LINEAR and
  BEZIER segments, ``FCurve.evaluate`` with value-changing modifiers muted for the rest)
  along the intervals of the items with an interval that cannot be proven below 0.9 pi,
  all items of a batch at once.

Cost: the keyed values' path is a few numpy calls per batch. The played motion costs one
``foreach_get("interpolation")`` per rotation F-curve (and the handles of curves with
Bezier keys; every F-curve of an item that is sampled); its sampling tables the curves
once (:class:`.curves.Sampler`), then is one numpy evaluation per round for all the batch's
samples (a round per doubling of m; a round evaluates and converts only its new samples,
the previous round's being every other one of its own; scale curves proven finite at
every frame are not sampled, the poses do not use them), a few numpy calls per sampled
item, and ``FCurve.evaluate`` per sample only where numpy does not evaluate (the interval
ends on a curve's first and last keys, easing interpolations, curves with value-changing
modifiers).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ...core import conversions as conv
from ..items import ChannelError
from .curves import Curve, Sampler, finite_rows
from .segments import BEZIER, CONSTANT, LINEAR

__all__ = ["closing_samples", "interval_bounds", "keyed_paths", "keyed_samples",
           "rotation_boxes", "rotation_step", "segment_samples", "spin_samples",
           "values_to_rigid"]

# Interval rotations below this bound (radians) are far enough from pi that the principal
# logarithm is the branch Blender plays; above it the interval is sampled.
SAFE_ANGLE = 0.9 * np.pi
_SAMPLES = 16            # samples per sampled interval, ends included
_MAX_SAMPLES = 1025
_MAX_SAMPLE_STEP = np.pi / 4   # largest rotation between consecutive samples
_KEYED_STEP = np.pi / 2        # the same along the keyed values' path (a proven bound)


def values_to_rigid(values, mode):
    """(poses (..., 4, 4), scales (..., 3), rotation values) of channel values (..., cols)
    in the column order of :func:`.items.channel_table`."""
    loc = values[..., 0:3]
    nr = conv.rotation_size(mode)
    rot = values[..., 3:3 + nr]
    scale = values[..., 3 + nr:6 + nr]
    return conv.compose_rigid(loc, conv.rotation_to_matrix(rot, mode)), scale, rot


def rotation_step(ra, rb):
    """Rotation angle between matrices (...) — for thresholds only."""
    c = (np.einsum("...ij,...ij->...", ra, rb) - 1.0) / 2.0
    return np.arccos(np.clip(c, -1.0, 1.0))


def rotation_boxes(rotations, t0, t1, owner):
    """(lo, hi) (k, nr): bounds of each rotation channel on each key interval [t0, t1].

    ``t0``, ``t1`` (k,) the intervals of all items one after the other, ``owner`` (k,) the
    item of each; ``rotations`` one entry per item, its nr rotation components, each a
    :class:`.curves.Curve` or the static value of an unkeyed component.

    A curve's bound on an interval comes from the convex hull of the control values of the
    key segment holding it (the two keys, and the two handles between them when Bezier).
    Infinite where no such bound is known (easing interpolations, extrapolation or cycling
    outside the key range); the end value outside the key range with constant extrapolation
    and no Cycles. Value-changing modifiers play no part: the keys' own motion is what is
    refined (see :mod:`.curves`).
    """
    k = len(t0)
    nr = len(rotations[0]) if rotations else 0
    lo = np.full((k, nr), -np.inf)
    hi = np.full((k, nr), np.inf)
    first = np.searchsorted(owner, np.arange(len(rotations)))
    count = np.bincount(owner, minlength=len(rotations))
    mid = 0.5 * (t0 + t1)
    # Every keyed component's intervals and their key segments, gathered for one pass.
    rows, cols, segs, curves = [], [], [], []
    for b, comps in enumerate(rotations):
        f, m = int(first[b]), int(count[b])
        for r, c in enumerate(comps):
            if not isinstance(c, Curve):        # the static value of an unkeyed component
                lo[f:f + m, r] = hi[f:f + m, r] = c
                continue
            rows.append(np.arange(f, f + m))
            cols.append(r)
            # A curve keyed at the item's times: interval i is key segment i.
            segs.append(np.arange(m) if c.aligned
                        else np.searchsorted(c.co[:, 0], mid[f:f + m]) - 1)
            curves.append(c)
    if not curves:
        return lo, hi
    lens = np.array([len(c.co) for c in curves])
    start = np.concatenate([[0], np.cumsum(lens)[:-1]])
    shapes = [c.shape() for c in curves]
    v = np.concatenate([c.co[:, 1] for c in curves])
    kt = np.concatenate([c.co[:, 0] for c in curves])
    hl = np.concatenate([s[0] for s in shapes])
    hr = np.concatenate([s[1] for s in shapes])
    ipo = np.concatenate([s[2] for s in shapes])
    per = np.array([len(s) for s in segs])
    which = np.repeat(np.arange(len(curves)), per)          # curve of each pair
    row = np.concatenate(rows)
    col = np.repeat(np.array(cols), per)
    seg = np.concatenate(segs)
    n_keys = lens[which]
    inside = (seg >= 0) & (seg < n_keys - 1)
    g = start[which] + np.clip(seg, 0, np.maximum(n_keys - 2, 0))
    g1 = np.minimum(g + 1, len(v) - 1)
    a, b = v[g], v[g1]
    ip = ipo[g]
    bez = ip == BEZIER
    simple = (ip == LINEAR) | (ip == CONSTANT)
    v_lo = np.minimum(a, b)
    v_hi = np.maximum(a, b)
    b_lo = np.minimum(v_lo, np.minimum(hr[g], hl[g1]))
    b_hi = np.maximum(v_hi, np.maximum(hr[g], hl[g1]))
    ok = inside & (simple | bez) & (n_keys >= 2)
    c_lo = np.where(ok, np.where(bez, b_lo, v_lo), -np.inf)
    c_hi = np.where(ok, np.where(bez, b_hi, v_hi), np.inf)
    # Outside the key range: constant extrapolation without Cycles holds the end value.
    holds = np.array([not c.cycles and c.fcurve.extrapolation == "CONSTANT" for c in curves])
    last = start + lens - 1
    m_mid = mid[row]
    before = holds[which] & (m_mid < kt[start[which]])
    after = holds[which] & (m_mid > kt[last[which]])
    c_lo = np.where(before, v[start[which]], np.where(after, v[last[which]], c_lo))
    c_hi = np.where(before, v[start[which]], np.where(after, v[last[which]], c_hi))
    lo[row, col] = c_lo
    hi[row, col] = c_hi
    return lo, hi


def interval_bounds(mode, lo, hi, start):
    """Upper bound of the rotation played on each interval from the channel boxes.

    ``lo``, ``hi`` (k, c) per rotation component; ``start`` (k, c) the values at the
    interval starts. Returns (k,) radians (inf when unknown or not provably below pi).
    """
    if mode not in ("QUATERNION", "AXIS_ANGLE"):
        # Euler: the rotation angle is at most the sum of the axis angle changes (added
        # column by column: the same sum, without a reduction over a short axis).
        d = hi - lo
        return d[:, 0] + d[:, 1] + d[:, 2]
    with np.errstate(invalid="ignore"):
        if mode == "QUATERNION":
            # The played quaternion stays in the box; its angle to start's quaternion is
            # below pi as long as the box lies in start's open hemisphere.
            d = np.minimum(start * lo, start * hi).sum(axis=1)
            big = np.sqrt(np.maximum(lo * lo, hi * hi).sum(axis=1))
            cos_half = d / (np.linalg.norm(start, axis=1) * big)
            bound = 2.0 * np.arccos(np.clip(cos_half, -1.0, 1.0))
            return np.where(np.isfinite(d) & (cos_half > 0), bound, np.inf)
        # Axis-angle.
        d_angle = hi[:, 0] - lo[:, 0]
        a0 = start[:, 1:]
        d = np.minimum(a0 * lo[:, 1:], a0 * hi[:, 1:]).sum(axis=1)
        big = np.sqrt(np.maximum(lo[:, 1:] ** 2, hi[:, 1:] ** 2).sum(axis=1))
        cos_phi = d / (np.linalg.norm(a0, axis=1) * big)
        phi = np.arccos(np.clip(cos_phi, -1.0, 1.0))
        # d(R(a, n0), R(b, n)) <= |a - b| + 2 angle(n0, n) (bi-invariant metric).
        return np.where(np.isfinite(d) & (cos_phi > 0), d_angle + 2.0 * phi, np.inf)


def segment_samples(label, curve_of_col, static_values, times, poses, mode, closed_extra,
                    bound):
    """Poses sampled along the played motion of each key interval of one item, or None
    (:func:`spin_samples` of one item; raises its :class:`.items.ChannelError`)."""
    (out,) = spin_samples([(label, curve_of_col, static_values, times, poses, closed_extra,
                            bound)], mode)
    if isinstance(out, ChannelError):
        raise out
    return out


def _start_samples(bound):
    """m to start with: 16, or enough for the largest finite bound in pi/4 steps."""
    finite_bound = bound[(bound >= SAFE_ANGLE) & np.isfinite(bound)]
    if not finite_bound.size:
        return _SAMPLES
    return int(np.clip(np.ceil(finite_bound.max() / _MAX_SAMPLE_STEP) + 1, _SAMPLES,
                       _MAX_SAMPLES))


def spin_samples(items, mode) -> list:
    """Per item: poses sampled along the played motion of each key interval, None, or the
    item's :class:`.items.ChannelError`. ``items``: (label, curve_of_col, static_values,
    times, poses, closed_extra, bound) of items of one rotation mode.

    ``bound`` (n - 1,): the upper bound of the rotation played on each key interval. When
    an interval's bound reaches 0.9 pi (or, with ``closed_extra``, the closing interval
    last key -> first key turns that far), every interval of the item is sampled at m
    points, ends included, m from 16 until consecutive samples are at most pi/4 apart; the
    closing interval (a jump in Blender, refined along the short way) is appended as a
    quaternion nlerp. A sample array is (intervals, m, 4, 4) with the exact key poses at
    the ends. Each round evaluates the F-curves of all items still sampling at once (one
    :class:`.curves.Sampler` for every round); an item's samples do not depend on the
    others'. A round that doubles an item's m (m -> 2 m - 1) evaluates and converts only
    the new samples, half way between the previous round's: the previous samples are
    those at the even places (the same frames, so the same values and poses).
    """
    out = [None] * len(items)
    work = {}
    for j, (_, _, _, _, poses, closed_extra, bound) in enumerate(items):
        extra_need = False
        if closed_extra:
            extra_need = rotation_step(poses[-1, :3, :3], poses[0, :3, :3]) >= SAFE_ANGLE
        if np.any(bound >= SAFE_ANGLE) or extra_need:
            work[j] = _start_samples(bound)
    if not work:
        return out
    plan = _SamplingPlan(items, list(work), mode)
    previous = None
    while work:
        members = list(work)
        m = np.array([work[j] for j in members], dtype=np.intp)
        rigid_all, offset, rows, good = plan.round(members, m, mode, previous)
        with np.errstate(invalid="ignore"):
            steps = rotation_step(rigid_all[:-1, :3, :3], rigid_all[1:, :3, :3])
        # Steps within an interval only (not from one interval's end to the next's start).
        m_row = np.repeat(m, rows)
        local = np.arange(len(rigid_all)) - np.repeat(offset, rows)
        within = (local[:-1] % m_row[:-1]) != m_row[:-1] - 1
        steps = np.append(np.where(within, steps, 0.0), 0.0)
        largest = np.maximum.reduceat(steps, offset)
        for j, mj, f, ok, big in zip(members, m.tolist(), offset.tolist(), good.tolist(),
                                     largest.tolist(), strict=True):
            label, _, _, times, poses, closed_extra, _ = items[j]
            k = len(times) - 1
            if not ok:
                out[j] = ChannelError(label, "a transform F-curve evaluates to a value that "
                                      "is not finite between two keys", "not_finite")
                del work[j]
                continue
            if mj < _MAX_SAMPLES and big > _MAX_SAMPLE_STEP:
                work[j] = min(2 * mj - 1, _MAX_SAMPLES)
                continue
            del work[j]
            rigid = rigid_all[f:f + k * mj].reshape(k, mj, 4, 4)
            # The exact key poses at the ends (sampling may differ from them by rounding).
            rigid[:, 0] = poses[:-1]
            rigid[:, -1] = poses[1:]
            if closed_extra:
                rigid = np.concatenate([rigid, closing_samples(poses[-1], poses[0], mj)[None]],
                                       axis=0)
            out[j] = rigid
        # The items sampled again keep their rows of this round (not changed above).
        previous = _Round(members, m, offset, rigid_all)
    return out


@lru_cache(maxsize=64)
def _fractions(m, half=None):
    """(the m fractions of an interval sampled at m points, ends included; whether those
    at the even places are exactly the ``half`` fractions of the previous round)."""
    s = np.linspace(0.0, 1.0, m)
    s.flags.writeable = False
    nested = (half is not None and m == 2 * half - 1
              and np.array_equal(s[::2], np.linspace(0.0, 1.0, half)))
    return s, nested


class _Round:
    """One round of :func:`spin_samples`: its items, their m, their first rows in
    ``rigid`` ((rows, 4, 4) poses, each item's intervals one after the other)."""

    __slots__ = ("m", "offset", "rigid")

    def __init__(self, members, m, offset, rigid):
        self.m = dict(zip(members, m.tolist(), strict=True))
        self.offset = dict(zip(members, offset.tolist(), strict=True))
        self.rigid = rigid


class _SamplingPlan:
    """What does not change from round to round in :func:`spin_samples`: the curves of the
    sampled items in one :class:`.curves.Sampler`, which curve fills which column of which
    item, the static values.

    The scale columns play no part in the poses; they are sampled only to find a value
    that is not finite (the item's error), so a scale curve proven finite at every frame
    (:meth:`.curves.Sampler.finite_everywhere`) is not sampled: its column holds 0 (a keyed
    column's property value plays no part, as when it is sampled)."""

    def __init__(self, items, sampled, mode):
        self.items = items
        curves, index = [], {}
        e_item, e_col, e_curve, e_aligned = [], [], [], []
        cols = len(items[sampled[0]][1])
        first_scale = 3 + conv.rotation_size(mode)
        self.static = np.zeros((len(items), cols))      # 0 in the keyed columns
        for j in sampled:
            _, curve_of_col, static_values, _, _, _, _ = items[j]
            for col, c in enumerate(curve_of_col):
                if c is None:
                    self.static[j, col] = static_values[col]
                    continue
                ci = index.setdefault(id(c), len(curves))
                if ci == len(curves):
                    curves.append(c)
                e_item.append(j)
                e_col.append(col)
                e_curve.append(ci)
                e_aligned.append(c.aligned)
        self.sampler = Sampler(curves) if curves else None
        # One entry per keyed column of a sampled item, in item then column order.
        self.e_item = np.array(e_item, dtype=np.intp)
        self.e_col = np.array(e_col, dtype=np.intp)
        self.e_curve = np.array(e_curve, dtype=np.intp)
        self.e_aligned = np.array(e_aligned, dtype=bool)
        if curves:
            proven = self.sampler.finite_everywhere()
            keep = ~((self.e_col >= first_scale) & proven[self.e_curve])
            self.e_item, self.e_col, self.e_curve, self.e_aligned = (
                self.e_item[keep], self.e_col[keep], self.e_curve[keep], self.e_aligned[keep])

    def round(self, members, m, mode, previous):
        """(poses (rows, 4, 4), first row of each member, rows of each member, each
        member's samples all finite) of the members sampled at m points per interval.

        A member whose m doubled since ``previous`` (m = 2 m' - 1, the m' fractions those
        at the even places of the m) takes its previous poses there; only the others are
        evaluated and converted."""
        k = np.array([len(self.items[j][3]) - 1 for j in members], dtype=np.intp)
        n_eval = m.copy()
        reuse = np.zeros(len(members), dtype=bool)
        parts = []
        for p, j in enumerate(members):
            times = self.items[j][3]
            half = previous.m.get(j) if previous is not None else None
            s, nested = _fractions(int(m[p]), half)
            if nested:
                s = s[1::2]
                reuse[p] = True
                n_eval[p] = len(s)
            parts.append((times[:-1, None] + s[None, :] * (times[1:] - times[:-1])[:, None])
                         .ravel())
        t_new = np.concatenate(parts)
        rows_new = k * n_eval
        off_new = np.cumsum(rows_new) - rows_new
        n_row = np.repeat(n_eval, rows_new)
        local = np.arange(len(t_new)) - np.repeat(off_new, rows_new)
        interval, place = np.divmod(local, n_row)
        # The channel values at the new frames: the static values, the curves' motion.
        new = np.repeat(self.static[members], rows_new, axis=0)
        pos = np.full(len(self.items), -1, dtype=np.intp)
        pos[members] = np.arange(len(members))
        sel = np.flatnonzero(pos[self.e_item] >= 0)
        if sel.size:
            e_pos = pos[self.e_item[sel]]
            count = rows_new[e_pos]
            first = np.cumsum(count) - count
            src = np.repeat(off_new[e_pos] - first, count) + np.arange(int(count.sum()))
            seg = np.where(np.repeat(self.e_aligned[sel], count), interval[src], -1)
            # A member's curves are sampled at the same frames: each frame of its first
            # curve leads the same frame of the others (they share the Bezier parameter
            # where their segments' frame geometry is the same, as automatic handles are).
            opens = np.flatnonzero(np.diff(e_pos, prepend=-1) != 0)
            lead_entry = opens[np.searchsorted(opens, np.arange(len(e_pos)), side="right") - 1]
            lead = np.repeat(first[lead_entry] - first, count) + np.arange(int(count.sum()))
            values = self.sampler.values(np.repeat(self.e_curve[sel], count), t_new[src],
                                         seg, lead)
            new[src, np.repeat(self.e_col[sel], count)] = values
        good = np.logical_and.reduceat(finite_rows(new), off_new)
        rigid_new, _, _ = values_to_rigid(new, mode)
        # All members' poses in place: rows of (k, m) per member.
        rows = k * m
        offset = np.cumsum(rows) - rows
        rigid = np.empty((int(rows.sum()), 4, 4))
        m_row = np.repeat(m, rows_new)
        place = np.where(np.repeat(reuse, rows_new), 2 * place + 1, place)
        rigid[np.repeat(offset, rows_new) + interval * m_row + place] = rigid_new
        again = np.flatnonzero(reuse)
        if again.size:
            half = np.array([previous.m[members[p]] for p in again.tolist()], dtype=np.intp)
            start = np.array([previous.offset[members[p]] for p in again.tolist()],
                             dtype=np.intp)
            count = k[again] * half
            first = np.cumsum(count) - count
            local = np.arange(int(count.sum())) - np.repeat(first, count)
            interval, place = np.divmod(local, np.repeat(half, count))
            rigid[np.repeat(offset[again], count) + interval * np.repeat(m[again], count)
                  + 2 * place] = previous.rigid[np.repeat(start, count) + local]
        return rigid, offset, rows, good


def closing_samples(last, first, m):
    """(m, 4, 4): the closing interval of a cycle, last key -> first key, the short way (a
    quaternion nlerp and a straight line), its ends the exact key poses."""
    s = np.linspace(0.0, 1.0, m)
    q0 = conv.matrix_to_quaternion(last[:3, :3])
    q1 = conv.matrix_to_quaternion(first[:3, :3])
    qs = conv.quaternion_nlerp(q0, q1, s)
    loc = (1 - s)[:, None] * last[:3, 3] + s[:, None] * first[:3, 3]
    closing = conv.compose_rigid(loc, conv.quaternion_to_matrix(qs))
    closing[0] = last
    closing[-1] = first
    return closing


def keyed_samples(start, end, mode, m):
    """Poses along the keyed values of key intervals: each interval's channel values going
    linearly from ``start`` to ``end`` (k, columns) (the keyed values' own path; what
    Blender plays with LINEAR keys), at m points, ends included. Numpy only, no F-curve
    evaluation. Returns (k, m, 4, 4); the ends are the poses of ``start`` and ``end`` up to
    rounding (the caller puts the exact key poses there).
    """
    s = np.linspace(0.0, 1.0, m)
    values = start[:, None, :] + s[None, :, None] * (end - start)[:, None, :]
    rigid, _, _ = values_to_rigid(values, mode)
    return rigid


def keyed_paths(values, poses, rots, start, first_iv, lens, mode) -> dict:
    """{item: (intervals, m, 4, 4)} samples of the keyed values' path (:func:`keyed_samples`)
    for the items of one Euler or axis-angle batch with an interval whose keyed values may
    turn by 0.9 pi or more (a keyed spin).

    ``values`` (rows, columns) the channel values of the items' keys one after the other,
    ``poses`` and ``rots`` their poses and rotation values, ``start`` the row of each
    interval's first key, ``first_iv`` each item's first interval, ``lens`` its keys.

    The bound of :func:`interval_bounds` holds on every part of an interval in proportion
    for Euler angles (each angle moves linearly), so m - 1 sub-steps of at most pi/2 each
    (m - 1 a power of two, at least 4: few distinct m, one numpy pass each) keep every
    sub-step far below pi, where its logarithm is unambiguous. Axis-angle (the axis moves
    non-uniformly) is checked on the samples: an item with a longer sub-step is sampled
    again, twice as densely, on its own (so no item's samples depend on the others').
    """
    r0, r1 = rots[start], rots[start + 1]
    bound = interval_bounds(mode, np.minimum(r0, r1), np.maximum(r0, r1), r0)
    need = np.flatnonzero(np.maximum.reduceat(bound, first_iv) >= SAFE_ANGLE)
    if not need.size:
        return {}
    largest = np.maximum.reduceat(np.where(np.isfinite(bound), bound, 0.0), first_iv)[need]
    steps = np.maximum(np.ceil(largest / _KEYED_STEP), 4.0)
    count = 2 ** np.ceil(np.log2(steps)).astype(np.int64)
    out = {}
    work = [(need[count == m1], min(m1 + 1, _MAX_SAMPLES)) for m1 in np.unique(count).tolist()]
    while work:
        members, m = work.pop()
        n_iv = lens[members] - 1
        q = np.concatenate([np.arange(first_iv[j], first_iv[j] + k)
                            for j, k in zip(members.tolist(), n_iv.tolist(), strict=True)])
        rows = start[q]
        samples = keyed_samples(values[rows], values[rows + 1], mode, m)
        done = np.ones(len(members), dtype=bool)
        if mode == "AXIS_ANGLE" and m < _MAX_SAMPLES:
            # Each item on its own: an item sampled again does not change the others.
            sub = rotation_step(samples[:, :-1, :3, :3], samples[:, 1:, :3, :3]).max(axis=1)
            done = np.maximum.reduceat(sub, np.cumsum(n_iv) - n_iv) <= _KEYED_STEP
            if not done.all():
                work.append((members[~done], min(2 * m - 1, _MAX_SAMPLES)))
        samples[:, 0] = poses[rows]           # the exact key poses at the ends
        samples[:, -1] = poses[rows + 1]
        for j, ok, part in zip(members.tolist(), done.tolist(),
                               np.split(samples, np.cumsum(n_iv)[:-1]), strict=True):
            if ok:
                out[j] = part
    return out
