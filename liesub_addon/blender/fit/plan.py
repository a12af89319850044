"""Fit control poses to dense keys: the Blender side of :func:`liesub_addon.core.fit_controls`.

The steps of ``anim.liesub_fit``, :func:`liesub_addon.api.fit` and ``batch --fit``:

1. :func:`plan_fits` reads each item's dense keys through :mod:`.read` (from its dense
   action when it was fitted before), with the spin-aware differences of
   :func:`.refine.item_groups` (angles written within +-180 degrees read the short way:
   :func:`unwrap_steps`), and fits control poses to them in the core (the scheme,
   rounds, group and end rule of the options; tolerance in millimetres at the scene's
   unit scale and degrees, held in the scene: divided by the scale of the space the
   item's channels are in, :func:`space_scale`; split at impacts). Nothing is changed
   yet; an item with a problem gets the :class:`.items.ChannelError` naming it.
2. :func:`write_fits` writes the fitted control poses into each owner's *fit action*
   ``"<dense>.fit"`` (a copy of the dense action, made once; :mod:`.controls`), records the
   fit there and makes the owner play it. The dense action is not changed (it gets a fake
   user).
3. The fit action is then an ordinary control action: the controls are refined through
   :mod:`.derive` into its generated action (whole-frame keys, no holds, cut at the fit's
   splits), so Edit Controls, Apply, Restore and Freeze work as for any refined item;
   Restore of a fitted item plays the dense action again (:func:`.derive.restore`).

:func:`undo` puts back what :func:`write_fits` changed when a later step fails.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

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
from ..write.keys import write_items
from . import chains

#: Noise whose worst is below this share of a tolerance goes unmentioned (report, panel).
NOISE_SHARE = 0.1
_NAMED = 5  # frames named in a note

__all__ = ["NOISE_SHARE", "FitPlan", "Written", "dense_source", "max_turn", "model_options",
           "noise_counted", "plan_fits", "plan_options", "refine_options", "tolerance", "undo",
           "write_fits"]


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


@dataclass(slots=True)
class Written:
    """What :func:`write_fits` changed (for :func:`undo`)."""

    created: list = field(default_factory=list)     # fit actions made
    assigned: list = field(default_factory=list)    # (id_data, action before, slot)
    fake_users: list = field(default_factory=list)  # (dense action, flag before)
    copies: object = None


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
    steps = plan_steps(items, options, scene, cancel)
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


#: Refits of one item with a tightened tolerance, at most, to hold it in the armature.
MAX_TIGHTEN = 4
#: A refit aims this far inside the tolerance (of the error measured in the armature).
_AIM = 0.9
#: The share of the distance tolerance a bone leaves its child bones at their heads (the
#: joints it carries): the rest is theirs, for their own fits.
JOINT_SHARE = 0.75


def plan_steps(items, options: refine.Options, scene=None, cancel=None):
    """:func:`plan_fits` as a generator: yields ``(items fitted, items in all, label of the
    item being fitted)`` before each fit (a modal operator fits one item per step and can
    stop between them) and returns ``(outcomes, shared)``. Closed early
    (``generator.close()``), it undoes the run's single-user copies: nothing is changed.

    Items are fitted parents first. Unless ``options.fit_channels_alone``, an item with
    fitted parents (bones, or objects parented to objects) is fitted to its dense pose
    under their fitted motion (:func:`.chains.in_armature`), and its error in the armature
    (:func:`.chains.measure`: its head, tail and the joints it carries) is measured; where
    it exceeds the tolerance, the item is fitted again with its own tolerance reduced by
    the measured ratio (up to :data:`MAX_TIGHTEN` times), and the report says what was
    held. The plans carry their figures (:func:`.chains.attach`). ``cancel`` is passed to
    the core fits (:class:`~liesub_addon.core.fit.FitCancelled` from within an item's fit)."""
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
    hold = not options.fit_channels_alone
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
    if hold:
        _refuse_bad_bones(todo, out, good)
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
        held = chains.in_armature(keys, group, diffs, done) if hold else None
        if isinstance(held, str):
            if "other dense frames" in held:
                out[i] = _partial_keys(keys, done)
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
        # the model: the options' (Manual), or the one Auto chooses on the first fit (a
        # refit to hold the item in the armature keeps it)
        model = (scheme, options.rounds, options.core_ends(), overhang)
        own_tol, above = (tol[0] / stretch, tol[1]), bool(options.fit_above_noise)
        goal, plan, tightened, choice, chosen = None, None, 0, None, None
        while True:
            try:
                if options.fit_model == "AUTO" and choice is None:
                    choice, chosen, group = _choose(
                        keys, target, group, dict(common, tolerance=own_tol,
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
                                       cancel=cancel, **common)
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
                if hold:
                    goal = _armature_goal(keys, done, options, tol, mm_unit, goal)
            plan.goal = goal if hold else None
            plan.tightened = tightened
            if not hold or count is not None:
                break
            m = chains.measure(plan, done)
            if m is None or tightened == MAX_TIGHTEN or (
                    m.distance <= goal[0] * (1 + 1e-6) and m.angle <= goal[1] * (1 + 1e-6)
                    and m.joints <= JOINT_SHARE * goal[0]):
                break
            if m.head > goal[0] * (1.0 + 1e-6) and not any(keys.keyed["location"]):
                break           # its head is its parents' doing: it cannot make up for it
            # again, its own tolerance reduced by the measured ratio (of the part of the
            # distance its own fit adds to where its parents put its head); Above the
            # Noise, the noise counted is added again (impacts stand out of it as before)
            shrink = _AIM / (m.angle / goal[1]) if m.angle > goal[1] else 1.0
            if m.distance > goal[0]:
                shrink = min(shrink, _AIM * max(goal[0] - m.head, 0.1 * goal[0])
                             / max(m.distance - m.head, 1e-12))
            if m.joints > JOINT_SHARE * goal[0]:
                shrink = min(shrink, _AIM * JOINT_SHARE * goal[0] / m.joints)
            own_tol = (own_tol[0] * shrink, own_tol[1] * shrink)
            tightened += 1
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


def _armature_goal(keys, done, options, tol, mm_unit, own) -> tuple[float, float]:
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
    parent = chains.fitted_parent(keys.item, done)
    if isinstance(parent, FitPlan) and parent.goal is not None:
        goal = (max(goal[0], parent.goal[0]), max(goal[1], parent.goal[1]))
    return goal


def _refuse_bad_bones(todo, out, good) -> None:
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
                f"armature ({', '.join(others[:_NAMED])}{' ...' if len(others) > _NAMED else ''}"
                ") are fitted in the armature; key it on the capture's frames, leave it out, "
                "or turn on Channels Alone", "no_keys")


def _partial_keys(keys, done) -> ChannelError:
    """The error of an item keyed on other frames than its fitted parents (keys on some
    frames only)."""
    from .chains import _chain, item_key
    chain = _chain(keys.item, done) or [keys.item]
    parent = done[item_key(chain[1])] if len(chain) > 1 else None
    t, mine = (parent.keys.times if parent is not None else keys.times), keys.times
    missing = np.setdiff1d(np.round(t, 6), np.round(mine, 6))
    where = (f"; none at frame{'s' if len(missing) > 1 else ''} "
             + ", ".join(f"{f:g}" for f in missing[:_NAMED])
             + (" ..." if len(missing) > _NAMED else "")) if len(missing) else ""
    name = parent.keys.label if parent is not None else "its parents"
    return ChannelError(keys.label, f"has keys on {len(mine)} frames ({mine[0]:g} to "
                        f"{mine[-1]:g}), its parent {name} on {len(t)} ({t[0]:g} to "
                        f"{t[-1]:g}){where}: keys on some frames only cannot be held in the "
                        "armature; key every frame of the capture, or turn on Channels "
                        "Alone", "partial_keys")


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
    groups = ("SO3xR3", "SE3") if choose_group(keys, "SE3")[0] == "SE3" \
        else ("SO3xR3",)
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
    """``note`` and ``more`` joined by "; " (either may be None)."""
    return "; ".join(filter(None, (note, more))) or None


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
    named = ", ".join(f"{f:g}" for f in frames[:_NAMED]) + (" ..." if k > _NAMED else "")
    return out, (f"{keys.label}: {k} key{'s' if k > 1 else ''} turning about a whole turn "
                 f"from the key before (frame{'s' if k > 1 else ''} {named}: an angle "
                 "written within +-180 degrees) read the short way")


def _scales_at(keys, times) -> np.ndarray:
    """The dense scales at the control times (log-linear; periodic when cyclic)."""
    logs = np.log(keys.scales)
    period = keys.period if keys.cyclic else None
    return np.exp(np.stack([np.interp(times, keys.times, logs[:, k], period=period)
                            for k in range(3)], axis=1))


def fit_summary(plan: FitPlan) -> dict:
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


def _fit_record(plan: FitPlan, options: refine.Options) -> dict:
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


def _mm_per_unit(scene) -> float:
    """Millimetres of one Blender unit at the scene's unit scale."""
    return 1e3 * unit_scale(scene)


def write_fits(plans, options: refine.Options, followers=()) -> Written:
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


def _written_controls(plan: FitPlan) -> tuple:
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
