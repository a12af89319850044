"""F-curves -> key times, rigid poses (n, 4, 4), scales (n, 3): reading keyed transforms.

:func:`read_items` reads the transform F-curves of many objects or pose bones as one
batch; :func:`read_item` is a batch of one. The steps, each over the whole batch:

1. per item (RNA): its label, editability, rotation mode, the static channel values, and
   each transform F-curve's keys with one ``foreach_get("co")`` (:mod:`.curves`);
2. masks over all keys of all items: keys that are not finite; the key times of each item
   (union over its curves); fewer than two key times;
3. per rotation mode, masks over all key rows: channel values at the key times (a key's own
   value where it is one, the keys' own motion elsewhere: :func:`.curves.curve_values`),
   values that are not finite, zero scale, a scale that changes sign, zero quaternions; the
   conversion to poses; the rotation path (:mod:`.spins`): quaternion sign flips counted,
   spin bounds and, where needed, the samples of the keyed values' path;
4. per item: cyclic detection, the closing key, spin samples of the played motion where
   needed (``rotation_path="KEYED"``), the NLA tweak mode's time map.

An item with a problem gets the :class:`.items.ChannelError` of its first problem (in the
order above), found by the masks and naming the item; the other items of the batch read
exactly as they would alone.

Cost: Blender calls (RNA) are the floor, so they are kept few per item and per F-curve; the
numerical work is a fixed number of numpy calls per batch, no Python loop per key.
F-curves are evaluated only where the values are not the keys' own (frames keyed on other
curves, keys within Blender's 0.01 frame threshold) and for the samples of the played motion
(``rotation_path="KEYED"``), in numpy for CONSTANT, LINEAR and BEZIER segments and with
``FCurve.evaluate`` for the rest (:mod:`.curves`); with the default ``"AUTO"``, quaternion
sign flips and Euler or axis-angle spins cost a few numpy calls per batch, no F-curve
evaluation. The F-curves of a large action (an armature's) are found with ``FCurves.find``,
or one lookup table for its items after a few.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...core import conversions as conv
from ...options import BY_NAME
from ..items import ChannelError, first_problem
from .animdata import tweak_time_map
from .curves import KEY_GAP, finite, finite_rows, key_values
from .key_times import SLICES as _SLICES
from .key_times import TIME_EPS as _TIME_EPS
from .key_times import union_times
from .sources import Source, source_of, static_errors
from .spins import (
    closing_samples,
    interval_bounds,
    keyed_paths,
    rotation_boxes,
    rotation_step,
    spin_samples,
    values_to_rigid,
)

__all__ = ["ItemKeys", "read_item", "read_items"]

_CLOSE_ANGLE = 1e-4      # tolerance of "the last key repeats the first pose"
_CLOSE_REL = 1e-4
ROTATION_PATHS = BY_NAME["rotation_path"].identifiers    # "AUTO", "KEYED", "SHORTEST"


@dataclass(slots=True)
class ItemKeys:
    """The keyed transform of one object or pose bone, as arrays."""

    item: object            # bpy.types.Object or bpy.types.PoseBone
    label: str              # "Cube" or "Armature: Bone" (used in every message)
    times: np.ndarray       # (n,) key frames, increasing (union over the transform channels);
    #                         scene frames: in NLA tweak mode mapped through the strip
    poses: np.ndarray       # (n, 4, 4) rigid [[R, location], [0, 0, 0, 1]] of the channels
    scales: np.ndarray      # (n, 3) positive: the magnitudes (signs in scale_sign)
    segment_samples: np.ndarray | None  # (intervals, m, 4, 4) poses along the motion of each
    #                         key interval (ends included), for the spin branch: the played
    #                         motion (KEYED) or the keyed values' path (AUTO, Euler and
    #                         axis-angle); intervals = n - 1 open, n cyclic; None when not
    #                         needed
    cyclic: bool            # periodic; times/poses then hold the distinct keys only
    period: float | None    # cyclic: time from the first key to the closing key
    rotation_mode: str      # 'QUATERNION', 'AXIS_ANGLE' or an Euler order
    keyed: dict             # {'location': (x, y, z), 'rotation': per component,
    #                          'scale': (x, y, z)}: components whose F-curves have keys
    rotation_values: np.ndarray | None = None   # (n, 3|4) rotation channel values at times
    static: dict = field(default_factory=dict)  # {(kind, component): value} of all channels'
    #                                             property values at read time
    scale_sign: np.ndarray = field(default_factory=lambda: np.ones(3))  # (3,) +1 or -1: the
    #                                             constant sign of each scale axis (mirrored)
    sign_flips: int = 0     # quaternion keys whose sign is opposite to the previous key's,
    #                         read as poses (rotation_path AUTO or SHORTEST)
    drivers: tuple = ()     # "path[index]" of keyed channels that drivers override
    time_offset: float = 0.0   # scene frame = time_offset + time_scale * action frame (NLA
    time_scale: float = 1.0    # tweak mode; 0 and 1 otherwise)
    closing_key: bool = False  # cyclic: the last key repeated the first pose (dropped from
    #                            times; period is its distance from the first key)
    curves: tuple = ()      # the curves.Curve of the keyed F-curves as read (their keys
    #                         are not read again, e.g. for the control keys' fingerprint)


def _key_times(sources) -> list:
    """Key times of every item (set on it) and, per item, the ChannelError of keys that
    are not finite or of fewer than two key times (else None)."""
    out = [None] * len(sources)
    curves = [c for s in sources for c in s.curves]
    per_source = np.array([len(s.curves) for s in sources], dtype=np.intp)
    lens = np.array([len(c.co) for c in curves], dtype=np.intp)
    co = np.concatenate([c.co for c in curves]) if curves else np.zeros((0, 2))
    owner = np.repeat(np.repeat(np.arange(len(sources)), per_source), lens)  # item of a key
    bad_key = first_problem(~finite_rows(co), lens)
    bad_curve = first_problem(bad_key >= 0, per_source)
    first_curve = np.concatenate([[0], np.cumsum(per_source)[:-1]]).astype(np.intp)
    for b in np.flatnonzero(bad_curve >= 0).tolist():
        s = sources[b]
        c = s.curves[bad_curve[b]]
        _, _, path, index = s.table[c.col]
        frame, value = c.co[bad_key[first_curve[b] + bad_curve[b]]]
        out[b] = ChannelError(s.label, f"the F-curve {path}[{index}] has a key that is not "
                              f"finite (frame {frame}, value {value})", "not_finite")
    # The union of each item's key times: sorted by item, then time; equal within 1e-6.
    good = bad_curve < 0
    times, counts, simple, smallest = union_times(co, lens, per_source, owner, good,
                                                   len(sources))
    for b in np.flatnonzero(good).tolist():
        n = int(counts[b])
        if n < 2:
            what = "no keys" if n == 0 else "only one key"
            out[b] = ChannelError(sources[b].label, f"has {what} on its transform channels; "
                                  "at least two are needed", "too_few_keys")
        else:
            sources[b].times = times[b]
    # Per curve: keyed at exactly its item's times (every curve of a simple item); its keys
    # are its values (no modifier but Cycles, keys more than KEY_GAP apart).
    if curves:
        start = np.concatenate([[0], np.cumsum(lens)[:-1]]).astype(np.intp)
        n_of = np.array([0 if s.times is None else len(s.times) for s in sources])
        t_start = np.concatenate([[0], np.cumsum(n_of)[:-1]])
        curve_owner = np.repeat(np.arange(len(sources)), per_source)
        aligned = simple[curve_owner] & (n_of[curve_owner] > 0)
        check = ~simple[curve_owner] & (lens == n_of[curve_owner])
        if check.any():
            t_all = np.concatenate([s.times for s in sources if s.times is not None] or [[]])
            within = np.arange(len(co)) - np.repeat(start, lens)
            key_same = np.zeros(len(co), dtype=bool)
            rows = np.repeat(check, lens)
            key_same[rows] = co[rows, 0] == t_all[np.repeat(t_start[curve_owner], lens)[rows]
                                                 + within[rows]]
            aligned |= check & np.logical_and.reduceat(key_same, start)
        spaced = smallest > KEY_GAP
        for c, a, sp in zip(curves, aligned.tolist(), spaced.tolist(), strict=True):
            c.aligned = a
            c.keys_exact = sp
    return out


# ------------------------------------------------------- step 3: masks over rows, per mode


def _values(sources, starts, total) -> np.ndarray:
    """Channel values (total, columns) at the key times of items of one rotation mode."""
    lens = np.array([len(s.times) for s in sources])
    values = np.repeat(np.array([s.static_values for s in sources], dtype=np.float64), lens,
                       axis=0)
    rows, cols, vals = [], [], []
    for s, f in zip(sources, starts.tolist(), strict=True):
        n = len(s.times)
        for c in s.curves:
            if c.aligned and c.keys_exact:      # the usual case: the key values themselves
                rows.append(f)
                cols.append(c.col)
                vals.append(c.co[:, 1])
            else:
                key_values(c, s.times, values[f:f + n, c.col])
    if vals and sum(len(v) for v in vals) >= _SLICES * len(vals):
        # Long curves (dense keys): one slice per curve beats one scattered assignment.
        for f, c, v in zip(rows, cols, vals, strict=True):
            values[f:f + len(v), c] = v
    elif vals:
        k = np.array([len(v) for v in vals])
        within = np.arange(k.sum()) - np.repeat(np.cumsum(k) - k, k)
        values[np.repeat(rows, k) + within, np.repeat(cols, k)] = np.concatenate(vals)
    return values


def _value_errors(sources, values, lens, mode) -> list:
    """Per item: values that are not finite, a zero scale or one whose sign differs from the
    first key's (a mirrored axis must stay mirrored), a zero quaternion."""
    out = [None] * len(sources)
    times = np.concatenate([s.times for s in sources])
    w = values.shape[1]
    f0 = np.concatenate([[0], np.cumsum(lens)[:-1]])
    bad = first_problem(~finite(values).ravel(), lens * w)
    for b in np.flatnonzero(bad >= 0).tolist():
        r, c = divmod(int(bad[b]), w)
        _, _, path, index = sources[b].table[c]
        out[b] = ChannelError(sources[b].label, f"{path}[{index}] is not finite at frame "
                              f"{times[f0[b] + r]:g}", "not_finite")
    sign = np.sign(values[:, -3:])
    odd = (sign == 0) | (sign != np.repeat(sign[f0], lens, axis=0))
    bad = first_problem(odd.ravel(), lens * 3)
    for b in np.flatnonzero(bad >= 0).tolist():
        if out[b] is None:
            r, comp = divmod(int(bad[b]), 3)
            row = f0[b] + r
            value = values[row, w - 3 + comp]
            axis = "XYZ"[comp]
            if value == 0:
                out[b] = ChannelError(sources[b].label, f"scale {axis} is 0 at frame "
                                      f"{times[row]:g}; scale must not be zero", "bad_scale")
            else:
                out[b] = ChannelError(
                    sources[b].label, f"scale {axis} changes sign at frame {times[row]:g} "
                    f"(from {values[f0[b], w - 3 + comp]:g} to {value:g}); a mirrored axis "
                    "(negative scale) must keep its sign on every key", "scale_sign")
    if mode == "QUATERNION":
        q = values[:, 3:7]
        with np.errstate(over="ignore", under="ignore"):   # the norm's square, as a sum
            norm2 = q[:, 0] * q[:, 0] + q[:, 1] * q[:, 1] + q[:, 2] * q[:, 2] + q[:, 3] * q[:, 3]
        zero = first_problem(norm2 == 0, lens)
        for b in np.flatnonzero(zero >= 0).tolist():
            if out[b] is None:
                out[b] = ChannelError(sources[b].label, "the rotation quaternion is zero at "
                                      f"frame {times[f0[b] + zero[b]]:g}", "zero_quaternion")
    return out


