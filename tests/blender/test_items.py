"""Selection, labels, channel errors and editability (blender/items.py)."""

from __future__ import annotations

import bpy
import numpy as np
import pytest

from liesub_addon.blender.items import (
    ChannelError,
    channel_table,
    check_editable,
    editability_error,
    first_problem,
    item_label,
    paths,
    selected_items,
)

pytestmark = pytest.mark.bpy


def test_selected_items_objects_and_pose_bones(kit):
    c, a = kit.empty("C"), kit.empty("A")
    kit.empty("B")                      # not selected
    for o in (c, a):
        o.select_set(True)
    bpy.context.view_layer.objects.active = c
    assert [o.name for o in selected_items(bpy.context)] == ["A", "C"]
    arm = kit.armature("Rig", bones=("Root", "Arm", 'Hand "L"'))
    kit.select_bones(arm, {'Hand "L"', "Root"})
    assert bpy.context.mode == "POSE"
    got = selected_items(bpy.context)
    assert [item_label(pb) for pb in got] == ["Rig: Root", 'Rig: Hand "L"']
    assert all(isinstance(pb, bpy.types.PoseBone) for pb in got)


def test_channel_error_fields_and_text():
    err = ChannelError('Rig: Hand "L"', "has only one key on its transform channels",
                       "too_few_keys")
    assert str(err) == 'Rig: Hand "L": has only one key on its transform channels'
    assert (err.label, err.reason) == ('Rig: Hand "L"', "too_few_keys")
    assert err.message == "has only one key on its transform channels"
    assert err.too_few_keys and isinstance(err, ValueError)
    other = ChannelError("Cube", "scale X is 0 at frame 3; scale must be positive",
                         "bad_scale")
    assert not other.too_few_keys and str(other).startswith("Cube: scale X is 0")


def test_channel_table_paths_of_objects_and_pose_bones(kit):
    ob = kit.empty("Cube", "QUATERNION")
    table = channel_table(ob)
    assert [(k, c) for k, c, _, _ in table] == (
        [("location", i) for i in range(3)] + [("rotation", i) for i in range(4)]
        + [("scale", i) for i in range(3)])
    assert {p for _, _, p, _ in table} == {"location", "rotation_quaternion", "scale"}
    arm = kit.armature("Rig", bones=("Root", 'Hand "L"'))
    pb = arm.pose.bones['Hand "L"']
    table = channel_table(pb, "ZXY")
    assert len(table) == 9 and table[3][2] == 'pose.bones["Hand \\"L\\""].rotation_euler'
    # The paths are those Blender itself resolves to the bone's properties.
    for _, _, path, index in table:
        assert arm.path_resolve(path)[index] == pytest.approx(
            getattr(pb, path.rsplit(".", 1)[1])[index])
    assert paths(pb)[0] is arm and paths(pb)[2] == 'Hand "L"'
    assert paths(ob) == (ob, "", "Object Transforms")


def test_editability_of_local_and_linked_data(kit, tmp_path):
    ob = kit.empty("Shared")
    kit.key(ob, [1, 5], location=[(0, 0, 0), (1, 1, 1)])
    assert editability_error(ob, "Shared", ob.animation_data.action) is None
    check_editable(ob, "Shared", ob.animation_data.action)          # does not raise
    path = str(tmp_path / "lib.blend")
    bpy.data.libraries.write(path, {ob})
    bpy.ops.wm.read_factory_settings(use_empty=True)
    with bpy.data.libraries.load(path, link=True) as (_, dst):
        dst.objects = ["Shared"]
    linked = bpy.data.objects["Shared"]
    err = editability_error(linked, "Shared")
    assert err.reason == "linked" and err.label == "Shared"
    assert "lib.blend" in err.message
    with pytest.raises(ChannelError, match="^Shared: is linked from the library"):
        check_editable(linked, "Shared")


@pytest.mark.parametrize("seed", range(6))
def test_first_problem_is_each_runs_first_flag(seed):
    """Against a loop over the runs (empty runs, runs without flags, one long run)."""
    rng = np.random.default_rng(seed)
    lens = rng.integers(0, 6, rng.integers(1, 30))
    if seed == 0:
        lens = np.array([0, 0, 7, 0])
    mask = rng.random(int(lens.sum())) < (0.05, 0.3, 0.9)[seed % 3]
    got = first_problem(mask, lens)
    start = 0
    for b, n in enumerate(lens.tolist()):
        hits = np.flatnonzero(mask[start:start + n])
        assert got[b] == (hits[0] if hits.size else -1), (b, lens, mask)
        start += n
    assert (first_problem(np.zeros(0, bool), [0, 0]) == -1).all()
