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

Layout of this file: the option table and the flags; arguments and paths; the add-on;
one file (open, select, refine, save); the report; ``main``.
"""

from __future__ import annotations

import argparse
import fnmatch
import importlib
import importlib.util
import json
import os
import sys
import time
from pathlib import Path


def option_table():
    """The option table (``options.py`` beside this file), without importing Blender.

    Imported as ``liesub_addon.batch`` it is the package's ``options`` module. Run as a
    script the package may not be importable before Blender is (an installed extension is
    ``bl_ext.<repo>.liesub``), so ``options.py``, which imports nothing of the package, is
    loaded from its file.
    """
    if __package__:
        return importlib.import_module(f"{__package__}.options")
    path = Path(__file__).resolve().with_name("options.py")
    for mod in list(sys.modules.values()):
        mod_file = getattr(mod, "__file__", None)
        if mod_file and Path(mod_file).resolve() == path:
            return mod
    name = "_liesub_batch_options"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up while the file runs
    spec.loader.exec_module(module)
    return module


class BatchError(Exception):
    """A problem with the arguments or the scene; ``code`` is the exit code."""

    def __init__(self, message: str, code: int = 2):
        super().__init__(message)
        self.code = code


def _number(value) -> str:
    return f"{value:g}"


def _flag_help(option, table) -> str:
    """The help text of an option's flag: its help, range and default (batch spelling)."""
    if option.kind == "bool":
        return option.help
    text = option.help
    if option.kind == "enum":
        fit = option.fit_default
        if fit is None:
            return f"{text} (default {option.default.lower()})"
        if option.scheme_values():
            return (f"{text} (default {option.default.lower()}; with --fit {fit.lower()} "
                    f"for {' or '.join(s.lower() for s in option.scheme_values())})")
        return f"{text} (default {option.default.lower()}; with --fit {fit.lower()})"
    text += f", {_number(option.min)}-{_number(option.max)}"
    if option.name == "tension":
        defaults = ", ".join(f"{t.standard} for {t.scheme.lower()}" for t in table.TENSIONS)
        return f"{text} (default {defaults})"
    return f"{text} (default {option.default})"


def add_option_flags(parser: argparse.ArgumentParser, table=None) -> None:
    """One flag per option of the table (``--scheme``, ``--rounds``, ...).

    Enum values are spelled in lower case (the schemes by their core registry names). An
    option that applies to some schemes only, or that has a default of its own for the fit
    (:func:`fill_defaults`), defaults to None (not given); a bool option whose default is on
    has a ``--no-...`` flag that switches it off.
    """
    table = table or option_table()
    for option in table.OPTIONS:
        kw = {"dest": option.name, "help": _flag_help(option, table)}
        if option.kind == "bool":
            kw["action"] = "store_false" if option.default else "store_true"
        elif option.kind == "enum":
            kw.update(choices=tuple(i.lower() for i in option.identifiers),
                      default=_flag_default(option))
        else:
            kw.update(type=int if option.kind == "int" else float,
                      default=_flag_default(option))
        parser.add_argument(option.flag, **kw)


# --------------------------------------------------------------------------- control poses
#: Flags that run another step on the named items instead of refining them, and the
#: step of each (:func:`liesub_addon.api.control_step`). Refining always starts from an item's
#: control keys when it has them (a file refined before keeps its link).
CONTROL_STEPS = {
    "restore": ("--restore", "restore",
                "give the named items their original (control) keys back instead of refining "
                "them; the generated keys are removed"),
    "freeze": ("--freeze", "freeze",
               "make the refined keys of the named items plain keys with no link instead of "
               "refining them (the control keys are kept as an action with a fake user)"),
}


def add_control_flags(parser: argparse.ArgumentParser) -> None:
    """``--restore`` / ``--freeze`` / ``--fit`` (at most one of them)."""
    group = parser.add_mutually_exclusive_group()
    for dest, (flag, _, text) in CONTROL_STEPS.items():
        group.add_argument(flag, dest=dest, action="store_true", help=text)
    group.add_argument("--fit", action="store_true",
                       help="fit control poses to the dense keys of the named items instead "
                            "of refining them (--fit-distance, --fit-angle, --fit-count, "
                            "--no-fit-impacts, --fit-impact-threshold, --no-fit-overhang; "
                            "the scheme, rounds and group flags say how the controls are "
                            "refined, by default four_point, extrapolated ends and so3_r3); "
                            "the report has each item's controls, worst errors and splits")


def control_step(args) -> str | None:
    """The control step the arguments ask for (``"restore"``, ``"freeze"``), or None."""
    for dest, (_, operator, _) in CONTROL_STEPS.items():
        if getattr(args, dest):
            return operator
    return None


