"""Debian's Blender binaries (trixie's 4.3, sid's 5.2), as users run them: install the zip,
run the operator in background mode, run the headless batch script from inside the installed
extension. Each test runs on each binary (the ``suite`` fixture in conftest.py).

The expected keys are computed independently: the test scenes keep rotation static while
location moves (the SE(3) rule then reduces to the linear rule on translations) or rotate
about one fixed axis (a one-parameter subgroup: the rule acts linearly on the angle), and
the cubic B-spline's linear rule is written out below.
"""

from __future__ import annotations

import json
import math
import shutil
import zipfile

import numpy as np
import pytest
from realblender import EXTENSION_MODULE, SCRIPTS, describe

pytestmark = pytest.mark.real_blender

MOVER_FRAMES = (1.0, 11.0, 21.0, 31.0)
MOVER_LOCATIONS = ((0.0, 0.0, 0.0), (1.0, 2.0, 0.0), (3.0, 0.0, 1.0), (4.0, 4.0, 2.0))
MOVER_ROTATION = (0.1, 0.2, 0.3)
SPINNER_FRAMES = (1.0, 11.0, 21.0)
SPINNER_ANGLES = (0.0, 2.0 * math.pi, 4.0 * math.pi)
SPINNER_LOCATION = (1.0, 2.0, 3.0)


def cubic_bspline_linear(points, rounds: int) -> np.ndarray:
    """Open cubic B-spline subdivision in R^d with point-reflection boundary
    (p_{-1} = 2 p_0 - p_1): even (p_{i-1} + 6 p_i + p_{i+1}) / 8, odd (p_i + p_{i+1}) / 2."""
    p = np.asarray(points, dtype=float).reshape(len(points), -1)
    for _ in range(rounds):
        ext = np.concatenate([2 * p[:1] - p[1:2], p, 2 * p[-1:] - p[-2:-1]])
        out = np.empty((2 * len(p) - 1, p.shape[1]))
        out[0::2] = (ext[:-2] + 6 * ext[1:-1] + ext[2:]) / 8
        out[1::2] = (p[:-1] + p[1:]) / 2
        p = out
    return p


def curve(data: dict, obj: str, channel: str) -> np.ndarray:
    curves = data["objects"][obj]
    assert channel in curves, f"{obj} has no {channel} curve: {sorted(curves)}"
    return np.array(curves[channel]["co"]).reshape(-1, 2)


def assert_mover_refined(data: dict, rounds: int = 3) -> None:
    expected = cubic_bspline_linear(MOVER_LOCATIONS, rounds)
    n = len(expected)
    frames = MOVER_FRAMES[0] + (MOVER_FRAMES[1] - MOVER_FRAMES[0]) / 2**rounds * np.arange(n)
    for axis in range(3):
        co = curve(data, "Mover", f"location[{axis}]")
        assert co.shape == (n, 2)
        np.testing.assert_allclose(co[:, 0], frames, atol=1e-4)
        np.testing.assert_allclose(co[:, 1], expected[:, axis], atol=1e-5)
        assert data["objects"]["Mover"][f"location[{axis}]"]["interpolation"] == ["LINEAR"]
    # Unkeyed rotation stays at its static value (if it is keyed at all now).
    for axis in range(3):
        channel = f"rotation_euler[{axis}]"
        if channel in data["objects"]["Mover"]:
            values = curve(data, "Mover", channel)[:, 1]
            np.testing.assert_allclose(values, MOVER_ROTATION[axis], atol=1e-6)


def assert_spinner_refined(data: dict, rounds: int = 3) -> None:
    # A keyed spin stays a spin: two full turns, Euler Z growing continuously to 720 degrees.
    n = (len(SPINNER_FRAMES) - 1) * 2**rounds + 1
    frames = SPINNER_FRAMES[0] + 10.0 / 2**rounds * np.arange(n)
    co = curve(data, "Spinner", "rotation_euler[2]")
    assert co.shape == (n, 2)
    np.testing.assert_allclose(co[:, 0], frames, atol=1e-4)
    expected = cubic_bspline_linear(SPINNER_ANGLES, rounds)[:, 0]
    np.testing.assert_allclose(co[:, 1], expected, atol=1e-5)
    assert np.all(np.diff(co[:, 1]) > 0)
    for channel in ("rotation_euler[0]", "rotation_euler[1]"):
        if channel in data["objects"]["Spinner"]:
            np.testing.assert_allclose(curve(data, "Spinner", channel)[:, 1], 0.0, atol=1e-6)
    for axis in range(3):
        channel = f"location[{axis}]"
        if channel in data["objects"]["Spinner"]:
            values = curve(data, "Spinner", channel)[:, 1]
            np.testing.assert_allclose(values, SPINNER_LOCATION[axis], atol=1e-6)


