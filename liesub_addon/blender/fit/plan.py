"""Fit control poses to dense keys: the Blender side of :func:`liesub_addon.core.fit_controls`.

The steps of ``anim.liesub_fit``, :func:`liesub_addon.api.fit` and ``batch --fit``:

1. :func:`plan_fits` reads each item's dense keys through :mod:`.read` (from its dense
   action when it was fitted before), with the spin-aware differences of
   :func:`.refine.item_groups` (angles written within +-180 degrees read the short way:
   :func:`unwrap_steps`), and fits control poses to them in the core (the scheme,
   rounds, group and end rule of the options; tolerance in millimetres at the scene's
   unit scale and degrees, held in the scene: divided by the scale of the space the
   item's channels are in, :func:`space_scale`; split at impacts). Nothing is changed
   yet; an item with a problem gets the :class:`.items.ChannelError` naming it. Items
   with fitted parents are held in the armature (:mod:`.hold`, :mod:`.chains`).
2. :func:`.write.write_fits` writes the fitted control poses into each owner's *fit action*
   ``"<dense>.fit"`` (a copy of the dense action, made once; :mod:`.controls`), records the
   fit there and makes the owner play it. The dense action is not changed (it gets a fake
   user).
3. The fit action is then an ordinary control action: the controls are refined through
   :mod:`.derive` into its generated action (whole-frame keys, no holds, cut at the fit's
   splits), so Edit Controls, Apply, Restore and Freeze work as for any refined item;
   Restore of a fitted item plays the dense action again (:func:`.derive.restore`).

:func:`.write.undo` puts back what :func:`.write.write_fits` changed when a later step
fails.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import bpy
import numpy as np

from ...core.fit import FitCancelled, default_overhang, fit_controls, noise_level
from ...core.groups import get_group
from ...core.model import candidates, carried_differences, choose_model
from .. import compat
from ..controls import links as controls
from ..items import ChannelError, item_label, parent_matrix, parent_static
from ..read.keys import read_items
from ..read.scope import resolve_shared
from ..refine import plan as refine
from ..refine.groups import choose_group
from . import chains, hold
from .hold import NAMED, armature_goal, partial_keys, refuse_bad_bones, tightened_tolerance

#: Noise whose worst is below this share of a tolerance goes unmentioned (report, panel).
NOISE_SHARE = 0.1

__all__ = ["NOISE_SHARE", "NOT_FITTED", "FitPlan", "dense_source", "drive", "max_turn",
           "model_options", "noise_counted", "plan_fits", "plan_options", "plan_steps",
           "refine_options", "tolerance", "unwrap_steps"]


#: The outcome of an item left unfitted because another item refuses the run (a fit run
#: writes nothing when an item fails: the others are not fitted, their reports say
#: ``not_written``).
NOT_FITTED = "not fitted: another item refuses the run"


def noise_counted(used, asked) -> bool:
    """The tolerance used, ``(mm, degrees)``, lies above the one asked for by a share that
    matters (:data:`NOISE_SHARE`): the fit counted it from the dense keys' noise."""
    grow = 1.0 + NOISE_SHARE
    return used[0] >= grow * asked[0] or used[1] >= grow * asked[1]


@dataclass(slots=True, eq=False)
class FitPlan:
    """One item's dense keys and the control poses fitted to them."""

    keys: object               # read.ItemKeys of the dense keys
    group: str                 # core group fitted in
    note: str | None
    fit: object                # core FitResult
    scales: np.ndarray         # (m, 3) scales at the control times
    dense: object              # the dense action
    slot: str
    copies: object = None      # scope.Copies of the run
    tolerance: tuple = (1.0, 0.5)  # (millimetres, degrees) asked for
    count_given: bool = False
    mm_per_unit: float = 1e3   # millimetres in the scene of one unit of the item's channels
    chain: tuple | None = None  # a bone with fitted parents: (mm, degrees, their labels)
    held: bool = False         # fitted to its pose in the armature under its parents' fits
    armature: object = None    # chains.Measure: its error in the armature, or None
    goal: tuple | None = None  # (mm, degrees) to hold in the armature: the tolerance used
    tightened: int = 0         # refits with a reduced tolerance to hold it there
    choice: object = None      # fit_model AUTO: the core ModelChoice
    model: object = None       # fit_model AUTO: the Options of the model chosen


