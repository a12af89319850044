"""Schemes: exact masks of the registry, symbols, difference-form rows, validation."""

import math
from fractions import Fraction as F

import numpy as np
import oracles as o
import pytest

from liesub_addon.core import Scheme, get_scheme

# ------------------------------------------------------------------ Laurent polynomials
# A Laurent polynomial is a dict {power: Fraction}.


def lp(coeffs, low=0):
    return {low + k: F(c) for k, c in enumerate(coeffs) if c != 0}


def lmul(*ps):
    out = {0: F(1)}
    for p in ps:
        new = {}
        for i, a in out.items():
            for j, b in p.items():
                new[i + j] = new.get(i + j, F(0)) + a * b
        out = {k: v for k, v in new.items() if v != 0}
    return out


def ladd(p, q, s=1):
    out = dict(p)
    for k, v in q.items():
        out[k] = out.get(k, F(0)) + s * v
    return {k: v for k, v in out.items() if v != 0}


def lscale(p, c, shift=0):
    return {k + shift: F(c) * v for k, v in p.items() if v != 0}


ONE_PLUS_Z = lp([1, 1])
ONE_MINUS_Z = lp([1, -1])


def one_plus_z_pow(k):
    return lmul(*([ONE_PLUS_Z] * k)) if k else {0: F(1)}


def mask_of(s):
    """{index: coefficient} with zero coefficients dropped, from a Scheme."""
    assert all(isinstance(c, F) for c in s.mask), "masks must be exact Fractions"
    return {s.start + k: c for k, c in enumerate(s.mask) if c != 0}


# ------------------------------------------------------------------ the table in schemes.md
TABLE = {
    "cubic_bspline": ((1, 4, 6, 4, 1), 8, -2),
    "chaikin": ((1, 3, 3, 1), 4, -2),
    "four_point": ((-1, 0, 9, 16, 9, 0, -1), 16, -3),
    "six_point": ((3, 0, -25, 0, 150, 256, 150, 0, -25, 0, 3), 256, -5),
    "dfh": ((-5, -7, 35, 105, 105, 35, -7, -5), 128, -4),
}


@pytest.mark.parametrize("name", list(TABLE))
def test_registry_mask_equals_table(name):
    coeffs, denom, start = TABLE[name]
    expected = {start + k: F(c, denom) for k, c in enumerate(coeffs) if c != 0}
    s = get_scheme(name)
    assert isinstance(s, Scheme)
    assert mask_of(s) == expected
    assert mask_of(s) == o.MASKS[name]


def test_registry_names_case_insensitive_and_scheme_passthrough():
    assert mask_of(get_scheme("Cubic_BSpline")) == mask_of(get_scheme("cubic_bspline"))
    s = Scheme.dfh(F(1, 64))
    assert get_scheme(s) is s


@pytest.mark.parametrize("name", ["quintic", "", "cubic-bspline", "four point"])
def test_unknown_scheme_names_refused(name):
    with pytest.raises(ValueError, match="(?i)unknown scheme|scheme"):
        get_scheme(name)


def test_unknown_scheme_message_names_it():
    with pytest.raises(ValueError, match="quintic"):
        get_scheme("quintic")


def test_scheme_of_wrong_type_refused():
    with pytest.raises(TypeError):
        get_scheme(3)


# ------------------------------------------------------------------ symbols


@pytest.mark.parametrize("n", range(1, 9))
def test_bspline_symbol(n):
    m = math.ceil((n + 1) / 2)
    expected = lscale(one_plus_z_pow(n + 1), F(1, 2**n), -m)
    s = Scheme.bspline(n)
    assert mask_of(s) == expected
    assert mask_of(get_scheme("bspline", degree=n)) == expected
    assert s.start == -m


def test_bspline_degrees_3_and_2_are_cubic_and_chaikin():
    assert mask_of(Scheme.bspline(3)) == mask_of(get_scheme("cubic_bspline"))
    assert mask_of(Scheme.bspline(2)) == mask_of(get_scheme("chaikin"))


@pytest.mark.parametrize("w", [F(1, 16), F(1, 10), F(0), F(1, 32)])
def test_four_point_symbol(w):
    # (1+z)^2/(2z) - w (1+z)^2 (1-z)^2 (1+z^2) / z^3
    first = lscale(one_plus_z_pow(2), F(1, 2), -1)
    second = lscale(lmul(one_plus_z_pow(2), ONE_MINUS_Z, ONE_MINUS_Z, lp([1, 0, 1])), w, -3)
    expected = ladd(first, second, -1)
    assert mask_of(Scheme.four_point(w)) == expected
    assert mask_of(get_scheme("four_point", w=w)) == expected


def test_six_point_symbol():
    # (1+z)^6 (3z^4 - 18z^3 + 38z^2 - 18z + 3) / (256 z^5)
    expected = lscale(lmul(one_plus_z_pow(6), lp([3, -18, 38, -18, 3])), F(1, 256), -5)
    assert mask_of(get_scheme("six_point")) == expected


@pytest.mark.parametrize("w", [F(1, 128), F(0), F(1, 64)])
def test_dfh_symbol(w):
    # (1+z)^3 [z^2 - 4w (z-1)^2 (5z^2 + 2z + 5)] / (4 z^4)
    bracket = ladd({2: F(1)}, lscale(lmul(ONE_MINUS_Z, ONE_MINUS_Z, lp([5, 2, 5])), 4 * w), -1)
    expected = lscale(lmul(one_plus_z_pow(3), bracket), F(1, 4), -4)
    assert mask_of(Scheme.dfh(w)) == expected
    assert mask_of(get_scheme("dfh", w=w)) == expected
    if w == 0:
        assert expected == mask_of(get_scheme("chaikin"))


