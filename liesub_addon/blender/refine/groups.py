"""The Lie group each item is refined in, and its spin-aware differences.

SE(3) couples rotation and translation; SO(3) x R3 refines them apart (location partly
keyed, or a keyed whole turn that also travels sideways). Items with spin samples get the
differences that follow them, computed for many items at once.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ...core.groups import SE3, SO3, get_group
from ...run_options import Options

__all__ = ["SCREW_STRETCH_LIMIT", "ItemGroup", "choose_group", "item_group", "item_groups"]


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


class ItemGroup(NamedTuple):
    """The core group an item is refined in, its differences, and why the group differs
    from the chosen one."""

    group: str                       # "SE3" or "SO3xR3"
    differences: np.ndarray | None   # spin-aware differences (None: the short way)
    note: str | None


def item_group(keys, options: Options) -> ItemGroup:
    """The core group and the spin-aware differences of one item, and a note if any."""
    return item_groups([keys], options)[0]


def item_groups(keys_list, options: Options) -> list[ItemGroup]:
    """The :class:`ItemGroup` of each item (:func:`item_group`).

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
    return [ItemGroup(*entry) for entry in out]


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
