"""Every surface that shows the refine options agrees with the option table.

The table is ``liesub_addon/options.py``. The surfaces: the operator's properties, the add-on
preferences, the ``WindowManager.liesub`` settings, the batch command's flags, the sidebar
panel, the preferences panel and the redo panel (which options each draws per scheme), and
the ``Options`` dataclass of the refine steps. Each is read from what Blender registered (RNA)
or what argparse built, not from the code that generates them.
"""

from __future__ import annotations

import sys
import types

import bpy
import helpers as h
import pytest

from liesub_addon import batch
from liesub_addon import options as table

pytestmark = pytest.mark.bpy

RNA_TYPE = {"enum": "ENUM", "int": "INT", "float": "FLOAT", "bool": "BOOLEAN"}
SCHEMES = [item.identifier for item in table.SCHEME_ITEMS]
PREVIEW_NAMES = [option.name for option in table.PREVIEW_OPTIONS]
TENSION_SETTINGS = {t.setting: t for t in table.TENSIONS}
#: The options whose default differs between the operations: the fit's defaults (the
#: measured fewest control poses), Refine Keys' being each option's ``default``.
FIT_DEFAULTS = {"scheme": "FOUR_POINT", "group": "SO3_R3", "ends": "EXTRAPOLATE"}
REFINE_DEFAULTS = {"scheme": "CUBIC_BSPLINE", "group": "SE3", "ends": "REFLECT"}
#: The settings holding the fit's values of those options, by option name.
FIT_SETTINGS = {name: f"fit_{name}" for name in FIT_DEFAULTS}


def blender_module(name):
    return sys.modules[f"liesub_addon.blender.{name}"]


@pytest.fixture(scope="module", autouse=True)
def registered():
    h.reset_scene()


#: The operators with options, and the operation whose options each has.
OPERATORS = {"liesub_subdivide": table.REFINE, "liesub_fit": table.FIT}


def operator_rna(name="liesub_subdivide"):
    return getattr(bpy.ops.anim, name).get_rna_type().properties


def settings_rna():
    return bpy.context.window_manager.liesub.bl_rna.properties


def preferences_rna():
    return blender_module("ui.preferences").LIESUB_AP_preferences.bl_rna.properties


def own_names(properties, base) -> set[str]:
    return set(properties.keys()) - set(base.bl_rna.properties.keys())


def assert_property(prop, option, *, label=None, description=None, default=None):
    """One RNA property against one table entry (label, description and default may be
    given for the per-scheme tension settings)."""
    where = prop.identifier
    assert prop.type == RNA_TYPE[option.kind], where
    assert prop.name == (option.label if label is None else label), where
    assert prop.description == (option.description if description is None else description)
    default = option.default if default is None else default
    if option.kind == "enum":
        got = [(i.identifier, i.name, i.description) for i in prop.enum_items]
        assert got == [(i.identifier, i.label, i.description) for i in option.items], where
        assert prop.default == default, where
    elif option.kind == "bool":
        assert prop.default is default, where
    elif option.kind == "int":
        assert prop.default == default, where
        assert (prop.hard_min, prop.hard_max) == (option.min, option.max), where
        soft_max = option.max if option.soft_max is None else option.soft_max
        assert prop.soft_max == soft_max, where
    else:  # float, stored in single precision
        assert prop.default == pytest.approx(float(default), rel=1e-7), where
        assert prop.hard_min == pytest.approx(option.min, rel=1e-7), where
        if option.max is None:
            assert prop.hard_max > 1e30, where
        else:
            assert prop.hard_max == pytest.approx(option.max, rel=1e-7), where
        if option.soft_max is not None:
            assert prop.soft_max == pytest.approx(option.soft_max, rel=1e-7), where
        if option.precision is not None:
            assert prop.precision == option.precision, where
        if option.step is not None:
            assert prop.step == pytest.approx(option.step, rel=1e-6), where
        assert prop.subtype == option.subtype, where


