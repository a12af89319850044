"""The headless entry point liesub_addon/batch.py, run in subprocesses with this venv's python
(``python -m liesub_addon.batch``, the script path as ``blender --python`` runs it, and the
copy inside an installed extension)."""

from __future__ import annotations

import importlib.util
import json
import math
import os
import subprocess
import sys

import helpers as h
import numpy as np
import pytest
import schema_check

pytestmark = pytest.mark.bpy

BATCH = h.REPO / "liesub_addon" / "batch.py"

BUILD_INPUT = r"""
import math, os, sys
sys.path.insert(0, sys.argv[2])
import bpy
import helpers as h
h.reset_scene()
mover = h.new_object("Mover", "XYZ")
h.insert_keys(mover, [1, 9, 17, 25],
              location=[(0, 0, 0), (1, 2, 0), (3, 0, 1), (4, 4, 2)],
              rotation=[(0, 0, 0), (0.3, 0.1, 0), (0.5, 0.4, 0.2), (0.9, 0.5, 0.3)])
spinner = h.new_object("Spinner", "XYZ")
h.insert_keys(spinner, [1, 21, 41],
              rotation=[(0, 0, 0), (0, 0, 2 * math.pi), (0, 0, 4 * math.pi)])
broken = h.new_object("Broken", "XYZ")
h.insert_keys(broken, [1, 11, 21], location=[(0, 0, 0), (1, 0, 0), (2, 0, 0)])
h.fcurve(broken, "location", 0).keyframe_points[1].co.y = float("nan")
arm = h.new_armature("Rig", ["A", "B"])
for pb in arm.pose.bones:
    pb.rotation_mode = "QUATERNION"
    h.insert_keys(pb, [1, 11, 21], location=[(0, 0, 0), (1, 0, 0), (1, 1, 0)],
                  rotation=[(1, 0, 0, 0), (0.9, 0.3, 0, 0), (0.8, 0.3, 0.3, 0.1)])
bpy.ops.object.mode_set(mode="OBJECT")
bpy.ops.wm.save_as_mainfile(filepath=sys.argv[1])
h._unregister_at_exit()
sys.stdout.flush()
os._exit(0)
"""


@pytest.fixture(scope="module")
def in_blend(tmp_path_factory):
    path = tmp_path_factory.mktemp("batch") / "in.blend"
    proc = subprocess.run(
        [sys.executable, "-c", BUILD_INPUT, str(path), str(h.REPO / "tests" / "blender")],
        capture_output=True, text=True, cwd=h.REPO,
        env=dict(os.environ, PYTHONPATH=str(h.REPO)),
    )
    assert path.is_file(), proc.stdout + proc.stderr
    return path


@pytest.fixture(scope="module")
def original(in_blend):
    return h.dump_keys(in_blend)


def batch_module(*args):
    return h.run_python(["-m", "liesub_addon.batch", *map(str, args)], module=True)


def curve(dump, obj, path):
    return np.array(dump[obj][path])


def describe(proc):
    return f"exit {proc.returncode}\nstdout:\n{proc.stdout[-3000:]}\nstderr:\n{proc.stderr[-3000:]}"


# --------------------------------------------------------------------------- success
def test_objects_refined_and_saved(in_blend, original, tmp_path):
    out = tmp_path / "out.blend"
    proc = batch_module(in_blend, "--objects", "Mover", "Spinner", "--scheme", "cubic_bspline",
                        "--rounds", "3", "--output", out)
    assert proc.returncode == 0, describe(proc)
    assert out.is_file()
    assert "Refined 2 items" in proc.stdout
    assert "cubic_bspline C2 for dense keys (Theorem 5, k = 1)" in proc.stdout
    data = h.dump_keys(out)
    for j in range(3):
        co = curve(data, "Mover", f"location[{j}]")
        np.testing.assert_allclose(co[:, 0], np.arange(1.0, 25.5, 1.0))  # 3 * 2^3 + 1 keys
    # open animation: first and last key kept
    for j in range(3):
        before = curve(original, "Mover", f"location[{j}]")
        after = curve(data, "Mover", f"location[{j}]")
        np.testing.assert_allclose(after[[0, -1]], before[[0, -1]], atol=1e-6)
    spin = curve(data, "Spinner", "rotation_euler[2]")
    np.testing.assert_allclose(spin[:, 1], 2 * math.pi * (spin[:, 0] - 1) / 20, atol=1e-4)
    # not selected: untouched
    assert data["Broken"] == original["Broken"]
    assert data["Rig"] == original["Rig"]
    # the original actions are kept (the control actions, with a fake user); the refined
    # keys are in one new generated action per refined object
    new = sorted(set(data["__actions__"]) - set(original["__actions__"]))
    assert len(new) == 2 and all(name.endswith(".liesub") for name in new), new
    kept = [name[:-len(".liesub")] for name in new]
    assert all(data["__actions__"][name] for name in kept), data["__actions__"]
    # the input file is not changed
    assert h.dump_keys(in_blend) == original


