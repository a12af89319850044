"""Batch on a farm: files per second per worker of an Open Job Description bundle run
locally by ``openjd run``, at chunk sizes 1, 10 and 100, against the same files in one
local batch process.

``FILES`` small .blend files are generated in ``bench/out/farm/in`` (ignored by git), each
with ``OBJECTS`` keyed empties (8 keys on location, rotation_euler and scale, as in
section 3). The same flags refine them (``--all-animated --scheme cubic_bspline --rounds
3``) in:

- one local process: ``python -m liesub_addon.batch in/ ... --output-dir DIR``;
- a bundle (``--openjd``) at each chunk size, run by ``openjd run`` (openjd-cli): one local
  session, so one worker running the tasks one after the other, then the merge step. The
  tasks' "Blender" is tools/bpy_blender.py's launcher, which runs ``batch.py`` with the bpy
  module as ``blender -b --python batch.py -- ...`` would; each task starts one Python and
  imports bpy and the add-on, as a Blender start would.

Wall time from the start of ``openjd run`` to its end (so its own start, each task's
session set-up and the merge step count). Also timed: the fixed cost of one batch process
(``python -c "import bpy, liesub_addon.api, liesub_addon.batch"``), which a chunk of N
files pays once for N files. One pass (chunk size 1 starts ``FILES`` processes).

Run alone: ``.venv/bin/python bench/farm.py`` (prints the section and puts it into
bench/results.md in place of the one there).
"""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common import BENCH, QUICK, REPO, Section, load, sig, table  # noqa: E402

FILES = 12 if QUICK else 100
OBJECTS = 4
CHUNKS = (1, 10, 100)
OUT = BENCH / "out" / "farm"
FLAGS = ["--all-animated", "--scheme", "cubic_bspline", "--rounds", "3"]
TITLE = "Farm: an Open Job Description bundle run by openjd run, by chunk size"


def make_files() -> Path:
    import blender_e2e as e2e
    import bpy

    folder = OUT / "in"
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    for i in range(FILES):
        e2e.reset_scene()
        e2e.build_objects(OBJECTS, seed=300 + i)
        bpy.ops.wm.save_as_mainfile(filepath=str(folder / f"shot_{i:03d}.blend"))
    return folder


def launcher() -> Path:
    spec = importlib.util.spec_from_file_location("bpy_blender", REPO / "tools" / "bpy_blender.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.write_launcher(OUT / "blender")


def timed(cmd) -> float:
    t0 = time.perf_counter()
    r = subprocess.run([str(c) for c in cmd], cwd=REPO, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError(f"{cmd[:4]} failed ({r.returncode}): {r.stdout[-2000:]}"
                           f"{r.stderr[-2000:]}")
    return dt


def check_report(path: Path) -> None:
    data = json.loads(path.read_text())
    if data["exit_code"] != 0 or data["files_done"] != FILES:
        raise RuntimeError(f"{path}: exit code {data['exit_code']}, {data['files_done']} done")


def run(results=None):
    from blender_e2e import quiet

    sec = Section(TITLE)
    sec.say(f"{load()} (start); {FILES} files, {OBJECTS} keyed objects each; flags "
            f"{' '.join(FLAGS)}; one pass, wall time.")
    sec.say()
    with quiet():
        folder = make_files()
    exe = launcher()
    batch = [sys.executable, "-m", "liesub_addon.batch"]
    fixed = timed([sys.executable, "-c", "import os, bpy, liesub_addon.api, "
                   "liesub_addon.batch; os._exit(0)"])
    local_out = OUT / "local"
    shutil.rmtree(local_out, ignore_errors=True)
    local = timed([*batch, folder, *FLAGS, "--output-dir", local_out, "--report",
                   OUT / "local.json"])
    check_report(OUT / "local.json")
    rows = [["one local batch process", "1", sig(local), sig(FILES / local), "1.00x"]]
    farm = {}
    for size in CHUNKS:
        bundle, out = OUT / f"bundle_{size}", OUT / f"out_{size}"
        for path in (bundle, out):
            shutil.rmtree(path, ignore_errors=True)
        timed([*batch, folder, *FLAGS, "--output-dir", out, "--openjd", bundle,
               "--chunk-size", size, "--blender", exe])
        seconds = timed([sys.executable, "-m", "openjd", "run", bundle / "template.yaml",
                         "--job-param", f"file://{bundle / 'job_params.json'}"])
        check_report(out / "report.json")
        tasks = -(-FILES // size)
        farm[size] = {"seconds": seconds, "tasks": tasks}
        rows.append([f"openjd run, chunk size {size}", str(tasks), sig(seconds),
                     sig(FILES / seconds), f"{local / seconds:.2f}x"])
    sec.say(table(["how", "Blender starts (tasks)", "s", "files / s per worker",
                   "against one process"], rows))
    sec.say()
    per_file = (local - fixed) / FILES
    sec.say(f"The fixed cost of one batch process (Python, import bpy and the add-on) is "
            f"{sig(fixed)} s and a file takes {sig(per_file * 1e3)} ms after it (one local "
            f"process, its fixed cost taken out). A chunk of N files costs about "
            f"{sig(fixed)} s + N x {sig(per_file * 1e3)} ms, so chunk size 1 spends "
            f"{100 * fixed / (fixed + per_file):.0f} % of a worker's time starting up, chunk "
            f"size 10 {100 * fixed / (fixed + 10 * per_file):.0f} % and chunk size 100 "
            f"{100 * fixed / (fixed + 100 * per_file):.0f} %. What openjd run adds on top "
            "(its own start, a session per task, the merge step) is in the measured times.")
    if results is not None:
        results["farm"] = {"files": FILES, "local": local, "fixed": fixed, "chunks": farm}
    return sec.text()


def _replace_section(text: str) -> None:
    """Put this section into bench/results.md in place of the one there (or at its end)."""
    path = BENCH / "results.md"
    old = path.read_text() if path.exists() else ""
    head = f"## {TITLE}"
    if head in old:
        start = old.index(head)
        end = old.find("\n## ", start + len(head))
        end = len(old) if end < 0 else end + 1
        new = old[:start] + text + ("\n" if end < len(old) else "") + old[end:]
    else:
        new = old.rstrip("\n") + "\n\n" + text
    path.write_text(new)


if __name__ == "__main__":
    _replace_section(run())
