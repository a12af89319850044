"""One fit run: items and options -> dense keys read, controls fitted, written, refined ->
a :class:`.run.Report` with the fit fields (:data:`.run.FIT_FIELDS`).

The implementation of :func:`liesub_addon.api.fit`; the operator ``anim.liesub_fit`` and
``batch --fit`` call :func:`fit_with`. The steps are :mod:`.fit.plan`'s (read and fit)
and :mod:`.fit.write`'s (write the controls into fit actions), followed by
:func:`.run.refine_with` on the fitted items (their controls refined into generated
actions). Atomic: when an item fails nothing is written; when the refinement is refused the
fit's writes are undone.
"""

from __future__ import annotations

import math
import time

import bpy

from ...options import FIT
from ...run_options import Options
from ..controls import links as controls
from ..items import ChannelError
from ..refine.messages import first_few, scheme_verdict
from ..report import Report, new_report, not_planned, settle
from ..run import make_options, refine_with, resolve_items
from . import chains
from . import plan as fitting
from . import write as fit_write


def fit(items, **options) -> Report:
    """Fit control poses to the dense keys of ``items`` (objects, pose bones or
    ``(armature, bone name)`` pairs) with the options given by name (the option table's
    refine options that a fit uses, and ``fit_distance`` in millimetres at the scene's unit
    scale, ``fit_angle`` in degrees, ``fit_above_noise``, ``fit_count``, ``fit_impacts``,
    ``fit_impact_threshold``, ``fit_overhang``, ``fit_channels_alone``: off, bones and
    child objects are held in the armature, :func:`.fit.plan.plan_steps`; its deprecated
    opposite ``fit_in_armature`` still works); the others take the table's defaults for
    the fit (scheme FOUR_POINT, group SO3_R3, ends EXTRAPOLATE; REFLECT with a scheme that
    is not interpolatory, when no ends are given). The fitted controls
    become the items' control keys (a fit action ``"<dense>.fit"``) and their refinement
    plays (its generated action); :func:`.run.control_step` ``"restore"`` plays the dense keys
    again. Returns a :class:`Report` (``operation`` ``"fit"``, the fit fields of each item:
    :data:`.run.FIT_FIELDS`). Raises ValueError naming a bad or unknown option, and TypeError /
    ValueError for a bad item, before anything is read.
    """
    opts = make_options(operation="fit", **options)
    return fit_with(resolve_items(items), opts)


def fit_with(items, options: Options, *, progress=None, scene=None,
             cancel=None) -> Report:
    """Fit control poses to the dense keys of objects and pose bones with
    :class:`~liesub_addon.blender.refine.Options` (not checked against the table again);
    ``progress(i)`` is called after item i is fitted; ``scene`` gives the unit scale of
    the distance tolerance (default: the context's scene); ``cancel()`` returning True
    stops the fit with :class:`~liesub_addon.core.fit.FitCancelled`, nothing written. See
    :func:`liesub_addon.api.fit` and :func:`fit_steps` (the same, one item at a time).
    """
    return fitting.drive(fit_steps(items, options, scene=scene, cancel=cancel), progress,
                         cancel)


def fit_steps(items, options: Options, *, scene=None, cancel=None):
    """:func:`fit_with` as a generator, for a run that shows its progress and can be
    cancelled: yields ``(items fitted, items in all, label of the item being fitted or
    None)`` between the fits of single items, and returns the :class:`Report`. Everything
    is computed before anything is written: closed before it returns
    (``generator.close()``, Esc in the operator), it has written nothing (the run's
    single-user copies are undone)."""
    start = time.perf_counter()
    controls.adopt_slotless_records()
    scene = scene if scene is not None else bpy.context.scene
    report, scheme = new_report(items, options, FIT)
    reports = report.items
    if items:
        yield from _run(items, reports, options, scene, cancel)
    _finish(report, options, scheme)
    report.seconds = time.perf_counter() - start
    return report


