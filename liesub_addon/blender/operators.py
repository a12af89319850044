"""The refine operator ``anim.liesub_subdivide`` and the preview toggle ``anim.liesub_preview``.

The operator reads the keyed transforms of the selected objects (Object Mode) or pose bones
(Pose Mode) through :mod:`.read`, refines every item with
:func:`liesub_addon.core.refine_keys` (the log-exponential scheme T of the paper, (3.6)-(3.7),
on SE(3) or SO(3) x R^3, scale in the positive-scale group), and only when every item was
computed without error writes the dense keys back. One undo step; a redo panel.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction

import bpy
import numpy as np
from bpy.props import FloatProperty, StringProperty

from ..core import path_differences
from ..core.analysis import verdict as _theorem5_verdict
from ..core.groups import SE3
from ..core.schemes import Scheme, as_fraction, get_scheme
from ..core.subdivide import KeysError, refine_many
from . import preferences
from .items import ChannelError, selected_items
from .preferences import DEGREE_SCHEMES, STANDARD_TENSION, TENSION_SCHEMES
from .read import read_items
from .write import write_items

#: What the last run of ``anim.liesub_subdivide`` did (for scripts, the batch entry and
#: tests): a :class:`RunSummary`, or None before the first run.
LAST_RUN = None


# ---------------------------------------------------------------------------------- options
@dataclass(frozen=True)
class Options:
    """Refine options, independent of where they come from (operator, preferences, batch)."""

    scheme: str = "CUBIC_BSPLINE"
    degree: int = 3
    tension: Fraction | None = None  # None: the scheme's standard tension
    rounds: int = 3
    group: str = "SE3"
    cyclic: str = "AUTO"
    key_placement: str = "SUBDIVISION"
    keep_original: bool = True
    shortest_rotation: bool = False

    @classmethod
    def from_settings(cls, settings) -> Options:
        """From a settings block (add-on preferences or ``WindowManager.liesub``)."""
        values = {name: getattr(settings, name) for name in preferences.OPTION_NAMES}
        if settings.scheme in TENSION_SCHEMES:
            values["tension"] = tension_fraction(preferences.tension_for(settings, settings.scheme))
        return cls(**values)

    def core_scheme(self) -> Scheme:
        """The :class:`~liesub_addon.core.schemes.Scheme` these options name."""
        return make_scheme(self.scheme, self.degree, self.tension)

    @property
    def core_group(self) -> str:
        return "SO3xR3" if self.group == "SO3_R3" else "SE3"


def tension_fraction(value) -> Fraction:
    """A tension from a float property, read at the precision a float property has.

    Blender stores float properties in single precision; ``0.05`` comes back as
    ``0.0500000007...``. Seven significant digits recover what was typed (``1/20``), so the
    exact analysis sees the intended rational number.
    """
    return as_fraction(f"{float(value):.7g}", "tension")


def make_scheme(scheme: str, degree: int = 3, tension=None) -> Scheme:
    """The core scheme for an operator ``scheme`` identifier (``'CUBIC_BSPLINE'``, ...)."""
    if scheme in TENSION_SCHEMES:
        w = STANDARD_TENSION[scheme] if tension is None else as_fraction(tension, "tension")
        return Scheme.four_point(w) if scheme == "FOUR_POINT" else Scheme.dfh(w)
    if scheme == "BSPLINE":
        return Scheme.bspline(int(degree))
    names = {"CUBIC_BSPLINE": "cubic_bspline", "CHAIKIN": "chaikin", "SIX_POINT": "six_point"}
    if scheme not in names:
        raise ValueError(f"unknown scheme {scheme!r}")
    return get_scheme(names[scheme])


def scheme_label(options: Options) -> str:
    """A short human name: ``cubic_bspline``, ``four_point (w = 1/16)``, ``bspline (degree 5)``."""
    base = {"CUBIC_BSPLINE": "cubic_bspline", "BSPLINE": "bspline", "CHAIKIN": "chaikin",
            "FOUR_POINT": "four_point", "DFH": "dfh", "SIX_POINT": "six_point"}[options.scheme]
    if options.scheme in TENSION_SCHEMES:
        w = STANDARD_TENSION[options.scheme] if options.tension is None else options.tension
        return f"{base} (w = {w})"
    if options.scheme in DEGREE_SCHEMES:
        return f"{base} (degree {options.degree})"
    return base


def scheme_verdict(scheme: Scheme) -> str:
    """The smoothness verdict of the scheme's log-exponential analogue (Theorem 5)."""
    return _theorem5_verdict(scheme)