def test_bones_refined_others_untouched(in_blend, original, tmp_path):
    out = tmp_path / "bones.blend"
    proc = batch_module(in_blend, "--bones", "Rig:A", "--scheme", "four_point", "--rounds", "2",
                        "--output", out)
    assert proc.returncode == 0, describe(proc)
    data = h.dump_keys(out)
    a = curve(data, "Rig", 'pose.bones["A"].location[0]')
    np.testing.assert_allclose(a[:, 0], np.arange(1.0, 21.5, 2.5))
    # interpolatory: the keys are kept at their frames
    np.testing.assert_allclose(a[::4], curve(original, "Rig", 'pose.bones["A"].location[0]'),
                               atol=1e-6)
    for path, co in original["Rig"].items():
        if '"B"' in path:
            assert data["Rig"][path] == co
    assert data["Mover"] == original["Mover"]


def test_options_reach_the_operator(in_blend, original, tmp_path):
    out = tmp_path / "options.blend"
    proc = batch_module(
        in_blend, "--objects", "Mover", "--scheme", "four_point", "--tension", "0.05",
        "--rounds", "2", "--group", "so3_r3", "--cyclic", "off", "--key-placement", "frames",
        "--no-keep-original", "--output", out,
    )
    assert proc.returncode == 0, describe(proc)
    assert "four_point (w = 1/20)" in proc.stdout
    data = h.dump_keys(out)
    for j in range(3):
        np.testing.assert_array_equal(curve(data, "Mover", f"location[{j}]")[:, 0],
                                      np.arange(1.0, 26.0))
    assert set(data["__actions__"]) == set(original["__actions__"])
    # so3_r3: translation by the linear four-point rule with w = 1/20, sampled on frames;
    # the keys (frames 1, 9, 17, 25) are kept
    x = curve(data, "Mover", "location[0]")
    np.testing.assert_allclose(x[[0, 8, 16, 24], 1],
                               curve(original, "Mover", "location[0]")[:, 1], atol=1e-6)


def test_extrapolated_ends_with_four_point(in_blend, original, tmp_path):
    runs = {}
    for ends in ("reflect", "extrapolate"):
        out, report = tmp_path / f"{ends}.blend", tmp_path / f"{ends}.json"
        proc = batch_module(in_blend, "--objects", "Mover", "--scheme", "four_point",
                            "--rounds", "2", "--ends", ends, "--report", report,
                            "--output", out)
        assert proc.returncode == 0, describe(proc)
        data = json.loads(report.read_text())
        assert data["options"]["ends"] == data["files"][0]["report"]["options"]["ends"] == (
            ends.upper())
        runs[ends] = h.dump_keys(out)
    for j in range(3):
        before = curve(original, "Mover", f"location[{j}]")
        reflect = curve(runs["reflect"], "Mover", f"location[{j}]")
        extrapolate = curve(runs["extrapolate"], "Mover", f"location[{j}]")
        np.testing.assert_allclose(extrapolate[::4], before, atol=1e-6)   # keys kept
        np.testing.assert_array_equal(extrapolate[[0, -1]], reflect[[0, -1]])
        if j == 0:
            next_to_ends = np.r_[1:4, -4:-1]
            assert np.abs(extrapolate[next_to_ends, 1] - reflect[next_to_ends, 1]).min() > 1e-4


