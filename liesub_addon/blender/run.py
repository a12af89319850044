"""One refinement run: items and options -> read, refine, write -> a :class:`Report`.

The implementation of :mod:`liesub_addon.api` (which documents it for scripts); the operator
and the batch command call :func:`refine_with`. The report (:mod:`.report`) is shared with
the fit run (:mod:`.fit.run`) and the control steps.
"""

from __future__ import annotations

import time

import bpy
import numpy as np

from ..option_checks import check_options
from ..options import (
    BY_NAME,
    FIT,
    MODEL_OPTIONS,
    REFINE,
    TENSION_SCHEMES,
    OptionError,
    operation_defaults,
)
from ..run_options import Options
from .compat import item_fcurves
from .controls import derive
from .controls import links as controls
from .items import ChannelError, item_label
from .refine import plan
from .report import FALLBACK_NOTE, Report, new_report, not_planned, settle


# ------------------------------------------------------------------------------ options
def make_options(operation: str = REFINE, **options) -> Options:
    """:class:`liesub_addon.blender.refine.Options` from options given by name, checked
    against the table (:func:`liesub_addon.option_checks.check_options`); the others take the
    table's defaults for ``operation`` (``"refine"``, or ``"fit"``: its own scheme, group
    and ends, :func:`liesub_addon.options.operation_defaults`). Raises
    :class:`~liesub_addon.options.OptionError` (a ValueError) naming a bad or unknown
    option."""
    if operation not in (REFINE, FIT):
        raise ValueError(f"operation must be {REFINE!r} or {FIT!r}, got {operation!r}")
    values = check_options(options, operation)
    if operation == FIT and "fit_model" not in values and set(values) & set(MODEL_OPTIONS):
        values["fit_model"] = "MANUAL"   # a model given is the model to fit with
    values = operation_defaults(operation, values) | values
    for name, value in values.items():   # float options but the tension (exact) as floats
        if BY_NAME[name].kind == "float" and name != "tension":
            values[name] = float(value)
    options_ = Options(**values)
    try:
        options_.core_scheme()
    except (ValueError, TypeError) as err:
        name = "tension" if options_.scheme in TENSION_SCHEMES else "scheme"
        raise OptionError(name, str(err)) from err
    return options_


# ------------------------------------------------------------------------------ items
def resolve_items(items) -> list:
    """Objects and pose bones from ``items``: objects, pose bones, or ``(armature object,
    bone name)`` pairs; duplicates dropped (first kept). Raises TypeError / ValueError
    naming a bad entry."""
    out, seen = [], set()
    for entry in items:
        if isinstance(entry, tuple):
            if len(entry) != 2 or not isinstance(entry[1], str):
                raise TypeError(f"item {entry!r}: a pair must be (armature object, bone name)")
            arm, bone = entry
            if not isinstance(arm, bpy.types.Object) or arm.type != "ARMATURE":
                raise ValueError(f"item {entry!r}: {arm!r} is not an armature object")
            pbone = arm.pose.bones.get(bone)
            if pbone is None:
                raise ValueError(f"bone {bone!r} not found in armature {arm.name!r}")
            entry = pbone
        elif not isinstance(entry, bpy.types.Object | bpy.types.PoseBone):
            raise TypeError(f"item {entry!r}: give objects, pose bones or (armature, bone "
                            "name) pairs")
        key = (entry.id_data.as_pointer(),
               entry.name if isinstance(entry, bpy.types.PoseBone) else None)
        if key not in seen:
            seen.add(key)
            out.append(entry)
    return out


_ROTATION_PATHS = {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}


def _transform_paths(item, prefix: str) -> tuple[str, ...]:
    rot = _ROTATION_PATHS.get(item.rotation_mode, "rotation_euler")
    return tuple(prefix + p for p in ("location", rot, "scale"))


