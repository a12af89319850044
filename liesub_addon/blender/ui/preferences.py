"""Add-on preferences: the default options of the refine operator and of the preview.

The options of :mod:`liesub_addon.options` exist in three places, generated from that
table (:func:`bpy_property`):

- :class:`LIESUB_AP_preferences` (the add-on preferences, saved with the user preferences)
  holds the defaults; the sidebar panel edits them and the preview uses them;
- :class:`LIESUB_PG_settings` (``WindowManager.liesub``) holds the same options when the
  add-on's classes were registered without enabling the add-on (a script calling
  ``register()`` directly), so the panel and the preview work there too;
- the operators ``anim.liesub_subdivide`` and ``anim.liesub_fit`` have the same properties
  (each its operation's); their ``invoke()`` copies the defaults from :func:`settings` into
  every property the caller did not set.

The options with a default of their own for the fit (scheme, group, ends:
:data:`liesub_addon.options.FIT_SETTINGS`) are held twice in a settings block: under their
name for Refine Keys and as ``fit_<name>`` for Fit Control Poses, so the panel's two boxes
choose them apart.
"""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty

from ...options import FIT, FIT_SETTINGS, OPTIONS, PREVIEW_OPTIONS, TENSIONS
from ...run_options import OperationValues, shown_options, tension_setting
from . import preview

#: The add-on's module name: ``liesub_addon`` from a checkout, ``bl_ext.<repo>.liesub``
#: when installed as an extension (this file lives in its ``blender.ui`` sub-package).
ADDON_ID = __package__.rsplit(".", 2)[0]


def bpy_property(option, **kw):
    """The bpy property of an option of :mod:`liesub_addon.options`.

    ``kw`` adds ``options`` or ``update``; ``name``, ``description``, ``default`` (float
    for a tension) and the limits may be overridden (the per-scheme tension settings).
    """
    args = {"name": option.label, "description": option.description,
            "default": option.default}
    if option.kind == "enum":
        args["items"] = [(i.identifier, i.label, i.description) for i in option.items]
        args.update(kw)
        return EnumProperty(**args)
    if option.kind == "bool":
        args.update(kw)
        return BoolProperty(**args)
    for limit in ("min", "max", "soft_max"):
        if getattr(option, limit) is not None:
            args[limit] = getattr(option, limit)
    if option.kind == "int":
        args.update(kw)
        return IntProperty(**args)
    args["default"] = float(option.default)
    args["subtype"] = option.subtype
    for ui in ("step", "precision"):
        if getattr(option, ui) is not None:
            args[ui] = getattr(option, ui)
    args.update(kw)
    return FloatProperty(**args)


def _preview_changed(self, context):
    # The preview follows the settings while it is shown.
    preview.refresh(context, settings(context))


def _settings_annotations(update=None) -> dict:
    """The properties of a settings block: every option (the tension once per tension
    scheme; the fit's value of an option with a fit default apart, after it), then the
    preview settings. The fit's values do not change the preview (it shows Refine Keys)."""
    annotations = {}
    for option in (*OPTIONS, *PREVIEW_OPTIONS):
        kw = {"update": update} if update is not None and option.affects_preview else {}
        if option.name != "tension":
            annotations[option.name] = bpy_property(option, **kw)
            if option.name in FIT_SETTINGS:
                annotations[FIT_SETTINGS[option.name]] = bpy_property(
                    option, default=option.default_for(FIT))
            continue
        for tension in TENSIONS:
            annotations[tension.setting] = bpy_property(
                option, name=tension.label, description=tension.description,
                default=float(tension.standard), **kw,
            )
    return annotations


def draw_settings(layout, settings):
    """Draw the options of a settings block (preferences or fallback settings)."""
    col = layout.column()
    col.use_property_split = True
    col.use_property_decorate = False
    for option in shown_options(settings.scheme, settings):
        if option.name == "tension":
            col.prop(settings, tension_setting(settings.scheme), text="Tension")
        else:
            col.prop(settings, option.name)
    return col


def draw_fit_settings(layout, settings):
    """Draw the fit's own options: its scheme, group and ends (``fit_...`` settings), the
    degree or tension of its scheme, and the options Refine Keys does not have (the shared
    ones, rounds, cyclic, rotation path and single user, are drawn by
    :func:`draw_settings`)."""
    col = layout.column()
    col.use_property_split = True
    col.use_property_decorate = False
    values = OperationValues(settings, FIT)
    for option in shown_options(values.scheme, values, FIT, only=True):
        if option.name == "tension":
            col.prop(settings, tension_setting(values.scheme), text="Tension")
        else:
            col.prop(settings, FIT_SETTINGS.get(option.name, option.name))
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
        layout.label(text="Defaults of Fit Control Poses (with the rounds, cyclic, rotation "
                     "path and single user above)")
        draw_fit_settings(layout, self)
        col = layout.column()
        col.use_property_split = True
        col.use_property_decorate = False
        col.label(text="Preview")
        for option in PREVIEW_OPTIONS:
            col.prop(self, option.name)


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