def test_bspline_degree_and_shortest_rotation_path(in_blend, tmp_path):
    out = tmp_path / "degree.blend"
    proc = batch_module(in_blend, "--objects", "Spinner", "--scheme", "bspline", "--degree", "5",
                        "--rounds", "1", "--rotation-path", "shortest", "--no-keep-holds",
                        "--output", out)
    assert proc.returncode == 0, describe(proc)
    assert "bspline (degree 5)" in proc.stdout
    data = h.dump_keys(out)
    # the keys 0, 360, 720 degrees are one orientation: the short way is no turn at all
    # (refined through, as --no-keep-holds asks; kept as a hold it would keep its 3 keys)
    spin = curve(data, "Spinner", "rotation_euler[2]")
    assert len(spin) == 5
    np.testing.assert_allclose(np.mod(spin[:, 1] + 1e-3, 2 * math.pi), 1e-3, atol=1e-4)


def test_script_mode_with_the_file_already_open(in_blend, tmp_path):
    # As `blender -b IN.blend --python batch.py -- ...` runs it: the file is open, the
    # arguments follow "--", IN.blend is not repeated, the package is found from the path.
    out = tmp_path / "script.blend"
    code = (
        "import runpy, sys, bpy\n"
        f"bpy.ops.wm.open_mainfile(filepath={str(in_blend)!r})\n"
        f"sys.argv = ['blender', '-b', {str(in_blend)!r}, '--python', {str(BATCH)!r}, '--',\n"
        f"            '--objects', 'Mover', '--rounds', '1', '--output', {str(out)!r}]\n"
        f"runpy.run_path({str(BATCH)!r}, run_name='__main__')\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=str(tmp_path), env={k: v for k, v in os.environ.items()
                                                  if k != "PYTHONPATH"})
    assert proc.returncode == 0, describe(proc)
    assert "add-on liesub_addon" in proc.stdout
    assert len(curve(h.dump_keys(out), "Mover", "location[0]")) == 7


def test_script_path_with_input_given(in_blend, tmp_path):
    out = tmp_path / "path.blend"
    proc = subprocess.run(
        [sys.executable, str(BATCH), "--", str(in_blend), "--objects", "Mover", "--rounds", "2",
         "--output", str(out)],
        capture_output=True, text=True, cwd=str(tmp_path),
        env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"},
    )
    assert proc.returncode == 0, describe(proc)
    assert len(curve(h.dump_keys(out), "Mover", "location[0]")) == 13


# --------------------------------------------------------------------------- failure
@pytest.mark.parametrize(
    "args, words",
    [
        (["--objects", "Mover", "NoSuchObject"], ["NoSuchObject", "not found"]),
        (["--bones", "Rig:NoSuchBone"], ["NoSuchBone", "Rig"]),
        (["--bones", "NoRig:A"], ["NoRig"]),
        (["--bones", "Mover:A"], ["Mover", "not an armature"]),
        (["--bones", "RigA"], ["RigA", "ARMATURE:BONE"]),
        (["--objects", "Mover", "--scheme", "no_such_scheme"], ["no_such_scheme"]),
        (["--objects", "Mover", "--rounds", "9"], ["--rounds", "9"]),
        (["--objects", "Mover", "--tension", "0.1"], ["--tension"]),
        (["--objects", "Mover", "--scheme", "chaikin", "--degree", "4"], ["--degree"]),
        (["--objects", "Mover", "--group", "se2"], ["se2"]),
        (["--objects", "Mover", "--ends", "extrapolate"],
         ["--ends extrapolate", "four_point or six_point", "cubic_bspline"]),
        ([], ["nothing to refine"]),
    ],
)
def test_bad_arguments_exit_nonzero_and_write_nothing(in_blend, tmp_path, args, words):
    out = tmp_path / "bad.blend"
    proc = batch_module(in_blend, *args, "--output", out)
    assert proc.returncode == 2, describe(proc)
    for word in words:
        assert word in proc.stderr, describe(proc)
    assert not out.exists()


