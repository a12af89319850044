"""The package's layout holds: small modules, no import cycles, a core without Blender, and
imports that run one way through the Blender layer (ui -> operators -> run -> read / compute
/ write -> compat, never upward). Runs without bpy: the sources are parsed, not imported."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

from liesub_addon.core.groups import GROUPS

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "liesub_addon"

#: The longest a module may be.
MAX_LINES = 500

#: The layers of the Blender layer, top first, by module prefix (under
#: ``liesub_addon.blender``; the longest prefix names a module's layer). A module imports
#: its own layer or layers below it, never one above.
LAYERS = (
    ("ui", ("ui.panels",)),
    ("operators", ("ui.operators", "ui.control_ops")),
    ("ui state", ("ui.preferences", "ui.live", "ui.preview")),
    ("run", ("run", "report", "fit.run")),
    ("compute", ("refine", "controls.derive", "fit")),
    ("read / write", ("read", "write", "controls.links")),
    ("compat", ("items", "compat")),
)

#: What the core may import: the standard library, numpy, and itself.
CORE_ALLOWED = {"numpy"}

#: The core's internal interface: the one module other core modules import private
#: (underscore) names from, and only the names of its ``__all__``. Any other sharing goes
#: through public names: a module whose name starts with ``_`` is private to the package,
#: and the public names in it (its docstring lists them) are what its siblings import.
KERNELS = "liesub_addon.core._kernels"


def module_name(path: Path, base: Path = ROOT) -> str:
    parts = list(path.relative_to(base).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def sources(root: Path = PACKAGE) -> dict[str, Path]:
    return {module_name(p, root.parent): p for p in sorted(root.rglob("*.py"))}


def imports_of(name: str, path: Path, modules) -> set[str]:
    """Every module ``name`` imports (at module level or in a function), absolute, with
    ``from X import Y`` counted as X.Y when that is a module; outside packages by their
    top-level name."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module
            for alias in node.names:
                sub = f"{source}.{alias.name}"
                found.add(sub if sub in modules else source)
    return found


def import_graph(root: Path = PACKAGE) -> dict[str, set[str]]:
    """Module -> the package's modules it imports: each target and the packages above it
    (importing ``a.b.c`` runs ``a/__init__`` and ``a/b/__init__``), the module's own
    packages left out."""
    modules = sources(Path(root))
    graph = {}
    for name, path in modules.items():
        edges = set()
        for target in imports_of(name, path, modules):
            parts = target.split(".")
            for k in range(1, len(parts) + 1):
                mod = ".".join(parts[:k])
                if mod in modules and mod != name and not name.startswith(mod + "."):
                    edges.add(mod)
        graph[name] = edges
    return graph


def find_cycle(graph) -> list | None:
    """One import cycle (first == last), or None."""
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


def layer_of(name: str) -> int | None:
    """The index in :data:`LAYERS` of a module of the Blender layer (None for others and
    for the subpackages' own ``__init__``)."""
    prefix = "liesub_addon.blender."
    if not name.startswith(prefix):
        return None
    rest, best = name[len(prefix):], None
    for index, (_, prefixes) in enumerate(LAYERS):
        for p in prefixes:
            if (rest == p or rest.startswith(p + ".")) and (best is None or len(p) > best[1]):
                best = (index, len(p))
    return None if best is None else best[0]


def upward_imports(graph) -> list[str]:
    out = []
    for name, targets in sorted(graph.items()):
        here = layer_of(name)
        for target in sorted(targets):
            there = layer_of(target)
            if here is not None and there is not None and there < here:
                out.append(f"{name} ({LAYERS[here][0]}) imports {target} ({LAYERS[there][0]})")
    return out


def long_modules(root: Path = PACKAGE, base: Path = ROOT) -> dict[str, int]:
    out = {}
    for path in sorted(root.rglob("*.py")):
        n = len(path.read_text(encoding="utf-8").splitlines())
        if n > MAX_LINES:
            out[path.relative_to(base).as_posix()] = n
    return out


# --------------------------------------------------------------------------------- tests
def test_no_module_is_long():
    assert long_modules() == {}, f"modules over {MAX_LINES} lines"


