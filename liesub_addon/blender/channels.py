"""Keyed transforms of objects and pose bones <-> arrays, and the animation-API version shim.

Reading (:func:`read_item`) turns the transform F-curves of one object or pose bone into
key times, rigid poses (n, 4, 4), scales (n, 3) and, where Blender plays a rotation of pi
or more between two keys, poses sampled along the played motion (for the branch of the
logarithm); :func:`read_items` does the same for many items with the numerical work
vectorized across them. Writing (:func:`write_item`, :func:`write_items`) puts dense keys
back in bulk, in the item's rotation mode, with LINEAR interpolation.

Cost: Blender calls (RNA) are the floor, numpy calls on small arrays the rest, so both are
kept few per item. Reading takes the key values with one ``foreach_get("co")`` per F-curve
and calls ``FCurve.evaluate`` only where the values are not the keys' own (frames keyed on
other curves, value-changing modifiers, keys within Blender's 0.01 frame threshold).
Writing is per F-curve ``clear``, ``add``, ``foreach_set("co")``,
``foreach_set("interpolation")`` and ``update()``, with every item's rotation conversion
done in one vectorized call per rotation mode.

Version shim (the only place that knows about Blender versions):

- Blender 4.2 / 4.3: ``Action.fcurves`` (legacy actions, no slots).
- Blender 4.4 / 4.5: slotted actions; the F-curves of an ID live in
  ``action.layers[..].strips[..].channelbag(anim_data.action_slot)``; ``fcurves.new``
  takes no group name; ``Action.fcurves`` still exists as a proxy for the first slot,
  which is not necessarily this ID's slot, so it is not used.
- Blender 5.0: ``Action.fcurves`` is gone; ``fcurves.new(path, index=, group_name=)``.

Nothing here does mathematics beyond converting channels to matrices and back (that lives
in :mod:`liesub_addon.core.conversions`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import bpy
import numpy as np

from ..core import conversions as conv

__all__ = [
    "ChannelError",
    "ItemKeys",
    "SLOTTED_ACTIONS",
    "item_fcurves",
    "item_label",
    "read_item",
    "read_items",
    "selected_items",
    "write_item",
    "write_items",
]

# Slotted actions (layers / strips / channelbags) are the animation model from 4.4 on.
SLOTTED_ACTIONS = bpy.app.version >= (4, 4, 0)

OBJECT_GROUP = "Object Transforms"

# Interval rotations below this bound (radians) are far enough from pi that the principal
# logarithm is the branch Blender plays; above it the interval is sampled.
_SAFE_ANGLE = 0.9 * np.pi
_SAMPLES = 16            # samples per sampled interval, ends included
_MAX_SAMPLES = 1025
_MAX_SAMPLE_STEP = np.pi / 4   # largest rotation between consecutive samples
_TIME_EPS = 1e-6         # key times closer than this (frames) are the same key
_CLOSE_ANGLE = 1e-4      # tolerance of "the last key repeats the first pose"
_CLOSE_REL = 1e-4
# Blender clamps an infinite value set through RNA to the largest float32: treat as infinite.
_FLT_MAX = float(np.finfo(np.float32).max)
# Keys closer than 0.01 frame are one key to Blender: FCurve.update() merges them (the later
# one wins) and a key inserted that close replaces the other. Keys at least this far apart
# (0.01 with a margin) are safe from both, and FCurve.evaluate returns a key's own value at
# its frame, so reading takes the key values directly instead of evaluating.
_KEY_GAP = 0.02
_SEARCHES = 16           # items of one large action read by FCurves.find before a lookup dict

_KEY_PROPS = bpy.types.Keyframe.bl_rna.properties
_LINEAR = _KEY_PROPS["interpolation"].enum_items["LINEAR"].value
_INTERP_CONSTANT = _KEY_PROPS["interpolation"].enum_items["CONSTANT"].value
_INTERP_BEZIER = _KEY_PROPS["interpolation"].enum_items["BEZIER"].value
_AUTO_CLAMPED = _KEY_PROPS["handle_left_type"].enum_items["AUTO_CLAMPED"].value


class ChannelError(ValueError):
    """A problem with the keyed channels of one item; ``str(err)`` names the item."""

    def __init__(self, label: str, message: str, *, too_few_keys: bool = False):
        super().__init__(f"{label}: {message}")
        self.label = label
        self.message = message
        self.too_few_keys = too_few_keys


@dataclass
class ItemKeys:
    """The keyed transform of one object or pose bone, as arrays."""

    item: object            # bpy.types.Object or bpy.types.PoseBone
    label: str              # "Cube" or "Armature: Bone" (used in every message)
    times: np.ndarray       # (n,) key frames, increasing (union over the transform channels)
    poses: np.ndarray       # (n, 4, 4) rigid [[R, location], [0, 0, 0, 1]] of the channels
    scales: np.ndarray      # (n, 3)
    segment_samples: np.ndarray | None  # (intervals, m, 4, 4) poses along the played motion
    #                         of each key interval (ends included), for the spin branch;
    #                         intervals = n - 1 open, n cyclic; None when not needed
    cyclic: bool            # periodic; times/poses then hold the distinct keys only
    period: float | None    # cyclic: time from the first key to the closing key
    rotation_mode: str      # 'QUATERNION', 'AXIS_ANGLE' or an Euler order
    keyed: dict             # {'location': (x, y, z), 'rotation': per component,
    #                          'scale': (x, y, z)}: components whose F-curves have keys
    rotation_values: np.ndarray | None = None   # (n, 3|4) rotation channel values at times
    static: dict = field(default_factory=dict)  # {(kind, component): value} of all channels'
    #                                             property values at read time


# ------------------------------------------------------------------------ items, labels


def item_label(item) -> str:
    """``"Cube"`` for an object, ``"Armature: Bone"`` for a pose bone."""
    if isinstance(item, bpy.types.PoseBone):
        return f"{item.id_data.name}: {item.name}"
    return item.name


def _bone_selected(pb) -> bool:
    # Blender 5.0 keeps the selection on the pose bone; 4.x on the bone.
    if hasattr(pb, "select"):
        return bool(pb.select)
    return bool(pb.bone.select)


def selected_items(context) -> list:
    """Selected objects (Object Mode) or selected pose bones (Pose Mode), in a stable order.

    Objects are sorted by name; pose bones by armature name, then by their order in
    ``pose.bones``. Other modes give an empty list.
    """
    mode = context.mode
    if mode == "POSE":
        bones = getattr(context, "selected_pose_bones", None)
        if bones is None:
            objs = getattr(context, "objects_in_mode", None) or [context.object]
            bones = [
                pb for ob in objs if ob is not None and ob.pose is not None
                for pb in ob.pose.bones if _bone_selected(pb)
            ]
        order = {}
        for pb in bones:
            arm = pb.id_data
            if arm.name not in order:
                order[arm.name] = {b.name: i for i, b in enumerate(arm.pose.bones)}
        return sorted(bones, key=lambda pb: (pb.id_data.name, order[pb.id_data.name][pb.name]))
    if mode == "OBJECT":
        return sorted(context.selected_objects, key=lambda ob: ob.name)
    return []


def _paths(item):
    """(owner ID, data-path prefix, F-curve group name) of an object or pose bone."""
    if isinstance(item, bpy.types.PoseBone):
        prefix = f'pose.bones["{bpy.utils.escape_identifier(item.name)}"].'
        return item.id_data, prefix, item.name
    return item, "", OBJECT_GROUP


def _rotation_path(mode: str) -> str:
    if mode == "QUATERNION":
        return "rotation_quaternion"
    if mode == "AXIS_ANGLE":
        return "rotation_axis_angle"
    return "rotation_euler"


# --------------------------------------------------------------------------- the shim


def _channelbag(action, slot, *, ensure=False):
    """The channelbag of ``slot`` in a slotted action (first layer/strip that has one)."""
    for layer in action.layers:
        for strip in layer.strips:
            bag = strip.channelbag(slot)
            if bag is not None:
                return bag
    if not ensure:
        return None
    layer = action.layers[0] if len(action.layers) else action.layers.new("Layer")
    strip = layer.strips[0] if len(layer.strips) else layer.strips.new(type="KEYFRAME")
    return strip.channelbag(slot, ensure=True)


def item_fcurves(id_data):
    """The F-curve collection that animates ``id_data`` through its active action, or None.

    Blender 4.2/4.3: ``action.fcurves``. 4.4+: the F-curves of the channelbag of
    ``anim_data.action_slot`` (None when no slot is assigned).
    """
    ad = id_data.animation_data
    if ad is None or ad.action is None:
        return None
    action = ad.action
    if not SLOTTED_ACTIONS:
        return action.fcurves
    slot = ad.action_slot
    if slot is None:
        return None
    bag = _channelbag(action, slot)
    return None if bag is None else bag.fcurves


def _ensure_fcurve_collection(id_data):
    """Like :func:`item_fcurves`, creating animation data, action and slot if needed.

    Returns ``(fcurves, channelbag_or_None)``.
    """
    ad = id_data.animation_data or id_data.animation_data_create()
    if ad.action is None:
        ad.action = bpy.data.actions.new(f"{id_data.name}Action")
    action = ad.action
    if not SLOTTED_ACTIONS:
        return action.fcurves, None
    slot = ad.action_slot
    if slot is None:
        suitable = list(getattr(ad, "action_suitable_slots", []))
        mine = [s for s in suitable if s.identifier[2:] == id_data.name]
        if mine:
            slot = mine[0]
        else:
            slot = action.slots.new(id_type=id_data.id_type, name=id_data.name)
        ad.action_slot = slot
    bag = _channelbag(action, slot, ensure=True)
    return bag.fcurves, bag


def _new_fcurve(fcurves, bag, data_path: str, index: int, group: str):
    if not SLOTTED_ACTIONS:
        return fcurves.new(data_path, index=index, action_group=group)
    try:
        return fcurves.new(data_path, index=index, group_name=group)    # 5.0+
    except TypeError:
        fc = fcurves.new(data_path, index=index)                        # 4.4 / 4.5
        try:
            grp = bag.groups.get(group) or bag.groups.new(group)
            fc.group = grp
        except (AttributeError, TypeError, RuntimeError):
            pass
        return fc


def _check_editable(item, label, action=None):
    id_data = item.id_data
    if id_data.library is not None:
        raise ChannelError(
            label, f"is linked from the library '{id_data.library.filepath}' and cannot be "
            "changed (make it local first)")
    if id_data.override_library is not None and not getattr(id_data, "is_editable", True):
        raise ChannelError(label, "is a non-editable library override")
    if action is not None:
        if action.library is not None:
            raise ChannelError(
                label, f"its action '{action.name}' is linked from the library "
                f"'{action.library.filepath}' and cannot be changed")
        if not getattr(action, "is_editable", True):
            raise ChannelError(label, f"its action '{action.name}' is not editable")




# ---------------------------------------------------------------------------- reading


def _channel_table(item, mode=None):
    """[(kind, component, data_path, index)] of the transform channels in the item's mode."""
    _, prefix, _ = _paths(item)
    if mode is None:
        mode = item.rotation_mode
    rot = _rotation_path(mode)
    table = [("location", i, prefix + "location", i) for i in range(3)]
    table += [("rotation", i, prefix + rot, i) for i in range(conv.rotation_size(mode))]
    table += [("scale", i, prefix + "scale", i) for i in range(3)]
    return table