def test_refinement_error_exits_1_names_the_object(in_blend, original, tmp_path):
    out = tmp_path / "broken.blend"
    proc = batch_module(in_blend, "--objects", "Mover", "Broken", "--output", out)
    assert proc.returncode == 1, describe(proc)
    assert "Broken" in proc.stderr and "not finite" in proc.stderr
    assert not out.exists()


def test_missing_input_file(tmp_path):
    out = tmp_path / "none.blend"
    proc = batch_module(tmp_path / "missing.blend", "--objects", "Mover", "--output", out)
    assert proc.returncode == 2, describe(proc)
    assert "missing.blend" in proc.stderr
    assert not out.exists()


# --------------------------------------------------------------------------- extension
INSTALL = r"""
import os, sys
import bpy
bpy.ops.extensions.package_install_files(repo="user_default", filepath=sys.argv[1],
                                         enable_on_install=False)
repo = next(r for r in bpy.context.preferences.extensions.repos if r.module == "user_default")
print("REPO_DIR " + repo.directory)
sys.stdout.flush()
os._exit(0)
"""


def _build_tool():
    spec = importlib.util.spec_from_file_location(
        "liesub_build_extension_batch", h.REPO / "tools" / "build_extension.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_batch_inside_an_installed_extension(in_blend, tmp_path):
    tool = _build_tool()
    zip_path = tool.build(output_dir=tmp_path / "dist", blender_ext=tool.find_blender_ext(),
                          staging=tmp_path / "staging")
    resources = tmp_path / "resources"
    resources.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["BLENDER_USER_RESOURCES"] = str(resources)
    proc = subprocess.run([sys.executable, "-c", INSTALL, str(zip_path)], capture_output=True,
                          text=True, env=env, cwd=str(tmp_path))
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("REPO_DIR ")]
    assert lines, describe(proc)
    installed_batch = os.path.join(lines[-1][len("REPO_DIR "):], "liesub", "batch.py")
    assert os.path.isfile(installed_batch)
    out = tmp_path / "ext.blend"
    proc = subprocess.run(
        [sys.executable, installed_batch, str(in_blend), "--objects", "Mover", "--rounds", "1",
         "--output", str(out)],
        capture_output=True, text=True, env=env, cwd=str(tmp_path),
    )
    assert proc.returncode == 0, describe(proc)
    assert "add-on bl_ext.user_default.liesub" in proc.stdout
    assert len(curve(h.dump_keys(out), "Mover", "location[0]")) == 7
    bad = subprocess.run(
        [sys.executable, installed_batch, str(in_blend), "--objects", "Nobody", "--output",
         str(tmp_path / "x.blend")],
        capture_output=True, text=True, env=env, cwd=str(tmp_path),
    )
    assert bad.returncode == 2 and "Nobody" in bad.stderr, describe(bad)


def test_parse_args_maps_options_to_operator_properties():
    from liesub_addon import batch

    args = batch.parse_args(["in.blend", "--objects", "A", "--scheme", "dfh", "--tension",
                             "0.01", "--group", "so3_r3", "--cyclic", "on", "--key-placement",
                             "frames", "--rotation-path", "keyed", "--no-keep-original",
                             "--rounds", "4", "--output", "o.blend",
                             "--interpolation", "bezier"])
    assert batch.operator_kwargs(args) == {
        "scheme": "DFH", "rounds": 4, "group": "SO3_R3", "cyclic": "ON",
        "key_placement": "FRAMES", "keep_original": False, "rotation_path": "KEYED",
        "tension": 0.01, "interpolation": "BEZIER", "ends": "REFLECT", **SCOPE_DEFAULTS,
        **FIT_DEFAULTS,
    }
    assert json.dumps(batch.operator_kwargs(batch.parse_args(
        ["--objects", "A", "--output", "o.blend"])), sort_keys=True) == json.dumps({
            "scheme": "CUBIC_BSPLINE", "rounds": 3, "group": "SE3", "cyclic": "AUTO",
            "key_placement": "SUBDIVISION", "keep_original": True,
            "rotation_path": "AUTO", "interpolation": "LINEAR", "ends": "REFLECT",
            **SCOPE_DEFAULTS, **FIT_DEFAULTS},
        sort_keys=True)
    args = batch.parse_args(["--objects", "A", "--output", "o.blend", "--no-keep-holds",
                             "--single-user", "--frame-range", "custom", "--frame-start",
                             "-5", "--frame-end", "40"])
    assert {k: v for k, v in batch.operator_kwargs(args).items() if k in SCOPE_DEFAULTS} == {
        "keep_holds": False, "single_user": True, "frame_range": "CUSTOM",
        "frame_start": -5, "frame_end": 40}