# --------------------------------------------------------------------------- parser
# (Its opening has the shape of core/analysis.py's command line: two programs, nothing
# shared but argparse's own calls.)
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
        help="files to read (optional when Blender already opened one: blender -b IN.blend "
             "...)",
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
    add_option_flags(p)
    out = p.add_argument_group("output")
    out.add_argument("--output", "-o", metavar="OUT.blend", help="file to write (one input)")
    out.add_argument("--output-dir", metavar="DIR",
                     help="folder to write each input to under its own file name")
    out.add_argument("--report", metavar="FILE.json",
                     help="write the JSON report there ('-': to stdout, the text to stderr)")
    out.add_argument("--keep-going", action="store_true",
                     help="with several inputs: a failing file is reported and the others "
                          "still run")
    add_control_flags(p)
    return p


def _flag_default(option):
    """What :func:`add_option_flags` makes an option's value when its flag is not given."""
    if option.fit_default is not None or option.name == "fit_model":
        return None    # fit_model: Manual when a model is given (fill_defaults)
    if option.kind == "enum":
        return option.default.lower()
    if option.kind in ("int", "float") and option.schemes:
        return None
    return option.default


def fill_defaults(args, table=None) -> None:
    """Give the options with a default of their own for the fit (``--scheme``, ``--group``,
    ``--ends``) whose flag was not given the default of the run's operation: the fit's with
    ``--fit``, else Refine Keys' (:func:`liesub_addon.options.operation_defaults`: with a
    scheme that is not interpolatory a fit reflects its ends)."""
    table = table or option_table()
    operation = table.FIT if args.fit else table.REFINE
    given = {name: getattr(args, name) for name in table.FIT_SETTINGS
             if getattr(args, name) is not None}
    if args.fit and getattr(args, "fit_model", None) is None:
        # a model given (scheme, group, ends, degree, tension, rounds other than the
        # default, no controls past the ends) and no --fit-model: Manual
        model = given or args.degree is not None or args.tension is not None or (
            args.rounds != table.BY_NAME["rounds"].default) or not args.fit_overhang
        args.fit_model = "manual" if model else "auto"
    for name, value in table.operation_defaults(operation, given).items():
        setattr(args, name, value.lower())


def check_options(parser: argparse.ArgumentParser, args, table=None) -> None:
    """Refuse option values outside the table's limits, options that do not apply to the
    chosen scheme, and values other than the default of options shown for other schemes
    only (``--ends extrapolate`` with an approximating scheme), through ``parser.error``:
    exit code 2. The operation's defaults are filled in (:func:`fill_defaults`)."""
    table = table or option_table()
    scheme = table.SCHEME_IDENTIFIERS[args.scheme]
    for option in table.OPTIONS:
        value = getattr(args, option.name)
        shown_for = option.scheme_values()
        neutral = option.default.lower() if option.kind == "enum" else _flag_default(option)
        if shown_for and scheme not in shown_for and value != neutral:
            names = " or ".join(table.CORE_SCHEMES[s] for s in shown_for)
            parser.error(f"{option.flag} {value} applies to --scheme {names} only, not "
                         f"{args.scheme}")
        if option.kind not in ("int", "float") or value is None:
            continue
        if not option.applies_to(scheme):
            names = " or ".join(table.CORE_SCHEMES[s] for s in table.CORE_SCHEMES
                                if s in option.schemes)
            parser.error(f"{option.flag} applies to --scheme {names} only")
        if not option.min <= value <= option.max:
            parser.error(f"{option.flag} must be between {_number(option.min)} and "
                         f"{_number(option.max)}, got {value}")


def parse_args(argv):
    parser = build_parser()
    args = parser.parse_args(argv)
    if not (args.objects or args.bones or args.collection or args.all_animated):
        parser.error("nothing to refine: give --objects, --bones, --collection and/or "
                     "--all-animated")
    fill_defaults(args)
    check_options(parser, args)
    if not args.fit:
        table = option_table()
        given = [o.flag for o in table.OPTIONS if o.operations == {table.FIT}
                 and getattr(args, o.name) != _flag_default(o)]
        if given:
            parser.error(f"{', '.join(given)} applies to --fit only")
    for spec in args.bones:
        arm, sep, bone = spec.partition(":")
        if not sep or not arm or not bone:
            parser.error(f"--bones entry {spec!r} must be ARMATURE:BONE")
    if (args.output is None) == (args.output_dir is None):
        parser.error("give --output OUT.blend (one input) or --output-dir DIR")
    if args.output is not None and len(args.inputs) > 1:
        parser.error(f"--output takes one input, got {len(args.inputs)}: use --output-dir")
    return args


