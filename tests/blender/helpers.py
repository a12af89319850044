"""The Blender tests' one scene kit: building keyed scenes, reading F-curves, snapshots,
Blender's own evaluation, and the independent oracles.

Everything here uses bpy and mathutils directly (never the add-on's channel code), so the
tests compare the add-on against Blender's own data and evaluation; the subdivision oracles
are those of ``tests/oracles.py`` (scipy's expm/logm). Test files use the functions as
``helpers.name``; the ``kit`` fixture of ``conftest.py`` is a thin object over the same
functions.
"""

from __future__ import annotations

import atexit
import json
import math
import os
import subprocess
import sys
from fractions import Fraction
from pathlib import Path
from types import SimpleNamespace

import bpy
import numpy as np
from mathutils import Euler, Matrix, Quaternion, Vector

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tests"))  # the shared oracles (also in a bare subprocess)
import oracles  # noqa: E402

EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
ROTATION_MODES = ("QUATERNION", "AXIS_ANGLE", *EULER_ORDERS)
ROT_PATH = {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}
SLOTTED = bpy.app.version >= (4, 4, 0)  # slotted actions: F-curves in channelbags


# ------------------------------------------------------------------------- registration
_registered_here = []


def ensure_registered():
    """Register the add-on's classes once per process; unregistered again at exit.

    (The bpy 4.2 module crashes while the interpreter shuts down when Python-defined
    operators or panels are still registered, so they are removed before that.)
    """
    if getattr(bpy.types, "ANIM_OT_liesub_subdivide", None) is None:
        import liesub_addon

        liesub_addon.register()
        if not _registered_here:
            atexit.register(_unregister_at_exit)
        _registered_here.append(liesub_addon)


def _unregister_at_exit():
    if _registered_here and getattr(bpy.types, "ANIM_OT_liesub_subdivide", None) is not None:
        try:
            _registered_here[-1].unregister()
        except Exception:  # noqa: BLE001 - best effort at interpreter exit
            pass


def reset_scene():
    """An empty scene (factory settings) with the add-on registered."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    ensure_registered()
    return bpy.context.scene


def operators_module():
    return sys.modules[bpy.types.ANIM_OT_liesub_subdivide.__module__]


def last_run():
    return operators_module().LAST_RUN


# ------------------------------------------------------------------------- F-curves
def action_fcurves(action, id_data=None):
    """F-curves of an action. Slotted actions (4.4+): those of ``id_data``'s slot (none when
    it has no slot), or of every slot without ``id_data``."""
    if action is None:
        return []
    layers = getattr(action, "layers", None)
    if layers is None or (len(layers) == 0 and hasattr(action, "fcurves")):
        return list(action.fcurves)
    slot = None
    if id_data is not None:
        anim = id_data.animation_data
        slot = None if anim is None else getattr(anim, "action_slot", None)
        if slot is None:
            return []
    curves = []
    for layer in layers:
        for strip in layer.strips:
            for bag in strip.channelbags:
                if slot is None or bag.slot == slot:
                    curves.extend(bag.fcurves)
    return curves


def id_fcurves(id_data):
    """Every F-curve that the ID plays from its assigned action (and slot)."""
    anim = id_data.animation_data
    if anim is None or anim.action is None:
        return []
    return action_fcurves(anim.action, id_data)


all_fcurves = id_fcurves


def rot_path(mode: str) -> str:
    return ROT_PATH.get(mode, "rotation_euler")


rot_attr = rot_path


def prefix(item) -> str:
    """The data-path prefix of an item's channels (a pose bone's: ``pose.bones["name"].``)."""
    if isinstance(item, bpy.types.PoseBone):
        return f'pose.bones["{bpy.utils.escape_identifier(item.name)}"].'
    return ""


def owner(item):
    return item.id_data


def fcurve(id_data, data_path, index):
    for fc in id_fcurves(id_data):
        if fc.data_path == data_path and fc.array_index == index:
            return fc
    return None


def item_fcurve(item, attr, index):
    """The F-curve of ``item.attr[index]`` (object or pose bone), or None."""
    return fcurve(item.id_data, prefix(item) + attr, index)


def curves(item):
    """The item's own F-curves (for a pose bone: those of its data paths; for an object:
    not its bones')."""
    p = prefix(item)
    return [fc for fc in id_fcurves(item.id_data)
            if fc.data_path.startswith(p) and (p or not fc.data_path.startswith("pose."))]