# ------------------------------------------------------------------------------- planning
class PlanError(ValueError):
    """A selected item cannot be refined; the message names it."""


@dataclass
class Plan:
    """One item, read and refined, waiting to be written."""

    keys: object  # read.ItemKeys
    group: str  # core group used: "SE3" or "SO3xR3"
    refined: object  # core.RefinedKeys
    note: str | None = None  # why the group differs from the chosen one


@dataclass
class RunSummary:
    items: list[str] = field(default_factory=list)  # labels of the refined items
    keys_written: int = 0
    skipped: list[str] = field(default_factory=list)  # messages of items left alone
    notes: list[str] = field(default_factory=list)
    message: str = ""


def choose_group(keys, group: str) -> tuple[str, str | None]:
    """The core group for an item, from the chosen group and which channels are keyed.

    SE(3) couples rotation and translation; it is used only when every location component
    is keyed. Location partly keyed: SO(3) x R^3, where each location component follows the
    linear rule on its own, so an unkeyed component stays exactly constant. Location not
    keyed at all: SO(3) x R^3 too (the translation is constant and is not written).
    """
    if group == "SO3_R3":
        return "SO3xR3", None
    loc = tuple(keys.keyed.get("location", ()))
    if loc and all(loc):
        return "SE3", None
    if any(loc):
        return "SO3xR3", f"SO(3) x R3 used for {keys.label} because location is partly keyed"
    return "SO3xR3", None


#: Above this ratio of a twist's translational part to the translation it produces (see
#: :meth:`SE3.stretch`; at most pi/2 for turns up to 180 degrees) an item is refined in
#: SO(3) x R3 instead of SE(3).
SCREW_STRETCH_LIMIT = 8.0


def item_group(keys, options: Options):
    """The core group and the spin-aware differences of one item, and a note if any."""
    group, note = choose_group(keys, options.group)
    differences = None
    if not options.shortest_rotation and keys.segment_samples is not None:
        differences = path_differences(keys.segment_samples, group)
        if group == "SE3" and np.any(SE3.stretch(differences) > SCREW_STRETCH_LIMIT):
            # A keyed whole turn that also travels sideways has no reasonable screw motion.
            group = "SO3xR3"
            differences = path_differences(keys.segment_samples, group)
            note = (f"SO(3) x R3 used for {keys.label}: a keyed full turn with sideways "
                    "travel has no screw motion")
    return group, differences, note


def refine_batch(batch, options: Options, scheme: Scheme) -> list[Plan]:
    """Refine items of one kind (same key count, cycle flag and group) in one core call.

    ``batch`` is a list of ``(keys, group, differences, note)``; every item in it has
    differences, or none has.
    """
    keys0, group = batch[0][0], batch[0][1]
    diffs = None if batch[0][2] is None else np.stack([b[2] for b in batch])
    period = [b[0].period for b in batch] if keys0.cyclic else None
    try:
        refined = refine_many(
            np.stack([b[0].times for b in batch]),
            np.stack([b[0].poses for b in batch]),
            np.stack([b[0].scales for b in batch]),
            scheme,
            options.rounds,
            group=group,
            closed=keys0.cyclic,
            period=period,
            differences=diffs,
            placement=options.key_placement.lower(),
        )
    except KeysError as err:
        label = batch[err.index][0].label if err.index is not None else keys0.label
        message = str(err).split(": ", 1)[1] if err.index is not None else str(err)
        raise PlanError(f"{label}: {message}") from err
    except (ValueError, FloatingPointError) as err:
        raise PlanError(f"{keys0.label}: {err}") from err
    return [Plan(keys=k, group=g, refined=r, note=note)
            for (k, g, _, note), r in zip(batch, refined, strict=True)]