def _run(items, reports, options, scene, cancel=None):
    try:
        outcomes, shared = yield from fitting.plan_steps(items, options, scene, cancel)
    except ChannelError as err:     # a shared action refused: the run is refused
        named = [rep for rep in reports if rep.label == err.label] or reports[:1]
        for rep in reports:
            rep.status = "failed" if rep is named[0] else "not_written"
        named[0].errors.append(str(err))
        return
    by_item = {id(item): o for item, o in zip(shared.items, outcomes, strict=True)}
    plans, followers = [], []
    for item, rep in zip(items, reports, strict=True):
        outcome = by_item.get(id(item))
        if outcome is None:          # plays a fitted item's F-curves (one action)
            leader = next(shared.items[i] for i, labels in shared.followers.items()
                          if rep.label in labels)
            outcome = by_item[id(leader)]
            if isinstance(outcome, fitting.FitPlan):
                followers.append((outcome, item))
                _fill(rep, outcome)
                rep.notes.append(f"fitted once with {outcome.keys.label} (one action)")
                continue
        if outcome is fitting.NOT_FITTED:
            rep.status = "not_written"
        elif isinstance(outcome, fitting.FitPlan):
            _fill(rep, outcome)
            plans.append((rep, outcome))
        else:
            not_planned(rep, outcome)
    if any(rep.status == "failed" for rep in reports) or not plans:
        shared.copies.undo()
        for rep, _ in plans:
            rep.status = "not_written"
        for _, item in followers:
            reports[items.index(item)].status = "not_written"
        return
    try:
        written = fit_write.write_fits([p for _, p in plans], options, followers)
    except ChannelError as err:
        for rep, _ in plans:
            rep.status = "not_written"
        failed = next((rep for rep, _ in plans if rep.label == err.label), plans[0][0])
        failed.status = "failed"
        failed.errors.append(str(err))
        return
    fitted = [p.keys.item for _, p in plans] + [item for _, item in followers]
    per_item = [fitting.plan_options(p, options) for _, p in plans] + [
        fitting.plan_options(leader, options) for leader, _ in followers]
    refined = refine_with(fitted, fitting.refine_options(options), scene=scene,
                          per_item=per_item)
    by_label = {r.label: r for r in refined.items}
    if refined.status in ("failed", "nothing"):
        fit_write.undo(written)
        for item in fitted:
            rep = reports[items.index(item)]
            done = by_label.get(rep.label)
            rep.status = "failed" if done is not None and done.errors else "not_written"
            if done is not None:
                rep.errors.extend(done.errors)
        if not any(rep.status == "failed" for rep in reports):
            first = reports[items.index(fitted[0])]
            first.status = "failed"
            first.errors.append(f"{first.label}: its fitted controls could not be refined "
                                f"({refined.message})")
        return
    for item in fitted:
        rep = reports[items.index(item)]
        done = by_label[rep.label]
        rep.keys_written = done.keys_written
        rep.cyclic = done.cyclic
        rep.notes.extend(n for n in done.notes if n not in rep.notes)
        rep.warnings.extend(done.warnings)


def _fill(rep, plan) -> None:
    """The fit fields of an item's report."""
    record = fit_write.fit_summary(plan)
    keys = plan.keys
    rep.keys_read = len(keys.times)
    rep.rotation_mode = keys.rotation_mode
    rep.cyclic = bool(keys.cyclic)
    rep.group = plan.group
    rep.sign_flips = int(keys.sign_flips)
    if plan.note:
        rep.notes.append(plan.note)
    if plan.choice is not None:   # fit_model AUTO: the model chosen, and why
        rep.notes.append(f"{rep.label}: Auto chose {plan.choice.reason}")
    for name, value in record.items():
        setattr(rep, name, value)
    noise = _noise_message(rep, plan)
    if noise is not None:
        (rep.notes if noise[0] else rep.warnings).append(noise[1])
    chain = None if plan.chain is None else chains.chain_message(rep, plan.chain, plan.held)
    if chain is not None:
        rep.warnings.append(chain)
    held = chains.armature_message(rep, plan)
    if held is not None:
        (rep.notes if held[0] else rep.warnings).append(held[1])
    if not rep.fit_met:
        rep.warnings.append(
            f"{rep.label}: the tolerance is not met: {rep.fit_error_distance:.3g} mm at frame "
            f"{rep.fit_frame_distance:g}, {rep.fit_error_angle:.3g} degrees at frame "
            f"{rep.fit_frame_angle:g} (tolerance {plan.tolerance[0]:g} mm, "
            f"{plan.tolerance[1]:g} degrees)" + (
                "; more control poses would" if plan.count_given else ""))


