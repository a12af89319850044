"""The channels an item is read from: its F-curves (assigned action, a given action and
slot, or an NLA strip in tweak mode), its static property values, drivers, and why it
cannot be read (:class:`..items.ChannelError`), for :func:`.keys.read_items`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import compat
from ..items import ChannelError, channel_table, editability_error, first_problem, item_label
from ..items import rotation_path as rotation_property
from .animdata import derived_skip, driven_channels, nla_skip, simulation_skip
from .curves import find_fcurves, finite, read_curve

__all__ = ["SEARCHES", "Source", "source_of", "static_errors"]

SEARCHES = 16           # items of one large action read by FCurves.find before a lookup dict


@dataclass(slots=True, eq=False)
class Source:
    """One item's transform channels as read from Blender (step 1)."""

    item: object
    label: str
    action: object            # the assigned action or None
    mode: str
    table: list               # items.channel_table: the value columns
    static_values: tuple      # property value of every column
    curves: list              # curves.Curve of the keyed columns, in column order
    anim_data: object = None  # the owner's AnimData (NLA tweak mode) or None
    tweak: bool = False       # the owner's animation data is in NLA tweak mode
    drivers: tuple = ()       # animdata.driven_channels of the keyed columns
    times: np.ndarray | None = None    # key times (step 2)

    def curve_of_col(self) -> list:
        out = [None] * len(self.table)
        for c in self.curves:
            out[c.col] = c
        return out

    def keyed(self) -> dict:
        cols = {c.col for c in self.curves}
        nr = len(self.table) - 6
        return {"location": tuple(i in cols for i in range(3)),
                "rotation": tuple(3 + i in cols for i in range(nr)),
                "scale": tuple(3 + nr + i in cols for i in range(3))}

    def static(self) -> dict:
        return {(kind, comp): v for (kind, comp, _, _), v in zip(self.table, self.static_values,
                                                                strict=True)}


# ------------------------------------------------------------------ step 1: per item (RNA)


def source_of(item, lookups: dict, given=None) -> Source | ChannelError:
    """The channels of one item, or the ChannelError when its data cannot be changed.

    ``lookups``: shared by the items of one read; the F-curves of a large action (an
    armature's) are looked up by path once for all its items. ``given``: ``(action, slot
    identifier)`` to read instead of the assigned action (see :func:`read_items`).
    """
    label = item_label(item)
    id_data = item.id_data
    ad = id_data.animation_data
    if given is None:
        action = ad.action if ad is not None else None
    else:
        action = given[0]
    err = editability_error(item, label, action)
    if err is not None:
        return err
    mode = item.rotation_mode
    table = channel_table(item, mode)
    static_values = (item.location[:] + getattr(item, rotation_property(mode))[:]
                     + item.scale[:])
    if action is None:
        fcurves = None
    elif given is None:
        fcurves = compat.item_fcurves(id_data)
    else:
        fcurves = compat.action_fcurves(action, given[1])[0]
    found = None
    if fcurves is not None and len(fcurves) > 2 * len(table):
        # After a few items of one action, one pass over all its F-curves is cheaper than
        # Blender's search (linear in the F-curves) for every channel of every item.
        key = (id_data.as_pointer(), action.as_pointer())
        seen = lookups.get(key, 0)
        if isinstance(seen, dict):
            found = seen
        elif seen >= SEARCHES:
            found = lookups[key] = {(fc.data_path, fc.array_index): fc for fc in fcurves}
        else:
            lookups[key] = seen + 1
    if found is None:
        found = find_fcurves(fcurves, table)
    curves = []
    for col, (_, _, path, index) in enumerate(table):
        fc = found.get((path, index))
        c = None if fc is None else read_curve(fc, col)
        if c is not None:
            curves.append(c)
    if not curves:
        err = (nla_skip(ad, label, table) or simulation_skip(item, label)
               or derived_skip(item, label, table))
        if err is not None:
            return err
    drivers = driven_channels(id_data, table, [c.col for c in curves], lookups)
    # (a given action is read in its own time: controls refuse NLA tweak mode)
    tweak = given is None and ad is not None and ad.use_tweak_mode
    return Source(item, label, action, mode, table, static_values, curves, ad, tweak,
                   drivers)


def static_errors(sources) -> list:
    """A property value that is not finite (Blender keeps it where a channel is unkeyed)."""
    widths = [len(s.table) for s in sources]
    values = np.array([v for s in sources for v in s.static_values], dtype=np.float64)
    bad = first_problem(~finite(values), widths)
    out = [None] * len(sources)
    for b in np.flatnonzero(bad >= 0).tolist():
        kind, comp, _, _ = sources[b].table[bad[b]]
        out[b] = ChannelError(sources[b].label, f"{kind}[{comp}] is not a finite number",
                              "not_finite")
    return out


# --------------------------------------------------------------- step 2: masks over keys
