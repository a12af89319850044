"""Fitted bones in their armature: the error that a bone's fit and the fits of its parent
bones make together.

The fit holds its tolerance on each item's own channels. A bone fitted with its parent
moves with the parent's fitted motion, so in the armature it is off by both errors: the
parent's rotation error turns the bone about the parent's head (over the bone's distance
from it), and the parent's distance error moves it. :func:`chain_errors` measures that, on
every dense frame, from the dense and the fitted motion the fit already holds: a bone's
pose in the space of its topmost fitted ancestor's parent is the product, down the chain,
of each bone's rest offset from its parent and its channels (``matrix_basis``).

Parent bones fitted in an earlier run count too (:func:`earlier_fits`): their dense keys
and the motion they play now (their fit, or its controls edited and refined again) stand in
for a fit of this run, so that one bone fitted again later is held under its parents as
they play.

The error in the armature (:func:`measure`) is ACL's object-space error with a shell
distance: the worst distance, over the dense frames, of a few virtual points carried by the
bone, between its pose under the fits and under the dense keys, and the worst angle between
its orientations. The points are the bone's head, its tail (the shell distance is the bone's
length, along its Y axis) and the heads of its child bones at rest (the joints it carries:
a child keyed by rotation alone has its head where its parent puts it). An object carries
its origin only. Its space is the one its topmost fitted ancestor's channels are applied in
(the armature's for a root bone; the parent's world for an object), in millimetres in the
scene through that space's stretch.

Objects parented to objects (parent type Object) chain the same way, their parent inverse
matrix standing in for the rest offset.

That product is Blender's pose for bones that inherit rotation and scale in full and have
no constraints; it is checked against Blender's own pose matrices at the current frame, and
chains where it differs (constraints, other inherit options) get no figure, nor do chains
whose bones have different dense frames or scales that change over time (the fit does not
fit scale), or a fitted bone above an unfitted one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import bpy
import numpy as np

from ...core.groups import SO3, get_group
from ..controls import links as controls
from ..items import ChannelError
from ..read.keys import read_items

__all__ = ["Earlier", "Measure", "armature_message", "attach", "chain_errors",
           "chain_message", "dense_points", "depth", "earlier_fits", "fitted_chain",
           "fitted_parent", "in_armature", "item_key", "lever", "measure"]


@dataclass(slots=True)
class _Played:
    refined: np.ndarray        # (n, 4, 4): the poses it plays at its dense keys' times


@dataclass(slots=True)
class Earlier:
    """A bone fitted before this run, as the chain needs it: its dense keys (``keys``,
    :class:`.read.ItemKeys`), what it plays at their times (``fit.refined``, as a fit plan
    has it) and the millimetres of one unit of its channels."""

    keys: object
    fit: _Played
    mm_per_unit: float


def _played_at(played, keys) -> np.ndarray | None:
    """The poses of ``played`` (the keys a bone plays: its refined keys, which a fit puts on
    every dense key) at the times of ``keys``, or None when some dense key time has no key
    there."""
    if isinstance(played, ChannelError):
        return None
    t = np.asarray(played.times)
    i = np.clip(np.searchsorted(t, keys.times - 1e-4), 0, len(t) - 1)
    if np.any(np.abs(t[i] - keys.times) > 1e-4):
        return None
    return np.asarray(played.poses)[i]


def earlier_fits(items, options, mm_per_unit) -> dict:
    """``{(armature pointer, bone name): Earlier}`` of the parent bones of the pose bones of
    ``items`` that are not among them and that a fit made before drives (they play its
    refinement, not their controls under Edit Controls): their dense keys read as the
    run reads its items (``options.cyclic``, ``options.rotation_path``), and what they play
    at those times, all of them in two reads. ``mm_per_unit(bone)``: the millimetres of one
    unit of its channels."""
    run = {(pb.id_data.as_pointer(), pb.name) for pb in items
           if isinstance(pb, bpy.types.PoseBone)}
    seen, found = set(run), []      # found: (key, bone, (dense action, slot))
    index = controls.generated_index()
    for pb in items:
        if not isinstance(pb, bpy.types.PoseBone):
            continue
        arm, parent = pb.id_data.as_pointer(), pb.parent
        while parent is not None:
            key = (arm, parent.name)
            if key not in seen:
                seen.add(key)
                source = _fitted_source(parent, index)
                if source is not None:
                    found.append((key, parent, source))
            parent = parent.parent
    if not found:
        return {}
    bones = [bone for _, bone, _ in found]
    kw = dict(cyclic=options.cyclic, rotation_path=options.rotation_path)
    dense = read_items(bones, actions=[source for _, _, source in found], **kw)
    played = read_items(bones, **kw)
    out = {}
    for (key, bone, _), keys, now in zip(found, dense, played, strict=True):
        refined = None if isinstance(keys, ChannelError) else _played_at(now, keys)
        if refined is not None:
            out[key] = Earlier(keys, _Played(refined), float(mm_per_unit(bone)))
    return out


def _fitted_source(pb, index):
    """``(dense action, slot)`` of a bone that plays the refinement of a fit, or None."""
    link = controls.link_of(pb, index)
    if link is None or not link.playing_generated:
        return None
    dense = controls.dense_of(link.control)
    if dense is None or controls.fit_record(link.control, link.key) is None:
        return None
    return dense, link.slot


def item_key(item) -> tuple:
    """``(id pointer, bone name)`` of a pose bone, ``(object pointer, None)`` of an object."""
    if isinstance(item, bpy.types.PoseBone):
        return item.id_data.as_pointer(), item.name
    return item.as_pointer(), None


def _parent(item):
    """The item whose motion moves ``item``'s channels' space: a pose bone's parent bone,
    an object's parent object (parent type Object), else None."""
    if isinstance(item, bpy.types.PoseBone):
        return item.parent
    return item.parent if item.parent is not None and item.parent_type == "OBJECT" else None