def operator_kwargs(args, table=None) -> dict:
    """The options of the run by name (:func:`liesub_addon.api.make_options`; those of
    ``bpy.ops.anim.liesub_subdivide`` and, with ``--fit``, of ``anim.liesub_fit``) for
    parsed arguments (options of some schemes only, not given on the command line, are
    left out)."""
    table = table or option_table()
    kw = {}
    for option in table.OPTIONS:
        value = getattr(args, option.name)
        if value is None:
            continue
        kw[option.name] = value.upper() if option.kind == "enum" else value
    return kw


# --------------------------------------------------------------------------- paths
def plan_files(args, current: str = "") -> list[tuple[Path, Path]]:
    """``[(input, output)]`` of resolved paths, checked before anything is opened.

    No input given: the file Blender has open (``current``). Refused (exit 2): a missing
    input, an input given twice, two inputs with one output, an output that is an input,
    a missing folder of ``--output`` or ``--report``. ``--output-dir`` is created when
    missing (before the report's folder is checked, so the report may go into it).
    """
    if args.inputs:
        inputs = [Path(p) for p in args.inputs]
    elif current:
        inputs = [Path(current)]
    else:
        raise BatchError("no input file: give IN.blend")
    missing = [str(p) for p in inputs if not p.is_file()]
    if missing:
        raise BatchError("input file not found: " + ", ".join(missing))
    inputs = [p.resolve() for p in inputs]
    if args.output is not None:
        outputs = [Path(args.output).resolve()]
        if not outputs[0].parent.is_dir():
            raise BatchError(f"output folder does not exist: {outputs[0].parent}")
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
    if args.output_dir is not None:
        try:
            Path(args.output_dir).mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise BatchError(f"cannot create --output-dir {args.output_dir}: {err}") from err
    if args.report not in (None, "-") and not Path(args.report).resolve().parent.is_dir():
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
    init = pkg_dir / "__init__.py"
    for mod in list(sys.modules.values()):
        mod_file = getattr(mod, "__file__", None)
        if mod_file and Path(mod_file).resolve() == init:
            return mod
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


def _is_pattern(name: str) -> bool:
    return any(c in name for c in "*?[")


def _match(names, pattern: str) -> list:
    return [n for n in names if fnmatch.fnmatchcase(n, pattern)]


def find_items(args, api) -> list:
    """The objects and pose bones the selection flags name in the open file, in the order
    of the flags (duplicates dropped); every missing name reported at once (exit 2).

    Patterns (``*``, ``?``, ``[...]``) match the names of the file's own objects (not those
    linked from libraries) and of pose bones; a pattern that matches nothing is missing.
    """
    import bpy

    problems, items = [], []
    local = [ob.name for ob in bpy.data.objects if ob.library is None]
    for name in args.objects:
        if _is_pattern(name):
            found = _match(local, name)
            if not found:
                problems.append(f"no object matches {name!r}")
            items.extend(bpy.data.objects[n] for n in found)
        elif bpy.data.objects.get(name) is None:
            problems.append(f"object {name!r} not found")
        else:
            items.append(bpy.data.objects[name])
    for spec in args.bones:
        arm_name, _, bone_name = spec.partition(":")
        if _is_pattern(arm_name):
            arms = [bpy.data.objects[n] for n in _match(local, arm_name)
                    if bpy.data.objects[n].type == "ARMATURE"]
            if not arms:
                problems.append(f"no armature matches {arm_name!r} (of --bones {spec!r})")
        else:
            arm = bpy.data.objects.get(arm_name)
            arms = []
            if arm is None:
                problems.append(f"armature object {arm_name!r} (of --bones {spec!r}) not found")
            elif arm.type != "ARMATURE":
                problems.append(f"object {arm_name!r} (of --bones {spec!r}) is not an armature")
            else:
                arms = [arm]
        found = []
        for arm in arms:
            names = [pb.name for pb in arm.pose.bones]
            found.extend(arm.pose.bones[n] for n in (
                _match(names, bone_name) if _is_pattern(bone_name) else
                [bone_name] if bone_name in names else []))
        if arms and not found:
            where = ", ".join(repr(a.name) for a in arms)
            problems.append(f"no bone matches {bone_name!r} in armature {where}"
                            if _is_pattern(bone_name) else
                            f"bone {bone_name!r} not found in armature {where}")
        items.extend(found)
    scope = []
    for name in args.collection:
        coll = bpy.data.collections.get(name)
        if coll is None:
            problems.append(f"collection {name!r} not found")
        else:
            scope.extend(sorted(coll.all_objects, key=lambda ob: ob.name))
    if args.all_animated:
        items.extend(api.animated_items(scope if args.collection else None))
    else:
        items.extend(scope)
    if problems:
        raise BatchError("; ".join(problems))
    return api.resolve_items(items)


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
        step = control_step(args)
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