def _finite(x) -> np.ndarray:
    return np.isfinite(x) & (np.abs(x) < _FLT_MAX)


def _all_finite(x) -> bool:
    """True when every value is finite and below float32's largest value (NaN fails too)."""
    return x.size == 0 or bool(np.abs(x).max() < _FLT_MAX)


class _Curve:
    """One transform F-curve as read: its keys (k, 2) and what its modifiers do."""

    __slots__ = ("fcurve", "co", "cycles", "other_modifiers", "aligned", "_shape")

    def __init__(self, fcurve, co, cycles, other_modifiers):
        self.fcurve = fcurve
        self.co = co
        self.cycles = cycles
        self.other_modifiers = other_modifiers
        self.aligned = False     # its key times are exactly the item's key times
        self._shape = None

    def shape(self):
        """(handle_left values, handle_right values, interpolation) of the keys, read once."""
        if self._shape is None:
            kp = self.fcurve.keyframe_points
            k = len(self.co)
            ipo = np.empty(k, dtype=np.int32)
            kp.foreach_get("interpolation", ipo)
            if np.any(ipo == _INTERP_BEZIER):
                hl = np.empty(2 * k)
                kp.foreach_get("handle_left", hl)
                hr = np.empty(2 * k)
                kp.foreach_get("handle_right", hr)
                hl, hr = hl[1::2], hr[1::2]
            else:                # handles play no part without Bezier segments
                hl = hr = self.co[:, 1]
            self._shape = (hl, hr, ipo)
        return self._shape


def _find_fcurves(fcurves, table):
    """{(data_path, index): F-curve} for the channels of ``table`` present in ``fcurves``."""
    if fcurves is None:
        return {}
    found = {}
    if len(fcurves) <= 2 * len(table):
        keys = {(path, index) for _, _, path, index in table}
        for fc in fcurves:
            key = (fc.data_path, fc.array_index)
            if key in keys:
                found[key] = fc
        return found
    # Many F-curves (an armature's action): Blender's own search, not a Python loop.
    find = fcurves.find
    for _, _, path, index in table:
        fc = find(path, index=index)
        if fc is not None:
            found[(path, index)] = fc
    return found


def _read_curve(fc):
    """A :class:`_Curve`, or None for a muted F-curve or one without keys."""
    if fc.mute:
        return None
    kp = fc.keyframe_points
    k = len(kp)
    if k == 0:
        return None
    co = np.empty(2 * k)
    kp.foreach_get("co", co)
    cycles = other = False
    mods = fc.modifiers
    if len(mods):
        for m in mods:
            if not m.mute:
                if m.type == "CYCLES":
                    cycles = True
                else:
                    other = True
    return _Curve(fc, co.reshape(k, 2), cycles, other)


