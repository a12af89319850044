"""Edit Controls, live: the preview follows every edit of the control keys.

While the controls of linked items are edited (their owners play the control action, see
:mod:`.controls`), a ``depsgraph_update_post`` handler (:func:`on_depsgraph`) compares a
cheap fingerprint of each edited item's control keys (:func:`.controls.control_state`, a
few ``foreach_get`` calls per F-curve) with the last one seen. When one changed it starts a
``bpy.app.timers`` timer (:data:`DEBOUNCE` seconds, once: edits in between are folded
into the one refresh), and the timer (:func:`refresh`) refines the edited items from their
control keys with their recorded options for the preview only: nothing is written until
Edit Controls is turned off or Apply is run. In background mode there is no event loop,
so scripts and tests call :func:`on_depsgraph` and :func:`refresh` themselves.

The refresh reads the keys (:mod:`.read`), refines them (:mod:`.refine`) and builds the
preview geometry with the parent samples cached by :mod:`.preview`: no frame is evaluated.
"""

from __future__ import annotations

import bpy

from .. import compat
from ..controls import derive
from ..controls import links as controls
from ..items import ChannelError, item_label, selected_items
from ..refine import plan as refine
from . import preview

#: Seconds between a control key edit and the refresh of the preview.
DEBOUNCE = 0.2

#: ``fingerprints``: {(owner name, record key): fingerprint} of the edited items;
#: ``refreshes``: how many refreshes ran (for tests and the status line).
_state = {"fingerprints": {}, "refreshes": 0, "errors": [], "selection": None}


def edited_items() -> list:
    """``[(item, link)]`` of every item whose controls are edited, in a stable order."""
    generated = {}
    for action in bpy.data.actions:
        src = controls.source_of(action)
        if src is not None:
            generated[src.as_pointer()] = action
    out = []
    for ob in sorted(bpy.data.objects, key=lambda o: o.name):
        ad = ob.animation_data
        if ad is None or ad.action is None or ad.action.as_pointer() not in generated:
            continue
        gen = generated[ad.action.as_pointer()]
        slot = compat.assigned_slot(ob)
        for key in sorted(controls.slot_records(gen, slot)):
            bone = key.partition("|")[2]
            item = ob if not bone else (ob.pose.bones.get(bone) if ob.pose else None)
            if item is not None:
                out.append((item, controls.link_of(item)))
    return out


def _fingerprints(entries) -> dict:
    return {(link.id_data.name, link.key): controls.control_state(item, link.control,
                                                                   link.slot)[0]
            for item, link in entries}


def is_watching() -> bool:
    return bool(_state["fingerprints"])


def changed() -> bool:
    """A control key of an edited item changed since the last refresh."""
    entries = edited_items()
    return _fingerprints(entries) != _state["fingerprints"]


def refresh(context=None) -> int:
    """Recompute the preview of the edited items from their control keys (grouped by their
    recorded options); returns the number of items shown. Items that cannot be refined
    right now (e.g. a key deleted down to one) are left out and their messages kept in
    :func:`errors`."""
    context = context or bpy.context
    entries = edited_items()
    _state["fingerprints"] = _fingerprints(entries)
    _state["errors"] = []
    if not entries:
        return 0
    groups: dict = {}
    for item, link in entries:
        options = derive.record_options(link.record or {})
        groups.setdefault(options, []).append(item)
    refined = []
    for options, items in groups.items():
        try:
            plans, skipped = refine.plan_items(items, options)
        except (ChannelError, refine.PlanError) as err:
            _state["errors"].append(str(err))
            continue
        _state["errors"].extend(skipped)
        refined.extend(plans)
    preview.show(context, preview.previews(context.scene, refined))
    _state["refreshes"] += 1
    return len(refined)


def errors() -> list:
    return list(_state["errors"])


def refreshes() -> int:
    return _state["refreshes"]


def selection_state(context=None):
    """Fingerprints of the keys the selected items play (the preview of the selection
    follows their edits and the selection itself)."""
    context = context or bpy.context
    out = []
    for item in selected_items(context):
        ad = item.id_data.animation_data
        action = ad.action if ad is not None else None
        out.append((item_label(item), controls.control_state(
            item, action, compat.assigned_slot(item.id_data))[0] if action is not None
            else ""))
    return out


def _timer():
    try:
        if _state["fingerprints"]:
            refresh()
        elif preview.is_active() and preview.settings() is not None:
            _state["selection"] = selection_state()
            preview.refresh(bpy.context, preview.settings())
    except ReferenceError:          # the data went away (file closed) before the timer
        stop()
    return None                     # run once


def schedule() -> None:
    """Refresh the preview :data:`DEBOUNCE` seconds from now (once)."""
    if not bpy.app.timers.is_registered(_timer):
        bpy.app.timers.register(_timer, first_interval=DEBOUNCE)


def start(context, look=None) -> int:
    """Watch the edited items and show their preview; ``look``: (tripod size, show keys)."""
    if look is not None:
        preview._state["look"] = look
    return refresh(context)


def stop(context=None) -> None:
    """Stop watching; the preview goes back to the selection (or off when nothing is
    edited and it was shown for the edit only)."""
    _state["fingerprints"] = {}
    if bpy.app.timers.is_registered(_timer):
        bpy.app.timers.unregister(_timer)
    preview.disable(context)


@bpy.app.handlers.persistent
def on_depsgraph(_scene=None, depsgraph=None):
    """``depsgraph_update_post``: schedule a refresh when an edited control key changed
    (or, with the preview of the selection shown, a key of a selected item, or the
    selection)."""
    watching = bool(_state["fingerprints"])
    showing = not watching and preview.is_active() and preview.settings() is not None
    if not (watching or showing):
        return
    if depsgraph is not None and not any(
            isinstance(u.id, (bpy.types.Action, bpy.types.Object, bpy.types.Scene))
            for u in depsgraph.updates):
        return
    if watching:
        if changed():
            schedule()
        return
    state = selection_state()
    if _state["selection"] is None:
        _state["selection"] = state
    elif state != _state["selection"]:
        _state["selection"] = state
        schedule()


@bpy.app.handlers.persistent
def on_load_or_undo(*_args):
    """After loading a file, undo or redo: watch whatever is being edited now (with a
    viewport, its preview is shown again)."""
    preview.forget_parents()
    _state["selection"] = None
    entries = edited_items()
    _state["fingerprints"] = _fingerprints(entries)
    if entries and not bpy.app.background:
        schedule()


_HANDLERS = (("depsgraph_update_post", on_depsgraph), ("load_post", on_load_or_undo),
             ("undo_post", on_load_or_undo), ("redo_post", on_load_or_undo))


def register():
    for name, func in _HANDLERS:
        handlers = getattr(bpy.app.handlers, name)
        if func not in handlers:
            handlers.append(func)


def unregister():
    stop()
    for name, func in _HANDLERS:
        handlers = getattr(bpy.app.handlers, name)
        if func in handlers:
            handlers.remove(func)
