"""One refinement run: items and options -> read, refine, write -> a :class:`Report`.

The implementation of :mod:`liesub_addon.api` (which documents it for scripts); the operator
and the batch command call :func:`refine_with`. The report's dictionary form and its schema
(:data:`REPORT_SCHEMA`) are the JSON report of the batch command.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import bpy
import numpy as np

from ..options import (
    BY_NAME,
    FIT,
    MODEL_OPTIONS,
    OPTIONS,
    REFINE,
    OptionError,
    check_options,
    operation_defaults,
)
from . import controls, derive
from . import refine as steps
from .compat import item_fcurves
from .items import ChannelError, item_label

#: Version of the report's dictionary form (:meth:`Report.to_dict`); it changes when a
#: field is renamed, removed or changes meaning (new fields keep it).
SCHEMA_VERSION = 1

#: The note of an item whose key times were refined by the monotone fallback rule.
FALLBACK_NOTE = "monotone time fallback used (very uneven key spacing)"

_ITEM_STATUSES = ("refined", "skipped", "failed", "not_written")
_RUN_STATUSES = ("refined", "skipped", "failed", "nothing")

_STRINGS = {"type": "array", "items": {"type": "string"}}
_COUNT = {"type": ["integer", "null"], "minimum": 0}
_NUMBER = {"type": ["number", "null"]}

#: The fields of an item's fit (:func:`liesub_addon.api.fit`; None or empty otherwise):
#: control poses, dense keys read, the worst distance (millimetres at the scene's unit
#: scale) and angle (degrees) between the dense keys and the refined motion and the frames
#: where they are, the frames where the motion was split at impacts, and whether both
#: tolerances hold on every dense frame.
FIT_FIELDS = ("fit_controls", "fit_dense_keys", "fit_error_distance", "fit_frame_distance",
              "fit_error_angle", "fit_frame_angle", "fit_splits", "fit_met",
              "fit_noise_distance", "fit_noise_angle", "fit_tolerance_distance",
              "fit_tolerance_angle", "fit_chain_distance", "fit_chain_angle",
              "fit_model_choice")

_MODEL = {"scheme": {"enum": ["four_point", "cubic_bspline", "bspline"]},
          "degree": {"type": "integer", "minimum": 1},
          "group": {"enum": ["SE3", "SO3xR3"]},
          "ends": {"enum": ["reflect", "extrapolate"]},
          "overhang": {"type": "integer", "minimum": 0},
          "rounds": {"type": "integer", "minimum": 0}}
_CANDIDATE = {"type": "object", "additionalProperties": False,
              "required": [*_MODEL, "stage", "frames", "count", "numbers", "met", "error",
                           "error_translation", "error_rotation", "seconds"],
              "properties": {**_MODEL, "stage": {"enum": ["exact", "screen", "probe",
                                                          "pruned", "final", "polish"]},
                             "frames": {"type": "integer", "minimum": 0},
                             "count": {"type": "integer", "minimum": 0},
                             "numbers": {"type": "integer", "minimum": 0},
                             "met": {"type": "boolean"}, "error": {"type": "number"},
                             "error_translation": {"type": "number"},
                             "error_rotation": {"type": "number"},
                             "seconds": {"type": "number", "minimum": 0}}}
#: An item's ``fit_model_choice`` (fit_model AUTO; None otherwise): the model chosen
#: (:meth:`liesub_addon.core.model.ModelChoice.record`), why, and every candidate tried.
MODEL_CHOICE_SCHEMA = {
    "type": ["object", "null"], "additionalProperties": False,
    "required": [*_MODEL, "count", "numbers", "per_control", "exact", "reason", "seconds",
                 "screened_every", "candidates"],
    "properties": {**_MODEL, "count": {"type": "integer", "minimum": 0},
                   "numbers": {"type": "integer", "minimum": 0},
                   "per_control": {"type": "integer", "minimum": 1},
                   "exact": {"type": "boolean"}, "reason": {"type": "string"},
                   "seconds": {"type": "number", "minimum": 0},
                   "screened_every": {"type": "integer", "minimum": 1},
                   "candidates": {"type": "array", "items": _CANDIDATE}},
}

#: The schema of :meth:`ItemReport.to_dict` (a JSON-schema subset: type, properties,
#: required, additionalProperties, items, enum, minimum).
ITEM_SCHEMA = {
    "type": "object",
    "required": ["label", "kind", "object", "bone", "status", "keys_read", "rotation_mode",
                 "cyclic", "keys_written", "group", "sign_flips", "notes", "warnings",
                 "errors", *FIT_FIELDS],
    "additionalProperties": False,
    "properties": {
        "label": {"type": "string"},
        "kind": {"enum": ["object", "bone"]},
        "object": {"type": "string"},
        "bone": {"type": ["string", "null"]},
        "status": {"enum": list(_ITEM_STATUSES)},
        "keys_read": {"type": ["integer", "null"], "minimum": 0},
        "rotation_mode": {"type": ["string", "null"]},
        "cyclic": {"type": ["boolean", "null"]},
        "keys_written": {"type": "integer", "minimum": 0},
        "group": {"enum": ["SE3", "SO3xR3", None]},
        "sign_flips": {"type": "integer", "minimum": 0},
        "notes": _STRINGS,
        "warnings": _STRINGS,
        "errors": _STRINGS,
        "fit_controls": _COUNT,
        "fit_dense_keys": _COUNT,
        "fit_error_distance": _NUMBER,
        "fit_frame_distance": _NUMBER,
        "fit_error_angle": _NUMBER,
        "fit_frame_angle": _NUMBER,
        "fit_splits": {"type": "array", "items": {"type": "number"}},
        "fit_met": {"type": ["boolean", "null"]},
        "fit_noise_distance": _NUMBER,
        "fit_noise_angle": _NUMBER,
        "fit_tolerance_distance": _NUMBER,
        "fit_tolerance_angle": _NUMBER,
        "fit_chain_distance": _NUMBER,
        "fit_chain_angle": _NUMBER,
        "fit_model_choice": MODEL_CHOICE_SCHEMA,
    },
}

#: The schema of :meth:`Report.to_dict`.
REPORT_SCHEMA = {
    "type": "object",
    "required": ["schema", "version", "operation", "status", "message", "scheme",
                 "scheme_label", "options", "rounds", "group", "verdict", "keys_written",
                 "seconds", "notes", "items"],
    "additionalProperties": False,
    "properties": {
        "schema": {"enum": ["liesub.report"]},
        "version": {"enum": [SCHEMA_VERSION]},
        "operation": {"enum": ["refine", "fit"]},
        "status": {"enum": list(_RUN_STATUSES)},
        "message": {"type": "string"},
        "scheme": {"type": "string"},
        "scheme_label": {"type": "string"},
        "options": {
            "type": "object",
            "required": [o.name for o in OPTIONS],
            "additionalProperties": False,
            "properties": {
                o.name: {"type": {"enum": "string", "int": "integer", "bool": "boolean"}.get(
                    o.kind, ["string", "null"] if o.name == "tension" else "number")}
                for o in OPTIONS
            },
        },
        "rounds": {"type": "integer", "minimum": 1},
        "group": {"enum": list(BY_NAME["group"].identifiers)},
        "verdict": {"type": "string"},
        "keys_written": {"type": "integer", "minimum": 0},
        "seconds": {"type": "number", "minimum": 0},
        "notes": _STRINGS,
        "items": {"type": "array", "items": ITEM_SCHEMA},
    },
}


@dataclass(slots=True)
class ItemReport:
    """What happened to one item.

    ``status``: ``"refined"`` (written), ``"skipped"`` (fewer than two keys; a warning),
    ``"failed"`` (an error; nothing of the run was written) or ``"not_written"`` (it could
    be refined but another item failed). ``keys_read`` is the number of distinct key times
    read (a cycle's closing key not counted), ``keys_written`` the keys written on all its
    F-curves, ``group`` the core group used (``"SE3"`` or ``"SO3xR3"``).
    """

    label: str
    kind: str  # "object" or "bone"
    object: str  # the object's name (the armature's for a bone)
    bone: str | None
    status: str = "refined"
    keys_read: int | None = None
    rotation_mode: str | None = None
    cyclic: bool | None = None
    keys_written: int = 0
    group: str | None = None
    sign_flips: int = 0  # consecutive quaternion keys of opposite signs, read as poses
    notes: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    fit_controls: int | None = None       # a fit's fields (FIT_FIELDS): see api.fit
    fit_dense_keys: int | None = None
    fit_error_distance: float | None = None
    fit_frame_distance: float | None = None
    fit_error_angle: float | None = None
    fit_frame_angle: float | None = None
    fit_splits: list[float] = field(default_factory=list)
    fit_met: bool | None = None
    fit_noise_distance: float | None = None
    fit_noise_angle: float | None = None
    fit_tolerance_distance: float | None = None
    fit_tolerance_angle: float | None = None
    fit_chain_distance: float | None = None   # a bone with fitted parents, in the armature
    fit_chain_angle: float | None = None
    fit_model_choice: dict | None = None      # fit_model AUTO: the model chosen, and why

    def to_dict(self) -> dict:
        out = {name: getattr(self, name) for name in ITEM_SCHEMA["required"]}
        for name in ("notes", "warnings", "errors", "fit_splits"):
            out[name] = list(out[name])
        return out


@dataclass(slots=True)
class Report:
    """What one refinement did (:func:`refine`); :meth:`to_dict` is its JSON form.

    ``status``: ``"refined"`` every item was refined; ``"skipped"`` some items were skipped
    and the others refined; ``"failed"`` an item failed and nothing was written;
    ``"nothing"`` no item was given, or every item was skipped. ``scheme`` is the core
    registry name, ``scheme_label`` with its tension or degree, ``verdict`` the Theorem 5
    smoothness verdict of the scheme, ``options`` the options used (the tension as a
    fraction string, None for the standard one), ``seconds`` the time taken. ``operation``:
    ``"refine"``, or ``"fit"`` for a fit (:func:`liesub_addon.api.fit`, whose items have
    the fit fields, :data:`FIT_FIELDS`).
    """

    status: str
    message: str
    scheme: str
    scheme_label: str
    options: dict
    rounds: int
    group: str
    verdict: str
    keys_written: int = 0
    seconds: float = 0.0
    items: list[ItemReport] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # the items' notes, as the message has them
    operation: str = "refine"  # "refine" (api.refine) or "fit" (api.fit)

    @property
    def ok(self) -> bool:
        """True when nothing failed (skipped items allowed)."""
        return self.status != "failed"

    def with_status(self, status: str) -> list[ItemReport]:
        return [item for item in self.items if item.status == status]

    @property
    def refined(self) -> list[ItemReport]:
        return self.with_status("refined")

    @property
    def skipped(self) -> list[ItemReport]:
        return self.with_status("skipped")

    @property
    def failed(self) -> list[ItemReport]:
        return self.with_status("failed")

    @property
    def errors(self) -> list[str]:
        return [e for item in self.items for e in item.errors]

    @property
    def warnings(self) -> list[str]:
        return [w for item in self.items for w in item.warnings]

    def to_dict(self) -> dict:
        """The report as JSON-ready data, with ``schema`` and ``version``
        (:data:`REPORT_SCHEMA`)."""
        return {
            "schema": "liesub.report",
            "version": SCHEMA_VERSION,
            "operation": self.operation,
            "status": self.status,
            "message": self.message,
            "scheme": self.scheme,
            "scheme_label": self.scheme_label,
            "options": dict(self.options),
            "rounds": self.rounds,
            "group": self.group,
            "verdict": self.verdict,
            "keys_written": self.keys_written,
            "seconds": self.seconds,
            "notes": list(self.notes),
            "items": [item.to_dict() for item in self.items],
        }


# ------------------------------------------------------------------------------ options
def make_options(operation: str = REFINE, **options) -> steps.Options:
    """:class:`liesub_addon.blender.refine.Options` from options given by name, checked
    against the table (:func:`liesub_addon.options.check_options`); the others take the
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
    options_ = steps.Options(**values)
    try:
        options_.core_scheme()
    except (ValueError, TypeError) as err:
        name = "tension" if options_.scheme in ("FOUR_POINT", "DFH") else "scheme"
        raise OptionError(name, str(err)) from err
    return options_


def options_dict(options: steps.Options) -> dict:
    """The options as JSON-ready data: the tension as a fraction string (the standard one
    when none was given; None for a scheme without a tension), the end rule the one used
    (REFLECT for a scheme that is not interpolatory)."""
    out = {}
    for option in OPTIONS:
        value = getattr(options, option.name)
        if option.name == "tension":
            if options.scheme in steps.STANDARD_TENSION:
                value = str(steps.STANDARD_TENSION[options.scheme] if value is None else value)
            else:
                value = None
        elif option.name == "ends":
            value = options.core_ends().upper()
        out[option.name] = value
    return out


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


def _item_report(item) -> ItemReport:
    if isinstance(item, bpy.types.PoseBone):
        return ItemReport(label=item_label(item), kind="bone",
                          object=item.id_data.name, bone=item.name,
                          rotation_mode=item.rotation_mode)
    return ItemReport(label=item_label(item), kind="object", object=item.name,
                      bone=None, rotation_mode=item.rotation_mode)


def refine(items, **options) -> Report:
    """Refine ``items`` (objects, pose bones or ``(armature, bone name)`` pairs) with the
    options given by name (``scheme="four_point"``, ``rounds=2``, ``tension=0.05``, ...:
    the option table; enum values in any case); the others take the table's defaults.

    Returns a :class:`Report`. Raises ValueError naming a bad or unknown option, and
    TypeError / ValueError for a bad item, before anything is read.
    """
    opts = make_options(**options)
    return refine_with(resolve_items(items), opts)


def refine_with(items, options: steps.Options, *, progress=None, scene=None,
                per_item=None) -> Report:
    """Refine objects and pose bones with :class:`~liesub_addon.blender.refine.Options`
    (not checked against the table again); ``progress(i)`` is called after item i is read;
    ``scene`` for the ``PREVIEW`` frame range (default: the context's scene). ``per_item``:
    None, or per item the Options it is refined (and recorded) with instead (a fit's model
    chosen per item; items playing one action get one Options). See :func:`refine`."""
    start = time.perf_counter()
    controls.adopt_slotless_records()
    scheme = options.core_scheme()
    reports = [_item_report(item) for item in items]
    report = Report(
        status="nothing", message="", scheme=steps.CORE_SCHEMES[options.scheme],
        scheme_label=steps.scheme_label(options), options=options_dict(options),
        rounds=options.rounds, group=options.group, verdict=steps.scheme_verdict(scheme),
        items=reports,
    )
    plans = []
    if items:
        try:
            # Linked items are read from their control keys (derive.py, controls.py).
            links, actions, index = derive.prepare(items)
            outcomes = _plan_each(items, options, progress, scene, actions, per_item)
        except (ChannelError, steps.PlanError) as err:
            # A refusal of the whole run (a shared action, an unusable frame range): the
            # item it names fails (else the first), the others are not written.
            named = [rep for rep in reports if str(err).startswith(rep.label + ": ")]
            outcomes = [err if rep is (named or reports)[0] else None for rep in reports]
        for rep, outcome in zip(reports, outcomes, strict=True):
            if outcome is None:
                rep.status = "not_written"
            elif isinstance(outcome, steps.SharedResult):
                rep.notes.append(f"refined once with {outcome.leader.keys.label} (one action)")
            elif isinstance(outcome, steps.RefinedItem):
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
                for warning in (steps.drivers_warning(keys), steps.simulation_warning(keys)):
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
                if isinstance(outcome, steps.SharedResult):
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
            for warning in done.warnings:      # each names its item first
                for rep, _ in plans:
                    if warning.startswith(rep.label + ": "):
                        rep.warnings.append(warning)
    if report.failed:  # items sharing a refined item's result were not written either
        for rep in reports:
            if rep.status == "refined":
                rep.status = "not_written"
    _finish(report, options, scheme)
    report.seconds = time.perf_counter() - start
    return report


def _plan_each(items, options, progress, scene, actions, per_item) -> list:
    """:func:`.refine.plan_each` of ``items``; with ``per_item``, once per distinct Options,
    each refined item remembering its own (``RefinedItem.options``)."""
    if per_item is None:
        return steps.plan_each(items, options, progress, prepare=True, scene=scene,
                               actions=actions)
    kinds: dict = {}
    for i, opts in enumerate(per_item):
        kinds.setdefault(opts, []).append(i)
    outcomes: list = [None] * len(items)
    for opts, members in kinds.items():
        done = steps.plan_each([items[i] for i in members], opts, None, prepare=True,
                               scene=scene, actions=[actions[i] for i in members])
        for i, outcome in zip(members, done, strict=True):
            if isinstance(outcome, steps.RefinedItem):
                outcome.options = opts
            outcomes[i] = outcome
    return outcomes


def not_planned(rep, outcome) -> None:
    """An item's report when it got no plan: ``skipped`` with a warning for too few keys,
    else ``failed`` with the error ``outcome``."""
    if isinstance(outcome, ChannelError) and outcome.too_few_keys:
        rep.status = "skipped"
        rep.warnings.append(str(outcome))
    else:
        rep.status = "failed"
        rep.errors.append(str(outcome))


def settle(report: Report, verb: str, none_text: str) -> list:
    """The run's status from its items: ``failed`` / ``nothing`` (with their message) or
    ``skipped`` / ``refined``; returns the items changed (empty when there are none)."""
    if report.failed:
        report.status = "failed"
        report.message = "Nothing changed: " + "; ".join(report.errors)
        return []
    changed = report.refined
    if not changed:
        report.status = "nothing"
        report.message = (f"Nothing {verb}: no item given" if not report.items else
                          f"Nothing {verb}: {none_text}")
        return []
    report.status = "skipped" if report.skipped else "refined"
    return changed


def _finish(report: Report, options, scheme) -> None:
    refined = settle(report, "refined", "no selected item has two or more keys")
    if not refined:
        return
    fallback = [r.label for r in refined if FALLBACK_NOTE in r.notes]
    if fallback:
        report.notes.append("monotone time fallback used for " + ", ".join(fallback)
                            + " (very uneven key spacing)")
    report.notes.extend(n for r in refined for n in r.notes if n != FALLBACK_NOTE)
    note = steps.sign_flips_note([(r.label, r.sign_flips) for r in refined if r.sign_flips])
    if note:
        report.notes.append(note)
    summary = steps.RunSummary(items=[r.label for r in refined],
                               keys_written=report.keys_written, notes=report.notes,
                               warnings=[w for r in refined for w in r.warnings])
    report.message = steps.summary_message(summary, options, scheme)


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