@pytest.mark.parametrize("name", list(TABLE))
def test_symbol_value_at_one_is_two_and_at_minus_one_zero(name):
    a = mask_of(get_scheme(name))
    assert sum(a.values()) == 2
    assert sum(c * (-1) ** j for j, c in a.items()) == 0


# ------------------------------------------------------------------ kinds

KIND = {  # (primal, interpolatory) from the table's "kind" column
    "cubic_bspline": (True, False),
    "chaikin": (False, False),
    "four_point": (True, True),
    "six_point": (True, True),
    "dfh": (False, False),
}


@pytest.mark.parametrize("name", list(KIND))
def test_primal_and_interpolatory(name):
    s = get_scheme(name)
    assert s.is_primal is KIND[name][0]
    assert s.is_interpolatory is KIND[name][1]


@pytest.mark.parametrize("n", range(1, 8))
def test_bspline_kinds(n):
    s = Scheme.bspline(n)
    assert s.is_primal is (n % 2 == 1)
    assert s.is_interpolatory is (n == 1)


def test_tension_variants_keep_kind():
    assert Scheme.four_point(F(1, 10)).is_interpolatory
    assert Scheme.four_point(F(1, 10)).is_primal
    assert not Scheme.dfh(F(1, 64)).is_primal
    assert not Scheme.dfh(F(1, 64)).is_interpolatory


# ------------------------------------------------------------------ difference form


def rows_of(s):
    even, odd = s.rows()
    clean = [{int(k): F(v) for k, v in r.items() if v != 0} for r in (even, odd)]
    return clean[0], clean[1]


def table_rows(name, w=None):
    """The rows as listed in schemes.md."""
    if name == "cubic_bspline":
        return {-1: F(-1, 8), 0: F(1, 8)}, {0: F(1, 2)}
    if name == "chaikin":
        return {0: F(1, 4)}, {0: F(3, 4)}
    if name == "four_point":
        w = F(1, 16) if w is None else w
        return {}, {k: v for k, v in {-1: w, 0: F(1, 2), 1: -w}.items() if v}
    if name == "six_point":
        return {}, {-2: F(-3, 256), -1: F(11, 128), 0: F(1, 2), 1: F(-11, 128), 2: F(3, 256)}
    if name == "dfh":
        w = F(1, 128) if w is None else w
        even = {-1: 7 * w, 0: F(1, 4) - 2 * w, 1: -5 * w}
        odd = {-1: 5 * w, 0: F(3, 4) + 2 * w, 1: -7 * w}
        return ({k: v for k, v in even.items() if v}, {k: v for k, v in odd.items() if v})
    raise KeyError(name)


@pytest.mark.parametrize("name", list(TABLE))
def test_difference_rows_equal_table(name):
    assert rows_of(get_scheme(name)) == table_rows(name)
    assert o.diff_rows(o.MASKS[name]) == table_rows(name)  # the oracle's own derivation


@pytest.mark.parametrize("w", [F(1, 10), F(1, 32)])
def test_difference_rows_with_tension(w):
    assert rows_of(Scheme.four_point(w)) == table_rows("four_point", w)
    assert rows_of(Scheme.dfh(w)) == table_rows("dfh", w)


@pytest.mark.parametrize("scheme", [get_scheme(n) for n in TABLE]
                         + [Scheme.bspline(d) for d in (1, 4, 5, 6)]
                         + [Scheme.from_mask([F(1, 4), F(3, 4), F(3, 4), F(1, 4)], -1)])
def test_difference_rows_reproduce_linear_rule(scheme, rng):
    # Sp_{2i+eps} = sum_k a_{2i+eps-2k} p_k must equal p_i + sum_k c_k w_{i+k}
    p = rng.normal(size=40)
    w = np.diff(p)
    a = mask_of(scheme)
    even, odd = rows_of(scheme)
    for i in range(12, 26):
        for eps, row in ((0, even), (1, odd)):
            lin = sum(float(c) * p[(2 * i + eps - j) // 2] for j, c in a.items()
                      if (2 * i + eps - j) % 2 == 0)
            dif = p[i] + sum(float(c) * w[i + k] for k, c in row.items())
            assert abs(lin - dif) < 1e-12


# ------------------------------------------------------------------ validation


@pytest.mark.parametrize("coeffs,start", [
    ([F(1, 16), F(4, 16), F(6, 16), F(4, 16), F(1, 16)], -2),  # sums to 1/2
    ([1, 1, 1], -1),  # odd coefficients sum to 2
    ([F(1, 2), F(1, 2)], 0),  # even 1/2, odd 1/2
    ([1], 0),  # odd coefficients sum to 0
])
def test_non_affine_masks_refused(coeffs, start):
    with pytest.raises(ValueError, match="(?i)affin|sum"):
        Scheme.from_mask(coeffs, start)


def test_affine_custom_mask_accepted_exactly():
    s = Scheme.from_mask([F(1, 2), 1, F(1, 2)], -1)
    assert mask_of(s) == {-1: F(1, 2), 0: F(1), 1: F(1, 2)}
    assert s.is_interpolatory and s.is_primal


def test_masks_are_exact_fractions():
    for name in TABLE:
        assert all(isinstance(c, F) for c in get_scheme(name).mask)
    s = Scheme.four_point(0.05)
    assert all(isinstance(c, F) for c in s.mask)
    assert float(mask_of(s)[-3]) == -0.05


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_non_finite_mask_refused(bad):
    with pytest.raises(ValueError):
        Scheme.from_mask([bad, 1, 1], -1)
