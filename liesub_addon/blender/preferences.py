"""Add-on preferences: the default options of the refine operator and of the preview.

The same options exist in three places, defined once here:

- :class:`LIESUB_AP_preferences` (the add-on preferences, saved with the user preferences)
  holds the defaults; the sidebar panel edits them and the preview uses them;
- :class:`LIESUB_PG_settings` (``WindowManager.liesub``) holds the same options when the
  add-on's classes were registered without enabling the add-on (a script calling
  ``register()`` directly), so the panel and the preview work there too;
- the operator ``anim.liesub_subdivide`` has the same properties; its ``invoke()`` copies the
  defaults from :func:`settings` into every property the caller did not set.
"""

from __future__ import annotations

from fractions import Fraction

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty

#: The add-on's module name: ``liesub_addon`` from a checkout, ``bl_ext.<repo>.liesub``
#: when installed as an extension (this file lives in its ``blender`` sub-package).
ADDON_ID = __package__.rpartition(".")[0]

SCHEME_ITEMS = (
    ("CUBIC_BSPLINE", "Cubic B-spline", "Approximating cubic B-spline scheme, mask (1,4,6,4,1)/8"),
    ("BSPLINE", "B-spline", "Approximating Lane-Riesenfeld B-spline scheme of the chosen degree"),
    ("CHAIKIN", "Chaikin", "Dual corner-cutting scheme (quadratic B-spline), mask (1,3,3,1)/4"),
    (
        "FOUR_POINT",
        "Four-point",
        "Interpolatory four-point scheme with a tension (Dubuc-Deslauriers at 1/16): "
        "keeps every original key",
    ),
    (
        "DFH",
        "Dual four-point",
        "Dual four-point scheme of Dyn, Floater and Hormann with a tension (1/128 standard)",
    ),
    (
        "SIX_POINT",
        "Six-point",
        "Interpolatory six-point Deslauriers-Dubuc scheme: keeps every original key",
    ),
)

GROUP_ITEMS = (
    ("SE3", "SE(3)", "Rotation and translation refined together (screw motions)"),
    (
        "SO3_R3",
        "SO(3) x R3",
        "Rotation and translation refined separately (rotation in SO(3), location linearly)",
    ),
)

CYCLIC_ITEMS = (
    (
        "AUTO",
        "Auto",
        "Periodic when the transform F-curves have a Cycles modifier (or the action is cyclic)",
    ),
    ("ON", "On", "Treat the animation as periodic: the last key closes the cycle"),
    ("OFF", "Off", "Treat the animation as open: the first and last keys are kept"),
)

PLACEMENT_ITEMS = (
    ("SUBDIVISION", "Subdivision", "Keys at the refined times (spacing halves each round)"),
    (
        "FRAMES",
        "Whole Frames",
        "The refined motion sampled on every whole frame (geodesic between refined poses)",
    ),
)

#: Scheme identifiers that take a degree / a tension.
DEGREE_SCHEMES = frozenset({"BSPLINE"})
TENSION_SCHEMES = frozenset({"FOUR_POINT", "DFH"})

#: The standard tension of each scheme that has one (exact).
STANDARD_TENSION = {"FOUR_POINT": Fraction(1, 16), "DFH": Fraction(1, 128)}

#: Option names shared by the operator, the preferences and the fallback settings.
OPTION_NAMES = (
    "scheme",
    "degree",
    "rounds",
    "group",
    "cyclic",
    "key_placement",
    "keep_original",
    "shortest_rotation",
)


def _preview_changed(self, context):
    # The preview follows the settings while it is shown.
    from . import preview

    preview.refresh(context)


def scheme_prop(**kw):
    return EnumProperty(name="Scheme", items=SCHEME_ITEMS, default="CUBIC_BSPLINE", **kw)


def degree_prop(**kw):
    return IntProperty(
        name="Degree",
        description="Degree of the B-spline scheme (C^(degree-1) linear limit curves)",
        default=3,
        min=1,
        max=15,
        soft_max=9,
        **kw,
    )


def rounds_prop(**kw):
    return IntProperty(
        name="Rounds",
        description="Subdivision rounds: each round doubles the number of keys",
        default=3,
        min=1,
        max=8,
        **kw,
    )


def group_prop(**kw):
    return EnumProperty(name="Group", items=GROUP_ITEMS, default="SE3", **kw)


def cyclic_prop(**kw):
    return EnumProperty(name="Cyclic", items=CYCLIC_ITEMS, default="AUTO", **kw)


def placement_prop(**kw):
    return EnumProperty(name="Key Placement", items=PLACEMENT_ITEMS, default="SUBDIVISION", **kw)


