"""The older-files suite: scenes saved by older bpy versions (``make_scene.py`` in the
virtual environments of bpy 4.2 LTS and 4.4, which ``make test-older-files`` builds),
opened, fitted and refined in this Python's bpy (5.0).

``LIESUB_OLDER_SCENE="<version>|<.blend>|<.npz>"``: one scene saved beforehand instead (the
real-binary tests run this suite in Blender 5.2 on a file Blender 4.3 saved)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(HERE.parent / "blender"))

#: version -> the Python of its virtual environment (the Makefile's VENV42, VENV44)
OLDER = {"4.2": ROOT / ".venv-bpy42" / "bin" / "python",
         "4.4": ROOT / ".venv-bpy44" / "bin" / "python"}


GIVEN = os.environ.get("LIESUB_OLDER_SCENE")


@pytest.fixture(scope="session", params=[GIVEN.split("|")[0]] if GIVEN else sorted(OLDER))
def saved(request, tmp_path_factory):
    """``(version, .blend path, npz path)`` of the scene saved by an older bpy."""
    version = request.param
    if GIVEN:
        _, blend, npz = GIVEN.split("|")
        return version, Path(blend), Path(npz)
    python = OLDER[version]
    if not python.exists():
        pytest.fail(f"no bpy {version} environment at {python}: run make test-older-files")
    out = tmp_path_factory.mktemp(f"bpy{version}")
    blend, npz = out / "scene.blend", out / "played.npz"
    proc = subprocess.run([str(python), str(HERE / "make_scene.py"), str(blend), str(npz)],
                          cwd=out, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return version, blend, npz