def test_the_length_check_sees_a_long_module(tmp_path):
    (tmp_path / "short.py").write_text("x = 1\n" * MAX_LINES)
    (tmp_path / "long.py").write_text("x = 1\n" * (MAX_LINES + 1))
    assert long_modules(tmp_path, tmp_path) == {"long.py": MAX_LINES + 1}


def test_no_import_cycles():
    graph = import_graph()
    cycle = find_cycle(graph)
    assert cycle is None, " -> ".join(cycle)
    # the graph sees relative and function-level imports
    assert "liesub_addon.blender.refine.plan" in graph["liesub_addon.blender.ui.operators"]
    assert "liesub_addon.run_options" in graph["liesub_addon.blender.refine.plan"]
    assert "liesub_addon.blender" in graph["liesub_addon"]      # inside register()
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
    graph = import_graph(pkg)
    assert graph["pkg.sub.a"] == {"pkg.sub.b"}
    assert graph["pkg.sub.b"] == {"pkg.c"}
    assert graph["pkg.c"] == {"pkg.sub", "pkg.sub.a"}
    assert find_cycle(graph) == ["pkg.c", "pkg.sub.a", "pkg.sub.b", "pkg.c"]
    (pkg / "c.py").write_text("def thing():\n    pass\n")
    assert find_cycle(import_graph(pkg)) is None


def test_the_core_imports_no_blender():
    modules = sources()
    for name, path in modules.items():
        if not name.startswith("liesub_addon.core"):
            continue
        outside = {t for t in imports_of(name, path, modules)
                   if t.startswith("liesub_addon") and not t.startswith("liesub_addon.core")}
        foreign = {t.split(".")[0] for t in imports_of(name, path, modules)
                   if not t.startswith("liesub_addon")}
        foreign -= set(sys.stdlib_module_names) | CORE_ALLOWED | {"__future__"}
        assert not outside and not foreign, f"{name} imports {sorted(outside | foreign)}"


def private_imports(root: Path = PACKAGE) -> list[str]:
    """Underscore names a core module imports from another, but the kernel interface's."""
    modules = sources(root)
    kernels = modules.get(KERNELS)
    exported = set()
    if kernels is not None:
        for node in ast.parse(kernels.read_text(encoding="utf-8")).body:
            if isinstance(node, ast.Assign) and any(
                    getattr(t, "id", None) == "__all__" for t in node.targets):
                exported = set(ast.literal_eval(node.value))
    out = []
    for name, path in modules.items():
        if not name.startswith("liesub_addon.core"):
            continue
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not isinstance(node, ast.ImportFrom) or not node.level:
                continue
            base = package.split(".")
            source = ".".join(base[: len(base) - node.level + 1] + [node.module or ""])
            for alias in node.names:
                if not alias.name.startswith("_"):
                    continue
                if source != KERNELS or alias.name not in exported:
                    out.append(f"{name} imports {alias.name} from {source}")
    return out


def test_the_core_shares_private_names_only_through_its_kernel_interface():
    assert private_imports() == []


def test_the_check_sees_a_private_name_imported(tmp_path):
    """An underscore name from a sibling fails, a public name from a private module does
    not, and neither does a name the kernel interface exports."""
    core = tmp_path / "liesub_addon" / "core"
    core.mkdir(parents=True)
    (tmp_path / "liesub_addon" / "__init__.py").write_text("")
    (core / "__init__.py").write_text("")
    (core / "_kernels.py").write_text('__all__ = ["_fast"]\ndef _fast():\n    pass\n')
    (core / "_input.py").write_text("def check():\n    pass\ndef _check():\n    pass\n")
    (core / "fit.py").write_text("from ._input import check\nfrom ._kernels import _fast\n")
    assert private_imports(tmp_path / "liesub_addon") == []
    (core / "noise.py").write_text("def f():\n    from ._input import _check\n")
    assert private_imports(tmp_path / "liesub_addon") == [
        "liesub_addon.core.noise imports _check from liesub_addon.core._input"]