def _channel_bounds(curve, t0: np.ndarray, t1: np.ndarray):
    """(lo, hi) bounds of the values an F-curve takes on each interval [t0, t1].

    From the convex hull of the Bezier control values (or the two key values for LINEAR and
    CONSTANT). Infinite where no such bound is known (easing interpolations, modifiers
    other than Cycles, extrapolation or cycling outside the key range).
    """
    n = len(t0)
    if curve.other_modifiers:
        return np.full(n, -np.inf), np.full(n, np.inf)
    co = curve.co
    hl, hr, ipo = curve.shape()
    kt = co[:, 0]
    mid = 0.5 * (t0 + t1)
    seg = np.searchsorted(kt, mid) - 1
    lo = np.full(n, -np.inf)
    hi = np.full(n, np.inf)
    inside = (seg >= 0) & (seg < len(kt) - 1)
    s = np.clip(seg, 0, max(len(kt) - 2, 0))
    if len(kt) >= 2:
        a = co[s, 1]
        b = co[s + 1, 1]
        ip = ipo[s]
        bez = ip == _INTERP_BEZIER
        simple = (ip == _LINEAR) | (ip == _INTERP_CONSTANT)
        v_lo = np.minimum(a, b)
        v_hi = np.maximum(a, b)
        b_lo = np.minimum(v_lo, np.minimum(hr[s], hl[s + 1]))
        b_hi = np.maximum(v_hi, np.maximum(hr[s], hl[s + 1]))
        ok = inside & (simple | bez)
        lo = np.where(ok, np.where(bez, b_lo, v_lo), lo)
        hi = np.where(ok, np.where(bez, b_hi, v_hi), hi)
    # Outside the key range: constant extrapolation without Cycles holds the end value.
    if not curve.cycles and curve.fcurve.extrapolation == "CONSTANT":
        before = mid < kt[0]
        after = mid > kt[-1]
        lo = np.where(before, co[0, 1], np.where(after, co[-1, 1], lo))
        hi = np.where(before, co[0, 1], np.where(after, co[-1, 1], hi))
    return lo, hi


def _aligned_boxes(entries, nr):
    """(lo, hi) (B, k, nr) bounds of the rotation channels on each key interval, for items
    whose rotation F-curves are all keyed at exactly the item's key times (same count).

    Every interval is then one key segment of every curve: the same bounds as
    :func:`_channel_bounds`, from the interpolation and handles read straight into stacked
    arrays (handles only for items with Bezier segments: other interpolations do not use
    them), all items at once.
    """
    b_count = len(entries)
    n = len(entries[0].times)
    ipo = np.empty((b_count, nr, n), dtype=np.int32)
    v = np.empty((b_count, nr, n))
    kps = []
    for b, e in enumerate(entries):
        row = []
        for r in range(nr):
            cur = e.curves[("rotation", r)]
            kp = cur.fcurve.keyframe_points
            kp.foreach_get("interpolation", ipo[b, r])
            v[b, r] = cur.co[:, 1]
            row.append(kp)
        kps.append(row)
    ip = ipo[..., :-1]
    bez = ip == _INTERP_BEZIER
    # Control values of each segment: its two keys and, when Bezier, the two handles
    # between them (else the first key again, which does not change the hull).
    ctrl = np.empty((4, b_count, nr, n - 1))
    ctrl[0] = v[..., :-1]
    ctrl[1] = v[..., 1:]
    with_bez = bez.any(axis=(1, 2))
    if with_bez.any():
        hl = np.zeros((b_count, nr, 2 * n))
        hr = np.zeros((b_count, nr, 2 * n))
        for b in np.flatnonzero(with_bez).tolist():
            for r, kp in enumerate(kps[b]):
                kp.foreach_get("handle_left", hl[b, r])
                kp.foreach_get("handle_right", hr[b, r])
        ctrl[2] = np.where(bez, hr[..., 1:-2:2], ctrl[0])   # right handle of the first key
        ctrl[3] = np.where(bez, hl[..., 3::2], ctrl[0])     # left handle of the last key
    else:
        ctrl[2:] = ctrl[0]
    lo = ctrl.min(axis=0)
    hi = ctrl.max(axis=0)
    ok = bez | (ip == _LINEAR) | (ip == _INTERP_CONSTANT)
    if not ok.all():
        lo[~ok] = -np.inf
        hi[~ok] = np.inf
    other = np.array([[e.curves[("rotation", r)].other_modifiers for r in range(nr)]
                      for e in entries])
    if other.any():
        lo[other] = -np.inf
        hi[other] = np.inf
    return lo.transpose(0, 2, 1), hi.transpose(0, 2, 1)


def _interval_bounds(mode, lo, hi, start):
    """Upper bound of the rotation played on each interval from the channel boxes.

    ``lo``, ``hi`` (k, c) per rotation component; ``start`` (k, c) the values at the
    interval starts. Returns (k,) radians (inf when unknown or not provably below pi).
    """
    if mode not in ("QUATERNION", "AXIS_ANGLE"):
        # Euler: the rotation angle is at most the sum of the axis angle changes.
        return (hi - lo).sum(axis=1)
    with np.errstate(invalid="ignore"):
        if mode == "QUATERNION":
            # The played quaternion stays in the box; its angle to start's quaternion is
            # below pi as long as the box lies in start's open hemisphere.
            d = np.minimum(start * lo, start * hi).sum(axis=1)
            big = np.sqrt(np.maximum(lo * lo, hi * hi).sum(axis=1))
            cos_half = d / (np.linalg.norm(start, axis=1) * big)
            bound = 2.0 * np.arccos(np.clip(cos_half, -1.0, 1.0))
            return np.where(np.isfinite(d) & (cos_half > 0), bound, np.inf)
        # Axis-angle.
        d_angle = hi[:, 0] - lo[:, 0]
        a0 = start[:, 1:]
        d = np.minimum(a0 * lo[:, 1:], a0 * hi[:, 1:]).sum(axis=1)
        big = np.sqrt(np.maximum(lo[:, 1:] ** 2, hi[:, 1:] ** 2).sum(axis=1))
        cos_phi = d / (np.linalg.norm(a0, axis=1) * big)
        phi = np.arccos(np.clip(cos_phi, -1.0, 1.0))
        # d(R(a, n0), R(b, n)) <= |a - b| + 2 angle(n0, n) (bi-invariant metric).
        return np.where(np.isfinite(d) & (cos_phi > 0), d_angle + 2.0 * phi, np.inf)


def _evaluate(curves, table, static, times):
    """Channel values (len(times), len(table)) at ``times``: F-curves or static values."""
    out = np.empty((len(times), len(table)))
    tl = [float(t) for t in times]
    for col, (kind, comp, _, _) in enumerate(table):
        c = curves.get((kind, comp))
        if c is None:
            out[:, col] = static[(kind, comp)]
        else:
            ev = c.fcurve.evaluate
            out[:, col] = [ev(t) for t in tl]
    return out


