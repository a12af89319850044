"""The refine operator ``anim.liesub_subdivide`` and the preview toggle ``anim.liesub_preview``.

The operator refines the selected objects (Object Mode) or pose bones (Pose Mode) through
:func:`.run.refine_with`, the function behind :mod:`liesub_addon.api` (read, the
log-exponential scheme T of the paper, (3.6)-(3.7), on SE(3) or SO(3) x R3, scale in the
positive-scale group; only when every item was computed without error are the dense keys
written back). It is the UI around it: selection, progress, the report, one undo step and
a redo panel. Its properties are generated from :mod:`liesub_addon.options`. Linked items are
refined from their control keys into the generated action linked to them (:mod:`.derive`,
:mod:`.controls`); the control-pose operators (Edit Controls, Apply, Restore, Freeze) are
in :mod:`.control_ops`.
"""

from __future__ import annotations

import dataclasses

import bpy
from bpy.props import BoolProperty, StringProperty

from ...options import FIT, MODEL_OPTIONS, REFINE, TENSION_SCHEMES
from ...run_options import (
    OPERATION_SETTINGS,
    Options,
    options_of,
    resolve_tension,
    setting_name,
    settings_tension,
    shown_options,
)
from .. import run
from ..fit import plan as fitting
from ..fit import run as fitrun
from ..items import ChannelError, mode_poll, selected_items
from ..read import scope
from ..refine import plan as refine
from . import preferences, preview

#: What the last run of ``anim.liesub_subdivide`` did (for scripts, the batch entry and
#: tests): a :class:`~.refine.RunSummary`, or None before the first run.
LAST_RUN = None


def _option_props(operation: str):
    """A class decorator attaching the properties of the options of ``operation``
    (:func:`liesub_addon.options.options_of`) to an operator class, with the operation's
    defaults (:meth:`~liesub_addon.options.Option.default_for`; SKIP_SAVE: the defaults
    come from the add-on preferences in invoke, not from the last run)."""

    def attach(cls):
        annotations = {}
        for option in options_of(operation):
            annotations[option.name] = preferences.bpy_property(
                option, default=option.default_for(operation), options={"SKIP_SAVE"})
            if option.name == "tension":
                # Which scheme the tension value was chosen for; when the scheme changes
                # in the redo panel the new scheme's standard tension is used instead of
                # the old scheme's value.
                annotations["tension_scheme"] = StringProperty(
                    options={"HIDDEN", "SKIP_SAVE"})
        if operation == FIT:
            # deprecated alias of fit_channels_alone (its opposite): scripts that set it
            # still work (see ANIM_OT_liesub_fit.fit_options)
            annotations["fit_in_armature"] = BoolProperty(
                name="In the Armature (deprecated)", default=True,
                description="Deprecated: the opposite of Channels Alone",
                options={"HIDDEN", "SKIP_SAVE"})
        cls.__annotations__ = annotations
        cls.operation = operation
        return cls

    return attach