def group_name_branches(root: Path = PACKAGE / "core") -> list[str]:
    """Comparisons of a ``.name`` with a group's name in the core (``G.name == "Rn"``,
    ``G.name not in ("SE3", "SO3xR3")``): a group says what it is by its attributes."""
    names = set(GROUPS) | {G.name for G in GROUPS.values()}
    out = []
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not isinstance(node, ast.Compare):
                continue
            sides = [node.left, *node.comparators]
            if not any(isinstance(n, ast.Attribute) and n.attr == "name" for n in sides):
                continue
            consts = {c.value for n in sides for c in ast.walk(n)
                      if isinstance(c, ast.Constant) and isinstance(c.value, str)}
            if consts & names:
                out.append(f"{path.name}:{node.lineno}")
    return out


def test_the_core_never_branches_on_a_group_name():
    assert group_name_branches() == []


def test_the_check_sees_a_group_name_branch(tmp_path):
    (tmp_path / "a.py").write_text('if G.name not in ("SE3", "SO3xR3"):\n    pass\n'
                                   'ok = option.name == "tension" or G.rigid\n')
    (tmp_path / "b.py").write_text('x = G.name == "Rn"\n')
    assert group_name_branches(tmp_path) == ["a.py:1", "b.py:1"]


def test_every_blender_module_has_a_layer():
    unplaced = [name for name, path in sources().items()
                if name.startswith("liesub_addon.blender.") and path.name != "__init__.py"
                and layer_of(name) is None]
    assert unplaced == []


def test_imports_never_go_up_the_layers():
    assert upward_imports(import_graph()) == []


def test_the_check_sees_an_upward_import(tmp_path):
    """The layer check fails on a violation: a read module importing the operators."""
    pkg = tmp_path / "liesub_addon"
    for sub in ("blender", "blender/read", "blender/ui"):
        (pkg / sub).mkdir(parents=True)
        (pkg / sub / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "blender" / "ui" / "operators.py").write_text("from ..read import keys\n")
    (pkg / "blender" / "read" / "keys.py").write_text("def f():\n    from ..ui import operators\n")
    graph = import_graph(pkg)
    assert upward_imports(graph) == [
        "liesub_addon.blender.read.keys (read / write) imports "
        "liesub_addon.blender.ui.operators (operators)"]
    assert find_cycle(graph) is not None


def documented_tree(path: Path = ROOT / "docs" / "developing.md") -> dict[str, int]:
    """The modules of ``liesub_addon`` that the tree in ``docs/developing.md`` lists, with
    the line counts it gives them."""
    text = path.read_text(encoding="utf-8")
    block = text.split("## The tree", 1)[1].split("```", 2)[1]
    out, stack = {}, []
    for line in block.splitlines():
        parts = line.split()
        if not parts:
            continue
        depth = (len(line) - len(line.lstrip(" "))) // 2
        name = parts[0]
        if depth == 0:
            stack = [name.rstrip("/")] if name == "liesub_addon/" else []
            continue
        if not stack or depth > len(stack):  # a description carried on, or outside the package
            continue
        stack = stack[:depth]
        if name.endswith("/"):
            stack.append(name.rstrip("/"))
        elif name.endswith(".py") and len(parts) > 1 and parts[1].isdigit():
            out["/".join(stack + [name])] = int(parts[1])
    return out


def test_the_developers_tree_lists_every_module_with_its_length():
    listed = documented_tree()
    actual = {path.relative_to(ROOT).as_posix(): len(path.read_text(
        encoding="utf-8").splitlines()) for path in PACKAGE.rglob("*.py")}
    assert sorted(set(actual) - set(listed)) == [], "modules missing in docs/developing.md"
    assert sorted(set(listed) - set(actual)) == [], "docs/developing.md lists modules gone"
    # the counts are a guide: each within a tenth (or ten lines) of the module's length
    off = {p: (listed[p], n) for p, n in actual.items() if abs(listed[p] - n) > max(10, n / 10)}
    assert off == {}, ("line counts in docs/developing.md (listed, actual), brought up to "
                       "date by python tools/developing_tree.py: " + repr(off))
