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

from ..core import path_differences
from ..core.analysis import verdict as _theorem5_verdict
from ..core.groups import SE3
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
    shortest_rotation: bool = BY_NAME["shortest_rotation"].default
    interpolation: str = BY_NAME["interpolation"].default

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
    message: str = ""
    report: object = None  # the run's liesub_addon.api.Report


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
    group, note = choose_group(keys, options.group)
    differences = None
    if not options.shortest_rotation and keys.segment_samples is not None:
        differences = path_differences(keys.segment_samples, group)
        if group == "SE3" and np.any(SE3.stretch(differences) > SCREW_STRETCH_LIMIT):
            # A keyed whole turn that also travels sideways has no reasonable screw motion.
            group = "SO3xR3"
            differences = path_differences(keys.segment_samples, group)
            note = (f"SO(3) x R3 used for {keys.label}: a keyed full turn with sideways "
                    "travel has no screw motion")
    return group, differences, note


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


def plan_each(items, options: Options, progress=None, *, stop_at_error=False) -> list:
    """Read and refine every item; returns one outcome per item, in the order of ``items``:
    its :class:`RefinedItem`, or the :class:`.items.ChannelError` / :class:`PlanError`
    that names its problem (``too_few_keys`` set on the error of an item with fewer than
    two keys).

    ``stop_at_error``: raise the first read error (other than too few keys) at once,
    before anything is refined. ``progress(i)`` is called after item i is read. Items of
    the same kind (key count, cycle, group, spins or not) are refined together in one
    vectorized core call; when such a call fails, its items are refined one by one so that
    each outcome names its own item.
    """
    scheme = options.core_scheme()
    outcomes: list = [None] * len(items)
    read = []
    results = read_items(
        items, cyclic=options.cyclic, sample_spins=not options.shortest_rotation
    )
    for i, keys in enumerate(results):
        if isinstance(keys, ChannelError):
            if stop_at_error and not keys.too_few_keys:
                raise keys
            outcomes[i] = keys
            continue
        read.append((i, (keys, *item_group(keys, options))))
        if progress is not None:
            progress(i + 1)
    batches: dict[tuple, list] = {}
    for i, entry in read:
        keys, group, differences, _ = entry
        kind = (len(keys.times), bool(keys.cyclic), group, differences is None)
        batches.setdefault(kind, []).append((i, entry))
    for batch in batches.values():
        entries = [entry for _, entry in batch]
        try:
            refined = refine_batch(entries, options, scheme)
        except PlanError as err:
            if stop_at_error or len(batch) == 1:
                if stop_at_error:
                    raise
                outcomes[batch[0][0]] = err
                continue
            refined = []
            for entry in entries:
                try:
                    refined.extend(refine_batch([entry], options, scheme))
                except PlanError as one:
                    refined.append(one)
        for (i, _), item in zip(batch, refined, strict=True):
            outcomes[i] = item
    return outcomes


def plan_items(items, options: Options, progress=None):
    """Read and refine every item; returns ``(refined items, skipped)``.

    Raises :class:`.items.ChannelError` or :class:`PlanError` for the first item with a
    problem (NaN keys, bad scale, linked data, ...). Items with fewer than two keys are left
    out and their messages returned in ``skipped``. ``progress(i)`` is called after item i is
    read. See :func:`plan_each`.
    """
    plans, skipped = [], []
    for outcome in plan_each(items, options, progress, stop_at_error=True):
        if isinstance(outcome, RefinedItem):
            plans.append(outcome)
        else:
            skipped.append(str(outcome))
    return plans, skipped


def write_plans(plans, keep_original: bool, interpolation: str = "LINEAR") -> int:
    """Write every refined item's dense keys (all outputs are checked before the first write).

    With ``keep_original`` each action is copied once, before its first item is written,
    so items sharing an action (pose bones of one armature) share one copy that holds all
    of their original keys. ``interpolation``: ``"LINEAR"`` or ``"BEZIER"`` keys (the
    option of that name).
    """
    return write_items(
        [(p.keys, p.refined.times, p.refined.poses, p.refined.scales) for p in plans],
        keep_original=keep_original, interpolation=interpolation,
    )


def summary_message(summary: RunSummary, options: Options, scheme: Scheme) -> str:
    n = len(summary.items)
    text = (
        f"Refined {n} item{'s' if n != 1 else ''}, {summary.keys_written} keys written; "
        f"{scheme_label(options)} {scheme_verdict(scheme)}"
    )
    if summary.notes:
        text += "; " + "; ".join(summary.notes)
    return text