def _same_poses(p0, p1, s0, s1) -> np.ndarray:
    """Per item: the last key repeats the first pose (within 1e-4)."""
    ang = rotation_step(p0[:, :3, :3], p1[:, :3, :3])
    size = np.maximum(1.0, np.maximum(np.abs(p0[:, :3, 3]).max(axis=1),
                                      np.abs(p1[:, :3, 3]).max(axis=1)))
    dloc = np.abs(p0[:, :3, 3] - p1[:, :3, 3]).max(axis=1)
    dscale = np.abs(np.log(s0) - np.log(s1)).max(axis=1)
    return (ang < _CLOSE_ANGLE) & (dloc <= _CLOSE_REL * size) & (dscale < _CLOSE_REL)


def _read_mode(sources, mode, cyclic, path) -> list:
    """ItemKeys (or the ChannelError) of items of one rotation mode with key times."""
    lens = np.array([len(s.times) for s in sources], dtype=np.intp)
    starts = np.concatenate([[0], np.cumsum(lens)[:-1]]).astype(np.intp)
    values = _values(sources, starts, int(lens.sum()))
    out = _value_errors(sources, values, lens, mode)
    good = [b for b, err in enumerate(out) if err is None]
    if not good:
        return out
    if len(good) < len(sources):
        values = values[np.repeat(np.array([err is None for err in out]), lens)]
        sources = [sources[b] for b in good]
        lens = lens[good]
        starts = np.concatenate([[0], np.cumsum(lens)[:-1]]).astype(np.intp)
    # Mirrored axes: the sign of each item's first key (constant, checked above).
    signs = np.sign(values[starts, -3:])
    values[:, -3:] = np.abs(values[:, -3:])
    poses, scales, rots = values_to_rigid(values, mode)
    times = np.concatenate([s.times for s in sources])
    last = starts + lens - 1
    # Intervals: every key row but each item's last; each item has at least one.
    iv = np.ones(len(times), dtype=bool)
    iv[last] = False
    start = np.flatnonzero(iv)
    first_iv = (np.cumsum(lens - 1) - (lens - 1)).astype(np.intp)
    bounds = keyed = None
    flips = np.zeros(len(sources), dtype=np.intp)
    if path == "KEYED":
        # What Blender plays: bounds from the F-curves' control values, samples where needed.
        owner = np.repeat(np.arange(len(sources)), lens - 1)
        nr = conv.rotation_size(mode)
        rotations = []
        for s in sources:
            by_col = s.curve_of_col()
            rotations.append([by_col[3 + r] if by_col[3 + r] is not None
                              else s.static_values[3 + r] for r in range(nr)])
        lo, hi = rotation_boxes(rotations, times[start], times[start + 1], owner)
        bounds = np.split(interval_bounds(mode, lo, hi, rots[start]), first_iv[1:])
    elif mode == "QUATERNION":
        # Poses: q and -q are one pose, the short way between keys. Count the flips.
        neg = np.einsum("ij,ij->i", rots[start], rots[start + 1]) < 0
        flips = np.add.reduceat(neg.astype(np.intp), first_iv)
    elif path == "AUTO":
        keyed = keyed_paths(values, poses, rots, start, first_iv, lens, mode)
    same = _same_poses(poses[starts], poses[last], scales[starts], scales[last])
    cycles = [_cycle(s, bool(same[j]), cyclic) for j, s in enumerate(sources)]
    played = [None] * len(sources)
    if bounds is not None:
        # The played motion's samples where needed, all items of the batch at once.
        played = spin_samples(
            [(s.label, s.curve_of_col(), s.static_values, s.times,
              poses[starts[j]:last[j] + 1], cyc[0] and not cyc[2], bounds[j])
             for j, (s, cyc) in enumerate(zip(sources, cycles, strict=True))], mode)
    for j, (b, s) in enumerate(zip(good, sources, strict=True)):
        f, e = int(starts[j]), int(last[j]) + 1
        try:
            out[b] = _item_keys(
                s, poses[f:e], scales[f:e], rots[f:e], cycles[j], played=played[j],
                keyed=None if keyed is None else keyed.get(j),
                flips=int(flips[j]), sign=signs[j])
        except ChannelError as err:
            out[b] = err
    return out


