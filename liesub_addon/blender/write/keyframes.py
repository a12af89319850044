"""The keys of one F-curve, rewritten in bulk: key types kept, a frame span spliced in.

A static F-curve (keys all equal, e.g. scale keyed at 1 by the I key) whose new values are
that value again is left as it is (:func:`is_static`).

:func:`write_keys` replaces an F-curve's keys with new LINEAR keys. Keys at the times of the
F-curve's own keys (within :data:`TIME_TOL`) keep their key type (KEYFRAME, BREAKDOWN,
EXTREME, JITTER, MOVING_HOLD); the other keys are ``GENERATED``, so the keyed controls and
the refined keys can be told apart in the Dope Sheet.

With a span ``(first, last)`` only the keys inside it are replaced: the keys before and
after it are kept with every property (value, handles and their types, interpolation,
easing, key type, selection), and the new keys at ``first`` and ``last`` take the values
and properties of the F-curve's own keys there, when it has them; only the interpolation
of the key at ``first`` becomes LINEAR (it leads into the new keys). Everything is set with
``foreach_get`` / ``foreach_set``, no Python loop per key.

:func:`write_many` writes many F-curves as one batch: the old keys of every F-curve are
read first (two ``foreach_get`` each), the static channels and the key types of all of them
come from one pass of numpy calls, and only ``clear`` / ``add`` / ``foreach_set`` /
``update()`` are left per F-curve. It gives exactly what :func:`write_keys` gives curve by
curve (an F-curve written twice in one batch, a span over existing keys or keys out of time
order take the one-curve path).
"""

from __future__ import annotations

import bpy
import numpy as np

from ..read.segments import BEZIER, LINEAR

__all__ = ["ENUM", "GENERATED", "KEYFRAME", "STATIC_TOL", "TIME_TOL", "is_static", "key_types",
           "write_keys", "write_many"]

_PROPS = bpy.types.Keyframe.bl_rna.properties
#: The key type of inserted keys (Blender 4.2+).
GENERATED = _PROPS["type"].enum_items["GENERATED"].value
KEYFRAME = _PROPS["type"].enum_items["KEYFRAME"].value
#: The handle type of Bezier keys: FCurve.update() leaves FREE handles where they are.
FREE = _PROPS["handle_left_type"].enum_items["FREE"].value

#: The buffer type of the keys' enum properties (key type, interpolation, easing, handle
#: types): Blender stores them as bytes and copies a buffer of bytes in bulk, while an int32
#: buffer goes value by value, several times slower on long F-curves.
ENUM = np.uint8

#: Relative tolerance of "the new values equal the static keys" (float32 keys).
STATIC_TOL = 1e-6

#: A new key within this many frames of one of the F-curve's keys is at its time.
TIME_TOL = 1e-4

# Keyframe properties kept on the keys outside a span: (name, values per key, dtype).
_KEPT = (
    ("co", 2, np.float32), ("handle_left", 2, np.float32), ("handle_right", 2, np.float32),
    ("interpolation", 1, ENUM), ("easing", 1, ENUM),
    ("handle_left_type", 1, ENUM), ("handle_right_type", 1, ENUM),
    ("type", 1, ENUM), ("back", 1, np.float32), ("amplitude", 1, np.float32),
    ("period", 1, np.float32), ("select_control_point", 1, bool),
    ("select_left_handle", 1, bool), ("select_right_handle", 1, bool),
)


def _get(kp, n, names) -> dict:
    out = {}
    for name, width, dtype in _KEPT:
        if name in names:
            a = np.empty(n * width, dtype=dtype)
            kp.foreach_get(name, a)
            out[name] = a.reshape(n, width) if width > 1 else a
    return out


def _matches(old_t, new_t):
    """For each new time, the index of the old key at that time (within TIME_TOL), or -1.

    An F-curve's keys are at least 0.01 frame apart (Blender merges closer ones), far more
    than 2 TIME_TOL, so the first old key at or after ``t - TIME_TOL`` is the only one that
    can be within TIME_TOL of ``t``."""
    n = len(old_t)
    if n == 0:
        return np.full(len(new_t), -1, dtype=np.intp)
    i = np.minimum(np.searchsorted(old_t, new_t - TIME_TOL), n - 1)
    return np.where(np.abs(old_t[i] - new_t) <= TIME_TOL, i, -1)


