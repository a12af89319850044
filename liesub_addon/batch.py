"""Headless refinement of keyed rigid-body animation in .blend files.

With the ``bpy`` module::

    python -m liesub_addon.batch shots/*.blend --all-animated --output-dir out/ \
        --report out/report.json
    python -m liesub_addon.batch IN.blend --objects "Cam*" --bones "Rig:*" --output OUT.blend

With a Blender binary (the file is opened by Blender; IN.blend may be left out)::

    blender -b IN.blend --python path/to/liesub/batch.py -- --objects Cube --output OUT.blend

Each input is opened in turn in this one process; the chosen objects and pose bones are
refined with :func:`liesub_addon.api.refine_with` (the operator's steps, without
``bpy.ops``) and the file is saved whole to its output (``--output`` for one input,
``--output-dir`` keeps each file's name), never to an input. ``--report`` writes the JSON
report (:data:`BATCH_SCHEMA`). Items refined before are refined again from their control
keys; ``--restore`` / ``--freeze`` give the named items their original keys back or make
their refined keys plain instead; ``--fit`` fits control poses to their dense keys
(:func:`liesub_addon.api.fit_with`, the ``--fit-...`` flags). Exit codes: 0 every
requested item was refined, 3 some were skipped (fewer than two keys; listed on stderr), 1 a
refinement or a save failed, 2 bad arguments, missing files, objects, bones or collections
(named on stderr).

On a farm: ``--openjd DIR`` writes an Open Job Description job bundle and ``--commands
FILE`` plain command lines for the same inputs and flags instead of running; the tasks run
this file with ``--chunk`` and the job ends with ``--merge`` (:mod:`liesub_addon.farm`,
docs/farm.md).

Layout: this file has the arguments, the paths, the add-on, one file (open, refine, save)
and ``main``; the option flags are in :mod:`liesub_addon.batch_flags`, the selection in
:mod:`liesub_addon.batch_select`, the report in :mod:`liesub_addon.batch_report`.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import shlex
import sys
import time
from pathlib import Path

#: The name this file's package is loaded under when it runs as a script and the package
#: is not imported yet (:func:`sibling`).
ALIAS = "_liesub_batch"


def _loaded(init: Path, skip: str = ""):
    """The imported module whose file is ``init``, or None."""
    for mod in list(sys.modules.values()):
        mod_file = getattr(mod, "__file__", None)
        if mod_file and mod.__name__ != skip and Path(mod_file).resolve() == init:
            return mod
    return None


def sibling(name: str):
    """The module ``name`` of this file's package (those that need no Blender: the option
    table, the flags, the report, the farm), without importing Blender.

    Imported as ``liesub_addon.batch`` it is the package's own module. Run as a script the
    package may not be importable before Blender is (an installed extension is
    ``bl_ext.<repo>.liesub``): the package imported already (the registered extension) is
    used, else its folder is loaded as the package :data:`ALIAS`.
    """
    if __package__:
        return importlib.import_module(f"{__package__}.{name}")
    init = Path(__file__).resolve().with_name("__init__.py")
    package = _loaded(init)
    if package is None:
        spec = importlib.util.spec_from_file_location(
            ALIAS, init, submodule_search_locations=[str(init.parent)])
        package = importlib.util.module_from_spec(spec)
        sys.modules[ALIAS] = package
        spec.loader.exec_module(package)
    return importlib.import_module(f"{package.__name__}.{name}")


_flags, _report, _farm = sibling("batch_flags"), sibling("batch_report"), sibling("farm")
BatchError, SEVERITY, BATCH_SCHEMA_VERSION = (_report.BatchError, _report.SEVERITY,
                                              _report.BATCH_SCHEMA_VERSION)
batch_schema, write_report = _report.batch_schema, _report.write_report
operator_kwargs, fill_defaults = _flags.operator_kwargs, _flags.fill_defaults
find_items = sibling("batch_select").find_items


# --------------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m liesub_addon.batch",
        description=(
            "Refine the keyed transforms of objects and pose bones in .blend files by Lie "
            "group subdivision (LieSub) and save the results to other files."
        ),
    )
    p.add_argument(
        "inputs",
        nargs="*",
        metavar="IN.blend",
        help="files to read, or folders of .blend files (optional when Blender already "
             "opened one: blender -b IN.blend ...)",
    )
    sel = p.add_argument_group("selection (the selections add up)")
    sel.add_argument("--objects", nargs="+", default=[], metavar="NAME",
                     help="objects to refine; shell-style patterns allowed ('Cam*')")
    sel.add_argument(
        "--bones",
        nargs="+",
        default=[],
        metavar="ARMATURE:BONE",
        help="pose bones to refine, each as armature object name, colon, bone name; "
             "shell-style patterns allowed ('Rig:*', 'Rig:Finger*')",
    )
    sel.add_argument("--collection", nargs="+", default=[], metavar="NAME",
                     help="the objects of these collections (child collections included)")
    sel.add_argument("--all-animated", action="store_true",
                     help="every object and pose bone with keys at two or more frames on "
                          "its transform channels (of the --collection given, else of the "
                          "file)")
    _flags.add_option_flags(p)
    out = p.add_argument_group("output")
    out.add_argument("--output", "-o", metavar="OUT.blend", help="file to write (one input)")
    out.add_argument("--output-dir", metavar="DIR",
                     help="folder to write each input to under its own file name")
    out.add_argument("--report", metavar="FILE.json",
                     help="write the JSON report there ('-': to stdout, the text to stderr)")
    out.add_argument("--keep-going", action="store_true",
                     help="with several inputs: a failing file is reported and the others "
                          "still run")
    _flags.add_control_flags(p)
    farm = p.add_argument_group("farm (docs/farm.md): write the job instead of running it")
    farm.add_argument("--openjd", metavar="DIR",
                      help="write an Open Job Description job bundle to DIR (template.yaml, "
                           "parameter_values.yaml, job_params.json, asset_references.yaml)")
    farm.add_argument("--commands", metavar="FILE",
                      help="write one command line per chunk to FILE, and the merge's line to "
                           "FILE with .merge before its suffix")
    farm.add_argument("--chunk-size", type=int, default=10, metavar="N",
                      help="input files per task, one Blender start each (default 10)")
    farm.add_argument("--blender", default="blender", metavar="EXE",
                      help="the Blender executable the tasks run (default blender, found on "
                           "the worker's PATH)")
    farm.add_argument("--force", action="store_true",
                      help="write into a --openjd folder that is not empty, replace a "
                           "--commands file")
    task = p.add_argument_group("farm tasks (the commands a bundle or a command list runs)")
    task.add_argument("--chunk", metavar="FIRST-LAST",
                      help="run as one task of a job: files FIRST to LAST of --files-from (or "
                           "the inputs given); every file runs, the report goes to "
                           f"OUTPUT_DIR/{_farm.TASKS_DIR}/files-FIRST-LAST.json and the exit "
                           "code is 0 once it is written")
    task.add_argument("--merge", action="store_true",
                      help="merge the tasks' reports of the inputs into the --report "
                           "(default OUTPUT_DIR/report.json) instead of running")
    task.add_argument("--files-from", metavar="FILE.json",
                      help="the inputs: a JSON list of file names, relative to --input-folder")
    task.add_argument("--input-folder", metavar="DIR", help="the folder of --files-from")
    task.add_argument("--flags", metavar="'FLAGS'",
                      help="more flags in one string (shell words), read as if given here")
    return p


def expand_flags(argv: list[str]) -> list[str]:
    """``argv`` with each ``--flags STRING`` replaced by the words of STRING."""
    out, words = [], iter(argv)
    for word in words:
        if word == "--flags":
            out += shlex.split(next(words, ""))
        elif word.startswith("--flags="):
            out += shlex.split(word[len("--flags="):])
        else:
            out.append(word)
    return out


def parse_args(argv):
    parser = build_parser()
    args = parser.parse_args(expand_flags(list(argv)))
    if not (args.objects or args.bones or args.collection or args.all_animated):
        parser.error("nothing to refine: give --objects, --bones, --collection and/or "
                     "--all-animated")
    args.given_flags = _flags.given_flags(args)  # before the operation's defaults
    fill_defaults(args)
    _flags.check_flags(parser, args)
    for spec in args.bones:
        arm, sep, bone = spec.partition(":")
        if not sep or not arm or not bone:
            parser.error(f"--bones entry {spec!r} must be ARMATURE:BONE")
    if (args.output is None) == (args.output_dir is None):
        parser.error("give --output OUT.blend (one input) or --output-dir DIR")
    if args.output is not None and len(args.inputs) > 1:
        parser.error(f"--output takes one input, got {len(args.inputs)}: use --output-dir")
    try:
        if args.files_from is not None:
            args.inputs += _farm.read_files_from(args.files_from, args.input_folder)
        if args.chunk is not None:
            first, last = _farm.parse_chunk(args.chunk)
            if args.files_from is not None:  # the chunk's files only
                args.inputs = args.inputs[first:last + 1]
            if len(args.inputs) != last - first + 1:
                parser.error(f"--chunk {args.chunk} names {last - first + 1} files, got "
                             f"{len(args.inputs)}")
    except BatchError as err:
        parser.error(str(err))
    writes = [f for f, v in (("--openjd", args.openjd), ("--commands", args.commands),
                             ("--chunk", args.chunk), ("--merge", args.merge)) if v]
    if len(writes) > 1 and set(writes) != {"--openjd", "--commands"}:
        parser.error(f"{' and '.join(writes)} do not go together")
    if writes and args.output is not None:
        parser.error(f"{writes[0]} writes each input to --output-dir, not --output")
    if writes and args.report == "-":
        parser.error(f"{writes[0]} writes its report to a file, not to stdout")
    if args.chunk is not None and args.report is not None:
        parser.error("--chunk writes its report into the output folder, not to --report")
    if args.chunk_size < 1:
        parser.error(f"--chunk-size must be 1 or more, got {args.chunk_size}")
    return args


# --------------------------------------------------------------------------- paths
def plan_files(args, current: str = "", create: bool = True) -> list[tuple[Path, Path]]:
    """``[(input, output)]`` of resolved paths, checked before anything is opened.

    A folder given as an input stands for its .blend files (sorted by name). No input
    given: the file Blender has open (``current``). Refused (exit 2): a missing input, a
    folder with no .blend file, an input given twice, two inputs with one output, an output
    that is an input, a missing folder of ``--output`` or ``--report``. ``--output-dir`` is
    created when missing (before the report's folder is checked, so the report may go into
    it) unless ``create`` is false (a farm job's: then the report may go into it too).
    """
    if args.inputs:
        inputs = []
        for given in map(Path, args.inputs):
            found = sorted(given.glob("*.blend")) if given.is_dir() else [given]
            if not found:
                raise BatchError(f"no .blend file in folder {given}")
            inputs += [p for p in found if p.is_file() or p == given]
    elif current:
        inputs = [Path(current)]
    else:
        raise BatchError("no input file: give IN.blend or a folder of .blend files")
    missing = [str(p) for p in inputs if not p.is_file()]
    if missing:
        raise BatchError("input file not found: " + ", ".join(missing))
    inputs = [p.resolve() for p in inputs]
    if args.output is not None:
        outputs = [Path(args.output).resolve()]
        if not outputs[0].parent.is_dir():
            raise BatchError(f"output folder does not exist: {outputs[0].parent}")
        if len(inputs) > 1:
            raise BatchError(f"--output takes one input, got {len(inputs)} files: use "
                             "--output-dir")
    else:
        out_dir = Path(args.output_dir).resolve()
        outputs = [out_dir / p.name for p in inputs]
    seen_in = set()
    for p in inputs:
        if p in seen_in:
            raise BatchError(f"input given twice: {p}")
        seen_in.add(p)
    seen_out: dict = {}
    for src, dst in zip(inputs, outputs, strict=True):
        if dst in seen_in:
            raise BatchError(f"output {dst} is an input file; inputs are never changed "
                             "(choose another --output or --output-dir)")
        if dst in seen_out:
            raise BatchError(f"inputs {seen_out[dst]} and {src} would both be saved to {dst}")
        seen_out[dst] = src
    if args.output_dir is not None and create:
        try:
            Path(args.output_dir).mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise BatchError(f"cannot create --output-dir {args.output_dir}: {err}") from err
    report = None if args.report in (None, "-") else Path(args.report).resolve()
    later = not create and args.output_dir is not None and (
        Path(args.output_dir).resolve() in report.parents if report else False)
    if report is not None and not later and not report.parent.is_dir():
        raise BatchError(f"--report: folder does not exist: {Path(args.report).parent}")
    return list(zip(inputs, outputs, strict=True))


# --------------------------------------------------------------------------- add-on
def addon_module():
    """The LieSub package this file belongs to, imported (not necessarily registered).

    Imported as ``liesub_addon.batch`` (``python -m``) the package is ``__package__``. Run
    as a script (``blender --python .../batch.py``), the package is found by location:
    inside an installed extension (``.../<repo>/liesub/batch.py``) it is
    ``bl_ext.<repo>.liesub``; otherwise the folder above it is put on ``sys.path`` and the
    package imported by its folder name (``liesub_addon`` in a checkout).
    """
    if __package__:
        return importlib.import_module(__package__)
    pkg_dir = Path(__file__).resolve().parent
    package = _loaded(pkg_dir / "__init__.py", skip=ALIAS)
    if package is not None:
        return package
    try:
        repo = importlib.import_module(f"bl_ext.{pkg_dir.parent.name}")
        repo_paths = [Path(p).resolve() for p in getattr(repo, "__path__", ())]
    except ImportError:
        repo_paths = []
    if pkg_dir.parent in repo_paths:
        return importlib.import_module(f"bl_ext.{pkg_dir.parent.name}.{pkg_dir.name}")
    root = str(pkg_dir.parent)
    if root not in sys.path:
        sys.path.insert(0, root)
    return importlib.import_module(pkg_dir.name)


# --------------------------------------------------------------------------- one file
def open_input(path: Path):
    import bpy

    current = bpy.data.filepath
    if current and Path(current).exists() and path == Path(current).resolve():
        return
    try:
        bpy.ops.wm.open_mainfile(filepath=str(path), load_ui=False)
    except RuntimeError as err:
        raise BatchError(f"cannot open {path}: {err}") from err


def save_output(path: Path):
    """Save the open file to ``path`` whole or not at all: to a temporary file beside it,
    then renamed over it."""
    import bpy

    tmp = path.with_name(f".{path.stem}.liesub-{os.getpid()}.blend")
    try:
        bpy.ops.wm.save_as_mainfile(filepath=str(tmp), copy=True)
        os.replace(tmp, path)
    except (RuntimeError, OSError) as err:
        raise BatchError(f"cannot save {path}: {err}", code=1) from err
    finally:
        if tmp.exists():
            tmp.unlink()


class Console:
    """Where the text goes: the human text to stdout (to stderr when the JSON report goes
    to stdout); progress, warnings and errors to stderr."""

    def __init__(self, report_to_stdout: bool):
        self.text = sys.stderr if report_to_stdout else sys.stdout

    def say(self, message: str):
        print(f"liesub batch: {message}", file=self.text, flush=True)

    def note(self, message: str):
        print(f"liesub batch: {message}", file=sys.stderr, flush=True)

    def error(self, message: str):
        self.note(f"error: {message}")


def run_file(api, args, options, src: Path, dst: Path, where: str, console) -> dict:
    """Open, select, refine and save one file; returns its record of the report."""
    start = time.perf_counter()
    record = {"input": str(src), "output": str(dst), "status": "error", "exit_code": 2,
              "written": False, "error": None, "seconds": 0.0, "report": None}
    try:
        open_input(src)
        items = find_items(args, api)
        console.note(f"{where} {src.name}: {len(items)} item{'s' if len(items) != 1 else ''}")
        step = _flags.control_step(args)
        if step is not None:
            return _control_file(api, step, items, dst, record, start, where, src, console)
        run = api.fit_with if args.fit else api.refine_with
        report = run(items, options)
        record["report"] = report.to_dict()
        if report.status == "failed":
            raise BatchError(report.message, code=1)
        for item in report.skipped:
            console.note("skipped " + "; ".join(item.warnings))
        save_output(dst)
    except BatchError as err:
        record.update(status="error" if err.code == 2 else "failed", exit_code=err.code,
                      error=f"{src.name}: {err}")
        console.error(record["error"])
    else:
        code = 0 if report.status == "refined" else 3
        record.update(status=report.status, exit_code=code, written=True)
        console.say(report.message)
        console.say(f"saved {dst}")
    record["seconds"] = time.perf_counter() - start
    console.note(f"{where} {src.name}: {record['status']}")
    return record


def _control_file(api, step, items, dst, record, start, where, src, console) -> dict:
    """``--restore`` / ``--freeze`` of one open file's items, then save it (no report of a
    refinement: ``record["report"]`` stays None)."""
    try:
        done = api.control_step(step, items)
        if not done.changed:
            why = "; ".join(done.skipped) or "nothing refined by LieSub"
            raise BatchError(f"--{step} did nothing ({why})", code=1)
        save_output(dst)
    except (BatchError, ValueError) as err:
        code = err.code if isinstance(err, BatchError) else 1
        record.update(status="failed", exit_code=code, error=f"{src.name}: {err}")
        console.error(record["error"])
    else:
        record.update(status="refined", exit_code=0, written=True)
        console.say(f"{step}: " + ", ".join(done.changed))
        for message in done.skipped:
            console.say(f"left alone: {message}")
        console.say(f"saved {dst}")
    record["seconds"] = time.perf_counter() - start
    console.note(f"{where} {src.name}: {record['status']}")
    return record


# --------------------------------------------------------------------------- main
def main(argv=None) -> int:
    if argv is None:
        argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    try:
        args = parse_args(argv)
    except SystemExit as exc:  # argparse: message already on stderr
        return int(exc.code or 0)
    console = Console(args.report == "-")
    if args.openjd or args.commands or args.merge:  # no Blender needed
        try:
            files = plan_files(args, create=False)
            if args.merge:
                return _farm.merge_job(args, files, write_report, console)
            job = _farm.job_from_args(args, files, Path(__file__).resolve())
            return _farm.write_job(args, job, console.say)
        except (BatchError, OSError) as err:
            console.error(str(err))
            return err.code if isinstance(err, BatchError) else 1
    stdout_fd = _report.stdout_to_stderr() if args.report == "-" else None
    start = time.perf_counter()
    try:
        import bpy  # the bpy module or Blender's own

        files = plan_files(args, bpy.data.filepath)
        if args.chunk is not None:  # one task of a farm job: its report, every file run
            report = _farm.task_report(files[0][1].parent, _farm.parse_chunk(args.chunk))
            report.parent.mkdir(exist_ok=True)
            args.report, args.keep_going = str(report), True
        mod = addon_module()
        api = importlib.import_module(f"{mod.__name__}.api")
        options = api.make_options(operation="fit" if args.fit else "refine",
                                   **operator_kwargs(args))
    except (BatchError, ValueError) as err:
        console.error(str(err))
        code = err.code if isinstance(err, BatchError) else 2
        if args.report == "-" or (args.report is not None
                                  and Path(args.report).resolve().parent.is_dir()):
            write_report(args.report, _report.run_report(
                code, str(err), None, 0, len(args.inputs), _report.since(start), []), stdout_fd)
        return code
    console.say(f"add-on {mod.__name__}")
    records = []
    for k, (src, dst) in enumerate(files, 1):
        record = run_file(api, args, options, src, dst, f"[{k}/{len(files)}]", console)
        records.append(record)
        if record["exit_code"] in (1, 2) and not args.keep_going and k < len(files):
            console.note(f"stopped after {src.name} (--keep-going runs the other files)")
            break
    for src, dst in files[len(records):]:
        records.append({"input": str(src), "output": str(dst), **_report.NOT_RUN})
    code = _report.worst_code(records)
    done = sum(r["status"] != "not_run" for r in records)
    if len(files) > 1:
        written = sum(r["written"] for r in records)
        console.say(f"{done}/{len(files)} files done, {written} written, exit code {code}")
    if args.report is not None:
        write_report(args.report, _report.run_report(
            code, None, api.options_dict(options), done, len(files), _report.since(start),
            records), stdout_fd)
    return 0 if args.chunk is not None else code


def _exit(code: int):
    """Exit with ``code``. The bpy module (4.2) can crash while the interpreter shuts down
    after a file was loaded, so there the process ends at once after flushing."""
    sys.stdout.flush()
    sys.stderr.flush()
    try:
        import bpy

        as_module = not bpy.app.binary_path
    except ImportError:
        as_module = True
    if as_module:
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    _exit(main())
