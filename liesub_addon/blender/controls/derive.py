"""The refined motion derived from the control keys: refine, apply, edit, restore, freeze.

The steps of the operators (``anim.liesub_subdivide``, ``anim.liesub_edit_controls``,
``anim.liesub_apply``, ``anim.liesub_restore``, ``anim.liesub_freeze``) and of the batch
command, on the model of :mod:`.controls`:

- :func:`refine_items` reads each item's keys from its control action (never the dense
  keys), refines them (:mod:`.refine`), writes them into the generated action, assigns it
  and records the options; the same options twice give identical keys;
- :func:`rebuild` derives a generated action again from its control action and its
  records (a fresh copy of the control action, every recorded item refined into it);
- :func:`edit_controls` assigns the control action, :func:`apply` rebuilds and assigns
  the generated action again, :func:`restore` assigns the control action and removes the
  generated one when no record is left, :func:`freeze` removes the link.

A step that fails raises :class:`.items.ChannelError` or :class:`.refine.PlanError`
before it changes anything, except :func:`rebuild`, which leaves an item whose controls
cannot be read (e.g. fewer than two keys left) at its control keys and says so.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction

import bpy

from ...options import REFINE
from ...run_options import OPERATION_SETTINGS
from .. import compat
from ..items import ChannelError, item_label
from ..refine import plan as refine
from . import links as controls

#: The options a record keeps: the refine options (keep_original is about this run only;
#: a fit's own options are kept with the fitted controls, :mod:`.fitting`).
RECORD_OPTIONS = tuple(name for name in OPERATION_SETTINGS[REFINE] if name != "keep_original")


@dataclass(frozen=True, slots=True)
class ItemWarning:
    """A warning about one item of a run: its label and what may not play as written."""

    label: str
    text: str

    def __str__(self) -> str:
        return f"{self.label}: {self.text}"


@dataclass(slots=True)
class Outcome:
    """What a step did."""

    plans: list = field(default_factory=list)     # refine.RefinedItem of the refined items
    skipped: list = field(default_factory=list)   # messages of items left alone
    warnings: list = field(default_factory=list)  # str, or ItemWarning naming its item
    keys_written: int = 0
    changed: list = field(default_factory=list)   # labels of the items (or IDs) changed


# ------------------------------------------------------------------------------ records


def options_record(options: refine.Options) -> dict:
    rec = {}
    for name in RECORD_OPTIONS:
        value = getattr(options, name)
        rec[name] = int(value) if isinstance(value, bool) else value
    rec["tension"] = "" if options.tension is None else str(options.tension)
    return rec


def record_options(record: dict) -> refine.Options:
    """The :class:`.refine.Options` a record was refined with."""
    defaults = refine.Options()
    values = {}
    for name in RECORD_OPTIONS:
        if name in record:
            kind = type(getattr(defaults, name))
            values[name] = kind(record[name])
    tension = record.get("tension", "")
    return refine.Options(tension=Fraction(tension) if tension else None, **values)


def _record(plan, options, control, slot) -> dict:
    # The control keys as the read took them (not read again).
    known = {c.fcurve.as_pointer(): c.co for c in plan.keys.curves}
    fingerprint, count = controls.control_state(plan.keys.item, control, slot, known)
    return {**options_record(options), "control_keys": count,
            "refined_keys": len(plan.refined.times), "group_used": plan.group,
            "fingerprint": fingerprint, "label": plan.keys.label}


def _ptr(item) -> int:
    return item.as_pointer()


# ------------------------------------------------------------------------------ refining


def _write(plans, destinations: dict, counts=None, interpolation="LINEAR") -> int:
    """Write plans: into the (action, slot) of ``destinations`` by owner pointer, else in
    place (the assigned action). ``counts`` (a list) gets the keys written of each plan."""

    def destination(id_data):
        target = destinations.get(id_data.as_pointer())
        if target is None:
            return compat.ensure_fcurves(id_data)
        fcurves, bag = compat.action_fcurves(*target, ensure=True)
        if fcurves is None:
            raise ChannelError(id_data.name, f"the action '{target[0].name}' has no slot "
                               f"'{target[1]}'", "no_slot")
        return fcurves, bag

    return refine.write_plans(plans, False, counts, destination=destination,
                              interpolation=interpolation)


def control_actions(items) -> list:
    """Per item, the ``(control action, slot)`` to read its control keys from when it is
    linked (its owner plays the generated action, or edits the controls), else None."""
    out = []
    index = controls.generated_index()
    for item in items:
        link = controls.link_of(item, index)
        out.append((link.control, link.slot) if link is not None
                   and link.generated is not None else None)
    return out


def refine_items(items, options: refine.Options, progress=None) -> Outcome:
    """Refine items from their control keys into generated actions (see module doc).

    ``options.keep_original`` off, for an item that is not linked: its keys are replaced in
    place and no link is made (the one-way edit of earlier versions).
    """
    links, actions, index = prepare(items)
    plans, skipped = refine.plan_items(items, options, progress=progress, actions=actions)
    out = write_refined(plans, links, index, options)
    out.skipped = skipped
    return out


def prepare(items):
    """``(links, actions, index)`` of a refinement of ``items``: each item's link (or
    None), the ``(control action, slot)`` to read its keys from (None: its assigned
    action), and the generated-action index. Generated actions whose controls are being
    edited are derived again first. Raises ChannelError for linked data that cannot be
    changed."""
    index = controls.generated_index()
    links = [controls.link_of(item, index) for item in items]
    for link in links:
        if link is not None and link.generated is not None:
            controls.check_link_editable(link)
    editing = {link.generated.as_pointer(): link.generated for link in links
               if link is not None and link.editing}
    for generated in editing.values():
        rebuild(generated)
    if editing:
        index = controls.generated_index()
        links = [controls.link_of(item, index) for item in items]
    actions = [(lk.control, lk.slot) if lk is not None and lk.generated is not None else None
               for lk in links]
    return links, actions, index


def write_refined(plans, links, index, options: refine.Options, counts=None) -> Outcome:
    """Write refined items (of :func:`prepare`'s ``links``) into their generated actions,
    assign them and record the options; an item without a link gets one (or, with
    ``keep_original`` off, its keys replaced in place). ``counts`` (a list) gets the keys
    written of each plan. Nothing is changed when the write is refused."""
    out = Outcome(plans=plans)
    by_item = {_ptr(lk.item): lk for lk in links if lk is not None}
    destinations, created, linked = {}, [], []
    for plan in plans:
        link = by_item.get(_ptr(plan.keys.item))
        if (link is None or link.generated is None) and (
                link is None or controls.dense_of(link.control) is None):  # fitted: controls
            reason = controls.looks_refined(plan.keys.item, plan.keys.times)
            if reason:
                out.warnings.append(ItemWarning(
                    plan.keys.label,
                    f"{reason}, like refined keys with no link to control keys; refining them "
                    "again multiplies the keys (refine the original keys, or Restore Original "
                    "where the link still exists)"))
        if link is None or (link.generated is None and (
                not options.keep_original or _tweaking(link.id_data))):
            # No link made: keys replaced in place (keep_original off; NLA tweak mode,
            # where the action assignment belongs to the strip being tweaked)
            continue
        owner = link.id_data.as_pointer()
        if owner not in destinations:
            controls.check_link_editable(link)
            generated = link.generated
            if generated is None:
                generated = controls.generated_for(link.control, index)
            if generated is None:
                generated = controls.ensure_generated(link.control, index)
                created.append(generated)
            destinations[owner] = (generated, link.slot)
        linked.append((plan, link, destinations[owner][0]))
    try:
        out.keys_written = _write(plans, destinations, counts, options.interpolation)
    except ChannelError:
        for generated in created:
            bpy.data.actions.remove(generated)
        raise
    for plan, link, generated in linked:
        compat.assign_action(link.id_data, generated, link.slot)
        link.control.use_fake_user = True
        controls.set_record(generated, link.key, _record(plan, plan.options or options,
                                                          link.control, link.slot))
    out.changed = [plan.keys.label for plan in plans]
    return out


def _tweaking(id_data) -> bool:
    ad = id_data.animation_data
    return ad is not None and ad.use_tweak_mode


def share(leader, followers) -> None:
    """Items that play the F-curves of a refined ``leader`` (every user of one action was
    selected and it was refined once): their owners play what the leader's owner plays
    now (the generated action), each with a copy of the leader's record."""
    index = controls.generated_index()
    lead = controls.link_of(leader, index)
    if lead is None or lead.record is None:
        return
    for item in followers:
        link = controls.link_of(item, index)
        if link is None:
            continue
        compat.assign_action(link.id_data, lead.generated, link.slot)
        controls.set_record(lead.generated, controls.record_key(item, link.slot),
                            {**lead.record, "label": item_label(item)})


def _record_items(generated, control, recs) -> list:
    """``[(item, slot, key)]`` of the records whose owner plays ``generated`` or
    ``control``."""
    out = []
    for ob in controls.users_of(generated, control):
        slot = compat.assigned_slot(ob)
        for key in recs:
            rec_slot, _, bone = key.partition("|")
            if rec_slot != slot:
                continue
            item = ob if not bone else (ob.pose.bones.get(bone) if ob.pose else None)
            if item is not None:
                out.append((item, slot, key))
    return out


def rebuild(generated) -> Outcome:
    """Derive ``generated`` again from its control action and its records.

    A fresh copy of the control action takes the generated action's place (name, records,
    the owners that play it or that play the control action while their controls are
    edited, assigned through their slots), and every recorded item is refined into it from
    its control keys with its recorded options. Records of items that no longer exist are
    dropped; an item whose controls cannot be refined keeps its control keys (a warning).
    """
    control = controls.source_of(generated)
    recs = controls.records(generated)
    entries = _record_items(generated, control, recs)
    owners = [ob for ob in controls.users_of(generated, control)
              if ob.animation_data.action == generated
              or controls.has_slot_records(generated, compat.assigned_slot(ob))]
    fresh = control.copy()
    controls.unlink(fresh)
    fresh.use_fake_user = False
    fresh[controls.SOURCE] = control
    fresh[controls.RECORDS] = {}
    fresh[controls.FAKE_USER] = int(generated.get(controls.FAKE_USER, 0))
    for ob in owners:
        compat.assign_action(ob, fresh, compat.assigned_slot(ob))
    out = Outcome()
    by_options: dict = {}
    for item, slot, key in entries:
        kind = tuple(sorted(options_record(record_options(recs[key])).items()))
        by_options.setdefault(kind, []).append((item, slot, key))
    for group in by_options.values():
        options = record_options(recs[group[0][2]])
        items = [g[0] for g in group]
        try:
            plans, skipped = refine.plan_items(items, options,
                                               actions=[(control, g[1]) for g in group])
            destinations = {g[0].id_data.as_pointer(): (fresh, g[1]) for g in group}
            out.keys_written += _write(plans, destinations, interpolation=options.interpolation)
        except (ChannelError, refine.PlanError) as err:
            out.warnings.append(f"kept at its control keys: {err}")
            plans, skipped = [], []
        out.skipped.extend(skipped)
        done = {_ptr(p.keys.item): p for p in plans}
        for item, slot, key in group:
            plan = done.get(_ptr(item))
            record = dict(recs[key])
            if plan is not None:
                record = _record(plan, options, control, slot)
                out.plans.append(plan)
            controls.set_record(fresh, key, record)
    name = generated.name
    bpy.data.actions.remove(generated)
    fresh.name = name
    out.changed = [ob.name for ob in owners]
    return out


# ------------------------------------------------------------------------------ steps


def _links(items) -> list:
    links = []
    index = controls.generated_index()
    for item in items:
        link = controls.link_of(item, index)
        if link is not None and link.generated is not None:
            controls.check_link_editable(link)
            links.append(link)
    return links


def _distinct(actions) -> list:
    seen = {}
    for a in actions:
        if a is not None:
            seen.setdefault(a.as_pointer(), a)
    return list(seen.values())


def edit_controls(items) -> list:
    """Assign the control action to the owners of linked items that play their generated
    action (4.4+: through the same slot); returns the owners switched."""
    switched = {}
    for link in _links(items):
        if link.playing_generated and controls.has_slot_records(link.generated, link.slot):
            compat.assign_action(link.id_data, link.control, link.slot)
            switched[link.id_data.as_pointer()] = link.id_data
    return list(switched.values())


def apply(items) -> Outcome:
    """Rebuild and assign again the generated actions of items whose controls are edited."""
    out = Outcome()
    for generated in _distinct(lk.generated for lk in _links(items) if lk.editing):
        done = rebuild(generated)
        out.keys_written += done.keys_written
        out.warnings.extend(done.warnings)
        out.changed.extend(done.changed)
    return out


def editing_items(items) -> list:
    return [lk.item for lk in _links(items) if lk.editing]


def restore(items) -> Outcome:
    """Give the items their control keys back: records removed, owners without records
    play the control action again (same slot), a generated action without records is
    removed (and the control action's fake user flag is what it was before). A fitted
    item's owner plays its dense action again (every fitted item of its slot is restored),
    and the fit action is removed when nothing plays it."""
    out = Outcome()
    by_gen: dict = {}
    for link in _links(items):
        if link.record is not None:
            by_gen.setdefault(link.generated.as_pointer(), (link.generated, []))[1].append(link)
    for generated, links in by_gen.values():
        control = controls.source_of(generated)
        dense = controls.dense_of(control)
        keys = [lk.key for lk in links]
        if dense is not None:
            # Fitted controls: the owner plays its dense action again, so every item of
            # that slot (all fitted bones of an armature) is restored with it.
            slots = {lk.slot for lk in links}
            keys = [k for k in controls.records(generated) if k.partition("|")[0] in slots]
            out.changed.extend(controls.records(generated)[k].get("label", k) for k in keys
                               if k not in {lk.key for lk in links})
            controls.remove_fit_records(control, keys)
        controls.remove_records(generated, keys)
        out.changed.extend(item_label(lk.item) for lk in links)
        remaining = controls.records(generated)
        players = controls.users_of(generated) + (controls.users_of(control) if dense else [])
        for ob in players:
            slot = compat.assigned_slot(ob)
            if not controls.has_slot_records(generated, slot):
                compat.assign_action(ob, dense or control, slot)
        if remaining:
            out.warnings.extend(rebuild(generated).warnings)
            continue
        if not controls.users_of(generated):
            control.use_fake_user = bool(generated.get(controls.FAKE_USER, 0))
            bpy.data.actions.remove(generated)
        if dense is not None and not controls.users_of(control):
            dense.use_fake_user = bool(control.get(controls.DENSE_FAKE_USER, 0))
            bpy.data.actions.remove(control)
    return out


def freeze(items) -> Outcome:
    """Make the refined keys plain: the generated actions of the items (with every record
    they hold: a whole armature) lose their link; each control action keeps a fake user
    and is renamed after the item's owner (``"<owner>.controls"``)."""
    out = Outcome()
    links = _links(items)
    for generated in _distinct(lk.generated for lk in links if lk.editing):
        rebuild(generated)
    links = _links(items)
    for generated in _distinct(lk.generated for lk in links if lk.playing_generated):
        control = controls.source_of(generated)
        owner = next(lk.id_data for lk in links if lk.generated == generated)
        controls.unlink(generated)
        control.use_fake_user = True
        control.name = f"{owner.name}.controls"
        out.changed.append(owner.name)
    return out
