"""Refine keyed objects and pose bones from scripts and other add-ons.

::

    import bpy
    from liesub_addon import api          # installed: from bl_ext.user_default.liesub import api

    rig = bpy.data.objects["Rig"]
    report = api.refine([bpy.data.objects["Camera"], (rig, "Hand"), rig.pose.bones["Head"]],
                        scheme="four_point", rounds=2)
    if not report.ok:
        raise RuntimeError(report.message)
    for item in report.items:
        print(item.label, item.status, item.keys_read, "->", item.keys_written)
    json_ready = report.to_dict()           # the JSON report of one run (REPORT_SCHEMA)

:func:`refine` reads the items' keyed transforms, refines them with the log-exponential
scheme T of the paper ((3.6)-(3.7), in SE(3) or SO(3) x R3, scale in the positive-scale
group) and writes the dense keys back, through the same steps as the operator
(:mod:`liesub_addon.blender.refine`), without ``bpy.ops``: no selection, mode, area or
undo is needed or changed. Options are those of the option table
(:data:`liesub_addon.options.OPTIONS`) by name; options not given take the table's
defaults, never the add-on preferences, so a script gives the same result for every user.
A bad option name or value raises :class:`ValueError` (an
:class:`~liesub_addon.options.OptionError` naming the option) before anything is read.

Refinement is atomic: every item is computed first; when any item fails (NaN keys, zero
scale, linked data, ...) nothing is written and the report says which item and why.
Items with fewer than two keys are skipped (a warning in the report); the others are
written. The operator ``anim.liesub_subdivide`` and the batch command call
:func:`refine_with`.

:func:`fit` is the inverse for dense keys (a baked simulation, a capture): it fits the
fewest control poses whose refinement stays within a tolerance of every dense key
(:func:`liesub_addon.core.fit_controls`), makes them the items' control keys and plays
their refinement; ``control_step("restore", items)`` plays the dense keys again. The
operator ``anim.liesub_fit`` and ``batch --fit`` call :func:`fit_with`.
"""

from __future__ import annotations

from .blender.fit.run import fit, fit_with
from .blender.report import (
    FALLBACK_NOTE,
    FIT_FIELDS,
    ITEM_SCHEMA,
    REPORT_SCHEMA,
    SCHEMA_VERSION,
    ItemReport,
    Report,
    options_dict,
)
from .blender.run import (
    animated_items,
    control_step,
    make_options,
    refine,
    refine_with,
    resolve_items,
)
from .option_checks import check_options
from .options import OptionError

__all__ = [
    "FALLBACK_NOTE",
    "FIT_FIELDS",
    "ITEM_SCHEMA",
    "REPORT_SCHEMA",
    "SCHEMA_VERSION",
    "ItemReport",
    "OptionError",
    "Report",
    "animated_items",
    "check_options",
    "control_step",
    "fit",
    "fit_with",
    "make_options",
    "options_dict",
    "refine",
    "refine_with",
    "resolve_items",
]
