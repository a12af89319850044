"""The package and its core import in a Python where Blender's modules cannot be imported."""

import os
import subprocess
import sys
import textwrap

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

BLOCK = textwrap.dedent(
    """
    import importlib.abc
    import sys

    BLOCKED = {"bpy", "mathutils", "bmesh", "bl_math", "gpu", "idprop"}

    class _Refuse(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in BLOCKED:
                raise ImportError(f"{name} is not available in this Python")
            return None

    sys.meta_path.insert(0, _Refuse())
    for _m in list(sys.modules):
        if _m.split(".")[0] in BLOCKED:
            del sys.modules[_m]
    try:
        import bpy  # noqa: F401
    except ImportError:
        pass
    else:
        raise SystemExit("the bpy block did not work")
    """
)


def run(code):
    env = dict(os.environ)
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run([sys.executable, "-c", BLOCK + textwrap.dedent(code)], cwd=ROOT,
                          env=env, capture_output=True, text=True, check=False)


def test_import_package_and_core_without_bpy():
    res = run(
        """
        import numpy as np
        import liesub_addon
        import liesub_addon.core
        from liesub_addon.core import (Scheme, analysis, get_scheme, path_differences,
                                       refine_keys, resample, subdivide, subdivide_params)
        from liesub_addon.core.groups import SE3, SO3, SO3xR3, Scale, Rn, get_group
        import liesub_addon.core.groups, liesub_addon.core.schemes
        import liesub_addon.core.subdivide, liesub_addon.core.analysis
        import liesub_addon.core.keys, liesub_addon.core.paths
        assert callable(liesub_addon.register) and callable(liesub_addon.unregister)
        blocked = sorted(m for m in sys.modules if m.split(".")[0] in BLOCKED)
        assert not blocked, blocked
        p = np.tile(np.eye(4), (4, 1, 1))
        p[:, 0, 3] = np.arange(4.0)
        out = subdivide(p, "cubic_bspline", rounds=1)
        assert out.shape == (7, 4, 4)
        print("ok")
        """
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip().endswith("ok")


def test_core_modules_do_not_mention_blender_modules():
    # a static check as well: nothing under core/ imports bpy or mathutils, even lazily
    core = os.path.join(ROOT, "liesub_addon", "core")
    offenders = []
    for dirpath, _, files in os.walk(core):
        for f in files:
            if f.endswith(".py"):
                path = os.path.join(dirpath, f)
                with open(path, encoding="utf-8") as fh:
                    for line in fh:
                        s = line.strip()
                        if s.startswith(("import ", "from ")) and any(
                            mod in s.replace(",", " ").split()
                            for mod in ("bpy", "mathutils", "bmesh")
                        ):
                            offenders.append(f"{path}: {s}")
    assert not offenders, offenders


def test_option_table_imports_without_bpy():
    res = run(
        """
        from liesub_addon import options
        from liesub_addon.core import get_scheme
        assert options.OPTIONS and options.CORE_SCHEMES
        for name in options.CORE_SCHEMES.values():
            get_scheme(name)
        blocked = sorted(m for m in sys.modules if m.split(".")[0] in BLOCKED)
        assert not blocked, blocked
        print("ok")
        """
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip().endswith("ok")