def plan_items(items, options: Options, progress=None):
    """Read and refine every item; returns ``(plans, skipped)``.

    Raises :class:`.items.ChannelError` or :class:`PlanError` for the first item with a
    problem (NaN keys, bad scale, linked data, ...). Items with fewer than two keys are left
    out and their messages returned in ``skipped``. ``progress(i)`` is called after item i is
    read. Items of the same kind (key count, cycle, group, spins or not) are refined together
    in one vectorized core call.
    """
    scheme = options.core_scheme()
    read, skipped = [], []
    results = read_items(
        items, cyclic=options.cyclic, sample_spins=not options.shortest_rotation
    )
    for i, keys in enumerate(results):
        if isinstance(keys, ChannelError):
            if getattr(keys, "too_few_keys", False):
                skipped.append(str(keys))
                continue
            raise keys
        read.append((keys, *item_group(keys, options)))
        if progress is not None:
            progress(i + 1)
    batches: dict[tuple, list] = {}
    for entry in read:
        keys, group, differences, _ = entry
        kind = (len(keys.times), bool(keys.cyclic), group, differences is None)
        batches.setdefault(kind, []).append(entry)
    planned = {}
    for batch in batches.values():
        for entry, plan in zip(batch, refine_batch(batch, options, scheme), strict=True):
            planned[id(entry)] = plan
    return [planned[id(entry)] for entry in read], skipped


def write_plans(plans, keep_original: bool) -> int:
    """Write every plan's dense keys (all outputs are checked before the first write).

    With ``keep_original`` each action is copied once, before its first item is written,
    so items sharing an action (pose bones of one armature) share one copy that holds all
    of their original keys.
    """
    return write_items(
        [(p.keys, p.refined.times, p.refined.poses, p.refined.scales) for p in plans],
        keep_original=keep_original,
    )


def summary_message(summary: RunSummary, options: Options, scheme: Scheme) -> str:
    n = len(summary.items)
    text = (
        f"Refined {n} item{'s' if n != 1 else ''}, {summary.keys_written} keys written; "
        f"{scheme_label(options)} {scheme_verdict(scheme)}"
    )
    if summary.notes:
        text += "; " + "; ".join(summary.notes)
    return text


# ------------------------------------------------------------------------------- operator
def _option_props(cls):
    """Attach the shared option properties to an operator class (SKIP_SAVE: the defaults
    come from the add-on preferences in invoke, not from the last run)."""
    skip = {"options": {"SKIP_SAVE"}}
    cls.__annotations__ = {
        "scheme": preferences.scheme_prop(**skip),
        "degree": preferences.degree_prop(**skip),
        "tension": FloatProperty(
            name="Tension",
            description=(
                "Tension w of the four-point (standard 1/16) or dual four-point "
                "(standard 1/128) scheme"
            ),
            default=float(STANDARD_TENSION["FOUR_POINT"]),
            min=0.0,
            max=0.25,
            step=0.01,
            precision=6,
            **skip,
        ),
        # Which scheme the tension value was chosen for; when the scheme changes in the redo
        # panel the new scheme's standard tension is used instead of the old scheme's value.
        "tension_scheme": StringProperty(options={"HIDDEN", "SKIP_SAVE"}),
        "rounds": preferences.rounds_prop(**skip),
        "group": preferences.group_prop(**skip),
        "cyclic": preferences.cyclic_prop(**skip),
        "key_placement": preferences.placement_prop(**skip),
        "keep_original": preferences.keep_original_prop(**skip),
        "shortest_rotation": preferences.shortest_rotation_prop(**skip),
    }
    return cls


def _poll_mode(cls, context) -> bool:
    if context.mode not in {"OBJECT", "POSE"}:
        cls.poll_message_set("Works in Object Mode (objects) or Pose Mode (pose bones)")
        return False
    return True


