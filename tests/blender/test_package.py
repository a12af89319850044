"""The built extension zip: layout, Blender's validator, installation, the installed operator.

Runs in both bpy virtual environments (bpy 5.0 and 4.2 LTS). The zip is built here with
``tools/build_extension.py`` using the extension tool of the running bpy (so the 4.2 run
builds and validates with Blender 4.2's own ``blender_ext.py``). Installation happens in a
subprocess whose ``BLENDER_USER_RESOURCES`` points at a temporary directory before bpy is
imported, so the user's Blender configuration is never touched.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.bpy

REPO = Path(__file__).resolve().parents[2]


def _load_build_tool():
    spec = importlib.util.spec_from_file_location(
        "liesub_build_extension", REPO / "tools" / "build_extension.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


build_tool = _load_build_tool()


@pytest.fixture(scope="module")
def manifest():
    with open(REPO / "blender_manifest.toml", "rb") as fh:
        return tomllib.load(fh)


@pytest.fixture(scope="module")
def blender_ext():
    return build_tool.find_blender_ext()


@pytest.fixture(scope="module")
def built_zip(tmp_path_factory, blender_ext):
    out = tmp_path_factory.mktemp("dist")
    staging = tmp_path_factory.mktemp("staging") / "extension"
    return build_tool.build(output_dir=out, blender_ext=blender_ext, staging=staging)


def _package_files() -> set[str]:
    """Files of liesub_addon/ relative to it, without caches and dot-files."""
    pkg = REPO / "liesub_addon"
    files = set()
    for path in pkg.rglob("*"):
        rel = path.relative_to(pkg)
        if path.is_dir() or "__pycache__" in rel.parts or path.suffix in (".pyc", ".pyo"):
            continue
        if any(part.startswith(".") for part in rel.parts):
            continue
        files.add(rel.as_posix())
    return files


def test_blender_ext_is_the_running_bpy_version(blender_ext):
    import bpy

    major, minor = bpy.app.version[:2]
    assert f"{os.sep}{major}.{minor}{os.sep}scripts{os.sep}" in str(blender_ext)


def test_zip_name_comes_from_the_manifest(built_zip, manifest):
    assert manifest["id"] == "liesub"
    assert built_zip.name == f"liesub-{manifest['version']}.zip"


def test_zip_layout(built_zip):
    with zipfile.ZipFile(built_zip) as zf:
        names = [i.filename for i in zf.infolist() if not i.is_dir()]
    assert len(names) == len(set(names)), "duplicate entries"
    # Manifest and the package's __init__.py at the top level, nothing wrapped in a folder.
    assert "blender_manifest.toml" in names
    assert "__init__.py" in names
    assert not any(n.startswith(("liesub_addon/", "tests/", "/")) for n in names)
    assert not any("__pycache__" in n or n.endswith((".pyc", ".pyo")) for n in names)
    assert not any(Path(n).name.startswith(".") for n in names)
    # Exactly the package's files (plus the manifest).
    assert set(names) - {"blender_manifest.toml"} == _package_files()
    # The package has its core and Blender layer inside.
    assert "core/__init__.py" in names


def test_zip_manifest_equals_repo_manifest(built_zip, manifest):
    with zipfile.ZipFile(built_zip) as zf:
        inner = tomllib.loads(zf.read("blender_manifest.toml").decode())
    assert inner == manifest
    assert "wheels" not in inner  # numpy ships with Blender


def test_validator_accepts_the_zip(built_zip, blender_ext):
    proc = subprocess.run(
        [sys.executable, str(blender_ext), "validate", str(built_zip)],
        capture_output=True, text=True,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "Success" in proc.stdout


def test_validator_rejects_a_broken_manifest(built_zip, blender_ext, tmp_path):
    """The validator really checks: the same zip with an invalid id and version fails."""
    bad = tmp_path / "bad.zip"
    with zipfile.ZipFile(built_zip) as src, zipfile.ZipFile(bad, "w") as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == "blender_manifest.toml":
                text = data.decode()
                text = text.replace('id = "liesub"', 'id = "Lie-Sub"')
                data = text.encode()
            dst.writestr(info, data)
    proc = subprocess.run(
        [sys.executable, str(blender_ext), "validate", str(bad)],
        capture_output=True, text=True,
    )
    assert proc.returncode != 0
    assert '"id"' in proc.stdout + proc.stderr


# A keyed cube: location keyed at frames 1, 11, 21, 31; rotation (XYZ Euler) and scale
# unkeyed, with non-trivial static values. The operator is run with its defaults
# (cubic B-spline, 3 rounds, SE3).
FRAMES = [1.0, 11.0, 21.0, 31.0]
LOCATIONS = [(0.0, 0.0, 0.0), (1.0, 2.0, 0.0), (3.0, 0.0, 1.0), (4.0, 4.0, 2.0)]
STATIC_ROTATION = (0.1, 0.2, 0.3)
STATIC_SCALE = (2.0, 2.0, 2.0)

INSTALL_SCRIPT = r"""
import json, os, sys
import bpy

