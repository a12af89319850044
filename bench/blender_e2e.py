"""Section 3: the operator end to end in Blender (bpy module) against nla.bake and the floor.

Scene: N empties (N = 1, 10, 100, 1000), each with its own action, 8 keys on location,
rotation_euler (XYZ) and scale (9 F-curves, Blender's default Bezier keys) at frames
1, 9, ..., 57; and one armature with 200 bones, 8 quaternion keys per bone (10 F-curves per
bone). The rotation between consecutive keys stays well below pi, so no interval is sampled
for spins.

Compared, on the same keys, each producing the same dense keys (57 keys on every keyed
F-curve, one per frame 1..57, LINEAR):

- LieSub: ``bpy.ops.anim.liesub_subdivide(scheme='CUBIC_BSPLINE', rounds=3,
  keep_original=False)``. Key spacing 8 frames and 3 rounds put the refined keys on every
  frame (key_placement='SUBDIVISION' and 'FRAMES' give the same frames here).
- Blender: ``bpy.ops.nla.bake(frame_start=1, frame_end=57, step=1, only_selected=True,
  use_current_action=True, bake_types={'OBJECT'} or {'POSE'},
  channel_types={'LOCATION', 'ROTATION', 'SCALE'})``: the same frames, written into the same
  action (as the operator with keep_original=False does).
- Floor: for every keyed F-curve ``keyframe_points.clear(); add(57); foreach_set('co');
  foreach_set('interpolation'); fcurve.update()`` with the values already computed (the
  F-curves looked up beforehand): the bare cost of writing the keys.

The operator time is split into read / compute / write from inside one operator run, with
``refine.read_items`` (read), ``refine.plan_each`` (read + compute: spin differences and
the core refinement) and ``refine.write_plans`` (write) wrapped in timers for that run;
the rest of the operator's time (options, selection, report, Theorem 5 verdict) is "other".
Before every timed call the original 8 keys are put back (untimed). Min of k, interleaved.

Input row (the default ``rotation_path='AUTO'``): the operator on N objects whose quaternion
keys have sign flips (every other key's quaternion negated: the same poses) against N
objects with the same rotations keyed sign-continuous, and on N objects whose Euler keys
spin (z turning by 2 pi more per interval) against N objects with the same keys without
the turns; same key counts and channels, same options. Wanted: neither above 1.3x.

Input classes (one row each, default options: the control keys kept, the refined keys
written into a generated action): 100 objects with clean quaternion keys, the same with
sign flips, Euler spins of 3 whole turns between keys under ``rotation_path='KEYED'``,
mixed rotation modes, and one armature with 100 keyed bones x 200 quaternion keys (random
signs). Each against ``nla.bake`` of the same dense frames and the I/O floor (per F-curve
``foreach_get`` of its control keys, then the floor above), all in the same run; the
operator's time is split into read / compute / write / links (the control-pose model) /
other. Before every call the scene is put back to its control keys (untimed).

Run alone: ``.venv/bin/python bench/blender_e2e.py`` (wall time; ``LIESUB_BENCH_BLENDER_CLOCK=cpu``
for the process's CPU time, steadier on a loaded machine).
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common import QUICK, Section, interleaved, load, sig, table  # noqa: E402

OBJECT_COUNTS = (1, 10, 100) if QUICK else (1, 10, 100, 1000)
BONES = 50 if QUICK else 200
KEYS = 8
SPACING = 8  # frames between keys
ROUNDS = 3
FIRST = 1
DENSE = (KEYS - 1) * SPACING + 1  # keys per F-curve after 3 rounds: one per frame
REPEATS = {1: 7, 10: 7, 100: 5, 1000: 3}
if QUICK:
    REPEATS = {1: 3, 10: 3, 100: 2}
BONE_REPEATS = 2 if QUICK else 3
INPUT_OBJECTS = 20 if QUICK else 100
INPUT_REPEATS = 3 if QUICK else 5
INPUT_LIMIT = 1.3  # wanted: flips and spins cost at most this times the clean keys
MIXED_MODES = ("QUATERNION", "XYZ", "ZXY", "AXIS_ANGLE", "YZX")
CLASS_OBJECTS = 20 if QUICK else 100
CLASS_REPEATS = 2 if QUICK else 5
CLASS_BONES = 20 if QUICK else 100
CLASS_BONE_KEYS = 40 if QUICK else 200
CLASS_BONE_REPEATS = 2 if QUICK else 3
SPIN_TURNS = 3          # whole turns between keys for the Euler spins under KEYED
#: Wall time by default (what a user waits); ``LIESUB_BENCH_BLENDER_CLOCK=cpu``: the
#: process's CPU time (``time.process_time``), steadier on a loaded machine (Blender's key
#: I/O and LieSub's numpy run on one thread).
CLOCK = (time.process_time if os.environ.get("LIESUB_BENCH_BLENDER_CLOCK", "") == "cpu"
         else time.perf_counter)
WANT_BAKE = 5.0         # wanted: the operator this many times faster than nla.bake
WANT_FLOOR = 2.0        # wanted: the operator within this many times the I/O floor
WANT_READ = 2.0         # wanted: the dense read within this many times its foreach_get floor
CAPTURE_BONES = 23      # the dense read: a capture of this many bones ...
CAPTURE_FRAMES = 1064   # ... keyed on every one of this many frames
CAPTURE_REPEATS = 5 if QUICK else 15


# ------------------------------------------------------------------------ scene building
def _fcurves(id_data):
    from liesub_addon.blender import compat

    return list(compat.item_fcurves(id_data))


class Keys:
    """The original keys of a set of F-curves, to be put back before every timed call."""

    def __init__(self):
        self.entries = []  # (fcurve, co (2k,))

    def add(self, fc, times, values):
        co = np.empty((len(times), 2))
        co[:, 0], co[:, 1] = times, values
        self.entries.append((fc, co.ravel()))

    def restore(self):
        import bpy

        props = bpy.types.Keyframe.bl_rna.properties
        bez = props["interpolation"].enum_items["BEZIER"].value
        auto = props["handle_left_type"].enum_items["AUTO_CLAMPED"].value
        for fc, co in self.entries:
            kp = fc.keyframe_points
            k = len(co) // 2
            kp.clear()
            kp.add(k)
            kp.foreach_set("co", co)
            kp.foreach_set("interpolation", np.full(k, bez, dtype=np.uint8))
            kp.foreach_set("handle_left_type", np.full(k, auto, dtype=np.uint8))
            kp.foreach_set("handle_right_type", np.full(k, auto, dtype=np.uint8))
            fc.update()

    @property
    def fcurves(self):
        return [fc for fc, _ in self.entries]


def _walk(rng, n, scale):
    return np.cumsum(rng.normal(scale=scale, size=(n, 3)), axis=0)


def build_objects(n, seed=3):
    """n keyed empties; returns (objects, Keys)."""
    import bpy

    rng = np.random.default_rng(seed)
    scene = bpy.context.scene
    frames = FIRST + SPACING * np.arange(KEYS, dtype=np.float64)
    keys = Keys()
    objs = []
    for i in range(n):
        ob = bpy.data.objects.new(f"Obj{i:04d}", None)
        scene.collection.objects.link(ob)
        ob.rotation_mode = "XYZ"
        for path in ("location", "rotation_euler", "scale"):
            ob.keyframe_insert(path, frame=FIRST)
        loc = _walk(rng, KEYS, 1.0)
        rot = _walk(rng, KEYS, 0.3)
        scl = np.exp(_walk(rng, KEYS, 0.1))
        by_path = {(fc.data_path, fc.array_index): fc for fc in _fcurves(ob)}
        for path, vals in (("location", loc), ("rotation_euler", rot), ("scale", scl)):
            for j in range(3):
                keys.add(by_path[(path, j)], frames, vals[:, j])
        objs.append(ob)
    keys.restore()
    return objs, keys


def build_armature(n_bones, seed=4, keys_per_bone=KEYS, random_signs=False):
    """An armature with a chain of n_bones keyed pose bones; returns (armature, Keys).

    ``random_signs``: each key's quaternion gets a random sign (the same poses; about half
    of the consecutive keys then have a negative dot product)."""
    from scipy.spatial.transform import Rotation

    from liesub_addon.blender import compat

    rng = np.random.default_rng(seed)
    arm = _bone_chain("Rig", n_bones, "Bone{:03d}")
    frames = FIRST + SPACING * np.arange(keys_per_bone, dtype=np.float64)
    keys = Keys()
    for pb in arm.pose.bones:
        pb.rotation_mode = "QUATERNION"
        for path in ("location", "rotation_quaternion", "scale"):
            pb.keyframe_insert(path, frame=FIRST)
    by_path = {(fc.data_path, fc.array_index): fc for fc in _fcurves(arm)}
    for pb in arm.pose.bones:
        pre = f'pose.bones["{pb.name}"].'
        loc = _walk(rng, keys_per_bone, 0.05)
        q = Rotation.from_rotvec(_walk(rng, keys_per_bone, 0.3)).as_quat(scalar_first=True)
        for k in range(1, keys_per_bone):  # sign-continuous quaternions
            if np.dot(q[k], q[k - 1]) < 0:
                q[k] = -q[k]
        if random_signs:
            q *= rng.choice([-1.0, 1.0], size=(keys_per_bone, 1))
        scl = np.exp(_walk(rng, keys_per_bone, 0.05))
        for path, vals, size in (("location", loc, 3), ("rotation_quaternion", q, 4),
                                 ("scale", scl, 3)):
            for j in range(size):
                keys.add(by_path[(pre + path, j)], frames, vals[:, j])
    keys.restore()
    for pb in arm.pose.bones:
        compat.set_bone_selected(pb, True)
    arm.data.bones.active = arm.data.bones[0]
    return arm, keys


def build_input_objects(n, kind, seed=6, turns=1):
    """n keyed empties for the input row; returns (objects, Keys).

    ``kind``: ``"quaternion"`` (sign-continuous), ``"quaternion flips"`` (the same poses,
    every other key's quaternion negated), ``"euler"``, ``"euler spins"`` (the same keys,
    z turning by ``turns`` whole turns more on every interval), ``"mixed"`` (the rotation
    modes of :data:`MIXED_MODES` in turn, each keyed in its own channels). The same seed
    gives the same poses to a kind and its clean twin.
    """
    import bpy
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    scene = bpy.context.scene
    frames = FIRST + SPACING * np.arange(KEYS, dtype=np.float64)
    keys = Keys()
    objs = []
    for i in range(n):
        mode = (MIXED_MODES[i % len(MIXED_MODES)] if kind == "mixed"
                else "QUATERNION" if kind.startswith("quaternion") else "XYZ")
        quat = mode == "QUATERNION"
        rot_path = {"QUATERNION": "rotation_quaternion",
                    "AXIS_ANGLE": "rotation_axis_angle"}.get(mode, "rotation_euler")
        ob = bpy.data.objects.new(f"{kind.title().replace(' ', '')}{i:04d}", None)
        scene.collection.objects.link(ob)
        ob.rotation_mode = mode
        for path in ("location", rot_path, "scale"):
            ob.keyframe_insert(path, frame=FIRST)
        loc = _walk(rng, KEYS, 1.0)
        rot = _walk(rng, KEYS, 0.3)
        scl = np.exp(_walk(rng, KEYS, 0.1))
        if quat:
            rot = Rotation.from_rotvec(rot).as_quat(scalar_first=True)
            for k in range(1, KEYS):
                if np.dot(rot[k], rot[k - 1]) < 0:
                    rot[k] = -rot[k]
            if kind == "quaternion flips":
                rot[1::2] *= -1.0
        elif kind == "euler spins":
            rot[:, 2] += 2 * np.pi * turns * np.arange(KEYS)
        elif mode == "AXIS_ANGLE":          # the walk as rotation vectors
            angle = np.linalg.norm(rot, axis=1)
            rot = np.column_stack([angle, rot / angle[:, None]])
        # (an Euler order other than XYZ takes the walk as its x, y, z angles)
        by_path = {(fc.data_path, fc.array_index): fc for fc in _fcurves(ob)}
        for path, vals in (("location", loc), (rot_path, rot), ("scale", scl)):
            for j in range(vals.shape[1]):
                keys.add(by_path[(path, j)], frames, vals[:, j])
        objs.append(ob)
    keys.restore()
    return objs, keys


def run_input(sec, results=None):
    """The input row: sign flips and Euler spins against clean keys (default options)."""
    import bpy

    reset_scene()
    groups = {kind: build_input_objects(INPUT_OBJECTS, kind)
              for kind in ("quaternion", "quaternion flips", "euler", "euler spins")}

    def run_operator():
        r = bpy.ops.anim.liesub_subdivide("EXEC_DEFAULT", scheme="CUBIC_BSPLINE",
                                          rounds=ROUNDS, keep_original=False)
        assert "FINISHED" in r, r

    def setup(kind):
        objs, keys = groups[kind]
        keys.restore()
        _select(objs)
        settle()

    alts = {kind: run_operator for kind in groups}
    with quiet():
        for kind in groups:                       # once, untimed: every curve gets DENSE keys
            setup(kind)
            run_operator()
            check_dense(groups[kind][1])
        times = interleaved(alts, INPUT_REPEATS, setup=setup, clock=CLOCK)
    rows, out = [], {}
    for case, clean in (("quaternion flips", "quaternion"), ("euler spins", "euler")):
        ratio = times[case] / times[clean]
        out[case] = dict(time=times[case], clean=times[clean], ratio=ratio)
        rows.append([f"{INPUT_OBJECTS} objects, {case}", sig(times[case] * 1e3),
                     sig(times[clean] * 1e3), f"<= {INPUT_LIMIT}x", f"{ratio:.2f}x",
                     "met" if ratio <= INPUT_LIMIT else "MISSED"])
    sec.say(f"Input: the operator with default options (rotation_path AUTO), {KEYS} keys per "
            f"F-curve, against the same number of clean keys (min of {INPUT_REPEATS}, "
            "interleaved):")
    sec.say()
    sec.say(table(["case", "operator ms", "clean keys ms", "wanted", "measured", ""], rows,
                  align=["l", "r", "r", "r", "r", "l"]))
    if results is not None:
        results["blender_input"] = out


def settle():
    """Evaluate the view layer after a scene was put back (untimed): ``bpy.ops`` updates
    the view layer before it runs an operator, and that update would otherwise charge the
    reset's own changes to the operator (in Blender a click comes after the viewport was
    drawn)."""
    import bpy

    bpy.context.view_layer.update()


def _bone_chain(name, n, bone_name):
    """An armature object ``name`` (data ``name + "Data"``) of ``n`` chained bones 0.1 long
    up the z axis, named ``bone_name.format(i)``, linked to the scene and left in Pose
    mode."""
    import bpy

    data = bpy.data.armatures.new(f"{name}Data")
    arm = bpy.data.objects.new(name, data)
    bpy.context.scene.collection.objects.link(arm)
    _select([arm])
    bpy.ops.object.mode_set(mode="EDIT")
    parent = None
    for i in range(n):
        eb = data.edit_bones.new(bone_name.format(i))
        eb.head = (0.0, 0.0, 0.1 * i)
        eb.tail = (0.0, 0.0, 0.1 * i + 0.1)
        eb.parent = parent
        parent = eb
    bpy.ops.object.mode_set(mode="POSE")
    return arm


def _select(objs):
    import bpy

    vl = bpy.context.view_layer
    for o in vl.objects:
        o.select_set(False)
    for o in objs:
        o.select_set(True)
    vl.objects.active = objs[0]


# ------------------------------------------------------------------------ the alternatives
def alternatives(keys: Keys, bake_type: str, dense=DENSE, options=None, read_floor=False):
    """The timed callables on one scene: the operator (``options``: its keyword arguments,
    default ``keep_original=False``), nla.bake of the same frames, the floor (with
    ``read_floor``, a ``foreach_get("co")`` of each F-curve's control keys first) and the
    operator again with its steps timed from inside."""
    import bpy

    from liesub_addon.blender.controls import derive
    from liesub_addon.blender.refine import plan as refine
    from liesub_addon.blender.write import keys as write

    options = dict(keep_original=False) if options is None else options
    linear = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items["LINEAR"].value
    rng = np.random.default_rng(5)
    dense_t = FIRST + np.arange(dense, dtype=np.float64)
    floor_data = []
    for fc, old in keys.entries:
        co = np.empty((dense, 2))
        co[:, 0], co[:, 1] = dense_t, rng.normal(size=dense)
        floor_data.append((fc, co.ravel().astype(np.float32), np.empty(len(old),
                                                                       dtype=np.float32)))
    ipo = np.full(dense, linear, dtype=np.uint8)
    last = dense + FIRST - 1

    def run_operator():
        r = bpy.ops.anim.liesub_subdivide("EXEC_DEFAULT", scheme="CUBIC_BSPLINE",
                                          rounds=ROUNDS, **options)
        assert "FINISHED" in r, r

    def run_bake():
        r = bpy.ops.nla.bake(frame_start=FIRST, frame_end=last, step=1, only_selected=True,
                             visual_keying=False, clear_constraints=False, clear_parents=False,
                             use_current_action=True, clean_curves=False,
                             bake_types={bake_type},
                             channel_types={"LOCATION", "ROTATION", "SCALE"})
        assert "FINISHED" in r, r

    def run_floor():
        for fc, co, old in floor_data:
            kp = fc.keyframe_points
            if read_floor:
                kp.foreach_get("co", old)
            kp.clear()
            kp.add(dense)
            kp.foreach_set("co", co)
            kp.foreach_set("interpolation", ipo)
            fc.update()

    def run_floor_updated():
        run_floor()
        bpy.context.view_layer.update()

    stages = {}

    def run_stages():
        """The operator itself, with its steps timed from inside: ``refine.read_items``,
        ``refine.plan_each`` (read + compute), ``refine.write_plans`` (write) and
        ``derive.write_refined`` (write + the control-pose links: generated action copies,
        assignment, records) and ``write.plan_writes`` (the write step's numpy part: channel
        values, continuous rotations) wrapped for this one run."""
        acc = {"read": 0.0, "plan": 0.0, "write": 0.0, "links": 0.0, "write_plan": 0.0}
        wrapped = ((refine, "read_items", "read"), (refine, "plan_each", "plan"),
                   (refine, "write_plans", "write"), (derive, "write_refined", "links"),
                   (write, "plan_writes", "write_plan"))
        saved = [getattr(mod, name) for mod, name, _ in wrapped]

        def timed(fn, key):
            def wrapper(*args, **kwargs):
                t = CLOCK()
                try:
                    return fn(*args, **kwargs)
                finally:
                    acc[key] += CLOCK() - t
            return wrapper

        for (mod, name, key), fn in zip(wrapped, saved, strict=True):
            setattr(mod, name, timed(fn, key))
        try:
            t0 = CLOCK()
            run_operator()
            total = CLOCK() - t0
        finally:
            for (mod, name, _), fn in zip(wrapped, saved, strict=True):
                setattr(mod, name, fn)
        links = max(acc["links"] - acc["write"], 0.0)
        outside = acc["plan"] + acc["write"] + links
        parts = {"read": acc["read"], "compute": acc["plan"] - acc["read"],
                 "write": acc["write"], "links": links, "other": total - outside,
                 "write_plan": acc["write_plan"]}
        for name, dt in parts.items():
            stages[name] = min(stages.get(name, np.inf), dt)

    alts = {"operator": run_operator, "nla.bake": run_bake, "floor": run_floor,
            "stages": run_stages}
    if read_floor:
        # The floor and the view-layer update of the change (bpy.ops runs one after every
        # operator that finishes, nla.bake's too).
        alts["floor + update"] = run_floor_updated
    return alts, stages


def check_dense(keys: Keys):
    counts = {len(fc.keyframe_points) for fc in keys.fcurves}
    assert counts == {DENSE}, f"expected {DENSE} keys per F-curve, got {sorted(counts)}"


def measure(keys, bake_type, k):
    alts, stages = alternatives(keys, bake_type)

    def setup(name):
        keys.restore()
        settle()

    # Every alternative must leave DENSE keys on every F-curve: checked once, untimed.
    for fn in alts.values():
        keys.restore()
        fn()
        check_dense(keys)
    stages.clear()
    times = interleaved(alts, k, setup=setup, clock=CLOCK)
    keys.restore()
    return times, dict(stages)


# ------------------------------------------------------------------ one row per input class
class Controls:
    """The owners of a scene and their control actions: puts a scene back to before any
    refinement (each owner plays its control action again, the generated actions are
    removed, the original keys are restored), untimed, before every timed call."""

    def __init__(self, owners, keys: Keys):
        from liesub_addon.blender import compat

        self.keys = keys
        self.owners = [(ob, ob.animation_data.action, compat.assigned_slot(ob))
                       for ob in owners]

    def reset(self, name=None):
        import bpy

        from liesub_addon.blender import compat

        for ob, control, slot in self.owners:
            played = ob.animation_data.action
            if played is not control:
                compat.assign_action(ob, control, slot)
                if played is not None:
                    bpy.data.actions.remove(played)
            control.use_fake_user = False
        self.keys.restore()
        settle()

    def check(self, dense):
        """Every transform F-curve the owners play has ``dense`` keys."""
        from liesub_addon.blender import compat

        counts = {len(fc.keyframe_points) for ob, _, _ in self.owners
                  for fc in compat.item_fcurves(ob)}
        assert counts == {dense}, f"expected {dense} keys per F-curve, got {sorted(counts)}"


def _class_cases():
    """(label, build() -> (owners, keys, selected objects or None), bake type, dense keys,
    operator options, repeats) of each input class; default options but the named one."""
    bone_dense = (CLASS_BONE_KEYS - 1) * SPACING + 1
    n = CLASS_OBJECTS

    def objects(kind, **kw):
        def build():
            objs, keys = build_input_objects(n, kind, **kw)
            return objs, keys, objs
        return build

    def rig():
        arm, keys = build_armature(CLASS_BONES, seed=9, keys_per_bone=CLASS_BONE_KEYS,
                                   random_signs=True)
        return [arm], keys, None

    return [
        (f"{n} objects, clean quaternion keys", objects("quaternion"), "OBJECT", DENSE, {},
         CLASS_REPEATS),
        (f"{n} objects, quaternion sign flips", objects("quaternion flips"), "OBJECT", DENSE,
         {}, CLASS_REPEATS),
        (f"{n} objects, Euler spins ({SPIN_TURNS} turns between keys), "
         "rotation_path=KEYED", objects("euler spins", turns=SPIN_TURNS), "OBJECT", DENSE,
         {"rotation_path": "KEYED"}, CLASS_REPEATS),
        (f"{n} objects, mixed rotation modes ({', '.join(MIXED_MODES)})", objects("mixed"),
         "OBJECT", DENSE, {}, CLASS_REPEATS),
        (f"armature, {CLASS_BONES} keyed bones x {CLASS_BONE_KEYS} quaternion keys "
         "(random signs)", rig, "POSE", bone_dense, {}, CLASS_BONE_REPEATS),
    ]


def verdict(met_bake: bool, met_floor: bool) -> str:
    """The met column of an input class: both targets, or which one was missed."""
    if met_bake and met_floor:
        return "met"
    if met_bake:
        return "missed (bake met, floor missed)"
    if met_floor:
        return "missed (floor met, bake missed)"
    return "missed"


def run_classes(sec, results=None):
    """The operator with default options (control keys kept, the refined keys written into
    a generated action) on each input class, against nla.bake of the same dense frames and
    the I/O floor (foreach_get of the control keys + foreach_set of the dense keys)."""
    import bpy

    rows, out = [], {}
    for label, build, bake_type, dense, options, k in _class_cases():
        reset_scene()
        owners, keys, objs = build()
        if objs is not None:
            _select(objs)
        scene = Controls(owners, keys)
        alts, stages = alternatives(keys, bake_type, dense=dense, options=options,
                                    read_floor=True)
        with quiet():
            for fn in alts.values():               # once, untimed: the dense keys played
                scene.reset()
                fn()
                scene.check(dense)
            stages.clear()
            times = interleaved(alts, k, setup=scene.reset, clock=CLOCK)
            scene.reset()
        if objs is None:
            bpy.ops.object.mode_set(mode="OBJECT")
        op, bake, floor = times["operator"], times["nla.bake"], times["floor"]
        updated = times["floor + update"]
        met_bake, met_floor = bake / op >= WANT_BAKE, op / floor <= WANT_FLOOR
        met = met_bake and met_floor
        out[label] = dict(operator=op, bake=bake, floor=floor, floor_updated=updated,
                          stages=dict(stages), keys=len(keys.fcurves) * dense, met=met,
                          met_bake=met_bake, met_floor=met_floor, options=options)
        rows.append([label, len(keys.fcurves) * dense, sig(op * 1e3), sig(bake * 1e3),
                     sig(floor * 1e3), f"{bake / op:.2f}x", f"{op / floor:.2f}x",
                     f"{op / updated:.2f}x",
                     *(sig(stages[s] * 1e3) for s in ("read", "compute", "write", "links",
                                                      "other")),
                     verdict(met_bake, met_floor).replace("missed", "MISSED", 1)])
        sec.say(f"  ... {label} done ({load()})")
    sec.say()
    sec.say("Input classes: the operator with default options (the control keys kept, the "
            "refined keys written into a generated action; Euler spins with "
            "rotation_path=KEYED), cubic_bspline, 3 rounds, 8 frames between keys -> a key "
            "on every frame; nla.bake of the same frames into the same action; the floor: "
            "per F-curve foreach_get of its control keys, then clear, add, foreach_set of "
            "the dense keys' co and interpolation, update(). Wanted: "
            f">= {WANT_BAKE:g}x faster than nla.bake and <= {WANT_FLOOR:g}x the floor. Min "
            f"of {CLASS_REPEATS} ({CLASS_BONE_REPEATS} for the armature), interleaved; the "
            "scene is put back to its control keys (generated actions removed) before "
            "every call.")
    sec.say()
    sec.say(table(["case", "keys written", "operator ms", "nla.bake ms", "floor ms",
                   "bake / operator", "operator / floor", "operator / (floor + update)",
                   "read ms", "compute ms", "write ms", "links ms", "other ms", ""], rows,
                  align=["l"] + ["r"] * 12 + ["l"]))
    clean = next((r for c, r in out.items() if "clean quaternion" in c), None)
    spins = next((r for c, r in out.items() if "Euler spins" in c), None)
    if clean and spins:
        ratio = spins["operator"] / clean["operator"]
        if results is not None:
            results["blender_spins_vs_clean"] = ratio
        sec.say()
        sec.say(f"Euler spins under rotation_path=KEYED / clean quaternion keys (the operator, "
                f"the same run): {ratio:.2f}x (wanted <= 1x: "
                f"{'met' if ratio <= 1.0 else 'MISSED'}).")
    sec.say()
    sec.say("read / compute / write: as above; links: the control-pose model (the "
            "generated action copied from the control action, assigned, one record with a "
            "fingerprint of the control keys per item); other: options, selection, report "
            "and Blender's own view-layer update after the operator (nla.bake pays it too; "
            "floor + update: the floor followed by the same view-layer update).")
    if results is not None:
        results["blender_classes"] = out


# ------------------------------------------------------------- reading dense keys (a capture)
def build_capture(mode, seed=12):
    """An armature of CAPTURE_BONES chained bones keyed on every one of CAPTURE_FRAMES
    frames (location and rotation of every bone, LINEAR, as Blender's BVH importer keys a
    capture; ``mode`` the bones' rotation mode); returns (bones, F-curves)."""
    import bpy

    from liesub_addon.blender import compat

    rng = np.random.default_rng(seed)
    arm = _bone_chain("Capture", CAPTURE_BONES, "Joint{:02d}")
    rot_path = "rotation_quaternion" if mode == "QUATERNION" else "rotation_euler"
    for pb in arm.pose.bones:
        pb.rotation_mode = mode
        for path in ("location", rot_path):
            pb.keyframe_insert(path, frame=FIRST)
    linear = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items["LINEAR"].value
    frames = FIRST + np.arange(CAPTURE_FRAMES, dtype=np.float64)
    fcurves = list(compat.item_fcurves(arm))
    for fc in fcurves:
        if fc.data_path.endswith("rotation_quaternion"):
            walk = (1.0 if fc.array_index == 0 else 0.0) + 0.2 * np.sin(
                np.cumsum(rng.normal(scale=0.02, size=CAPTURE_FRAMES)))
        else:
            walk = np.cumsum(rng.normal(scale=0.02, size=CAPTURE_FRAMES))
        co = np.empty((CAPTURE_FRAMES, 2), dtype=np.float32)
        co[:, 0], co[:, 1] = frames, walk
        kp = fc.keyframe_points
        kp.clear()
        kp.add(CAPTURE_FRAMES)
        kp.foreach_set("co", co.ravel())
        kp.foreach_set("interpolation", np.full(CAPTURE_FRAMES, linear, dtype=np.uint8))
        fc.update()
    bpy.ops.object.mode_set(mode="OBJECT")
    return list(arm.pose.bones), fcurves


def run_dense_read(sec, results=None):
    """Reading the dense keys of a capture (what a fit reads first) against the
    ``foreach_get`` floor of the same keys."""
    from liesub_addon.blender.read import keys as read

    rows, out = [], {}
    for mode in ("ZYX", "QUATERNION"):
        reset_scene()
        bones, fcurves = build_capture(mode)
        bufs = [np.empty(2 * len(fc.keyframe_points), dtype=np.float32) for fc in fcurves]
        n_keys = sum(len(b) // 2 for b in bufs)

        def floor(fcurves=fcurves, bufs=bufs):
            for fc, buf in zip(fcurves, bufs, strict=True):
                fc.keyframe_points.foreach_get("co", buf)

        def read_keys(bones=bones):
            got = read.read_items(bones)
            assert all(isinstance(k, read.ItemKeys) for k in got), got[0]

        read_keys()                                   # once, untimed
        times = interleaved({"read": read_keys, "floor": floor}, CAPTURE_REPEATS,
                            clock=CLOCK)
        ratio = times["read"] / times["floor"]
        label = (f"{CAPTURE_BONES} bones x {CAPTURE_FRAMES} frames, "
                 f"{'quaternion' if mode == 'QUATERNION' else 'Euler ' + mode}")
        out[label] = dict(read=times["read"], floor=times["floor"], ratio=ratio,
                          keys=n_keys, fcurves=len(fcurves), met=ratio <= WANT_READ)
        rows.append([label, len(fcurves), n_keys, sig(times["read"] * 1e3),
                     sig(times["floor"] * 1e3), f"{ratio:.2f}x", f"<= {WANT_READ:g}x",
                     "met" if ratio <= WANT_READ else "MISSED"])
    sec.say("Dense keys: reading a capture (keys on every frame of location and rotation of "
            "every bone, LINEAR) with read.read_items, what a fit reads first (key times, "
            "channel values, poses and their checks), against the floor: one "
            f"foreach_get('co') of every F-curve into a float32 buffer (min of "
            f"{CAPTURE_REPEATS}, interleaved):")
    sec.say()
    sec.say(table(["capture", "F-curves", "keys", "read ms", "floor ms", "read / floor",
                   "wanted", ""], rows, align=["l", "r", "r", "r", "r", "r", "r", "l"]))
    if results is not None:
        results["blender_dense_read"] = out


@contextlib.contextmanager
def quiet():
    """Blender's operator reports go to the process's stdout; keep them out of the tables."""
    sys.stdout.flush()
    saved = os.dup(1)
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
        os.close(null)


def reset_scene():
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    if getattr(bpy.types, "ANIM_OT_liesub_subdivide", None) is None:
        import liesub_addon

        liesub_addon.register()


def run(results=None):
    import bpy

    sec = Section("3. Blender end to end: the operator against nla.bake and the foreach_set "
                  "floor")
    sec.say(f"{load()} (start); Blender {bpy.app.version_string} (bpy module); {KEYS} keys "
            f"per F-curve {SPACING} frames apart -> {DENSE} keys (cubic_bspline, {ROUNDS} "
            "rounds; nla.bake on every frame); min of k interleaved repeats "
            f"(k = {', '.join(f'{v} at N={n}' for n, v in REPEATS.items())}, "
            f"{BONE_REPEATS} for the armature).")
    out = {}
    rows = []
    cases = [(f"{n} object{'s' if n > 1 else ''}", "objects", n) for n in OBJECT_COUNTS]
    cases.append((f"armature, {BONES} bones", "bones", BONES))
    for label, kind, n in cases:
        reset_scene()
        if kind == "objects":
            objs, keys = build_objects(n)
            _select(objs)
            with quiet():
                times, stages = measure(keys, "OBJECT", REPEATS[n])
            n_items = n
        else:
            arm, keys = build_armature(n)
            with quiet():
                times, stages = measure(keys, "POSE", BONE_REPEATS)
            n_items = n
            bpy.ops.object.mode_set(mode="OBJECT")
        n_keys = len(keys.fcurves) * DENSE
        op, bake, floor = times["operator"], times["nla.bake"], times["floor"]
        other = stages["other"] + stages["links"]
        out[label] = dict(kind=kind, n=n_items, keys=n_keys, operator=op, bake=bake,
                          floor=floor, stages=stages, stages_total=times["stages"])
        rows.append([label, n_keys, sig(op * 1e3), sig(bake * 1e3), sig(floor * 1e3),
                     f"{bake / op:.2f}x", f"{op / floor:.2f}x",
                     sig(stages["read"] * 1e3), sig(stages["compute"] * 1e3),
                     sig(stages["write"] * 1e3), sig(other * 1e3),
                     sig(op / n_items * 1e3)])
        sec.say(f"  ... {label} done ({load()})")
    sec.say()
    sec.say(table(["case", "keys written", "operator ms", "nla.bake ms", "floor ms",
                   "bake / operator", "operator / floor", "read ms", "compute ms",
                   "write ms", "other ms", "operator ms / item"], rows,
                  align=["l"] + ["r"] * 11))
    sec.say()
    sec.say("read / compute / write / other: the operator's own steps, timed inside "
            "instrumented operator runs (min of k each; other: options, selection, report). "
            "bake / operator > 1: the operator is faster. operator / floor: the operator's "
            "time over the bare cost of writing the same keys.")
    sec.say()
    case100 = out.get("100 objects")
    if case100:
        r1 = case100["bake"] / case100["operator"]
        r2 = case100["operator"] / case100["floor"]
        sec.say(f"- 100 objects: operator {r1:.2f}x faster than nla.bake "
                f"({'met' if r1 >= 5 else 'MISSED'}, target >= 5x)")
        sec.say(f"- 100 objects: operator {r2:.2f}x the foreach_set floor "
                f"({'met' if r2 <= 3 else 'MISSED'}, target within 3x)")
    sec.say()
    run_input(sec, results)
    sec.say()
    run_classes(sec, results)
    sec.say()
    run_dense_read(sec, results)
    sec.say()
    sec.say(f"{load()} (end)")
    if results is not None:
        results["blender"] = out
    return sec.text()


if __name__ == "__main__":
    run()
