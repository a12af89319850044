"""Selection, labels, channel errors and editability (blender/items.py)."""

from __future__ import annotations

import bpy
import pytest

from liesub_addon.blender.items import item_label, selected_items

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