def _offset(pb) -> np.ndarray:
    """The bone's rest pose in its parent's rest frame (the armature's for a root); an
    object's parent inverse matrix (identity without a parent)."""
    if not isinstance(pb, bpy.types.PoseBone):
        if pb.parent is None:
            return np.eye(4)
        return np.array(pb.matrix_parent_inverse, dtype=np.float64)
    rest = np.array(pb.bone.matrix_local, dtype=np.float64)
    if pb.parent is None:
        return rest
    return np.linalg.solve(np.array(pb.parent.bone.matrix_local, dtype=np.float64), rest)


def _points(item) -> np.ndarray:
    """``(k, 4)`` homogeneous virtual points of an item in its own pose frame: a bone's head,
    its tail (its length along Y) and its child bones' heads at rest; an object's origin."""
    pts = [(0.0, 0.0, 0.0, 1.0)]
    if isinstance(item, bpy.types.PoseBone):
        pts.append((0.0, float(item.bone.length), 0.0, 1.0))
        pts.extend((*_offset(child)[:3, 3], 1.0) for child in item.children)
    return np.array(pts, dtype=np.float64)


def lever(item) -> float:
    """The distance from an item's head to its farthest virtual point (its tail or a child
    bone's head, :func:`_points`), in the units of its pose frame: an angle error ``a`` of
    its own moves that point by about ``a`` times it. 0 for an object."""
    return float(np.linalg.norm(_points(item)[:, :3], axis=1).max())


def _matrix(item) -> np.ndarray:
    """Blender's pose of the item at the current frame: a bone's pose matrix (armature
    space), an object's world matrix."""
    if isinstance(item, bpy.types.PoseBone):
        return np.array(item.matrix, dtype=np.float64)
    return np.array(item.matrix_world, dtype=np.float64)


def _basis(poses, scales) -> np.ndarray:
    """Channel matrices ``[[R, t], [0, 1]] @ diag(s, 1)`` (n, 4, 4)."""
    out = np.array(poses, dtype=np.float64, copy=True)
    out[:, :3, :3] *= np.asarray(scales, dtype=np.float64)[:, None, :]
    return out


def _followed(chain) -> bool:
    """The product of rest offsets and channels gives Blender's pose matrix of the chain's
    first item at the current frame."""
    product = np.eye(4)
    for pb in reversed(chain):
        product = product @ _offset(pb) @ np.array(pb.matrix_basis, dtype=np.float64)
    top = _parent(chain[-1])
    if top is None and not isinstance(chain[-1], bpy.types.PoseBone) and (
            chain[-1].parent is not None or len(chain[-1].constraints)):
        return False        # parented other than to an object, or constrained
    outer = np.eye(4) if top is None else _matrix(top)
    want = _matrix(chain[0])
    if not isinstance(chain[0], bpy.types.PoseBone) and any(
            len(ob.constraints) for ob in chain):
        return False
    return bool(np.abs(outer @ product - want).max() <= 1e-4 * max(1.0, np.abs(want).max()))