def is_static(old_values, new_values) -> bool:
    """A static channel: the F-curve's keys are all equal and the new values stay within
    :data:`STATIC_TOL` (times max(1, |value|)) of them; its keys are then kept."""
    v = old_values[0]
    if not np.all(old_values == v):
        return False
    tol = STATIC_TOL * max(1.0, abs(float(v)))
    return bool(np.all(np.abs(new_values.astype(np.float64) - float(v)) <= tol))


def key_types(old_t, old_types, new_t, matches=None) -> np.ndarray:
    """The key type of each new key: the old key's at its time, else GENERATED
    (``matches``: :func:`_matches` of the times, when known)."""
    j = _matches(old_t, new_t) if matches is None else matches
    return np.where(j >= 0, old_types[np.maximum(j, 0)], GENERATED).astype(np.int32)


def write_keys(fc, co, span=None, close=False, handles=None, key_type=None) -> int:
    """Write ``co`` ((2 m,) float32: frame, value of each key) to the F-curve ``fc``.

    ``span`` None: every key is replaced. ``(first, last)``: only the keys with
    ``first <= t <= last`` (see the module docstring); ``co`` covers that span. ``close``:
    keys closer than Blender's merge threshold, so ``FCurve.update()`` is not called and
    the new keys' handles are put on the keys. ``handles`` None: LINEAR keys; ``(left,
    right)`` ((2 m,) float32 each): BEZIER keys with FREE handles there (which update()
    keeps). ``key_type`` (a key type value, e.g. of ``"KEYFRAME"``): every key is new and of
    that type (fitted control keys), a static channel's keys too. Returns the number of keys
    written.
    """
    kp = fc.keyframe_points
    n_old = len(kp)
    new = co.reshape(-1, 2)
    m = len(new)
    names = {"co", "type"} if span is None else {name for name, _, _ in _KEPT}
    old = _get(kp, n_old, names) if n_old else None
    if key_type is not None:
        old = None
    elif old is not None and is_static(old["co"][:, 1], new[:, 1]):
        return 0
    old_t = old["co"][:, 0].astype(np.float64) if old else np.zeros(0)
    new_t = new[:, 0].astype(np.float64)
    j = _matches(old_t, new_t)
    types = (key_types(old_t, old["type"], new_t, j) if old
             else np.full(m, GENERATED if key_type is None else key_type)).astype(ENUM)
    if span is None or not n_old:
        ipo = np.full(m, LINEAR if handles is None else BEZIER, dtype=ENUM)
        _set_new(fc, kp, co, types, ipo, close, handles, np.full(m, FREE, dtype=ENUM))
        return m
    lo, hi = span
    before = np.flatnonzero(old_t < lo - TIME_TOL)
    after = np.flatnonzero(old_t > hi + TIME_TOL)
    nb, total = len(before), len(before) + m + len(after)
    kp.clear()
    kp.add(total)
    rows_new = np.arange(nb, nb + m)
    fresh = _get(kp, total, names)                 # what new keys get by default
    # Rows taken from an old key: the kept ones, and the span's ends where the curve has
    # a key (their values stay exactly; the first one leads into LINEAR keys).
    src = np.full(total, -1, dtype=np.intp)
    src[:nb] = before
    src[nb + m:] = after
    ends = [k for k in (0, m - 1) if j[k] >= 0]
    for k in ends:
        src[nb + k] = j[k]
    taken = src >= 0
    bezier = handles is not None
    for name, arr in fresh.items():
        if name == "co":
            arr[rows_new] = new
        elif name == "interpolation":
            arr[rows_new] = BEZIER if bezier else LINEAR
        elif name == "type":
            arr[rows_new] = types
        elif bezier and name in ("handle_left_type", "handle_right_type"):
            arr[rows_new] = FREE
        elif bezier and name in ("handle_left", "handle_right"):
            arr[rows_new] = handles[name == "handle_right"].reshape(-1, 2)
        arr[taken] = old[name][src[taken]]
    if m and j[0] >= 0:
        fresh["interpolation"][nb] = LINEAR
    for name, arr in fresh.items():
        kp.foreach_set(name, arr.reshape(-1))
    if close:
        hl, hr = fresh["handle_left"], fresh["handle_right"]
        hl[rows_new] = new if not bezier else handles[0].reshape(-1, 2)
        hr[rows_new] = new if not bezier else handles[1].reshape(-1, 2)
        hl[taken] = old["handle_left"][src[taken]]
        hr[taken] = old["handle_right"][src[taken]]
        kp.foreach_set("handle_left", hl.reshape(-1))
        kp.foreach_set("handle_right", hr.reshape(-1))
        return m
    fc.update()
    # update() places every handle; the kept keys get theirs back, so the motion outside
    # the span stays exactly as it was.
    placed = _get(kp, total, {"handle_left", "handle_right"})
    for name in ("handle_left", "handle_right"):
        arr = placed[name]
        arr[taken] = old[name][src[taken]]
        kp.foreach_set(name, arr.reshape(-1))
    return m