# ------------------------------------------------------------------ step 4: per item


def _cycle(s: Source, same, cyclic):
    """(cyclic, period, closing key dropped) of one item: cyclic detection, the closing
    key."""
    times, action = s.times, s.action
    n = len(times)
    frame_range_cyclic = None
    if cyclic == "AUTO":
        is_cyclic = any(c.cycles for c in s.curves)
        if not is_cyclic and action is not None:
            frame_range_cyclic = bool(action.use_cyclic and action.use_frame_range)
            is_cyclic = frame_range_cyclic
    else:
        is_cyclic = cyclic == "ON"
    period = None
    closing_dropped = False
    if is_cyclic:
        if same:
            if n > 2:
                period = float(times[-1] - times[0])
                closing_dropped = True
            else:
                # One distinct pose (a propeller keyed 0 and 360 degrees): read as open, so
                # both keys are kept; the Cycles modifier keeps the result looping.
                is_cyclic = False
        else:
            span = float(times[-1] - times[0])
            period = span * n / (n - 1)
            if frame_range_cyclic is None and action is not None:
                frame_range_cyclic = bool(action.use_cyclic and action.use_frame_range)
            if frame_range_cyclic:
                rng = float(action.frame_end - action.frame_start)
                if rng > span + _TIME_EPS:
                    period = rng
    return is_cyclic, period, closing_dropped