def fitted_chain(pb, fitted: dict) -> list | None:
    """The item and its fitted ancestors up to the first that is not fitted, or None when a
    fitted item lies above that one (its motion would be needed too)."""
    chain, parent = [pb], _parent(pb)
    while parent is not None and item_key(parent) in fitted:
        chain.append(parent)
        parent = _parent(parent)
    while parent is not None:
        if item_key(parent) in fitted:
            return None
        parent = _parent(parent)
    return chain


def fitted_parent(item, fitted: dict):
    """The fit (FitPlan or Earlier) of the item's parent, or None when it is not fitted."""
    parent = _parent(item)
    return None if parent is None else fitted.get(item_key(parent))


def depth(item) -> int:
    """How many parents (bones, or objects) an item has: fit parents first."""
    n, parent = 0, _parent(item)
    while parent is not None:
        n, parent = n + 1, _parent(parent)
    return n


def in_armature(keys, group, differences, done: dict):
    """``(poses, differences, parent labels)``: the channel poses that keep the item of
    ``keys`` at its dense pose in the armature (or its parent object's world) under the
    fitted motion of its fitted parents (``done``: ``{item_key: FitPlan or Earlier}`` of
    the items fitted so far), ``C_j @ pose_j`` with ``C = O^-1 Pf^-1 Pd O`` (``O`` the
    item's rest offset or parent inverse, ``Pd`` / ``Pf`` the parents' chain under the
    dense / fitted motion); the location is kept where it is not keyed (only the rotation
    can make up for the parents there). None for an item without a fitted parent; for one
    that cannot be held, why (a string): a fitted item above an unfitted one, a chain that
    the product does not follow (see the module docstring), a scale that is not uniform or
    other dense frames."""
    pb = keys.item
    if _parent(pb) is None:
        return None
    chain = fitted_chain(pb, done)
    if chain is None:
        return "an unfitted item lies between it and a fitted parent"
    if len(chain) < 2:
        return None                   # no parent of it is fitted (in this run or before)
    parents = [done[item_key(b)] for b in chain[1:]]
    for s in [keys.scales] + [p.keys.scales for p in parents]:
        if np.ptp(s) > 1e-9 * max(1.0, float(np.abs(s).max())):
            return "a scale in its chain is animated or not uniform"
    if any(not np.array_equal(p.keys.times, keys.times) for p in parents):
        return "its fitted parents have other dense frames"
    if not _followed(chain):
        return ("its chain has constraints or inherit options that the fit does not "
                "follow")
    dense, fit = _products(parents, chain[1:])
    offset = _offset(pb)
    C = np.linalg.solve(offset, np.linalg.solve(fit, dense) @ offset)
    u, _, vt = np.linalg.svd(C[:, :3, :3])
    C[:, :3, :3] = u @ vt                  # rigid up to rounding: made exactly so
    poses = C @ keys.poses
    fixed = ~np.asarray(keys.keyed["location"], dtype=bool)
    poses[:, :3, 3][:, fixed] = keys.poses[:, :3, 3][:, fixed]
    if differences is not None:
        G = get_group(group)
        rel = G.compose(G.inverse(poses[:-1]), poses[1:])
        if keys.cyclic:
            rel = np.concatenate((rel, G.compose(G.inverse(poses[-1:]), poses[:1])))
        differences = G.log_near(rel, differences)
    return poses, differences, [p.keys.label for p in parents]


def _products(plans, bones):
    """``(dense, fit)`` (n, 4, 4): down the chain ``bones`` (the bone first, as
    :func:`fitted_chain` lists them) with their fit ``plans``, the product of each bone's rest
    offset and its channels under the dense and under the fitted motion."""
    dense = fit = np.eye(4)
    for p, b in zip(reversed(plans), reversed(bones), strict=True):
        offset = _offset(b)
        dense = dense @ offset @ _basis(p.keys.poses, p.keys.scales)
        fit = fit @ offset @ _basis(p.fit.refined, p.keys.scales)
    return dense, fit


