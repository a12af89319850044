"""Control poses: the link between an item's control keys and its refined motion.

The model (see README, "Working with control poses"):

- the action an item was keyed in stays the **control action**. LieSub never writes to it
  and gives it a fake user, so it is never lost;
- the refined motion goes into a **generated action** ``"<control>.liesub"``, a copy of
  the control action (every F-curve, on 4.4+ every slot with its identifier) in which only
  the refined channels are replaced. It is assigned to the item's owner ID (on 4.4+ through
  the slot of the same identifier), so the item plays exactly what it played before except
  for the refined channels; NLA tracks, drivers and other slots are not touched;
- the generated action holds the link in two custom properties, saved in the .blend file,
  copied on append and restored by undo: ``liesub_source`` (an ID pointer to the control
  action) and ``liesub_items``, one record per refined item keyed by
  ``"<slot identifier>|<bone name>"`` (``""`` for an object; no slot on 4.2/4.3): the
  options it was refined with, its control key count, its refined key count, the core group
  used and a fingerprint of its control keys. Bones of one armature share the generated
  action, each with its own record.

Everything else is derived: an item is *linked* when the action its owner plays is a
generated action (or, while its controls are edited, that action's control action) with a
record for it; *editing controls* means the owner ID plays the control action while a
generated action with records for its slot exists.

This module is the model only (find, create, record, fingerprint); refining goes through
:mod:`.derive`. Nothing here is called per key.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import bpy
import numpy as np

from .. import compat
from ..items import ChannelError, channel_table, editability_error, item_label
from ..read.curves import find_fcurves, get_floats

__all__ = [
    "RECORDS",
    "SOURCE",
    "SUFFIX",
    "Link",
    "dense_of",
    "fit_record",
    "fit_records",
    "fit_dense_times",
    "fit_splits",
    "remove_fit_records",
    "set_fit_record",
    "control_state",
    "ensure_generated",
    "generated_for",
    "generated_index",
    "is_generated",
    "link_of",
    "looks_refined",
    "record_key",
    "adopt_slotless_records",
    "has_slot_records",
    "record_of",
    "records",
    "remove_records",
    "set_record",
    "slot_records",
    "source_of",
    "unlink",
    "users_of",
]

SUFFIX = ".liesub"              # name of a generated action: "<control action>.liesub"
FIT_SUFFIX = ".fit"             # name of a fit action: "<dense action>.fit"
DENSE = "liesub_dense"          # fit action -> the dense action it was fitted to (ID pointer)
FITS = "liesub_fits"            # fit action -> {record key: fit record}
DENSE_FAKE_USER = "liesub_dense_fake_user"  # fit action -> the dense action's flag before
SOURCE = "liesub_source"        # generated action -> its control action (ID pointer)
RECORDS = "liesub_items"        # generated action -> {record key: record}
FAKE_USER = "liesub_fake_user"  # generated action -> the control's fake user flag before

_KEY_TYPES = bpy.types.Keyframe.bl_rna.properties["type"].enum_items
GENERATED_KEY = _KEY_TYPES["GENERATED"].value if "GENERATED" in _KEY_TYPES else -1

#: Uniform key spacing, not a whole number of frames, with at least this many keys: what a
#: subdivision's output looks like (a hand-keyed shot has far fewer keys).
DENSE_KEYS = 33


@dataclass(slots=True, eq=False)
class Link:
    """Where an item's control keys and refined motion live."""

    item: object
    id_data: object         # owner ID (the object, or the armature object of a bone)
    slot: str               # slot identifier on 4.4+ ("" on 4.2/4.3)
    key: str                # record key
    control: object         # the control action (the action it plays when not linked)
    generated: object       # the generated action of the control action, or None
    record: dict | None     # the item's record (a plain dict copy), or None

    @property
    def playing_generated(self) -> bool:
        ad = self.id_data.animation_data
        return self.generated is not None and ad is not None and ad.action == self.generated

    @property
    def editing(self) -> bool:
        """The owner plays the control action while its slot has records (Edit Controls)."""
        ad = self.id_data.animation_data
        return (self.generated is not None and ad is not None and ad.action == self.control
                and has_slot_records(self.generated, self.slot))


# ------------------------------------------------------------------------------ finding


def record_key(item, slot: str) -> str:
    """``"<slot>|<bone name>"`` (``"<slot>|"`` for an object)."""
    bone = item.name if isinstance(item, bpy.types.PoseBone) else ""
    return f"{slot}|{bone}"