def tolerance(options: refine.Options, scene) -> tuple[float, float]:
    """``(translation in Blender units, rotation in radians)`` of the options: the distance
    tolerance is in millimetres at the scene's unit scale (1 mm is ``0.001 /
    unit_settings.scale_length`` Blender units)."""
    return (float(options.fit_distance) * 1e-3 / unit_scale(scene),
            math.radians(float(options.fit_angle)))


def space_scale(item) -> float:
    """Scene units per unit of the item's own channels: the largest stretch of the
    transform they are applied in (:func:`.items.parent_matrix`: the parent's, the
    armature's and the parent bone's, at the current frame). 1 for an object without
    parent and constraints, and where the stretch is within 1e-5 of 1 (world matrices are
    single precision)."""
    if parent_static(item):
        return 1.0
    stretch = float(np.linalg.svd(parent_matrix(item)[:3, :3], compute_uv=False)[0])
    if not (math.isfinite(stretch) and stretch > 0) or abs(stretch - 1.0) < 1e-5:
        return 1.0
    return stretch


def unit_scale(scene) -> float:
    """The scene's unit scale (metres per Blender unit; 1 without a scene)."""
    scale = float(scene.unit_settings.scale_length) if scene is not None else 1.0
    return scale if math.isfinite(scale) and scale > 0 else 1.0


def refine_options(options: refine.Options) -> refine.Options:
    """The options the fitted controls are refined (and recorded) with: the fit's scheme,
    rounds, group, end rule and reading options; keys on whole frames (the dense frames),
    no holds, every key, LINEAR."""
    return replace(options, key_placement="FRAMES", keep_holds=False, frame_range="ALL",
                   keep_original=True, interpolation="LINEAR")


#: Core model scheme -> the option table's scheme identifier.
_MODEL_SCHEMES = {"four_point": "FOUR_POINT", "cubic_bspline": "CUBIC_BSPLINE",
                  "bspline": "BSPLINE"}


def model_options(options: refine.Options, model) -> refine.Options:
    """``options`` with the model Auto chose (a :class:`liesub_addon.core.model.Model`):
    its scheme (the standard tension), degree, group, end rule, rounds and Past the Ends."""
    return replace(options, scheme=_MODEL_SCHEMES[model.scheme], degree=int(model.degree),
                   tension=None, group="SE3" if model.group == "SE3" else "SO3_R3",
                   ends=model.ends.upper(), rounds=int(model.rounds),
                   fit_overhang=bool(model.overhang), fit_model="MANUAL")


def plan_options(plan: FitPlan, options: refine.Options) -> refine.Options:
    """The options a plan's controls are refined with (:func:`refine_options`): the run's,
    or those of the model Auto chose for it."""
    return refine_options(options if plan.model is None else plan.model)


#: The most a fitted control step may turn where the control keys are read the short way.
SHORT_WAY = 0.9 * math.pi


def max_turn(keys, options: refine.Options) -> float | None:
    """The most the dense motion may turn between two fitted controls, so that the control
    keys written read back as the fit's motion: quaternion keys are read the short way
    (``rotation_path`` AUTO or SHORTEST; KEYED turns the long way only up to a whole turn),
    and so is every rotation mode under SHORTEST; Euler and axis-angle keys keep a keyed
    spin otherwise (None: no limit)."""
    if keys.rotation_mode == "QUATERNION" or options.rotation_path == "SHORTEST":
        return SHORT_WAY
    return None


def min_keys(scheme) -> int:
    """The fewest dense keys a fit with ``scheme`` takes: its mask's length (fewer keys are
    no denser than its control poses)."""
    return max(3, len(scheme.mask))


