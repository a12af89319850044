"""The Blender-version layer (blender/compat.py), and that nothing else looks at versions.

The compat functions are checked against Blender's own view of the same data (the
selection in ``context.selected_pose_bones``, the F-curves the scene kit finds through the
version's own API, the enum values RNA accepts).
"""

from __future__ import annotations

import ast
from pathlib import Path

import bpy
import pytest

from liesub_addon.blender import compat

REPO = Path(__file__).resolve().parents[2]
SCANNED = ("liesub_addon", "bench", "demo_scenes")
COMPAT = "liesub_addon/blender/compat.py"

#: ``hasattr`` / three-argument ``getattr`` calls outside compat.py that are not version
#: probes: (file, attribute name) and why.
ALLOWED = {
    # Is the add-on registered (by Blender's extension system or by this script)?
    ("liesub_addon/batch.py", "ANIM_OT_liesub_subdivide"),
    ("bench/blender_e2e.py", "ANIM_OT_liesub_subdivide"),
    ("bench/controls_live.py", "ANIM_OT_liesub_subdivide"),
    ("demo_scenes/common.py", "ANIM_OT_liesub_subdivide"),
    # Module attributes of whatever is in sys.modules (namespace packages have no __file__).
    ("liesub_addon/batch.py", "__file__"),
    ("liesub_addon/batch.py", "__path__"),
    # Context members that a restricted or overridden context may lack, in every version.
    ("liesub_addon/blender/items.py", "selected_pose_bones"),
    ("liesub_addon/blender/items.py", "objects_in_mode"),
    ("liesub_addon/blender/ui/preview.py", "screen"),
    ("liesub_addon/blender/ui/preview.py", "window_manager"),
    # An add-on entry has preferences only once its preferences class is registered.
    ("liesub_addon/blender/ui/preferences.py", "preferences"),
    # Duck typing of numbers (Fraction, numpy scalars), not Blender.
    ("liesub_addon/core/schemes.py", "__float__"),
    # Parsed arguments built without the farm's or the fit's flags (the merge step, tests).
    ("liesub_addon/batch_flags.py", "fit_model"),
    # A parent fitted in this run carries the tolerance it is held to; an earlier fit not.
    ("liesub_addon/blender/fit/hold.py", "goal"),
    # The modal fit's timer exists once invoke started it; a context may have no workspace.
    ("liesub_addon/blender/ui/operators.py", "_timer"),
    ("liesub_addon/blender/ui/operators.py", "workspace"),
}


