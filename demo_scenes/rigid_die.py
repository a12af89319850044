"""A die thrown onto a table, simulated by Blender's rigid-body world: one pose per frame.

Shared by the demo scene ``fit_die.py`` and ``bench/fit.py``. :func:`throw` builds a passive
table and an active cube in the current scene, throws the cube the usual way (its rigid body
is *animated* for the first frames, keyed along a straight line and a constant turn, and
dynamic from ``RELEASE`` on, so it leaves with that velocity), steps the simulation frame by
frame from the first frame and returns the cube's world matrices. Blender gives them in
single precision; they are made exactly rigid in float64 (through the unit quaternion).

Imports ``bpy`` only (not the scenes' ``common``), so that the bench can import it too.
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np

from liesub_addon.core.conversions import compose_rigid, matrix_to_quaternion, quaternion_to_matrix

#: Last frame of the keyed (animated) throw; the die is dynamic from the next frame on.
RELEASE = 4


@dataclass(slots=True)
class Throw:
    """What :func:`throw` simulated: ``frames (n,)``, rigid ``poses (n, 4, 4)`` (float64),
    the die's edge ``size`` (metres), the scene objects ``die`` and ``table``."""

    frames: np.ndarray
    poses: np.ndarray
    size: float
    die: object
    table: object


def rigid_poses(matrices) -> np.ndarray:
    """World matrices (n, 4, 4), possibly single precision, as exactly rigid float64 poses:
    the rotation through its unit quaternion, the translation as it is."""
    M = np.asarray(matrices, dtype=np.float64)
    return compose_rigid(M[:, :3, 3], quaternion_to_matrix(matrix_to_quaternion(M[:, :3, :3])))


def throw(scene=None, *, frames: int = 250, size: float = 0.3, height: float = 0.8,
          velocity=(1.68, 0.6, 2.88), spin=(5.28, 3.12, 1.44), restitution: float = 0.8,
          friction: float = 0.4) -> Throw:
    """Throw a die of edge ``size`` from ``height`` with ``velocity`` (m/s) and ``spin``
    (Euler XYZ rates, rad/s) onto a table at z = 0 and simulate ``frames`` frames.

    The scene's frame range becomes 1 .. ``frames``; the rigid-body world (added when the
    scene has none) caches that range. The die keeps its keyed throw (location, Euler
    rotation and the animated flag), which the simulation overrides from ``RELEASE`` + 1.
    """
    scene = bpy.context.scene if scene is None else scene
    fps = scene.render.fps / scene.render.fps_base
    scene.frame_start, scene.frame_end = 1, int(frames)
    if scene.rigidbody_world is None:
        with bpy.context.temp_override(scene=scene):
            bpy.ops.rigidbody.world_add()
    world = scene.rigidbody_world
    world.point_cache.frame_start, world.point_cache.frame_end = 1, int(frames)
    world.collection = world.collection or bpy.data.collections.new("RigidBodyWorld")

    def body(name, mesh, kind):
        obj = bpy.data.objects.new(name, mesh)
        scene.collection.objects.link(obj)
        world.collection.objects.link(obj)
        obj.rigid_body.type = kind
        obj.rigid_body.collision_shape = "BOX"
        obj.rigid_body.restitution = restitution
        obj.rigid_body.friction = friction
        return obj

    table = body("Table", _box_mesh("Table", (12.0, 12.0, 0.2)), "PASSIVE")
    table.location.z = -0.1  # a box shape is centred on its object: the top face at z = 0
    die = body("Die", _box_mesh("Die", (size, size, size)), "ACTIVE")
    rb = die.rigid_body
    rb.mass = 0.05
    rb.use_deactivation = False  # it settles by itself; no sleeping threshold jumps
    die.rotation_mode = "XYZ"
    start = np.array([0.0, 0.0, height])
    per_frame_v, per_frame_w = np.asarray(velocity) / fps, np.asarray(spin) / fps
    for f in (1, RELEASE):
        die.location = start + per_frame_v * (f - 1)
        die.rotation_euler = per_frame_w * (f - 1)
        die.keyframe_insert("location", frame=f)
        die.keyframe_insert("rotation_euler", frame=f)
    rb.kinematic = True
    die.keyframe_insert("rigid_body.kinematic", frame=RELEASE)
    rb.kinematic = False
    die.keyframe_insert("rigid_body.kinematic", frame=RELEASE + 1)
    _linear_keys(die)
    mats = np.empty((int(frames), 4, 4))
    for i, f in enumerate(range(1, int(frames) + 1)):  # the cache fills frame by frame
        scene.frame_set(f)
        mats[i] = np.array(die.matrix_world)
    scene.frame_set(1)
    return Throw(np.arange(1, int(frames) + 1, dtype=np.float64), rigid_poses(mats),
                 float(size), die, table)


def _box_mesh(name: str, dims) -> bpy.types.Mesh:
    """An axis-aligned box centred at the origin."""
    hx, hy, hz = (0.5 * d for d in dims)
    verts = [(x, y, z) for x in (-hx, hx) for y in (-hy, hy) for z in (-hz, hz)]
    faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4),
             (1, 5, 7, 3)]
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], faces)
    mesh.update()
    return mesh


def _linear_keys(obj) -> None:
    """The keyed throw moves at constant velocity: linear interpolation on its F-curves."""
    from liesub_addon.blender import compat

    for fc in compat.item_fcurves(obj) or ():
        for kp in fc.keyframe_points:
            kp.interpolation = "LINEAR"
        fc.update()