def key_coords(fc) -> np.ndarray:
    co = np.zeros(2 * len(fc.keyframe_points), dtype=np.float64)
    fc.keyframe_points.foreach_get("co", co)
    return co.reshape(-1, 2)


def add_cycles(item):
    for fc in curves(item):
        fc.modifiers.new("CYCLES")


def curve_state(fc):
    """Everything about an F-curve that the add-on could change."""
    n = len(fc.keyframe_points)
    arrays = {}
    for attr in ("co", "handle_left", "handle_right"):
        a = np.zeros(2 * n)
        fc.keyframe_points.foreach_get(attr, a)
        arrays[attr] = [repr(x) for x in a.tolist()]  # repr: NaN compares equal
    return (arrays, [k.interpolation for k in fc.keyframe_points],
            [m.type for m in fc.modifiers], fc.mute)


def snapshot_curves(curves):
    """:func:`curve_state` of a set of F-curves: ``{(data path, index): state}``."""
    return {(fc.data_path, fc.array_index): curve_state(fc) for fc in curves}


def snapshot(id_data):
    """The ID's F-curves, its action and the number of actions."""
    anim = id_data.animation_data
    return {
        "action": None if anim is None or anim.action is None else anim.action.name,
        "curves": snapshot_curves(id_fcurves(id_data)),
        "n_actions": len(bpy.data.actions),
    }


def flat_snapshot(id_data):
    """The same as :func:`snapshot` in one level: ``{(path, index): state}`` for the curves,
    ``"action"`` and ``"actions"`` (the sorted names of all actions)."""
    snap = snapshot_curves(id_fcurves(id_data))
    anim = id_data.animation_data
    snap["action"] = None if anim is None or anim.action is None else anim.action.name
    snap["actions"] = sorted(a.name for a in bpy.data.actions)
    return snap


# ------------------------------------------------------------------------- building
def rotation_value(R: Matrix, mode: str, previous=None):
    """A rotation matrix in the channel representation of ``mode`` (mathutils)."""
    if mode == "QUATERNION":
        q = R.to_quaternion()
        if previous is not None and Quaternion(previous).dot(q) < 0:
            q.negate()
        return tuple(q)
    if mode == "AXIS_ANGLE":
        axis, angle = R.to_quaternion().to_axis_angle()
        return (angle, *axis)
    if previous is not None:
        return tuple(R.to_euler(mode, Euler(previous, mode)))
    return tuple(R.to_euler(mode))


def insert_keys(item, frames, *, location=None, rotation=None, scale=None, interpolation=None):
    """Key channels of ``item`` (object or pose bone) at ``frames``: per-frame values (None:
    not keyed), ``rotation`` in the representation of the item's rotation mode.

    ``location`` etc. may also be a dict {component: values} to key single components.
    ``interpolation`` is then set on every key of the item's own F-curves.
    """
    for name, vals in (("location", location), (rot_path(item.rotation_mode), rotation),
                       ("scale", scale)):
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
        for fc in curves(item):
            for k in fc.keyframe_points:
                k.interpolation = interpolation


def new_object(name="Empty", mode="XYZ", location=(0.0, 0.0, 0.0), scene=None):
    """An empty linked to ``scene`` (default: the context's)."""
    obj = bpy.data.objects.new(name, None)
    (scene or bpy.context.scene).collection.objects.link(obj)
    obj.rotation_mode = mode
    obj.location = location
    return obj


def select_objects(objs, active=None):
    view_layer = bpy.context.view_layer
    for o in view_layer.objects:
        o.select_set(False)
    for o in objs:
        o.select_set(True)
    view_layer.objects.active = active or (objs[0] if objs else None)


def new_armature(name, bone_names, axis=2, scene=None):
    """An armature of a chain of bones, each one unit along ``axis`` (0, 1, 2: x, y, z)
    from the last; selected, active and in Pose Mode."""
    arm_data = bpy.data.armatures.new(name + "Data")
    arm = bpy.data.objects.new(name, arm_data)
    (scene or bpy.context.scene).collection.objects.link(arm)
    select_objects([arm], arm)
    bpy.ops.object.mode_set(mode="EDIT")
    parent = None
    for i, bone_name in enumerate(bone_names):
        eb = arm_data.edit_bones.new(bone_name)
        head = [0.0, 0.0, 0.0]
        head[axis] = float(i)
        eb.head = head
        head[axis] += 1.0
        eb.tail = head
        eb.parent = parent
        parent = eb
    bpy.ops.object.mode_set(mode="POSE")
    return arm


