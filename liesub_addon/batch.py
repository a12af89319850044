"""Headless refinement of keyed rigid-body animation in a .blend file.

With the ``bpy`` module::

    python -m liesub_addon.batch IN.blend --objects Cube Cone --bones Rig:Hand \\
        --scheme cubic_bspline --rounds 3 --output OUT.blend

With a Blender binary (the file is opened by Blender; IN.blend may be left out)::

    blender -b IN.blend --python path/to/liesub/batch.py -- --objects Cube --output OUT.blend

The named objects (Object Mode) and pose bones (Pose Mode, ``ARMATURE:BONE``) are selected
and refined by ``bpy.ops.anim.liesub_subdivide`` with the given options (from their control
keys when they were refined before); ``--restore`` / ``--freeze`` run
``anim.liesub_restore`` / ``anim.liesub_freeze`` on them instead; the result is saved
to OUT.blend (IN.blend is not changed). Exit code 0 on success, 1 when the refinement fails
or nothing could be refined, 2 for bad arguments or missing objects/bones; the reason is
written to stderr.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import sys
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
        return f"{text} (default {option.default.lower()})"
    text += f", {_number(option.min)}-{_number(option.max)}"
    if option.name == "tension":
        defaults = ", ".join(f"{t.standard} for {t.scheme.lower()}" for t in table.TENSIONS)
        return f"{text} (default {defaults})"
    return f"{text} (default {option.default})"


def add_option_flags(parser: argparse.ArgumentParser, table=None) -> None:
    """One flag per option of the table (``--scheme``, ``--rounds``, ...).

    Enum values are spelled in lower case (the schemes by their core registry names). An
    option that applies to some schemes only defaults to None (not given); a bool option
    whose default is on has a ``--no-...`` flag that switches it off.
    """
    table = table or option_table()
    for option in table.OPTIONS:
        kw = {"dest": option.name, "help": _flag_help(option, table)}
        if option.kind == "bool":
            kw["action"] = "store_false" if option.default else "store_true"
        elif option.kind == "enum":
            kw.update(choices=tuple(i.lower() for i in option.identifiers),
                      default=option.default.lower())
        else:
            kw.update(type=int if option.kind == "int" else float,
                      default=None if option.schemes else option.default)
        parser.add_argument(option.flag, **kw)


# --------------------------------------------------------------------------- control poses
#: Flags that run another step on the named items instead of refining them, and the
#: operator of each (``bpy.ops.anim.<name>``). Refining always starts from an item's
#: control keys when it has them (a file refined before keeps its link).
CONTROL_STEPS = {
    "restore": ("--restore", "liesub_restore",
                "give the named items their original (control) keys back instead of refining "
                "them; the generated keys are removed"),
    "freeze": ("--freeze", "liesub_freeze",
               "make the refined keys of the named items plain keys with no link instead of "
               "refining them (the control keys are kept as an action with a fake user)"),
}


def add_control_flags(parser: argparse.ArgumentParser) -> None:
    """``--restore`` / ``--freeze`` (at most one of them)."""
    group = parser.add_mutually_exclusive_group()
    for dest, (flag, _, text) in CONTROL_STEPS.items():
        group.add_argument(flag, dest=dest, action="store_true", help=text)


def control_step(args) -> str | None:
    """The operator name of the control step the arguments ask for, or None (refine)."""
    for dest, (_, operator, _) in CONTROL_STEPS.items():
        if getattr(args, dest):
            return operator
    return None


# --------------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m liesub_addon.batch",
        description=(
            "Refine the keyed transforms of objects and pose bones in a .blend file by Lie "
            "group subdivision (LieSub) and save the result to another file."
        ),
    )
    p.add_argument(
        "input",
        nargs="?",
        metavar="IN.blend",
        help="file to read (optional when Blender already opened it: blender -b IN.blend ...)",
    )
    p.add_argument("--objects", nargs="+", default=[], metavar="NAME", help="objects to refine")
    p.add_argument(
        "--bones",
        nargs="+",
        default=[],
        metavar="ARMATURE:BONE",
        help="pose bones to refine, each as armature object name, colon, bone name",
    )
    add_option_flags(p)
    add_control_flags(p)
    p.add_argument("--output", "-o", required=True, metavar="OUT.blend",
                   help="file to write")
    return p


def check_options(parser: argparse.ArgumentParser, args, table=None) -> None:
    """Refuse option values outside the table's limits, and options that do not apply to
    the chosen scheme (through ``parser.error``: exit code 2)."""
    table = table or option_table()
    scheme = table.SCHEME_IDENTIFIERS[args.scheme]
    for option in table.OPTIONS:
        value = getattr(args, option.name)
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
    if not args.objects and not args.bones:
        parser.error("nothing to refine: give --objects and/or --bones")
    check_options(parser, args)
    for spec in args.bones:
        arm, sep, bone = spec.partition(":")
        if not sep or not arm or not bone:
            parser.error(f"--bones entry {spec!r} must be ARMATURE:BONE")
    return args


def operator_kwargs(args, table=None) -> dict:
    """The keyword arguments of ``bpy.ops.anim.liesub_subdivide`` for parsed arguments
    (options not given on the command line are left out)."""
    table = table or option_table()
    kw = {}
    for option in table.OPTIONS:
        value = getattr(args, option.name)
        if value is None:
            continue
        kw[option.name] = value.upper() if option.kind == "enum" else value
    return kw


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


def ensure_registered():
    """Import the add-on and register its classes unless the operator already exists."""
    import bpy

    mod = addon_module()
    if getattr(bpy.types, "ANIM_OT_liesub_subdivide", None) is None:
        mod.register()
    return mod


# --------------------------------------------------------------------------- scene
def open_input(path):
    import bpy

    current = bpy.data.filepath
    if path is None:
        if not current:
            raise BatchError("no input file: give IN.blend")
        return
    p = Path(path)
    if not p.is_file():
        raise BatchError(f"input file not found: {path}")
    if current and Path(current).exists() and p.resolve() == Path(current).resolve():
        return
    try:
        bpy.ops.wm.open_mainfile(filepath=str(p.resolve()), load_ui=False)
    except RuntimeError as err:
        raise BatchError(f"cannot open {path}: {err}") from err


def find_targets(args):
    """``(objects, {armature: [bone names]})``; every missing name reported at once."""
    import bpy

    view_layer = bpy.context.view_layer
    problems = []
    objects = []
    for name in args.objects:
        obj = bpy.data.objects.get(name)
        if obj is None:
            problems.append(f"object {name!r} not found")
        elif view_layer.objects.get(name) is None:
            problems.append(f"object {name!r} is not in view layer {view_layer.name!r}")
        else:
            objects.append(obj)
    bones = {}
    for spec in args.bones:
        arm_name, _, bone_name = spec.partition(":")
        arm = bpy.data.objects.get(arm_name)
        if arm is None:
            problems.append(f"armature object {arm_name!r} (of --bones {spec!r}) not found")
        elif arm.type != "ARMATURE":
            problems.append(f"object {arm_name!r} (of --bones {spec!r}) is not an armature")
        elif view_layer.objects.get(arm_name) is None:
            problems.append(f"armature {arm_name!r} is not in view layer {view_layer.name!r}")
        elif arm.pose.bones.get(bone_name) is None:
            problems.append(f"bone {bone_name!r} not found in armature {arm_name!r}")
        else:
            names = bones.setdefault(arm, [])
            if bone_name not in names:
                names.append(bone_name)
    if problems:
        raise BatchError("; ".join(problems))
    return objects, bones


def _object_mode():
    import bpy

    if bpy.context.mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")


def _select_objects(objects, active):
    import bpy

    view_layer = bpy.context.view_layer
    for obj in view_layer.objects:
        obj.select_set(False)
    for obj in objects:
        obj.select_set(True)
    view_layer.objects.active = active


def _run_operator(kwargs, what, step=None):
    import bpy

    if step is not None:         # --restore / --freeze: the step's operator, no options
        try:
            result = getattr(bpy.ops.anim, step)("EXEC_DEFAULT")
        except RuntimeError as err:
            raise BatchError(f"{step} of {what} failed: {str(err).strip()}", code=1) from err
        if "FINISHED" not in result:
            raise BatchError(f"{step} of {what} did nothing (nothing refined by LieSub)",
                             code=1)
        return
    try:
        result = bpy.ops.anim.liesub_subdivide("EXEC_DEFAULT", **kwargs)
    except RuntimeError as err:
        raise BatchError(f"refining {what} failed: {str(err).strip()}", code=1) from err
    if "FINISHED" not in result:
        raise BatchError(f"refining {what} did nothing (no item has two or more keys)", code=1)


def refine(args, summaries):
    import bpy

    objects, bones = find_targets(args)
    kwargs = operator_kwargs(args)
    step = control_step(args)
    ops_module = sys.modules[bpy.types.ANIM_OT_liesub_subdivide.__module__]
    # The version differences of the add-on that registered the operator.
    compat = importlib.import_module(f"{ops_module.__package__}.compat")
    if objects:
        _object_mode()
        _select_objects(objects, objects[0])
        _run_operator(kwargs, "objects " + ", ".join(o.name for o in objects), step)
        summaries.append(ops_module.LAST_RUN if step is None else None)
    for arm, names in bones.items():
        _object_mode()
        _select_objects([arm], arm)
        bpy.ops.object.mode_set(mode="POSE")
        for pbone in arm.pose.bones:
            compat.set_bone_selected(pbone, pbone.name in names)
        arm.data.bones.active = arm.data.bones[names[0]]
        _run_operator(kwargs, f"bones {', '.join(names)} of {arm.name}", step)
        summaries.append(ops_module.LAST_RUN if step is None else None)
        bpy.ops.object.mode_set(mode="OBJECT")


def save_output(path):
    import bpy

    out = Path(path).resolve()
    if not out.parent.is_dir():
        raise BatchError(f"output folder does not exist: {out.parent}")
    try:
        bpy.ops.wm.save_as_mainfile(filepath=str(out), copy=True)
    except RuntimeError as err:
        raise BatchError(f"cannot save {path}: {err}", code=1) from err


def main(argv=None) -> int:
    if argv is None:
        argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    try:
        args = parse_args(argv)
    except SystemExit as exc:  # argparse: message already on stderr
        return int(exc.code or 0)
    try:
        import bpy  # the bpy module or Blender's own

        open_input(args.input)
        ensure_registered()
        op_module = bpy.types.ANIM_OT_liesub_subdivide.__module__
        print(f"liesub batch: add-on {op_module.rsplit('.', 2)[0]}")
        summaries = []
        refine(args, summaries)
        save_output(args.output)
    except BatchError as err:
        print(f"liesub batch: error: {err}", file=sys.stderr)
        return err.code
    for summary in summaries:
        if summary is not None:
            print(f"liesub batch: {summary.message}")
    print(f"liesub batch: saved {args.output}")
    return 0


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
