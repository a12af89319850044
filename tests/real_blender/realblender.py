"""Running Debian's Blender binaries in the chroots made by tools/real_blender.sh."""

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

#: The Debian suites whose ``blender`` the tests run (one chroot each, .cache/<suite>-blender)
#: and the Blender release each ships. sid moves on: when it ships a newer Blender, its entry
#: here changes with it.
SUITES = {"trixie": "4.3", "sid": "5.2"}


def suites() -> list[str]:
    """The suites to test: ``$LIESUB_REAL_SUITES`` (space-separated), else all of SUITES."""
    chosen = os.environ.get("LIESUB_REAL_SUITES", "").split() or list(SUITES)
    unknown = [s for s in chosen if s not in SUITES]
    if unknown:
        raise ValueError(f"LIESUB_REAL_SUITES: unknown suite(s) {unknown}; known: {list(SUITES)}")
    return chosen


def suite_id(suite: str) -> str:
    """Test id of a suite's binary, e.g. ``blender4.3-trixie``."""
    return f"blender{SUITES[suite]}-{suite}"


#: Release reported by each suite's binary, asked once per test session.
_VERSIONS: dict[str, str] = {}


@dataclass
class RealBlender:
    """Runs ``blender`` inside one suite's chroot with an isolated user resources directory."""

    suite: str
    user_resources: Path
    workdir: Path

    @property
    def minimum(self) -> str:
        """The Blender release the suite is tested at, e.g. ``"5.2"`` (SUITES)."""
        return SUITES[self.suite]

    @property
    def version(self) -> str:
        """The release (major.minor) the chroot's binary reports, e.g. ``"5.2"``: the
        suite's own, or newer once Debian sid moves on (test_real_blender checks which)."""
        cached = _VERSIONS.get(self.suite)
        if cached is None:
            proc = self.run("--version")
            words = proc.stdout.split()
            if proc.returncode != 0 or len(words) < 2 or words[0] != "Blender":
                raise RuntimeError(f"blender --version in {self.suite}: {proc.stdout!r}")
            cached = _VERSIONS[self.suite] = ".".join(words[1].split(".")[:2])
        return cached

    def tool(self, *args: str, env: dict | None = None, cwd: Path | None = None
             ) -> subprocess.CompletedProcess:
        """``tools/real_blender.sh ARGS`` for this suite (``setup``, ``run CMD ...``)."""
        full = dict(os.environ, **(env or {}), LIESUB_SUITE=self.suite)
        # The chroot is chosen by suite (LIESUB_CACHE still moves them all).
        full.pop("LIESUB_CHROOT", None)
        return subprocess.run(
            [str(TOOL), *map(str, args)],
            capture_output=True, text=True, env=full, cwd=str(cwd or self.workdir),
        )

    def run(self, *args: str) -> subprocess.CompletedProcess:
        return self.tool(
            "run", "blender", *args, env={"BLENDER_USER_RESOURCES": str(self.user_resources)}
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
