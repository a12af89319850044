"""What a refinement says: the scheme's name and verdict, notes and warnings, the summary.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ...core.analysis import verdict as _theorem5_verdict
from ...core.schemes import Scheme
from ...run_options import Options
from ..read.animdata import simulated

__all__ = ["RunSummary", "drivers_warning", "make_scheme", "scheme_label", "scheme_verdict",
           "first_few", "sign_flips_note", "simulation_warning", "summary_message"]


def make_scheme(scheme: str, degree: int = 3, tension=None) -> Scheme:
    """The core scheme for an operator ``scheme`` identifier (``'CUBIC_BSPLINE'``, ...)."""
    return Options(scheme=scheme, degree=degree, tension=tension).core_scheme()


def scheme_label(options: Options) -> str:
    """A short human name: ``cubic_bspline``, ``four_point (w = 1/16)``, ``bspline (degree 5)``."""
    return options.label()


def scheme_verdict(scheme: Scheme) -> str:
    """The smoothness verdict of the scheme's log-exponential analogue (Theorem 5)."""
    return _theorem5_verdict(scheme)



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

    @classmethod
    def of(cls, report) -> RunSummary:
        """The summary of a refinement's :class:`..report.Report` (what the refine
        operator keeps of its last run)."""
        return cls(items=[item.label for item in report.refined],
                   keys_written=report.keys_written,
                   skipped=[w for item in report.skipped for w in item.warnings],
                   notes=list(report.notes), message=report.message, report=report,
                   warnings=[w for item in report.refined for w in item.warnings],
                   sign_flips=sum(item.sign_flips for item in report.refined))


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


def first_few(texts, what: str) -> str:
    """The first few ``texts`` joined by ``"; "``, and ``"and N more <what>"`` for the rest
    (a message names a few; the report keeps them all)."""
    text = "; ".join(texts[:_NAMED])
    if len(texts) > _NAMED:
        text += f"; and {len(texts) - _NAMED} more {what}"
    return text


def summary_message(report, options: Options, scheme: Scheme) -> str:
    """The message of a refinement's report (:class:`..report.Report`): the items refined,
    the keys written, the scheme and its verdict, the first few notes and warnings."""
    refined = report.refined
    n = len(refined)
    text = (
        f"Refined {n} item{'s' if n != 1 else ''}, {report.keys_written} keys written; "
        f"{scheme_label(options)} {scheme_verdict(scheme)}"
    )
    if report.notes:
        text += "; " + first_few(report.notes, "notes")
    warnings = [w for r in refined for w in r.warnings]
    if warnings:
        text += "; " + first_few(warnings, "warnings")
    return text
