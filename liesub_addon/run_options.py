"""The options of a run and of each surface, from the table of :mod:`liesub_addon.options`.

- :class:`Options`: the options of one run, a frozen dataclass generated from
  :data:`~liesub_addon.options.OPTIONS` (one field per option, its default the table's;
  ``tension`` None means the scheme's standard tension). The operators, the preferences,
  the API and the batch command all make one.
- :func:`resolve_tension`: the one place a run's tension is decided (a value given for the
  scheme, a settings block's value for it, or the scheme's standard one).
- :data:`SETTING_NAMES`, :func:`setting_name`, :func:`options_of`, :func:`shown_options`,
  :func:`own_option`, :class:`OperationValues`: which options an operation has and which a
  panel draws.

No bpy here. (:mod:`liesub_addon.options` itself imports nothing, so that the batch entry
can read it from its file before Blender is imported; this module is its companion.)
"""

from __future__ import annotations

from dataclasses import field, make_dataclass
from fractions import Fraction

from .options import (
    BY_NAME,
    CORE_SCHEMES,
    DEGREE_SCHEMES,
    FIT,
    FIT_SETTINGS,
    INTERPOLATORY_SCHEMES,
    OPTIONS,
    REFINE,
    STANDARD_TENSION,
    TENSION_SCHEMES,
    TENSIONS,
    Option,
)

__all__ = ["OPERATION_SETTINGS", "SETTING_NAMES", "OperationValues", "Options", "options_of",
           "own_option", "resolve_tension", "setting_name", "settings_tension", "shown_options",
           "tension_setting"]


def tension_setting(scheme: str) -> str:
    """The settings property holding the tension of ``scheme``.

    A scheme without a tension gets the first one's (four-point), the value the operator's
    unused tension property is given.
    """
    for tension in TENSIONS:
        if tension.scheme == scheme:
            return tension.setting
    return TENSIONS[0].setting


def settings_tension(settings, scheme: str) -> float:
    """The tension a settings block (add-on preferences, ``WindowManager.liesub``) holds for
    ``scheme`` (its per-scheme property, :func:`tension_setting`), as stored."""
    return getattr(settings, tension_setting(scheme))


def resolve_tension(scheme: str, value=None, settings=None) -> Fraction | None:
    """The tension a run with ``scheme`` uses: None for a scheme without one; else ``value``
    (a value given for this scheme), else ``settings``' value for the scheme
    (:func:`settings_tension`), else the scheme's standard tension (exact).

    A value is read at the precision of a float property: Blender stores them in single
    precision, ``0.05`` comes back as ``0.0500000007...``, and seven significant digits
    recover what was typed (``1/20``), so the exact analysis sees the intended number.
    """
    if scheme not in TENSION_SCHEMES:
        return None
    if value is None and settings is not None:
        value = settings_tension(settings, scheme)
    if value is None:
        return STANDARD_TENSION[scheme]
    if isinstance(value, Fraction):
        return value
    return Fraction(f"{float(value):.7g}")


#: Names of the options every settings block holds under the option's own name (the
#: tension is held per scheme, see :data:`TENSIONS`).
SETTING_NAMES = tuple(option.name for option in OPTIONS if option.name != "tension")

#: The setting names of each operation's options.
OPERATION_SETTINGS = {operation: tuple(name for name in SETTING_NAMES
                                       if BY_NAME[name].belongs_to(operation))
                      for operation in (REFINE, FIT)}


def setting_name(name: str, operation: str = REFINE) -> str:
    """The settings property holding option ``name`` for ``operation`` (``fit_scheme`` for
    the fit's scheme; the option's name otherwise)."""
    return FIT_SETTINGS.get(name, name) if operation == FIT else name


# ---------------------------------------------------------------------------- the type
_KINDS = {"enum": str, "int": int, "float": float, "bool": bool}


def _from_settings(cls, settings, operation: str = REFINE):
    """From a settings block (add-on preferences or ``WindowManager.liesub``): the values
    it holds for ``operation`` (the fit's scheme, group and ends are its ``fit_...``
    settings), the tension the block's for the scheme."""
    values = {name: getattr(settings, setting_name(name, operation)) for name in SETTING_NAMES}
    return cls(tension=resolve_tension(values["scheme"], settings=settings), **values)


def _used_tension(self) -> Fraction | None:
    """The tension the run uses: the one given or the scheme's standard one; None for a
    scheme without a tension."""
    if self.scheme not in TENSION_SCHEMES:
        return None
    return STANDARD_TENSION[self.scheme] if self.tension is None else self.tension


