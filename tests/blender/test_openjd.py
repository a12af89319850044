"""The batch command on a farm (liesub_addon/farm.py): ``--openjd DIR`` bundles checked by
``openjd check`` and run by ``openjd run`` (openjd-cli, a test dependency), ``--commands
FILE`` lines run one by one, both against a local run of the same files and flags; and the
bad inputs that are refused before anything is written.

The tasks run ``BLENDER -b --python batch.py -- ...``. There is no Blender binary here, so
``BlenderExecutable`` is tools/bpy_blender.py's launcher: it runs the same command line as
``python batch.py -- ...`` with this venv's bpy module (the real binary's run is in
tests/real_blender/test_farm_binary.py).
"""

from __future__ import annotations

import importlib.util
import json
import os
import shlex
import subprocess
import sys

import helpers as h
import pytest
import schema_check
from test_batch import BUILD_SHOTS, SHOT

pytestmark = pytest.mark.bpy

FLAGS = ["--all-animated", "--scheme", "four_point", "--rounds", "1"]  # in the table's order


def _launcher_module():
    spec = importlib.util.spec_from_file_location("liesub_bpy_blender",
                                                  h.REPO / "tools" / "bpy_blender.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def blender(tmp_path_factory):
    """The stand-in for ``blender`` (tools/bpy_blender.py) for this venv's python."""
    return _launcher_module().write_launcher(tmp_path_factory.mktemp("bin") / "blender")


@pytest.fixture(scope="module")
def shots(tmp_path_factory):
    """good/: a.blend, b.blend and d{{x}}.blend (braces, as a template's format strings
    have them); mixed/: a.blend, c_broken.blend (a NaN key) and e.blend; empty/."""
    root = tmp_path_factory.mktemp("farm")
    good = [root / "good" / n for n in ("a.blend", "b.blend", "d{{x}}.blend")]
    mixed = [root / "mixed" / n for n in ("a.blend", "c_broken.blend", "e.blend")]
    for p in (*good, *mixed, root / "empty" / "x"):
        p.parent.mkdir(exist_ok=True)
    specs = [str(p) + ("=broken" if "broken" in p.name else "") for p in (*good, *mixed)]
    proc = subprocess.run(
        [sys.executable, "-c", BUILD_SHOTS, str(h.REPO / "tests" / "blender"), SHOT, *specs],
        capture_output=True, text=True, cwd=h.REPO, env=dict(os.environ, PYTHONPATH=str(h.REPO)))
    assert all(p.is_file() for p in (*good, *mixed)), proc.stdout + proc.stderr
    return root


def batch(*args, cwd=None):
    return h.run_python(["-m", "liesub_addon.batch", *map(str, args)], module=True, cwd=cwd)


def openjd(*args):
    """``openjd ARGS`` (openjd-cli) in a subprocess."""
    assert importlib.util.find_spec("openjd") is not None, (
        "openjd-cli is a test dependency: pip install openjd-cli (the Makefile's TEST_DEPS)")
    return subprocess.run([sys.executable, "-m", "openjd", *map(str, args)],
                          capture_output=True, text=True)


def describe(proc):
    return f"exit {proc.returncode}\nstdout:\n{proc.stdout[-6000:]}\nstderr:\n{proc.stderr[-4000:]}"


def local_run(inputs, out, *flags):
    """A local run of ``inputs`` (one process, every file run) and its report."""
    proc = batch(*inputs, *FLAGS, *flags, "--keep-going", "--output-dir", out, "--report",
                 out.parent / f"{out.name}.json")
    return proc, json.loads((out.parent / f"{out.name}.json").read_text())


def without_times(value, out_dir=None):
    """``value`` with every ``seconds`` left out and ``out_dir`` spelled OUT."""
    if isinstance(value, dict):
        return {k: without_times(v, out_dir) for k, v in value.items() if k != "seconds"}
    if isinstance(value, list):
        return [without_times(v, out_dir) for v in value]
    if isinstance(value, str) and out_dir is not None:
        return value.replace(str(out_dir), "OUT")
    return value


def assert_same_report(merged, farm_out, local, local_out):
    from liesub_addon import api
    from liesub_addon import batch as lb

    schema_check.assert_valid(merged, lb.batch_schema(api))
    assert len(merged["files"]) == len(local["files"])
    for got, want in zip(merged["files"], local["files"], strict=True):
        assert without_times(got, farm_out) == without_times(want, local_out)
    assert without_times(merged, farm_out) == without_times(local, local_out)


def assert_same_outputs(farm_out, local_out, names):
    written = sorted(p.name for p in farm_out.glob("*.blend"))
    assert written == sorted(names)
    for name in names:
        farm, local = h.dump_keys(farm_out / name), h.dump_keys(local_out / name)
        assert farm == local, name
        assert len(farm["Cam"]["location[0]"]) > 4  # refined, not copied


def template_of(bundle):
    import yaml  # openjd-cli's dependency

    return yaml.safe_load((bundle / "template.yaml").read_text())


# --------------------------------------------------------------------------- the bundle
def test_bundle_of_a_folder_runs_like_a_local_run(shots, blender, tmp_path):
    good = shots / "good"
    names = sorted(p.name for p in good.glob("*.blend"))
    bundle, out = tmp_path / "bundle", tmp_path / "farm_out"
    proc = batch(good, *FLAGS, "--output-dir", out, "--openjd", bundle, "--chunk-size", 2,
                 "--blender", blender)
    assert proc.returncode == 0, describe(proc)
    assert "3 files in 2 tasks of up to 2" in proc.stdout
    assert sorted(p.name for p in bundle.iterdir()) == [
        "job_params.json", "parameter_values.yaml", "template.yaml"]  # a folder: no assets
    assert not out.exists()  # a bundle runs nothing
    check = openjd("check", bundle / "template.yaml")
    assert check.returncode == 0 and "passes validation" in check.stdout, describe(check)

    template = template_of(bundle)
    assert template["specificationVersion"] == "jobtemplate-2023-09"
    params = {p["name"]: p for p in template["parameterDefinitions"]}
    assert (params["InputFolder"]["dataFlow"], params["OutputFolder"]["dataFlow"]) == (
        "IN", "OUT")
    assert params["BlenderExecutable"]["default"] == str(blender)
    assert params["BatchScript"]["default"] == str(h.REPO / "liesub_addon" / "batch.py")
    assert shlex.split(params["Flags"]["default"]) == FLAGS
    refine, merge = template["steps"]
    assert merge["dependencies"] == [{"dependsOn": refine["name"]}]
    assert refine["parameterSpace"]["taskParameterDefinitions"][0]["range"] == "0-2"
    values = json.loads((bundle / "job_params.json").read_text())
    import yaml

    listed = yaml.safe_load((bundle / "parameter_values.yaml").read_text())["parameterValues"]
    assert {p["name"]: p["value"] for p in listed} == values
    assert values["ChunkSize"] == 2 and values["InputFolder"] == str(good)

    run = openjd("run", bundle / "template.yaml", "--job-param",
                 f"file://{bundle / 'job_params.json'}")
    assert run.returncode == 0, describe(run)
    assert sorted(p.name for p in (out / "liesub-tasks").iterdir()) == [
        "files-0-1.json", "files-2-2.json"]  # one report per task, two tasks of 2 and 1
    merged = json.loads((out / "report.json").read_text())
    assert merged["exit_code"] == 0 and merged["files_done"] == 3

    proc, local = local_run([good], tmp_path / "local")
    assert proc.returncode == 0, describe(proc)
    assert_same_report(merged, out, local, tmp_path / "local")
    assert_same_outputs(out, tmp_path / "local", names)


def test_a_failing_file_fails_the_job_and_the_others_are_written(shots, blender, tmp_path):
    mixed = shots / "mixed"
    # the failing file first in a chunk of two: the chunk's other file still runs
    inputs = [mixed / "c_broken.blend", mixed / "a.blend", mixed / "e.blend"]
    bundle, out, report = tmp_path / "bundle", tmp_path / "out", tmp_path / "r" / "job.json"
    report.parent.mkdir()
    proc = batch(*inputs, *FLAGS, "--output-dir", out, "--report", report, "--openjd",
                 bundle, "--chunk-size", 2, "--blender", blender)
    assert proc.returncode == 0, describe(proc)
    refs = (bundle / "asset_references.yaml").read_text()
    import yaml

    assets = yaml.safe_load(refs)["assetReferences"]
    assert assets["inputs"]["filenames"] == [str(p) for p in inputs]
    assert assets["outputs"]["directories"] == [str(out)]
    params = {p["name"]: p for p in template_of(bundle)["parameterDefinitions"]}
    assert params["InputFolder"]["dataFlow"] == "NONE"  # the files are the job's inputs
    assert params["ReportFile"]["default"] == str(report)

    run = openjd("run", bundle / "template.yaml", "--job-param",
                 f"file://{bundle / 'job_params.json'}")
    assert run.returncode != 0, describe(run)
    # every task ran (files 0-1 and 2); the merge step failed the job
    assert sorted(p.name for p in (out / "liesub-tasks").iterdir()) == [
        "files-0-1.json", "files-2-2.json"]
    assert "Running step 'Merge'" in run.stdout, describe(run)
    assert "exited with code: 1" in run.stdout, describe(run)
    merged = json.loads(report.read_text())
    assert merged["exit_code"] == 1
    assert [f["status"] for f in merged["files"]] == ["failed", "refined", "refined"]
    assert "c_broken.blend" in merged["files"][0]["error"]
    assert "Broken" in merged["files"][0]["error"]

    proc, local = local_run(inputs, tmp_path / "local")
    assert proc.returncode == 1, describe(proc)
    assert_same_report(merged, out, local, tmp_path / "local")
    assert_same_outputs(out, tmp_path / "local", ["a.blend", "e.blend"])


# --------------------------------------------------------------------------- command lines
def test_command_lines_run_like_a_local_run(shots, blender, tmp_path):
    good = shots / "good"
    names = sorted(p.name for p in good.glob("*.blend"))
    cmds, out = tmp_path / "jobs.txt", tmp_path / "out"
    proc = batch(good, *FLAGS, "--output-dir", out, "--commands", cmds, "--chunk-size", 2,
                 "--blender", blender)
    assert proc.returncode == 0, describe(proc)
    lines = cmds.read_text().splitlines()
    assert len(lines) == 2
    words = [shlex.split(line) for line in lines]
    assert [w[:3] for w in words] == [[str(blender), "-b", "--python"]] * 2
    assert [str(good / n) for n in names[:2]] == words[0][5:7]  # the chunk's files, named
    (merge_line,) = (tmp_path / "jobs.merge.txt").read_text().splitlines()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    for line in lines:  # as GNU parallel or a Slurm array would, each in its own shell
        run = subprocess.run(line, shell=True, capture_output=True, text=True, env=env)
        assert run.returncode == 0, describe(run)
    run = subprocess.run(merge_line, shell=True, capture_output=True, text=True, env=env)
    assert run.returncode == 0, describe(run)
    merged = json.loads((out / "report.json").read_text())
    proc, local = local_run([good], tmp_path / "local")
    assert_same_report(merged, out, local, tmp_path / "local")
    assert_same_outputs(out, tmp_path / "local", names)


def test_merge_before_the_tasks_names_the_missing_files(shots, blender, tmp_path):
    mixed = shots / "mixed"
    cmds, out = tmp_path / "jobs", tmp_path / "out"
    proc = batch(mixed, *FLAGS, "--output-dir", out, "--commands", cmds, "--blender", blender)
    assert proc.returncode == 0, describe(proc)
    merge_line = (tmp_path / "jobs.merge").read_text().strip()
    run = subprocess.run(merge_line, shell=True, capture_output=True, text=True)
    assert run.returncode == 2, describe(run)
    merged = json.loads((out / "report.json").read_text())
    assert merged["exit_code"] == 2 and merged["files_done"] == 0
    assert "no task report has a.blend, c_broken.blend, e.blend" in merged["error"]
    assert [f["status"] for f in merged["files"]] == ["not_run"] * 3


# --------------------------------------------------------------------------- bad input
def main(*argv, capsys):
    from liesub_addon import batch as lb

    code = lb.main(list(map(str, argv)))
    return code, capsys.readouterr().err


@pytest.mark.parametrize("flags, words", [
    (["--rounds", "9"], ["--rounds must be between"]),
    (["--ends", "extrapolate", "--scheme", "cubic_bspline"], ["--ends extrapolate applies"]),
    (["--chunk-size", "0"], ["--chunk-size must be 1 or more, got 0"]),
    (["--output", "x.blend"], ["--output-dir, not --output"]),
    (["--report", "-"], ["not to stdout"]),
    (["--blender", ""], ["--blender"]),
])
@pytest.mark.parametrize("target", ["--openjd", "--commands"])
def test_bad_flags_are_refused_before_anything_is_written(shots, tmp_path, capsys, flags,
                                                          words, target):
    out, where = tmp_path / "out", tmp_path / "bundle"
    argv = [shots / "good", "--all-animated", target, where, *flags]
    if "--output" not in flags:
        argv += ["--output-dir", out]
    code, err = main(*argv, capsys=capsys)
    assert code == 2, err
    assert all(w in err for w in words), err
    assert list(tmp_path.iterdir()) == []


def test_a_bundle_chunk_is_at_most_deadline_clouds_largest(shots, tmp_path, capsys):
    argv = [shots / "good", "--all-animated", "--output-dir", tmp_path / "out",
            "--chunk-size", "151"]
    code, err = main(*argv, "--openjd", tmp_path / "bundle", capsys=capsys)
    assert code == 2 and "--chunk-size must be at most 150" in err, err
    assert not (tmp_path / "bundle").exists()
    code, err = main(*argv, "--commands", tmp_path / "jobs.txt", capsys=capsys)
    assert code == 0, err  # a command list is for any manager: no such limit
    assert len((tmp_path / "jobs.txt").read_text().splitlines()) == 1


@pytest.mark.parametrize("inputs, output, words", [
    (["good"], "good/out", ["is inside the input folder", "good"]),
    (["good"], "good", ["is an input file"]),  # the output folder is the input folder
    (["mixed/a.blend", "mixed/e.blend"], "mixed/sub/out", ["inside the input folder"]),
    (["good/a.blend"], "", ["is inside --output-dir"]),  # the output folder holds the input
    (["empty"], "out", ["no .blend file in folder", "empty"]),
    ([], "out", ["no input file"]),
    (["good/nope.blend"], "out", ["input file not found", "nope.blend"]),
])
def test_bad_input_sets_are_refused(shots, tmp_path, capsys, inputs, output, words):
    bundle = tmp_path / "bundle"
    before = sorted(str(p) for p in shots.rglob("*"))
    out = shots / output if output and output != "out" else (
        tmp_path / "out" if output else shots)
    code, err = main(*[shots / p for p in inputs], "--all-animated", "--output-dir", out,
                     "--openjd", bundle, capsys=capsys)
    assert code == 2, err
    assert all(w in err for w in words), err
    assert not bundle.exists()
    assert sorted(str(p) for p in shots.rglob("*")) == before  # no output folder made


def test_a_bundle_folder_that_is_not_empty_needs_force(shots, tmp_path, capsys):
    bundle = tmp_path / "bundle"
    bundle.mkdir()
    (bundle / "notes.txt").write_text("mine")
    argv = [shots / "good", "--all-animated", "--output-dir", tmp_path / "out", "--openjd",
            bundle]
    code, err = main(*argv, capsys=capsys)
    assert code == 2 and "is not empty" in err and "--force" in err, err
    assert sorted(p.name for p in bundle.iterdir()) == ["notes.txt"]
    code, err = main(*argv, "--force", capsys=capsys)
    assert code == 0, err
    assert sorted(p.name for p in bundle.iterdir()) == [
        "job_params.json", "notes.txt", "parameter_values.yaml", "template.yaml"]
    assert (bundle / "notes.txt").read_text() == "mine"
    cmds = tmp_path / "jobs.txt"
    cmds.write_text("old\n")
    code, err = main(*argv[:-2], "--commands", cmds, capsys=capsys)
    assert code == 2 and "exists" in err and cmds.read_text() == "old\n", err


# --------------------------------------------------------------------------- in process
def test_yaml_writer_reads_back_with_the_names_kept():
    import yaml

    from liesub_addon import farm

    names = ["a.blend", "we{{ird}}.blend", 'q"uote\\s.blend', "ü n/é.blend"]
    value = {"a": [{"b": 1, "c": "x: y"}, "z"], "d": {"e": True, "f": []},
             "data": farm._names_data(names)}
    back = yaml.safe_load(farm.to_yaml(value) + "\n")  # as the bundle writes it
    assert back == value
    assert "{" not in back["data"] and json.loads(back["data"]) == names


CODES = {"refined": 0, "skipped": 3, "failed": 1, "error": 2}


def _task_report(path, first, names, options, status="refined"):
    from liesub_addon import batch_report

    records = [{"input": f"/elsewhere/{n}", "output": f"/o/{n}", "status": status,
                "exit_code": CODES[status], "written": status in ("refined", "skipped"),
                "error": None, "seconds": 0.5, "report": None} for n in names]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(batch_report.run_report(
        batch_report.worst_code(records), None, options, len(names), len(names), 1.0,
        records)))