def _key_values(curve, times, out):
    """Write the F-curve's values at ``times`` into ``out`` (len(times),).

    Where ``times`` hits one of the curve's own keys (and no modifier other than Cycles
    changes values: Cycles acts only outside the key range) that is the key's value, which
    is exactly what ``FCurve.evaluate`` returns there; every other time is evaluated.
    """
    co = curve.co
    kt = co[:, 0]
    if curve.other_modifiers or (len(kt) > 1 and not np.all(np.diff(kt) > _KEY_GAP)):
        hit = np.zeros(len(times), dtype=bool)
    else:
        pos = np.minimum(np.searchsorted(kt, times), len(kt) - 1)
        hit = kt[pos] == times
        out[hit] = co[pos[hit], 1]
    miss = np.flatnonzero(~hit)
    if miss.size:
        ev = curve.fcurve.evaluate
        out[miss] = [ev(t) for t in times[miss].tolist()]


def _values_to_rigid(values, mode):
    loc = values[..., 0:3]
    nr = conv.rotation_size(mode)
    rot = values[..., 3:3 + nr]
    scale = values[..., 3 + nr:6 + nr]
    return conv.compose_rigid(loc, conv.rotation_to_matrix(rot, mode)), scale, rot


def _rotation_step(ra, rb):
    """Rotation angle between matrices (...) — for thresholds only."""
    c = (np.einsum("...ij,...ij->...", ra, rb) - 1.0) / 2.0
    return np.arccos(np.clip(c, -1.0, 1.0))


class _Read:
    """One item's transform channels as read from Blender, before the numerical work."""

    __slots__ = ("item", "label", "action", "mode", "table", "static", "static_values",
                 "curves", "cols", "keyed", "times", "values")


def _read_channels(item, lookups=None) -> _Read:
    """Checks and F-curves of one item (see :func:`read_item`), as read from Blender.

    ``lookups``: an optional dict shared by the items of one read, in which the F-curves
    of a large action (an armature's) are looked up by path once for all its items.
    """
    label = item_label(item)
    id_data = item.id_data
    ad = id_data.animation_data
    action = ad.action if ad is not None else None
    _check_editable(item, label, action)
    mode = item.rotation_mode
    table = _channel_table(item, mode)
    nr = conv.rotation_size(mode)
    static_values = item.location[:] + getattr(item, _rotation_path(mode))[:] + item.scale[:]
    if not all(-_FLT_MAX < v < _FLT_MAX for v in static_values):
        bad = next(i for i, v in enumerate(static_values) if not -_FLT_MAX < v < _FLT_MAX)
        kind, comp, _, _ = table[bad]
        raise ChannelError(label, f"{kind}[{comp}] is not a finite number")
    static = {(kind, comp): v for (kind, comp, _, _), v in zip(table, static_values,
                                                              strict=True)}
    fcurves = item_fcurves(id_data) if action is not None else None
    found = None
    if lookups is not None and fcurves is not None and len(fcurves) > 2 * len(table):
        # After a few items of one action, one pass over all its F-curves is cheaper than
        # Blender's search (linear in the F-curves) for every channel of every item.
        key = id_data.as_pointer()
        seen = lookups.get(key, 0)
        if isinstance(seen, dict):
            found = seen
        elif seen >= _SEARCHES:
            found = lookups[key] = {(fc.data_path, fc.array_index): fc for fc in fcurves}
        else:
            lookups[key] = seen + 1
    if found is None:
        found = _find_fcurves(fcurves, table)
    curves = {}
    cols = []
    for col, (kind, comp, path, index) in enumerate(table):
        fc = found.get((path, index))
        c = None if fc is None else _read_curve(fc)
        if c is not None:
            curves[(kind, comp)] = c
            cols.append(col)
    keyed = {
        "location": tuple(("location", i) in curves for i in range(3)),
        "rotation": tuple(("rotation", i) in curves for i in range(nr)),
        "scale": tuple(("scale", i) in curves for i in range(3)),
    }
    r = _Read()
    r.item, r.label, r.action, r.mode, r.table = item, label, action, mode, table
    r.static, r.static_values, r.curves, r.cols, r.keyed = (
        static, static_values, curves, cols, keyed)
    return r


def _times_values(r: _Read):
    """Key times (union over the curves) and channel values of one read item, set on it.

    Raises :class:`ChannelError` for keys that are not finite or fewer than two key times.
    """
    read = list(r.curves.values())
    times = None
    gap = 0.0                  # smallest key spacing when every curve has the item's times
    if read:
        all_co = np.concatenate([c.co for c in read]) if len(read) > 1 else read[0].co
        if not _all_finite(all_co):
            for col, c in zip(r.cols, read, strict=True):
                bad = ~np.all(_finite(c.co), axis=1)
                if np.any(bad):
                    _, _, path, index = r.table[col]
                    frame, value = c.co[bad][0]
                    raise ChannelError(
                        r.label, f"the F-curve {path}[{index}] has a key that is not finite "
                        f"(frame {frame}, value {value})")
        k0 = len(read[0].co)
        if k0 > 1 and len(all_co) == k0 * len(read):
            # The usual case: every curve keyed at the same, well separated frames.
            kt = all_co[:, 0].reshape(len(read), k0)
            first = kt[0]
            gap = float(np.diff(first).min())
            if gap > _TIME_EPS and (len(read) == 1 or bool((kt == first).all())):
                times = first.copy()
                for c in read:
                    c.aligned = True
            else:
                gap = 0.0
        if times is None:
            all_t = np.sort(all_co[:, 0])
            keep = np.concatenate([[True], np.diff(all_t) > _TIME_EPS])
            times = all_t[keep]
            for c in read:
                c.aligned = len(c.co) == len(times) and np.array_equal(c.co[:, 0], times)
    else:
        times = np.zeros(0)
    n = len(times)
    if n < 2:
        what = "no keys" if n == 0 else "only one key"
        raise ChannelError(r.label, f"has {what} on its transform channels; at least two "
                           "are needed", too_few_keys=True)

    values = np.empty((n, len(r.table)))
    values[:] = r.static_values
    if gap > _KEY_GAP and not any(c.other_modifiers for c in read):
        values[:, r.cols] = all_co[:, 1].reshape(len(read), n).T
    else:
        for col, c in zip(r.cols, read, strict=True):
            _key_values(c, times, values[:, col])
    r.times, r.values = times, values


