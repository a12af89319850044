"""Fixtures for the Blender-layer tests: a clean scene and ``kit``, a thin object over the
scene kit in ``helpers.py`` (building keyed objects and armatures with bpy directly, and
reading back what Blender stores and plays)."""

from __future__ import annotations

import bpy
import helpers as h
import pytest
from helpers import SLOTTED, rot_attr  # noqa: F401  (names tests have taken from here)


class SceneKit:
    """The scene kit of ``helpers.py`` bound to one scene, under the names the tests use."""

    def __init__(self, scene):
        self.scene = scene

    def empty(self, name="Empty", mode="XYZ", location=(0.0, 0.0, 0.0)):
        return h.new_object(name, mode, location, scene=self.scene)

    def armature(self, name="Rig", bones=("Root", "Arm", 'Hand "L"')):
        return h.new_armature(name, bones, axis=1, scene=self.scene)

    @staticmethod
    def select_bones(arm, names):
        h.select_bones(arm, names, make_active=False)

    key = staticmethod(h.insert_keys)
    all_fcurves = staticmethod(h.id_fcurves)
    prefix = staticmethod(h.prefix)
    curves = staticmethod(h.curves)
    fcurve = staticmethod(h.item_fcurve)
    coords = staticmethod(h.key_coords)
    snapshot = staticmethod(h.flat_snapshot)
    add_cycles = staticmethod(h.add_cycles)

    def played(self, item, times):
        return h.played(item, times, self.scene)


@pytest.fixture
def clean_scene():
    """An empty scene from factory settings (nothing left from other tests)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy.context.scene


@pytest.fixture
def kit(clean_scene):
    return SceneKit(clean_scene)