#: The operator keywords of the holds, shared-action and frame-range flags by default.
SCOPE_DEFAULTS = {"keep_holds": True, "single_user": False, "frame_range": "ALL",
                  "frame_start": 1, "frame_end": 250}
#: The fit's own options by default (used by --fit only).
FIT_DEFAULTS = {"fit_distance": 1.0, "fit_angle": 0.5, "fit_above_noise": True,
                "fit_channels_alone": False, "fit_count": 0, "fit_impacts": True,
                "fit_impact_threshold": 0.5, "fit_overhang": True}




# --------------------------------------------------------------------------- many files
# A shot: Cam (4 keys), Prop (3 keys) and Static (1 key) in collection "Props", Rig with
# keyed bones A, B and an unkeyed bone C; with BROKEN, an object with a NaN key too.
SHOT = r"""
h.reset_scene()
props = bpy.data.collections.new("Props")
bpy.context.scene.collection.children.link(props)
cam = h.new_object("Cam", "XYZ")
h.insert_keys(cam, [1, 9, 17, 25], location=[(0, 0, 0), (1, 2, 0), (3, 0, 1), (4, 4, 2)],
              rotation=[(0, 0, 0), (0.3, 0.1, 0), (0.5, 0.4, 0.2), (0.9, 0.5, 0.3)])
prop = h.new_object("Prop", "QUATERNION")
h.insert_keys(prop, [1, 5, 9], location=[(0, 0, 0), (0, 1, 0), (1, 1, 0)])
static = h.new_object("Static")
h.insert_keys(static, [1], location=[(0, 0, 0)])
for ob in (prop, static):
    props.objects.link(ob)
arm = h.new_armature("Rig", ["A", "B", "C"])
for pb in arm.pose.bones[:2]:
    h.insert_keys(pb, [1, 11, 21], location=[(0, 0, 0), (1, 0, 0), (1, 1, 0)])
bpy.ops.object.mode_set(mode="OBJECT")
if BROKEN:
    broken = h.new_object("Broken", "XYZ")
    h.insert_keys(broken, [1, 11, 21], location=[(0, 0, 0), (1, 0, 0), (2, 0, 0)])
    h.fcurve(broken, "location", 0).keyframe_points[1].co.y = float("nan")
"""

BUILD_SHOTS = r"""
import os, sys
sys.path.insert(0, sys.argv[1])
import bpy
import helpers as h
for spec in sys.argv[3:]:
    path, _, broken = spec.partition("=")
    exec(sys.argv[2], {"h": h, "bpy": bpy, "BROKEN": broken == "broken"})
    bpy.ops.wm.save_as_mainfile(filepath=path)
h._unregister_at_exit()
sys.stdout.flush()
os._exit(0)
"""


@pytest.fixture(scope="module")
def shots(tmp_path_factory):
    """shots/a.blend, shots/b.blend (good) and shots/c_broken.blend (a NaN key)."""
    folder = tmp_path_factory.mktemp("shots")
    paths = [folder / "a.blend", folder / "b.blend", folder / "c_broken.blend"]
    specs = [str(paths[0]), str(paths[1]), f"{paths[2]}=broken"]
    proc = subprocess.run(
        [sys.executable, "-c", BUILD_SHOTS, str(h.REPO / "tests" / "blender"), SHOT, *specs],
        capture_output=True, text=True, cwd=h.REPO, env=dict(os.environ, PYTHONPATH=str(h.REPO)))
    assert all(p.is_file() for p in paths), proc.stdout + proc.stderr
    return paths


def batch_schema():
    from liesub_addon import api, batch

    return batch.batch_schema(api)