def animated_items(objects=None) -> list:
    """Every object and pose bone with keys at two or more frames on its transform
    channels (location, rotation in its rotation mode, scale; muted F-curves not counted).

    ``objects``: where to look (default: every object of the file that is not linked from
    a library). Objects come in the order given, each followed by its pose bones in
    ``pose.bones`` order.
    """
    if objects is None:
        objects = [ob for ob in bpy.data.objects if ob.library is None]
    out = []
    for ob in objects:
        fcurves = item_fcurves(ob)
        if fcurves is None:
            continue
        spans: dict[str, list] = {}
        for fc in fcurves:
            n = len(fc.keyframe_points)
            if fc.mute or n == 0:
                continue
            co = np.empty(2 * n, dtype=np.float64)
            fc.keyframe_points.foreach_get("co", co)
            span = spans.setdefault(fc.data_path, [np.inf, -np.inf])
            span[0] = min(span[0], co[0::2].min())
            span[1] = max(span[1], co[0::2].max())
        candidates = [(ob, "")]
        if ob.pose is not None:
            candidates += [(pb, f'pose.bones["{bpy.utils.escape_identifier(pb.name)}"].')
                           for pb in ob.pose.bones]
        for item, prefix in candidates:
            found = [spans[p] for p in _transform_paths(item, prefix) if p in spans]
            if found and max(s[1] for s in found) - min(s[0] for s in found) > 1e-6:
                out.append(item)
    return out


def refine(items, **options) -> Report:
    """Refine ``items`` (objects, pose bones or ``(armature, bone name)`` pairs) with the
    options given by name (``scheme="four_point"``, ``rounds=2``, ``tension=0.05``, ...:
    the option table; enum values in any case); the others take the table's defaults.

    Returns a :class:`Report`. Raises ValueError naming a bad or unknown option, and
    TypeError / ValueError for a bad item, before anything is read.
    """
    opts = make_options(**options)
    return refine_with(resolve_items(items), opts)


def refine_with(items, options: Options, *, progress=None, scene=None,
                per_item=None) -> Report:
    """Refine objects and pose bones with :class:`~liesub_addon.blender.refine.Options`
    (not checked against the table again); ``progress(i)`` is called after item i is read;
    ``scene`` for the ``PREVIEW`` frame range (default: the context's scene). ``per_item``:
    None, or per item the Options it is refined (and recorded) with instead (a fit's model
    chosen per item; items playing one action get one Options). See :func:`refine`."""
    start = time.perf_counter()
    controls.adopt_slotless_records()
    report, scheme = new_report(items, options)
    reports = report.items
    plans = []
    if items:
        try:
            # Linked items are read from their control keys (derive.py, controls.py).
            links, actions, index = derive.prepare(items)
            outcomes = _plan_each(items, options, progress, scene, actions, per_item)
        except (ChannelError, plan.PlanError) as err:
            # A refusal of the whole run (a shared action, an unusable frame range): the
            # item it names fails (else the first), the others are not written.
            named = [rep for rep in reports if rep.label == err.item]
            outcomes = [err if rep is (named or reports)[0] else None for rep in reports]
        for rep, outcome in zip(reports, outcomes, strict=True):
            if outcome is None:
                rep.status = "not_written"
            elif isinstance(outcome, plan.SharedResult):
                rep.notes.append(f"refined once with {outcome.leader.keys.label} (one action)")
            elif isinstance(outcome, plan.RefinedItem):
                keys = outcome.keys
                rep.keys_read = len(keys.times)
                rep.rotation_mode = keys.rotation_mode
                rep.cyclic = bool(keys.cyclic)
                rep.group = outcome.group
                if outcome.note:
                    rep.notes.append(outcome.note)
                if outcome.refined.monotone_fallback:
                    rep.notes.append(FALLBACK_NOTE)
                rep.sign_flips = int(keys.sign_flips)
                for warning in (plan.drivers_warning(keys), plan.simulation_warning(keys)):
                    if warning:
                        rep.warnings.append(warning)
                if outcome.shared_with:
                    rep.notes.append(f"refined once for {', '.join(outcome.shared_with)} "
                                     "(one action)")
                plans.append((rep, outcome))
            else:
                not_planned(rep, outcome)
    if plans and not report.failed:
        try:
            counts: list = []
            if any(p.copies is not None and p.copies.done for _, p in plans):
                # Single-user copies made while planning are their items' control actions
                # now: the links again.
                links, _, index = derive.prepare(items)
            done = derive.write_refined([p for _, p in plans], links, index, options, counts)
            followers: dict = {}
            for item, outcome in zip(items, outcomes, strict=True):
                if isinstance(outcome, plan.SharedResult):
                    followers.setdefault(id(outcome.leader), (outcome.leader, []))[1].append(
                        item)
            for leader, shared in followers.values():
                derive.share(leader.keys.item, shared)
            report.keys_written = done.keys_written
        except ChannelError as err:
            for rep, _ in plans:
                rep.status = "not_written"
                if rep.label == err.label:
                    rep.status = "failed"
                    rep.errors.append(str(err))
            if not report.failed:  # the error names no item of the run
                plans[0][0].status = "failed"
                plans[0][0].errors.append(str(err))
        else:
            for (rep, _), count in zip(plans, counts, strict=True):
                rep.keys_written = count
            for warning in done.warnings:      # each an ItemWarning naming its item
                for rep, _ in plans:
                    if warning.label == rep.label:
                        rep.warnings.append(str(warning))
    if report.failed:  # items sharing a refined item's result were not written either
        for rep in reports:
            if rep.status == "refined":
                rep.status = "not_written"
    _finish(report, options, scheme)
    report.seconds = time.perf_counter() - start
    return report