# ------------------------------------------------------------------------------ operator
@pytest.mark.parametrize("name", OPERATORS)
def test_operator_properties_are_the_table(name):
    operation = OPERATORS[name]
    props = operator_rna(name)
    mine = [o for o in table.OPTIONS if operation in o.operations]
    hidden = {"tension_scheme"} | ({"fit_in_armature"} if operation == table.FIT else set())
    assert own_names(props, bpy.types.Operator) == {*(o.name for o in mine), *hidden}
    for option in mine:
        prop = props[option.name]
        assert_property(prop, option, default=option.default_for(operation))
        assert prop.is_skip_save, option.name  # defaults come from invoke, not the last run
    assert props["tension_scheme"].is_hidden and props["tension_scheme"].is_skip_save


def test_each_option_belongs_to_an_operation_and_the_fit_options_to_the_fit_only():
    assert all(o.operations and o.operations <= {table.REFINE, table.FIT}
               for o in table.OPTIONS)
    fit_only = {o.name for o in table.OPTIONS if o.operations == {table.FIT}}
    assert fit_only == {"fit_distance", "fit_angle", "fit_above_noise", "fit_channels_alone",
                        "fit_count", "fit_impacts", "fit_impact_threshold", "fit_overhang",
                        "fit_model"}
    refine_props = set(operator_rna().keys())
    fit_props = set(operator_rna("liesub_fit").keys())
    assert not fit_only & refine_props
    # how the refined keys are placed and written is the fit's own choice (whole frames)
    assert not {"key_placement", "frame_range", "keep_holds", "interpolation"} & fit_props
    assert {"scheme", "rounds", "group", "cyclic"} <= fit_props & refine_props


def test_the_table_defaults_per_operation():
    for name in FIT_DEFAULTS:
        option = table.BY_NAME[name]
        assert option.default == REFINE_DEFAULTS[name] == option.default_for(table.REFINE)
        assert option.default_for(table.FIT) == FIT_DEFAULTS[name]
    assert set(table.FIT_SETTINGS) == set(FIT_DEFAULTS)
    assert all(o.default_for(table.FIT) == o.default for o in table.OPTIONS
               if o.name not in FIT_DEFAULTS)


@pytest.mark.parametrize("name", OPERATORS)
def test_operator_defaults_are_the_operations(name):
    # what a script calling bpy.ops.anim.<name>() with no keywords gets, and the redo panel
    props = operator_rna(name)
    expected = FIT_DEFAULTS if OPERATORS[name] == table.FIT else REFINE_DEFAULTS
    assert {n: props[n].default for n in expected} == expected


def test_operator_tension_default_is_the_first_tension_schemes_standard():
    assert operator_rna()["tension"].default == pytest.approx(
        float(table.TENSIONS[0].standard))


# ------------------------------------------------------------------------------ settings
def expected_setting_names() -> set[str]:
    names = {o.name for o in table.OPTIONS if o.name != "tension"}
    return names | set(FIT_SETTINGS.values()) | set(TENSION_SETTINGS) | set(PREVIEW_NAMES)


def assert_settings(props):
    for option in (*table.OPTIONS, *table.PREVIEW_OPTIONS):
        if option.name in FIT_SETTINGS:
            assert_property(props[FIT_SETTINGS[option.name]], option,
                            default=FIT_DEFAULTS[option.name])
        if option.name != "tension":
            assert_property(props[option.name], option)
            continue
        for setting, tension in TENSION_SETTINGS.items():
            assert_property(props[setting], option, label=tension.label,
                            description=tension.description, default=tension.standard)


def test_window_manager_settings_are_the_table():
    props = settings_rna()
    assert own_names(props, bpy.types.PropertyGroup) == expected_setting_names()
    assert_settings(props)


def test_addon_preferences_are_the_table():
    props = preferences_rna()
    assert own_names(props, bpy.types.AddonPreferences) == expected_setting_names()
    assert_settings(props)


def changed_value(settings, name):
    value = getattr(settings, name)
    prop = settings.bl_rna.properties[name]
    if prop.type == "ENUM":
        return next(i.identifier for i in prop.enum_items if i.identifier != value)
    if prop.type == "BOOLEAN":
        return not value
    if prop.type == "INT":
        return prop.hard_min if value != prop.hard_min else prop.hard_min + 1
    return value / 2.0


