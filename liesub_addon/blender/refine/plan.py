"""The refine steps: read items -> core -> refined items -> write; used by the run
(:mod:`..run`, behind the operator and the API), the preview and the controls.

:func:`plan_each` reads the keyed transforms of items through :mod:`..read`, chooses the
Lie group of each item (:mod:`.groups`) and refines items of one kind together
(:mod:`.compute`). :func:`write_plans` writes the refined keys back once every item was
computed. What the run says is in :mod:`.messages`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ...core.holds import hold_intervals, span_indices
from ...run_options import Options
from .. import compat
from ..controls import links as controls
from ..items import ChannelError, item_label
from ..read.keys import read_items
from ..read.scope import RangeError, frame_spans, resolve_shared
from ..write.keys import write_items
from .compute import Entry, FitCut, PlanError, RefinedItem, refine_batch, refine_split
from .groups import item_group, item_groups
from .messages import (
    RunSummary,
    drivers_warning,
    make_scheme,
    scheme_label,
    scheme_verdict,
    sign_flips_note,
    simulation_warning,
    summary_message,
)

#: The refine step's interface (the names other modules and scripts use from here).
__all__ = ["Entry", "Options", "PlanError", "RefinedItem", "RunSummary", "SharedResult",
           "drivers_warning", "item_group", "item_groups", "make_scheme", "plan_each",
           "plan_items", "refine_batch", "refine_split", "scheme_label", "scheme_verdict",
           "sign_flips_note", "simulation_warning", "summary_message", "write_plans"]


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


def _opened(keys, differences) -> tuple:
    """(times, poses, scales, differences) of an item as an open sequence: a cyclic one
    gets its closing key (the first pose one period later)."""
    if not keys.cyclic:
        return keys.times, keys.poses, keys.scales, differences
    return (np.append(keys.times, keys.times[0] + keys.period),
            np.concatenate((keys.poses, keys.poses[:1])),
            np.concatenate((keys.scales, keys.scales[:1])), differences)


def _holds(entries: list[Entry]) -> np.ndarray:
    """Per entry, whether its keys (its open sequence) have a hold (batched by key count)."""
    out = np.zeros(len(entries), dtype=bool)
    by_len: dict = {}
    for i, e in enumerate(entries):
        by_len.setdefault((len(e.sequence[0]), e.differences is None), []).append(i)
    for members in by_len.values():
        seqs = [entries[i].sequence for i in members]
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
        raise PlanError(None, f"Frame range: {err}") from err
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
    whole, split = [], []   # (index, Entry): refined whole / piece by piece
    for (i, keys, span), grouped, cut in zip(good, groups, cuts, strict=True):
        entry = Entry(keys, *grouped)
        if cut.pieces:
            # fitted controls split at impacts or reaching past the dense keys: refined
            # piece by piece and played over the dense frames, as they were fitted
            split.append((i, replace(entry, sequence=_opened(keys, entry.differences),
                                     span=span, cut=cut)))
            continue
        if span is not None:
            seq = _opened(keys, entry.differences)
            first, last = span_indices(seq[0], *span)
            if last - first < 1:
                outcomes[i] = ChannelError(
                    keys.label, f"has fewer than two keys in the frame range {span[0]:g} to "
                    f"{span[1]:g}", "too_few_keys")
                continue
            # Every key inside (a cyclic item's closing key need not be): refined whole.
            if first > 0 or last < len(keys.times) - 1:
                split.append((i, replace(entry, sequence=seq, span=(float(seq[0][first]),
                                                                    float(seq[0][last])))))
                continue
        if options.keep_holds:
            split.append((i, replace(entry, sequence=_opened(keys, entry.differences))))
        else:
            # a fitted item: keyed at its dense keys too, a cycle up to its last one
            whole.append((i, replace(entry, dense=cut.dense)))
    if split:     # items without a hold, a span or a cut are refined whole after all
        holds = _holds([e for _, e in split]).tolist()
        alone = [h or e.span is not None or e.cut is not None
                 for (_, e), h in zip(split, holds, strict=True)]
        whole += [(i, replace(e, sequence=None)) for (i, e), a in zip(split, alone, strict=True)
                  if not a]
        split = [entry for entry, a in zip(split, alone, strict=True) if a]
    batches: dict[tuple, list] = {}       # one core call per kind of item
    for i, e in whole:
        kind = (refine_batch, len(e.keys.times), bool(e.keys.cyclic), e.group,
                e.differences is None)
        batches.setdefault(kind, []).append((i, e))
    for i, e in split:
        batches.setdefault((refine_split, e.group, e.differences is None), []).append((i, e))
    for (refine, *_), batch in batches.items():
        done = _refined([e for _, e in batch], refine, options, scheme, stop_at_error)
        for (i, _), outcome in zip(batch, done, strict=True):
            outcomes[i] = outcome
    return outcomes


def _fit_cuts(items, indices, actions) -> list[FitCut]:
    """Per item ``items[i]`` (i of ``indices``): the :class:`.compute.FitCut` of the
    action read (:func:`..controls.links.fit_splits`, ``fit_crop`` and
    ``fit_dense_times``; an empty one for an item that was not fitted)."""
    out = []
    for i in indices:
        item = items[i]
        if actions is not None and actions[i] is not None:
            action, slot = actions[i]
        else:
            ad = item.id_data.animation_data
            action = ad.action if ad is not None else None
            slot = compat.assigned_slot(item.id_data)
        out.append(FitCut(controls.fit_splits(item, action, slot),
                          controls.fit_crop(item, action, slot),
                          controls.fit_dense_times(item, action, slot))
                   if action is not None else FitCut())
    return out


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