def adopt_slotless_records() -> int:
    """Move the records of files saved where actions had no slots to the slot each action
    got since; returns how many moved.

    Blender 4.2 / 4.3 key a record ``"|<bone name>"``. A later Blender opening that file
    gives every action one slot (``"OBLegacy Slot"``) and plays it through that slot, so
    the records (``liesub_items`` of generated actions, ``liesub_fits`` of fit actions)
    are renamed to ``"<that slot>|<bone name>"``, the keys :func:`link_of` looks up.
    Nothing happens on 4.2 / 4.3, for actions with several slots or linked ones, or where
    the slot already has a record of that name. Run after a file is loaded (a handler) and
    by every run of the Python API and the batch command.
    """
    moved = 0
    for action in bpy.data.actions:
        if action.library is not None:
            continue
        groups = [g for g in (action.get(RECORDS), action.get(FITS)) if g is not None]
        stale = [(g, k) for g in groups for k in g.keys() if k.startswith("|")]
        slot = compat.only_slot(action) if stale else None
        if slot is None:
            continue
        for group, key in stale:
            if slot + key not in group:
                group[slot + key] = group[key].to_dict()
            del group[key]
            moved += 1
    return moved


@bpy.app.handlers.persistent
def on_load(*_args) -> None:
    """``load_post``, ``undo_post``, ``redo_post``: :func:`adopt_slotless_records` (an
    undo may go back to the state the file was loaded in, before the records moved)."""
    adopt_slotless_records()


_HANDLERS = ("load_post", "undo_post", "redo_post")


def register() -> None:
    for name in _HANDLERS:
        handlers = getattr(bpy.app.handlers, name)
        if on_load not in handlers:
            handlers.append(on_load)


def unregister() -> None:
    for name in _HANDLERS:
        handlers = getattr(bpy.app.handlers, name)
        if on_load in handlers:
            handlers.remove(on_load)


def is_generated(action) -> bool:
    return action is not None and action.get(SOURCE) is not None


def source_of(action):
    """The control action of a generated action (None for any other action)."""
    return None if action is None else action.get(SOURCE)


def generated_index() -> dict:
    """``{control action pointer: generated action}`` of the file (one pass over the
    actions; pass it to :func:`link_of` when looking at many items)."""
    index = {}
    for action in bpy.data.actions:
        src = action.get(SOURCE)
        if src is not None:
            index.setdefault(src.as_pointer(), action)
    return index


def generated_for(control, index: dict | None = None):
    """The generated action whose control action is ``control``, or None."""
    if control is None:
        return None
    if index is not None:
        return index.get(control.as_pointer())
    for action in bpy.data.actions:
        src = action.get(SOURCE)
        if src is not None and src == control:
            return action
    return None


def records(generated) -> dict:
    """``{record key: record dict}`` of a generated action (plain Python copies)."""
    group = generated.get(RECORDS) if generated is not None else None
    if group is None:
        return {}
    return {k: group[k].to_dict() for k in group.keys()}


def slot_records(generated, slot: str) -> dict:
    """The records of one slot's items."""
    group = generated.get(RECORDS) if generated is not None else None
    if group is None:
        return {}
    return {k: group[k].to_dict() for k in group.keys() if k.partition("|")[0] == slot}


def has_slot_records(generated, slot: str) -> bool:
    group = generated.get(RECORDS) if generated is not None else None
    return group is not None and any(k.partition("|")[0] == slot for k in group.keys())


def record_of(generated, key: str) -> dict | None:
    """One record (a plain dict copy), or None."""
    group = generated.get(RECORDS) if generated is not None else None
    found = group.get(key) if group is not None else None
    return None if found is None else found.to_dict()


def link_of(item, index: dict | None = None) -> Link | None:
    """The :class:`Link` of an item, or None when its owner plays no action.

    ``index``: a :func:`generated_index` (many items: one pass over the actions)."""
    id_data = item.id_data
    ad = id_data.animation_data
    action = ad.action if ad is not None else None
    if action is None:
        return None
    slot = compat.assigned_slot(id_data)
    key = record_key(item, slot)
    if is_generated(action):
        generated, control = action, source_of(action)
    else:
        generated, control = generated_for(action, index), action
    record = record_of(generated, key)
    return Link(item, id_data, slot, key, control, generated, record)


