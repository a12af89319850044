"""Dump the keys of a saved file: blender -b FILE.blend --python dump_keys.py -- OUT.json"""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import bpy  # noqa: E402
import scene_io  # noqa: E402

scene_io.dump(sys.argv[sys.argv.index("--") + 1], {"filepath": bpy.data.filepath})