def _set_new(fc, kp, co, types, ipo, close, handles, free) -> None:
    """A whole F-curve's new keys (the ``span is None`` path of :func:`write_keys`)."""
    m = len(types)
    kp.clear()
    kp.add(m)
    kp.foreach_set("co", co)
    kp.foreach_set("type", types)
    kp.foreach_set("interpolation", ipo)
    if handles is None:
        if close:
            kp.foreach_set("handle_left", co)
            kp.foreach_set("handle_right", co)
    else:
        kp.foreach_set("handle_left_type", free)
        kp.foreach_set("handle_right_type", free)
        kp.foreach_set("handle_left", handles[0])
        kp.foreach_set("handle_right", handles[1])
    if not close:
        fc.update()


def _same_as_previous(t, lens) -> np.ndarray:
    """Per segment of ``t`` (lengths ``lens``, laid end to end): the same length and the
    same values (``==``) as the segment before it. Consecutive segments of one length are
    compared as the rows of one block."""
    k = len(lens)
    same = np.zeros(k, dtype=bool)
    if k < 2:
        return same
    starts = _segments(lens)
    bounds = [0, *(np.flatnonzero(np.diff(lens)) + 1).tolist(), k]
    for a, b in zip(bounds[:-1], bounds[1:], strict=False):
        width = int(lens[a])
        if b - a < 2:
            continue
        block = t[starts[a]:starts[a] + (b - a) * width].reshape(b - a, width)
        same[a + 1:b] = (block[1:] == block[:-1]).all(axis=1)
    return same


def _segments(lens) -> np.ndarray:
    """The start of each segment of lengths ``lens`` laid end to end."""
    return (np.cumsum(lens) - lens).astype(np.intp)