class OptionsOperator:
    """What the operators with options share: defaults from the preferences (invoke), the
    options of a run (:meth:`gather_options`) and the redo panel (:meth:`draw`)."""

    @classmethod
    def poll(cls, context):
        # No UI area needed: runs from scripts and in background mode.
        return mode_poll(cls, context)

    operation = REFINE

    def invoke_defaults(self, context, operation: str):
        """Copy the settings' defaults into every option of ``operation`` the caller did
        not set (the fit's scheme, group and ends from their ``fit_...`` settings)."""
        prefs = preferences.settings(context)
        props = self.properties
        for name in OPERATION_SETTINGS[operation]:
            if not props.is_property_set(name):
                setattr(self, name, getattr(prefs, setting_name(name, operation)))
        if not props.is_property_set("tension"):
            self.tension = settings_tension(prefs, self.scheme)
            self.tension_scheme = self.scheme

    def gather_options(self, update: bool = True) -> Options:
        """The options of this run; the tension for the chosen scheme
        (:func:`liesub_addon.run_options.resolve_tension`).

        Tension not set: the scheme's standard tension (scripts get the same result
        whatever the preferences say). A tension set for another scheme (the scheme was
        changed in the redo panel) is replaced by the preferences' tension of the new
        scheme. ``update`` writes the value used back into the property.
        """
        # before the tension is written back below
        manual = self.operation == FIT and manual_by_model(self.properties)
        tension = None
        if self.scheme in TENSION_SCHEMES:
            given = self.properties.is_property_set("tension")
            if given and self.tension_scheme in ("", self.scheme):
                tension = resolve_tension(self.scheme, self.tension)
            else:
                tension = resolve_tension(
                    self.scheme, settings=preferences.settings() if given else None)
                if update:
                    self.tension = float(tension)
            if update:
                self.tension_scheme = self.scheme
        values = {name: getattr(self, name) for name in OPERATION_SETTINGS[self.operation]}
        if manual:
            values["fit_model"] = "MANUAL"
            if update:
                self.fit_model = "MANUAL"
        return Options(tension=tension, **values)

    def selected_run(self, context, selection: str, options=None):
        """``(options, items)`` of a run on the selected items; ``items`` None when the
        options are bad or nothing is selected (``selection``: what to select, ``{}`` the
        kind of item)."""
        options = self.gather_options() if options is None else options
        try:
            options.core_scheme()
        except (ValueError, TypeError) as err:
            self.report({"ERROR"}, f"Bad scheme options: {err}")
            return options, None
        items = selected_items(context)
        if not items:
            where = "pose bones (Pose Mode)" if context.mode == "POSE" else "objects"
            self.report({"ERROR"}, f"Nothing selected: select the {selection.format(where)}")
            return options, None
        return options, items

    def run_selected(self, context, run_with, selection: str, options=None):
        """``(options, report)`` of ``run_with(items, options, progress=, scene=)`` on the
        selected items (:meth:`selected_run`), with a progress bar; ``report`` None when
        the options are bad or nothing is selected."""
        options, items = self.selected_run(context, selection, options)
        if items is None:
            return options, None
        wm = context.window_manager
        wm.progress_begin(0, len(items))
        try:
            report = run_with(items, options, progress=wm.progress_update, scene=context.scene)
        finally:
            wm.progress_end()
        return options, report

    def report_run(self, report) -> set | None:
        """Report a failed run (an error), skipped items and a run that changed nothing
        (warnings); ``{"CANCELLED"}`` for a run that failed or changed nothing."""
        if report.status == "failed":
            self.report({"ERROR"}, report.message)
            return {"CANCELLED"}
        for item in report.skipped:
            for message in item.warnings:
                self.report({"WARNING"}, f"Skipped {message}")
        if report.status == "nothing":
            self.report({"WARNING"}, report.message)
            return {"CANCELLED"}
        return None

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        shown = shown_options(self.scheme, self, self.operation)
        if self.operation != FIT:
            for option in shown:
                layout.prop(self, option.name)
        elif draw_fit_model(self, layout, shown):
            return
        try:
            text = refine.scheme_verdict(self.gather_options(update=False).core_scheme())
        except (ValueError, TypeError) as err:
            text = str(err)
        layout.label(text=text, icon="INFO")


def manual_by_model(props) -> bool:
    """A fit called with a model option (scheme, group, ends, rounds, ...) and no Model: the
    model given is the one to fit with (Manual), as for :func:`.run.make_options`. From the
    UI every property is set by invoke (the Model too), so this is a script's call."""
    return not props.is_property_set("fit_model") and any(
        props.is_property_set(name) for name in MODEL_OPTIONS)