def test_binary_is_the_suites_blender(blender):
    proc = blender.run("--version")
    assert proc.returncode == 0, describe(proc)
    # The suite's Blender or a newer one (Debian sid moves on; trixie stays at 4.3).
    head = proc.stdout.split()
    assert head[0] == "Blender", proc.stdout
    found = tuple(int(x) for x in head[1].split(".")[:2])
    wanted = tuple(int(x) for x in blender.minimum.split("."))
    assert found >= wanted, proc.stdout
    if blender.suite == "trixie":
        assert found == wanted, proc.stdout


def test_blenders_validator_accepts_the_zip(blender, extension_zip):
    proc = blender.run("--command", "extension", "validate", extension_zip)
    assert proc.returncode == 0, describe(proc)
    assert "Success" in proc.stdout


def test_install_file_installs_the_zip_contents(installed, blender, extension_zip):
    with zipfile.ZipFile(extension_zip) as zf:
        names = {i.filename for i in zf.infolist() if not i.is_dir()}
    ext = blender.extension_dir
    installed_files = {
        p.relative_to(ext).as_posix() for p in ext.rglob("*")
        if p.is_file() and "__pycache__" not in p.parts
    }
    assert installed_files == names
    assert (ext / "batch.py").is_file()


def test_install_file_prints_no_traceback(installed):
    # Blender 5.2's extension manager (bl_pkg) imports cattrs and requests when it registers:
    # without Debian's python3-cattr and python3-requests it prints a traceback.
    out = installed.stdout + installed.stderr
    assert "Traceback" not in out, describe(installed)
    assert 'Installed "liesub"' in out, describe(installed)


def test_install_file_enable_saves_the_preferences(installed, blender, workdir):
    out = workdir / "addon_state.json"
    _, data = blender.run_json(
        "-b", "--python-exit-code", "1", "--python", SCRIPTS / "addon_state.py", "--", out,
        out=out,
    )
    assert data["version"][:2] == [int(n) for n in blender.version.split(".")]
    assert EXTENSION_MODULE in data["addons"]
    assert data["op_module"].startswith(EXTENSION_MODULE + ".")


def test_operator_in_background_factory_startup(installed, blender, workdir):
    out = workdir / "operator.json"
    _, data = blender.run_json(
        "-b", "--factory-startup", "--addons", EXTENSION_MODULE, "--python-exit-code", "1",
        "--python", SCRIPTS / "run_operator.py", "--", out,
        '{"scheme": "CUBIC_BSPLINE", "rounds": 3, "group": "SE3"}',
        out=out,
    )
    assert data["result"] == ["FINISHED"]
    assert data["op_module"].startswith(EXTENSION_MODULE + ".")
    assert_mover_refined(data)
    assert_spinner_refined(data)
    # keep_original (default on): both original actions are still there next to the new keys.
    assert len(data["actions"]) == 4, data["actions"]


def test_operator_refines_a_frame_range_only(installed, blender, workdir):
    # Frames 11 to 31 of the four-point scheme, one round: the key at frame 1 stays as it
    # is and serves as a neighbour; inside, the interpolatory rule written out by hand
    # (the last interval's ghost point is the reflection 2 p3 - p2).
    out = workdir / "operator_range.json"
    _, data = blender.run_json(
        "-b", "--factory-startup", "--addons", EXTENSION_MODULE, "--python-exit-code", "1",
        "--python", SCRIPTS / "run_operator.py", "--", out,
        '{"scheme": "FOUR_POINT", "rounds": 1, "frame_range": "CUSTOM", '
        '"frame_start": 11, "frame_end": 31}',
        out=out,
    )
    assert data["result"] == ["FINISHED"]
    p = np.array(MOVER_LOCATIONS)
    expected = np.array([p[0], p[1], (-p[0] + 9 * p[1] + 9 * p[2] - p[3]) / 16, p[2],
                         (-p[1] + 10 * p[2] + 7 * p[3]) / 16, p[3]])
    for axis in range(3):
        co = curve(data, "Mover", f"location[{axis}]")
        np.testing.assert_allclose(co[:, 0], [1, 11, 16, 21, 26, 31], atol=1e-4)
        np.testing.assert_allclose(co[:, 1], expected[:, axis], atol=1e-5)
    spin = curve(data, "Spinner", "rotation_euler[2]")
    np.testing.assert_allclose(spin[:, 0], [1, 11, 16, 21], atol=1e-4)
    np.testing.assert_allclose(spin[:, 1], [0, 2 * math.pi, 3 * math.pi, 4 * math.pi],
                               atol=1e-4)