def test_settings_that_change_the_preview_refresh_it(monkeypatch):
    settings = bpy.context.window_manager.liesub
    calls = []
    monkeypatch.setattr(blender_module("ui.preview"), "refresh",
                        lambda context, block: calls.append(block))
    affects = {o.name: o.affects_preview for o in (*table.OPTIONS, *table.PREVIEW_OPTIONS)}
    tension = affects.pop("tension")
    affects.update(dict.fromkeys(TENSION_SETTINGS, tension))
    # the preview shows what Refine Keys would make: the fit's own values leave it alone
    affects.update(dict.fromkeys(FIT_SETTINGS.values(), False))
    assert set(affects) == expected_setting_names()
    try:
        for name, expected in affects.items():
            calls.clear()
            setattr(settings, name, changed_value(settings, name))
            assert bool(calls) == expected, name
    finally:
        h.reset_scene()


# ------------------------------------------------------------------------------ batch
def parser_actions():
    return {a.dest: a for a in batch.build_parser()._actions}


def test_batch_flags_are_the_table():
    actions = parser_actions()
    for option in table.OPTIONS:
        action = actions[option.name]
        assert action.option_strings == [option.flag], option.name
        if option.kind == "bool":
            # on by default: a --no-... flag switches it off; off: the flag switches it on
            assert action.nargs == 0 and action.const is (not option.default), option.name
            assert action.default is option.default, option.name
        elif option.kind == "enum":
            assert list(action.choices) == [i.lower() for i in option.identifiers]
            # an option with a default per operation: not given unless on the command line
            # (parse_args gives it the operation's default)
            # fit_model too: Manual when a model is given (batch.fill_defaults)
            expected = None if option.name in (*FIT_DEFAULTS, "fit_model") \
                else option.default.lower()
            assert action.default == expected, option.name
        else:
            assert action.type is {"int": int, "float": float}[option.kind], option.name
            # options of some schemes only: not given unless on the command line
            assert action.default == (None if option.schemes else option.default)
    assert list(actions["scheme"].choices) == list(table.CORE_SCHEMES.values())


def parse(*argv):
    return batch.parse_args(["--objects", "A", "--output", "o.blend", *argv])


def numeric_options():
    return [o for o in table.OPTIONS if o.kind in ("int", "float")]


@pytest.mark.parametrize("option", numeric_options(), ids=lambda o: o.name)
def test_batch_limits_are_the_table(option, capsys):
    schemes = sorted(option.schemes) or ["CUBIC_BSPLINE"]
    step = 1 if option.kind == "int" else 1e-9
    for scheme in schemes:
        core = ["--scheme", table.CORE_SCHEMES[scheme],
                *(["--fit"] if option.operations == {table.FIT} else [])]
        for value in (option.min, option.max):
            args = parse(*core, option.flag, str(value))
            assert getattr(args, option.name) == value
            assert batch.operator_kwargs(args)[option.name] == value
        for value in (option.min - step, option.max + step):
            with pytest.raises(SystemExit) as exc:
                parse(*core, f"{option.flag}={value!r}")
            assert exc.value.code == 2
            assert f"{option.flag} must be between" in capsys.readouterr().err
    for scheme in SCHEMES:
        if option.applies_to(scheme):
            continue
        with pytest.raises(SystemExit):
            parse("--scheme", table.CORE_SCHEMES[scheme], option.flag, str(option.max))
        assert f"{option.flag} applies to --scheme" in capsys.readouterr().err


def test_batch_refuses_a_value_of_an_option_shown_for_other_schemes(capsys):
    limited = [o for o in table.OPTIONS if o.scheme_values()]
    assert [o.name for o in limited] == ["ends"]
    for option in limited:
        other = next(i.lower() for i in option.identifiers if i != option.default)
        for scheme in SCHEMES:
            name = table.CORE_SCHEMES[scheme]
            args = parse("--scheme", name, option.flag, option.default.lower())
            assert batch.operator_kwargs(args)[option.name] == option.default
            if scheme in option.scheme_values():
                args = parse("--scheme", name, option.flag, other)
                assert batch.operator_kwargs(args)[option.name] == other.upper()
                continue
            with pytest.raises(SystemExit) as exc:
                parse("--scheme", name, option.flag, other)
            assert exc.value.code == 2
            err = capsys.readouterr().err
            assert f"{option.flag} {other} applies to --scheme" in err and name in err, err