zip_path, frames, locations, rotation, scale = json.loads(sys.argv[1])
out = {"version": list(bpy.app.version)}

result = bpy.ops.extensions.package_install_files(
    repo="user_default", filepath=zip_path, enable_on_install=True
)
out["install"] = sorted(result)
repo = next(r for r in bpy.context.preferences.extensions.repos if r.module == "user_default")
out["repo_dir"] = repo.directory
out["installed_files"] = sorted(
    os.path.relpath(os.path.join(d, f), repo.directory)
    for d, _, fs in os.walk(repo.directory) for f in fs
    if "__pycache__" not in d and not f.startswith(".")
    and not os.path.relpath(d, repo.directory).startswith(".")
)
out["addons"] = sorted(a.module for a in bpy.context.preferences.addons)
op_class = getattr(bpy.types, "ANIM_OT_liesub_subdivide", None)
out["op_module"] = getattr(op_class, "__module__", None)
out["repo_package_imported"] = "liesub_addon" in sys.modules

scene = bpy.context.scene
mesh = bpy.data.meshes.new("PackageTestMesh")
obj = bpy.data.objects.new("PackageTestCube", mesh)
scene.collection.objects.link(obj)
for other in scene.objects:
    other.select_set(False)
obj.rotation_mode = "XYZ"
obj.rotation_euler = rotation
obj.scale = scale
for frame, loc in zip(frames, locations):
    obj.location = loc
    obj.keyframe_insert("location", frame=frame)
obj.select_set(True)
bpy.context.view_layer.objects.active = obj

out["operator"] = sorted(
    bpy.ops.anim.liesub_subdivide(scheme="CUBIC_BSPLINE", rounds=3, group="SE3")
)

def fcurves(ob):
    ad = ob.animation_data
    action = ad.action
    if hasattr(action, "layers") and getattr(ad, "action_slot", None) is not None:
        from bpy_extras import anim_utils
        bag = anim_utils.action_get_channelbag_for_slot(action, ad.action_slot)
        return list(bag.fcurves) if bag is not None else []
    return list(action.fcurves)

curves = {}
for fc in fcurves(obj):
    n = len(fc.keyframe_points)
    co = [0.0] * (2 * n)
    fc.keyframe_points.foreach_get("co", co)
    curves[f"{fc.data_path}[{fc.array_index}]"] = {
        "co": co,
        "interpolation": sorted({k.interpolation for k in fc.keyframe_points}),
    }
out["curves"] = curves
samples = []
for frame in (1, 4, 12, 17, 26, 31):
    scene.frame_set(frame)
    samples.append({"frame": frame, "rotation": list(obj.rotation_euler),
                    "scale": list(obj.scale), "location": list(obj.location)})
out["samples"] = samples

# Disabling the add-on unregisters its classes.
import addon_utils
addon_utils.disable("bl_ext.user_default.liesub")
out["op_after_disable"] = hasattr(bpy.types, "ANIM_OT_liesub_subdivide")