def set_bone_select(pbone, state):
    if hasattr(pbone, "select"):  # 5.0: selection on the pose bone
        pbone.select = state
    else:                         # 4.x: on the bone
        pbone.bone.select = state


def select_bones(arm, names, make_active=True):
    """Select exactly the pose bones ``names``; the first becomes the active bone."""
    for pb in arm.pose.bones:
        set_bone_select(pb, pb.name in names)
    if make_active:
        arm.data.bones.active = arm.data.bones[names[0]]


# ------------------------------------------------------------------------- evaluation
def channel_values(item, attr, frames, size):
    """Evaluate the F-curves of ``item.attr`` at ``frames`` (static value where unkeyed)."""
    id_data = owner(item)
    static = np.array(getattr(item, attr), dtype=np.float64)
    out = np.tile(static, (len(frames), 1))
    for j in range(size):
        fc = fcurve(id_data, prefix(item) + attr, j)
        if fc is not None:
            out[:, j] = [fc.evaluate(float(f)) for f in frames]
    return out


def rotation_matrices(values, mode):
    """Rotation matrices (n, 3, 3) of channel values in ``mode`` (mathutils, normalized)."""
    mats = []
    for v in values:
        if mode == "QUATERNION":
            R = Quaternion(v).normalized().to_matrix()
        elif mode == "AXIS_ANGLE":
            R = Matrix.Rotation(v[0], 3, Vector(v[1:]).normalized())
        else:
            R = Euler(v, mode).to_matrix()
        mats.append(np.array(R))
    return np.array(mats)


def evaluated_poses(item, frames):
    """``(poses (n, 4, 4) rigid, scales (n, 3))`` of the item's channels at ``frames``."""
    mode = item.rotation_mode
    size = 4 if mode in ("QUATERNION", "AXIS_ANGLE") else 3
    loc = channel_values(item, "location", frames, 3)
    rot = channel_values(item, rot_path(mode), frames, size)
    scl = channel_values(item, "scale", frames, 3)
    poses = np.tile(np.eye(4), (len(frames), 1, 1))
    poses[:, :3, :3] = rotation_matrices(rot, mode)
    poses[:, :3, 3] = loc
    return poses, scl


def key_frames(item):
    """Sorted union of the key frames of the item's transform channels."""
    frames = set()
    for fc in id_fcurves(owner(item)):
        path = fc.data_path[len(prefix(item)):] if fc.data_path.startswith(prefix(item)) else None
        if path in ("location", "scale", rot_path(item.rotation_mode)):
            frames.update(key_coords(fc)[:, 0].tolist())
    return np.array(sorted(frames))


def world_matrices(ob, frames, scene=None):
    """``matrix_world`` (n, 4, 4) that Blender plays at the whole ``frames``."""
    scene = scene or bpy.context.scene
    out = []
    for f in frames:
        scene.frame_set(int(f))
        out.append(np.array(ob.matrix_world))
    return np.array(out)


def played(item, times, scene=None):
    """What Blender plays at ``times`` (fractional frames allowed).

    Returns (rigid poses (n, 4, 4), scales (n, 3)) from ``matrix_basis`` after
    ``scene.frame_set``: Blender's own evaluation of the F-curves.
    """
    scene = scene or bpy.context.scene
    poses, scales = [], []
    for t in times:
        f = math.floor(t)
        scene.frame_set(int(f), subframe=float(t - f))
        m = np.array(item.matrix_basis)
        s = np.linalg.norm(m[:3, :3], axis=0)
        p = np.eye(4)
        p[:3, :3] = m[:3, :3] / s
        p[:3, 3] = m[:3, 3]
        poses.append(p)
        scales.append(s)
    return np.array(poses), np.array(scales)


# ------------------------------------------------------------------------- oracles
# The subdivision oracles of tests/oracles.py, with the Blender tests' arguments: a scheme
# name (and the four-point tension w), the group from the shape of the points.
def _scheme(name, w):
    return oracles.four_point_mask(w) if name == "four_point" else name


def oracle(P, name, rounds, closed=False, w=Fraction(1, 16)):
    """``rounds`` rounds of the log-exp scheme T (3.6)-(3.7) with scipy's expm/logm: in SE(3)
    for (n, 4, 4) poses, SO(3) for (n, 3, 3) rotations."""
    P = np.asarray(P, dtype=np.float64)
    group = "SO3" if P.shape[1:] == (3, 3) else "SE3"
    return oracles.subdivide(P, _scheme(name, w), rounds, group, closed)


