"""Fixtures for the tests that run Debian trixie's real Blender binary in a chroot.

The chroot is created (or found cached) by ``tools/real_blender.sh setup``, so these tests
work on a fresh machine (as root). The extension zip is ``$LIESUB_ZIP`` when set (the
Makefile passes the one ``make build`` wrote), otherwise it is built here. Every Blender run
gets ``BLENDER_USER_RESOURCES`` pointing at a private directory under /tmp (bind-mounted
into the chroot at the same path), so nothing outside it is touched.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest
from realblender import REPO, SCRIPTS, TOOL, RealBlender, describe


@pytest.fixture(scope="session")
def chroot_ready() -> str:
    proc = subprocess.run([str(TOOL), "setup"], capture_output=True, text=True)
    assert proc.returncode == 0, describe(proc)
    return proc.stderr


@pytest.fixture(scope="session")
def workdir():
    # Under /tmp: tools/real_blender.sh bind-mounts /tmp into the chroot at the same path.
    path = Path(tempfile.mkdtemp(prefix="liesub-real-blender-", dir="/tmp"))
    yield path
    shutil.rmtree(path, ignore_errors=True)


@pytest.fixture(scope="session")
def extension_zip(workdir) -> Path:
    given = os.environ.get("LIESUB_ZIP")
    if given:
        path = Path(given).resolve()
        assert path.is_file(), f"LIESUB_ZIP={given} does not exist"
        # Copied under /tmp so the chroot sees it whatever the caller's path.
        copy = workdir / "given" / path.name
        copy.parent.mkdir()
        shutil.copy2(path, copy)
        return copy
    spec = importlib.util.spec_from_file_location(
        "liesub_build_extension", REPO / "tools" / "build_extension.py"
    )
    build_tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(build_tool)
    return build_tool.build(output_dir=workdir / "dist", staging=workdir / "staging")


@pytest.fixture(scope="session")
def blender(chroot_ready, workdir) -> RealBlender:
    resources = workdir / "user_resources"
    resources.mkdir()
    return RealBlender(user_resources=resources, workdir=workdir)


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