def dense_points(keys, done: dict, mm_per_unit: float):
    """The dense motion of the virtual points of the item of ``keys`` in the armature
    (see the module docstring), under the dense keys of its fitted parents (``done``):
    ``(poses, millimetres per unit)``, ``poses`` (k, n, 4, 4) the item's dense poses with
    each point as origin, in the space of its topmost fitted ancestor's parent; None where
    that is not Blender's pose (as :func:`measure`). ``mm_per_unit``: the item's own (used
    when it has no fitted parent)."""
    chain = fitted_chain(keys.item, done)
    if chain is None:
        return None
    own = [fitted.keys for fitted in (done[item_key(b)] for b in chain[1:])]
    if any(not np.array_equal(k.times, keys.times) for k in own) or any(
            np.ptp(k.scales, axis=0).max() > 1e-9 for k in [keys, *own]):
        return None
    if not _followed(chain):
        return None
    dense = np.eye(4)
    for k, b in zip(reversed([keys, *own]), reversed(chain), strict=True):
        dense = dense @ _offset(b) @ _basis(k.poses, k.scales)
    rigid = dense.copy()        # the orientation, without the scales down the chain
    u, _, vt = np.linalg.svd(dense[:, :3, :3])
    rigid[:, :3, :3] = u @ vt
    out = np.repeat(rigid[None], len(_points(keys.item)), axis=0)
    out[:, :, :3, 3] = np.einsum("nij,kj->kni", dense, _points(keys.item))[..., :3]
    return out, (done[item_key(chain[-1])].mm_per_unit if len(chain) > 1 else mm_per_unit)


@dataclass(slots=True)
class Measure:
    """An item's worst error in the armature (see the module docstring): millimetres (at
    its virtual points) and degrees, the dense frames where they are, and the labels of
    its fitted parents (empty for a root or an object without fitted parent)."""

    distance: float
    angle: float
    head: float             # millimetres at its head alone
    joints: float           # millimetres at its child bones' heads (0 without children)
    frame_distance: float
    frame_angle: float
    parents: list


def measure(plan, fitted: dict) -> Measure | None:
    """The worst error in the armature of the item of ``plan`` (a FitPlan) under its own fit
    and the fits of its fitted parents (``fitted``: ``{item_key: FitPlan or Earlier}``), or
    None where the product of the chain is not Blender's pose (see the module docstring),
    its items have other dense frames or a scale that changes."""
    chain = fitted_chain(plan.keys.item, {**fitted, item_key(plan.keys.item): plan})
    if chain is None:
        return None
    own = [plan] + [fitted[item_key(b)] for b in chain[1:]]
    times = plan.keys.times
    if any(not np.array_equal(p.keys.times, times) for p in own) or any(
            np.ptp(p.keys.scales, axis=0).max() > 1e-9 for p in own):
        return None
    if not _followed(chain):
        return None
    dense, fit = _products(own, chain)
    pts = _points(plan.keys.item)                                   # (k, 4)
    gap = np.einsum("nij,kj->nki", fit - dense, pts)[..., :3]       # (n, k, 3)
    far = np.linalg.norm(gap, axis=2).max(axis=1)                   # (n,)
    rel = np.linalg.solve(dense[:, :3, :3], fit[:, :3, :3])
    u, _, vt = np.linalg.svd(rel)
    turn = np.linalg.norm(SO3.log(u @ vt), axis=1)
    a, b = int(np.argmax(far)), int(np.argmax(turn))
    mm = own[-1].mm_per_unit
    head = float(np.linalg.norm(gap[:, 0], axis=1).max())
    joints = float(np.linalg.norm(gap[:, 2:], axis=2).max()) if len(pts) > 2 else 0.0
    return Measure(float(far[a]) * mm, math.degrees(float(turn[b])), head * mm, joints * mm,
                   float(times[a]), float(times[b]), [p.keys.label for p in own[1:]])


