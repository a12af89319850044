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

__all__ = ["Earlier", "attach", "chain_errors", "chain_message", "depth", "earlier_fits",
           "in_armature"]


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


def _offset(pb) -> np.ndarray:
    """The bone's rest pose in its parent's rest frame (the armature's for a root)."""
    rest = np.array(pb.bone.matrix_local, dtype=np.float64)
    if pb.parent is None:
        return rest
    return np.linalg.solve(np.array(pb.parent.bone.matrix_local, dtype=np.float64), rest)


def _basis(poses, scales) -> np.ndarray:
    """Channel matrices ``[[R, t], [0, 1]] @ diag(s, 1)`` (n, 4, 4)."""
    out = np.array(poses, dtype=np.float64, copy=True)
    out[:, :3, :3] *= np.asarray(scales, dtype=np.float64)[:, None, :]
    return out


def _followed(chain) -> bool:
    """The product of rest offsets and channels gives Blender's pose matrix of the chain's
    first bone at the current frame."""
    product = np.eye(4)
    for pb in reversed(chain):
        product = product @ _offset(pb) @ np.array(pb.matrix_basis, dtype=np.float64)
    top = chain[-1].parent
    outer = np.eye(4) if top is None else np.array(top.matrix, dtype=np.float64)
    want = np.array(chain[0].matrix, dtype=np.float64)
    return bool(np.abs(outer @ product - want).max() <= 1e-4 * max(1.0, np.abs(want).max()))


def _chain(pb, fitted: dict) -> list | None:
    """The bone and its fitted ancestors up to the first that is not fitted, or None when a
    fitted bone lies above that one (its motion would be needed too)."""
    arm = pb.id_data.as_pointer()
    chain, parent = [pb], pb.parent
    while parent is not None and (arm, parent.name) in fitted:
        chain.append(parent)
        parent = parent.parent
    while parent is not None:
        if (arm, parent.name) in fitted:
            return None
        parent = parent.parent
    return chain


def depth(item) -> int:
    """How many parent bones a pose bone has (0 for an object): fit parents first."""
    n, parent = 0, item.parent if isinstance(item, bpy.types.PoseBone) else None
    while parent is not None:
        n, parent = n + 1, parent.parent
    return n


def in_armature(keys, group, differences, done: dict):
    """``(poses, differences, parent labels)``: the channel poses that keep the bone of
    ``keys`` at its dense pose in the armature under the fitted motion of its fitted parent
    bones (``done``: ``{(armature pointer, bone name): FitPlan}`` of the bones fitted so
    far), ``C_j @ pose_j`` with ``C = O^-1 Pf^-1 Pd O`` (``O`` the bone's rest offset,
    ``Pd`` / ``Pf`` the parents' chain under the dense / fitted motion); the location is
    kept where it is not keyed (only the rotation can make up for the parents there). None
    for an object or a root bone; for a bone that cannot be held, why (a string): no
    fitted parent, a fitted bone above an unfitted one, a chain that the product does not
    follow (see the module docstring), a scale that is not uniform or other dense frames."""
    pb = keys.item
    if not isinstance(pb, bpy.types.PoseBone) or pb.parent is None:
        return None
    chain = _chain(pb, done)
    if chain is None:
        return "an unfitted bone lies between it and a fitted parent bone"
    if len(chain) < 2:
        return "no parent bone of it is fitted (in this run or before)"
    arm = pb.id_data.as_pointer()
    parents = [done[(arm, b.name)] for b in chain[1:]]
    for s in [keys.scales] + [p.keys.scales for p in parents]:
        if np.ptp(s) > 1e-9 * max(1.0, float(np.abs(s).max())):
            return "a scale in its chain is animated or not uniform"
    if any(not np.array_equal(p.keys.times, keys.times) for p in parents):
        return "its fitted parent bones have other dense frames"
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
    :func:`_chain` lists them) with their fit ``plans``, the product of each bone's rest
    offset and its channels under the dense and under the fitted motion."""
    dense = fit = np.eye(4)
    for p, b in zip(reversed(plans), reversed(bones), strict=True):
        offset = _offset(b)
        dense = dense @ offset @ _basis(p.keys.poses, p.keys.scales)
        fit = fit @ offset @ _basis(p.fit.refined, p.keys.scales)
    return dense, fit


def chain_errors(plans, earlier=None) -> dict:
    """``{id(plan): (millimetres, degrees, parent labels)}`` for every fitted pose bone of
    ``plans`` with a fitted parent bone among them: the worst distance and angle, over its
    dense frames, between its pose under the fits and under the dense keys in the space of
    its topmost fitted ancestor's parent (millimetres in the scene through that space's
    stretch). Chains that the product does not follow (see the module docstring) are left
    out. ``earlier``: :func:`earlier_fits`, parent bones fitted before (no figure of their
    own)."""
    own_plans = {(p.keys.item.id_data.as_pointer(), p.keys.item.name): p for p in plans
                 if isinstance(p.keys.item, bpy.types.PoseBone)}
    fitted = {**(earlier or {}), **own_plans}
    out = {}
    for plan in own_plans.values():
        chain = _chain(plan.keys.item, fitted)
        if chain is None or len(chain) < 2:
            continue
        arm = chain[0].id_data.as_pointer()
        own = [fitted[(arm, b.name)] for b in chain]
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
    """Set ``plan.chain`` of the fit plans whose bones have a figure (:func:`chain_errors`)."""
    found = chain_errors(plans, earlier)
    for plan in plans:
        plan.chain = found.get(id(plan))


def chain_message(rep, chain, held: bool) -> str | None:
    """The warning of a bone whose armature pose (``chain``: millimetres, degrees, the
    labels of its fitted parents) is off by more than the tolerance it was fitted to;
    ``held``: it was fitted in the armature (``fit_in_armature``)."""
    mm, deg, parents = chain
    used = (rep.fit_tolerance_distance, rep.fit_tolerance_angle)
    if mm <= used[0] * (1 + 1e-3) and deg <= used[1] * (1 + 1e-3):
        return None
    if held:   # only its rotation could make up for its parents (no location keys)
        return (f"{rep.label}: {mm:.3g} mm and {deg:.3g} degrees from its dense motion in "
                f"the armature: it has no location keys, so only its rotation makes up for "
                f"the fits of its parent bones ({', '.join(parents)}); a smaller angle "
                "tolerance holds them closer")
    return (f"{rep.label}: {mm:.3g} mm and {deg:.3g} degrees from its dense motion in the "
            f"armature, where the fits of its parent bones ({', '.join(parents)}) add to "
            f"its own (the tolerance, {used[0]:.3g} mm and {used[1]:.3g} degrees, holds on "
            "each bone's own channels; turn on In the Armature to hold it there)")
