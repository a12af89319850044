"""The refine steps: read items -> core -> refined items -> write; used by the operator,
the preview and the batch entry.

:func:`plan_items` reads the keyed transforms of items through :mod:`.read`, chooses the
Lie group of each item and refines items of one kind together with
:func:`liesub_addon.core.refine_many` (the log-exponential scheme T of the paper,
(3.6)-(3.7), on SE(3) or SO(3) x R3, scale in the positive-scale group).
:func:`write_plans` writes the refined keys back once every item was computed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np

from ..core.analysis import verdict as _theorem5_verdict
from ..core.groups import SE3, SO3, get_group
from ..core.holds import hold_intervals, refine_pieces, span_indices
from ..core.keys import KeysError, RefinedKeys, refine_many
from ..core.schemes import Scheme, as_fraction, get_scheme
from ..options import (
    BY_NAME,
    CORE_SCHEMES,
    DEGREE_SCHEMES,
    INTERPOLATORY_SCHEMES,
    REFINE,
    SETTING_NAMES,
    STANDARD_TENSION,
    TENSION_SCHEMES,
    setting_name,
    tension_setting,
)
from . import compat, controls
from .animdata import simulated
from .items import ChannelError, item_label
from .read import read_items
from .scope import RangeError, frame_spans, resolve_shared
from .write import write_items


# ---------------------------------------------------------------------------------- options
@dataclass(frozen=True, slots=True)
class Options:
    """Refine options, independent of where they come from (operator, preferences, batch).

    The fields are the options of :data:`liesub_addon.options.OPTIONS`, with their defaults;
    ``tension`` None means the scheme's standard tension.
    """

    # One field per option of the table, its default from the table (test_options checks).
    fit_model: str = BY_NAME["fit_model"].default  # the fit's model: AUTO or MANUAL
    scheme: str = BY_NAME["scheme"].default
    degree: int = BY_NAME["degree"].default
    tension: Fraction | None = None
    ends: str = BY_NAME["ends"].default
    rounds: int = BY_NAME["rounds"].default
    group: str = BY_NAME["group"].default
    cyclic: str = BY_NAME["cyclic"].default
    key_placement: str = BY_NAME["key_placement"].default
    keep_original: bool = BY_NAME["keep_original"].default
    rotation_path: str = BY_NAME["rotation_path"].default
    keep_holds: bool = BY_NAME["keep_holds"].default
    single_user: bool = BY_NAME["single_user"].default
    frame_range: str = BY_NAME["frame_range"].default
    frame_start: int = BY_NAME["frame_start"].default
    frame_end: int = BY_NAME["frame_end"].default
    interpolation: str = BY_NAME["interpolation"].default
    # fitting control poses to dense keys (:mod:`.fitting`)
    fit_distance: float = BY_NAME["fit_distance"].default
    fit_angle: float = BY_NAME["fit_angle"].default
    fit_above_noise: bool = BY_NAME["fit_above_noise"].default
    fit_in_armature: bool = BY_NAME["fit_in_armature"].default
    fit_count: int = BY_NAME["fit_count"].default
    fit_impacts: bool = BY_NAME["fit_impacts"].default
    fit_impact_threshold: float = BY_NAME["fit_impact_threshold"].default
    fit_overhang: bool = BY_NAME["fit_overhang"].default

    @classmethod
    def from_settings(cls, settings, operation: str = REFINE) -> Options:
        """From a settings block (add-on preferences or ``WindowManager.liesub``): the
        values it holds for ``operation`` (the fit's scheme, group and ends are its
        ``fit_...`` settings)."""
        values = {name: getattr(settings, setting_name(name, operation))
                  for name in SETTING_NAMES}
        if values["scheme"] in TENSION_SCHEMES:
            values["tension"] = tension_fraction(
                getattr(settings, tension_setting(values["scheme"]))
            )
        return cls(**values)

    def core_scheme(self) -> Scheme:
        """The :class:`~liesub_addon.core.schemes.Scheme` these options name."""
        return make_scheme(self.scheme, self.degree, self.tension)

    def core_ends(self) -> str:
        """The core's end rule of open curves (``ends`` of :func:`liesub_addon.core.
        subdivide`): ``"extrapolate"`` for EXTRAPOLATE with an interpolatory scheme, else
        ``"reflect"`` (a setting left at EXTRAPOLATE while another scheme is chosen, where
        it is not shown, does not apply)."""
        if self.ends == "EXTRAPOLATE" and self.scheme in INTERPOLATORY_SCHEMES:
            return "extrapolate"
        return "reflect"


def tension_fraction(value) -> Fraction:
    """A tension from a float property, read at the precision a float property has.

    Blender stores float properties in single precision; ``0.05`` comes back as
    ``0.0500000007...``. Seven significant digits recover what was typed (``1/20``), so the
    exact analysis sees the intended rational number.
    """
    return as_fraction(f"{float(value):.7g}", "tension")


def make_scheme(scheme: str, degree: int = 3, tension=None) -> Scheme:
    """The core scheme for an operator ``scheme`` identifier (``'CUBIC_BSPLINE'``, ...)."""
    if scheme not in CORE_SCHEMES:
        raise ValueError(f"unknown scheme {scheme!r}")
    name = CORE_SCHEMES[scheme]
    if scheme in TENSION_SCHEMES:
        w = STANDARD_TENSION[scheme] if tension is None else as_fraction(tension, "tension")
        return get_scheme(name, w=w)
    if scheme in DEGREE_SCHEMES:
        return get_scheme(name, degree=int(degree))
    return get_scheme(name)


def scheme_label(options: Options) -> str:
    """A short human name: ``cubic_bspline``, ``four_point (w = 1/16)``, ``bspline (degree 5)``."""
    base = CORE_SCHEMES[options.scheme]
    if options.scheme in TENSION_SCHEMES:
        w = STANDARD_TENSION[options.scheme] if options.tension is None else options.tension
        return f"{base} (w = {w})"
    if options.scheme in DEGREE_SCHEMES:
        return f"{base} (degree {options.degree})"
    return base


def scheme_verdict(scheme: Scheme) -> str:
    """The smoothness verdict of the scheme's log-exponential analogue (Theorem 5)."""
    return _theorem5_verdict(scheme)


# ------------------------------------------------------------------------------- refining
class PlanError(ValueError):
    """A selected item cannot be refined; the message names it."""


@dataclass(slots=True)
class RefinedItem:
    """One item, read and refined, waiting to be written."""

    keys: object  # read.ItemKeys
    group: str  # core group used: "SE3" or "SO3xR3"
    refined: object  # core.RefinedKeys
    note: str | None = None  # why the group differs from the chosen one
    span: tuple | None = None  # (first, last) key frames replaced; None: every key
    shared_with: list = field(default_factory=list)  # labels of items sharing the result
    copies: object = None  # scope.Copies of the run (undone when the write fails)
    options: object = None  # Options it was refined with, when not the run's (a fit's model)


@dataclass(slots=True)
class RunSummary:
    """What one run of the operator did."""

    items: list[str] = field(default_factory=list)  # labels of the refined items
    keys_written: int = 0
    skipped: list[str] = field(default_factory=list)  # messages of items left alone
    notes: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)  # what may not play as refined
    sign_flips: int = 0  # quaternion sign flips read as poses (the short way)
    message: str = ""
    report: object = None  # the run's liesub_addon.api.Report


def choose_group(keys, group: str) -> tuple[str, str | None]:
    """The core group for an item, from the chosen group and which channels are keyed.

    SE(3) couples rotation and translation; it is used only when every location component
    is keyed. Location partly keyed: SO(3) x R3, where each location component follows the
    linear rule on its own, so an unkeyed component stays exactly constant. Location not
    keyed at all: SO(3) x R3 too (the translation is constant and is not written).
    """
    if group == "SO3_R3":
        return "SO3xR3", None
    loc = tuple(keys.keyed.get("location", ()))
    if loc and all(loc):
        return "SE3", None
    if any(loc):
        return "SO3xR3", f"SO(3) x R3 used for {keys.label} because location is partly keyed"
    return "SO3xR3", None


#: Above this ratio of a twist's translational part to the translation it produces (see
#: :meth:`SE3.stretch`; at most pi/2 for turns up to 180 degrees) an item is refined in
#: SO(3) x R3 instead of SE(3).
SCREW_STRETCH_LIMIT = 8.0


def item_group(keys, options: Options):
    """The core group and the spin-aware differences of one item, and a note if any."""
    return item_groups([keys], options)[0]


def item_groups(keys_list, options: Options) -> list[tuple]:
    """``(group, differences or None, note)`` of each item (:func:`item_group`).

    Items with spin samples get differences that follow the samples (what
    :func:`liesub_addon.core.path_differences` gives), computed for all items with the same
    sample count at once (:class:`_SampledPaths`). An SE(3) item whose keyed whole turn
    also travels sideways (no reasonable screw motion) is refined in SO(3) x R3, with a
    note.
    """
    out, pending = [], {}          # pending: sample count -> items with samples
    for i, keys in enumerate(keys_list):
        group, note = choose_group(keys, options.group)
        out.append([group, None, note])
        if options.rotation_path != "SHORTEST" and keys.segment_samples is not None:
            pending.setdefault(keys.segment_samples.shape[1], []).append(i)
    for members in pending.values():
        paths = _SampledPaths([keys_list[i].segment_samples for i in members])
        groups = [out[i][0] for i in members]
        diffs = paths.differences(groups)
        se3 = [j for j, g in enumerate(groups) if g == "SE3"]
        if se3:
            counts = [len(diffs[j]) for j in se3]
            stretch = SE3.stretch(np.concatenate([diffs[j] for j in se3]))
            hit = np.logical_or.reduceat(stretch > SCREW_STRETCH_LIMIT,
                                         np.cumsum(counts) - counts)
            wide = [se3[j] for j in np.flatnonzero(hit).tolist()]
            if wide:
                # A keyed whole turn that also travels sideways has no reasonable screw
                # motion.
                for j in wide:
                    groups[j] = "SO3xR3"
                    out[members[j]][0] = "SO3xR3"
                    out[members[j]][2] = (f"SO(3) x R3 used for {keys_list[members[j]].label}"
                                          ": a keyed full turn with sideways travel has no "
                                          "screw motion")
                diffs = paths.differences(groups, only=wide, previous=diffs)
        for j, i in enumerate(members):
            out[i][1] = diffs[j]
    return [tuple(entry) for entry in out]


class _SampledPaths:
    """The spin samples of several items (one sample count), for their differences.

    ``differences(groups)`` gives ``core.path_differences(samples[j], groups[j])`` for every
    item j: the logarithm of each interval nearest the sum of its sub-step logarithms. The
    branches of a rigid logarithm (SE(3) or SO(3) x R3) differ only in the rotation part, so
    the sum is taken once, over the rotation parts (the SO(3) logarithms of all sub-steps
    of all items in one call), and each group's ``log_near`` runs once per interval. The
    samples are the read's own (rigid by construction), so they are not checked again.
    """

    def __init__(self, samples):
        self.counts = np.array([len(x) for x in samples])
        self.S = np.concatenate(samples)
        R = self.S[..., :3, :3]
        self.pred = np.zeros((len(self.S), 6))
        self.pred[:, :3] = SO3.log(np.swapaxes(R[:, :-1], -1, -2) @ R[:, 1:]).sum(axis=1)
        self.owner = np.repeat(np.arange(len(samples)), self.counts)

    def differences(self, groups, only=None, previous=None) -> list:
        """Per item, its differences in its group; with ``only`` (item indices), those
        items' are computed again and the others taken from ``previous``."""
        out = (np.empty((len(self.S), 6)) if previous is None
               else np.concatenate(previous))
        todo = range(len(groups)) if only is None else only
        for name in {groups[j] for j in todo}:
            G = get_group(name)
            rows = np.isin(self.owner, [j for j in todo if groups[j] == name])
            S = self.S[rows]
            out[rows] = G.log_near(G.compose(G.inverse(S[:, 0]), S[:, -1]), self.pred[rows])
        return np.split(out, np.cumsum(self.counts)[:-1])


def refine_batch(batch, options: Options, scheme: Scheme) -> list[RefinedItem]:
    """Refine items of one kind (same key count, cycle flag and group) in one core call.

    ``batch`` is a list of ``(keys, group, differences, note)``, or with the item's dense
    key times last (a fitted item, :func:`.controls.fit_dense_times`): with Whole Frames
    it is keyed at those of them between whole frames too, and a cycle's refined keys end
    on its last dense key (:func:`_fitted_cycle`). Every item in the batch has
    differences, or none has.
    """
    keys0, group = batch[0][0], batch[0][1]
    dense = [b[4] if len(b) > 4 else None for b in batch]
    diffs = None if batch[0][2] is None else np.stack([b[2] for b in batch])
    period = [b[0].period for b in batch] if keys0.cyclic else None
    try:
        refined = refine_many(
            np.stack([b[0].times for b in batch]),
            np.stack([b[0].poses for b in batch]),
            np.stack([b[0].scales for b in batch]),
            scheme,
            options.rounds,
            group=group,
            closed=keys0.cyclic,
            period=period,
            differences=diffs,
            placement=options.key_placement.lower(),
            ends=options.core_ends(),
            also_at=dense if options.key_placement == "FRAMES" and any(
                d is not None for d in dense) else None,
        )
    except KeysError as err:
        label = batch[err.index][0].label if err.index is not None else keys0.label
        raise PlanError(f"{label}: {err.message}") from err
    except (ValueError, FloatingPointError) as err:
        raise PlanError(f"{keys0.label}: {err}") from err
    return [RefinedItem(keys=b[0], group=b[1], note=b[3],
                        refined=r if d is None or not b[0].cyclic else _fitted_cycle(r, d))
            for b, d, r in zip(batch, dense, refined, strict=True)]


def _fitted_cycle(refined: RefinedKeys, dense_times) -> RefinedKeys:
    """A fitted cycle's refined keys up to its last dense key: Blender's Cycles modifier
    loops a curve over its keys' range, so they loop as the dense keys did (through the
    closing key when those had one, else to their last key; the refinement's closing key,
    one period after the first, can fall a rounding of the key times past that). A period
    longer than the dense keys' span by more than one of their steps (an action's manual
    cyclic frame range) keeps its closing key."""
    last = float(dense_times[-1])
    keep = refined.times <= last + 1e-4
    step = float(np.median(np.diff(dense_times))) if len(dense_times) > 1 else 0.0
    if keep.all() or refined.times[-1] > last + step + 1e-4:
        return refined
    n = int(keep.sum())
    return RefinedKeys(refined.times[:n], refined.poses[:n], refined.scales[:n],
                       refined.monotone_fallback,
                       None if refined.differences is None else refined.differences[:n - 1])


@dataclass(slots=True)
class SharedResult:
    """The outcome of an item whose F-curves are another selected item's (all users of
    one action selected): refined once, as ``leader``."""

    leader: RefinedItem


def plan_each(items, options: Options, progress=None, *, stop_at_error=False,
              prepare=False, scene=None, actions=None) -> list:
    """Read and refine every item; returns one outcome per item, in the order of ``items``:
    its :class:`RefinedItem`, a :class:`SharedResult` (it plays another item's F-curves),
    or the :class:`.items.ChannelError` / :class:`PlanError` that names its problem
    (``too_few_keys`` set on the error of an item with fewer than two keys, in the frame
    range when there is one).

    ``stop_at_error``: raise the first error (other than too few keys) at once. Errors of
    the whole run (a shared action refused, a frame range that cannot be used) are raised
    in any case. ``prepare``: the run will write (the operator, the API): items whose
    action is shared with unselected IDs are refused, or with ``single_user`` given their
    own copies first (:func:`.scope.resolve_shared`); the copies are undone when planning
    fails, when an item fails or when nothing is left to refine, and else travel with the
    refined items (``RefinedItem.copies``) so that a refused write undoes them. Without it
    (the preview) nothing is changed. ``scene``: for the ``PREVIEW`` frame range.
    ``actions``: per item, the ``(action, slot)`` to read from instead of the assigned
    action (:func:`.read.read_items`; the control keys), or None. ``progress(i)`` is
    called after item i is read. Items of the same kind (key count,
    cycle, group, spins or not) are refined together in one vectorized core call; items
    with holds (``keep_holds``) or a partial frame range piece by piece
    (:func:`liesub_addon.core.holds.refine_pieces`), pieces of equal key counts together.
    When a batched call fails, its items are refined one by one so that each outcome names
    its own item.
    """
    shared = resolve_shared(items, options.single_user, refuse=prepare)
    given = None
    if actions is not None:
        by_id = {id(item): a for item, a in zip(items, actions, strict=True)}
        given = [by_id[id(item)] for item in shared.items]
    try:
        inner = _plan(shared.items, options, progress, scene, stop_at_error, given)
    except Exception:
        shared.copies.undo()
        raise
    refined = [o for o in inner if isinstance(o, RefinedItem)]
    failed = any(_is_failure(o) for o in inner)
    if failed or not refined:          # nothing will be written: no copy either
        shared.copies.undo()
    else:
        for item in refined:
            item.copies = shared.copies
    by_item = {id(i): o for i, o in zip(shared.items, inner, strict=True)}
    for index, labels in shared.followers.items():
        outcome = inner[index]
        if isinstance(outcome, RefinedItem):
            outcome.shared_with.extend(labels)
    outcomes = []
    for item in items:
        outcome = by_item.get(id(item))
        if outcome is None:           # a follower: find the leader it shares with
            label = item_label(item)
            leader = next(inner[i] for i, labels in shared.followers.items()
                          if label in labels)
            outcome = SharedResult(leader) if isinstance(leader, RefinedItem) else leader
        outcomes.append(outcome)
    return outcomes


def _is_failure(outcome) -> bool:
    """An outcome that stops the run from writing (anything but refined or skipped)."""
    if isinstance(outcome, ChannelError):
        return not outcome.too_few_keys
    return not isinstance(outcome, (RefinedItem, SharedResult))


def plan_items(items, options: Options, progress=None, *, prepare=False, scene=None,
               actions=None):
    """Read and refine every item; returns ``(refined items, skipped)``.

    Raises :class:`.items.ChannelError` or :class:`PlanError` for the first item with a
    problem (NaN keys, bad scale, linked data, a shared action, ...). Items with fewer than
    two keys (in the frame range) are left out and their messages returned in ``skipped``;
    items that share another item's F-curves are refined once, with it. See
    :func:`plan_each`.
    """
    plans, skipped = [], []
    for outcome in plan_each(items, options, progress, stop_at_error=True,
                             prepare=prepare, scene=scene, actions=actions):
        if isinstance(outcome, RefinedItem):
            plans.append(outcome)
        elif isinstance(outcome, ChannelError):
            skipped.append(str(outcome))
    return plans, skipped


def _opened(keys, differences):
    """(times, poses, scales, differences) of an item as an open sequence: a cyclic one
    gets its closing key (the first pose one period later)."""
    if not keys.cyclic:
        return keys.times, keys.poses, keys.scales, differences
    return (np.append(keys.times, keys.times[0] + keys.period),
            np.concatenate((keys.poses, keys.poses[:1])),
            np.concatenate((keys.scales, keys.scales[:1])), differences)


def _holds(entries) -> np.ndarray:
    """Per entry, whether its keys have a hold (batched by key count)."""
    out = np.zeros(len(entries), dtype=bool)
    by_len: dict = {}
    for i, e in enumerate(entries):
        by_len.setdefault((len(e[4][0]), e[4][3] is None), []).append(i)
    for members in by_len.values():
        seqs = [entries[i][4] for i in members]
        V = None if seqs[0][3] is None else np.stack([q[3] for q in seqs])
        still = hold_intervals(np.stack([q[1] for q in seqs]), np.stack([q[2] for q in seqs]),
                               V)
        out[members] = still.any(axis=1)
    return out


def _refined(batch, refine, options, scheme, stop_at_error) -> list:
    """``refine(batch, options, scheme)``; when it fails, each entry alone, so that every
    outcome names its own item (a RefinedItem or the PlanError)."""
    try:
        return refine(batch, options, scheme)
    except PlanError as err:
        if stop_at_error:
            raise
        if len(batch) == 1:
            return [err]
    out = []
    for entry in batch:
        try:
            out.extend(refine([entry], options, scheme))
        except PlanError as err:
            out.append(err)
    return out


def _plan(items, options: Options, progress, scene, stop_at_error, actions=None) -> list:
    """One outcome per item of ``items`` (see :func:`plan_each`; no shared actions here)."""
    scheme = options.core_scheme()
    try:
        spans = frame_spans(items, options, scene)
    except RangeError as err:
        raise PlanError(f"Frame range: {err}") from err
    outcomes: list = [None] * len(items)
    live = []
    for i, span in enumerate(spans):
        if isinstance(span, ChannelError):
            outcomes[i] = span
        else:
            live.append((i, span))
    results = read_items([items[i] for i, _ in live], cyclic=options.cyclic,
                         rotation_path=options.rotation_path,
                         actions=None if actions is None else [actions[i] for i, _ in live])
    good = []                   # (index, keys, span) of the items read
    for n, (keys, (i, span)) in enumerate(zip(results, live, strict=True)):
        if isinstance(keys, ChannelError):
            if stop_at_error and not keys.too_few_keys:
                raise keys
            outcomes[i] = keys
            continue
        good.append((i, keys, span))
        if progress is not None:
            progress(n + 1)
    groups = item_groups([keys for _, keys, _ in good], options)
    cuts = _fit_cuts(items, [i for i, _, _ in good], actions)
    whole, split = [], []   # (index, entry); split entries: (*entry, open sequence, span)
    for (i, keys, span), grouped, cut in zip(good, groups, cuts, strict=True):
        entry = (keys, *grouped)
        if cut[0] or cut[1] is not None:
            # fitted controls split at impacts or reaching past the dense keys: refined
            # piece by piece and played over the dense frames, as they were fitted
            split.append((i, (*entry, _opened(keys, entry[2]), span, cut)))
            continue
        if span is not None:
            seq = _opened(keys, entry[2])
            first, last = span_indices(seq[0], *span)
            if last - first < 1:
                outcomes[i] = ChannelError(
                    keys.label, f"has fewer than two keys in the frame range {span[0]:g} to "
                    f"{span[1]:g}", "too_few_keys")
                continue
            # Every key inside (a cyclic item's closing key need not be): refined whole.
            if first > 0 or last < len(keys.times) - 1:
                split.append((i, (*entry, seq, (float(seq[0][first]), float(seq[0][last])))))
                continue
        if options.keep_holds:
            split.append((i, (*entry, _opened(keys, entry[2]), None)))
        else:
            # a fitted item: keyed at its dense keys too, a cycle up to its last one
            whole.append((i, entry if cut[2] is None else (*entry, cut[2])))
    if split:
        holds = _holds([e for _, e in split]).tolist()
        whole += [(i, e[:4]) for (i, e), h in zip(split, holds, strict=True)
                  if not h and e[5] is None and len(e) < 7]
        split = [(i, e) for (i, e), h in zip(split, holds, strict=True)
                 if h or e[5] is not None or len(e) == 7]
    batches: dict[tuple, list] = {}
    for i, entry in whole:
        keys, group, differences = entry[:3]
        kind = (len(keys.times), bool(keys.cyclic), group, differences is None)
        batches.setdefault(kind, []).append((i, entry))
    for entry in split:
        batches.setdefault(("split", entry[1][1], entry[1][4][3] is None), []).append(entry)
    for kind, batch in batches.items():
        refine = refine_split if kind[0] == "split" else refine_batch
        done = _refined([e for _, e in batch], refine, options, scheme, stop_at_error)
        for (i, _), outcome in zip(batch, done, strict=True):
            outcomes[i] = outcome
    return outcomes


def _fit_cuts(items, indices, actions) -> list:
    """Per item ``items[i]`` (i of ``indices``): ``(cuts, crop, dense)``, the key times
    where its fitted controls were split at impacts (:func:`.controls.fit_splits` of the
    action read, or ``()``), the frames its refinement is played over
    (:func:`.controls.fit_crop`, or None) and the key times of its dense keys
    (:func:`.controls.fit_dense_times`, or None)."""
    out = []
    for i in indices:
        item = items[i]
        if actions is not None and actions[i] is not None:
            action, slot = actions[i]
        else:
            ad = item.id_data.animation_data
            action = ad.action if ad is not None else None
            slot = compat.assigned_slot(item.id_data)
        out.append((controls.fit_splits(item, action, slot), controls.fit_crop(
            item, action, slot), controls.fit_dense_times(item, action, slot))
                   if action is not None else ((), None, None))
    return out


def refine_split(batch, options: Options, scheme: Scheme) -> list[RefinedItem]:
    """Refine items with holds, a frame range or fit splits piece by piece (one group,
    differences for all or none); ``batch`` entries are ``(keys, group, differences, note,
    open sequence, span)``, with ``(split times, crop, dense key times)`` last for fitted
    items (split at impacts, or with controls past the dense keys; the dense keys between
    whole frames are keyed too)."""
    group = batch[0][1]
    try:
        refined = refine_pieces([e[4] for e in batch], scheme, options.rounds, group=group,
                                placement=options.key_placement.lower(),
                                holds=options.keep_holds, spans=[e[5] for e in batch],
                                breaks=[e[6][0] if len(e) == 7 else None for e in batch],
                                crops=[e[6][1] if len(e) == 7 else None for e in batch],
                                also_at=None if options.key_placement != "FRAMES" else
                                [e[6][2] if len(e) == 7 else None for e in batch],
                                ends=options.core_ends())
    except KeysError as err:
        label = batch[err.index][0].label if err.index is not None else batch[0][0].label
        raise PlanError(f"{label}: {err.message}") from err
    except (ValueError, FloatingPointError) as err:
        raise PlanError(f"{batch[0][0].label}: {err}") from err
    return [RefinedItem(keys=e[0], group=e[1], refined=r, note=e[3], span=e[5])
            for e, r in zip(batch, refined, strict=True)]


def write_plans(plans, keep_original: bool, counts=None, destination=None,
                interpolation: str = "LINEAR") -> int:
    """Write every refined item's dense keys (all outputs are checked before the first write).

    With ``keep_original`` each action is copied once, before its first item is written,
    so items sharing an action (pose bones of one armature) share one copy that holds all
    of their original keys. An item with a span has only the keys in it replaced. When the
    write is refused, the run's single-user copies are undone. ``interpolation``:
    ``"LINEAR"`` or ``"BEZIER"`` keys (the option of that name).
    """
    try:
        return write_items(
            [(p.keys, p.refined.times, p.refined.poses, p.refined.scales, p.span,
              p.refined.differences)
             for p in plans],
            keep_original=keep_original, counts=counts, destination=destination,
            interpolation=interpolation,
        )
    except ChannelError:
        if plans and plans[0].copies is not None:
            plans[0].copies.undo()
        raise


#: Items named in one note of the report (the rest are counted).
_NAMED = 3


def sign_flips_note(flipped) -> str | None:
    """The note on the quaternion sign flips read as poses: ``flipped`` [(label, count)]
    of the items that had any (a count and up to three items named), or None."""
    if not flipped:
        return None
    n = sum(k for _, k in flipped)
    named = ", ".join(f"{label} {k}" for label, k in flipped[:_NAMED])
    if len(flipped) > _NAMED:
        named += f" and {len(flipped) - _NAMED} more items"
    return (f"{n} quaternion sign flip{'s' if n != 1 else ''} read as poses, the short way "
            f"({named})")


def drivers_warning(keys) -> str | None:
    """The warning for the keyed channels of an item that drivers override, or None."""
    if not keys.drivers:
        return None
    return f"drivers override the refined keys of {keys.label}: " + ", ".join(keys.drivers)


def simulation_warning(keys) -> str | None:
    """The warning for an item whose keys the rigid-body simulation overrides, or None."""
    if not simulated(keys.item):
        return None
    return (f"the rigid-body simulation moves {keys.label} and overrides its refined keys "
            "(its rigid body is Dynamic and not Animated)")


def summary_message(summary: RunSummary, options: Options, scheme: Scheme) -> str:
    n = len(summary.items)
    text = (
        f"Refined {n} item{'s' if n != 1 else ''}, {summary.keys_written} keys written; "
        f"{scheme_label(options)} {scheme_verdict(scheme)}"
    )
    if summary.notes:            # the report keeps them all; the status bar the first few
        text += "; " + "; ".join(summary.notes[:_NAMED])
        if len(summary.notes) > _NAMED:
            text += f"; and {len(summary.notes) - _NAMED} more notes"
    if summary.warnings:
        text += "; " + "; ".join(summary.warnings[:_NAMED])
        if len(summary.warnings) > _NAMED:
            text += f"; and {len(summary.warnings) - _NAMED} more warnings"
    return text