def _item_keys(s: Source, poses, scales, rot_values, cycle, *, played, keyed, flips,
               sign) -> ItemKeys:
    """The spin samples and the NLA time map of one item. ``cycle``: its :func:`_cycle`;
    ``played``: the samples of the played motion (KEYED: an array, None or the item's
    ChannelError, else None); ``keyed``: the keyed values' path samples (AUTO, where needed,
    else None)."""
    times = s.times
    is_cyclic, period, closing_dropped = cycle
    closed_extra = is_cyclic and not closing_dropped
    samples = keyed
    if isinstance(played, ChannelError):
        raise played
    if played is not None:
        samples = played
    elif samples is not None and closed_extra:
        closing = closing_samples(poses[-1], poses[0], samples.shape[1])
        samples = np.concatenate([samples, closing[None]], axis=0)
    offset, scale = 0.0, 1.0
    if s.tweak:
        offset, scale = tweak_time_map(s.anim_data, s.label, float(times[0]),
                                       float(times[-1]))
        times = offset + scale * times
        period = None if period is None else period * scale
    if closing_dropped:
        times, poses, scales, rot_values = times[:-1], poses[:-1], scales[:-1], rot_values[:-1]
    return ItemKeys(
        item=s.item,
        label=s.label,
        times=times.copy(),
        poses=poses,
        scales=scales,
        segment_samples=samples,
        cyclic=is_cyclic,
        period=period,
        rotation_mode=s.mode,
        keyed=s.keyed(),
        rotation_values=rot_values.copy(),
        static=s.static(),
        scale_sign=sign.copy(),
        sign_flips=flips,
        drivers=s.drivers,
        time_offset=offset,
        time_scale=scale,
        closing_key=closing_dropped,
        curves=tuple(s.curves),
    )


