"""Dump which add-ons the loaded preferences enable and whether the operator is registered.

blender -b --python-exit-code 1 --python addon_state.py -- OUT.json
"""

import json
import sys

import bpy

op_class = getattr(bpy.types, "ANIM_OT_liesub_subdivide", None)
with open(sys.argv[sys.argv.index("--") + 1], "w") as fh:
    json.dump({
        "addons": sorted(a.module for a in bpy.context.preferences.addons),
        "op_module": getattr(op_class, "__module__", None),
        "version": list(bpy.app.version),
    }, fh)