def items_of(record):
    return {i["label"]: i for i in record["report"]["items"]}


def test_many_files_all_animated_with_a_report(shots, tmp_path):
    a, b, _ = shots
    before = {p: p.read_bytes() for p in (a, b)}
    out, report = tmp_path / "out" / "nested", tmp_path / "report.json"
    proc = batch_module(a, b, "--all-animated", "--rounds", "1", "--output-dir", out,
                        "--report", report)
    assert proc.returncode == 0, describe(proc)
    data = json.loads(report.read_text())
    schema_check.assert_valid(data, batch_schema())
    assert (data["exit_code"], data["files_done"], data["files_total"]) == (0, 2, 2)
    assert data["options"]["rounds"] == 1 and data["options"]["scheme"] == "CUBIC_BSPLINE"
    assert [f["output"] for f in data["files"]] == [str(out / "a.blend"), str(out / "b.blend")]
    for record in data["files"]:
        assert (record["status"], record["exit_code"], record["written"]) == ("refined", 0, True)
        items = items_of(record)
        assert set(items) == {"Cam", "Prop", "Rig: A", "Rig: B"}  # Static: one key
        assert items["Cam"]["keys_read"] == 4 and items["Rig: A"]["kind"] == "bone"
        assert items["Prop"]["rotation_mode"] == "QUATERNION"
        assert record["report"]["keys_written"] == sum(i["keys_written"] for i in items.values())
    # progress on stderr, the summaries on stdout
    assert "[1/2] a.blend: 4 items" in proc.stderr and "[2/2] b.blend: refined" in proc.stderr
    assert proc.stdout.count("Refined 4 items") == 2 and "2/2 files done" in proc.stdout
    dump = h.dump_keys(out / "b.blend")
    assert len(dump["Cam"]["location[0]"]) == 7
    assert len(dump["Rig"]['pose.bones["A"].location[0]']) == 5
    assert len(dump["Static"]["location[0]"]) == 1
    assert {p: p.read_bytes() for p in (a, b)} == before  # inputs never changed
    assert sorted(p.name for p in out.iterdir()) == ["a.blend", "b.blend"]  # no temp files


def test_patterns_report_to_stdout_and_exit_3_for_skipped(shots, tmp_path):
    out = tmp_path / "one.blend"
    proc = batch_module(shots[0], "--objects", "*a*", "--bones", "Rig:[AC]", "--scheme",
                        "chaikin", "--report", "-", "--output", out)
    assert proc.returncode == 3, describe(proc)
    data = json.loads(proc.stdout)  # nothing else on stdout
    schema_check.assert_valid(data, batch_schema())
    record = data["files"][0]
    assert (data["exit_code"], record["status"], record["written"]) == (3, "skipped", True)
    items = items_of(record)
    assert set(items) == {"Cam", "Static", "Rig: A", "Rig: C"}  # Prop, Rig, Rig: B unmatched
    assert items["Static"]["status"] == items["Rig: C"]["status"] == "skipped"
    assert items["Cam"]["status"] == "refined"
    assert "skipped Static" in proc.stderr and "skipped Rig: C" in proc.stderr
    assert "Refined 2 items" in proc.stderr and "saved" in proc.stderr
    dump = h.dump_keys(out)
    assert len(dump["Cam"]["location[0]"]) == 4 * 2**3  # chaikin, open: 2n per round
    assert len(dump["Prop"]["location[0]"]) == 3