def oracle_round(P, name, closed, w=Fraction(1, 16)):
    return oracle(P, name, 1, closed, w)


def oracle_linear(X, name, rounds, closed=False, closing=None, w=Fraction(1, 16)):
    """The linear scheme S on points ``X (n, ...)``; see :func:`oracles.linear_subdivide`."""
    return oracles.linear_subdivide(X, _scheme(name, w), rounds, closed, closing)


def linear_times(t, name, rounds, closed=False, period=None, w=Fraction(1, 16)):
    """Key times refined by the linear rule (closed: the closing key one period on)."""
    return oracles.linear_times(t, _scheme(name, w), rounds, closed, period)


def random_rotations(rng, n, max_step=0.6):
    """n rotation matrices, consecutive ones less than ``max_step`` radians apart."""
    R = [Matrix.Rotation(float(rng.uniform(-1, 1)), 3, "X")]
    for _ in range(n - 1):
        axis = Vector(rng.normal(size=3)).normalized()
        R.append(R[-1] @ Matrix.Rotation(float(rng.uniform(0.1, max_step)), 3, axis))
    return R


def rigid(R, t):
    M = np.eye(4)
    M[:3, :3] = np.array(R)
    M[:3, 3] = t
    return M


# ------------------------------------------------------------------------- subprocess
def run_python(code_or_args, *, env=None, cwd=REPO, module=False):
    """Run the venv's python (this interpreter) in a subprocess; returns CompletedProcess."""
    args = [sys.executable, *code_or_args] if module else [sys.executable, "-c", code_or_args]
    full_env = dict(os.environ)
    full_env["PYTHONPATH"] = str(REPO) + os.pathsep + full_env.get("PYTHONPATH", "")
    if env:
        full_env.update(env)
    return subprocess.run(args, cwd=cwd, env=full_env, capture_output=True, text=True)


DUMP_KEYS = r"""
import json, os, sys
import bpy
bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
sys.path.insert(0, sys.argv[2])
from helpers import id_fcurves, key_coords
out = {}
for obj in bpy.data.objects:
    out[obj.name] = {f"{fc.data_path}[{fc.array_index}]": key_coords(fc).tolist()
                     for fc in id_fcurves(obj)}
out["__actions__"] = {a.name: a.use_fake_user for a in bpy.data.actions}
sys.stdout.write("JSON" + json.dumps(out) + "\n")
sys.stdout.flush()
os._exit(0)
"""


def dump_keys(blend_path):
    """Key coordinates of every object's F-curves in a .blend, read in a fresh process."""
    proc = subprocess.run(
        [sys.executable, "-c", DUMP_KEYS, str(blend_path), str(Path(__file__).parent)],
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("JSON")]
    assert lines, f"reading {blend_path} failed: {proc.stderr[-2000:]}"
    return json.loads(lines[-1][4:])


def deg(x):
    return math.radians(x)


# ----------------------------------------------------------------------------- panels
def draw_panels(context=None):
    """A :class:`FakeLayout` with what the sidebar shows, in Blender's order: the LieSub
    panel, then its sub-panels (Fit Dense Keys)."""
    import types

    ui = sys.modules["liesub_addon.blender.ui.panels"]
    layout = FakeLayout()
    for panel in ui.classes:  # the panels, parent first
        panel.draw(types.SimpleNamespace(layout=layout), context or bpy.context)
    return layout


class FakeLayout:
    """Records what a draw function puts in a layout: ``log`` holds ``("prop", name,
    text)``, ``("operator", idname, text)``, ``("label", text, icon)``, ... in order."""

    def __init__(self, log=None):
        self.log = [] if log is None else log

    def _sub(self, *args, **kw):
        return FakeLayout(self.log)

    column = row = box = split = _sub

    def panel(self, idname, default_closed=False):
        """A layout panel: its header and its body (drawn open)."""
        self.log.append(("panel", idname, default_closed))
        return FakeLayout(self.log), FakeLayout(self.log)

    def prop(self, data, name, **kw):
        self.log.append(("prop", name, kw.get("text")))

    def operator(self, idname, **kw):
        self.log.append(("operator", idname, kw.get("text")))
        return SimpleNamespace()

    def label(self, **kw):
        self.log.append(("label", kw.get("text"), kw.get("icon")))

    def separator(self, **kw):
        self.log.append(("separator",))

    def menu(self, name, **kw):
        self.log.append(("menu", name))

    def props(self) -> list[str]:
        """The names of the properties drawn, in order."""
        return [entry[1] for entry in self.log if entry[0] == "prop"]
