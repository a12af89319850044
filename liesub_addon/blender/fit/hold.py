"""Holding a fitted item in its armature: the Blender side's checks and refits around
:mod:`.chains` (which measures the errors there), for :func:`.plan.plan_steps`.

- :func:`refuse_bad_bones` and :func:`partial_keys`: a capture's bones that cannot be held
  under their fitted parents (no dense keys, or keys on other frames than the parents').
- :func:`armature_goal`: the tolerance an item is held to in the armature (Above the Noise,
  plus the noise of its dense motion there; no less than its fitted parent's).
- :func:`first_tolerance`: the angle of an item's first fit, no more than the distance
  tolerance allows at its tail and its child bones' heads.
- :func:`tightened_tolerance`: where the error measured in the armature exceeds that goal,
  or its joints take more than :data:`JOINT_SHARE` of it, the item is fitted again with its
  own tolerance reduced by the measured ratio, at most :data:`MAX_TIGHTEN` times.
"""

from __future__ import annotations

import math

import bpy
import numpy as np

from ...core.fit import noise_level
from ..items import ChannelError
from . import chains

__all__ = ["AIM", "JOINT_SHARE", "MAX_TIGHTEN", "NAMED", "armature_goal", "first_tolerance",
           "partial_keys", "refuse_bad_bones", "tightened_tolerance"]

#: Frames (or bones) named in a note, at most.
NAMED = 5
#: Refits of one item with a tightened tolerance, at most, to hold it in the armature.
MAX_TIGHTEN = 4
#: A refit aims this far inside the tolerance (of the error measured in the armature).
AIM = 0.9
#: The share of the distance tolerance a bone leaves its child bones at their heads (the
#: joints it carries): the rest is theirs, for their own fits.
JOINT_SHARE = 0.75


def first_tolerance(item, own) -> tuple[float, float]:
    """The item's own tolerance for its first fit in the armature: ``own`` (its channels'
    units, radians), its angle no more than its share of the distance tolerance at its
    farthest virtual point (:func:`.chains.lever`: its tail or a child's head), aimed
    :data:`AIM` inside, so that the angle the channels allow does not move that point out
    of the tolerance. What its parents add is left to :func:`tightened_tolerance`."""
    arm = chains.lever(item)
    if arm <= 0.0:
        return own
    return (own[0], min(own[1], AIM * JOINT_SHARE * own[0] / arm))


def tightened_tolerance(m, goal, own, tightened: int, keys) -> tuple[float, float] | None:
    """The item's own tolerance for its next fit, or None when this one is kept: held in
    the armature (``m``, its :class:`.chains.Measure`, within ``goal`` and its joints within
    :data:`JOINT_SHARE` of it; None: nothing measured), tightened :data:`MAX_TIGHTEN` times
    already, or its head off by its parents' doing (no keyed location to make up for it).
    ``own`` is reduced by the measured ratio (of the part of the distance its own fit adds
    to where its parents put its head), aiming :data:`AIM` inside."""
    if m is None or tightened == MAX_TIGHTEN or (
            m.distance <= goal[0] * (1 + 1e-6) and m.angle <= goal[1] * (1 + 1e-6)
            and m.joints <= JOINT_SHARE * goal[0]):
        return None
    if m.head > goal[0] * (1.0 + 1e-6) and not any(keys.keyed["location"]):
        return None     # its head is its parents' doing: it cannot make up for it
    shrink = AIM / (m.angle / goal[1]) if m.angle > goal[1] else 1.0
    if m.distance > goal[0]:
        shrink = min(shrink, AIM * max(goal[0] - m.head, 0.1 * goal[0])
                     / max(m.distance - m.head, 1e-12))
    if m.joints > JOINT_SHARE * goal[0]:
        shrink = min(shrink, AIM * JOINT_SHARE * goal[0] / m.joints)
    return (own[0] * shrink, own[1] * shrink)


def armature_goal(keys, done, options, tol, mm_unit, own) -> tuple[float, float]:
    """The tolerance an item is held to in the armature, ``(mm, degrees)``: the one asked
    for; Above the Noise, plus the worst noise of its dense motion there (of each of its
    virtual points, :func:`.chains.dense_points`: a parent's jitter moves its children),
    and no less than its fitted parent's (whose fit moves it) nor its own channels'
    (``own``)."""
    asked = (float(options.fit_distance), float(options.fit_angle))
    if not options.fit_above_noise:
        return asked
    goal = own
    found = chains.dense_points(keys, done, mm_unit)
    if found is not None:
        poses, mm_top = found
        worst = [noise_level(keys.times, P, "SO3xR3",
                             tolerance=(asked[0] / mm_top, tol[1]),
                             impact_threshold=float(options.fit_impact_threshold)).worst
                 for P in poses]
        goal = (max(goal[0], asked[0] + max(w[0] for w in worst) * mm_top),
                max(goal[1], asked[1] + math.degrees(worst[0][1])))
    parent = chains.fitted_parent(keys.item, done)    # a plan of this run (an Earlier has no goal)
    if getattr(parent, "goal", None) is not None:
        goal = (max(goal[0], parent.goal[0]), max(goal[1], parent.goal[1]))
    return goal


def refuse_bad_bones(todo, out, good) -> None:
    """A capture's bones that cannot be held in their armature: a bone without dense keys
    (none, or too few) whose armature has other bones in the fit is refused, naming it
    (its children would be held under a motion it does not have)."""
    fitted = {}
    for _, keys in good:
        if isinstance(keys.item, bpy.types.PoseBone):
            fitted.setdefault(keys.item.id_data.as_pointer(), []).append(keys.label)
    for i, item in enumerate(todo):
        bad = out[i]
        if not (isinstance(item, bpy.types.PoseBone) and isinstance(bad, ChannelError)
                and bad.reason == "too_few_keys"):
            continue
        others = fitted.get(item.id_data.as_pointer())
        if others:
            out[i] = ChannelError(
                bad.label, f"{bad.message}: the other bones of its "
                f"armature ({', '.join(others[:NAMED])}{' ...' if len(others) > NAMED else ''}"
                ") are fitted in the armature; key it on the capture's frames, leave it out, "
                "or turn on Channels Alone", "no_keys")


def partial_keys(keys, done) -> ChannelError:
    """The error of an item keyed on other frames than its fitted parents (keys on some
    frames only)."""
    chain = chains.fitted_chain(keys.item, done) or [keys.item]
    parent = done[chains.item_key(chain[1])] if len(chain) > 1 else None
    t, mine = (parent.keys.times if parent is not None else keys.times), keys.times
    missing = np.setdiff1d(np.round(t, 6), np.round(mine, 6))
    where = (f"; none at frame{'s' if len(missing) > 1 else ''} "
             + ", ".join(f"{f:g}" for f in missing[:NAMED])
             + (" ..." if len(missing) > NAMED else "")) if len(missing) else ""
    name = parent.keys.label if parent is not None else "its parents"
    return ChannelError(keys.label, f"has keys on {len(mine)} frames ({mine[0]:g} to "
                        f"{mine[-1]:g}), its parent {name} on {len(t)} ({t[0]:g} to "
                        f"{t[-1]:g}){where}: keys on some frames only cannot be held in the "
                        "armature; key every frame of the capture, or turn on Channels "
                        "Alone", "partial_keys")
