"""The batch command's option flags, generated from the option table (:mod:`.options`).

One flag per option (``--scheme``, ``--rounds``, ...), the control-step flags
(``--restore``, ``--freeze``, ``--fit``), the defaults of the run's operation, the check of
the values (:func:`liesub_addon.option_checks.check_options`, its errors said in the
flags' spelling), the options by name for :func:`liesub_addon.api.make_options`, and the flags
given written back as command-line words (:func:`given_flags`, for farm tasks). No bpy.
"""

from __future__ import annotations

import argparse

from . import option_checks
from . import options as table


def _number(value) -> str:
    return f"{value:g}"


def _flag_help(option) -> str:
    """The help text of an option's flag: its help, range and default (batch spelling)."""
    if option.kind == "bool":
        return option.help
    text = option.help
    if option.kind == "enum":
        fit = option.fit_default
        if fit is None:
            return f"{text} (default {option.default.lower()})"
        if option.scheme_values():
            return (f"{text} (default {option.default.lower()}; with --fit {fit.lower()} "
                    f"for {' or '.join(s.lower() for s in option.scheme_values())})")
        return f"{text} (default {option.default.lower()}; with --fit {fit.lower()})"
    text += f", {_number(option.min)}-{_number(option.max)}"
    if option.name == "tension":
        defaults = ", ".join(f"{t.standard} for {t.scheme.lower()}" for t in table.TENSIONS)
        return f"{text} (default {defaults})"
    return f"{text} (default {option.default})"


def flag_default(option):
    """What :func:`add_option_flags` makes an option's value when its flag is not given."""
    if option.fit_default is not None or option.name == "fit_model":
        return None    # fit_model: Manual when a model is given (fill_defaults)
    if option.kind == "enum":
        return option.default.lower()
    if option.kind in ("int", "float") and option.schemes:
        return None
    return option.default


def add_option_flags(parser: argparse.ArgumentParser) -> None:
    """One flag per option of the table (``--scheme``, ``--rounds``, ...).

    Enum values are spelled in lower case (the schemes by their core registry names). An
    option that applies to some schemes only, or that has a default of its own for the fit
    (:func:`fill_defaults`), defaults to None (not given); a bool option whose default is on
    has a ``--no-...`` flag that switches it off.
    """
    for option in table.OPTIONS:
        kw = {"dest": option.name, "help": _flag_help(option)}
        if option.kind == "bool":
            kw["action"] = "store_false" if option.default else "store_true"
        elif option.kind == "enum":
            kw.update(choices=tuple(i.lower() for i in option.identifiers),
                      default=flag_default(option))
        else:
            kw.update(type=int if option.kind == "int" else float,
                      default=flag_default(option))
        parser.add_argument(option.flag, **kw)
    if "fit_channels_alone" in table.BY_NAME:
        # deprecated: holding bones in the armature is the default (--fit-channels-alone
        # turns it off)
        parser.add_argument("--fit-in-armature", dest="fit_in_armature_deprecated",
                            action="store_true", help=argparse.SUPPRESS)


# --------------------------------------------------------------------------- control poses
#: Flags that run another step on the named items instead of refining them, and the
#: step of each (:func:`liesub_addon.api.control_step`). Refining always starts from an item's
#: control keys when it has them (a file refined before keeps its link).
CONTROL_STEPS = {
    "restore": ("--restore", "restore",
                "give the named items their original (control) keys back instead of refining "
                "them; the generated keys are removed"),
    "freeze": ("--freeze", "freeze",
               "make the refined keys of the named items plain keys with no link instead of "
               "refining them (the control keys are kept as an action with a fake user)"),
}


def add_control_flags(parser: argparse.ArgumentParser) -> None:
    """``--restore`` / ``--freeze`` / ``--fit`` (at most one of them)."""
    group = parser.add_mutually_exclusive_group()
    for dest, (flag, _, text) in CONTROL_STEPS.items():
        group.add_argument(flag, dest=dest, action="store_true", help=text)
    group.add_argument("--fit", action="store_true",
                       help="fit control poses to the dense keys of the named items instead "
                            "of refining them (--fit-distance, --fit-angle, --fit-count, "
                            "--no-fit-impacts, --fit-impact-threshold, --no-fit-overhang; "
                            "the scheme, rounds and group flags say how the controls are "
                            "refined, by default four_point, extrapolated ends and so3_r3); "
                            "the report has each item's controls, worst errors and splits")