def dense_source(item, index=None):
    """``(dense action, slot)`` an item's dense keys are read from, None for the action it
    plays, or the ChannelError of an item that cannot be fitted (NLA tweak mode, refined
    from control keys that are not a fit's, linked data)."""
    label = item_label(item)
    ad = item.id_data.animation_data
    if ad is not None and ad.use_tweak_mode:
        return ChannelError(label, f"'{item.id_data.name}' is in NLA tweak mode; leave tweak "
                            "mode to fit its keys", "tweak_mode")
    link = controls.link_of(item, index)
    if link is None:
        return None
    dense = controls.dense_of(link.control)
    if link.generated is not None and dense is None:
        return ChannelError(label, "is refined by LieSub from its control keys; Restore "
                            "Original (or Freeze) it before fitting its keys", "refined")
    if link.generated is not None:
        try:
            controls.check_link_editable(link)
        except ChannelError as err:
            return err
    return None if dense is None else (dense, link.slot)


def plan_fits(items, options: refine.Options, progress=None, scene=None, cancel=None):
    """Read and fit every item; returns ``(outcomes, shared)``: per item of
    ``shared.items`` (:func:`.scope.resolve_shared`: items whose users are all selected
    are fitted once) its :class:`FitPlan` or ChannelError (``too_few_keys`` set when it
    has fewer dense keys than the scheme needs: skipped). Raises ChannelError for a shared
    action that is refused. Nothing is changed except the run's single-user copies
    (``shared.copies``, undone by the caller when nothing is written). ``progress(i)`` is
    called after item i is fitted; ``cancel()`` returning True stops the fits
    (:class:`~liesub_addon.core.fit.FitCancelled` raised, the copies undone). See
    :func:`plan_steps`."""
    return drive(plan_steps(items, options, scene, cancel), progress, cancel)


def drive(steps, progress=None, cancel=None):
    """Run a generator of ``(items done, items in all, label)`` steps to its end and
    return its value; ``progress(done)`` after each step that finished items,
    :class:`~liesub_addon.core.fit.FitCancelled` (the generator closed) as soon as
    ``cancel()`` returns True."""
    while True:
        if cancel is not None and cancel():
            steps.close()
            raise FitCancelled("the fit was cancelled; nothing was written")
        try:
            done, _total, _label = next(steps)
        except StopIteration as stop:
            return stop.value
        if progress is not None and done:
            progress(done)


def plan_steps(items, options: refine.Options, scene=None, cancel=None):
    """:func:`plan_fits` as a generator: yields ``(items fitted, items in all, label of the
    item being fitted)`` before each fit (a modal operator fits one item per step and can
    stop between them) and returns ``(outcomes, shared)``. Closed early
    (``generator.close()``), it undoes the run's single-user copies: nothing is changed.

    Items are fitted parents first. Unless ``options.fit_channels_alone``, an item with
    fitted parents (bones, or objects parented to objects) is fitted to its dense pose
    under their fitted motion (:func:`.chains.in_armature`, its angle first held to what
    its tail and joints allow, :func:`.hold.first_tolerance`), and its error in the armature
    (:func:`.chains.measure`: its head, tail and the joints it carries) is measured; where
    it exceeds the tolerance, the item is fitted again with its own tolerance reduced by
    the measured ratio (:func:`.hold.tightened_tolerance`, up to :data:`.hold.MAX_TIGHTEN`
    times), and the report says what was held. The plans carry their figures
    (:func:`.chains.attach`). ``cancel`` is passed to the core fits
    (:class:`~liesub_addon.core.fit.FitCancelled` from within an item's fit)."""
    shared = resolve_shared(items, options.single_user, refuse=True)
    finished = False
    try:
        out = yield from _plan(shared, options, scene, cancel)
        finished = True
        return out, shared
    finally:
        if not finished and shared.copies is not None:
            shared.copies.undo()


