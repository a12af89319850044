"""A stand-in for the Blender executable that runs scripts with the ``bpy`` module.

A job bundle's tasks run ``BLENDER -b --python SCRIPT -- ARGS`` (``BlenderExecutable``,
``--blender``). With the ``bpy`` module (no Blender binary), this file takes that command
line and runs ``PYTHON SCRIPT -- ARGS`` with the interpreter it was written for, which is
how ``batch.py`` runs as a script in a bpy Python. Only that form is taken (``-b`` /
``--background`` and ``--factory-startup`` are accepted and mean nothing here); anything
else is refused with exit code 2.

    python tools/bpy_blender.py --write PATH   # an executable launcher at PATH

writes a small executable that calls this file with this interpreter; give PATH as
``--blender PATH`` (or the ``BlenderExecutable`` job parameter). The tests and
``bench/farm.py`` use it to run bundles with ``openjd run`` against the bpy module.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path


def command(argv: list[str], python: str = sys.executable) -> list[str]:
    """The ``python SCRIPT -- ARGS`` command line for Blender's ``argv`` (no program)."""
    words = list(argv)
    rest = []
    if "--" in words:
        cut = words.index("--")
        words, rest = words[:cut], words[cut + 1:]
    words = [w for w in words if w not in ("-b", "--background", "--factory-startup")]
    if len(words) != 2 or words[0] != "--python":
        raise SystemExit(f"bpy_blender: takes -b --python SCRIPT -- ARGS, got {argv}")
    return [python, words[1], "--", *rest]


def write_launcher(path: Path, python: str = sys.executable) -> Path:
    """An executable shell script at ``path`` that runs this file with ``python``."""
    path = Path(path)
    path.write_text(f'#!/bin/sh\nexec "{python}" "{Path(__file__).resolve()}" "$@"\n')
    path.chmod(0o755)
    return path


if __name__ == "__main__":
    if sys.argv[1:2] == ["--write"] and len(sys.argv) == 3:
        print(write_launcher(Path(sys.argv[2])))
        sys.exit(0)
    try:
        cmd = command(sys.argv[1:])
    except SystemExit as err:
        print(err, file=sys.stderr)
        sys.exit(2)
    os.execv(cmd[0], cmd)
