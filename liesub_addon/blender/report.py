"""What a run did: :class:`Report` and :class:`ItemReport`, their JSON form and schema.

Every run (refine, fit; :mod:`.run`, :mod:`.fit.run`) starts its report with
:func:`new_report`, fills each item's with what happened and ends with :func:`settle`.
The dictionary form (:meth:`Report.to_dict`, :data:`REPORT_SCHEMA`) is the JSON report of
the batch command.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import bpy

from ..options import BY_NAME, CORE_SCHEMES, OPTIONS, REFINE
from ..run_options import Options
from .items import ChannelError, item_label
from .refine.messages import scheme_verdict

__all__ = ["FALLBACK_NOTE", "FIT_FIELDS", "ITEM_SCHEMA", "REPORT_SCHEMA", "SCHEMA_VERSION",
           "ItemReport", "Report", "item_report", "new_report", "not_planned",
           "options_dict", "settle"]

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
              "fit_armature_distance", "fit_armature_angle", "fit_armature_frame_distance",
              "fit_armature_frame_angle", "fit_armature_met", "fit_tightened",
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
        "fit_armature_distance": _NUMBER,
        "fit_armature_angle": _NUMBER,
        "fit_armature_frame_distance": _NUMBER,
        "fit_armature_frame_angle": _NUMBER,
        "fit_armature_met": {"type": ["boolean", "null"]},
        "fit_tightened": _COUNT,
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
    # its worst error in the armature (the parent's world for an object): at its head, its
    # tail and the heads of its child bones, under its own and its fitted parents' fits
    # (millimetres, degrees, the frames), whether the tolerance holds there, and how many
    # times it was fitted again with a tightened tolerance to hold it
    fit_armature_distance: float | None = None
    fit_armature_angle: float | None = None
    fit_armature_frame_distance: float | None = None
    fit_armature_frame_angle: float | None = None
    fit_armature_met: bool | None = None
    fit_tightened: int | None = None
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


def options_dict(options: Options) -> dict:
    """The options as JSON-ready data: the tension as a fraction string (the standard one
    when none was given; None for a scheme without a tension), the end rule the one used
    (REFLECT for a scheme that is not interpolatory)."""
    out = {}
    for option in OPTIONS:
        value = getattr(options, option.name)
        if option.name == "tension":
            value = options.used_tension()
            value = None if value is None else str(value)
        elif option.name == "ends":
            value = options.core_ends().upper()
        out[option.name] = value
    return out


def item_report(item) -> ItemReport:
    """A blank report of one object or pose bone (its label, kind, names, rotation mode)."""
    if isinstance(item, bpy.types.PoseBone):
        return ItemReport(label=item_label(item), kind="bone",
                          object=item.id_data.name, bone=item.name,
                          rotation_mode=item.rotation_mode)
    return ItemReport(label=item_label(item), kind="object", object=item.name,
                      bone=None, rotation_mode=item.rotation_mode)


def new_report(items, options: Options, operation: str = REFINE) -> tuple[Report, object]:
    """The report a run of ``operation`` (``"refine"`` or ``"fit"``) on ``items`` starts
    with (status ``"nothing"``, a blank :class:`ItemReport` per item), and the core scheme
    of ``options``."""
    scheme = options.core_scheme()
    report = Report(
        status="nothing", message="", scheme=CORE_SCHEMES[options.scheme],
        scheme_label=options.label(), options=options_dict(options), rounds=options.rounds,
        group=options.group, verdict=scheme_verdict(scheme),
        items=[item_report(item) for item in items], operation=operation,
    )
    return report, scheme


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
