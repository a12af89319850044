"""Files saved by an older Blender, opened in each real binary: the older-files suite
(tests/older_files) runs inside Blender 5.2 (sid) on the scene that Blender 4.3 (trixie's
binary) saved, and inside 4.3 on the scene that bpy 4.2 LTS saved. Each file is made by
``tests/older_files/make_scene.py`` (with a fit and a refinement LieSub made in that
version); the suite checks that it plays as it did, fits and refines it, saves and reopens
it and restores the dense keys exactly, and edits and restores LieSub's own controls. (The
batch command's test starts a bpy-module Python: bpy only.)
"""

from __future__ import annotations

import subprocess
import xml.etree.ElementTree as ET

import pytest
from realblender import REPO, SUITES, RealBlender, describe

pytestmark = pytest.mark.real_blender

MAKER = REPO / "tests" / "older_files" / "make_scene.py"
SUITE = REPO / "tests" / "older_files"
PY42 = REPO / ".venv-bpy42" / "bin" / "python"
#: suite -> the older Blender whose file it opens: another suite's binary, or bpy 4.2
OLDER = {"sid": "trixie", "trixie": "bpy4.2"}

#: Runs inside Blender (``--python``); argv after ``--``: repository, JUnit XML path, the
#: scene (LIESUB_OLDER_SCENE), then pytest's arguments.
INNER = r'''
import os
import sys

repo, junit, scene, *args = sys.argv[sys.argv.index("--") + 1:]
sys.path.insert(0, repo)
sys.dont_write_bytecode = True
os.environ["LIESUB_OLDER_SCENE"] = scene
import pytest

sys.exit(pytest.main([*args, "--junitxml", junit]))
'''


@pytest.fixture(scope="session")
def older_scene(blender, workdir):
    """``"<version>|<.blend>|<.npz>"`` of the scene the older Blender saved."""
    out = workdir / "older_scene"
    out.mkdir()
    blend, npz = out / "scene.blend", out / "played.npz"
    older = OLDER[blender.suite]
    if older == "bpy4.2":
        if not PY42.exists():
            pytest.fail(f"no bpy 4.2 environment at {PY42}: run make test-real")
        proc = subprocess.run([str(PY42), str(MAKER), str(blend), str(npz)], cwd=out,
                              capture_output=True, text=True, timeout=600)
        version = "4.2"
    else:
        resources = out / "user_resources"
        resources.mkdir()
        maker = RealBlender(suite=older, user_resources=resources, workdir=out)
        setup = maker.tool("setup")
        assert setup.returncode == 0, describe(setup)
        proc = maker.run("-b", "--factory-startup", "--python-exit-code", "1",
                         "--python", MAKER, "--", blend, npz)
        version = maker.version
        assert version == SUITES[older], describe(proc)
    assert proc.returncode == 0 and blend.is_file() and npz.is_file(), describe(proc)
    return f"{version}|{blend}|{npz}"


def test_a_file_saved_by_an_older_blender_is_fitted_and_refined_in_this_one(
        blender, workdir, test_packages, older_scene):
    script = workdir / "older_files.py"
    script.write_text(INNER)
    junit = workdir / "older_files.xml"
    proc = blender.run(
        "-b", "--factory-startup", "--python-exit-code", "1", "--python", script,
        "--", REPO, junit, older_scene, "-q", "-p", "no:cacheprovider",
        f"--basetemp={workdir / 'older_tmp'}", "-m", "bpy and not bpy_module", SUITE,
    )
    assert junit.is_file(), describe(proc)
    cases = list(ET.parse(junit).getroot().iter("testcase"))
    bad = [f"{c.get('name')}\n{x.get('message')}\n{x.text}" for c in cases
           for x in (*c.findall("failure"), *c.findall("error"), *c.findall("skipped"))]
    assert not bad, "\n\n".join(bad)
    names = {c.get("name").split("[")[0] for c in cases}
    assert names == {"test_an_older_file_plays_as_it_did",
                     "test_an_older_file_is_fitted_refined_saved_and_restored",
                     "test_liesub_data_of_an_older_file_stays_editable"}, describe(proc)
    assert proc.returncode == 0, describe(proc)