def write_many(jobs, key_type=None) -> list:
    """:func:`write_keys` for every ``(fc, co, span, close, handles)`` of ``jobs``, in
    order; returns the keys written of each. ``key_type`` (fitted control keys): every
    key new and of that type, F-curve by F-curve.

    The F-curves whose keys are all replaced are done as one batch (see the module
    docstring): their old keys are read into one buffer, :func:`is_static` and
    :func:`key_types` are evaluated for all of them at once (the same float32 keys, the same
    tolerances), and each F-curve then gets ``clear``, ``add``, its ``foreach_set`` calls
    and ``update()``.
    """
    jobs = list(jobs)
    if key_type is not None:
        return [write_keys(*job, key_type=key_type) for job in jobs]
    counts = [0] * len(jobs)
    if not jobs:
        return counts
    kps = [fc.keyframe_points for fc, *_ in jobs]
    n_old = np.array([len(kp) for kp in kps], dtype=np.intp)
    n_new = np.array([len(job[1]) // 2 for job in jobs], dtype=np.intp)
    ptrs = [fc.as_pointer() for fc, *_ in jobs]
    batched = np.array([job[2] is None or not n for job, n in zip(jobs, n_old.tolist(),
                                                                    strict=True)], dtype=bool)
    batched &= n_new > 0
    if len(set(ptrs)) < len(ptrs):
        batched[:] = False          # one F-curve twice: each write must see the one before
    fast = np.flatnonzero(batched)
    # The old keys of the batched F-curves, one foreach_get of "co" and "type" each.
    lo, ln = n_old[fast], n_new[fast]
    o_start, n_start = _segments(lo), _segments(ln)
    old_co = np.empty(2 * int(lo.sum()), dtype=np.float32)
    old_type = np.empty(int(lo.sum()), dtype=ENUM)
    for b, s, k in zip(fast.tolist(), o_start.tolist(), lo.tolist(), strict=True):
        if k:
            kps[b].foreach_get("co", old_co[2 * s:2 * (s + k)])
            kps[b].foreach_get("type", old_type[s:s + k])
    new = (np.concatenate([jobs[b][1] for b in fast.tolist()]) if len(fast)
           else np.zeros(0, dtype=np.float32)).reshape(-1, 2)
    old_t = old_co[0::2].astype(np.float64)
    old_v = old_co[1::2]
    new_t = new[:, 0].astype(np.float64)
    owner_old = np.repeat(np.arange(len(fast)), lo)
    owner_new = np.repeat(np.arange(len(fast)), ln)
    has_old = lo > 0
    # Keys out of time order (a script's co without update()) or not finite: the one-curve
    # path.
    step = np.diff(old_t)
    unsorted = np.zeros(len(fast), dtype=bool)
    unsorted[owner_old[~np.isfinite(old_t)]] = True
    if len(step):
        down = np.flatnonzero(~(step >= 0) & (owner_old[1:] == owner_old[:-1]))
        unsorted[owner_old[down]] = True
    # Static: every old key equal to the first, every new value within STATIC_TOL of it.
    first_v = old_v[np.minimum(o_start, max(len(old_v) - 1, 0))] if len(old_v) else \
        np.zeros(len(fast), dtype=np.float32)
    static = has_old.copy()
    if len(old_v):
        unequal = np.bincount(owner_old[old_v != first_v[owner_old]], minlength=len(fast))
        static &= unequal == 0
    if static.any():
        rows = np.flatnonzero(static[owner_new])       # the new keys of the candidates
        v = first_v.astype(np.float64)
        tol = STATIC_TOL * np.maximum(1.0, np.abs(v))
        who = owner_new[rows]
        far = ~(np.abs(new[rows, 1].astype(np.float64) - v[who]) <= tol[who])
        static &= np.bincount(who[far], minlength=len(fast)) == 0
    # Key types: the old key at each new key's time (_matches), else GENERATED. The
    # F-curves of one item (often of many) share their old and their new key times:
    # _matches runs once for each run of F-curves with the same times, and every F-curve
    # of the run takes the types of its own old keys at the indices it found.
    same = _same_as_previous(old_t, lo) & _same_as_previous(new_t, ln)
    types = np.empty(len(new_t), dtype=ENUM)
    leaders = np.flatnonzero(~same)
    ends = np.append(leaders[1:], len(fast))[:len(leaders)]
    for g, e in zip(leaders.tolist(), ends.tolist(), strict=True):
        a, b, m = int(o_start[g]), int(n_start[g]), int(ln[g])
        j = _matches(old_t[a:a + lo[g]], new_t[b:b + m])
        # The run's F-curves: the same key counts, one after the other; each its own types.
        at = o_start[g:e, None] + np.maximum(j, 0)[None, :]
        if not lo[g]:
            at[:] = 0
        own = old_type[at] if len(old_type) else np.zeros(at.shape, dtype=ENUM)
        types[b:b + (e - g) * m] = np.where(j >= 0, own, GENERATED).ravel()
    width = int(n_new.max()) if len(n_new) else 0
    linear = np.full(width, LINEAR, dtype=ENUM)
    bezier = np.full(width, BEZIER, dtype=ENUM)
    free = np.full(width, FREE, dtype=ENUM)
    done = dict(zip(fast.tolist(), range(len(fast)), strict=True))
    for b, (fc, co, span, close, handles) in enumerate(jobs):
        f = done.get(b)
        if f is None or unsorted[f]:
            counts[b] = write_keys(fc, co, span, close, handles)
            continue
        if static[f]:
            continue
        m = int(ln[f])
        s = int(n_start[f])
        _set_new(fc, kps[b], co, types[s:s + m], (linear if handles is None else bezier)[:m],
                 close, handles, free[:m])
        counts[b] = m
    return counts
