"""Fixtures for the tests that run Debian's real Blender binaries in chroots.

Every test runs once per binary: the session fixture ``suite`` is parametrized over the
Debian suites in ``realblender.SUITES`` (trixie's Blender 4.3, sid's 5.2; the test ids say
which, e.g. ``[blender5.2-sid]``); ``LIESUB_REAL_SUITES="sid"`` picks some of them.
Each chroot is created (or found cached) by ``tools/real_blender.sh setup``, so these tests
work on a fresh machine (as root). The extension zip is ``$LIESUB_ZIP`` when set (the
Makefile passes the one ``make build`` wrote), otherwise it is built here. Every Blender run
gets ``BLENDER_USER_RESOURCES`` pointing at a private directory under /tmp (bind-mounted
into the chroot at the same path), one per binary, so nothing outside it is touched.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest
from realblender import REPO, SCRIPTS, RealBlender, describe, suite_id, suites
from window import GUI_PACKAGES


@pytest.fixture(scope="session", params=suites(), ids=suite_id)
def suite(request) -> str:
    """The Debian suite whose Blender binary runs the test."""
    return request.param


@pytest.fixture(scope="session")
def scratch():
    # Under /tmp: tools/real_blender.sh bind-mounts /tmp into the chroot at the same path.
    path = Path(tempfile.mkdtemp(prefix="liesub-real-blender-", dir="/tmp"))
    yield path
    shutil.rmtree(path, ignore_errors=True)


@pytest.fixture(scope="session")
def workdir(scratch, suite) -> Path:
    """The directory of one binary's files (its user resources, scenes, outputs)."""
    path = scratch / suite
    path.mkdir()
    return path


@pytest.fixture(scope="session")
def extension_zip(scratch) -> Path:
    given = os.environ.get("LIESUB_ZIP")
    if given:
        path = Path(given).resolve()
        assert path.is_file(), f"LIESUB_ZIP={given} does not exist"
        # Copied under /tmp so the chroot sees it whatever the caller's path.
        copy = scratch / "given" / path.name
        copy.parent.mkdir()
        shutil.copy2(path, copy)
        return copy
    spec = importlib.util.spec_from_file_location(
        "liesub_build_extension", REPO / "tools" / "build_extension.py"
    )
    build_tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(build_tool)
    return build_tool.build(output_dir=scratch / "dist", staging=scratch / "staging")


@pytest.fixture(scope="session")
def blender(suite, workdir) -> RealBlender:
    """The suite's Blender, its chroot created first (or found cached)."""
    resources = workdir / "user_resources"
    resources.mkdir()
    binary = RealBlender(suite=suite, user_resources=resources, workdir=workdir)
    proc = binary.tool("setup")
    assert proc.returncode == 0, describe(proc)
    return binary


@pytest.fixture(scope="session")
def installed(blender, extension_zip) -> subprocess.CompletedProcess:
    """``blender --command extension install-file -r user_default --enable ZIP``."""
    proc = blender.run(
        "--command", "extension", "install-file", "-r", "user_default", "--enable",
        str(extension_zip),
    )
    assert proc.returncode == 0, describe(proc)
    return proc


@pytest.fixture(scope="session")
def in_blend(blender, workdir) -> Path:
    """The test scene (scripts/scene_io.py) saved as a .blend by the real Blender."""
    path = workdir / "in.blend"
    proc = blender.run(
        "-b", "--factory-startup", "--python-exit-code", "1",
        "--python", SCRIPTS / "make_scene.py", "--", path,
    )
    assert proc.returncode == 0, describe(proc)
    assert path.is_file(), describe(proc)
    return path


def _ensure_packages(blender, present: str, packages: str) -> None:
    """Debian ``packages`` installed into the suite's chroot unless the shell test
    ``present`` passes there."""
    proc = blender.tool(
        "run", "/bin/sh", "-c",
        f"{present} || "
        "{ export DEBIAN_FRONTEND=noninteractive; apt-get update -qq && "
        f"apt-get install -y -qq --no-install-recommends {packages} >/dev/null && "
        "apt-get clean; }",
    )
    assert proc.returncode == 0, describe(proc)


@pytest.fixture(scope="session")
def gui_ready(blender) -> None:
    """Xvfb, xauth, xwd and Mesa's OpenGL drivers in the suite's chroot (windowed tests)."""
    _ensure_packages(blender, "command -v xvfb-run >/dev/null && command -v xwd >/dev/null",
                     GUI_PACKAGES)


#: Debian's packages of the test tools, for test suites run in a binary's own Python.
TEST_PACKAGES = "python3-pytest python3-hypothesis python3-scipy"


@pytest.fixture(scope="session")
def test_packages(blender) -> None:
    """pytest, hypothesis and scipy in the binary's chroot (installed on first use)."""
    _ensure_packages(blender, "python3 -c 'import pytest, hypothesis, scipy' 2>/dev/null",
                     TEST_PACKAGES)