def _times_values_alike(entries) -> list:
    """:func:`_times_values` of items with the same keyed channels and key count per curve.

    The usual case, every curve of every item keyed at the item's own, well separated
    frames, is done for all items at once; any other item (and every item when a key is
    not finite) goes through :func:`_times_values`. Returns a ChannelError or None per item.
    """
    out: list = [None] * len(entries)
    curves = [c for e in entries for c in e.curves.values()]
    co = np.array([c.co for c in curves])
    nc = len(entries[0].cols)
    k0 = co.shape[1]
    rest = list(range(len(entries)))
    if k0 > 1 and _all_finite(co):
        co = co.reshape(len(entries), nc, k0, 2)
        kt = co[..., 0]
        first = kt[:, 0]
        gap = np.diff(first, axis=1).min(axis=1)
        same = (kt == first[:, None]).all(axis=(1, 2)) & (gap > _TIME_EPS)
        direct = same & (gap > _KEY_GAP) & ~np.array(
            [any(c.other_modifiers for c in e.curves.values()) for e in entries])
        rest = np.flatnonzero(~same).tolist()
        for b in np.flatnonzero(same).tolist():
            for c in entries[b].curves.values():
                c.aligned = True
        idx = np.flatnonzero(direct)
        if idx.size:
            values = np.empty((idx.size, k0, len(entries[0].table)))
            values[:] = np.array([entries[b].static_values for b in idx.tolist()])[:, None]
            values[:, :, entries[0].cols] = co[idx, :, :, 1].transpose(0, 2, 1)
            times = first[idx]
            for j, b in enumerate(idx.tolist()):
                entries[b].times, entries[b].values = times[j], values[j]
        for b in np.flatnonzero(same & ~direct).tolist():
            e = entries[b]
            e.times = first[b].copy()
            e.values = np.empty((k0, len(e.table)))
            e.values[:] = e.static_values
            for col, c in zip(e.cols, e.curves.values(), strict=True):
                _key_values(c, e.times, e.values[:, col])
    for b in rest:
        try:
            _times_values(entries[b])
        except ChannelError as err:
            out[b] = err
    return out


def _finish(entries, cyclic, sample_spins) -> list:
    """ItemKeys (or the ChannelError) of read items with one rotation mode and key count.

    The checks, the conversion to poses and the spin bounds run on all items at once; an
    item that fails a check is checked alone for its message.
    """
    mode = entries[0].mode
    nr = conv.rotation_size(mode)
    out: list = [None] * len(entries)
    values = np.stack([e.values for e in entries]) if len(entries) > 1 else entries[0].values[None]
    ok = _all_finite(values) and values[..., -3:].min() > 0 and (
        mode != "QUATERNION" or np.linalg.norm(values[..., 3:7], axis=-1).min() > 0)
    index = list(range(len(entries)))
    if not ok:
        index = []
        for i, e in enumerate(entries):
            try:
                _check_values(e.label, e.table, e.values, e.times, mode)
                index.append(i)
            except ChannelError as err:
                out[i] = err
        if not index:
            return out
        values = values[index]
    good = [entries[i] for i in index]
    poses, scales, rots = _values_to_rigid(values, mode)
    bounds = None
    if sample_spins:
        k = values.shape[1] - 1
        lo = np.empty((len(good), k, nr))
        hi = np.empty((len(good), k, nr))
        aligned = []
        for b, e in enumerate(good):
            rot = [e.curves.get(("rotation", r)) for r in range(nr)]
            if all(c is not None and c.aligned for c in rot):
                aligned.append(b)
            else:
                lo[b], hi[b] = _rotation_bounds(e.curves, e.static, e.times, nr)
        if aligned:
            lo[aligned], hi[aligned] = _aligned_boxes([good[b] for b in aligned], nr)
        bounds = _interval_bounds(mode, lo.reshape(-1, nr), hi.reshape(-1, nr),
                                  rots[:, :-1].reshape(-1, nr)).reshape(len(good), k)
    for b, (i, e) in enumerate(zip(index, good, strict=True)):
        try:
            out[i] = _item_keys(e, poses[b], scales[b], rots[b], cyclic,
                                None if bounds is None else bounds[b])
        except ChannelError as err:
            out[i] = err
    return out


def _item_keys(e: _Read, poses, scales, rot_values, cyclic, bound) -> ItemKeys:
    """Cyclic detection, the closing key and the spin samples of one item."""
    times, action = e.times, e.action
    n = len(times)
    frame_range_cyclic = None
    if cyclic == "AUTO":
        is_cyclic = any(c.cycles for c in e.curves.values())
        if not is_cyclic and action is not None:
            frame_range_cyclic = bool(action.use_cyclic and action.use_frame_range)
            is_cyclic = frame_range_cyclic
    else:
        is_cyclic = cyclic == "ON"
    period = None
    closing_dropped = False
    if is_cyclic:
        if _same_pose(poses[0], poses[-1], scales[0], scales[-1]):
            if n > 2:
                period = float(times[-1] - times[0])
                closing_dropped = True
            else:
                # One distinct pose (a propeller keyed 0 and 360 degrees): read as open, so
                # both keys are kept; the Cycles modifier keeps the result looping.
                is_cyclic = False
        else:
            span = float(times[-1] - times[0])
            period = span * n / (n - 1)
            if frame_range_cyclic is None and action is not None:
                frame_range_cyclic = bool(action.use_cyclic and action.use_frame_range)
            if frame_range_cyclic:
                rng = float(action.frame_end - action.frame_start)
                if rng > span + _TIME_EPS:
                    period = rng

    samples = None
    if bound is not None:
        samples = _segment_samples(
            e.label, e.curves, e.table, e.static, times, poses, e.mode,
            closed_extra=is_cyclic and not closing_dropped, bound=bound)

    if closing_dropped:
        times, poses, scales, rot_values = times[:-1], poses[:-1], scales[:-1], rot_values[:-1]
    return ItemKeys(
        item=e.item,
        label=e.label,
        times=times.copy(),
        poses=poses,
        scales=scales,
        segment_samples=samples,
        cyclic=is_cyclic,
        period=period,
        rotation_mode=e.mode,
        keyed=e.keyed,
        rotation_values=rot_values.copy(),
        static=e.static,
    )


def read_items(items, *, cyclic="AUTO", sample_spins=True) -> list:
    """:func:`read_item` of every item, the numerical work vectorized across items.

    Returns a list in the order of ``items``: the item's :class:`ItemKeys` or, for an item
    that cannot be read, the :class:`ChannelError` that :func:`read_item` raises (nothing
    is raised for it; too few keys included). The results are those of :func:`read_item`.
    """
    if cyclic not in ("AUTO", "ON", "OFF"):
        raise ValueError(f"cyclic must be 'AUTO', 'ON' or 'OFF', not {cyclic!r}")
    out: list = [None] * len(items)
    lookups: dict = {}
    alike: dict = {}
    for i, item in enumerate(items):
        try:
            r = _read_channels(item, lookups)
        except ChannelError as err:
            out[i] = err
            continue
        lens = {len(c.co) for c in r.curves.values()}
        shape = (len(r.table), tuple(r.cols), lens.pop() if len(lens) == 1 else -i - 1)
        alike.setdefault(shape, []).append((i, r))
    groups: dict = {}
    for members in alike.values():
        entries = [r for _, r in members]
        if len(entries) == 1 or not entries[0].cols:
            errors = []
            for r in entries:
                try:
                    _times_values(r)
                    errors.append(None)
                except ChannelError as err:
                    errors.append(err)
        else:
            errors = _times_values_alike(entries)
        for (i, r), err in zip(members, errors, strict=True):
            if err is not None:
                out[i] = err
            else:
                groups.setdefault((r.mode, len(r.times)), []).append((i, r))
    for group in groups.values():
        results = _finish([r for _, r in group], cyclic, sample_spins)
        for (i, _), res in zip(group, results, strict=True):
            out[i] = res
    return out