def draw_fit_model(op, layout, shown) -> bool:
    """The fit's redo panel: Model (Auto or Manual); with Auto, the model it chose for each
    item of the last run (:data:`LAST_FIT`) and the model options in a collapsed Override
    sub-panel (inactive: Auto ignores them), then the other options. Returns True when the
    model is Auto (the scheme's verdict is then not the one used)."""
    auto = op.fit_model == "AUTO"
    layout.prop(op, "fit_model")
    if auto:
        for line in chosen_lines(LAST_FIT):
            layout.label(text=line, icon="CHECKMARK")
    header, body = layout.panel("LIESUB_fit_model_override", default_closed=auto)
    header.label(text="Override" if auto else "Model")
    if body is not None:
        body.active = not auto
        for option in shown:
            if option.name in MODEL_OPTIONS:
                body.prop(op, option.name)
    for option in shown:
        if option.name not in MODEL_OPTIONS and option.name != "fit_model":
            layout.prop(op, option.name)
    return auto


#: Items whose chosen model the fit's redo panel names (the report has them all).
CHOSEN_NAMED = 3


def chosen_lines(report) -> list[str]:
    """One line per fitted item of a fit report (up to :data:`CHOSEN_NAMED`): the model
    Auto chose and its control poses (``fit_model_choice``)."""
    if report is None:
        return []
    chosen = [(r.label, r.fit_model_choice) for r in report.refined if r.fit_model_choice]
    lines = [f"{label}: {_model_text(c)}, {c['count']} controls" for label, c in
             chosen[:CHOSEN_NAMED]]
    if len(chosen) > CHOSEN_NAMED:
        lines.append(f"and {len(chosen) - CHOSEN_NAMED} more items (see the report)")
    return lines


def _model_text(choice: dict) -> str:
    """``"B-spline 5, SO(3) x R3, past the ends, 4 rounds"`` of a ``fit_model_choice``."""
    scheme = {"four_point": "Four-point", "cubic_bspline": "Cubic B-spline"}.get(
        choice["scheme"], f"B-spline {choice['degree']}")
    group = "SE(3)" if choice["group"] == "SE3" else "SO(3) x R3"
    ends = "past the ends" if choice["overhang"] else {
        "reflect": "reflected", "extrapolate": "extrapolated"}[choice["ends"]]
    return f"{scheme}, {group}, {ends}, {choice['rounds']} rounds"


@_option_props(REFINE)
class ANIM_OT_liesub_subdivide(OptionsOperator, bpy.types.Operator):
    """Refine the keyed transforms of the selected objects or pose bones by Lie group
    subdivision (rotation and translation in SE(3), scale geometrically)"""

    bl_idname = "anim.liesub_subdivide"
    bl_label = "Refine Keys (LieSub)"
    bl_options = {"REGISTER", "UNDO"}

    def invoke(self, context, event):
        OptionsOperator.invoke_defaults(self, context, REFINE)
        if not self.properties.is_property_set("frame_range"):
            self.frame_range = scope.menu_frame_range(context, self.frame_range)
        return self.execute(context)

    def execute(self, context):
        global LAST_RUN
        LAST_RUN = None
        options, report = self.run_selected(context, run.refine_with, "keyed {} to refine")
        if report is None:
            return {"CANCELLED"}
        if report.status != "failed":
            LAST_RUN = refine.RunSummary.of(report)
        cancelled = self.report_run(report)
        if cancelled:
            return cancelled
        preview.after_run(context, options)
        self.report({"WARNING"} if LAST_RUN.warnings else {"INFO"}, report.message)
        return {"FINISHED"}


#: What the last run of ``anim.liesub_fit`` did: its :class:`~.run.Report`, or None.
LAST_FIT = None


