"""The package and its core import in a Python where Blender's modules cannot be imported."""

import ast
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


# ----------------------------------------------------------------------------- import graph
def module_names(package_dir):
    """``{dotted module name: path}`` of every ``.py`` file under ``package_dir``."""
    root = os.path.dirname(package_dir)
    names = {}
    for dirpath, _, files in os.walk(package_dir):
        for f in files:
            if f.endswith(".py"):
                path = os.path.join(dirpath, f)
                parts = os.path.relpath(path, root)[:-3].split(os.sep)
                if parts[-1] == "__init__":
                    parts.pop()
                names[".".join(parts)] = path
    return names


def import_graph(package_dir):
    """``{module: set of package modules it imports}``, from the source with ast.

    Every import statement counts, at module level or inside a function. Relative imports
    are resolved; ``from X import name`` imports ``X.name`` when that is a module, else
    ``X``. Importing a module also runs its parent packages' ``__init__`` (unless the
    importer is inside them, when they are already being imported).
    """
    modules = module_names(package_dir)
    graph = {}
    for name, path in modules.items():
        with open(path, encoding="utf-8") as fh:
            tree = ast.parse(fh.read(), path)
        is_package = path.endswith("__init__.py")
        here = name if is_package else name.rpartition(".")[0]
        targets = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                targets.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = here.split(".")
                    base = base[: len(base) - (node.level - 1)]
                    source = ".".join(base + ([node.module] if node.module else []))
                else:
                    source = node.module
                for alias in node.names:
                    sub = f"{source}.{alias.name}"
                    targets.add(sub if sub in modules else source)
        edges = set()
        for target in targets:
            parts = target.split(".")
            for k in range(1, len(parts) + 1):
                mod = ".".join(parts[:k])
                if mod in modules and mod != name and not name.startswith(mod + "."):
                    edges.add(mod)
        graph[name] = edges
    return graph


def find_cycle(graph):
    """One import cycle as a list of modules (first == last), or None."""
    state, stack = {}, []

    def visit(node):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        state[node] = "done"
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def test_no_import_cycles_in_the_package():
    graph = import_graph(os.path.join(ROOT, "liesub_addon"))
    assert find_cycle(graph) is None, " -> ".join(find_cycle(graph))
    # the graph sees relative and function-level imports
    assert "liesub_addon.blender.refine.plan" in graph["liesub_addon.blender.ui.operators"]
    assert "liesub_addon.run_options" in graph["liesub_addon.blender.refine.plan"]
    assert "liesub_addon.blender" in graph["liesub_addon"]  # inside register()
    # the preview gets its settings passed in: it imports neither of these
    assert not graph["liesub_addon.blender.ui.preview"] & {
        "liesub_addon.blender.ui.operators", "liesub_addon.blender.ui.preferences"}


def test_import_graph_finds_a_cycle_through_a_function_level_import(tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "a.py").write_text("from . import b\n")
    (pkg / "sub" / "b.py").write_text("from ..c import thing\n")
    (pkg / "c.py").write_text("def thing():\n    from .sub.a import x\n")
    graph = import_graph(str(pkg))
    assert graph["pkg.sub.a"] == {"pkg.sub.b"}
    assert graph["pkg.sub.b"] == {"pkg.c"}
    assert graph["pkg.c"] == {"pkg.sub", "pkg.sub.a"}
    assert find_cycle(graph) == ["pkg.c", "pkg.sub.a", "pkg.sub.b", "pkg.c"]
    (pkg / "c.py").write_text("def thing():\n    pass\n")
    assert find_cycle(import_graph(str(pkg))) is None