def _plan_each(items, options, progress, scene, actions, per_item) -> list:
    """:func:`.refine.plan.plan_each` of ``items``; with ``per_item``, once per distinct
    Options, each refined item remembering its own (``RefinedItem.options``)."""
    if per_item is None:
        return plan.plan_each(items, options, progress, prepare=True, scene=scene,
                              actions=actions)
    kinds: dict = {}
    for i, opts in enumerate(per_item):
        kinds.setdefault(opts, []).append(i)
    outcomes: list = [None] * len(items)
    for opts, members in kinds.items():
        done = plan.plan_each([items[i] for i in members], opts, None, prepare=True,
                              scene=scene, actions=[actions[i] for i in members])
        for i, outcome in zip(members, done, strict=True):
            if isinstance(outcome, plan.RefinedItem):
                outcome.options = opts
            outcomes[i] = outcome
    return outcomes

def _finish(report: Report, options, scheme) -> None:
    refined = settle(report, "refined", "no selected item has two or more keys")
    if not refined:
        return
    fallback = [r.label for r in refined if FALLBACK_NOTE in r.notes]
    if fallback:
        report.notes.append("monotone time fallback used for " + ", ".join(fallback)
                            + " (very uneven key spacing)")
    report.notes.extend(n for r in refined for n in r.notes if n != FALLBACK_NOTE)
    note = plan.sign_flips_note([(r.label, r.sign_flips) for r in refined if r.sign_flips])
    if note:
        report.notes.append(note)
    report.message = plan.summary_message(report, options, scheme)


def control_step(step: str, items):
    """``"restore"`` or ``"freeze"`` the given items (objects, pose bones or ``(armature,
    bone name)`` pairs; see :func:`.derive.restore`, :func:`.derive.freeze`); returns
    what was done (``.changed``: the labels of the items or IDs changed; ``.skipped``: a
    message for each item that is not refined by LieSub)."""
    steps_by_name = {"restore": derive.restore, "freeze": derive.freeze}
    if step not in steps_by_name:
        raise ValueError(f"step must be 'restore' or 'freeze', not {step!r}")
    items = resolve_items(items)
    controls.adopt_slotless_records()
    index = controls.generated_index()
    why = [_not_refined(item, index) for item in items]   # read before the step changes it
    out = steps_by_name[step](items)
    out.skipped.extend(message for item, message in zip(items, why, strict=True)
                       if item_label(item) not in out.changed
                       and item.id_data.name not in out.changed)
    return out


def _not_refined(item, index) -> str:
    """Why a control step leaves an item alone: it is not refined by LieSub (an armature
    object whose bones are: the bones are the items)."""
    label = item_label(item)
    if isinstance(item, bpy.types.Object) and item.type == "ARMATURE" and item.pose and any(
            (link := controls.link_of(pb, index)) is not None and link.record is not None
            for pb in item.pose.bones):
        return (f"{label}: not refined by LieSub; its bones are: give the pose bones (or "
                f"(armature, bone name) pairs) as the items")
    return f"{label}: not refined by LieSub"