def chain_errors(plans, earlier=None) -> dict:
    """``{id(plan): (millimetres, degrees, parent labels)}`` for every fitted pose bone of
    ``plans`` with a fitted parent bone among them: the worst distance of its head and
    angle, over its dense frames, between its pose under the fits and under the dense keys
    in the space of its topmost fitted ancestor's parent (millimetres in the scene through
    that space's stretch). Chains that the product does not follow (see the module
    docstring) are left out. ``earlier``: :func:`earlier_fits`, parent bones fitted before
    (no figure of their own)."""
    own_plans = {item_key(p.keys.item): p for p in plans}
    fitted = {**(earlier or {}), **own_plans}
    out = {}
    for plan in own_plans.values():
        chain = fitted_chain(plan.keys.item, fitted)
        if chain is None or len(chain) < 2:
            continue
        own = [fitted[item_key(b)] for b in chain]
        times = own[0].keys.times
        if any(not np.array_equal(p.keys.times, times) for p in own) or any(
                np.ptp(p.keys.scales, axis=0).max() > 1e-9 for p in own):
            continue
        if not _followed(chain):
            continue
        dense, fit = _products(own, chain)
        distance = float(np.linalg.norm(fit[:, :3, 3] - dense[:, :3, 3], axis=1).max())
        rel = np.linalg.solve(dense[:, :3, :3], fit[:, :3, :3])
        u, _, vt = np.linalg.svd(rel)
        turn = np.linalg.norm(SO3.log(u @ vt), axis=1)
        out[id(plan)] = (distance * own[-1].mm_per_unit, math.degrees(float(turn.max())),
                         [p.keys.label for p in own[1:]])
    return out


def attach(plans, earlier=None) -> None:
    """Set ``plan.chain`` (:func:`chain_errors`) and ``plan.armature`` (:func:`measure`) of
    the fit plans."""
    found = chain_errors(plans, earlier)
    fitted = {**(earlier or {}), **{item_key(p.keys.item): p for p in plans}}
    for plan in plans:
        plan.chain = found.get(id(plan))
        plan.armature = measure(plan, fitted)


def chain_message(rep, chain, held: bool) -> str | None:
    """The warning of an item fitted on its channels alone whose pose in the armature
    (``chain``: millimetres, degrees, the labels of its fitted parents) is off by more than
    the tolerance it was fitted to (``held``: it was fitted in the armature; its own
    message is :func:`armature_message`)."""
    if held:
        return None
    mm, deg, parents = chain
    used = (rep.fit_tolerance_distance, rep.fit_tolerance_angle)
    if mm <= used[0] * (1 + 1e-3) and deg <= used[1] * (1 + 1e-3):
        return None
    return (f"{rep.label}: {mm:.3g} mm and {deg:.3g} degrees from its dense motion in the "
            f"armature, where the fits of its parents ({', '.join(parents)}) add to "
            f"its own (the tolerance, {used[0]:.3g} mm and {used[1]:.3g} degrees, holds on "
            "its own channels (Channels Alone); turn Channels Alone off to hold it there)")


def armature_message(rep, plan) -> str | None:
    """The note or warning of an item held in the armature (``plan.armature``, a
    :class:`Measure`): ``(True, note)`` when it was fitted again with a tightened tolerance
    and holds, ``(False, warning)`` when it does not hold (what was held instead), else
    None."""
    m, goal = plan.armature, plan.goal
    if m is None or goal is None:
        return None
    held = m.distance <= goal[0] * (1 + 1e-3) and m.angle <= goal[1] * (1 + 1e-3)
    used = plan.fit.tolerance
    own = (f"its own tolerance tightened to {float(used[0]) * plan.mm_per_unit:.3g} mm and "
           f"{math.degrees(float(used[1])):.3g} degrees")
    if held:
        if not plan.tightened:
            return None
        return True, (f"{rep.label}: held within {goal[0]:.3g} mm and {goal[1]:.3g} degrees "
                      f"in the armature ({m.distance:.3g} mm, {m.angle:.3g} degrees at its "
                      f"head, tail and joints), {own}")
    why = ""
    if m.head > goal[0] * (1 + 1e-3) and not any(plan.keys.keyed["location"]):
        why = (f"; its head, {m.head:.3g} mm off, is where the fits of its parents "
               f"({', '.join(m.parents)}) put it (it has no location keys)")
    elif plan.tightened:
        why = f" after {plan.tightened} refits with {own}"
    return False, (f"{rep.label}: not held in the armature: {m.distance:.3g} mm at frame "
                   f"{m.frame_distance:g} and {m.angle:.3g} degrees at frame "
                   f"{m.frame_angle:g} (head, tail and joints) against {goal[0]:.3g} mm and "
                   f"{goal[1]:.3g} degrees{why}")
