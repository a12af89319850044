"""Scripts and the batch command that use the API do not import the user interface."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.bpy

ROOT = Path(__file__).resolve().parents[2]
UI = ("ui", "ui.control_ops", "ui.live", "ui.operators", "ui.panels", "ui.preferences",
      "ui.preview")


def test_api_import_leaves_the_user_interface_out():
    code = ("import sys, bpy, liesub_addon.api, liesub_addon.batch\n"
            f"print(sorted(m for m in {UI!r} if 'liesub_addon.blender.' + m in sys.modules))\n"
            "import liesub_addon.blender as b\n"
            "print(len(b.classes), sorted(m for m in "
            f"{UI!r} if 'liesub_addon.blender.' + m in sys.modules))\n"
            "import os; sys.stdout.flush(); os._exit(0)\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                       text=True, check=True)
    before, after = r.stdout.strip().splitlines()[-2:]
    assert before == "[]"
    count, loaded = after.split(" ", 1)
    assert int(count) >= 9
    assert "ui.panels" in loaded and "ui.operators" in loaded and "ui.preferences" in loaded
