"""Running Debian's Blender binary in the chroot made by tools/real_blender.sh."""

from __future__ import annotations

import json
import os
import subprocess
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
TOOL = REPO / "tools" / "real_blender.sh"
SCRIPTS = Path(__file__).resolve().parent / "scripts"
EXTENSION_MODULE = "bl_ext.user_default.liesub"


@dataclass
class RealBlender:
    """Runs ``blender`` inside the chroot with an isolated user resources directory."""

    user_resources: Path
    workdir: Path

    def run(self, *args: str) -> subprocess.CompletedProcess:
        env = dict(os.environ, BLENDER_USER_RESOURCES=str(self.user_resources))
        return subprocess.run(
            [str(TOOL), "run", "blender", *map(str, args)],
            capture_output=True, text=True, env=env, cwd=str(self.workdir),
        )

    @property
    def extension_dir(self) -> Path:
        return self.user_resources / "extensions" / "user_default" / "liesub"

    def run_json(self, *args: str, out: Path) -> tuple[subprocess.CompletedProcess, dict]:
        """Run Blender with a script that writes JSON to ``out``; return the process and data."""
        if out.exists():
            out.unlink()
        proc = self.run(*args)
        assert proc.returncode == 0, describe(proc)
        assert out.exists(), f"no output written\n{describe(proc)}"
        return proc, json.loads(out.read_text())


def describe(proc: subprocess.CompletedProcess) -> str:
    cmd = " ".join(map(str, proc.args))
    return f"$ {cmd}\nexit {proc.returncode}\n--- stdout\n{proc.stdout}\n--- stderr\n{proc.stderr}"
