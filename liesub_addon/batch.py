"""Headless refinement of keyed rigid-body animation in a .blend file.

With the ``bpy`` module::

    python -m liesub_addon.batch IN.blend --objects Cube Cone --bones Rig:Hand \\
        --scheme cubic_bspline --rounds 3 --output OUT.blend

With a Blender binary (the file is opened by Blender; IN.blend may be left out)::

    blender -b IN.blend --python path/to/liesub/batch.py -- --objects Cube --output OUT.blend

The named objects (Object Mode) and pose bones (Pose Mode, ``ARMATURE:BONE``) are selected
and refined by ``bpy.ops.anim.liesub_subdivide`` with the given options; the result is saved
to OUT.blend (IN.blend is not changed). Exit code 0 on success, 1 when the refinement fails
or nothing could be refined, 2 for bad arguments or missing objects/bones; the reason is
written to stderr.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from pathlib import Path

SCHEMES = ("cubic_bspline", "bspline", "chaikin", "four_point", "dfh", "six_point")


class BatchError(Exception):
    """A problem with the arguments or the scene; ``code`` is the exit code."""

    def __init__(self, message: str, code: int = 2):
        super().__init__(message)
        self.code = code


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
    p.add_argument("--scheme", choices=SCHEMES, default="cubic_bspline",
                   help="subdivision scheme (default cubic_bspline)")
    p.add_argument("--rounds", type=int, default=3, help="subdivision rounds, 1-8 (default 3)")
    p.add_argument("--degree", type=int, default=None,
                   help="degree of the 'bspline' scheme (default 3)")
    p.add_argument("--tension", type=float, default=None,
                   help="tension w of 'four_point' (default 1/16) or 'dfh' (default 1/128)")
    p.add_argument("--group", choices=("se3", "so3_r3"), default="se3",
                   help="se3: rotation and translation together (default); so3_r3: separately")
    p.add_argument("--cyclic", choices=("auto", "on", "off"), default="auto",
                   help="periodic animation: auto (Cycles modifier or cyclic action), on, off")
    p.add_argument("--key-placement", choices=("subdivision", "frames"), default="subdivision",
                   help="keys at the refined times (default) or on every whole frame")
    p.add_argument("--shortest-rotation", action="store_true",
                   help="take the short way between keys (a keyed spin is not kept)")
    p.add_argument("--no-keep-original", dest="keep_original", action="store_false",
                   help="do not keep a copy of the original actions")
    p.add_argument("--output", "-o", required=True, metavar="OUT.blend",
                   help="file to write")
    return p


def parse_args(argv):
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.objects and not args.bones:
        parser.error("nothing to refine: give --objects and/or --bones")
    if not 1 <= args.rounds <= 8:
        parser.error(f"--rounds must be between 1 and 8, got {args.rounds}")
    if args.degree is not None:
        if args.scheme != "bspline":
            parser.error("--degree applies to --scheme bspline only")
        if not 1 <= args.degree <= 15:
            parser.error(f"--degree must be between 1 and 15, got {args.degree}")
    if args.tension is not None:
        if args.scheme not in ("four_point", "dfh"):
            parser.error("--tension applies to --scheme four_point or dfh only")
        limit = 0.25 if args.scheme == "four_point" else 0.05
        if not 0.0 <= args.tension <= limit:
            parser.error(f"--tension for {args.scheme} must be between 0 and {limit}, "
                         f"got {args.tension}")
    for spec in args.bones:
        arm, sep, bone = spec.partition(":")
        if not sep or not arm or not bone:
            parser.error(f"--bones entry {spec!r} must be ARMATURE:BONE")
    return args


def operator_kwargs(args) -> dict:
    kw = {
        "scheme": args.scheme.upper(),
        "rounds": args.rounds,
        "group": args.group.upper(),
        "cyclic": args.cyclic.upper(),
        "key_placement": args.key_placement.upper(),
        "keep_original": args.keep_original,
        "shortest_rotation": args.shortest_rotation,
    }
    if args.degree is not None:
        kw["degree"] = args.degree
    if args.tension is not None:
        kw["tension"] = args.tension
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


def _run_operator(kwargs, what):
    import bpy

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
    ops_module = sys.modules[bpy.types.ANIM_OT_liesub_subdivide.__module__]
    # The version differences of the add-on that registered the operator.
    compat = importlib.import_module(f"{ops_module.__package__}.compat")
    if objects:
        _object_mode()
        _select_objects(objects, objects[0])
        _run_operator(kwargs, "objects " + ", ".join(o.name for o in objects))
        summaries.append(ops_module.LAST_RUN)
    for arm, names in bones.items():
        _object_mode()
        _select_objects([arm], arm)
        bpy.ops.object.mode_set(mode="POSE")
        for pbone in arm.pose.bones:
            compat.set_bone_selected(pbone, pbone.name in names)
        arm.data.bones.active = arm.data.bones[names[0]]
        _run_operator(kwargs, f"bones {', '.join(names)} of {arm.name}")
        summaries.append(ops_module.LAST_RUN)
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
