"""Build the test scene, run the operator with the installed extension, dump the keys.

blender -b --factory-startup --addons bl_ext.user_default.liesub --python-exit-code 1 \
    --python run_operator.py -- OUT.json [operator keyword arguments as JSON]
"""

import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import bpy  # noqa: E402
import scene_io  # noqa: E402

args = sys.argv[sys.argv.index("--") + 1:]
out_path = args[0]
kwargs = json.loads(args[1]) if len(args) > 1 else {}

op_class = getattr(bpy.types, "ANIM_OT_liesub_subdivide", None)
if op_class is None:
    raise RuntimeError("the operator anim.liesub_subdivide is not registered")
scene_io.build_scene()
result = bpy.ops.anim.liesub_subdivide(**kwargs)
scene_io.dump(out_path, {"result": sorted(result), "op_module": op_class.__module__})