def keep_original_prop(**kw):
    return BoolProperty(
        name="Keep Original",
        description="Keep a copy of the original action (with a fake user) before writing",
        default=True,
        **kw,
    )


def shortest_rotation_prop(**kw):
    return BoolProperty(
        name="Shortest Rotation",
        description=(
            "Take the short way between consecutive keys. Off: the rotation Blender plays "
            "between the keys decides, so a keyed spin (0, 360, 720 degrees) stays a spin"
        ),
        default=False,
        **kw,
    )


def _settings_annotations(update=None) -> dict:
    kw = {"update": update} if update is not None else {}
    return {
        "scheme": scheme_prop(**kw),
        "degree": degree_prop(**kw),
        "four_point_tension": FloatProperty(
            name="Four-point Tension",
            description="Tension w of the four-point scheme (1/16: Dubuc-Deslauriers)",
            default=float(STANDARD_TENSION["FOUR_POINT"]),
            min=0.0,
            max=0.25,
            step=0.1,
            precision=5,
            **kw,
        ),
        "dfh_tension": FloatProperty(
            name="Dual Four-point Tension",
            description="Tension w of the dual four-point scheme (1/128 standard; 0 is Chaikin)",
            default=float(STANDARD_TENSION["DFH"]),
            min=0.0,
            max=0.05,
            step=0.01,
            precision=6,
            **kw,
        ),
        "rounds": rounds_prop(**kw),
        "group": group_prop(**kw),
        "cyclic": cyclic_prop(**kw),
        "key_placement": placement_prop(**kw),
        "keep_original": keep_original_prop(),
        "shortest_rotation": shortest_rotation_prop(**kw),
        "preview_size": FloatProperty(
            name="Tripod Size",
            description="Length of the axes of the preview tripods (scene units)",
            default=0.25,
            min=0.0001,
            soft_max=10.0,
            subtype="DISTANCE",
            **kw,
        ),
        "preview_keys": BoolProperty(
            name="Show Keys",
            description="Draw the original key poses as larger tripods in the preview",
            default=True,
            **kw,
        ),
    }


def tension_for(settings, scheme: str) -> float:
    """The tension a settings block holds for ``scheme`` (four-point or dual four-point)."""
    return settings.dfh_tension if scheme == "DFH" else settings.four_point_tension


def draw_settings(layout, settings, *, show_keep=True):
    """Draw the options of a settings block (preferences or fallback settings)."""
    col = layout.column()
    col.use_property_split = True
    col.use_property_decorate = False
    col.prop(settings, "scheme")
    if settings.scheme in DEGREE_SCHEMES:
        col.prop(settings, "degree")
    if settings.scheme == "FOUR_POINT":
        col.prop(settings, "four_point_tension", text="Tension")
    elif settings.scheme == "DFH":
        col.prop(settings, "dfh_tension", text="Tension")
    col.prop(settings, "rounds")
    col.prop(settings, "group")
    col.prop(settings, "cyclic")
    col.prop(settings, "key_placement")
    if show_keep:
        col.prop(settings, "keep_original")
    col.prop(settings, "shortest_rotation")
    return col


class LIESUB_PG_settings(bpy.types.PropertyGroup):
    """Refine options used when the add-on preferences are not available."""

    __annotations__ = _settings_annotations(update=_preview_changed)


class LIESUB_AP_preferences(bpy.types.AddonPreferences):
    """Defaults of the refine operator (copied in by its invoke) and of the preview."""

    bl_idname = ADDON_ID
    __annotations__ = _settings_annotations(update=_preview_changed)

    def draw(self, context):
        layout = self.layout
        layout.label(text="Defaults of Refine Keys (the redo panel changes them per run)")
        draw_settings(layout, self)
        col = layout.column()
        col.use_property_split = True
        col.use_property_decorate = False
        col.label(text="Preview")
        col.prop(self, "preview_size")
        col.prop(self, "preview_keys")


def settings(context=None):
    """The settings block in use: the add-on preferences, else ``WindowManager.liesub``."""
    context = context or bpy.context
    addon = context.preferences.addons.get(ADDON_ID)
    prefs = getattr(addon, "preferences", None) if addon is not None else None
    if prefs is not None:
        return prefs
    return context.window_manager.liesub


classes = (LIESUB_PG_settings, LIESUB_AP_preferences)


def register_properties():
    bpy.types.WindowManager.liesub = bpy.props.PointerProperty(type=LIESUB_PG_settings)


def unregister_properties():
    del bpy.types.WindowManager.liesub