def read_item(item, *, cyclic="AUTO", sample_spins=True) -> ItemKeys:
    """Read the keyed transform channels of an object or pose bone.

    Key times are the union of the keyframe times of the transform F-curves (location,
    rotation in the item's rotation mode, scale); each channel's values there are what
    ``FCurve.evaluate`` gives (F-modifiers included): a key's own value where a curve has
    a key at that time and no modifier other than Cycles (which acts only outside the key
    range) changes values, ``FCurve.evaluate`` everywhere else; a channel without keys
    contributes its property value. Muted F-curves count as unkeyed.

    Cyclic (``cyclic="AUTO"``): a Cycles modifier on any transform F-curve, or an action
    marked cyclic with a manual frame range. ``"ON"`` / ``"OFF"`` force it. When cyclic and
    the last key repeats the first pose (within 1e-4), that closing key is dropped and
    ``period`` is its distance from the first key. Otherwise the closing interval is taken
    to be the action's manual cyclic frame range when that is longer than the keys span,
    else one mean key spacing: ``period = (t_last - t_first) * n / (n - 1)``. A cycle of a
    single distinct pose (two keys, the second repeating the first, e.g. a propeller keyed 0
    and 360 degrees) is read as open (``cyclic=False``): both keys are kept and the curves'
    Cycles modifiers keep the refined motion looping.

    Spins: for every interval (including the closing one when cyclic) whose played rotation
    cannot be proven below 0.9 pi from the F-curve control values (Bezier convex hull),
    the F-curves are sampled at m points (ends included) and ``segment_samples`` holds
    (intervals, m, 4, 4) rigid poses of the played motion; intervals below the bound are
    sampled too (the array is rectangular). m is at least 16 and grows until consecutive
    samples are at most pi/4 apart. ``None`` when no interval needs it (or
    ``sample_spins=False``).

    Raises :class:`ChannelError` (naming the item) for NaN/inf keys or values, zero or
    negative scale, zero quaternions, linked or non-editable data; with
    ``too_few_keys=True`` when there are fewer than two distinct key times.
    """
    result = read_items([item], cyclic=cyclic, sample_spins=sample_spins)[0]
    if isinstance(result, ChannelError):
        raise result
    return result


def _check_values(label, table, values, times, mode):
    if not _all_finite(values):
        r, c = np.argwhere(~_finite(values))[0]
        kind, comp, path, index = table[c]
        raise ChannelError(label, f"{path}[{index}] is not finite at frame {times[r]:g}")
    scale = values[:, -3:]
    if scale.min() <= 0:
        nonpos = scale <= 0
        comp = int(np.argmax(nonpos.any(axis=0)))
        r = int(np.argmax(nonpos[:, comp]))
        raise ChannelError(
            label, f"scale {'XYZ'[comp]} is {scale[r, comp]:g} at frame {times[r]:g}; "
            "scale must be positive")
    if mode == "QUATERNION":
        q = values[:, 3:7]
        zero = np.linalg.norm(q, axis=1) == 0
        if np.any(zero):
            raise ChannelError(
                label, f"the rotation quaternion is zero at frame {times[int(np.argmax(zero))]:g}")


def _same_pose(p0, p1, s0, s1) -> bool:
    ang = _rotation_step(p0[:3, :3], p1[:3, :3])
    size = max(1.0, float(np.abs(p0[:3, 3]).max()), float(np.abs(p1[:3, 3]).max()))
    dloc = float(np.abs(p0[:3, 3] - p1[:3, 3]).max())
    dscale = float(np.abs(np.log(s0) - np.log(s1)).max())
    return bool(ang < _CLOSE_ANGLE and dloc <= _CLOSE_REL * size and dscale < _CLOSE_REL)


def _rotation_bounds(curves, static, times, nr):
    """(lo, hi) (k, nr): bounds of each rotation channel on each key interval."""
    t0, t1 = times[:-1], times[1:]
    k = len(t0)
    lo = np.empty((k, nr))
    hi = np.empty((k, nr))
    for comp in range(nr):
        c = curves.get(("rotation", comp))
        if c is None:
            lo[:, comp] = hi[:, comp] = static[("rotation", comp)]
        else:
            lo[:, comp], hi[:, comp] = _channel_bounds(c, t0, t1)
    return lo, hi


def _segment_samples(label, curves, table, static, times, poses, mode, closed_extra, bound):
    """Poses sampled along the played motion of each key interval, or None (see read_item).

    ``bound`` (n - 1,): the upper bound of the rotation played on each key interval.
    """
    t0, t1 = times[:-1], times[1:]
    k = len(t0)
    need = bound >= _SAFE_ANGLE
    extra_need = False
    if closed_extra:
        # The closing interval (last key -> first key) is a jump in Blender; it is refined
        # along the short way, which only matters for the branch when it is near pi.
        extra_need = _rotation_step(poses[-1, :3, :3], poses[0, :3, :3]) >= _SAFE_ANGLE
    if not np.any(need) and not extra_need:
        return None
    finite = bound[need & np.isfinite(bound)]
    m = _SAMPLES
    if finite.size:
        m = int(np.clip(np.ceil(finite.max() / _MAX_SAMPLE_STEP) + 1, _SAMPLES, _MAX_SAMPLES))
    s = np.linspace(0.0, 1.0, m)
    while True:
        tt = (t0[:, None] + s[None, :] * (t1 - t0)[:, None]).ravel()
        sampled = _evaluate(curves, table, static, tt).reshape(k, m, -1)
        if not np.all(_finite(sampled)):
            raise ChannelError(label, "a transform F-curve evaluates to a value that is "
                               "not finite between two keys")
        rigid, _, _ = _values_to_rigid(sampled, mode)
        steps = _rotation_step(rigid[:, :-1, :3, :3], rigid[:, 1:, :3, :3])
        if m >= _MAX_SAMPLES or steps.max(initial=0.0) <= _MAX_SAMPLE_STEP:
            break
        m = min(2 * m - 1, _MAX_SAMPLES)
        s = np.linspace(0.0, 1.0, m)
    # The exact key poses at the ends (sampling may differ from them by rounding only).
    rigid[:, 0] = poses[:-1]
    rigid[:, -1] = poses[1:]
    if closed_extra:
        q0 = conv.matrix_to_quaternion(poses[-1, :3, :3])
        q1 = conv.matrix_to_quaternion(poses[0, :3, :3])
        qs = conv.quaternion_nlerp(q0, q1, s)
        loc = (1 - s)[:, None] * poses[-1, :3, 3] + s[:, None] * poses[0, :3, 3]
        closing = conv.compose_rigid(loc, conv.quaternion_to_matrix(qs))
        closing[0] = poses[-1]
        closing[-1] = poses[0]
        rigid = np.concatenate([rigid, closing[None]], axis=0)
    return rigid


