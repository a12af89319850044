"""MkDocs hook: the option tables of the manual, generated from the code at build time.

A page asks for a table with a marker line of its own:

- ``<!-- liesub:options refine -->`` / ``<!-- liesub:options fit -->``: the options of one
  operation, from :data:`liesub_addon.options.OPTIONS` (name, label in the panel, values and
  the default for that operation, the batch flag, and the table's own description of the
  option and of each of its values);
- ``<!-- liesub:batch-flags -->``: every flag of the batch command, from its argparse parser
  (``liesub_addon.batch.build_parser``), grouped as ``--help`` groups them;
- ``<!-- liesub:schemes -->``: the registry's schemes (``liesub_addon.core``), each with its
  exact mask and the Theorem 5 verdict computed from it (``liesub_addon.core.analysis``).

So the semantics of an option are written once, in ``options.py``, and the panels, the
operators, the batch flags and these pages all show that one text. On the API pages the
docstrings' reST roles (``:func:`name```) are shown as plain code.
"""

from __future__ import annotations

import importlib
import math
import re
import sys
from fractions import Fraction
from pathlib import Path

MARKER = re.compile(r"^<!-- liesub:(options (refine|fit)|batch-flags|schemes) -->$", re.MULTILINE)
ROLE = re.compile(r":(?:func|data|class|mod|attr|meth|exc|obj):<code>(~?)\.?([\w.]+)</code>")
LITERAL = re.compile(r"<p>::</p>\n?|(<p>[^<]*?):?:</p>")


def _import(name: str, config):
    root = str(Path(config.config_file_path).resolve().parent)
    if root not in sys.path:
        sys.path.insert(0, root)
    return importlib.import_module(name)


def _cell(text) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _number(value) -> str:
    if isinstance(value, Fraction):
        return f"{value.numerator}/{value.denominator}" if value.denominator != 1 else str(value)
    if isinstance(value, float) and value.is_integer() and abs(value) < 1e6:
        return str(int(value))
    return f"{value:g}" if isinstance(value, float) else str(value)


def _default(option, operation: str, table) -> str:
    """The default for ``operation``, and the range of a number."""
    default = option.default_for(operation)
    if option.kind == "bool":
        return "on" if default else "off"
    if option.kind == "enum":
        return f"`{default}`"
    if option.name == "tension":
        shown = ", ".join(f"{t.scheme.lower()} {_number(t.standard)}" for t in table.TENSIONS)
    else:
        shown = _number(default)
    return f"{shown}<br>({_number(option.min)} to {_number(option.max)})"


def _meaning(option, operation: str, table) -> str:
    parts = [_cell(option.description)] if option.description else []
    if option.kind == "enum":
        parts += [f"`{i.identifier}` ({_cell(i.label)}): {_cell(i.description)}"
                  for i in option.items]
    if option.schemes:
        parts.append("Scheme " + " or ".join(f"`{s}`" for s in sorted(option.schemes))
                     + " only.")
    elif option.shown_when is not None:
        name, wanted = option.shown_when
        wanted = wanted if isinstance(wanted, tuple) else (wanted,)
        shown = " or ".join(f"`{w}`" for w in wanted)
        parts.append(f"Shown while `{name}` is {shown}.")
    if operation == table.REFINE and option.fit_default is not None:
        parts.append(f"The fit's default: `{option.fit_default}`.")
    if operation == table.FIT and option.fit_default is not None:
        parts.append(f"Refine Keys' default: `{option.default}`.")
    return "<br>".join(parts)


def options_table(operation: str, config) -> str:
    table = _import("liesub_addon.options", config)
    views = _import("liesub_addon.run_options", config)  # the surfaces' views of the table
    rows = ["| option (panel label) | default | batch flag | meaning and values |",
            "|---|---|---|---|"]
    for option in views.options_of(operation):
        rows.append(f"| `{option.name}`<br>{_cell(option.label)} | "
                    f"{_default(option, operation, table)} | `{option.flag}` | "
                    f"{_meaning(option, operation, table)} |")
    return "\n".join(rows)


def batch_flags(config) -> str:
    parser = _import("liesub_addon.batch", config).build_parser()
    out = []
    for group in parser._action_groups:  # argparse keeps its groups there, in --help order
        actions = [a for a in group._group_actions if a.help is not None]
        if not actions:
            continue
        out += [f"**{group.title}**", "", "| flag | argument | meaning |", "|---|---|---|"]
        for action in actions:
            if action.option_strings:
                flags = ", ".join(f"`{f}`" for f in action.option_strings)
            else:
                flags = f"`{action.metavar or action.dest}`" + (
                    " ..." if action.nargs in ("+", "*") else "")
            if not action.option_strings or action.nargs == 0:
                arg = ""
            elif action.choices:
                arg = "{" + ", ".join(action.choices) + "}"
            else:
                arg = (action.metavar or action.dest.upper()) + (
                    " ..." if action.nargs in ("+", "*") else "")
            out.append(f"| {flags} | {'`' + _cell(arg) + '`' if arg else ''} | "
                       f"{_cell(action.help)} |")
        out.append("")
    return "\n".join(out)


def schemes_table(config) -> str:
    core = _import("liesub_addon.core", config)
    analysis = _import("liesub_addon.core.analysis", config)
    rows = ["| scheme | mask (exact) | first index | kind | Theorem 5 verdict (kmax = 8) |",
            "|---|---|---|---|---|"]
    for name in core.scheme_names():
        scheme = core.get_scheme(name)
        denominator = math.lcm(*(c.denominator for c in scheme.mask))
        mask = ", ".join(str(int(c * denominator)) for c in scheme.mask)
        mask = f"({mask}) / {denominator}" if denominator != 1 else f"({mask})"
        kind = ("dual" if scheme.is_dual else "primal") + ", " + (
            "interpolatory" if scheme.is_interpolatory else "approximating")
        label = f"`{name}`" + (" (degree 3)" if name == "bspline" else "")
        rows.append(f"| {label} | {mask} | {scheme.start} | {kind} | "
                    f"{_cell(analysis.verdict(scheme))} |")
    return "\n".join(rows)


def on_page_markdown(markdown, page, config, files):
    def table(match):
        kind = match.group(1)
        if kind == "batch-flags":
            return batch_flags(config)
        if kind == "schemes":
            return schemes_table(config)
        return options_table(match.group(2), config)

    return MARKER.sub(table, markdown)


def _role(match) -> str:
    short, target = match.groups()
    return f"<code>{target.rsplit('.', 1)[-1] if short else target}</code>"


def on_page_content(html, page, config, files):
    """The docstrings' reST as plain text: a role as its code (``~`` keeps the last name), and
    the ``::`` that opens a literal block dropped (the block itself is already code)."""
    html = ROLE.sub(_role, html)
    return LITERAL.sub(lambda m: f"{m.group(1)}:</p>" if m.group(1) else "", html)
