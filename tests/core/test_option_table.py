"""The option table (liesub_addon/options.py) is consistent in itself and with the core.

The surfaces generated from it (operator, preferences, panels, batch flags) are compared with
it in tests/blender/test_options.py; here: no bpy.
"""

from fractions import Fraction

import pytest

from liesub_addon import option_checks as checks
from liesub_addon import options as table
from liesub_addon import run_options as views
from liesub_addon.core import get_scheme
from liesub_addon.core.analysis import theorem5
from liesub_addon.core.schemes import Scheme, scheme_names

SCHEMES = [item.identifier for item in table.SCHEME_ITEMS]


def test_names_and_flags_are_unique():
    names = [o.name for o in (*table.OPTIONS, *table.PREVIEW_OPTIONS)]
    settings = [*views.SETTING_NAMES, *(t.setting for t in table.TENSIONS),
                *table.FIT_SETTINGS.values()]
    assert len(set(names)) == len(names)
    assert len(set(settings)) == len(settings)
    flags = [o.flag for o in table.OPTIONS]
    assert len(set(flags)) == len(flags) and all(f.startswith("--") for f in flags)
    assert all(o.flag == "" for o in table.PREVIEW_OPTIONS)  # not refine options


@pytest.mark.parametrize("option", table.OPTIONS + table.PREVIEW_OPTIONS,
                         ids=lambda o: o.name)
def test_defaults_lie_within_the_limits(option):
    assert option.kind in ("enum", "int", "float", "bool")
    if option.kind == "enum":
        assert option.default in option.identifiers
        assert len(set(option.identifiers)) == len(option.identifiers)
    elif option.kind == "bool":
        assert isinstance(option.default, bool)
        if option.flag:  # on by default: the batch flag switches it off
            assert option.flag.startswith("--no-") == option.default
    else:
        assert option.min <= option.default
        if option.max is not None:
            assert option.default <= option.max
            assert option.soft_max is None or option.min < option.soft_max <= option.max
    assert option.schemes <= set(SCHEMES)


def test_scheme_identifiers_name_core_schemes():
    assert list(table.CORE_SCHEMES) == SCHEMES
    assert set(table.CORE_SCHEMES.values()) <= set(scheme_names())
    for identifier, name in table.CORE_SCHEMES.items():
        assert table.SCHEME_IDENTIFIERS[name] == identifier
    assert table.DEGREE_SCHEMES | table.TENSION_SCHEMES <= set(SCHEMES)


def test_standard_tensions_are_the_core_defaults_and_within_the_limit():
    tension = table.BY_NAME["tension"]
    assert tension.schemes == table.TENSION_SCHEMES
    for t in table.TENSIONS:
        assert tension.min <= t.standard <= tension.max
        assert get_scheme(table.CORE_SCHEMES[t.scheme]) == get_scheme(
            table.CORE_SCHEMES[t.scheme], w=t.standard)
    assert views.tension_setting("DFH") == "dfh_tension"
    assert views.tension_setting("CUBIC_BSPLINE") == table.TENSIONS[0].setting


def test_tension_limit_keeps_the_four_point_scheme_convergent():
    # the reason given for the limit: up to 1/4 the four-point scheme converges, and its
    # C1 range (0, (sqrt(5) - 1)/8) lies inside
    w = Fraction(table.TENSION_MAX)
    assert theorem5(Scheme.four_point(w))["continuous"] is not None
    assert theorem5(Scheme.four_point(Fraction(3, 20)))["C1"] is not None
    assert Fraction(3, 20) < (5 ** 0.5 - 1) / 8 < table.TENSION_MAX


def test_shown_options_follow_the_schemes_field():
    for scheme in SCHEMES:
        shown = [o.name for o in views.shown_options(scheme)]
        assert ("degree" in shown) == (scheme in table.DEGREE_SCHEMES)
        assert ("tension" in shown) == (scheme in table.TENSION_SCHEMES)
        assert [n for n in shown if n not in ("degree", "tension")] == [
            o.name for o in table.OPTIONS if not o.schemes and table.REFINE in o.operations]
        fit = [o.name for o in views.shown_options(scheme, operation=table.FIT)]
        assert [n for n in fit if n not in ("degree", "tension")] == [
            o.name for o in table.OPTIONS if not o.schemes and table.FIT in o.operations]
        assert "key_placement" in shown and "key_placement" not in fit
        assert "fit_distance" in fit and "fit_distance" not in shown


