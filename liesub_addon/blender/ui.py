"""Sidebar panel (3D Viewport > Sidebar > Animation) and menu entries.

Menu entries: Graph Editor > Key, Dope Sheet > Key, and Object > Animation in Object Mode
(the same ``VIEW3D_MT_object_animation`` menu is Pose > Animation in Pose Mode).
"""

from __future__ import annotations

import bpy

from ..options import DEGREE_SCHEMES, PREVIEW_OPTIONS, TENSION_SCHEMES
from . import operators, preferences, preview, refine
from .items import selected_items


def settings_verdict(settings) -> str:
    """Theorem 5 verdict of the scheme a settings block selects (cached in the core)."""
    try:
        options = refine.Options.from_settings(settings)
        return refine.scheme_verdict(options.core_scheme())
    except (ValueError, TypeError) as err:
        return f"Bad scheme options: {err}"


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

        box = layout.box()
        verdict = settings_verdict(settings)
        box.label(text=verdict, icon="CHECKMARK" if verdict.startswith("C2") else "INFO")
        if settings.scheme in DEGREE_SCHEMES or settings.scheme in TENSION_SCHEMES:
            box.label(text="Smoothness for poses close enough together")

        layout.label(text=selection_text(context))
        row = layout.row(align=True)
        row.scale_y = 1.3
        row.operator(operators.ANIM_OT_liesub_subdivide.bl_idname, text="Refine Keys")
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


def menu_func(self, context):
    self.layout.separator()
    self.layout.operator(
        operators.ANIM_OT_liesub_subdivide.bl_idname, text="Refine Keys (LieSub)"
    )


#: (menu class name, draw function) pairs appended on register, removed on unregister.
MENUS = (
    ("GRAPH_MT_key", menu_func),
    ("DOPESHEET_MT_key", menu_func),
    ("VIEW3D_MT_object_animation", menu_func),
)

classes = (VIEW3D_PT_liesub,)