# ---------------------------------------------------------------------------- the entry


def read_items(items, *, cyclic="AUTO", rotation_path="AUTO", sample_spins=True,
               actions=None) -> list:
    """Read the keyed transform channels of objects and pose bones, as one batch.

    Returns a list in the order of ``items``: the item's :class:`ItemKeys` or, for an item
    that cannot be read, the :class:`.items.ChannelError` of its first problem (nothing is
    raised for it; too few keys included). See :func:`read_item` for what is read.

    ``actions`` (optional, one entry per item): ``(action, slot identifier)`` to read the
    item's channels from instead of the action it plays (the slot is ignored on 4.2/4.3),
    or None for the assigned one. The static values are the item's properties either way.
    """
    if cyclic not in ("AUTO", "ON", "OFF"):
        raise ValueError(f"cyclic must be 'AUTO', 'ON' or 'OFF', not {cyclic!r}")
    if rotation_path not in ROTATION_PATHS:
        raise ValueError(f"rotation_path must be one of {', '.join(ROTATION_PATHS)}, not "
                         f"{rotation_path!r}")
    if not sample_spins:
        rotation_path = "SHORTEST"
    out: list = [None] * len(items)
    lookups: dict = {}
    live = []                          # (index, source) of the items without an error yet
    given = [None] * len(items) if actions is None else list(actions)
    if len(given) != len(items):
        raise ValueError("actions must have one entry per item")
    for i, item in enumerate(items):
        res = source_of(item, lookups, given[i])
        if isinstance(res, ChannelError):
            out[i] = res
        else:
            live.append((i, res))
    for step in (static_errors, _key_times):
        if not live:
            break
        errors = step([s for _, s in live])
        for (i, _), err in zip(live, errors, strict=True):
            out[i] = err
        live = [(i, s) for (i, s), err in zip(live, errors, strict=True) if err is None]
    by_mode: dict = {}
    for i, s in live:
        by_mode.setdefault(s.mode, []).append((i, s))
    for mode, members in by_mode.items():
        results = _read_mode([s for _, s in members], mode, cyclic, rotation_path)
        for (i, _), res in zip(members, results, strict=True):
            out[i] = res
    return out