def test_operator_with_a_bad_option_exits_nonzero(installed, blender, workdir):
    out = workdir / "operator_bad.json"
    proc = blender.run(
        "-b", "--factory-startup", "--addons", EXTENSION_MODULE, "--python-exit-code", "1",
        "--python", SCRIPTS / "run_operator.py", "--", out, '{"scheme": "NO_SUCH_SCHEME"}',
    )
    assert proc.returncode != 0, describe(proc)
    assert "NO_SUCH_SCHEME" in proc.stdout + proc.stderr
    assert not out.exists()


def run_batch(blender, in_blend, *args):
    batch = blender.extension_dir / "batch.py"
    return blender.run("-b", in_blend, "--python", batch, "--", *map(str, args))


def test_batch_script_refines_and_saves(installed, blender, in_blend, workdir):
    out_blend = workdir / "batch_out.blend"
    proc = run_batch(
        blender, in_blend, "--objects", "Mover", "Spinner", "--scheme", "cubic_bspline",
        "--rounds", "3", "--output", out_blend,
    )
    assert proc.returncode == 0, describe(proc)
    assert out_blend.is_file(), describe(proc)
    dump = workdir / "batch_out.json"
    _, data = blender.run_json(
        "-b", "--factory-startup", out_blend, "--python-exit-code", "1",
        "--python", SCRIPTS / "dump_keys.py", "--", dump, out=dump,
    )
    assert_mover_refined(data)
    assert_spinner_refined(data)
    # The input file is untouched.
    dump_in = workdir / "batch_in.json"
    _, original = blender.run_json(
        "-b", "--factory-startup", in_blend, "--python-exit-code", "1",
        "--python", SCRIPTS / "dump_keys.py", "--", dump_in, out=dump_in,
    )
    assert curve(original, "Mover", "location[0]").shape == (4, 2)
    assert curve(original, "Spinner", "rotation_euler[2]").shape == (3, 2)


def test_batch_script_many_files_with_a_report(installed, blender, in_blend, workdir):
    # As a pipeline runs it: Blender opens each file itself, one process for all of them.
    shots = workdir / "shots"
    shots.mkdir()
    inputs = [shots / f"shot_{i}.blend" for i in (10, 20, 30)]
    for path in inputs:
        shutil.copy2(in_blend, path)
    out, report = workdir / "refined", workdir / "refined" / "report.json"
    proc = blender.run("-b", "--python", blender.extension_dir / "batch.py", "--", *inputs,
                       "--all-animated", "--rounds", "2", "--output-dir", out,
                       "--report", report)
    assert proc.returncode == 0, describe(proc)
    data = json.loads(report.read_text())
    assert (data["schema"], data["version"], data["exit_code"]) == ("liesub.batch", 1, 0)
    assert (data["files_done"], data["files_total"]) == (3, 3)
    for path, record in zip(inputs, data["files"], strict=True):
        assert (record["status"], record["written"]) == ("refined", True)
        assert record["output"] == str(out / path.name)
        items = {i["label"]: i for i in record["report"]["items"]}
        assert set(items) == {"Mover", "Spinner"}
        assert (items["Mover"]["keys_read"], items["Spinner"]["keys_read"]) == (4, 3)
    assert "[3/3] shot_30.blend: refined" in proc.stderr
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [p.name for p in inputs] + ["report.json"])
    dump = workdir / "batch_many.json"
    _, data = blender.run_json(
        "-b", "--factory-startup", out / "shot_20.blend", "--python-exit-code", "1",
        "--python", SCRIPTS / "dump_keys.py", "--", dump, out=dump,
    )
    assert_mover_refined(data, rounds=2)
    assert_spinner_refined(data, rounds=2)


def test_batch_script_missing_object_exits_nonzero(installed, blender, in_blend, workdir):
    out_blend = workdir / "batch_missing.blend"
    proc = run_batch(
        blender, in_blend, "--objects", "Mover", "NoSuchObject", "--scheme", "cubic_bspline",
        "--rounds", "2", "--output", out_blend,
    )
    assert proc.returncode != 0, describe(proc)
    assert "NoSuchObject" in proc.stdout + proc.stderr
    assert not out_blend.exists()


def test_batch_script_bad_option_exits_nonzero(installed, blender, in_blend, workdir):
    out_blend = workdir / "batch_bad.blend"
    proc = run_batch(
        blender, in_blend, "--objects", "Mover", "--scheme", "no_such_scheme",
        "--output", out_blend,
    )
    assert proc.returncode != 0, describe(proc)
    assert "no_such_scheme" in proc.stdout + proc.stderr
    assert not out_blend.exists()