def _plan(shared, options, scene, cancel=None):
    todo = shared.items
    index = controls.generated_index()
    sources = [dense_source(item, index) for item in todo]
    out: list = [s if isinstance(s, ChannelError) else None for s in sources]
    live = [i for i, s in enumerate(sources) if not isinstance(s, ChannelError)]
    results = read_items([todo[i] for i in live], cyclic=options.cyclic,
                         rotation_path=options.rotation_path,
                         actions=[sources[i] for i in live])
    scheme = options.core_scheme()
    need = min_keys(scheme)
    holding = not options.fit_channels_alone
    good = []
    for i, keys in zip(live, results, strict=True):
        if isinstance(keys, ChannelError):
            out[i] = keys
        elif len(keys.times) < need:
            out[i] = ChannelError(keys.label, f"has {len(keys.times)} keys; fitting with "
                                  f"{refine.scheme_label(options)} needs at least {need} "
                                  "dense keys (one per frame, e.g. a baked simulation)",
                                  "too_few_keys")
        else:
            good.append((i, keys))
    if holding:
        refuse_bad_bones(todo, out, good)
    if any(isinstance(o, ChannelError) and not o.too_few_keys for o in out):
        # an item that fails refuses the run, so nothing would be written: fit nothing
        return [NOT_FITTED if o is None else o for o in out]
    groups = refine.item_groups([keys for _, keys in good], options)
    tol = tolerance(options, scene)
    _evaluate(good, scene)
    overhang = default_overhang(scheme) if options.fit_overhang else 0
    count = int(options.fit_count) or None
    # parents first: an item is fitted under its parents' fits
    order = sorted(range(len(good)), key=lambda k: chains.depth(good[k][1].item))
    # parent bones fitted before this run, as they play now
    earlier = chains.earlier_fits([keys.item for _, keys in good], options,
                                  lambda bone: _mm_per_unit(scene) * space_scale(bone))
    # item_key -> FitPlan of the items fitted so far, or Earlier
    done = dict(earlier)
    for n, k in enumerate(order):
        (i, keys), (group, diffs, note) = good[k], groups[k]
        yield n, len(order), keys.label
        if out[i] is not None:      # refused above (a bone of a capture without keys)
            continue
        if diffs is not None and options.rotation_path == "AUTO":
            diffs, wraps = unwrap_steps(keys, diffs, group)
            note = _noted(note, wraps)
        stretch = space_scale(keys.item)
        if stretch != 1.0:
            note = _noted(note, _space_note(keys, stretch, options))
        target = keys.poses
        held = chains.in_armature(keys, group, diffs, done) if holding else None
        if isinstance(held, str):
            if "other dense frames" in held:
                out[i] = partial_keys(keys, done)
                continue
            note = _noted(note, f"{keys.label}: not held in the armature ({held}); fitted "
                                "on its own channels")
            held = None
        noise = None
        if held is not None:
            # the noise counted is the dense keys' (the correction's kinks are no noise),
            # measured as open motion (a cycle's closing step left out)
            steps = None if diffs is None else diffs[:len(keys.times) - 1]
            noise = noise_level(keys.times, keys.poses, group, steps,
                                tolerance=(tol[0] / stretch, tol[1]),
                                impact_threshold=float(options.fit_impact_threshold))
            target, diffs = held[0], held[1]
            note = _noted(note, f"{keys.label}: fitted to its pose in the armature under the "
                                f"fits of {', '.join(held[2])}")
        source = sources[i]
        dense = source[0] if source is not None else keys.item.id_data.animation_data.action
        slot = source[1] if source is not None else compat.assigned_slot(keys.item.id_data)
        mm_unit = _mm_per_unit(scene) * stretch
        diffs_group = group
        common = dict(count=count, period=keys.period, differences=diffs,
                      impacts=bool(options.fit_impacts) and not keys.cyclic,
                      impact_threshold=float(options.fit_impact_threshold),
                      max_turn=max_turn(keys, options))
        # the model: the options' (Manual), or Auto's on the first fit (kept by refits)
        model = (scheme, options.rounds, options.core_ends(), overhang)
        own_tol, above = (tol[0] / stretch, tol[1]), bool(options.fit_above_noise)
        if holding and count is None:  # its tail and joints within the distance
            own_tol = hold.first_tolerance(keys.item, own_tol)
        goal, plan, tightened, choice, chosen, warm = None, None, 0, None, None, None
        while True:
            try:
                if options.fit_model == "AUTO" and choice is None:
                    choice, chosen, group = _choose(
                        keys, target, group, dict(common, tolerance=own_tol, cancel=cancel,
                                                  above_noise=above, noise=noise), options)
                    fit, picked = choice.fit, choice.model
                    model = (picked.core_scheme(), picked.rounds, picked.ends,
                             picked.overhang)
                    if diffs is not None and picked.group != diffs_group:
                        common["differences"] = carried_differences(
                            target, diffs, picked.group, bool(keys.cyclic))
                else:
                    fit = fit_controls(keys.times, target, model[0], model[1], group,
                                       bool(keys.cyclic), tolerance=own_tol,
                                       above_noise=above, noise=noise, ends=model[2],
                                       overhang=model[3],  # ignored on closed motion
                                       cancel=cancel, warm_start=warm, **common)
            except (ValueError, FloatingPointError) as err:
                plan = ChannelError(keys.label, f"cannot fit control poses: {err}",
                                    "bad_fit")
                break
            if noise is None:
                noise = fit.noise
            plan = FitPlan(keys, group, note, fit, _scales_at(keys, fit.times), dense, slot,
                           shared.copies, (float(options.fit_distance),
                                           float(options.fit_angle)),
                           count is not None, mm_unit, held=held is not None,
                           choice=choice, model=chosen)
            if goal is None:     # the tolerance used (asked, plus the noise counted)
                goal = (float(fit.tolerance[0]) * mm_unit,
                        math.degrees(float(fit.tolerance[1])))
                if holding:
                    goal = armature_goal(keys, done, options, tol, mm_unit, goal)
            plan.goal = goal if holding else None
            plan.tightened = tightened
            if not holding or count is not None:
                break
            # again, tighter, until it holds in the armature (Above the Noise, the noise
            # counted is added again: impacts stand out of it as before)
            own_tol = tightened_tolerance(chains.measure(plan, done), goal, own_tol,
                                          tightened, keys)
            if own_tol is None:
                break
            tightened, warm = tightened + 1, fit   # the refit searches from this fit
            yield n, len(order), keys.label
        if isinstance(plan, ChannelError):
            out[i] = plan
            continue
        if not bool(options.fit_above_noise) and not plan.fit.met:
            bad = _below_noise(plan)
            if bad is not None:
                out[i] = bad
                continue
        out[i] = plan
        done[chains.item_key(keys.item)] = plan
    yield len(order), len(order), None
    chains.attach([o for o in out if isinstance(o, FitPlan)], earlier)
    return out


