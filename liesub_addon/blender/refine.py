"""The refine steps: read items -> core -> refined items -> write; used by the operator,
the preview and the batch entry.

:func:`plan_items` reads the keyed transforms of items through :mod:`.read`, chooses the
Lie group of each item and refines items of one kind together with
:func:`liesub_addon.core.refine_many` (the log-exponential scheme T of the paper,
(3.6)-(3.7), on SE(3) or SO(3) x R^3, scale in the positive-scale group).
:func:`write_plans` writes the refined keys back once every item was computed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np

from ..core.analysis import verdict as _theorem5_verdict
from ..core.groups import SE3, SO3, get_group
from ..core.keys import KeysError, refine_many
from ..core.schemes import Scheme, as_fraction, get_scheme
from ..options import (
    BY_NAME,
    CORE_SCHEMES,
    DEGREE_SCHEMES,
    SETTING_NAMES,
    STANDARD_TENSION,
    TENSION_SCHEMES,
    tension_setting,
)
from .items import ChannelError
from .read import read_items
from .write import write_items


# ---------------------------------------------------------------------------------- options
@dataclass(frozen=True, slots=True)
class Options:
    """Refine options, independent of where they come from (operator, preferences, batch).

    The fields are the options of :data:`liesub_addon.options.OPTIONS`, with their defaults;
    ``tension`` None means the scheme's standard tension.
    """

    scheme: str = BY_NAME["scheme"].default
    degree: int = BY_NAME["degree"].default
    tension: Fraction | None = None
    rounds: int = BY_NAME["rounds"].default
    group: str = BY_NAME["group"].default
    cyclic: str = BY_NAME["cyclic"].default
    key_placement: str = BY_NAME["key_placement"].default
    keep_original: bool = BY_NAME["keep_original"].default
    rotation_path: str = BY_NAME["rotation_path"].default

    @classmethod
    def from_settings(cls, settings) -> Options:
        """From a settings block (add-on preferences or ``WindowManager.liesub``)."""
        values = {name: getattr(settings, name) for name in SETTING_NAMES}
        if settings.scheme in TENSION_SCHEMES:
            values["tension"] = tension_fraction(
                getattr(settings, tension_setting(settings.scheme))
            )
        return cls(**values)

    def core_scheme(self) -> Scheme:
        """The :class:`~liesub_addon.core.schemes.Scheme` these options name."""
        return make_scheme(self.scheme, self.degree, self.tension)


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


def choose_group(keys, group: str) -> tuple[str, str | None]:
    """The core group for an item, from the chosen group and which channels are keyed.

    SE(3) couples rotation and translation; it is used only when every location component
    is keyed. Location partly keyed: SO(3) x R^3, where each location component follows the
    linear rule on its own, so an unkeyed component stays exactly constant. Location not
    keyed at all: SO(3) x R^3 too (the translation is constant and is not written).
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

    ``batch`` is a list of ``(keys, group, differences, note)``; every item in it has
    differences, or none has.
    """
    keys0, group = batch[0][0], batch[0][1]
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
        )
    except KeysError as err:
        label = batch[err.index][0].label if err.index is not None else keys0.label
        raise PlanError(f"{label}: {err.message}") from err
    except (ValueError, FloatingPointError) as err:
        raise PlanError(f"{keys0.label}: {err}") from err
    return [RefinedItem(keys=k, group=g, refined=r, note=note)
            for (k, g, _, note), r in zip(batch, refined, strict=True)]


def plan_items(items, options: Options, progress=None):
    """Read and refine every item; returns ``(refined items, skipped)``.

    Raises :class:`.items.ChannelError` or :class:`PlanError` for the first item with a
    problem (NaN keys, bad scale, linked data, ...). Items with fewer than two keys are left
    out and their messages returned in ``skipped``. ``progress(i)`` is called after item i is
    read. Items of the same kind (key count, cycle, group, spins or not) are refined together
    in one vectorized core call.
    """
    scheme = options.core_scheme()
    skipped = []
    results = read_items(items, cyclic=options.cyclic, rotation_path=options.rotation_path)
    good = []
    for i, keys in enumerate(results):
        if isinstance(keys, ChannelError):
            if keys.too_few_keys:
                skipped.append(str(keys))
                continue
            raise keys
        good.append(keys)
        if progress is not None:
            progress(i + 1)
    read = [(keys, *entry) for keys, entry in zip(good, item_groups(good, options),
                                                  strict=True)]
    batches: dict[tuple, list] = {}
    for entry in read:
        keys, group, differences, _ = entry
        kind = (len(keys.times), bool(keys.cyclic), group, differences is None)
        batches.setdefault(kind, []).append(entry)
    planned = {}
    for batch in batches.values():
        for entry, item in zip(batch, refine_batch(batch, options, scheme), strict=True):
            planned[id(entry)] = item
    return [planned[id(entry)] for entry in read], skipped


def write_plans(plans, keep_original: bool) -> int:
    """Write every refined item's dense keys (all outputs are checked before the first write).

    With ``keep_original`` each action is copied once, before its first item is written,
    so items sharing an action (pose bones of one armature) share one copy that holds all
    of their original keys.
    """
    return write_items(
        [(p.keys, p.refined.times, p.refined.poses, p.refined.scales) for p in plans],
        keep_original=keep_original,
    )


#: Items named in one note of the report (the rest are counted).
_NAMED = 3


def read_report(summary: RunSummary, plans) -> None:
    """Add what the reading found to a run's summary: the quaternion sign flips read as
    poses (a count and a note naming the items) and, as warnings, the keyed channels that
    drivers override (named per item)."""
    flipped = [(p.keys.label, p.keys.sign_flips) for p in plans if p.keys.sign_flips]
    summary.sign_flips = sum(n for _, n in flipped)
    if flipped:
        n = summary.sign_flips
        named = ", ".join(f"{label} {k}" for label, k in flipped[:_NAMED])
        if len(flipped) > _NAMED:
            named += f" and {len(flipped) - _NAMED} more items"
        summary.notes.append(
            f"{n} quaternion sign flip{'s' if n != 1 else ''} read as poses, the short way "
            f"({named})")
    for p in plans:
        if p.keys.drivers:
            summary.warnings.append(
                f"drivers override the refined keys of {p.keys.label}: "
                + ", ".join(p.keys.drivers))


def summary_message(summary: RunSummary, options: Options, scheme: Scheme) -> str:
    n = len(summary.items)
    text = (
        f"Refined {n} item{'s' if n != 1 else ''}, {summary.keys_written} keys written; "
        f"{scheme_label(options)} {scheme_verdict(scheme)}"
    )
    if summary.notes:
        text += "; " + "; ".join(summary.notes)
    if summary.warnings:
        text += "; " + "; ".join(summary.warnings[:_NAMED])
        if len(summary.warnings) > _NAMED:
            text += f"; and {len(summary.warnings) - _NAMED} more warnings"
    return text
