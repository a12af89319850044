"""Fixtures for the Blender-layer tests: a clean scene and builders of keyed objects/armatures.

The builders use bpy directly (``keyframe_insert`` and the F-curve API of the running
version), never the add-on's channel code, so tests of that code compare it against
Blender's own data and evaluation.
"""

from __future__ import annotations

import math

import bpy
import numpy as np
import pytest

SLOTTED = bpy.app.version >= (4, 4, 0)


def rot_attr(mode: str) -> str:
    return {"QUATERNION": "rotation_quaternion",
            "AXIS_ANGLE": "rotation_axis_angle"}.get(mode, "rotation_euler")


class SceneKit:
    """Builds keyed objects and armatures, and reads back what Blender stores and plays."""

    def __init__(self, scene):
        self.scene = scene

    # ---------------------------------------------------------------- building
    def empty(self, name="Empty", mode="XYZ", location=(0.0, 0.0, 0.0)):
        ob = bpy.data.objects.new(name, None)
        self.scene.collection.objects.link(ob)
        ob.rotation_mode = mode
        ob.location = location
        return ob

    def armature(self, name="Rig", bones=("Root", "Arm", 'Hand "L"')):
        data = bpy.data.armatures.new(name + "Data")
        ob = bpy.data.objects.new(name, data)
        self.scene.collection.objects.link(ob)
        for o in bpy.context.view_layer.objects:
            o.select_set(False)
        ob.select_set(True)
        bpy.context.view_layer.objects.active = ob
        bpy.ops.object.mode_set(mode="EDIT")
        parent = None
        for i, b in enumerate(bones):
            eb = data.edit_bones.new(b)
            eb.head = (0.0, float(i), 0.0)
            eb.tail = (0.0, float(i) + 1.0, 0.0)
            eb.parent = parent
            parent = eb
        bpy.ops.object.mode_set(mode="POSE")
        return ob

    @staticmethod
    def select_bones(arm, names):
        for pb in arm.pose.bones:
            state = pb.name in names
            if hasattr(pb, "select"):      # 5.0: selection on the pose bone
                pb.select = state
            else:                          # 4.x: on the bone
                pb.bone.select = state

    @staticmethod
    def key(item, frames, *, location=None, rotation=None, scale=None, interpolation=None):
        """Key channels of ``item`` at ``frames``: per-frame values (None: not keyed).

        ``location`` etc. may also be a dict {component: values} to key single components.
        """
        attr = rot_attr(item.rotation_mode)
        for name, vals in (("location", location), (attr, rotation), ("scale", scale)):
            if vals is None:
                continue
            if isinstance(vals, dict):
                for comp, series in vals.items():
                    for f, v in zip(frames, series, strict=True):
                        getattr(item, name)[comp] = v
                        item.keyframe_insert(name, index=comp, frame=f)
            else:
                for f, v in zip(frames, vals, strict=True):
                    setattr(item, name, v)
                    item.keyframe_insert(name, frame=f)
        if interpolation is not None:
            for fc in SceneKit.curves(item):
                for k in fc.keyframe_points:
                    k.interpolation = interpolation

    # ---------------------------------------------------------------- F-curves
    @staticmethod
    def all_fcurves(id_data):
        """Every F-curve of the ID's assigned action (its slot's channelbag on 4.4+)."""
        ad = id_data.animation_data
        if ad is None or ad.action is None:
            return []
        if not SLOTTED:
            return list(ad.action.fcurves)
        if ad.action_slot is None:
            return []
        out = []
        for layer in ad.action.layers:
            for strip in layer.strips:
                bag = strip.channelbag(ad.action_slot)
                if bag is not None:
                    out.extend(bag.fcurves)
        return out

    @staticmethod
    def prefix(item):
        if isinstance(item, bpy.types.PoseBone):
            return f'pose.bones["{bpy.utils.escape_identifier(item.name)}"].'
        return ""

    @staticmethod
    def curves(item):
        """The item's own F-curves (for a pose bone: those of its data paths)."""
        p = SceneKit.prefix(item)
        return [fc for fc in SceneKit.all_fcurves(item.id_data)
                if fc.data_path.startswith(p) and (p or not fc.data_path.startswith("pose."))]

    @staticmethod
    def fcurve(item, attr, index):
        path = SceneKit.prefix(item) + attr
        for fc in SceneKit.all_fcurves(item.id_data):
            if fc.data_path == path and fc.array_index == index:
                return fc
        return None

    @staticmethod
    def coords(fc):
        co = np.empty(2 * len(fc.keyframe_points))
        fc.keyframe_points.foreach_get("co", co)
        return co.reshape(-1, 2)

    @staticmethod
    def snapshot(id_data):
        """Everything about the ID's animation that must not change: {(path, index): data}."""
        snap = {}
        for fc in SceneKit.all_fcurves(id_data):
            kp = fc.keyframe_points
            hl = np.empty(2 * len(kp))
            kp.foreach_get("handle_left", hl)
            ipo = np.empty(len(kp), dtype=np.int32)
            kp.foreach_get("interpolation", ipo)
            # repr: NaN compares equal to NaN as text.
            snap[(fc.data_path, fc.array_index)] = repr((
                SceneKit.coords(fc).tolist(), hl.tolist(), ipo.tolist(),
                [m.type for m in fc.modifiers], fc.mute))
        ad = id_data.animation_data
        snap["action"] = None if ad is None or ad.action is None else ad.action.name
        snap["actions"] = sorted(a.name for a in bpy.data.actions)
        return snap

    @staticmethod
    def add_cycles(item):
        for fc in SceneKit.curves(item):
            fc.modifiers.new("CYCLES")

    # ---------------------------------------------------------------- evaluation
    def played(self, item, times):
        """What Blender plays at ``times`` (fractional frames allowed).

        Returns (rigid poses (n, 4, 4), scales (n, 3)) from ``matrix_basis`` after
        ``scene.frame_set``: Blender's own evaluation of the F-curves.
        """
        poses, scales = [], []
        for t in times:
            f = math.floor(t)
            self.scene.frame_set(int(f), subframe=float(t - f))
            m = np.array(item.matrix_basis)
            s = np.linalg.norm(m[:3, :3], axis=0)
            p = np.eye(4)
            p[:3, :3] = m[:3, :3] / s
            p[:3, 3] = m[:3, 3]
            poses.append(p)
            scales.append(s)
        return np.array(poses), np.array(scales)


@pytest.fixture
def clean_scene():
    """An empty scene from factory settings (nothing left from other tests)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy.context.scene


@pytest.fixture
def kit(clean_scene):
    return SceneKit(clean_scene)