def test_batch_defaults_reach_the_operator_as_the_table_defaults():
    for operator, operation in OPERATORS.items():
        kwargs = batch.operator_kwargs(parse(*(["--fit"] if operation == table.FIT else [])))
        expected = {o.name: o.default for o in table.OPTIONS if not o.schemes}
        expected |= FIT_DEFAULTS if operation == table.FIT else REFINE_DEFAULTS
        if operation != table.FIT:   # the fit's model is not given to Refine Keys
            del expected["fit_model"]
        assert kwargs == expected, operator
        props = operator_rna(operator)
        for name, value in kwargs.items():
            if operation in table.BY_NAME[name].operations:
                assert props[name].default == pytest.approx(value), (operator, name)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_batch_fit_ends_follow_the_scheme_given(scheme):
    # --fit with a scheme and no --ends: the fit's EXTRAPOLATE where the scheme shows the end
    # rule, else REFLECT (an approximating scheme does not extrapolate)
    core = table.CORE_SCHEMES[scheme]
    kwargs = batch.operator_kwargs(parse("--fit", "--scheme", core))
    assert kwargs["scheme"] == scheme and kwargs["group"] == "SO3_R3"
    expected = "EXTRAPOLATE" if scheme in ("FOUR_POINT", "SIX_POINT") else "REFLECT"
    assert kwargs["ends"] == expected
    assert batch.operator_kwargs(parse("--scheme", core))["ends"] == "REFLECT"
    kwargs = batch.operator_kwargs(parse("--fit", "--scheme", core, "--group", "se3",
                                         "--ends", "reflect"))
    assert (kwargs["group"], kwargs["ends"]) == ("SE3", "REFLECT")


def test_batch_refuses_extrapolate_with_an_approximating_scheme_also_for_a_fit(capsys):
    with pytest.raises(SystemExit) as exc:
        parse("--fit", "--scheme", "cubic_bspline", "--ends", "extrapolate")
    assert exc.value.code == 2
    assert "--ends extrapolate applies to --scheme" in capsys.readouterr().err
    # the fit's default scheme takes the end rule, given or not
    assert batch.operator_kwargs(parse("--fit", "--ends", "extrapolate"))["ends"] == (
        "EXTRAPOLATE")


def test_batch_help_names_both_defaults():
    text = " ".join(batch.build_parser().format_help().split())
    for name, fit in FIT_DEFAULTS.items():
        option = table.BY_NAME[name]
        assert f"(default {REFINE_DEFAULTS[name].lower()}; with --fit {fit.lower()}" in text, (
            option.flag)


# ------------------------------------------------------------------------------ panels
def shown(scheme, values=None, operation=table.REFINE, only=False) -> list[str]:
    """The option names of ``operation`` (``only``: of it alone) the table says apply to
    ``scheme``, in table order, at the table's defaults (or the ``values`` given by name)
    of the options that others are shown with."""
    current = {o.name: o.default for o in table.OPTIONS} | (values or {}) | {"scheme": scheme}
    return [o.name for o in table.OPTIONS if (not o.schemes or scheme in o.schemes) and (
        o.shown_when is None or current[o.shown_when[0]] in as_values(o.shown_when[1]))
        and operation in o.operations and (not only or o.operations == {operation})]


def as_values(wanted) -> tuple:
    """The values of a ``shown_when`` (one value, or a tuple of them)."""
    return wanted if isinstance(wanted, tuple) else (wanted,)


#: The shared options the Fit sub-panel draws itself: those the fit holds apart, and the degree
#: and tension, which follow the box's scheme.
FIT_BOX_SHARED = {*FIT_DEFAULTS, "degree", "tension"}


def fit_box(scheme, values=None) -> list[str]:
    """The option names the Fit sub-panel draws with its scheme ``scheme``: the fit's alone and
    :data:`FIT_BOX_SHARED`, shown as :func:`shown` says."""
    fit = {o.name for o in table.OPTIONS if o.operations == {table.FIT}} | FIT_BOX_SHARED
    return [name for name in shown(scheme, values, table.FIT) if name in fit]


