"""Scene building, F-curve snapshots and independent oracles for the operator tests.

Everything here uses bpy, mathutils and scipy directly (not the add-on's channel code), so
the tests compare the add-on against Blender's own evaluation and an independent expm/logm
computation.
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

import bpy
import numpy as np
from mathutils import Euler, Matrix, Quaternion, Vector
from scipy.linalg import expm, logm

REPO = Path(__file__).resolve().parents[2]
EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
ROTATION_MODES = ("QUATERNION", "AXIS_ANGLE", *EULER_ORDERS)
ROT_PATH = {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}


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
    """F-curves of an action: its slot for ``id_data`` on slotted actions (4.4+), else all."""
    if action is None:
        return []
    layers = getattr(action, "layers", None)
    if layers is None or (len(layers) == 0 and hasattr(action, "fcurves")):
        return list(action.fcurves)
    curves = []
    slot = None
    if id_data is not None and id_data.animation_data is not None:
        slot = getattr(id_data.animation_data, "action_slot", None)
    for layer in layers:
        for strip in layer.strips:
            for bag in strip.channelbags:
                if slot is None or bag.slot == slot:
                    curves.extend(bag.fcurves)
    return curves


def id_fcurves(id_data):
    anim = id_data.animation_data
    if anim is None or anim.action is None:
        return []
    return action_fcurves(anim.action, id_data)


def fcurve(id_data, data_path, index):
    for fc in id_fcurves(id_data):
        if fc.data_path == data_path and fc.array_index == index:
            return fc
    return None


def key_coords(fc) -> np.ndarray:
    co = np.zeros(2 * len(fc.keyframe_points), dtype=np.float64)
    fc.keyframe_points.foreach_get("co", co)
    return co.reshape(-1, 2)


def snapshot_curves(curves):
    """Everything about a set of F-curves that the add-on could change."""
    snap = {}
    for fc in curves:
        n = len(fc.keyframe_points)
        arrays = {}
        for attr in ("co", "handle_left", "handle_right"):
            a = np.zeros(2 * n)
            fc.keyframe_points.foreach_get(attr, a)
            arrays[attr] = [repr(x) for x in a.tolist()]  # repr: NaN compares equal
        snap[(fc.data_path, fc.array_index)] = (
            arrays,
            [k.interpolation for k in fc.keyframe_points],
            [m.type for m in fc.modifiers],
        )
    return snap


def snapshot(id_data):
    anim = id_data.animation_data
    return {
        "action": None if anim is None or anim.action is None else anim.action.name,
        "curves": snapshot_curves(id_fcurves(id_data)),
        "n_actions": len(bpy.data.actions),
    }


def rot_path(mode: str) -> str:
    return ROT_PATH.get(mode, "rotation_euler")


def prefix(item) -> str:
    return f'pose.bones["{item.name}"].' if isinstance(item, bpy.types.PoseBone) else ""


def owner(item):
    return item.id_data


# ------------------------------------------------------------------------- keys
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
    """Key ``item`` (object or pose bone) at ``frames`` with per-frame channel values.

    ``rotation`` values are given in the item's rotation mode's representation.
    """
    path = rot_path(item.rotation_mode)
    for i, frame in enumerate(frames):
        if location is not None:
            item.location = location[i]
            item.keyframe_insert("location", frame=frame)
        if rotation is not None:
            setattr(item, path, rotation[i])
            item.keyframe_insert(path, frame=frame)
        if scale is not None:
            item.scale = scale[i]
            item.keyframe_insert("scale", frame=frame)
    if interpolation is not None:
        for fc in id_fcurves(owner(item)):
            if fc.data_path.startswith(prefix(item)):
                for k in fc.keyframe_points:
                    k.interpolation = interpolation


def new_object(name, mode="XYZ", location=(0.0, 0.0, 0.0)):
    obj = bpy.data.objects.new(name, None)
    bpy.context.scene.collection.objects.link(obj)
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


def new_armature(name, bone_names):
    arm_data = bpy.data.armatures.new(name + "Data")
    arm = bpy.data.objects.new(name, arm_data)
    bpy.context.scene.collection.objects.link(arm)
    select_objects([arm], arm)
    bpy.ops.object.mode_set(mode="EDIT")
    parent = None
    for i, bone_name in enumerate(bone_names):
        eb = arm_data.edit_bones.new(bone_name)
        eb.head = (0.0, 0.0, float(i))
        eb.tail = (0.0, 0.0, float(i) + 1.0)
        if parent is not None:
            eb.parent = parent
        parent = eb
    bpy.ops.object.mode_set(mode="POSE")
    return arm


def set_bone_select(pbone, state):
    if hasattr(pbone, "select"):
        pbone.select = state
    else:
        pbone.bone.select = state


def select_bones(arm, names):
    for pb in arm.pose.bones:
        set_bone_select(pb, pb.name in names)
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


# ------------------------------------------------------------------------- oracles
# Difference-form rows of the schemes (paper (3.3)-(3.4), shared/schemes.md), written out
# here by hand: {offset k: coefficient of v_{i+k}} for the even and the odd new points.
def rows(name, w=Fraction(1, 16)):
    if name == "cubic_bspline":
        return {-1: -Fraction(1, 8), 0: Fraction(1, 8)}, {0: Fraction(1, 2)}
    if name == "four_point":
        return {}, {-1: w, 0: Fraction(1, 2), 1: -w}
    raise ValueError(name)


def _log(M):
    L = logm(M)
    return np.real(L)


def oracle_round(P, name, closed, w=Fraction(1, 16)):
    """One round of the log-exp scheme T (3.6)-(3.7) with scipy's expm/logm (primal schemes).

    Open: the differences are extended by mirror reflection (v_{-j} = v_{j-1}); the output
    has 2n-1 points. Closed: periodic; 2n points.
    """
    n = len(P)
    m = n if closed else n - 1
    V = [_log(np.linalg.inv(P[i]) @ P[(i + 1) % n]) for i in range(m)]

    def v(k):
        if closed:
            return V[k % n]
        if k < 0:
            return V[-k - 1]
        if k > m - 1:
            return V[2 * m - 1 - k]
        return V[k]

    even, odd = rows(name, w)
    out = []
    for i in range(n):
        out.append(P[i] @ expm(sum((float(c) * v(i + k) for k, c in even.items()),
                                   np.zeros_like(P[0]))))
        if closed or i < n - 1:
            out.append(P[i] @ expm(sum((float(c) * v(i + k) for k, c in odd.items()),
                                       np.zeros_like(P[0]))))
    return np.array(out)


def oracle(P, name, rounds, closed=False, w=Fraction(1, 16)):
    for _ in range(rounds):
        P = oracle_round(np.asarray(P, dtype=np.float64), name, closed, w)
    return P


def oracle_linear(X, name, rounds, closed=False, closing=None, w=Fraction(1, 16)):
    """The linear scheme S on points ``X (n, ...)`` in difference form (3.3)-(3.4).

    Open: mirror-extended differences; closed: periodic, the difference after the last point
    reaching ``closing`` (default: back to the first point).
    """
    X = np.asarray(X, dtype=np.float64)
    for _ in range(rounds):
        n = len(X)
        if closed:
            end = X[0] if closing is None else closing
            steps = np.diff(np.concatenate((X, np.asarray(end)[None])), axis=0)
        else:
            steps = np.diff(X, axis=0)
        m = len(steps)

        def d(k, steps=steps, m=m):
            if closed:
                return steps[k % m]
            if k < 0:
                return steps[-k - 1]
            if k > m - 1:
                return steps[2 * m - 1 - k]
            return steps[k]

        even, odd = rows(name, w)
        new = []
        for i in range(n):
            new.append(X[i] + sum((float(c) * d(i + k) for k, c in even.items()),
                                  np.zeros_like(X[0])))
            if closed or i < n - 1:
                new.append(X[i] + sum((float(c) * d(i + k) for k, c in odd.items()),
                                      np.zeros_like(X[0])))
        if closed and closing is not None:
            closing = new[0] + (closing - X[0])
        X = np.array(new)
    return X


def linear_times(t, name, rounds, closed=False, period=None, w=Fraction(1, 16)):
    """Key times refined by the linear rule (closed: the closing key one period on)."""
    t = np.asarray(t, dtype=np.float64)
    closing = t[0] + period if closed else None
    return oracle_linear(t, name, rounds, closed, closing, w)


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