def users_of(*actions) -> list:
    """Objects that play one of ``actions`` (their owner IDs), in name order."""
    wanted = [a for a in actions if a is not None]
    out = []
    for ob in bpy.data.objects:
        ad = ob.animation_data
        if ad is not None and ad.action is not None and any(ad.action == a for a in wanted):
            out.append(ob)
    return sorted(out, key=lambda ob: ob.name)


# ------------------------------------------------------------------------------ changing


def check_link_editable(link: Link) -> None:
    """Raise the ChannelError of linked or non-editable data (owner, control, generated),
    or of an owner in NLA tweak mode (its action assignment belongs to the NLA strip)."""
    label = item_label(link.item)
    ad = link.id_data.animation_data
    if ad is not None and ad.use_tweak_mode:
        raise ChannelError(label, f"'{link.id_data.name}' is in NLA tweak mode; leave tweak "
                           "mode to refine or edit its control keys", "tweak_mode")
    for action in (link.control, link.generated):
        err = editability_error(link.item, label, action)
        if err is not None:
            raise err


def ensure_generated(control, index: dict | None = None):
    """The generated action of ``control``, created as its copy when missing (and added
    to ``index`` when given).

    The control action gets a fake user (it is never written to and must never be lost).
    """
    generated = generated_for(control, index)
    if generated is None:
        if control.library is not None or not control.is_editable:
            raise ChannelError(control.name, "the action is linked or not editable",
                               "linked")
        generated = control.copy()
        unlink(generated)
        generated.name = control.name + SUFFIX
        generated.use_fake_user = False
        generated[SOURCE] = control
        generated[RECORDS] = {}
        generated[FAKE_USER] = int(control.use_fake_user)
        if index is not None:
            index[control.as_pointer()] = generated
    control.use_fake_user = True
    return generated


def unlink(generated) -> None:
    """Remove the link properties of a generated action (it becomes a plain action), and
    those of a fit action that a copy of one took along."""
    for name in (SOURCE, RECORDS, FAKE_USER, DENSE, FITS, DENSE_FAKE_USER):
        if name in generated:
            del generated[name]


def set_record(generated, key: str, record: dict) -> None:
    if generated.get(RECORDS) is None:
        generated[RECORDS] = {}
    generated[RECORDS][key] = record


def remove_records(generated, keys) -> None:
    group = generated.get(RECORDS)
    if group is None:
        return
    for key in keys:
        if key in group:
            del group[key]


# ------------------------------------------------------------------------------ fit actions
# A fit (:mod:`.fitting`) writes an item's fitted control poses into a *fit action*
# ``"<dense>.fit"``, a copy of the action that held its dense keys (the *dense action*, kept
# untouched with a fake user); the fit action is then a control action like any other.
# ``DENSE`` points back to the dense action, ``FITS`` holds one record per fitted item
# (same keys as ``RECORDS``): the fit's options and results, and the key times where the
# motion was split at impacts, which every refinement of the controls keeps.


def dense_of(action):
    """The dense action of a fit action (None for any other action)."""
    return None if action is None else action.get(DENSE)


def fit_records(action) -> dict:
    """``{record key: fit record}`` of a fit action (plain copies)."""
    group = action.get(FITS) if action is not None else None
    if group is None:
        return {}
    return {k: group[k].to_dict() for k in group.keys()}


def fit_record(action, key: str) -> dict | None:
    group = action.get(FITS) if action is not None else None
    found = group.get(key) if group is not None else None
    return None if found is None else found.to_dict()


def fit_splits(item, action, slot: str) -> tuple:
    """The key times where the refinement of ``item``'s controls in ``action`` is cut (a
    fitted item's piece boundaries: its impacts and the ends of its rests), or ``()``."""
    found = _fit_entry(item, action, slot)
    if found is None:
        return ()
    return tuple(float(x) for x in found.get("cuts", found.get("splits", ())))


def fit_crop(item, action, slot: str) -> tuple[float, float] | None:
    """``(first, last)``: the frames a fitted item's refinement is played over when its
    controls reach past them (``fit_overhang``), or None."""
    found = _fit_entry(item, action, slot)
    crop = tuple(float(x) for x in found.get("crop", ())) if found is not None else ()
    return crop if len(crop) == 2 and crop[0] < crop[1] else None


