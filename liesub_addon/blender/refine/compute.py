"""The core calls of a refinement: items of one kind refined together, or piece by piece.

:func:`refine_batch` refines items with the same key count, cycle flag and group in one
:func:`liesub_addon.core.refine_many` call (the log-exponential scheme T of the paper,
(3.6)-(3.7)); :func:`refine_split` refines items with holds, a frame range or fit splits
piece by piece (:func:`liesub_addon.core.holds.refine_pieces`). Their input is a list of
:class:`Entry`, their output :class:`RefinedItem`; a failure is a :class:`PlanError` that
names its item.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...core.holds import refine_pieces
from ...core.keys import KeysError, RefinedKeys, refine_many
from ...core.schemes import Scheme
from ...run_options import Options
from ..items import ItemError

__all__ = ["Entry", "FitCut", "PlanError", "RefinedItem", "refine_batch", "refine_split"]


class PlanError(ItemError):
    """A selected item cannot be refined: ``item`` is its label (None: the whole run, e.g.
    an unusable frame range) and ``message`` what is wrong; ``str(err)`` names the item."""


@dataclass(frozen=True, slots=True)
class FitCut:
    """How an item's fitted controls are refined (:mod:`..controls.links`' fit records):
    ``breaks`` the key times where they were split at impacts, ``crop`` the frames the
    refinement is played over (controls reaching past the dense keys; None: all),
    ``dense`` the key times of the dense keys (None: not fitted)."""

    breaks: tuple = ()
    crop: tuple[float, float] | None = None
    dense: np.ndarray | None = None

    @property
    def pieces(self) -> bool:
        """Refined piece by piece and played over the dense frames, as it was fitted."""
        return bool(len(self.breaks)) or self.crop is not None


@dataclass(slots=True)
class Entry:
    """One item read, waiting to be refined: its keys (:class:`..read.keys.ItemKeys`),
    group, differences and note (:class:`.groups.ItemGroup`), and for
    :func:`refine_batch` the key times of its dense keys (a fitted item; Whole Frames keys
    them too); for :func:`refine_split` its keys as an open ``sequence`` ``(times, poses,
    scales, differences)``, the ``span`` of frames replaced (None: every key) and the
    ``cut`` of fitted controls (None: not fitted)."""

    keys: object
    group: str
    differences: np.ndarray | None
    note: str | None
    dense: np.ndarray | None = None
    sequence: tuple | None = None
    span: tuple[float, float] | None = None
    cut: FitCut | None = None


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


def refine_batch(batch: list[Entry], options: Options, scheme: Scheme) -> list[RefinedItem]:
    """Refine items of one kind (same key count, cycle flag and group) in one core call.

    An entry with ``dense`` key times (a fitted item, :func:`..controls.links.
    fit_dense_times`) is keyed with Whole Frames at those of them between whole frames
    too, and a cycle's refined keys end on its last dense key (:func:`_fitted_cycle`).
    Every item in the batch has differences, or none has.
    """
    first = batch[0]
    dense = [e.dense for e in batch]
    try:
        refined = refine_many(
            np.stack([e.keys.times for e in batch]),
            np.stack([e.keys.poses for e in batch]),
            np.stack([e.keys.scales for e in batch]),
            scheme,
            options.rounds,
            group=first.group,
            closed=first.keys.cyclic,
            period=[e.keys.period for e in batch] if first.keys.cyclic else None,
            differences=(None if first.differences is None
                         else np.stack([e.differences for e in batch])),
            placement=options.key_placement.lower(),
            ends=options.core_ends(),
            also_at=dense if options.key_placement == "FRAMES" and any(
                d is not None for d in dense) else None,
        )
    except (KeysError, ValueError, FloatingPointError) as err:
        raise _plan_error(batch, err) from err
    return [RefinedItem(keys=e.keys, group=e.group, note=e.note,
                        refined=r if e.dense is None or not e.keys.cyclic
                        else _fitted_cycle(r, e.dense))
            for e, r in zip(batch, refined, strict=True)]


def _plan_error(batch: list[Entry], err: Exception) -> PlanError:
    """The core's error as the :class:`PlanError` of the item it is about (the batch's
    first when the core names none)."""
    if isinstance(err, KeysError):
        keys = batch[err.index if err.index is not None else 0].keys
        return PlanError(keys.label, err.message)
    return PlanError(batch[0].keys.label, str(err))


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


def refine_split(batch: list[Entry], options: Options, scheme: Scheme) -> list[RefinedItem]:
    """Refine items with holds, a frame range or fit splits piece by piece (one group,
    differences for all or none), each entry from its open ``sequence`` over its
    ``span``; fitted items (``cut``: split at impacts, or with controls past the dense
    keys) are split and cropped as fitted, and the dense keys between whole frames are
    keyed too."""
    cuts = [e.cut for e in batch]
    try:
        refined = refine_pieces([e.sequence for e in batch], scheme, options.rounds,
                                group=batch[0].group, placement=options.key_placement.lower(),
                                holds=options.keep_holds, spans=[e.span for e in batch],
                                breaks=[None if c is None else c.breaks for c in cuts],
                                crops=[None if c is None else c.crop for c in cuts],
                                also_at=None if options.key_placement != "FRAMES" else
                                [None if c is None else c.dense for c in cuts],
                                ends=options.core_ends())
    except (KeysError, ValueError, FloatingPointError) as err:
        raise _plan_error(batch, err) from err
    return [RefinedItem(keys=e.keys, group=e.group, refined=r, note=e.note, span=e.span)
            for e, r in zip(batch, refined, strict=True)]
