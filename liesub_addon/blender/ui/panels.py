"""Sidebar panel (3D Viewport > Sidebar > Animation) with its Fit Dense Keys sub-panel,
and menu entries.

Menu entries: Graph Editor > Key, Dope Sheet > Key, and Object > Animation in Object Mode
(the same ``VIEW3D_MT_object_animation`` menu is Pose > Animation in Pose Mode).
"""

from __future__ import annotations

import bpy

from ...options import DEGREE_SCHEMES, FIT, PREVIEW_OPTIONS, REFINE, TENSION_SCHEMES
from ..controls import derive
from ..controls import links as controls
from ..fit import plan as fitting
from ..items import item_label, selected_items
from ..refine import plan as refine
from . import control_ops, live, operators, preferences, preview


def settings_verdict(settings, operation: str = REFINE) -> str:
    """Theorem 5 verdict of the scheme a settings block selects for ``operation`` (Refine
    Keys, or the fit's own ``fit_scheme``; cached in the core)."""
    try:
        options = refine.Options.from_settings(settings, operation)
        return refine.scheme_verdict(options.core_scheme())
    except (ValueError, TypeError) as err:
        return f"Bad scheme options: {err}"


def draw_verdict(layout, settings, operation: str = REFINE) -> None:
    """The Theorem 5 verdict of ``operation``'s scheme: for Refine Keys in a box of its own,
    with the proviso of the schemes with a degree or tension; in the Fit Dense Keys
    sub-panel one short line above its button (the proviso is the same)."""
    verdict = settings_verdict(settings, operation)
    icon = "CHECKMARK" if verdict.startswith("C2") else "INFO"
    if operation == FIT:
        layout.label(text=verdict.replace(" for dense keys", ""), icon=icon)
        return
    box = layout.box()
    box.label(text=verdict, icon=icon)
    if settings.scheme in DEGREE_SCHEMES or settings.scheme in TENSION_SCHEMES:
        box.label(text="Smoothness for poses close enough together")


def active_item(context):
    """The active pose bone (Pose Mode) or the active object."""
    if context.mode == "POSE":
        return context.active_pose_bone
    return context.active_object


def control_status(item) -> dict | None:
    """What the panel says about a refined item: ``{"label", "control_keys",
    "refined_keys", "scheme", "rounds", "group", "ends", "editing", "changed", "record",
    "fit", "crop"}`` (``fit``: the fit record, ``crop``: :func:`.controls.fit_crop`), or
    None when the item is not linked to control keys."""
    link = controls.link_of(item) if item is not None else None
    if link is None or link.record is None:
        return None
    rec = link.record
    fingerprint, count = controls.control_state(item, link.control, link.slot)
    options = derive.record_options(rec)
    return {
        "label": item_label(item),
        "control_keys": count,
        "refined_keys": int(rec.get("refined_keys", 0)),
        "scheme": refine.scheme_label(options),
        "rounds": options.rounds,
        "group": "SE(3)" if rec.get("group_used") == "SE3" else "SO(3) x R3",
        "ends": options.core_ends(),
        "editing": link.editing,
        "changed": fingerprint != rec.get("fingerprint"),
        "record": rec,
        "fit": controls.fit_record(link.control, link.key),
        "crop": controls.fit_crop(item, link.control, link.slot),
    }


def noise_raised(fit: dict):
    """``(mm, degrees)``: the tolerance a fit record's fit met or missed, when its noise
    raised it above the one asked for by a share that matters (Above the Noise,
    :data:`.fitting.NOISE_SHARE`); None otherwise, and for records written before the
    noise was measured."""
    used = (fit.get("tolerance_distance"), fit.get("tolerance_angle"))
    asked = (fit.get("fit_distance"), fit.get("fit_angle"))
    if None in used or None in asked or not fitting.noise_counted(used, asked):
        return None
    return used