def fit_dense_times(item, action, slot: str) -> np.ndarray | None:
    """The key times (sorted) of a fitted item's dense keys, from the dense action of the
    fit action ``action``; None when the item in ``action`` is not fitted or the dense
    action holds no keys of it."""
    if _fit_entry(item, action, slot) is None:
        return None
    dense = dense_of(action)
    if dense is None:
        return None
    times = []
    for fc in _item_curves(item, dense, slot):
        if fc is not None and len(fc.keyframe_points):
            n = len(fc.keyframe_points)
            times.append(get_floats(fc.keyframe_points, "co", 2 * n)[0::2])
    return np.unique(np.concatenate(times).astype(np.float64)) if times else None


def _fit_entry(item, action, slot: str):
    group = action.get(FITS) if action is not None else None
    return None if group is None else group.get(record_key(item, slot))


def remove_fit_records(action, keys) -> None:
    group = action.get(FITS)
    if group is None:
        return
    for key in keys:
        if key in group:
            del group[key]


def set_fit_record(action, key: str, record: dict) -> None:
    if action.get(FITS) is None:
        action[FITS] = {}
    action[FITS][key] = record


# ------------------------------------------------------------------------------ reading


def _item_curves(item, action, slot):
    fcurves = compat.action_fcurves(action, slot)[0] if action is not None else None
    table = channel_table(item)
    found = find_fcurves(fcurves, table)
    return [found.get((path, index)) for _, _, path, index in table]


def control_state(item, action, slot: str, known=None) -> tuple[str, int]:
    """``(fingerprint, key count)`` of the item's transform keys in ``action``.

    The fingerprint is a CRC-32 of the rotation mode and, per transform F-curve, its keys
    (frame, value, both handles, interpolation) and mute flag: any edit of a control key
    changes it. A few ``foreach_get`` calls per F-curve; the key count is the number of
    distinct key times. ``known`` (optional): ``{F-curve pointer: keys (k, 2)}`` of
    F-curves whose keys were just read (:class:`.curves.Curve`), taken instead of read
    again.
    """
    crc = zlib.crc32(item.rotation_mode.encode())
    times = []
    for fc in _item_curves(item, action, slot):
        if fc is None:
            crc = zlib.crc32(b"-", crc)
            continue
        kp = fc.keyframe_points
        n = len(kp)
        # The keys and both handles read as float32 (Blender's own type: a bulk copy) into
        # one buffer, hashed as float64 with the mute flag last.
        raw = np.empty(6 * n, dtype=np.float32)
        co = None if known is None else known.get(fc.as_pointer())
        if co is not None and len(co) == n:
            raw[:2 * n] = co.reshape(-1)               # float32 values, exactly
        else:
            kp.foreach_get("co", raw[:2 * n])
        kp.foreach_get("handle_left", raw[2 * n:4 * n])
        kp.foreach_get("handle_right", raw[4 * n:])
        buf = np.empty(6 * n + 1)
        buf[:-1] = raw
        ipo = np.empty(n, dtype=np.uint8)              # Blender's byte, hashed as int32
        kp.foreach_get("interpolation", ipo)
        mute = fc.mute
        buf[-1] = float(mute)
        crc = zlib.crc32(ipo.astype(np.int32), zlib.crc32(buf, crc))
        if not mute:
            times.append(buf[0:2 * n:2])
    count = len(np.unique(np.concatenate(times))) if times else 0
    return f"{crc:08x}", count


def looks_refined(item, times) -> str | None:
    """Why the keys the item plays look like LieSub output, or None.

    Every key of its transform F-curves of type GENERATED (at least ``DENSE_KEYS`` keys),
    or at least ``DENSE_KEYS`` key times spaced uniformly by a step that is not a whole
    number of frames (a subdivision's spacing halves every round).
    """
    times = np.asarray(times, dtype=np.float64)
    n = len(times)
    if n < DENSE_KEYS:
        return None
    ad = item.id_data.animation_data
    action = ad.action if ad is not None else None
    curves = [fc for fc in _item_curves(item, action, compat.assigned_slot(item.id_data))
              if fc is not None and len(fc.keyframe_points)]
    if curves and GENERATED_KEY >= 0:
        generated = True
        for fc in curves:
            types = np.empty(len(fc.keyframe_points), dtype=np.uint8)
            fc.keyframe_points.foreach_get("type", types)
            generated &= bool(np.all(types == GENERATED_KEY))
        if generated:
            return f"its {n} keys are all of type Generated"
    step = np.diff(times)
    mean = float(step.mean())
    if (np.ptp(step) <= 1e-3 * mean) and abs(mean - round(mean)) > 1e-3:
        return f"its {n} keys are spaced uniformly {mean:g} frames apart"
    return None
