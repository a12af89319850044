"""The key times of many items at once, from all their keys read as one array: each item's
union of key times (a capture's or a bake's shared times taken without sorting)."""

from __future__ import annotations

import numpy as np

__all__ = ["SLICES", "TIME_EPS", "union_times"]

TIME_EPS = 1e-6          # key times closer than this (frames) are the same key
SLICES = 64              # keys per curve from which a curve's values are set as one slice


def union_times(co, lens, per_source, owner, good, n_items, shared=True):
    """(times per item, count per item, simple per item, smallest key step per curve): the
    union of each good item's key times, sorted, times within 1e-6 one time (the first of
    them).

    An item is *simple* when its curves all hold the same key times, increasing by more
    than 1e-6 (every channel keyed on the same frames: a capture, a bake): those are its
    union, taken without sorting, and each of its curves is keyed at exactly them. The
    others' keys are sorted by item, then time (every item's with ``shared`` off)."""
    n_curves = len(lens)
    start = (np.cumsum(lens) - lens).astype(np.intp)
    first_curve = (np.cumsum(per_source) - per_source).astype(np.intp)
    curve_owner = np.repeat(np.arange(n_items), per_source)
    t_all = co[:, 0]
    simple = np.zeros(n_items, dtype=bool)
    smallest = np.full(n_curves, np.inf)
    if n_curves:
        # Per curve: its smallest key step; increasing by more than 1e-6, the same count as
        # its item's first curve and, key by key, the same times.
        step = np.full(len(t_all), np.inf)
        step[:-1] = np.diff(t_all)
        step[start + lens - 1] = np.inf          # a curve's last key: no step
        smallest = np.minimum.reduceat(step, start)
        lead = first_curve[curve_owner]
        same = (lens == lens[lead]) & (smallest > TIME_EPS)
        other = same & (lead != np.arange(n_curves))
        if len(t_all) >= SLICES * n_curves:
            # Long curves: each compared with its item's first one as views.
            for c in np.flatnonzero(other).tolist():
                a, b, n = int(start[c]), int(start[lead[c]]), int(lens[c])
                same[c] = np.array_equal(t_all[a:a + n], t_all[b:b + n])
        else:
            rows = np.repeat(other, lens)
            equal = np.ones(len(t_all), dtype=bool)
            equal[rows] = t_all[rows] == t_all[(np.repeat(start[lead] - start, lens)
                                                + np.arange(len(t_all)))[rows]]
            same &= np.logical_and.reduceat(equal, start)
        simple = np.bincount(curve_owner[same], minlength=n_items) == per_source
        simple &= (per_source > 0) & good & shared
    times = [None] * n_items
    counts = np.zeros(n_items, dtype=np.intp)
    for b in np.flatnonzero(simple).tolist():
        f = int(start[first_curve[b]])
        times[b] = t_all[f:f + int(lens[first_curve[b]])]
        counts[b] = len(times[b])
    rest = ~simple
    kept = (rest & good)[owner]
    t, who = t_all[kept], owner[kept]
    order = np.lexsort((t, who))
    t, who = t[order], who[order]
    new = np.ones(len(t), dtype=bool)
    new[1:] = (who[1:] != who[:-1]) | (np.diff(t) > TIME_EPS)
    sorted_counts = np.bincount(who[new], minlength=n_items)
    split = np.split(t[new], np.cumsum(sorted_counts)[:-1])
    for b in np.flatnonzero(rest).tolist():
        times[b] = split[b]
        counts[b] = sorted_counts[b]
    return times, counts, simple, smallest