# ---------------------------------------------------------------------------- writing


def _check_output(label, times, poses, scales):
    times = np.asarray(times, dtype=np.float64)
    poses = np.asarray(poses, dtype=np.float64)
    scales = np.asarray(scales, dtype=np.float64)
    m = len(times)
    if times.ndim != 1 or poses.shape != (m, 4, 4) or scales.shape != (m, 3):
        raise ChannelError(
            label, f"refined data has inconsistent shapes: times {times.shape}, poses "
            f"{poses.shape}, scales {scales.shape}")
    if m == 0:
        raise ChannelError(label, "no refined keys to write")
    if not (np.all(np.isfinite(times)) and np.all(np.isfinite(poses))
            and np.all(np.isfinite(scales))):
        raise ChannelError(label, "refined keys contain values that are not finite")
    if np.any(np.diff(times) <= 0):
        raise ChannelError(label, "refined key times are not strictly increasing")
    if np.any(scales <= 0):
        raise ChannelError(label, "refined scale is not positive")
    return times, poses, scales


def _rotation_reference(keys: ItemKeys):
    if keys.rotation_values is not None and len(keys.rotation_values):
        return np.asarray(keys.rotation_values[0], dtype=np.float64)
    return np.array(getattr(keys.item, _rotation_path(keys.rotation_mode))[:], dtype=np.float64)


def _euler_axes(order: str):
    return tuple("XYZ".index(a) for a in order)


def _continuous_rotations(mode, rs, lens, starts) -> np.ndarray:
    """``conv.matrix_to_rotation(R, mode, start)`` for every sequence, vectorized.

    ``rs`` (sum of lens, 3, 3): the sequences one after the other; ``starts`` one reference
    per sequence. Returns the channel values, the sequences one after the other.

    The sequences are converted as one: quaternion signs and Euler angles are then
    continuous across the joins too, and each sequence is moved back to its own start.
    Quaternions: the whole sequence's sign is chosen again (signs are exact). Euler: the
    first triple is ``matrix_to_euler(R_0, reference=start)`` (what the one-sequence
    conversion starts with); the rest follows by the sequence's own steps, with the middle
    angle's steps negated when the joined conversion took the other one of the two Euler
    solutions ``(a + pi, pi - b, c + pi)``. A sequence that starts in gimbal lock, and
    axis-angle, are converted one by one.
    """
    lens = np.asarray(lens)
    first = np.concatenate([[0], np.cumsum(lens)[:-1]])
    if len(lens) == 1 or mode == "AXIS_ANGLE":
        parts = [conv.matrix_to_rotation(rs[f:f + m], mode, start=st)
                 for f, m, st in zip(first.tolist(), lens.tolist(), starts, strict=True)]
        return parts[0] if len(parts) == 1 else np.concatenate(parts)
    ref = np.stack(starts)
    if mode == "QUATERNION":
        q = conv.matrix_to_quaternion(rs)
        x = conv.quaternion_continuous(q)
        kept = np.all(x[first] == q[first], axis=1)          # joined sign of each first q
        flip = np.sum(q[first] * ref, axis=1) < 0            # own sign choice, as one call
        factor = np.where(kept != flip, 1.0, -1.0)
        return x * np.repeat(factor, lens)[:, None]
    i, j, _ = _euler_axes(mode)
    x = conv.euler_continuous(rs, mode)
    r0 = rs[first]
    y0 = conv.matrix_to_euler(r0, mode, reference=ref)
    x0 = x[first]
    other = np.abs((x0[:, i] - y0[:, i] + np.pi) % (2 * np.pi) - np.pi) > 0.5 * np.pi
    steer = np.ones((len(lens), 3))
    steer[other, j] = -1.0
    out = np.repeat(y0, lens, axis=0) + (x - np.repeat(x0, lens, axis=0)) * np.repeat(
        steer, lens, axis=0)
    # Gimbal lock at a sequence's first matrix: its first angles depend on the start.
    locked = np.hypot(r0[:, i, i], r0[:, j, i]) < 1e-6
    for b in np.flatnonzero(locked).tolist():
        f, m = int(first[b]), int(lens[b])
        out[f:f + m] = conv.matrix_to_rotation(rs[f:f + m], mode, start=starts[b])
    return out


class _Plan:
    """What to write for one item: key times and, per keyed channel, its keys."""

    __slots__ = ("keys", "times", "channels", "cos", "group", "close")

    def __init__(self, keys, times, channels_, cos, group, close):
        self.keys = keys
        self.times = times
        self.channels = channels_   # [(data_path, index)]
        self.cos = cos              # per channel (2 m,) float32: frame, value of each key
        self.group = group          # F-curve group name for new F-curves
        self.close = close          # keys closer than _KEY_GAP: no FCurve.update()


def _item_channels(keys: ItemKeys, nr: int):
    """[(data_path, index)], value columns (location 0-2, rotation 3.., scale after) and
    the F-curve group of the keyed components of an item."""
    _, prefix, group = _paths(keys.item)
    chans, cols = [], []
    col = 0
    for kind, path in (("location", "location"),
                       ("rotation", _rotation_path(keys.rotation_mode)), ("scale", "scale")):
        size = nr if kind == "rotation" else 3
        flags = keys.keyed.get(kind, ())
        for comp in range(size):
            if comp < len(flags) and flags[comp]:
                chans.append((prefix + path, comp))
                cols.append(col + comp)
        col += size
    return chans, cols, group


def _group_plans(items, t, p, s, rot) -> list:
    """Plans of items of one rotation mode from their arrays one after the other.

    ``items`` [(keys, times, poses, scales)]; ``t`` (T,), ``p`` (T, 4, 4), ``s`` (T, 3),
    ``rot`` (T, nr) their times, poses, scales and rotation channel values. The (frame,
    value) pairs of every channel are made in one float32 array; each F-curve's keys are a
    contiguous piece of it.
    """
    nr = rot.shape[1]
    total = len(t)
    co = np.empty((6 + nr, total, 2), dtype=np.float32)
    co[:, :, 0] = t
    co[:, :, 1] = np.concatenate([p[:, :3, 3], rot, s], axis=1).T
    lens = [len(item[1]) for item in items]
    first = np.concatenate([[0], np.cumsum(lens)[:-1]]).astype(np.intp)
    # Smallest key spacing of each item (as stored, float32).
    step = np.full(total, np.inf, dtype=np.float32)
    step[:-1] = np.diff(co[0, :, 0])
    step[first[1:] - 1] = np.inf
    smallest = np.minimum.reduceat(step, first)
    plans = []
    for (keys, times, _, _), f, m, gap in zip(items, first.tolist(), lens, smallest.tolist(),
                                              strict=True):
        chans, cols, group = _item_channels(keys, nr)
        cos = [co[c, f:f + m].reshape(-1) for c in cols]
        plans.append(_Plan(keys, times, chans, cos, group, gap < _KEY_GAP))
    return plans