def test_merge_orders_by_task_and_refuses_stale_reports(tmp_path):
    from liesub_addon import farm

    inputs = [tmp_path / "in" / f"s{k}.blend" for k in range(5)]
    out = tmp_path / "out"
    tasks = out / farm.TASKS_DIR
    _task_report(tasks / "files-3-4.json", 3, ["s3.blend", "s4.blend"], {"rounds": 1},
                 status="skipped")
    _task_report(tasks / "files-0-2.json", 0, ["s0.blend", "s1.blend", "s2.blend"],
                 {"rounds": 1}, status="failed")
    report = farm.merge(inputs, out)
    # a failure (1) outranks skipped items (3): the codes' severity, not their size
    assert report["error"] is None and report["exit_code"] == 1
    assert [f["input"] for f in report["files"]] == [str(p) for p in inputs]
    assert report["files"][3]["output"] == str(out / "s3.blend")  # the merge's own paths
    assert report["seconds"] == 2.0 and report["options"] == {"rounds": 1}
    # an earlier job's report with other chunks overlaps: refused, both named
    _task_report(tasks / "files-2-3.json", 2, ["s2.blend", "s3.blend"], {"rounds": 1})
    report = farm.merge(inputs, out)
    assert report["exit_code"] == 2
    assert "s2.blend is in task reports files-0-2.json and files-2-3.json" in report["error"]
    (tasks / "files-0-2.json").unlink()
    _task_report(tasks / "files-0-1.json", 0, ["s0.blend", "s1.blend"], {"rounds": 1},
                 status="error")
    _task_report(tasks / "files-2-2.json", 2, ["s2.blend"], {"rounds": 1})
    (tasks / "files-2-3.json").unlink()
    report = farm.merge(inputs, out)
    assert (report["error"], report["exit_code"]) == (None, 2)  # 2 outranks 3 and 0
    _task_report(tasks / "files-3-4.json", 3, ["s3.blend", "s4.blend"], {"rounds": 2})
    assert "disagree on the options" in farm.merge(inputs, out)["error"]
    _task_report(tasks / "files-3-4.json", 3, ["s3.blend", "other.blend"], {"rounds": 1})
    assert "has /elsewhere/other.blend where" in farm.merge(inputs, out)["error"]
    assert "does not fit the 3 inputs" in farm.merge(inputs[:3], out)["error"]


def test_given_flags_reparse_to_the_same_options():
    from liesub_addon import batch as lb

    argv = ["x.blend", "--objects", "Cam*", "A B", "--bones", "Rig:*", "--scheme", "dfh",
            "--tension", "0.01", "--no-keep-original", "--fit", "--fit-distance", "0.25",
            "--output-dir", "o", "--keep-going", "--chunk-size", "3"]
    args = lb.parse_args(argv)
    again = lb.parse_args(["--output-dir", "o", "--flags", shlex.join(args.given_flags)])
    assert lb.operator_kwargs(again) == lb.operator_kwargs(args)
    assert (again.objects, again.bones, again.fit) == (["Cam*", "A B"], ["Rig:*"], True)
    assert "--keep-going" not in args.given_flags and "x.blend" not in args.given_flags