def _below_noise(plan) -> ChannelError | None:
    """The error of a fit that missed a tolerance below its dense keys' own noise with
    Above the Noise off, or None."""
    noise, mm_unit = plan.fit.noise, plan.mm_per_unit
    worst = (noise.worst_translation * mm_unit, math.degrees(noise.worst_rotation))
    mm, deg = plan.tolerance
    if worst[0] <= mm and worst[1] <= deg:
        return None
    return ChannelError(plan.keys.label, f"the tolerance ({mm:g} mm, {deg:g} degrees) is "
                        f"below the noise of its dense keys (they jitter by up to "
                        f"{worst[0]:.2g} mm and {worst[1]:.2g} degrees), and the fit cannot "
                        f"hold it; turn on Above the Noise, or raise the tolerance to about "
                        f"{mm + worst[0]:.2g} mm and {deg + worst[1]:.2g} degrees",
                        "below_noise")


def _choose(keys, target, group, common, options):
    """Auto's fit of one item (:func:`liesub_addon.core.model.choose_model`): ``(choice,
    Options of the model chosen, core group)``. SE(3) is a candidate only where every
    location channel is keyed (:func:`..refine.groups.choose_group`); the differences are in
    ``group``."""
    groups = ("SO3xR3", "SE3") if choose_group(keys, "SE3")[0] == "SE3" else ("SO3xR3",)
    rotation = keys.rotation_mode if keys.rotation_mode else "QUATERNION"
    models = candidates(bool(keys.cyclic), groups=groups)
    if keys.cyclic:
        # a cycle plays the B-splines' controls (phased before the first dense key) off
        # their fit here: the interpolatory scheme only, whose controls lie on the keys
        models = tuple(m for m in models if m.scheme == "four_point")
    choice = choose_model(keys.times, target, bool(keys.cyclic), group=group,
                          models=models, rotation_mode=rotation, **common)
    return choice, model_options(options, choice.model), choice.model.group