def test_operation_settings_are_the_options_of_each_operation():
    for operation in (table.REFINE, table.FIT):
        assert views.OPERATION_SETTINGS[operation] == tuple(
            o.name for o in views.options_of(operation) if o.name != "tension")


def test_the_fit_has_its_own_scheme_group_and_ends():
    assert table.FIT_SETTINGS == {"scheme": "fit_scheme", "ends": "fit_ends",
                                  "group": "fit_group"}
    for name, fit in (("scheme", "FOUR_POINT"), ("group", "SO3_R3"), ("ends", "EXTRAPOLATE")):
        option = table.BY_NAME[name]
        assert option.default_for(table.FIT) == fit != option.default
        assert option.default_for(table.REFINE) == option.default
        assert fit in option.identifiers
    # the fit's default end rule is one its default scheme shows
    assert table.BY_NAME["scheme"].default_for(table.FIT) in table.INTERPOLATORY_SCHEMES
    assert views.setting_name("scheme", table.FIT) == "fit_scheme"
    assert views.setting_name("scheme") == "scheme"
    assert views.setting_name("rounds", table.FIT) == "rounds"


@pytest.mark.parametrize("scheme", SCHEMES)
def test_operation_defaults_fill_what_is_not_given(scheme):
    fit = table.operation_defaults(table.FIT, {"scheme": scheme})
    ends = "EXTRAPOLATE" if scheme in ("FOUR_POINT", "SIX_POINT") else "REFLECT"
    assert fit == {"group": "SO3_R3", "ends": ends}
    assert table.operation_defaults(table.FIT, {"scheme": scheme.lower(), "ends": "REFLECT"}) == {
        "group": "SO3_R3"}
    assert table.operation_defaults(table.REFINE, {"scheme": scheme}) == {
        "group": "SE3", "ends": "REFLECT"}
    assert table.operation_defaults(table.FIT, {}) == {
        "scheme": "FOUR_POINT", "group": "SO3_R3", "ends": "EXTRAPOLATE"}


def test_check_options_reads_the_scheme_of_the_operation():
    # no scheme given: the operation's; extrapolation is the interpolatory schemes'
    assert checks.check_options({"ends": "extrapolate"}, table.FIT) == {"ends": "EXTRAPOLATE"}
    with pytest.raises(table.OptionError):
        checks.check_options({"ends": "extrapolate"})
    with pytest.raises(table.OptionError):
        checks.check_options({"ends": "extrapolate", "scheme": "chaikin"}, table.FIT)
    # a tension: the fit's four-point scheme has one, Refine Keys' cubic B-spline not
    assert checks.check_options({"tension": "1/20"}, table.FIT) == {
        "tension": Fraction(1, 20)}
    with pytest.raises(table.OptionError):
        checks.check_options({"tension": "1/20"})


def test_the_options_type_is_generated_from_the_table():
    import dataclasses

    fields = {f.name: f for f in dataclasses.fields(views.Options)}
    assert list(fields) == [o.name for o in table.OPTIONS]
    for option in table.OPTIONS:
        expected = None if option.name == "tension" else option.default  # None: standard
        assert fields[option.name].default == expected, option.name
    options = views.Options(scheme="DFH")
    with pytest.raises(dataclasses.FrozenInstanceError):
        options.rounds = 2
    assert options.used_tension() == Fraction(1, 128) and options.label() == "dfh (w = 1/128)"
    assert views.Options(scheme="BSPLINE", degree=5).label() == "bspline (degree 5)"
    assert views.Options().used_tension() is None


def test_the_tension_is_resolved_in_one_place():
    from types import SimpleNamespace

    settings = SimpleNamespace(four_point_tension=0.05000000074505806, dfh_tension=0.01)
    assert views.resolve_tension("CUBIC_BSPLINE", 0.1, settings) is None
    assert views.resolve_tension("FOUR_POINT") == Fraction(1, 16)
    assert views.resolve_tension("FOUR_POINT", settings=settings) == Fraction(1, 20)
    assert views.resolve_tension("DFH", 0.02, settings) == Fraction(1, 50)   # given wins
    fields = {name: table.BY_NAME[name].default for name in views.SETTING_NAMES}
    block = SimpleNamespace(**fields, **{f"fit_{n}": table.BY_NAME[n].fit_default
                                         for n in table.FIT_SETTINGS}, dfh_tension=0.25,
                            four_point_tension=0.0625)
    block.fit_scheme = "DFH"
    fit = views.Options.from_settings(block, table.FIT)
    assert fit.scheme == "DFH" and fit.tension == Fraction(1, 4)
    assert views.Options.from_settings(block).tension is None     # cubic B-spline: none
