"""Write fitted control poses: step 2 of fitting (see :mod:`.plan`).

:func:`write_fits` writes the control poses of :class:`.plan.FitPlan` s into each owner's
*fit action* ``"<dense>.fit"`` (a copy of the dense action, made once; :mod:`.controls`),
records the fit there (:func:`fit_summary`'s figures and the options) and makes the owner
play it. The dense action is not changed (it gets a fake user). :func:`undo` puts back
what :func:`write_fits` changed when a later step fails.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import bpy
import numpy as np

from .. import compat
from ..controls import links as controls
from ..items import ChannelError
from ..write.keys import write_items

__all__ = ["Written", "fit_summary", "undo", "write_fits"]


@dataclass(slots=True)
class Written:
    """What :func:`write_fits` changed (for :func:`undo`)."""

    created: list = field(default_factory=list)     # fit actions made
    assigned: list = field(default_factory=list)    # (id_data, action before, slot)
    fake_users: list = field(default_factory=list)  # (dense action, flag before)
    copies: object = None




def fit_summary(plan) -> dict:
    """The report's fit fields of a plan (:data:`.run.FIT_FIELDS`): errors in millimetres
    at the scene's unit scale and degrees, frames of the dense keys; the noise (per axis)
    and the tolerance used (the one asked for, plus the noise's worst above the noise)."""
    fit, times = plan.fit, plan.keys.times
    goal = plan.goal or (float(fit.tolerance[0]) * plan.mm_per_unit,
                         math.degrees(float(fit.tolerance[1])))
    arm = plan.armature
    return {
        "fit_controls": int(fit.count),
        "fit_dense_keys": len(times),
        "fit_error_distance": float(fit.error_translation) * plan.mm_per_unit,
        "fit_frame_distance": float(fit.time_translation),
        "fit_error_angle": math.degrees(float(fit.error_rotation)),
        "fit_frame_angle": float(fit.time_rotation),
        "fit_splits": [float(times[j]) for j in fit.splits.tolist()],
        # refitted tighter to hold it in the armature: met where the tolerance used holds
        "fit_met": bool(fit.met) if not plan.tightened else bool(
            float(fit.error_translation) * plan.mm_per_unit <= goal[0] * (1 + 1e-6)
            and math.degrees(float(fit.error_rotation)) <= goal[1] * (1 + 1e-6)),
        "fit_noise_distance": float(fit.noise.translation) * plan.mm_per_unit,
        "fit_noise_angle": math.degrees(float(fit.noise.rotation)),
        "fit_tolerance_distance": goal[0],
        "fit_tolerance_angle": goal[1],
        "fit_chain_distance": None if plan.chain is None else float(plan.chain[0]),
        "fit_chain_angle": None if plan.chain is None else float(plan.chain[1]),
        "fit_armature_distance": None if arm is None else arm.distance,
        "fit_armature_angle": None if arm is None else arm.angle,
        "fit_armature_frame_distance": None if arm is None else arm.frame_distance,
        "fit_armature_frame_angle": None if arm is None else arm.frame_angle,
        "fit_armature_met": None if arm is None else bool(
            arm.distance <= goal[0] * (1 + 1e-3) and arm.angle <= goal[1] * (1 + 1e-3)),
        "fit_tightened": int(plan.tightened),
        "fit_model_choice": None if plan.choice is None else {
            **plan.choice.record(), "seconds": float(plan.choice.seconds)},
    }


def _fit_record(plan, options) -> dict:
    summary = fit_summary(plan)
    return {
        "dense_keys": summary["fit_dense_keys"],
        "controls": summary["fit_controls"],
        "splits": summary["fit_splits"],
        # where the refinement is cut: every piece boundary (impacts and the ends of rests)
        "cuts": [float(plan.keys.times[p.first]) for p in plan.fit.pieces[1:]],
        # the refinement is played over the dense keys' frames only (controls past them)
        "crop": ([float(plan.keys.times[0]), float(plan.keys.times[-1])]
                 if plan.fit.times[0] < plan.keys.times[0] or
                 plan.fit.times[-1] > plan.keys.times[-1] else []),
        "error_distance": summary["fit_error_distance"],
        "frame_distance": summary["fit_frame_distance"],
        "error_angle": summary["fit_error_angle"],
        "frame_angle": summary["fit_frame_angle"],
        "met": int(summary["fit_met"]),
        "noise_distance": summary["fit_noise_distance"],
        "noise_angle": summary["fit_noise_angle"],
        "tolerance_distance": summary["fit_tolerance_distance"],
        "tolerance_angle": summary["fit_tolerance_angle"],
        "fit_distance": float(options.fit_distance),
        "fit_angle": float(options.fit_angle),
        "fit_above_noise": int(bool(options.fit_above_noise)),
        "fit_in_armature": int(not options.fit_channels_alone),
        "fit_channels_alone": int(bool(options.fit_channels_alone)),
        "fit_count": int(options.fit_count),
        "fit_impacts": int(bool(options.fit_impacts)),
        "fit_impact_threshold": float(options.fit_impact_threshold),
        "fit_overhang": int(bool(options.fit_overhang)),
        "fit_model": options.fit_model,
        **({} if plan.choice is None else _model_record(plan.choice)),
        "group_fitted": plan.group,
        "label": plan.keys.label,
        # a bone fitted with its parent bones: its error in the armature (.chains)
        **({} if plan.chain is None else {"chain_distance": float(plan.chain[0]),
                                          "chain_angle": float(plan.chain[1])}),
        **({} if plan.armature is None else {
            "armature_distance": summary["fit_armature_distance"],
            "armature_angle": summary["fit_armature_angle"],
            "armature_met": int(summary["fit_armature_met"])}),
    }


def _model_record(choice) -> dict:
    """The fit record's fields of the model Auto chose (plain values: ID properties)."""
    m = choice.model
    return {"model_scheme": m.scheme, "model_degree": int(m.degree), "model_group": m.group,
            "model_ends": m.ends, "model_overhang": int(m.overhang),
            "model_rounds": int(m.rounds), "model_numbers": int(choice.numbers),
            "model_reason": choice.reason}


def write_fits(plans, options, followers=()) -> Written:
    """Write the fitted control poses of ``plans`` into their owners' fit actions, record
    the fits and make the owners play them (see the module docstring). ``followers``:
    ``(leader plan, item)`` pairs of items playing a leader's F-curves (every user of one
    action selected), which play its fit action too. Raises ChannelError (nothing left
    changed) when a write is refused."""
    done = Written(copies=plans[0].copies if plans else None)
    index = controls.generated_index()
    actions: dict = {}      # owner pointer -> (fit action, slot)
    for plan in plans:
        owner = plan.keys.item.id_data
        if owner.as_pointer() in actions:
            continue
        link = controls.link_of(plan.keys.item, index)
        fit_action = link.control if link is not None and controls.dense_of(
            link.control) is not None else None
        if fit_action is None:
            fit_action = _new_fit_action(plan.dense, done)
        actions[owner.as_pointer()] = (fit_action, plan.slot)

    def destination(id_data):
        action, slot = actions[id_data.as_pointer()]
        fcurves, bag = compat.action_fcurves(action, slot, ensure=True)
        if fcurves is None:
            raise ChannelError(id_data.name, f"the action '{action.name}' has no slot "
                               f"'{slot}'", "no_slot")
        return fcurves, bag

    try:
        write_items([(p.keys, *_written_controls(p)) for p in plans], keep_original=False,
                    destination=destination, controls=True)
    except ChannelError:
        undo(done)
        raise
    for plan in plans:
        fit_action, slot = actions[plan.keys.item.id_data.as_pointer()]
        controls.set_fit_record(fit_action, controls.record_key(plan.keys.item, slot),
                                _fit_record(plan, options))
    owners = {}
    for plan in plans:
        owners[plan.keys.item.id_data.as_pointer()] = (plan.keys.item.id_data,
                                                       actions[plan.keys.item.id_data
                                                               .as_pointer()])
    for leader, item in followers:
        owners.setdefault(item.id_data.as_pointer(), (
            item.id_data, (actions[leader.keys.item.id_data.as_pointer()][0],
                           compat.assigned_slot(item.id_data))))
    for id_data, (fit_action, slot) in owners.values():
        ad = id_data.animation_data
        playing = ad.action if ad is not None else None
        if playing is None or (playing != fit_action
                               and controls.source_of(playing) != fit_action):
            done.assigned.append((id_data, playing, slot))
            compat.assign_action(id_data, fit_action, slot)
    return done


def _written_controls(plan) -> tuple:
    """``(times, poses, scales, None, differences)`` of the control keys written. A closed
    fit of dense keys that closed their cycle with a key repeating the first pose gets
    that closing key too (the first pose one period later), so that the control keys, and
    the refined keys after them, span the period as the dense keys did: Blender's Cycles
    modifier loops a curve over its keys' range."""
    fit = plan.fit
    if not (fit.closed and plan.keys.closing_key):
        return fit.times, fit.poses, plan.scales, None, fit.differences
    return (np.append(fit.times, fit.times[0] + fit.period),
            np.concatenate((fit.poses, fit.poses[:1])),
            np.concatenate((plan.scales, plan.scales[:1])), None, fit.differences)


def _new_fit_action(dense, done: Written):
    """A fit action for ``dense``: its copy, linked back to it (the dense action gets a fake
    user)."""
    if dense.library is not None or not dense.is_editable:
        raise ChannelError(dense.name, "the action is linked or not editable", "linked")
    action = dense.copy()
    controls.unlink(action)
    action.name = dense.name + controls.FIT_SUFFIX
    action.use_fake_user = False
    action[controls.DENSE] = dense
    action[controls.DENSE_FAKE_USER] = int(dense.use_fake_user)
    action[controls.FITS] = {}
    done.created.append(action)
    done.fake_users.append((dense, dense.use_fake_user))
    dense.use_fake_user = True
    return action


def undo(done: Written) -> None:
    """Put back what :func:`write_fits` changed (the owners' actions, the fit actions made,
    the dense actions' fake users) and the run's single-user copies."""
    for id_data, action, slot in reversed(done.assigned):
        compat.assign_action(id_data, action, slot)
    for action in reversed(done.created):
        bpy.data.actions.remove(action)
    for dense, flag in done.fake_users:
        dense.use_fake_user = flag
    done.assigned.clear()
    done.created.clear()
    if done.copies is not None:
        done.copies.undo()