def as_options(drawn, scheme, operation=table.REFINE) -> list[str]:
    """Drawn settings names as option names (a tension setting is the tension of
    ``scheme``; in the fit's box a ``fit_...`` setting is its option, never the Refine Keys
    setting of the same option)."""
    out = []
    fit_names = {setting: name for name, setting in FIT_SETTINGS.items()}
    for name in drawn:
        if name in TENSION_SETTINGS:
            assert TENSION_SETTINGS[name].scheme == scheme, (name, scheme)
            name = "tension"
        elif operation == table.FIT:
            assert name not in FIT_SETTINGS, name  # the refine value, drawn in the fit sub-panel
            name = fit_names.get(name, name)
        else:
            assert name not in fit_names, name
        out.append(name)
    return out


def split_log(layout, marker) -> tuple[list[str], list[str]]:
    """The properties a layout drew before and after the first log entry whose second
    field is ``marker`` (an operator's idname, a label's text)."""
    at = next(i for i, entry in enumerate(layout.log) if entry[1] == marker)
    before, after = h.FakeLayout(layout.log[:at]), h.FakeLayout(layout.log[at:])
    return before.props(), after.props()


def panel_sections(settings) -> tuple[list[str], list[str]]:
    """What the sidebar panel draws in its Refine part and in its Fit sub-panel."""
    layout = h.draw_panels()
    refine, fit = split_log(layout, "anim.liesub_subdivide")
    assert ("operator", "anim.liesub_fit", "Fit Control Poses") in layout.log
    return refine, fit


@pytest.mark.parametrize("fit_scheme", SCHEMES)
@pytest.mark.parametrize("scheme", SCHEMES)
def test_sidebar_panel_draws_the_options_of_the_scheme(scheme, fit_scheme):
    settings = bpy.context.window_manager.liesub
    try:
        settings.scheme, settings.fit_scheme = scheme, fit_scheme
        refine, fit = panel_sections(settings)
    finally:
        h.reset_scene()
    # the refine options with the refine scheme, then the Fit sub-panel with the fit's
    # scheme (the preview settings: when it is on)
    assert as_options(refine, scheme) == shown(scheme)
    assert as_options(fit, fit_scheme, table.FIT) == fit_box(fit_scheme)


@pytest.mark.parametrize("fit_scheme", SCHEMES)
@pytest.mark.parametrize("scheme", SCHEMES)
def test_preferences_draw_the_options_of_the_scheme(scheme, fit_scheme):
    layout = h.FakeLayout()
    prefs_cls = blender_module("ui.preferences").LIESUB_AP_preferences
    values = {"scheme": scheme, "frame_range": "ALL", "fit_impacts": True,
              "fit_scheme": fit_scheme, "ends": "REFLECT", "fit_ends": "EXTRAPOLATE"}
    prefs_cls.draw(types.SimpleNamespace(layout=layout, **values), bpy.context)
    marker = next(e[1] for e in layout.log if e[0] == "label" and "Fit" in e[1])
    refine, rest = split_log(layout, marker)
    assert as_options(refine, scheme) == shown(scheme)
    fit = rest[:len(rest) - len(PREVIEW_NAMES)]
    assert as_options(fit, fit_scheme, table.FIT) == fit_box(fit_scheme)
    assert rest[len(fit):] == PREVIEW_NAMES


@pytest.mark.parametrize("operator", OPERATORS)
@pytest.mark.parametrize("scheme", SCHEMES)
def test_redo_panel_draws_the_options_of_the_scheme(scheme, operator):
    op_cls = getattr(bpy.types, f"ANIM_OT_{operator}")
    fake = types.SimpleNamespace(**{o.name: o.default for o in table.OPTIONS})
    fake.tension = float(fake.tension)
    fake.scheme, fake.tension_scheme, fake.layout = scheme, "", h.FakeLayout()
    fake.operation = op_cls.operation
    fake.properties = types.SimpleNamespace(is_property_set=lambda name: False)
    fake.gather_options = lambda update=True: op_cls.gather_options(fake, update)
    op_cls.draw(fake, bpy.context)
    expected = shown(scheme, operation=OPERATORS[operator])
    if OPERATORS[operator] == table.FIT:  # Model first, its options in the Override panel
        model = [n for n in expected if n in table.MODEL_OPTIONS]
        expected = ["fit_model", *model, *(n for n in expected
                                           if n not in model and n != "fit_model")]
        panels = [e for e in fake.layout.log if e[0] == "panel"]
        # closed with Auto (the options do not apply), open with Manual (the default)
        assert panels == [("panel", "LIESUB_fit_model_override", fake.fit_model == "AUTO")]
    assert fake.layout.props() == expected