def version_probes(source: str) -> list[tuple[int, str]]:
    """(line, what) of every ``bpy.app.version`` and attribute probe in Python source:
    ``hasattr(x, name)`` and ``getattr(x, "name", default)``."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if (isinstance(node, ast.Attribute) and node.attr == "version"
                and isinstance(node.value, ast.Attribute) and node.value.attr == "app"
                and isinstance(node.value.value, ast.Name) and node.value.value.id == "bpy"):
            found.append((node.lineno, "bpy.app.version"))
        elif isinstance(node, ast.ImportFrom) and node.module == "bpy.app" and any(
                a.name == "version" for a in node.names):
            found.append((node.lineno, "bpy.app.version"))
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
              and ((node.func.id == "hasattr" and len(node.args) == 2)
                   or (node.func.id == "getattr" and len(node.args) == 3))):
            name = node.args[1]
            what = name.value if isinstance(name, ast.Constant) else ast.unparse(name)
            found.append((node.lineno, str(what)))
    return found


def test_version_probe_finder_finds_every_kind():
    src = (
        "import bpy\n"
        "from bpy.app import version\n"
        "SLOT = bpy.app.version >= (4, 4, 0)\n"
        "def f(pb, ad):\n"
        "    if hasattr(pb, 'select'):\n"
        "        return getattr(ad, 'action_slot', None)\n"
        "    return getattr(pb, 'name'), bpy.app.version_string\n"
    )
    # Not: a two-argument getattr (plain access) or bpy.app.version_string.
    assert sorted(version_probes(src)) == [(2, "bpy.app.version"), (3, "bpy.app.version"),
                                           (5, "select"), (6, "action_slot")]


def test_nothing_outside_compat_looks_at_the_blender_version():
    probes = []
    for top in SCANNED:
        for path in sorted((REPO / top).rglob("*.py")):
            rel = path.relative_to(REPO).as_posix()
            if rel == COMPAT:
                continue
            for line, what in version_probes(path.read_text(encoding="utf-8")):
                if (rel, what) not in ALLOWED:
                    probes.append(f"{rel}:{line}: {what}")
    assert not probes, "version checks outside compat.py:\n" + "\n".join(probes)
    # compat.py itself is where they are.
    own = version_probes((REPO / COMPAT).read_text(encoding="utf-8"))
    assert any(what == "bpy.app.version" for _, what in own)


# ------------------------------------------------------------------------ the shim itself


@pytest.mark.bpy
def test_bone_selection_get_and_set(kit):
    arm = kit.armature("Rig", bones=("Root", "Arm", "Hand"))
    assert bpy.context.mode == "POSE"
    for want in ({"Arm"}, {"Root", "Hand"}, set()):
        for pb in arm.pose.bones:
            compat.set_bone_selected(pb, pb.name in want)
        assert {pb.name for pb in bpy.context.selected_pose_bones or []} == want
        assert {pb.name for pb in arm.pose.bones if compat.bone_selected(pb)} == want


@pytest.mark.bpy
def test_item_fcurves_are_the_ids_own(kit):
    a = kit.empty("A")
    assert compat.item_fcurves(a) is None
    kit.key(a, [1, 5], location=[(0, 0, 0), (1, 2, 3)])
    b = kit.empty("B")
    if compat.SLOTTED_ACTIONS:               # B on another slot of A's action
        b.animation_data_create()
        b.animation_data.action = a.animation_data.action
    kit.key(b, [1, 5], rotation=[(0, 0, 0), (0, 0, 1)])
    for ob in (a, b):
        got = {(fc.data_path, fc.array_index) for fc in compat.item_fcurves(ob)}
        want = {(fc.data_path, fc.array_index) for fc in kit.all_fcurves(ob)}
        assert got == want and got
    assert {fc.data_path for fc in compat.item_fcurves(b)} == {"rotation_euler"}


@pytest.mark.bpy
@pytest.mark.parametrize("existing_action", [False, True])
def test_ensure_fcurves_and_new_fcurve_in_its_group(kit, existing_action):
    ob = kit.empty("Fresh")
    if existing_action:
        ob.animation_data_create()
        ob.animation_data.action = bpy.data.actions.new("Given")
    fcurves, bag = compat.ensure_fcurves(ob)
    assert ob.animation_data.action is not None
    if existing_action:
        assert ob.animation_data.action.name == "Given"
    if compat.SLOTTED_ACTIONS:
        assert bag is not None and ob.animation_data.action_slot is not None
    fc = compat.new_fcurve(fcurves, bag, "location", 2, "Object Transforms")
    assert (fc.data_path, fc.array_index) == ("location", 2)
    assert fc.group is not None and fc.group.name == "Object Transforms"
    assert [(f.data_path, f.array_index) for f in kit.all_fcurves(ob)] == [("location", 2)]
    # Asked again, the same collection: nothing new is made.
    again, _ = compat.ensure_fcurves(ob)
    assert len(again) == 1 and len(bpy.data.actions) == 1


@pytest.mark.bpy
def test_render_engine_and_node_toggle(kit):
    scene = bpy.context.scene
    scene.render.engine = compat.EEVEE_ENGINE          # RNA rejects unknown engine names
    assert scene.render.engine == compat.EEVEE_ENGINE
    mat = bpy.data.materials.new("M")
    compat.enable_nodes(mat)
    assert mat.node_tree is not None and mat.node_tree.nodes.get("Principled BSDF")
    world = bpy.data.worlds.new("W")
    compat.enable_nodes(world)
    assert world.node_tree is not None and world.node_tree.nodes.get("Background")