def _noise_message(rep, plan) -> tuple[bool, str] | None:
    """``(True, note)`` when the tolerance was counted from noise that matters, ``(False,
    warning)`` when noise beyond the tolerance was fitted as motion, else None."""
    noise, (mm, deg) = plan.fit.noise, plan.tolerance
    worst = (noise.worst_translation * plan.mm_per_unit, math.degrees(noise.worst_rotation))
    jitter = (f"{rep.label}: its dense keys jitter by about {rep.fit_noise_distance:.2g} mm "
              f"and {rep.fit_noise_angle:.2g} degrees (noise)")
    if fitting.noise_counted(_used(rep), plan.tolerance):
        return True, (f"{jitter}; the tolerance counts from it: {_raised(rep, plan.tolerance)}")
    if worst[0] <= mm and worst[1] <= deg:  # (counted or not, too small to mention)
        return None
    return False, (f"{jitter}, more than the tolerance leaves room for: the fit follows the "
                   f"noise ({rep.fit_controls} control poses); turn on Above the Noise, or "
                   f"raise the tolerance to about {mm + worst[0]:.2g} mm and "
                   f"{deg + worst[1]:.2g} degrees")


def _raised(rep, asked) -> str:
    """The tolerance asked for and the one used, ``asked`` in millimetres and degrees."""
    return (f"raised from the {asked[0]:.3g} mm and {asked[1]:.3g} degrees asked to "
            f"{rep.fit_tolerance_distance:.3g} mm and {rep.fit_tolerance_angle:.3g} degrees")


def _used(rep) -> tuple[float, float]:
    """The tolerance an item's fit used (millimetres, degrees)."""
    return rep.fit_tolerance_distance, rep.fit_tolerance_angle


def _describe(rep, options) -> str:
    text = (f"{rep.label} {rep.fit_controls} control poses for {rep.fit_dense_keys} keys, "
            f"worst {rep.fit_error_distance:.3g} mm at frame {rep.fit_frame_distance:g}, "
            f"{rep.fit_error_angle:.3g} degrees at frame {rep.fit_frame_angle:g}")
    if fitting.noise_counted(_used(rep), (options.fit_distance, options.fit_angle)):
        text += (f" (tolerance {_raised(rep, (options.fit_distance, options.fit_angle))}, "
                 "above its noise)")
    if rep.fit_splits:
        text += ", split at frame" + ("s " if len(rep.fit_splits) > 1 else " ") + ", ".join(
            f"{f:g}" for f in rep.fit_splits)
    return text


def _finish(report: Report, options, scheme) -> None:
    fitted = settle(report, "fitted", "no selected item has dense keys enough")
    if not fitted:
        return
    report.keys_written = sum(r.keys_written for r in fitted)
    report.notes.extend(n for r in fitted for n in r.notes)
    n = len(fitted)
    described = [_describe(r, options) for r in fitted if r.fit_controls is not None]
    text = f"Fitted {n} item{'s' if n != 1 else ''}: " + first_few(described, "items")
    text += f"; {options.label()} {scheme_verdict(scheme)}"
    warnings = [w for r in fitted for w in r.warnings]
    if warnings:
        text += "; " + first_few(warnings, "warnings")
    report.message = text
