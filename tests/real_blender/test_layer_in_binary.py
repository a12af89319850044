"""The Blender-layer tests (tests/blender) inside each real binary's own Python.

tests/blender is written for the bpy module, and most of it runs unchanged inside a Blender
binary (``blender -b --python`` a script that calls ``pytest.main``). That reaches Blender 5.2
(sid's binary, Python 3.14), for which no bpy wheel runs on this Python, and 4.3 (trixie's),
a release the bpy environments do not test. The checkout's add-on code is imported, not the
installed zip (test_real_blender.py tests the zip).

Left out: the files whose tests start a bpy-module Python of their own (``sys.executable``
running ``-m liesub_addon.batch``, the demo scripts or ``openjd run`` of a bundle that does;
in a binary ``sys.executable`` is a plain Python) or use the bpy wheel's extension tool.
They run through bpy, and the same paths in a binary (the batch script, the extension tool,
installing the zip) are tested in test_real_blender.py, a bundle run by ``openjd run``
against each binary in test_farm_binary.py.

pytest, hypothesis and scipy (Debian's packages) are installed into the chroot on first use
(the ``test_packages`` fixture).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from realblender import REPO, describe

pytestmark = pytest.mark.real_blender

LAYER_TESTS = REPO / "tests" / "blender"
#: Files of tests/blender that need a separate bpy-module Python or the bpy wheel.
BPY_MODULE_ONLY = ("test_batch.py", "test_demo.py", "test_lazy_imports.py", "test_openjd.py",
                   "test_package.py")
MODULES = sorted(p.name for p in LAYER_TESTS.glob("test_*.py") if p.name not in BPY_MODULE_ONLY)

#: Runs inside Blender (``--python``); argv after ``--``: repository, JUnit XML path, then
#: pytest's arguments.
INNER = r'''
import sys

import bpy

repo, junit, *args = sys.argv[sys.argv.index("--") + 1:]
sys.path.insert(0, repo)
sys.dont_write_bytecode = True  # no __pycache__ of the binary's Python in the checkout
import pytest

print("liesub layer tests in Blender", ".".join(map(str, bpy.app.version)), flush=True)
sys.exit(pytest.main([*args, "--junitxml", junit]))
'''


@pytest.fixture(scope="session")
def layer_run(blender, workdir, test_packages):
    """One run of the layer tests in the binary: its process and its JUnit XML root."""
    script = workdir / "layer_tests.py"
    script.write_text(INNER)
    junit = workdir / "layer_tests.xml"
    ignores = [f"--ignore={LAYER_TESTS / name}" for name in BPY_MODULE_ONLY]
    # cwd is workdir (hypothesis keeps its examples there); basetemp keeps pytest's
    # temporary directories out of the ones the outer run uses.
    proc = blender.run(
        "-b", "--factory-startup", "--python-exit-code", "1", "--python", script,
        "--", REPO, junit, "-q", "-p", "no:cacheprovider",
        "-m", "not real_blender and not bpy_module",
        f"--basetemp={workdir / 'layer_tmp'}", *ignores, LAYER_TESTS,
    )
    assert junit.is_file(), describe(proc)
    return proc, ET.parse(junit).getroot()


def test_layer_tests_ran_in_this_binary(layer_run, blender):
    proc, _root = layer_run
    assert f"liesub layer tests in Blender {blender.version}." in proc.stdout, describe(proc)
    assert proc.returncode == 0, describe(proc)


@pytest.mark.parametrize("module", MODULES, ids=lambda m: m.removesuffix(".py"))
def test_layer_module_passes_in_the_binary(layer_run, module):
    proc, root = layer_run
    stem = Path(module).stem
    cases = [c for c in root.iter("testcase") if c.get("classname", "").split(".")[2:3] == [stem]]
    failed = [
        f"{c.get('classname')}::{c.get('name')}\n{bad.get('message')}\n{bad.text}"
        for c in cases for bad in (*c.findall("failure"), *c.findall("error"))
    ]
    passed = [c for c in cases if not any(x.tag in ("failure", "error", "skipped") for x in c)]
    assert not failed, "\n\n".join(failed)
    assert passed, f"no test of {module} passed\n{describe(proc)}"
