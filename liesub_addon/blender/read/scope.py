"""What a run may change: shared actions and the frame range of each item.

Shared actions. The F-curves that animate an item belong to its owner ID's action (on 4.4+
to one slot of it). When another ID plays the same action (and slot), writing the item's
keys changes that ID's motion too. :func:`resolve_shared` finds such items: by default it
refuses them (a :class:`.items.ChannelError` with reason ``"shared_action"`` naming the
other users); with ``single_user`` it first gives each selected ID its own copy of the
action (on 4.4+ on the same slot). Items whose users are all selected are refined once: the
first one is refined and written, the others play the same F-curves and share the result.
Pose bones of one armature share its action without being "shared": the action's user is
the armature object.

Frame range. :func:`frame_spans` gives each item the frames whose keys are replaced: all
(None), the span of its selected keys, the scene's preview range or a custom range.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import bpy
import numpy as np

from .. import compat
from ..items import ChannelError, channel_table, item_label, paths, selected_items
from .curves import find_fcurves

__all__ = ["Copies", "RangeError", "SharedPlan", "frame_spans", "has_selected_keys",
           "menu_frame_range", "resolve_shared"]


@dataclass(slots=True)
class Copies:
    """The actions given to IDs by ``single_user`` in one run, to undo when it fails."""

    done: list = field(default_factory=list)   # (id_data, action, slot identifier, copy)

    def undo(self) -> None:
        for id_data, action, slot, copy in reversed(self.done):
            compat.assign_action(id_data, action, slot)
            bpy.data.actions.remove(copy)
        self.done.clear()


@dataclass(slots=True)
class SharedPlan:
    """The items to refine, and which other items share each one's result."""

    items: list                                  # items to read, refine and write
    followers: dict = field(default_factory=dict)  # index in items -> [labels sharing it]
    copies: Copies = field(default_factory=Copies)


def _names(ids) -> str:
    names = sorted(f"'{u.name}'" for u in ids)
    if len(names) > 4:
        names = names[:4] + [f"{len(names) - 4} more"]
    return ", ".join(names)


def _copy_name(action, id_data) -> str:
    return f"{action.name}.{id_data.name}"


def resolve_shared(items, single_user: bool, *, refuse: bool = True) -> SharedPlan:
    """The items to refine, after the shared-action rule (see the module docstring).

    ``refuse=False`` (the preview, which changes nothing): no refusal and no copies, only
    the items whose users are all selected are refined once.
    """
    ids = {}
    for item in items:
        ids.setdefault(item.id_data.as_pointer(), item.id_data)
    actions = [i.animation_data.action for i in ids.values()
               if i.animation_data is not None and i.animation_data.action is not None]
    players = compat.action_players(actions)
    selected_by_key: dict = {}
    for item in items:
        key = compat.channels_key(item.id_data)
        if key is not None:
            selected_by_key.setdefault((key, paths(item)[1]), []).append(item)
    copies = Copies()
    to_copy = {}
    for (key, _), group in selected_by_key.items():
        users = players.get(key, [])
        if group[0].id_data.animation_data.action.library is not None:
            continue  # linked: refused when read (it cannot be changed at all)
        chosen = {it.id_data.as_pointer() for it in group}
        others = [u for u in users if u.as_pointer() not in chosen]
        if not others or not refuse:
            continue
        item = group[0]
        action = item.id_data.animation_data.action
        if not single_user:
            raise ChannelError(
                item_label(item),
                f"its action '{action.name}' is also played by {_names(others)} (not "
                "selected): refining it would change that motion too. Select every user "
                "to refine them together, or turn on Single User to give each selected "
                "item its own copy of the action first", "shared_action")
        for it in group:
            to_copy.setdefault(it.id_data.as_pointer(), it.id_data)
    for id_data in to_copy.values():
        ad = id_data.animation_data
        action, slot = ad.action, compat.assigned_slot(id_data)
        copy = action.copy()
        copy.name = _copy_name(action, id_data)
        compat.assign_action(id_data, copy, slot)
        copies.done.append((id_data, action, slot, copy))
    # Items playing the same F-curves (all their users selected): the first is refined.
    leaders: dict = {}
    plan = SharedPlan([], {}, copies)
    for item in items:
        key = compat.channels_key(item.id_data)
        who = None if key is None else (key, paths(item)[1])
        if who is not None and who in leaders:
            plan.followers.setdefault(leaders[who], []).append(item_label(item))
            continue
        if who is not None:
            leaders[who] = len(plan.items)
        plan.items.append(item)
    return plan


# ------------------------------------------------------------------------- frame ranges


class RangeError(ValueError):
    """The frame range cannot be used (no preview range, start after end)."""


def _selected_span(item):
    """(first, last) frame of the selected keys of the item's transform F-curves, or None."""
    fcurves = compat.item_fcurves(item.id_data)
    if fcurves is None:
        return None
    lo, hi = np.inf, -np.inf
    for fc in find_fcurves(fcurves, channel_table(item)).values():
        kp = fc.keyframe_points
        n = len(kp)
        if n == 0:
            continue
        sel = np.zeros(n, dtype=bool)
        kp.foreach_get("select_control_point", sel)
        if not sel.any():
            continue
        co = np.zeros(2 * n, dtype=np.float64)
        kp.foreach_get("co", co)
        t = co[0::2][sel]
        lo, hi = min(lo, float(t.min())), max(hi, float(t.max()))
    return None if lo > hi else (lo, hi)


def frame_spans(items, options, scene=None) -> list:
    """Per item: None (every key), a ``(first, last)`` frame span, or, for
    ``SELECTED_KEYS``, a ChannelError (reason ``"no_selected_keys"``) when it has none.

    Raises :class:`RangeError` for a range that applies to no item (``PREVIEW`` without a
    preview range, a custom start after its end).
    """
    mode = options.frame_range
    if mode == "ALL":
        return [None] * len(items)
    if mode == "CUSTOM":
        if options.frame_start > options.frame_end:
            raise RangeError(f"the custom frame range starts at {options.frame_start}, after "
                             f"its end {options.frame_end}")
        return [(float(options.frame_start), float(options.frame_end))] * len(items)
    if mode == "PREVIEW":
        scene = scene or bpy.context.scene
        if not scene.use_preview_range:
            raise RangeError(
                f"the scene '{scene.name}' has no preview range: turn it on (Timeline > "
                "View > Use Preview Range, Ctrl+Alt+P) or choose another frame range")
        return [(float(scene.frame_preview_start), float(scene.frame_preview_end))] * len(
            items)
    if mode != "SELECTED_KEYS":
        raise ValueError(f"unknown frame range {mode!r}")
    out = []
    for item in items:
        span = _selected_span(item)
        out.append(span if span is not None else ChannelError(
            item_label(item), "has no selected keys on its transform channels",
            "too_few_keys"))
    return out


def has_selected_keys(items) -> bool:
    """Whether any item has a selected key on its transform F-curves."""
    return any(_selected_span(item) is not None for item in items)


#: Editors whose Key menu runs the operator on the keys shown there.
KEY_EDITORS = frozenset({"GRAPH_EDITOR", "DOPESHEET_EDITOR"})


def menu_frame_range(context, current: str) -> str:
    """The frame range of a run started from a menu: ``SELECTED_KEYS`` from the Graph
    Editor or the Dope Sheet when the selected items have selected keys, else ``current``.
    """
    area = context.area                       # None in scripts and in background mode
    if area is None or area.type not in KEY_EDITORS:
        return current
    return "SELECTED_KEYS" if has_selected_keys(selected_items(context)) else current