def _core_ends(self) -> str:
    """The core's end rule of open curves (``ends`` of :func:`liesub_addon.core.subdivide`):
    ``"extrapolate"`` for EXTRAPOLATE with an interpolatory scheme, else ``"reflect"`` (a
    setting left at EXTRAPOLATE while another scheme is chosen, where it is not shown,
    does not apply)."""
    if self.ends == "EXTRAPOLATE" and self.scheme in INTERPOLATORY_SCHEMES:
        return "extrapolate"
    return "reflect"


def _core_scheme(self):
    """The :class:`~liesub_addon.core.schemes.Scheme` these options name."""
    from .core.schemes import as_fraction, get_scheme

    if self.scheme not in CORE_SCHEMES:
        raise ValueError(f"unknown scheme {self.scheme!r}")
    name = CORE_SCHEMES[self.scheme]
    if self.scheme in TENSION_SCHEMES:
        return get_scheme(name, w=as_fraction(self.used_tension(), "tension"))
    if self.scheme in DEGREE_SCHEMES:
        return get_scheme(name, degree=int(self.degree))
    return get_scheme(name)


def _label(self) -> str:
    """A short human name: ``cubic_bspline``, ``four_point (w = 1/16)``, ``bspline (degree
    5)``."""
    base = CORE_SCHEMES[self.scheme]
    if self.scheme in TENSION_SCHEMES:
        return f"{base} (w = {self.used_tension()})"
    if self.scheme in DEGREE_SCHEMES:
        return f"{base} (degree {self.degree})"
    return base


def _field(option: Option):
    if option.name == "tension":         # None: the scheme's standard tension
        return option.name, Fraction | None, field(default=None)
    return option.name, _KINDS[option.kind], field(default=option.default)


#: The options of one run (:mod:`liesub_addon.options`' table, one field per option with
#: its default); frozen, so a run cannot change them. ``Options.from_settings(settings,
#: operation)`` reads a settings block; ``core_scheme()``, ``core_ends()``,
#: ``used_tension()`` and ``label()`` are what the core and the report are given.
Options = make_dataclass(
    "Options", [_field(option) for option in OPTIONS], frozen=True, slots=True,
    namespace={"from_settings": classmethod(_from_settings), "core_scheme": _core_scheme,
               "core_ends": _core_ends, "used_tension": _used_tension, "label": _label,
               "__doc__": "The options of one run, one field per option of the table "
                          "(liesub_addon.options.OPTIONS); tension None: the standard one."},
)
Options.__module__ = __name__   # (make_dataclass's own ``module`` is Python 3.12+)


# ------------------------------------------------------------------------ the surfaces
class OperationValues:
    """The option values a settings block holds for one operation, by option name
    (``values.scheme`` is the block's ``fit_scheme`` for the fit), for
    :meth:`Option.shown_with` and :func:`shown_options`."""

    __slots__ = ("settings", "operation")

    def __init__(self, settings, operation: str):
        self.settings = settings
        self.operation = operation

    def __getattr__(self, name):
        return getattr(self.settings, setting_name(name, self.operation))


def options_of(operation: str) -> tuple[Option, ...]:
    """The options of one operation (:data:`REFINE` or :data:`FIT`), in table order."""
    return tuple(option for option in OPTIONS if option.belongs_to(operation))


def shown_options(scheme: str, values=None, operation: str = REFINE,
                  only: bool = False) -> tuple[Option, ...]:
    """The options of ``operation`` that apply to ``scheme``, in the order the panels draw
    them; with ``values`` (an object with the current option values as attributes: a
    settings block, the operator; :class:`OperationValues`) only those whose ``shown_when``
    holds for them. ``only``: the options a box of ``operation`` draws beside the shared ones
    (:func:`own_option`)."""
    return tuple(option for option in OPTIONS if option.belongs_to(operation)
                 and (not only or own_option(option, operation))
                 and option.applies_to(scheme)
                 and (values is None or option.shown_with(values)))


def own_option(option: Option, operation: str) -> bool:
    """The option is drawn in ``operation``'s own box of the panel: it is ``operation``'s
    alone, or the fit's value is held apart (:data:`FIT_SETTINGS`), or it follows a scheme
    held apart (the degree, the tension: shown for the box's own scheme)."""
    if option.operations == {operation}:
        return True
    if operation != FIT:
        return False
    return option.name in FIT_SETTINGS or bool(option.schemes or option.scheme_values())


