"""Build the test scene and save it.

blender -b --factory-startup --python-exit-code 1 --python make_scene.py -- OUT.blend
"""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import bpy  # noqa: E402
import scene_io  # noqa: E402

out_path = sys.argv[sys.argv.index("--") + 1]
scene_io.build_scene()
bpy.ops.wm.save_as_mainfile(filepath=out_path)