def draw_status(layout, context) -> None:
    """The status box of the active item and the control-pose buttons."""
    status = control_status(active_item(context))
    if status is None:
        return
    box = layout.box()
    box.label(text=f"{status['label']}: refined by LieSub", icon="LINKED")
    col = box.column(align=True)
    col.label(text=f"Control keys: {status['control_keys']}")
    col.label(text=f"Refined keys: {status['refined_keys']}")
    ends = ", extrapolated ends" if status["ends"] == "extrapolate" else ""
    col.label(text=f"{status['scheme']}, {status['rounds']} rounds, {status['group']}{ends}")
    fit = status["fit"]
    if fit is not None:
        col.label(text=f"Fitted to {fit['dense_keys']} dense keys", icon="IPO_EASE_IN_OUT")
        col.label(text=f"Worst {fit['error_distance']:.3g} mm, {fit['error_angle']:.3g} deg")
        raised = noise_raised(fit)
        if raised is not None:
            col.label(text=f"Noise counted: within {raised[0]:.3g} mm, {raised[1]:.3g} deg")
        if fit.get("chain_distance") is not None:
            col.label(text=f"In the armature: {fit['chain_distance']:.3g} mm, "
                      f"{fit['chain_angle']:.3g} deg")
        if fit.get("splits"):
            col.label(text="Split at frames " + ", ".join(f"{f:g}" for f in fit["splits"]))
        if status["crop"] is not None:
            first, last = status["crop"]
            col.label(text=f"Controls past the ends, played from {first:g} to {last:g}")
    if status["changed"]:
        col.alert = True
        col.label(text="Controls changed since", icon="ERROR")
        col.label(text="the last refinement", icon="BLANK1")
        op = box.operator(operators.ANIM_OT_liesub_subdivide.bl_idname, text="Refine Again",
                          icon="FILE_REFRESH")
        options = derive.record_options(status["record"])
        for name in derive.RECORD_OPTIONS:
            setattr(op, name, getattr(options, name))
        if options.tension is not None:
            op.tension = float(options.tension)
            op.tension_scheme = options.scheme
    editing = status["editing"]
    row = box.row(align=True)
    row.operator(control_ops.ANIM_OT_liesub_edit_controls.bl_idname,
                 text="Finish Editing" if editing else "Edit Controls",
                 icon="EDITMODE_HLT", depress=editing)
    if editing:
        row.operator(control_ops.ANIM_OT_liesub_apply.bl_idname, text="Apply")
        if live.errors():
            box.label(text=live.errors()[0], icon="ERROR")
    row = box.row(align=True)
    row.operator(control_ops.ANIM_OT_liesub_restore.bl_idname, text="Restore Original",
                 icon="LOOP_BACK")
    row.operator(control_ops.ANIM_OT_liesub_freeze.bl_idname, text="Freeze",
                 icon="FREEZE")


def selection_text(context) -> str:
    items = selected_items(context)
    kind = "pose bone" if context.mode == "POSE" else "object"
    n = len(items)
    return f"{n} {kind}{'s' if n != 1 else ''} selected"


class VIEW3D_PT_liesub(bpy.types.Panel):
    """Refine keyed rigid-body animation by Lie group subdivision"""

    bl_label = "LieSub Refine"
    bl_idname = "VIEW3D_PT_liesub"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Animation"

    @classmethod
    def poll(cls, context):
        return context.mode in {"OBJECT", "POSE"}

    def draw(self, context):
        layout = self.layout
        settings = preferences.settings(context)
        preferences.draw_settings(layout, settings)

        draw_verdict(layout, settings)

        layout.label(text=selection_text(context))
        row = layout.row(align=True)
        row.scale_y = 1.3
        row.operator(operators.ANIM_OT_liesub_subdivide.bl_idname, text="Refine Keys")
        draw_status(layout, context)
        active = preview.is_active()
        row = layout.row(align=True)
        row.operator(
            operators.ANIM_OT_liesub_preview.bl_idname,
            text="Hide Preview" if active else "Preview",
            icon="HIDE_OFF" if active else "HIDE_ON",
            depress=active,
        )
        if active:
            sub = layout.column()
            sub.use_property_split = True
            sub.use_property_decorate = False
            for option in PREVIEW_OPTIONS:
                sub.prop(settings, option.name)


class VIEW3D_PT_liesub_fit(bpy.types.Panel):
    """Fit control poses to dense keys (simulations, captured motion)"""

    bl_label = "Fit Dense Keys"
    bl_idname = "VIEW3D_PT_liesub_fit"
    bl_parent_id = VIEW3D_PT_liesub.bl_idname
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Animation"

    @classmethod
    def poll(cls, context):
        return VIEW3D_PT_liesub.poll(context)

    def draw_header(self, context):
        self.layout.label(icon="IPO_EASE_IN_OUT")

    def draw(self, context):
        layout = self.layout
        settings = preferences.settings(context)
        preferences.draw_fit_settings(layout, settings)
        draw_verdict(layout, settings, FIT)
        row = layout.row(align=True)
        row.scale_y = 1.3
        row.operator(operators.ANIM_OT_liesub_fit.bl_idname, text="Fit Control Poses")


def menu_func(self, context):
    self.layout.separator()
    self.layout.operator(
        operators.ANIM_OT_liesub_subdivide.bl_idname, text="Refine Keys (LieSub)"
    )
    self.layout.operator(operators.ANIM_OT_liesub_fit.bl_idname,
                         text="Fit Control Poses (LieSub)")


#: (menu class name, draw function) pairs appended on register, removed on unregister.
MENUS = (
    ("GRAPH_MT_key", menu_func),
    ("DOPESHEET_MT_key", menu_func),
    ("VIEW3D_MT_object_animation", menu_func),
)

#: The panel before its sub-panel (Blender registers a sub-panel under a registered parent).
classes = (VIEW3D_PT_liesub, VIEW3D_PT_liesub_fit)