def run_script(*args):
    """As ``blender -b --python batch.py -- ...`` runs it: the arguments after "--"."""
    return subprocess.run([sys.executable, str(BATCH), "--", *map(str, args)],
                          capture_output=True, text=True,
                          env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"})


@pytest.mark.parametrize("codes,worst", [
    ([0, 3, 0], 3),             # a skipped item outranks success
    ([3, 1, 0], 1),             # a failed file outranks a skipped one, in either order
    ([0, 1, 3], 1),
    ([3, 2], 2),                # bad input outranks everything
    ([1, 2, 3, 0], 2),
    ([None, 3], 3),             # a file not run counts for nothing
    ([None, None], 0),
])
def test_the_run_exits_with_its_files_worst_code(codes, worst):
    """The combined exit code is the most severe, not the largest: 3 (skipped) lies between
    0 and 1, so a plain max over [3, 1] would say 3."""
    from liesub_addon import batch_report

    assert batch_report.worst_code([{"exit_code": c} for c in codes]) == worst


def test_keep_going_and_each_file_atomic(shots, tmp_path):
    a, b, broken = shots
    stop, keep = tmp_path / "stop", tmp_path / "keep"
    proc = run_script(a, broken, b, "--all-animated", "--rounds", "1", "--output-dir", stop,
                      "--report", stop / "r.json")
    assert proc.returncode == 1, describe(proc)
    data = json.loads((stop / "r.json").read_text())
    assert [f["status"] for f in data["files"]] == ["refined", "failed", "not_run"]
    assert data["files_done"] == 2 and data["exit_code"] == 1
    assert sorted(p.name for p in stop.iterdir()) == ["a.blend", "r.json"]
    assert "c_broken.blend" in proc.stderr and "Broken" in proc.stderr
    assert "--keep-going" in proc.stderr

    proc = run_script(a, broken, b, "--all-animated", "--rounds", "1", "--output-dir", keep,
                      "--keep-going", "--report", keep / "r.json")
    assert proc.returncode == 1, describe(proc)
    data = json.loads((keep / "r.json").read_text())
    files = data["files"]
    assert [f["status"] for f in files] == ["refined", "failed", "refined"]
    assert [f["written"] for f in files] == [True, False, True]
    failed = items_of(files[1])
    assert failed["Broken"]["status"] == "failed" and "not finite" in failed["Broken"]["errors"][0]
    assert failed["Cam"]["status"] == "not_written"
    assert sorted(p.name for p in keep.iterdir()) == ["a.blend", "b.blend", "r.json"]
    assert "[3/3] b.blend: refined" in proc.stderr


def test_a_failed_save_exits_1_and_the_other_files_are_saved(shots, tmp_path):
    a, b, _ = shots
    out = tmp_path / "out"
    (out / "a.blend").mkdir(parents=True)  # a folder where a.blend would be saved
    proc = batch_module(a, b, "--all-animated", "--rounds", "1", "--output-dir", out,
                        "--keep-going", "--report", tmp_path / "r.json")
    assert proc.returncode == 1, describe(proc)
    data = json.loads((tmp_path / "r.json").read_text())
    assert [f["status"] for f in data["files"]] == ["failed", "refined"]
    assert "cannot save" in data["files"][0]["error"] and data["exit_code"] == 1
    assert (out / "a.blend").is_dir() and sorted(p.name for p in out.iterdir()) == [
        "a.blend", "b.blend"]  # no temporary file left


def test_output_equal_to_an_input_is_refused(shots):
    a = shots[0]
    before = a.read_bytes()
    same = f"{a.parent}/../{a.parent.name}/./a.blend"
    proc = batch_module(a, "--objects", "Cam", "--output", same, "--report", "-")
    assert proc.returncode == 2, describe(proc)
    assert "is an input file" in proc.stderr
    assert a.read_bytes() == before
    data = json.loads(proc.stdout)  # the report says why nothing ran
    schema_check.assert_valid(data, batch_schema())
    assert data["exit_code"] == 2 and "is an input file" in data["error"]
    assert data["files"] == [] and data["options"] is None


# --------------------------------------------------------------------------- in process
def parse(*argv):
    from liesub_addon import batch

    return batch.parse_args(list(map(str, argv)))


@pytest.mark.parametrize("argv, words", [
    (["a.blend", "b.blend", "--objects", "A", "--output", "o.blend"], ["--output-dir"]),
    (["a.blend", "--objects", "A"], ["--output", "--output-dir"]),
    (["a.blend", "--objects", "A", "--output", "o.blend", "--output-dir", "d"], ["--output"]),
    (["a.blend", "--output", "o.blend"], ["nothing to refine", "--all-animated"]),
    (["a.blend", "--objects", "A", "--output", "o.blend", "--fit-distance", "2"],
     ["--fit-distance applies to --fit only"]),
    (["a.blend", "--objects", "A", "--output", "o.blend", "--no-fit-impacts", "--fit-count",
      "9"], ["--fit-count, --no-fit-impacts applies to --fit only"]),
])
def test_bad_argument_combinations(argv, words, capsys):
    with pytest.raises(SystemExit) as exc:
        parse(*argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert all(w in err for w in words), err


def test_fit_flags_with_fit_are_taken():
    args = parse("a.blend", "--objects", "A", "--output", "o.blend", "--fit",
                 "--fit-distance", "2", "--no-fit-impacts")
    assert args.fit and args.fit_distance == 2.0 and args.fit_impacts is False
    plain = parse("a.blend", "--objects", "A", "--output", "o.blend", "--rounds", "2")
    assert not plain.fit and plain.rounds == 2


def test_plan_files_refuses_collisions(tmp_path):
    from liesub_addon import batch

    one, two = tmp_path / "x" / "s.blend", tmp_path / "y" / "s.blend"
    for p in (one, two):
        p.parent.mkdir()
        p.write_bytes(b"")
    out = tmp_path / "out"
    plan = batch.plan_files(parse(one, "--all-animated", "--output-dir", out))
    assert plan == [(one.resolve(), (out / "s.blend").resolve())] and out.is_dir()
    cases = [
        ([one, two, "--output-dir", out], "would both be saved"),
        ([one, one, "--output-dir", out], "given twice"),
        ([one, "--output-dir", one.parent], "is an input file"),
        ([one, "--output", one.parent / ".." / "x" / "s.blend"], "is an input file"),
        ([one, "--output", tmp_path / "nope" / "o.blend"], "output folder does not exist"),
        ([tmp_path / "missing.blend", "--output-dir", out], "missing.blend"),
        (["--output-dir", out], "no input file"),
        ([one, "--output-dir", out, "--report", tmp_path / "no" / "r.json"], "--report"),
    ]
    for argv, words in cases:
        with pytest.raises(batch.BatchError, match=words) as exc:
            batch.plan_files(parse(*argv, "--all-animated"))
        assert exc.value.code == 2
    # no input given: the file Blender has open
    assert batch.plan_files(parse("--all-animated", "--output-dir", out), str(two)) == [
        (two.resolve(), (out / "s.blend").resolve())]


def test_selection_flags(tmp_path):
    import bpy

    from liesub_addon import api, batch
    from liesub_addon.blender.items import item_label

    exec(SHOT, {"h": h, "bpy": bpy, "BROKEN": False})

    def labels(*flags):
        args = parse("x.blend", *flags, "--output", "o.blend")
        return [item_label(i) for i in batch.find_items(args, api)]

    assert labels("--objects", "Cam*", "Prop") == ["Cam", "Prop"]
    assert labels("--objects", "?a*") == ["Cam"]
    assert labels("--bones", "Rig:*") == ["Rig: A", "Rig: B", "Rig: C"]
    assert labels("--bones", "R*:B", "Rig:A") == ["Rig: B", "Rig: A"]
    assert labels("--collection", "Props") == ["Prop", "Static"]
    assert labels("--collection", "Props", "--all-animated") == ["Prop"]
    assert labels("--all-animated") == ["Cam", "Prop", "Rig: A", "Rig: B"]
    assert labels("--objects", "Rig", "Cam", "--all-animated") == [
        "Rig", "Cam", "Prop", "Rig: A", "Rig: B"]  # added up, duplicates dropped
    for flags, words in [
        (["--objects", "Nobody", "Z*"], ["'Nobody' not found", "no object matches 'Z*'"]),
        (["--bones", "Cam:A", "Rig:D", "Rig:X*", "No*:A"],
         ["'Cam' (of --bones 'Cam:A') is not an armature", "bone 'D' not found in armature",
          "no bone matches 'X*'", "no armature matches 'No*'"]),
        (["--collection", "Nope"], ["collection 'Nope' not found"]),
    ]:
        with pytest.raises(batch.BatchError) as exc:
            batch.find_items(parse("x.blend", *flags, "--output", "o.blend"), api)
        assert exc.value.code == 2
        assert all(w in str(exc.value) for w in words), str(exc.value)