def _plan_one(keys: ItemKeys, times, poses, scales) -> _Plan:
    """Check and convert one item's output (no data changed)."""
    times, poses, scales = _check_output(keys.label, times, poses, scales)
    rot = conv.matrix_to_rotation(poses[:, :3, :3], keys.rotation_mode,
                                  start=_rotation_reference(keys))
    plan = _group_plans([(keys, times, poses, scales)], times, poses, scales, rot)[0]
    if not np.all(np.isfinite(rot)):
        raise ChannelError(keys.label, "refined rotation is not finite")
    return plan


def _plan_all(entries) -> list:
    """:func:`_plan_one` of every (keys, times, poses, scales) entry, vectorized across items.

    The checks run on all items at once; when one fails, the items are checked again one by
    one, so the error is the first item's first problem, as with :func:`_plan_one`.
    """
    arrays = []
    for keys, times, poses, scales in entries:
        t = np.asarray(times, dtype=np.float64)
        p = np.asarray(poses, dtype=np.float64)
        s = np.asarray(scales, dtype=np.float64)
        m = len(t)
        if t.ndim != 1 or m == 0 or p.shape != (m, 4, 4) or s.shape != (m, 3):
            return [_plan_one(*e) for e in entries]
        arrays.append((keys, t, p, s))
    if not arrays:
        return []
    t_all = np.concatenate([a[1] for a in arrays])
    p_all = np.concatenate([a[2] for a in arrays])
    s_all = np.concatenate([a[3] for a in arrays])
    lens = [len(a[1]) for a in arrays]
    first = np.concatenate([[0], np.cumsum(lens)[:-1]])
    steps = np.diff(t_all)
    steps[first[1:] - 1] = 1.0        # the joins between items
    if not (np.isfinite(t_all).all() and np.isfinite(p_all).all() and np.isfinite(s_all).all()
            and (steps > 0).all() and (s_all > 0).all()):
        return [_plan_one(*e) for e in entries]
    by_mode: dict = {}
    for idx, entry in enumerate(arrays):
        by_mode.setdefault(entry[0].rotation_mode, []).append(idx)
    plans = [None] * len(arrays)
    for mode, idxs in by_mode.items():
        if len(idxs) == len(arrays):
            t, p, s = t_all, p_all, s_all
        else:
            rows = np.concatenate([np.arange(first[i], first[i] + lens[i]) for i in idxs])
            t, p, s = t_all[rows], p_all[rows], s_all[rows]
        rot = _continuous_rotations(mode, p[:, :3, :3], [lens[i] for i in idxs],
                                    [_rotation_reference(arrays[i][0]) for i in idxs])
        if not np.isfinite(rot).all():
            return [_plan_one(*e) for e in entries]
        for i, plan in zip(idxs, _group_plans([arrays[i] for i in idxs], t, p, s, rot),
                           strict=True):
            plans[i] = plan
    return plans


def _backup(action, backups):
    key = action.session_uid
    if backups is not None and key in backups:
        return backups[key]
    copy = action.copy()
    copy.name = f"{action.name}.liesub_orig"
    copy.use_fake_user = True
    if backups is not None:
        backups[key] = copy
    return copy


def _write_plans(plans, keep_original, backups) -> int:
    """Write checked plans: per F-curve clear, add, two foreach_set and update()."""
    targets: dict = {}          # id_data pointer -> (fcurves, channelbag, {(path, index): fc})
    ipo: dict = {}              # key count -> LINEAR interpolation array
    written = 0
    for plan in plans:
        if not plan.channels:
            continue
        id_data = plan.keys.item.id_data
        ad = id_data.animation_data
        if keep_original and ad is not None and ad.action is not None:
            _backup(ad.action, backups)
        tid = id_data.as_pointer()
        target = targets.get(tid)
        if target is None:
            fcurves, bag = _ensure_fcurve_collection(id_data)
            target = (fcurves, bag, {(fc.data_path, fc.array_index): fc for fc in fcurves})
            targets[tid] = target
        fcurves, bag, by_path = target
        m = len(plan.times)
        lin = ipo.get(m)
        if lin is None:
            lin = ipo[m] = np.full(m, _LINEAR, dtype=np.int32)
        # Keys closer than 0.01 frame would be merged by FCurve.update(): then it is not
        # called (the keys are sorted already) and the handles are put on the keys.
        close = plan.close
        for (path, index), co in zip(plan.channels, plan.cos, strict=True):
            fc = by_path.get((path, index))
            if fc is None:
                fc = by_path[(path, index)] = _new_fcurve(fcurves, bag, path, index, plan.group)
            # keyframe_points.add gives AUTO_CLAMPED handles (whatever the preferences say)
            # and tags the animation for re-evaluation; update() places the handles, which
            # LINEAR playback does not use but the editors and a later switch to Bezier do.
            kp = fc.keyframe_points
            kp.clear()
            kp.add(m)
            kp.foreach_set("co", co)
            kp.foreach_set("interpolation", lin)
            if close:
                kp.foreach_set("handle_left", co)
                kp.foreach_set("handle_right", co)
            else:
                fc.update()
            written += m
    return written


def write_item(keys: ItemKeys, times, poses, scales, *, keep_original=True,
               backups: dict | None = None) -> int:
    """Write dense keys for the keyed components of one item; returns the keys written.

    ``times`` (m,), ``poses`` (m, 4, 4) rigid, ``scales`` (m, 3). Only the components that
    ``keys.keyed`` marks as keyed are written (their F-curves' keys are replaced; their
    modifiers, e.g. Cycles, are kept; F-curves are created when missing, and so are the
    action and, on 4.4+, the slot). Rotation is written in ``keys.rotation_mode``: Euler
    and axis-angle continuous starting nearest to the first key's channel values (spins keep
    growing), quaternions sign-continuous with the sign of the first key. Interpolation is
    LINEAR, keys are set in bulk (``foreach_set``). Everything is checked before anything is
    changed.

    ``keep_original``: the item's action is first copied, as "<action>.liesub_orig" with a
    fake user, so the original keys are kept. ``backups`` (optional dict, shared across the
    items of one run): an action already copied in this run is not copied again, so items
    that share an action (pose bones of one armature, objects on slots of one action) get
    one copy holding the original keys of all of them.
    """
    ad = keys.item.id_data.animation_data
    _check_editable(keys.item, keys.label, ad.action if ad is not None else None)
    plan = _plan_one(keys, times, poses, scales)
    return _write_plans([plan], keep_original, backups)


def write_items(entries, *, keep_original=True) -> int:
    """Write several items: ``entries`` is an iterable of (keys, times, poses, scales).

    All outputs are checked first, and every item's data is checked to be editable, so
    nothing is written when one is bad; each action is copied at most once. Returns the
    total number of keys written.
    """
    entries = list(entries)
    plans = _plan_all(entries)
    for plan in plans:
        ad = plan.keys.item.id_data.animation_data
        _check_editable(plan.keys.item, plan.keys.label, ad.action if ad is not None else None)
    return _write_plans(plans, keep_original, {})