def test_the_impact_threshold_is_shown_while_splitting_at_impacts():
    settings = bpy.context.window_manager.liesub
    drawn = {}
    try:
        for value in (True, False):
            settings.fit_scheme, settings.fit_impacts = "CUBIC_BSPLINE", value
            drawn[value] = as_options(panel_sections(settings)[1], "CUBIC_BSPLINE", table.FIT)
    finally:
        h.reset_scene()
    assert set(drawn[True]) - set(drawn[False]) == {"fit_impact_threshold"}


def test_the_end_rule_is_shown_for_the_interpolatory_schemes():
    # each box's end rule follows its own scheme: the other box's scheme does not matter
    settings = bpy.context.window_manager.liesub
    drawn = {}
    try:
        for scheme in SCHEMES:
            # the other box at an interpolatory scheme, then at an approximating one
            for other in ("SIX_POINT", "CHAIKIN"):
                settings.scheme, settings.fit_scheme = scheme, other
                refine, _ = panel_sections(settings)
                settings.scheme, settings.fit_scheme = other, scheme
                _, fit = panel_sections(settings)
                drawn[scheme, other] = ("ends" in refine, "fit_ends" in fit,
                                        "ends" in fit, "fit_ends" in refine)
    finally:
        h.reset_scene()
    for (scheme, _), (refine_ends, fit_ends, *wrong) in drawn.items():
        interpolatory = scheme in ("FOUR_POINT", "SIX_POINT")
        assert (refine_ends, fit_ends) == (interpolatory, interpolatory), scheme
        assert wrong == [False, False], scheme


def test_the_custom_frame_range_shows_start_and_end():
    settings = bpy.context.window_manager.liesub
    drawn = {}
    for value in ("ALL", "CUSTOM"):
        settings.scheme, settings.frame_range = "CUBIC_BSPLINE", value
        drawn[value] = as_options(panel_sections(settings)[0], "CUBIC_BSPLINE")
    settings.frame_range = "ALL"
    assert drawn["CUSTOM"] == shown("CUBIC_BSPLINE", {"frame_range": "CUSTOM"})
    assert set(drawn["CUSTOM"]) - set(drawn["ALL"]) == {"frame_start", "frame_end"}


def test_every_option_is_drawn_for_some_scheme():
    # a table entry no scheme shows would pass the draw tests above unnoticed
    conditions = {o.shown_when[0]: as_values(o.shown_when[1])[0] for o in table.OPTIONS
                  if o.shown_when and o.shown_when[0] != "scheme"}
    assert {name for s in SCHEMES for op in OPERATORS.values()
            for name in shown(s, conditions, op)} == {o.name for o in table.OPTIONS}
    assert all(o.schemes <= set(SCHEMES) for o in table.OPTIONS)


def test_batch_is_a_flag_per_option_and_nothing_else():
    flags = {s for a in batch.build_parser()._actions for s in a.option_strings}
    option_flags = {o.flag for o in table.OPTIONS}
    assert option_flags <= flags
    rest = flags - option_flags
    # the selection, the files, the control steps and the farm: not refine options
    assert rest == {"-h", "--help", "--objects", "--bones", "--collection", "--all-animated",
                    "--output", "-o", "--output-dir", "--report", "--keep-going", "--restore",
                    "--freeze", "--fit", "--openjd", "--commands", "--chunk-size", "--blender",
                    "--force", "--chunk", "--merge", "--files-from", "--input-folder",
                    "--flags",
                    "--fit-in-armature"}   # the last: deprecated
