"""(times, poses, scales) -> F-curves: writing dense keys back, as one batch.

:func:`write_items` writes many items; :func:`write_item` is a batch of one. Planning comes
first and changes nothing: the shapes of every item's output, then masks over all rows of
all items (values not finite, key times not increasing, scale not positive), then, per
rotation mode, one vectorized conversion of every item's rotations to channel values
(:mod:`.rotations`: Euler and axis-angle continuous from the first key's values, so spins
keep growing; quaternions sign-continuous with the sign of the first key). An item with a
problem gets the :class:`.items.ChannelError` of its first problem; when any item has one,
the first is raised and nothing is written. The plan of an item is a :class:`ChannelWrites`: the
(frame, value) pairs of each keyed channel, float32, ready for ``foreach_set``.

Writing is per F-curve (:func:`.keyframes.write_keys`; the F-curves of one write as one
batch, :func:`.keyframes.write_many`): ``keyframe_points.clear``, ``add``, ``foreach_set``
of the keys (LINEAR; key types kept at the F-curve's own key times, ``GENERATED``
elsewhere) and ``update()``; with a span only the keys inside it are replaced. F-curves
are created when missing, and so are the action and, on 4.4+, the slot (:mod:`.compat`).
Only keyed components are written, and of those not the static ones (an F-curve whose keys
are all equal and whose new values equal them keeps its keys); other F-curves, modifiers,
drivers and NLA tracks are kept.

Interpolation ``"LINEAR"`` (the default) or ``"BEZIER"``: Bezier keys get FREE handles on
the tangent of the refined motion, estimated from the written channel values themselves
(:mod:`liesub_addon.core.tangents`), so the played curve is C1 across keys and follows the
refined motion closely between them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...core import tangents
from .. import compat
from ..items import ChannelError, check_editable, first_problem, paths, rotation_path
from ..read.curves import KEY_GAP
from ..read.keys import ItemKeys
from .keyframes import KEYFRAME, write_many
from .rotations import STEP_ANGLE, continuous_rotations, rotation_reference, spin_rotations

__all__ = ["ChannelWrites", "plan_writes", "write_item", "write_items"]


@dataclass(slots=True, eq=False)
class ChannelWrites:
    """What to write for one item: key times and, per keyed channel, its keys."""

    keys: ItemKeys
    times: np.ndarray        # (m,) key times
    channels: list           # [(data_path, index)] of the keyed components
    cos: list                # per channel (2 m,) float32: frame, value of each key
    group: str               # F-curve group name for new F-curves
    close: bool              # keys closer than KEY_GAP: no FCurve.update()
    span: tuple | None = None  # (first, last): only the keys in it are replaced
    handles: list | None = None  # BEZIER: per channel (left, right), each (2 m,) float32


# ---------------------------------------------------------------------------- planning


def _item_channels(keys: ItemKeys, nr: int):
    """[(data_path, index)], value columns (location 0-2, rotation 3.., scale after) and
    the F-curve group of the keyed components of an item."""
    _, prefix, group = paths(keys.item)
    chans, cols = [], []
    col = 0
    for kind, path in (("location", "location"),
                       ("rotation", rotation_path(keys.rotation_mode)), ("scale", "scale")):
        size = nr if kind == "rotation" else 3
        flags = keys.keyed.get(kind, ())
        for comp in range(size):
            if comp < len(flags) and flags[comp]:
                chans.append((prefix + path, comp))
                cols.append(col + comp)
        col += size
    return chans, cols, group


def _channel_writes(entries, t, p, s, rot, mode, bezier=False) -> list:
    """ChannelWrites of items of one rotation mode from their arrays one after the other.

    ``entries`` [(keys, times, poses, scales, span)]; ``t`` (T,), ``p`` (T, 4, 4), ``s``
    (T, 3), ``rot`` (T, nr) their times (scene frames), poses, scales (magnitudes) and
    rotation channel values (``mode``). The (frame, value) pairs of every channel are made
    in one float32 array; each F-curve's keys are a contiguous piece of it, and so are its
    handles with ``bezier``. Frames go back to the action's own (``ItemKeys.time_offset``,
    ``time_scale``: NLA tweak mode), scales get the item's ``scale_sign``.
    """
    nr = rot.shape[1]
    total = len(t)
    lens = [len(e[1]) for e in entries]
    # Keys go to the action's own frames (NLA tweak mode: back through the strip), and a
    # mirrored scale axis gets its sign back.
    offset = np.repeat([e[0].time_offset for e in entries], lens)
    tscale = np.repeat([e[0].time_scale for e in entries], lens)
    sign = np.repeat(np.stack([e[0].scale_sign for e in entries]), lens, axis=0)
    co = np.empty((6 + nr, total, 2), dtype=np.float32)
    co[:, :, 0] = (t - offset) / tscale
    # The channel values straight into the keys (no joined copy of them first).
    co[0:3, :, 1] = p[:, :3, 3].T
    co[3:3 + nr, :, 1] = rot.T
    co[3 + nr:, :, 1] = (s * sign).T
    values = None
    if bezier:
        values = np.concatenate([p[:, :3, 3], rot, s * sign], axis=1)
    first = np.concatenate([[0], np.cumsum(lens)[:-1]]).astype(np.intp)
    hl = hr = None
    if bezier:
        hl, hr = _bezier_handles(entries, t, values, lens, first, mode)
        for h in (hl, hr):               # handle frames in the action's time too
            h[:, :, 0] = (h[:, :, 0] - offset) / tscale
    # Smallest key spacing of each item (as stored, float32).
    step = np.full(total, np.inf, dtype=np.float32)
    step[:-1] = np.diff(co[0, :, 0])
    step[first[1:] - 1] = np.inf
    smallest = np.minimum.reduceat(step, first)
    out = []
    for (keys, times, _, _, span), f, m, gap in zip(entries, first.tolist(), lens,
                                                    smallest.tolist(), strict=True):
        chans, cols, group = _item_channels(keys, nr)
        cos = [co[c, f:f + m].reshape(-1) for c in cols]
        handles = None if hl is None else [
            (hl[c, f:f + m].reshape(-1), hr[c, f:f + m].reshape(-1)) for c in cols]
        out.append(ChannelWrites(keys, times, chans, cos, group, gap < KEY_GAP, span,
                                 handles))
    return out


def _shape_error(keys, times, poses, scales):
    """(times, poses, scales) as float64 arrays, or the ChannelError of their shapes."""
    times = np.asarray(times, dtype=np.float64)
    poses = np.asarray(poses, dtype=np.float64)
    scales = np.asarray(scales, dtype=np.float64)
    m = len(times)
    if times.ndim != 1 or poses.shape != (m, 4, 4) or scales.shape != (m, 3):
        return ChannelError(
            keys.label, f"refined data has inconsistent shapes: times {times.shape}, poses "
            f"{poses.shape}, scales {scales.shape}", "bad_shape")
    if m == 0:
        return ChannelError(keys.label, "no refined keys to write", "no_keys")
    return times, poses, scales


def plan_writes(entries, interpolation: str = "LINEAR") -> list:
    """ChannelWrites of every (keys, times, poses, scales[, span[, differences]]) entry, or
    its ChannelError. ``span`` (first, last) or None: the keys in it are replaced, the
    others kept (the refined keys then cover that span). ``differences`` (optional, (m - 1,
    dof) or (m, dof), rotation first): the refined poses' difference vectors; where a step
    turns by more than a quarter turn the rotation channels follow it (spins).
    ``interpolation="BEZIER"``: the plans carry the keys' handles too.

    Checks, in this order, the first problem of each item: shapes, values not finite, key
    times not strictly increasing, scale not positive, rotation channel values not finite.
    Nothing in Blender is changed.
    """
    bezier = _check_interpolation(interpolation)
    out: list = [None] * len(entries)
    arrays = []                            # (index, keys, times, poses, scales, span)
    for i, entry in enumerate(entries):
        keys, times, poses, scales = entry[:4]
        span = entry[4] if len(entry) > 4 else None
        diffs = entry[5] if len(entry) > 5 else None
        res = _shape_error(keys, times, poses, scales)
        if isinstance(res, ChannelError):
            out[i] = res
        else:
            arrays.append((i, keys, *res, span, diffs))
    if not arrays:
        return out
    lens = np.array([len(a[2]) for a in arrays], dtype=np.intp)
    first = np.concatenate([[0], np.cumsum(lens)[:-1]]).astype(np.intp)
    t = np.concatenate([a[2] for a in arrays])
    p = np.concatenate([a[3] for a in arrays])
    s = np.concatenate([a[4] for a in arrays])
    step = np.empty(len(t))
    step[1:] = np.diff(t)
    step[first] = 1.0                             # an item's first key: no step
    checks = (
        (~(np.isfinite(t) & _rows_finite(p.reshape(len(p), 16)) & _rows_finite(s)),
         "refined keys contain values that are not finite", "not_finite"),
        (step <= 0, "refined key times are not strictly increasing", "not_increasing"),
        ((s[:, 0] <= 0) | (s[:, 1] <= 0) | (s[:, 2] <= 0), "refined scale is not positive",
         "bad_scale"),
    )
    ok = np.ones(len(arrays), dtype=bool)
    for mask, message, reason in checks:
        bad = (first_problem(mask, lens) >= 0) & ok
        for b in np.flatnonzero(bad).tolist():
            out[arrays[b][0]] = ChannelError(arrays[b][1].label, message, reason)
        ok &= ~bad
    by_mode: dict = {}
    for b in np.flatnonzero(ok).tolist():
        by_mode.setdefault(arrays[b][1].rotation_mode, []).append(b)
    for mode, members in by_mode.items():
        if len(members) == len(arrays):     # every row, in order: views, not copies
            rows = slice(None)
        else:
            rows = np.concatenate([np.arange(first[b], first[b] + lens[b]) for b in members])
        m_lens = lens[members]
        refs = [rotation_reference(arrays[b][1], arrays[b][5]) for b in members]
        rot = continuous_rotations(mode, p[rows, :3, :3], m_lens, refs)
        m_first = np.concatenate([[0], np.cumsum(m_lens)[:-1]])
        spins = []                      # (j, steps) of the items whose steps need it
        for j, b in enumerate(members):
            diffs, m = arrays[b][6], int(m_lens[j])
            if diffs is None or m < 2:
                continue
            steps = np.asarray(diffs, dtype=np.float64)[:m - 1, :3]
            if (steps.shape == (m - 1, 3) and np.isfinite(steps).all()
                    and np.einsum("ij,ij->i", steps, steps).max() > STEP_ANGLE ** 2):
                spins.append((j, steps))
        if spins:
            spans = [(int(m_first[j]), int(m_lens[j])) for j, _ in spins]
            pm = p[rows]
            values = spin_rotations(
                mode, [(pm[f:f + m, :3, :3], st) for (f, m), (_, st) in
                       zip(spans, spins, strict=True)], [refs[j] for j, _ in spins])
            for (f, m), v in zip(spans, values, strict=True):
                rot[f:f + m] = v
        bad = first_problem(~_rows_finite(rot), m_lens) >= 0
        # A non-finite item may carry into the next ones through the joined conversion:
        # the items it flags are converted again alone.
        keep = np.ones(len(members), dtype=bool)
        for j in np.flatnonzero(bad).tolist():
            f, m = int(m_first[j]), int(m_lens[j])
            rot[f:f + m] = continuous_rotations(mode, p[rows][f:f + m, :3, :3], [m],
                                                 [refs[j]])
            if not np.isfinite(rot[f:f + m]).all():
                b = members[j]
                out[arrays[b][0]] = ChannelError(arrays[b][1].label,
                                                 "refined rotation is not finite", "not_finite")
                keep[j] = False
        if not keep.all():
            if isinstance(rows, slice):
                rows = np.arange(len(t))
            rows_kept = np.repeat(keep, m_lens)
            rows, rot = rows[rows_kept], rot[rows_kept]
            members = [b for b, k in zip(members, keep.tolist(), strict=True) if k]
        writes = _channel_writes([arrays[b][1:6] for b in members], t[rows], p[rows], s[rows],
                                 rot, mode, bezier)
        for b, w in zip(members, writes, strict=True):
            out[arrays[b][0]] = w
    return out


_ALL_TRUE = np.frombuffer(np.ones(8, dtype=bool).tobytes(), dtype=np.uint64)[0]


def _rows_finite(x) -> np.ndarray:
    """Per row of ``x`` (n, w): every value finite. A reduction over a short last axis is
    many times slower than elementwise passes: rows of a multiple of 8 values are read as
    8 flags at a time (one uint64 each), other widths column by column."""
    if x.shape[1] % 8 == 0:
        flags = np.ascontiguousarray(np.isfinite(x)).view(np.uint64)
        out = flags[:, 0] == _ALL_TRUE
        for c in range(1, flags.shape[1]):
            out &= flags[:, c] == _ALL_TRUE
        return out
    out = np.isfinite(x[:, 0])
    for c in range(1, x.shape[1]):
        out &= np.isfinite(x[:, c])
    return out


# ----------------------------------------------------------------------------- writing


def _backup(action, backups):
    key = action.session_uid
    if backups is not None and key in backups:
        return backups[key]
    copy = action.copy()
    copy.name = f"{action.name}.liesub_orig"
    copy.use_fake_user = True
    if backups is not None:
        backups[key] = copy
    return copy


def _write(writes, keep_original, backups, counts=None, destination=None,
           key_type=None) -> int:
    """Write checked plans: the F-curves of every plan found (or created) first, then all
    their keys as one batch (:func:`.keyframes.write_many`). ``counts`` (a list): the keys
    written of each plan are appended to it. ``key_type``: see :func:`.keyframes.write_keys`."""
    targets: dict = {}          # id_data pointer -> (fcurves, channelbag, {(path, index): fc})
    jobs = []                   # (fc, co, span, close, handles) of every channel written
    per_plan = []               # the number of jobs of each plan
    for w in writes:
        if not w.channels:
            per_plan.append(0)
            continue
        id_data = w.keys.item.id_data
        ad = id_data.animation_data
        if keep_original and ad is not None and ad.action is not None:
            _backup(ad.action, backups)
        tid = id_data.as_pointer()
        target = targets.get(tid)
        if target is None:
            if destination is None:
                fcurves, bag = compat.ensure_fcurves(id_data)
            else:
                fcurves, bag = destination(id_data)
            target = (fcurves, bag, {(fc.data_path, fc.array_index): fc for fc in fcurves})
            targets[tid] = target
        fcurves, bag, by_path = target
        # Keys closer than 0.01 frame would be merged by FCurve.update(): then it is not
        # called (the keys are sorted already) and the handles are put on the keys.
        handles = w.handles or [None] * len(w.channels)
        for (path, index), co, hs in zip(w.channels, w.cos, handles, strict=True):
            fc = by_path.get((path, index))
            if fc is None:
                fc = by_path[(path, index)] = compat.new_fcurve(fcurves, bag, path, index,
                                                                w.group)
            # keyframe_points.add gives AUTO_CLAMPED handles (whatever the preferences say)
            # and tags the animation for re-evaluation; update() places the handles, which
            # LINEAR playback does not use but the editors and a later switch to Bezier do.
            jobs.append((fc, co, w.span, w.close, hs))
        per_plan.append(len(w.channels))
    written = write_many(jobs, key_type)
    if counts is not None:
        ends = np.cumsum(per_plan)
        counts.extend(sum(written[e - k:e]) for e, k in zip(ends.tolist(), per_plan,
                                                          strict=True))
    return sum(written)


def _check_item_editable(keys: ItemKeys):
    ad = keys.item.id_data.animation_data
    check_editable(keys.item, keys.label, ad.action if ad is not None else None)


def write_item(keys: ItemKeys, times, poses, scales, *, keep_original=True,
               backups: dict | None = None, interpolation: str = "LINEAR") -> int:
    """Write dense keys for the keyed components of one item; returns the keys written.

    ``times`` (m,), ``poses`` (m, 4, 4) rigid, ``scales`` (m, 3). Only the components that
    ``keys.keyed`` marks as keyed are written (their F-curves' keys are replaced; their
    modifiers, e.g. Cycles, are kept; F-curves are created when missing, and so are the
    action and, on 4.4+, the slot). Rotation is written in ``keys.rotation_mode``: Euler
    and axis-angle continuous starting nearest to the first key's channel values (spins keep
    growing), quaternions sign-continuous with the sign of the first key. Interpolation is
    LINEAR, keys are set in bulk (``foreach_set``). Everything is checked before anything is
    changed: first that the item is editable, then its output.

    ``keep_original``: the item's action is first copied, as "<action>.liesub_orig" with a
    fake user, so the original keys are kept. ``backups`` (optional dict, shared across the
    items of one run): an action already copied in this run is not copied again, so items
    that share an action (pose bones of one armature, objects on slots of one action) get
    one copy holding the original keys of all of them.
    """
    _check_item_editable(keys)
    _check_interpolation(interpolation)
    plan = plan_writes([(keys, times, poses, scales)], interpolation)[0]
    if isinstance(plan, ChannelError):
        raise plan
    return _write([plan], keep_original, backups)


def write_items(entries, *, keep_original=True, counts=None, destination=None,
                interpolation: str = "LINEAR", controls: bool = False) -> int:
    """Write several items: ``entries`` is an iterable of (keys, times, poses, scales) or
    (keys, times, poses, scales, span[, differences]) (see :func:`plan_writes`).

    All outputs are checked first (the first item with a problem raises its
    :class:`.items.ChannelError`), then every item's data is checked to be editable, so
    nothing is written when one is bad; each action is copied at most once. Returns the
    total number of keys written; ``counts`` (a list) gets the keys written of each entry.

    ``destination`` (optional): ``destination(id_data) -> (fcurves, channelbag_or_None)``
    gives the F-curve collection to write an owner ID's channels into (e.g. an action that
    is not the assigned one, :func:`.compat.action_fcurves`), instead of the F-curves of
    the action it plays (created when missing). ``interpolation``: as for
    :func:`write_item`. ``controls``: the keys are control poses (fitted to dense keys):
    every written channel gets exactly these keys, of type Keyframe (static channels too).
    """
    plans = plan_writes(list(entries), interpolation)
    for plan in plans:
        if isinstance(plan, ChannelError):
            raise plan
    for plan in plans:
        _check_item_editable(plan.keys)
    return _write(plans, keep_original, {}, counts, destination,
                  KEYFRAME if controls else None)


# ------------------------------------------------------- interpolation and handles

INTERPOLATIONS = ("LINEAR", "BEZIER")


def _check_interpolation(interpolation: str) -> bool:
    """True for ``"BEZIER"``, False for ``"LINEAR"``; anything else is a ValueError."""
    if interpolation not in INTERPOLATIONS:
        raise ValueError(f"interpolation must be one of {INTERPOLATIONS}, got "
                         f"{interpolation!r}")
    return interpolation == "BEZIER"


def _bezier_handles(entries, t, values, lens, first, mode):
    """Handles of every key of items of one rotation mode, as two float32 arrays
    ``(channels, T, 2)`` laid out as the keys' ``co`` (see :func:`_channel_writes`).

    ``values (T, channels)`` are the written channel values (location, rotation channels,
    scale). The tangents are :func:`liesub_addon.core.tangents.key_slopes` of each item's
    sequence; an item refined as periodic whose last key closes the cycle (one period after
    the first) is periodic there too, continued past the seam by
    :func:`~liesub_addon.core.tangents.seam_signs` (a quaternion closing with the other
    sign, a spin that has grown by whole turns).
    """
    keys = [e[0] for e in entries]
    lens = np.asarray(lens, dtype=np.intp)
    last = first + lens - 1
    period = np.array([k.period if k.cyclic and k.period else np.nan for k in keys])
    span = t[last] - t[first]
    closed = np.abs(span - period) <= 1e-6 * np.maximum(1.0, np.abs(span))
    signs = np.ones((len(keys), values.shape[1]))
    if np.any(closed):
        rot = slice(3, values.shape[1] - 3)
        signs[closed, rot] = tangents.seam_signs(mode, values[first[closed], rot],
                                                 values[last[closed], rot])
    left, right = tangents.bezier_handles(t, values, lens, closed, signs)
    return (np.ascontiguousarray(left.transpose(1, 0, 2), dtype=np.float32),
            np.ascontiguousarray(right.transpose(1, 0, 2), dtype=np.float32))
