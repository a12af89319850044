"""A job bundle run with the real binary: the installed extension's batch.py writes the
bundle (``--openjd``), ``openjd check`` accepts it, ``openjd run`` (openjd-cli, on the host)
runs both steps with ``BlenderExecutable`` a launcher of the chroot's ``blender``, and the
merged report and the outputs equal those of one local run of the same files in the same
binary."""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys

import pytest
from realblender import SCRIPTS, TOOL, describe

pytestmark = pytest.mark.real_blender


def launcher(blender, path):
    """An executable that runs the suite's ``blender`` with the test's user resources."""
    path.write_text(f'#!/bin/sh\nexec env BLENDER_USER_RESOURCES="{blender.user_resources}" '
                    f'LIESUB_SUITE={blender.suite} "{TOOL}" run blender "$@"\n')
    path.chmod(0o755)
    return path


def openjd(*args):
    assert importlib.util.find_spec("openjd") is not None, (
        "openjd-cli is a test dependency: pip install openjd-cli (the Makefile's TEST_DEPS)")
    return subprocess.run([sys.executable, "-m", "openjd", *map(str, args)],
                          capture_output=True, text=True)


def without_times(value, out=None):
    if isinstance(value, dict):
        return {k: without_times(v, out) for k, v in value.items() if k != "seconds"}
    if isinstance(value, list):
        return [without_times(v, out) for v in value]
    return value.replace(str(out), "OUT") if isinstance(value, str) and out else value


def dump(blender, blend, out):
    """The keys of every object's F-curves and the actions of a saved file."""
    data = blender.run_json("-b", "--factory-startup", blend, "--python-exit-code", "1",
                            "--python", SCRIPTS / "dump_keys.py", "--", out, out=out)[1]
    assert data["filepath"] == str(blend)
    return {k: v for k, v in data.items() if k != "filepath"}


def test_bundle_runs_in_the_binary_like_a_local_run(installed, blender, in_blend, workdir):
    shots = workdir / "farm_shots"
    shots.mkdir()
    for i in (10, 20, 30):
        shutil.copy2(in_blend, shots / f"shot_{i}.blend")
    batch = blender.extension_dir / "batch.py"
    exe = launcher(blender, workdir / "blender-launcher")
    bundle, out, local = workdir / "bundle", workdir / "farm_out", workdir / "local_out"
    flags = ["--all-animated", "--rounds", "2"]
    proc = blender.run("-b", "--python", batch, "--", shots, *flags, "--output-dir", out,
                       "--openjd", bundle, "--chunk-size", "2", "--blender", exe)
    assert proc.returncode == 0, describe(proc)
    values = json.loads((bundle / "job_params.json").read_text())
    assert values["BatchScript"] == str(batch) and values["BlenderExecutable"] == str(exe)
    check = openjd("check", bundle / "template.yaml")
    assert check.returncode == 0, describe(check)
    run = openjd("run", bundle / "template.yaml", "--job-param",
                 f"file://{bundle / 'job_params.json'}")
    assert run.returncode == 0, describe(run)
    assert sorted(p.name for p in (out / "liesub-tasks").iterdir()) == [
        "files-0-1.json", "files-2-2.json"]
    merged = json.loads((out / "report.json").read_text())
    assert (merged["schema"], merged["exit_code"], merged["files_done"]) == (
        "liesub.batch", 0, 3)

    proc = blender.run("-b", "--python", batch, "--", shots, *flags, "--output-dir", local,
                       "--report", workdir / "local.json")
    assert proc.returncode == 0, describe(proc)
    want = json.loads((workdir / "local.json").read_text())
    for got, expected in zip(merged["files"], want["files"], strict=True):
        assert without_times(got, out) == without_times(expected, local)
    assert without_times(merged, out) == without_times(want, local)
    for name in ("shot_10.blend", "shot_20.blend", "shot_30.blend"):
        farm_keys = dump(blender, out / name, workdir / f"farm_{name}.json")
        local_keys = dump(blender, local / name, workdir / f"local_{name}.json")
        assert farm_keys == local_keys, name
        assert len(farm_keys["objects"]["Mover"]["location[0]"]["co"]) > 2 * 4  # refined