@_option_props
class ANIM_OT_liesub_subdivide(bpy.types.Operator):
    """Refine the keyed transforms of the selected objects or pose bones by Lie group
    subdivision (rotation and translation in SE(3), scale geometrically)"""

    bl_idname = "anim.liesub_subdivide"
    bl_label = "Refine Keys (LieSub)"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        # No UI area needed: runs from scripts and in background mode.
        return _poll_mode(cls, context)

    def invoke(self, context, event):
        prefs = preferences.settings(context)
        props = self.properties
        for name in preferences.OPTION_NAMES:
            if not props.is_property_set(name):
                setattr(self, name, getattr(prefs, name))
        if not props.is_property_set("tension"):
            self.tension = preferences.tension_for(prefs, self.scheme)
            self.tension_scheme = self.scheme
        return self.execute(context)

    def gather_options(self, update: bool = True) -> Options:
        """The options of this run; resolves the tension for the chosen scheme.

        Tension not set: the scheme's standard tension (scripts get the same result
        whatever the preferences say). A tension set for another scheme (the scheme was
        changed in the redo panel) is replaced by the preferences' tension of the new
        scheme. ``update`` writes the value used back into the property.
        """
        tension = None
        if self.scheme in TENSION_SCHEMES:
            props = self.properties
            chosen_for = self.tension_scheme
            if props.is_property_set("tension") and chosen_for in ("", self.scheme):
                tension = tension_fraction(self.tension)
            else:
                if props.is_property_set("tension"):
                    value = preferences.tension_for(preferences.settings(), self.scheme)
                    tension = tension_fraction(value)
                else:
                    tension = STANDARD_TENSION[self.scheme]
                if update:
                    self.tension = float(tension)
            if update:
                self.tension_scheme = self.scheme
        return Options(
            scheme=self.scheme,
            degree=self.degree,
            tension=tension,
            rounds=self.rounds,
            group=self.group,
            cyclic=self.cyclic,
            key_placement=self.key_placement,
            keep_original=self.keep_original,
            shortest_rotation=self.shortest_rotation,
        )

    def execute(self, context):
        global LAST_RUN
        LAST_RUN = None
        options = self.gather_options()
        try:
            scheme = options.core_scheme()
        except (ValueError, TypeError) as err:
            self.report({"ERROR"}, f"Bad scheme options: {err}")
            return {"CANCELLED"}

        items = selected_items(context)
        if not items:
            where = "pose bones (Pose Mode)" if context.mode == "POSE" else "objects"
            self.report(
                {"ERROR"}, f"Nothing selected: select the keyed {where} to refine"
            )
            return {"CANCELLED"}

        wm = context.window_manager
        wm.progress_begin(0, len(items))
        try:
            plans, skipped = plan_items(items, options, progress=wm.progress_update)
        except (ChannelError, PlanError) as err:
            self.report({"ERROR"}, f"Nothing changed: {err}")
            return {"CANCELLED"}
        finally:
            wm.progress_end()

        summary = RunSummary(skipped=skipped)
        for message in skipped:
            self.report({"WARNING"}, f"Skipped {message}")
        if not plans:
            summary.message = "Nothing refined: no selected item has two or more keys"
            LAST_RUN = summary
            self.report({"WARNING"}, summary.message)
            return {"CANCELLED"}

        try:
            summary.keys_written = write_plans(plans, options.keep_original)
        except ChannelError as err:
            self.report({"ERROR"}, f"Nothing changed: {err}")
            return {"CANCELLED"}
        summary.items = [plan.keys.label for plan in plans]
        fallback = [plan.keys.label for plan in plans if plan.refined.monotone_fallback]
        if fallback:
            summary.notes.append(
                "monotone time fallback used for " + ", ".join(fallback)
                + " (very uneven key spacing)"
            )
        summary.notes.extend(plan.note for plan in plans if plan.note)
        summary.message = summary_message(summary, options, scheme)
        LAST_RUN = summary
        self.report({"INFO"}, summary.message)
        return {"FINISHED"}

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        layout.prop(self, "scheme")
        if self.scheme in DEGREE_SCHEMES:
            layout.prop(self, "degree")
        if self.scheme in TENSION_SCHEMES:
            layout.prop(self, "tension")
        layout.prop(self, "rounds")
        layout.prop(self, "group")
        layout.prop(self, "cyclic")
        layout.prop(self, "key_placement")
        layout.prop(self, "keep_original")
        layout.prop(self, "shortest_rotation")
        try:
            text = scheme_verdict(self.gather_options(update=False).core_scheme())
        except (ValueError, TypeError) as err:
            text = str(err)
        layout.label(text=text, icon="INFO")


class ANIM_OT_liesub_preview(bpy.types.Operator):
    """Show or hide tripods of the refined poses of the selected items in the viewport"""

    bl_idname = "anim.liesub_preview"
    bl_label = "Preview Refined Poses (LieSub)"
    bl_options = {"REGISTER"}

    @classmethod
    def poll(cls, context):
        if bpy.app.background:
            cls.poll_message_set("The preview draws in the viewport; not in background mode")
            return False
        return _poll_mode(cls, context)

    def execute(self, context):
        from . import preview

        if preview.is_active():
            preview.disable(context)
            return {"FINISHED"}
        try:
            count = preview.enable(context)
        except (ChannelError, PlanError, ValueError) as err:
            self.report({"ERROR"}, f"No preview: {err}")
            return {"CANCELLED"}
        if count == 0:
            self.report({"WARNING"}, "No preview: no selected item has two or more keys")
        return {"FINISHED"}


classes = (ANIM_OT_liesub_subdivide, ANIM_OT_liesub_preview)
