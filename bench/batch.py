"""Section 4: ``python -m liesub_addon.batch`` over a folder of .blend files.

Ten .blend files are generated in ``bench/out/batch`` (ignored by git), each with 20 keyed
empties (8 keys on location, rotation_euler and scale, as in section 3). Every file is
refined (cubic_bspline, 3 rounds) and saved to another file:

- subprocess: one ``python -m liesub_addon.batch IN.blend --objects ... --output OUT.blend``
  per file, wall time from start to exit (interpreter start and ``import bpy`` included);
- in process: ``liesub_addon.batch.main([...])`` for every file in this (bpy) process: open,
  refine, save, without the interpreter start.

- one process: ``python -m liesub_addon.batch IN_00.blend ... IN_09.blend --all-animated
  --output-dir DIR``, every file in one subprocess (the interpreter starts once).

Also timed: ``python -c "import bpy"`` alone, ended with ``os._exit`` as the batch entry
ends (what every subprocess pays before it starts), and ``python -c "import bpy,
liesub_addon.api, liesub_addon.batch"`` (the whole fixed cost of one batch process: with
``PYTHONDONTWRITEBYTECODE`` set, the add-on's modules are compiled from source in every
process), so that the one-process time splits into the fixed cost and the cost per file.
Min of k passes over the folder, interleaved.

Run alone: ``.venv/bin/python bench/batch.py``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common import BENCH, QUICK, REPO, Section, load, sig, table  # noqa: E402

FILES = 4 if QUICK else 10
OBJECTS = 20
PASSES = 1 if QUICK else 2
OUT = BENCH / "out" / "batch"


def make_files():
    import blender_e2e as e2e
    import bpy

    OUT.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(FILES):
        e2e.reset_scene()
        objs, _ = e2e.build_objects(OBJECTS, seed=100 + i)
        path = OUT / f"in_{i:02d}.blend"
        bpy.ops.wm.save_as_mainfile(filepath=str(path))
        paths.append((path, [o.name for o in objs]))
    return paths


def argv_for(path, names):
    out = path.with_name(path.name.replace("in_", "out_"))
    return [str(path), "--objects", *names, "--scheme", "cubic_bspline", "--rounds", "3",
            "--output", str(out)]


def run_subprocess(argv):
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "liesub_addon.batch", *argv], cwd=REPO,
                       capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError(f"batch failed ({r.returncode}): {r.stderr.strip()}")
    return dt


#: The steps of one file in ``batch.main``, timed inside the in-process runs.
STEPS = (("open", "open_input"), ("find items", "find_items"), ("refine", "refine_with"),
         ("save", "save_output"))


def run_in_process(argv, steps=None):
    """``batch.main(argv)`` in this process; its seconds. ``steps`` (a dict): the seconds of
    each of :data:`STEPS` in this call are stored in it."""
    import contextlib
    import io

    import liesub_addon.api as api
    import liesub_addon.batch as lb

    acc = dict.fromkeys((label for label, _ in STEPS), 0.0)
    saved = []
    for label, name in STEPS:
        mod = api if name == "refine_with" else lb
        fn = getattr(mod, name)
        saved.append((mod, name, fn))

        def timed(*args, _fn=fn, _label=label, **kwargs):
            t = time.perf_counter()
            try:
                return _fn(*args, **kwargs)
            finally:
                acc[_label] += time.perf_counter() - t
        setattr(mod, name, timed)
    buf = io.StringIO()
    try:
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(buf):
            code = lb.main(list(argv))
        dt = time.perf_counter() - t0
    finally:
        for mod, name, fn in saved:
            setattr(mod, name, fn)
    if code != 0:
        raise RuntimeError(f"batch main returned {code}")
    if steps is not None:
        steps.update(acc)
    return dt


def _files_for_rate(fixed, per_file, rate=10.0) -> str:
    """Which folders one process refines at ``rate`` files/s, in words."""
    spare = 1.0 / rate - per_file
    if spare <= 0:
        return f"no folder reaches {rate:g} files/s"
    return f"a folder of {int(fixed / spare) + 1} files or more reaches {rate:g} files/s"


def run(results=None):
    from blender_e2e import quiet

    sec = Section("4. Batch: python -m liesub_addon.batch over a folder of .blend files")
    sec.say(f"{load()} (start); {FILES} files, {OBJECTS} keyed objects each (8 keys -> 57 "
            f"per F-curve, 9 F-curves per object); min of {PASSES} passes, interleaved.")
    with quiet():
        files = make_files()
    argvs = [argv_for(p, names) for p, names in files]
    sub = [float("inf")] * FILES
    inproc = [float("inf")] * FILES
    split: list = [None] * FILES        # the steps of each file's fastest in-process run
    bare = many = fixed = float("inf")
    many_argv = [str(p) for p, _ in files] + ["--all-animated", "--scheme", "cubic_bspline",
                                               "--rounds", "3", "--output-dir",
                                               str(OUT / "many")]
    for _ in range(PASSES):
        many = min(many, run_subprocess(many_argv))
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "import os, bpy; os._exit(0)"], cwd=REPO,
                       check=True, capture_output=True)
        bare = min(bare, time.perf_counter() - t0)
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "import os, bpy, liesub_addon.api, "
                        "liesub_addon.batch; os._exit(0)"], cwd=REPO, check=True,
                       capture_output=True)
        fixed = min(fixed, time.perf_counter() - t0)
        for i, argv in enumerate(argvs):
            sub[i] = min(sub[i], run_subprocess(argv))
            with quiet():
                steps: dict = {}
                dt = run_in_process(argv, steps)
                if dt < inproc[i]:
                    inproc[i], split[i] = dt, steps
    for _, argv in [(None, a) for a in argvs]:
        out = Path(argv[-1])
        if not out.is_file():
            raise RuntimeError(f"batch did not write {out}")
    t_sub, t_in = sum(sub), sum(inproc)
    rows = [
        ["subprocess (python -m liesub_addon.batch)", sig(t_sub), sig(t_sub / FILES * 1e3),
         sig(FILES / t_sub)],
        ["in process (batch.main, no interpreter start)", sig(t_in), sig(t_in / FILES * 1e3),
         sig(FILES / t_in)],
        ["one process for the folder (python -m liesub_addon.batch *.blend --output-dir)",
         sig(many), sig(many / FILES * 1e3), sig(FILES / many)],
        ["python -c 'import bpy' alone (per file)", "-", sig(bare * 1e3), "-"],
        ["subprocess minus import bpy (per file)", "-", sig((t_sub / FILES - bare) * 1e3),
         "-"],
        ["one process: its fixed cost (python -c 'import bpy, liesub_addon.api, "
         "liesub_addon.batch')", sig(fixed), "-", "-"],
        ["one process: per file (open, refine, save), fixed cost taken out", "-",
         sig((many - fixed) / FILES * 1e3), sig(FILES / (many - fixed))],
    ]
    sec.say(table(["how", "s for the folder", "ms / file", "files / s"], rows))
    sec.say()
    per_step = {label: sum(sp[label] for sp in split) / FILES for label, _ in STEPS}
    per_step["the rest (arguments, report, messages)"] = t_in / FILES - sum(per_step.values())
    sec.say()
    sec.say("Where a file's time goes in process (batch.main, each file's fastest run; the "
            "steps timed inside it):")
    sec.say()
    sec.say(table(["step", "ms / file", "share"],
                  [[k, sig(v * 1e3), f"{100 * v / (t_in / FILES):.0f} %"]
                   for k, v in per_step.items()], align=["l", "r", "r"]))
    sec.say()
    per_file = (many - fixed) / FILES
    sec.say(f"Interpreter start and import bpy are {bare / (t_sub / FILES) * 100:.0f} % of a "
            "subprocess run. One process for the folder: its fixed cost (interpreter and "
            f"import bpy {sig(bare)} s, the add-on's import {sig(fixed - bare)} s; "
            f"PYTHONDONTWRITEBYTECODE={os.environ.get('PYTHONDONTWRITEBYTECODE', '')!r}) is "
            f"{fixed / many * 100:.0f} % of its {sig(many)} s. 10 files/s on {FILES} files "
            f"needs the whole run within {FILES / 10:g} s; at {sig(per_file * 1e3)} ms per "
            f"file {_files_for_rate(fixed, per_file)}.")
    sec.say()
    sec.say(f"{load()} (end)")
    if results is not None:
        results["batch"] = dict(subprocess=t_sub, in_process=t_in, files=FILES, bare=bare,
                                many=many, fixed=fixed, steps=per_step)
    return sec.text()


if __name__ == "__main__":
    run()