def control_step(args) -> str | None:
    """The control step the arguments ask for (``"restore"``, ``"freeze"``), or None."""
    for dest, (_, operator, _) in CONTROL_STEPS.items():
        if getattr(args, dest):
            return operator
    return None


# --------------------------------------------------------------------------- values
def fill_defaults(args) -> None:
    """Give the options with a default of their own for the fit (``--scheme``, ``--group``,
    ``--ends``) whose flag was not given the default of the run's operation: the fit's with
    ``--fit``, else Refine Keys' (:func:`liesub_addon.options.operation_defaults`: with a
    scheme that is not interpolatory a fit reflects its ends)."""
    operation = table.FIT if args.fit else table.REFINE
    given = {name: getattr(args, name) for name in table.FIT_SETTINGS
             if getattr(args, name) is not None}
    if args.fit and getattr(args, "fit_model", None) is None:
        # a model given (scheme, group, ends, degree, tension, rounds other than the
        # default, no controls past the ends) and no --fit-model: Manual
        model = given or args.degree is not None or args.tension is not None or (
            args.rounds != table.BY_NAME["rounds"].default) or not args.fit_overhang
        args.fit_model = "manual" if model else table.BY_NAME["fit_model"].default.lower()
    for name, value in table.operation_defaults(operation, given).items():
        setattr(args, name, value.lower())


def operator_kwargs(args) -> dict:
    """The options of the run by name (:func:`liesub_addon.api.make_options`; those of
    ``bpy.ops.anim.liesub_subdivide`` and, with ``--fit``, of ``anim.liesub_fit``) for
    parsed arguments (options of some schemes only, not given on the command line, are
    left out)."""
    kw = {}
    for option in table.OPTIONS:
        value = getattr(args, option.name)
        if value is None:
            continue
        kw[option.name] = value.upper() if option.kind == "enum" else value
    return kw


def check_flags(parser: argparse.ArgumentParser, args) -> None:
    """Refuse what :func:`liesub_addon.option_checks.check_options` refuses (values outside
    the table's limits, options that do not apply to the chosen scheme, values other than the
    default of options shown for other schemes only: ``--ends extrapolate`` with an
    approximating scheme) through ``parser.error`` (exit code 2), said with the flags and
    the lower-case scheme names; then fit-only flags given without ``--fit``. Call after
    :func:`fill_defaults`."""
    operation = table.FIT if args.fit else table.REFINE
    try:
        option_checks.check_options(operator_kwargs(args), operation)
    except table.OptionError as err:
        option = table.BY_NAME[err.name]
        if not err.schemes:
            parser.error(f"{option.flag} {err.message}")
        names = " or ".join(core for s, core in table.CORE_SCHEMES.items() if s in err.schemes)
        value = f" {getattr(args, option.name)}" if option.scheme_values() else ""
        parser.error(f"{option.flag}{value} applies to --scheme {names} only, not "
                     f"{args.scheme}")
    if not args.fit:
        given = [o.flag for o in table.OPTIONS if o.operations == {table.FIT}
                 and getattr(args, o.name) != flag_default(o)]
        if given:
            parser.error(f"{', '.join(given)} applies to --fit only")


# --------------------------------------------------------------------------- given flags
def given_flags(raw) -> list[str]:
    """The selection, option and control-step flags of arguments parsed by the batch
    command's parser and nothing else (no defaults filled in), as command-line words:
    what a farm task is given to run the same selection with the same options. Options at
    their flag's default are left out (they mean the same either way); inputs, outputs,
    the report and the farm flags are not included."""
    words = []
    for flag, names in (("--objects", raw.objects), ("--bones", raw.bones),
                        ("--collection", raw.collection)):
        if names:
            words += [flag, *names]
    if raw.all_animated:
        words.append("--all-animated")
    for option in table.OPTIONS:
        value = getattr(raw, option.name)
        if value == flag_default(option):
            continue
        if option.kind == "bool":
            words.append(option.flag)  # store_true / store_false: the flag is the change
        else:
            words += [option.flag, repr(value) if option.kind == "float" else str(value)]
    for dest, (flag, _, _) in CONTROL_STEPS.items():
        if getattr(raw, dest):
            words.append(flag)
    if raw.fit:
        words.append("--fit")
    return words