def _noted(note: str | None, more: str | None) -> str | None:
    return "; ".join(filter(None, (note, more))) or None   # either may be None


def _evaluate(good, scene) -> None:
    """World matrices of the current frame for :func:`space_scale` (a script may have
    changed a parent or a scale since the last evaluation): the view layer is updated
    when an item has a parent space."""
    if all(parent_static(keys.item) for _, keys in good):
        return
    layer = bpy.context.view_layer if scene is None or scene == bpy.context.scene \
        else scene.view_layers[0]
    layer.update()


def _space_note(keys, stretch, options) -> str:
    """The note of an item whose channels are in a scaled space."""
    mm = float(options.fit_distance)
    return (f"{keys.label}: its channels are in a space scaled by {stretch:.4g} (its "
            f"parent's, at the current frame): {mm:g} mm in the scene is "
            f"{mm / stretch:.4g} mm of its channels")


def unwrap_steps(keys, diffs, group) -> tuple[np.ndarray, str | None]:
    """The dense differences with their *wraps* read the short way, and the note naming
    them (or None).

    Exporters write Euler angles within +-180 degrees, so a channel that passes 180 jumps by
    360 from one key to the next. Read as keyed values (rotation path Auto) that step turns
    nearly a whole turn the long way in one frame, and a fit would split the motion there.
    A step is a wrap when its keyed turn exceeds the short way by more than half a turn
    while the steps beside it turn less than a quarter turn each: a spin turns fast at
    every step, a wrap at one.
    """
    G = get_group(group)
    P = keys.poses
    rel = G.compose(G.inverse(P[:-1]), P[1:])
    if keys.cyclic:
        rel = np.concatenate((rel, G.compose(G.inverse(P[-1:]), P[:1])))
    short = G.log(rel)
    turn = np.linalg.norm(diffs[:, :3], axis=1)
    calm = turn < 0.5 * math.pi
    before = np.roll(calm, 1) if keys.cyclic else np.concatenate(([True], calm[:-1]))
    after = np.roll(calm, -1) if keys.cyclic else np.concatenate((calm[1:], [True]))
    wrap = (turn - np.linalg.norm(short[:, :3], axis=1) > math.pi) & before & after
    if not wrap.any():
        return diffs, None
    out = diffs.copy()
    out[wrap] = short[wrap]
    frames = keys.times[1:][wrap[: len(keys.times) - 1]]
    k = int(wrap.sum())
    named = ", ".join(f"{f:g}" for f in frames[:NAMED]) + (" ..." if k > NAMED else "")
    return out, (f"{keys.label}: {k} key{'s' if k > 1 else ''} turning about a whole turn "
                 f"from the key before (frame{'s' if k > 1 else ''} {named}: an angle "
                 "written within +-180 degrees) read the short way")


def _scales_at(keys, times) -> np.ndarray:
    """The dense scales at the control times (log-linear; periodic when cyclic)."""
    logs = np.log(keys.scales)
    period = keys.period if keys.cyclic else None
    return np.exp(np.stack([np.interp(times, keys.times, logs[:, k], period=period)
                            for k in range(3)], axis=1))


def _mm_per_unit(scene) -> float:
    """Millimetres of one Blender unit at the scene's unit scale."""
    return 1e3 * unit_scale(scene)