# --------------------------------------------------------------------------- the report
#: Exit codes from the least to the most severe: the run's exit code is its files' worst.
SEVERITY = (0, 3, 1, 2)

BATCH_SCHEMA_VERSION = 1


def batch_schema(api) -> dict:
    """The schema of the JSON report (a JSON-schema subset; :data:`liesub_addon.api.
    REPORT_SCHEMA` for each file's refinement)."""
    file_schema = {
        "type": "object",
        "required": ["input", "output", "status", "exit_code", "written", "error", "seconds",
                     "report"],
        "additionalProperties": False,
        "properties": {
            "input": {"type": "string"},
            "output": {"type": "string"},
            "status": {"enum": ["refined", "skipped", "nothing", "failed", "error",
                                "not_run"]},
            "exit_code": {"enum": [0, 1, 2, 3, None]},
            "written": {"type": "boolean"},
            "error": {"type": ["string", "null"]},
            "seconds": {"type": "number", "minimum": 0},
            "report": {"anyOf": [{"type": "null"}, api.REPORT_SCHEMA]},
        },
    }
    return {
        "type": "object",
        "required": ["schema", "version", "exit_code", "error", "options", "files_done",
                     "files_total", "seconds", "files"],
        "additionalProperties": False,
        "properties": {
            "schema": {"enum": ["liesub.batch"]},
            "version": {"enum": [BATCH_SCHEMA_VERSION]},
            "exit_code": {"enum": [0, 1, 2, 3]},
            "error": {"type": ["string", "null"]},
            "options": {"anyOf": [{"type": "null"},
                                  api.REPORT_SCHEMA["properties"]["options"]]},
            "files_done": {"type": "integer", "minimum": 0},
            "files_total": {"type": "integer", "minimum": 0},
            "seconds": {"type": "number", "minimum": 0},
            "files": {"type": "array", "items": file_schema},
        },
    }


def stdout_to_stderr() -> int:
    """Send everything written to stdout (Blender's own messages included, which it writes
    to file descriptor 1) to stderr; returns a descriptor of the real stdout."""
    sys.stdout.flush()
    real = os.dup(1)
    os.dup2(2, 1)
    return real


def write_report(target: str, report: dict, stdout_fd: int | None = None):
    """Write the report to a file (replaced whole) or, ``"-"``, to ``stdout_fd``."""
    text = json.dumps(report, indent=2) + "\n"
    if target == "-":
        sys.stdout.flush()
        with os.fdopen(stdout_fd if stdout_fd is not None else os.dup(1), "w") as out:
            out.write(text)
        return
    path = Path(target).resolve()
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def _run_report(code, error, options, done, total, start, files) -> dict:
    """The JSON report of a run (:func:`batch_schema`)."""
    return {"schema": "liesub.batch", "version": BATCH_SCHEMA_VERSION, "exit_code": code,
            "error": error, "options": options, "files_done": done, "files_total": total,
            "seconds": time.perf_counter() - start, "files": files}


# --------------------------------------------------------------------------- main
def main(argv=None) -> int:
    if argv is None:
        argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    try:
        args = parse_args(argv)
    except SystemExit as exc:  # argparse: message already on stderr
        return int(exc.code or 0)
    console = Console(args.report == "-")
    stdout_fd = stdout_to_stderr() if args.report == "-" else None
    start = time.perf_counter()
    try:
        import bpy  # the bpy module or Blender's own

        files = plan_files(args, bpy.data.filepath)
        mod = addon_module()
        api = importlib.import_module(f"{mod.__name__}.api")
        options = api.make_options(operation="fit" if args.fit else "refine",
                                   **operator_kwargs(args))
    except (BatchError, ValueError) as err:
        console.error(str(err))
        code = err.code if isinstance(err, BatchError) else 2
        if args.report == "-" or (args.report is not None
                                  and Path(args.report).resolve().parent.is_dir()):
            write_report(args.report, _run_report(code, str(err), None, 0, len(args.inputs),
                                                  start, []), stdout_fd)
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
        records.append({"input": str(src), "output": str(dst), "status": "not_run",
                        "exit_code": None, "written": False, "error": None, "seconds": 0.0,
                        "report": None})
    code = max((r["exit_code"] for r in records if r["exit_code"] is not None),
               key=SEVERITY.index)
    done = sum(r["status"] != "not_run" for r in records)
    if len(files) > 1:
        written = sum(r["written"] for r in records)
        console.say(f"{done}/{len(files)} files done, {written} written, exit code {code}")
    if args.report is not None:
        write_report(args.report, _run_report(code, None, api.options_dict(options), done,
                                              len(files), start, records), stdout_fd)
    return code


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