print("LIESUB_RESULT " + json.dumps(out))
sys.stdout.flush()
# The bpy module can crash at interpreter exit; the result has been printed.
os._exit(0)
"""


def cubic_bspline_linear(points: np.ndarray, rounds: int) -> np.ndarray:
    """Open cubic B-spline subdivision of points in R^d (the linear rule S).

    Boundary: point reflection p_{-1} = 2 p_0 - p_1, p_n = 2 p_{n-1} - p_{n-2}; even points
    (p_{i-1} + 6 p_i + p_{i+1}) / 8, odd points (p_i + p_{i+1}) / 2.
    """
    p = np.asarray(points, dtype=float)
    for _ in range(rounds):
        ext = np.concatenate([2 * p[:1] - p[1:2], p, 2 * p[-1:] - p[-2:-1]])
        even = (ext[:-2] + 6 * ext[1:-1] + ext[2:]) / 8
        odd = (p[:-1] + p[1:]) / 2
        out = np.empty((2 * len(p) - 1, p.shape[1]))
        out[0::2] = even
        out[1::2] = odd
        p = out
    return p


@pytest.fixture(scope="module")
def installed(built_zip, tmp_path_factory):
    resources = tmp_path_factory.mktemp("user_resources")
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(resources))
    args = json.dumps([str(built_zip), FRAMES, LOCATIONS, STATIC_ROTATION, STATIC_SCALE])
    proc = subprocess.run(
        [sys.executable, "-c", INSTALL_SCRIPT, args],
        capture_output=True, text=True, env=env, cwd=str(resources),
    )
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("LIESUB_RESULT ")]
    assert lines, f"install script failed (exit {proc.returncode}):\n{proc.stdout}\n{proc.stderr}"
    result = json.loads(lines[-1][len("LIESUB_RESULT "):])
    result["resources"] = str(resources)
    return result


def test_installs_into_the_isolated_user_resources(installed, built_zip):
    assert installed["install"] == ["FINISHED"]
    repo_dir = Path(installed["repo_dir"])
    assert repo_dir.is_relative_to(installed["resources"])
    with zipfile.ZipFile(built_zip) as zf:
        expected = {"liesub/" + i.filename for i in zf.infolist() if not i.is_dir()}
    assert set(installed["installed_files"]) == expected


def test_enabled_module_is_the_installed_extension(installed):
    assert "bl_ext.user_default.liesub" in installed["addons"]
    assert installed["op_module"] is not None, "operator not registered"
    assert installed["op_module"].startswith("bl_ext.user_default.liesub.")
    # The operator comes from the installed copy, not from the repository's package.
    assert not installed["repo_package_imported"]


def test_installed_operator_writes_refined_keys(installed):
    assert installed["operator"] == ["FINISHED"]
    expected = cubic_bspline_linear(np.array(LOCATIONS), rounds=3)
    expected_frames = FRAMES[0] + 1.25 * np.arange(25)  # spacing 10 / 2**3
    curves = installed["curves"]
    for axis in range(3):
        curve = curves[f"location[{axis}]"]
        co = np.array(curve["co"]).reshape(-1, 2)
        assert co.shape == (25, 2)
        np.testing.assert_allclose(co[:, 0], expected_frames, atol=1e-4)
        # Rotation is static, so the SE(3) rule reduces to the linear rule on translations.
        np.testing.assert_allclose(co[:, 1], expected[:, axis], atol=1e-5)
        assert curve["interpolation"] == ["LINEAR"]
    # End keys keep their frames and poses.
    assert curves["location[0]"]["co"][:2] == pytest.approx([1.0, 0.0], abs=1e-6)
    assert curves["location[1]"]["co"][-2:] == pytest.approx([31.0, 4.0], abs=1e-6)


def test_installed_operator_keeps_unkeyed_channels_static(installed):
    expected = cubic_bspline_linear(np.array(LOCATIONS), rounds=3)
    frames = FRAMES[0] + 1.25 * np.arange(25)
    for sample in installed["samples"]:
        assert sample["rotation"] == pytest.approx(STATIC_ROTATION, abs=1e-6)
        assert sample["scale"] == pytest.approx(STATIC_SCALE, abs=1e-6)
        # Between refined keys the F-curves interpolate linearly.
        loc = [np.interp(sample["frame"], frames, expected[:, a]) for a in range(3)]
        assert sample["location"] == pytest.approx(loc, abs=1e-5)


def test_disabling_unregisters_the_operator(installed):
    assert installed["op_module"] is not None
    assert installed["op_after_disable"] is False