@_option_props(FIT)
class ANIM_OT_liesub_fit(OptionsOperator, bpy.types.Operator):
    """Fit the fewest control poses whose refinement stays within the tolerances of the
    dense keys of the selected objects or pose bones (a baked simulation, a capture); the
    controls become editable control keys and their refinement plays"""

    bl_idname = "anim.liesub_fit"
    bl_label = "Fit Control Poses (LieSub)"
    bl_options = {"REGISTER", "UNDO"}

    def invoke(self, context, event):
        """From the UI, a fit runs modally (:meth:`modal`): one item per timer step, the
        progress in the status bar, Esc cancels with nothing written. Scripts and the redo
        panel run :meth:`execute`, which blocks."""
        OptionsOperator.invoke_defaults(self, context, FIT)
        if bpy.app.background or context.window is None:
            return self.execute(context)
        global LAST_FIT
        LAST_FIT = None
        options, items = self.selected_run(context, "{} with dense keys", self.fit_options())
        if items is None:
            return {"CANCELLED"}
        self.begin(context, options, items)
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.001, window=context.window)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def fit_options(self) -> Options:
        """The options of this run, the deprecated ``fit_in_armature`` given as its
        opposite, ``fit_channels_alone``."""
        options = self.gather_options()
        if self.properties.is_property_set("fit_in_armature"):
            options = dataclasses.replace(options,
                                          fit_channels_alone=not self.fit_in_armature)
        return options

    def begin(self, context, options, items):
        """Start a stepped run (:func:`.fit.run.fit_steps`) with its progress shown."""
        self._options = options
        self._run = fitrun.fit_steps(items, options, scene=context.scene)
        self._timer = None
        context.window_manager.progress_begin(0, max(1, len(items)))
        _status(context, f"Fitting {len(items)} item{'s' if len(items) != 1 else ''} "
                "(Esc to cancel)")

    def modal(self, context, event):
        """One step of the run per timer event; Esc cancels it (nothing is written: the fit
        writes only after every item is fitted)."""
        if event.type == "ESC":
            self._run.close()
            self._end(context)
            self.report({"WARNING"}, "Fit cancelled: nothing changed")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"RUNNING_MODAL"}     # the run holds the scene until it ends
        try:
            done, total, label = next(self._run)
        except StopIteration as stop:
            self._end(context)
            return self._result(context, stop.value, self._options)
        except ReferenceError:       # a script removed an item while it was being fitted
            self._end(context)
            self.report({"ERROR"}, "Fit stopped: an item was removed while the fit ran; "
                        "nothing was written")
            return {"CANCELLED"}
        except Exception:
            self._end(context)
            raise
        context.window_manager.progress_update(done)
        if label is not None:
            _status(context, f"Fitting {label} ({done + 1} of {total}; Esc to cancel)")
        return {"RUNNING_MODAL"}

    def _end(self, context):
        wm = context.window_manager
        if getattr(self, "_timer", None) is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        _status(context, None)

    def execute(self, context):
        global LAST_FIT
        LAST_FIT = None
        options, report = self.run_selected(context, fitrun.fit_with, "{} with dense keys",
                                            self.fit_options())
        if report is None:
            return {"CANCELLED"}
        return self._result(context, report, options)

    def _result(self, context, report, options):
        global LAST_FIT
        LAST_FIT = report
        cancelled = self.report_run(report)
        if cancelled:
            return cancelled
        preview.after_run(context, fitting.refine_options(options))
        self.report({"WARNING"} if report.warnings and report.refined else {"INFO"},
                    report.message)
        return {"FINISHED"}


def _status(context, text) -> None:
    """The status bar's text during a modal fit (None: Blender's own again)."""
    workspace = getattr(context, "workspace", None)
    if workspace is not None:
        workspace.status_text_set(text)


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
        return mode_poll(cls, context)

    def execute(self, context):
        if preview.is_active():
            preview.disable(context)
            return {"FINISHED"}
        try:
            count = preview.enable(context, preferences.settings(context))
        except (ChannelError, refine.PlanError, ValueError) as err:
            self.report({"ERROR"}, f"No preview: {err}")
            return {"CANCELLED"}
        if count == 0:
            self.report({"WARNING"}, "No preview: no selected item has two or more keys")
        return {"FINISHED"}


classes = (ANIM_OT_liesub_subdivide, ANIM_OT_liesub_fit, ANIM_OT_liesub_preview)
