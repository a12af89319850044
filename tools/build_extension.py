"""Build the LieSub extension zip: ``dist/<id>-<version>.zip``.

The zip holds ``blender_manifest.toml`` and the contents of ``liesub_addon/`` at its top
level (the package's ``__init__.py`` at the root: installed, the package is
``bl_ext.<repo>.liesub``). Id and version are read from ``blender_manifest.toml``, the one
place they are written.

Steps: copy the manifest and the package into a staging directory (``build/extension``),
let Blender's own extension tool (``blender_ext.py build``, which applies the manifest's
``[build] paths_exclude_pattern``) write the zip, then run ``blender_ext.py validate`` on
the zip. ``blender_ext.py`` is the script behind ``blender --command extension``; it ships
inside the ``bpy`` wheel (``bpy/<version>/scripts/addons_core/bl_pkg/cli/blender_ext.py``)
and needs only the standard library.

Usage::

    python tools/build_extension.py [--output-dir dist] [--blender-ext PATH]
    python tools/build_extension.py --validate-only dist/liesub-0.1.0.zip

Exit status 0 when the zip was written and the validator accepted it.
"""

from __future__ import annotations

import argparse
import glob
import importlib.util
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
MANIFEST = REPO / "blender_manifest.toml"
PACKAGE = REPO / "liesub_addon"
BLENDER_EXT_GLOB = os.path.join("*", "scripts", "addons_core", "bl_pkg", "cli", "blender_ext.py")


def read_manifest(path: Path = MANIFEST) -> dict:
    """The parsed manifest (``id``, ``version``, ...)."""
    with open(path, "rb") as fh:
        return tomllib.load(fh)


def zip_name(manifest: dict) -> str:
    return f"{manifest['id']}-{manifest['version']}.zip"


def _bpy_dirs() -> list[Path]:
    """Candidate ``bpy`` package directories: this interpreter's, then the repo's venvs."""
    dirs: list[Path] = []
    spec = importlib.util.find_spec("bpy")
    if spec is not None and spec.submodule_search_locations:
        dirs.extend(Path(p) for p in spec.submodule_search_locations)
    for venv in (".venv", ".venv-bpy42"):
        dirs.extend(Path(p) for p in sorted(glob.glob(str(REPO / venv / "lib" / "python*" /
                                                           "site-packages" / "bpy"))))
    return dirs


def find_blender_ext(explicit: str | None = None) -> Path:
    """Locate ``blender_ext.py`` (``--blender-ext``, ``$LIESUB_BLENDER_EXT``, or a bpy wheel)."""
    explicit = explicit or os.environ.get("LIESUB_BLENDER_EXT")
    if explicit:
        path = Path(explicit)
        if not path.is_file():
            raise SystemExit(f"build_extension: blender_ext.py not found at {path}")
        return path
    for bpy_dir in _bpy_dirs():
        found = sorted(glob.glob(str(bpy_dir / BLENDER_EXT_GLOB)))
        if found:
            return Path(found[-1])
    raise SystemExit(
        "build_extension: Blender's extension tool (blender_ext.py) was not found: it ships in "
        "the bpy wheel; run `make venv` first, or pass --blender-ext PATH"
    )


def stage(staging: Path) -> Path:
    """Copy the manifest and the package contents into a fresh staging directory."""
    if staging.exists():
        shutil.rmtree(staging)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.pyo", ".*")
    shutil.copytree(PACKAGE, staging, ignore=ignore)
    shutil.copy2(MANIFEST, staging / MANIFEST.name)
    return staging


def run_tool(blender_ext: Path, *args: str) -> None:
    cmd = [sys.executable, str(blender_ext), *args]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    output = (proc.stdout + proc.stderr).strip()
    if proc.returncode != 0:
        raise SystemExit(
            f"build_extension: `{' '.join(cmd)}` failed (exit {proc.returncode}):\n{output}"
        )
    if output:
        print(output)


def validate(zip_path: Path, blender_ext: Path) -> None:
    """Run Blender's validator on the zip; raises SystemExit with its message on failure."""
    run_tool(blender_ext, "validate", str(zip_path))


def build(output_dir: Path | None = None, blender_ext: Path | None = None,
          staging: Path | None = None) -> Path:
    """Write and validate ``<output_dir>/<id>-<version>.zip``; return its path."""
    manifest = read_manifest()
    output_dir = Path(output_dir) if output_dir is not None else REPO / "dist"
    staging = Path(staging) if staging is not None else REPO / "build" / "extension"
    blender_ext = blender_ext or find_blender_ext()
    output_dir.mkdir(parents=True, exist_ok=True)
    out = output_dir / zip_name(manifest)
    if out.exists():
        out.unlink()
    stage(staging)
    run_tool(blender_ext, "build", "--source-dir", str(staging), "--output-filepath", str(out))
    validate(out, blender_ext)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--output-dir", type=Path, default=None,
                        help="where the zip is written (default: dist/)")
    parser.add_argument("--staging-dir", type=Path, default=None,
                        help="staging directory (default: build/extension/)")
    parser.add_argument("--blender-ext", default=None,
                        help="path to Blender's blender_ext.py (default: from the bpy wheel)")
    parser.add_argument("--validate-only", type=Path, default=None, metavar="ZIP",
                        help="only validate an existing zip")
    args = parser.parse_args(argv)
    tool = find_blender_ext(args.blender_ext)
    if args.validate_only is not None:
        validate(args.validate_only, tool)
        print(f"valid: {args.validate_only}")
        return 0
    out = build(args.output_dir, tool, args.staging_dir)
    print(f"built and validated: {out.relative_to(REPO) if out.is_relative_to(REPO) else out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
