"""The values of refine options checked against the one table (:mod:`.options`):
:func:`check_options` for options given by name, :func:`check_value` for one. Needs no bpy,
as the table: the batch entry checks its flags with it before Blender is imported.
"""

from __future__ import annotations

import operator
from fractions import Fraction

from .options import BY_NAME, OPTIONS, REFINE, Option, OptionError, undeprecate

__all__ = ["check_options", "check_value"]


def _as_fraction(name: str, value) -> Fraction:
    """A float option's value as an exact fraction (a float by its shortest decimal form, so
    0.05 is 1/20; strings such as ``"1/16"`` are read exactly)."""
    if isinstance(value, bool):
        raise OptionError(name, f"must be a number, got {value!r}")
    try:
        if isinstance(value, str):
            result = Fraction(value.strip())
        elif isinstance(value, Fraction | int):
            result = Fraction(value)
        else:
            number = float(value)
            if number != number or number in (float("inf"), float("-inf")):
                raise OptionError(name, f"must be finite, got {value!r}")
            result = Fraction(repr(number))
    except (TypeError, ValueError, ZeroDivisionError) as err:
        if isinstance(err, OptionError):
            raise
        raise OptionError(name, f"must be a number, got {value!r}") from err
    return result


def check_value(option: Option, value):
    """``value`` checked against ``option`` and normalized: an enum value as its identifier
    (any case accepted: ``"four_point"`` is ``"FOUR_POINT"``), an int as ``int``, a float
    option as an exact :class:`~fractions.Fraction`, a bool as ``bool``. Raises
    :class:`OptionError` naming the option."""
    name = option.name
    if option.kind == "enum":
        if not isinstance(value, str) or value.upper() not in option.identifiers:
            choices = ", ".join(repr(i) for i in option.identifiers)
            raise OptionError(name, f"must be one of {choices}, got {value!r}")
        return value.upper()
    if option.kind == "bool":
        if not isinstance(value, bool):
            raise OptionError(name, f"must be True or False, got {value!r}")
        return value
    if option.kind == "int":
        try:
            if isinstance(value, bool):
                raise TypeError
            number = operator.index(value)
        except TypeError:
            raise OptionError(name, f"must be an integer, got {value!r}") from None
    else:
        number = _as_fraction(name, value)
    # float limits by their shortest decimal form too (0.0001 is 1/10000, as typed)
    lo = None if option.min is None else _as_fraction(name, option.min)
    hi = None if option.max is None else _as_fraction(name, option.max)
    if (lo is not None and number < lo) or (hi is not None and number > hi):
        raise OptionError(name, f"must be between {option.min:g} and {option.max:g}, "
                                f"got {value!r}")
    return number


def check_options(values, operation: str = REFINE) -> dict:
    """Refine options given by name (a mapping), checked against the table for
    ``operation`` (the scheme not given is its default scheme).

    Returns ``{name: normalized value}`` (see :func:`check_value`) for the options given.
    Unknown names, bad values and options that do not apply to the scheme (given, or the
    default one; for an option shown for some schemes only, a value other than its
    default) raise :class:`OptionError` naming the option. ``tension=None`` means the
    scheme's standard tension and is kept as None.
    """
    out = {}
    for name, value in undeprecate(values).items():
        option = BY_NAME.get(name)
        if option is None:
            known = ", ".join(o.name for o in OPTIONS)
            raise OptionError(name, f"unknown option (the options are {known})")
        out[name] = None if name == "tension" and value is None else check_value(option, value)
    scheme = out.get("scheme", BY_NAME["scheme"].default_for(operation))
    for name, value in out.items():
        option = BY_NAME[name]
        if value is not None and not option.applies_to(scheme):
            names = " or ".join(sorted(option.schemes))
            raise OptionError(name, f"applies to scheme {names} only, not {scheme}",
                              tuple(sorted(option.schemes)))
        shown_for = option.scheme_values()
        if shown_for and scheme not in shown_for and value != option.default:
            names = " or ".join(shown_for)
            raise OptionError(name, f"{value} applies to scheme {names} only, not {scheme}",
                              shown_for)
    return out