def read_item(item, *, cyclic="AUTO", rotation_path="AUTO", sample_spins=True) -> ItemKeys:
    """Read the keyed transform channels of an object or pose bone (a batch of one).

    Key times are the union of the keyframe times of the transform F-curves (location,
    rotation in the item's rotation mode, scale). The keys are the control poses: each
    channel's value there is a key's own value where the curve has a key at that time, and
    elsewhere what ``FCurve.evaluate`` gives with the curve's value-changing modifiers
    (Noise, Generator, Built-In Function, Envelope, Stepped, Limits) muted for the call;
    those modifiers stay on the curves and act on the refined keys as they acted on these.
    Cycles modifiers keep acting (periodic input). A channel without keys contributes its
    property value. Muted F-curves count as unkeyed.

    Scale: a zero scale, or an axis whose sign differs from its first key's, is refused
    (``"bad_scale"``, ``"scale_sign"``, naming the frame); a constant negative sign (a
    mirrored prop) is kept in ``scale_sign`` and ``scales`` holds the magnitudes.

    NLA: in tweak mode the tweaked strip's action is read and ``times`` are scene frames
    (mapped through the strip; ``time_offset``, ``time_scale``); a reversed strip is refused
    (``"reversed_strip"``). Without keys in the active action but with NLA strips that key
    the item, the ChannelError (reason ``"nla_strips"``, ``err.too_few_keys``) says how to
    tweak the strip; without keys but moved by constraints or drivers (``"constrained"``,
    ``"driven"``), how to bake the motion. ``drivers`` names keyed channels that drivers
    override.

    Cyclic (``cyclic="AUTO"``): a Cycles modifier on any transform F-curve, or an action
    marked cyclic with a manual frame range. ``"ON"`` / ``"OFF"`` force it. When cyclic and
    the last key repeats the first pose (within 1e-4), that closing key is dropped and
    ``period`` is its distance from the first key. Otherwise the closing interval is taken
    to be the action's manual cyclic frame range when that is longer than the keys span,
    else one mean key spacing: ``period = (t_last - t_first) * n / (n - 1)``. A cycle of a
    single distinct pose (two keys, the second repeating the first, e.g. a propeller keyed 0
    and 360 degrees) is read as open (``cyclic=False``): both keys are kept and the curves'
    Cycles modifiers keep the refined motion looping.

    Rotation path (``segment_samples``, (intervals, m, 4, 4) rigid poses along each key
    interval, ends included, or None; ``sample_spins=False`` is ``"SHORTEST"``):

    - ``"AUTO"``: quaternion keys are poses (no samples; ``sign_flips`` counts the keys whose
      quaternion has a negative dot product with the previous key's). Euler and axis-angle
      keys follow their keyed values: where the values of an interval may turn by 0.9 pi or
      more, every interval is sampled along the straight line between its keys' channel
      values (numpy only), m samples with at most pi/2 between consecutive ones.
    - ``"KEYED"``: what Blender plays, in every mode: for every interval (including the
      closing one when cyclic) whose played rotation cannot be proven below 0.9 pi from the
      F-curve control values (Bezier convex hull), the F-curves are evaluated at m points;
      intervals below the bound are sampled too (the array is rectangular). m is at least
      16 and grows until consecutive samples are at most pi/4 apart.
    - ``"SHORTEST"``: no samples; the short way between consecutive keys (flips counted).

    Raises :class:`.items.ChannelError` (naming the item) for NaN/inf keys or values, zero
    scale or a scale changing sign, zero quaternions, linked or non-editable data; with
    reason ``"too_few_keys"`` (``err.too_few_keys``) when there are fewer than two distinct
    key times.
    """
    result = read_items([item], cyclic=cyclic, rotation_path=rotation_path,
                        sample_spins=sample_spins)[0]
    if isinstance(result, ChannelError):
        raise result
    return result
