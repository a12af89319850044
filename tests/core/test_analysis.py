"""Exact scheme analysis: derived schemes, norms of iterates, condition (4.12), Theorem 5.

Expected values are computed here by other means than the implementation:

- derived masks by floating-point polynomial division (numpy.polynomial), checked exactly by
  multiplying back, and semantically by the relation S_1 Delta p = 2 Delta S p;
- norms ||S^k|| as operator norms (maximal absolute row sum) of the matrix of S^k, built by
  applying the subdivision rule k times to the unit sequences of a periodic sequence;
- condition (4.12) by the moment form in the proof of Lemma 2;
- B-spline facts from the closed form of their symbols.

Example 2 of the paper is damaged in its text; no number is taken from it. Its claims are
checked as inequalities on the norms computed here.
"""

from __future__ import annotations

import math
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from liesub_addon.core import Scheme, analysis, get_scheme

REPO = Path(__file__).resolve().parents[2]
REGISTRY = ("cubic_bspline", "chaikin", "four_point", "six_point", "dfh")


# ----------------------------------------------------------------------------- oracles
def np_derived(mask, start, order):
    """Float mask and start of (2z/(1+z))^order a(z) by numpy polynomial division, or None."""
    c = np.array([float(x) for x in mask])
    for _ in range(order):
        if len(c) < 2:
            return None
        q, r = np.polynomial.polynomial.polydiv(c, [1.0, 1.0])
        if np.max(np.abs(r)) > 1e-12 * np.max(np.abs(c)):
            return None
        c, start = 2.0 * q, start + 1
    return c, start


def apply_rule(mask, start, x):
    """(S x)_j = sum_i a_{j-2i} x_i on periodic data: x has period len(x) along axis 0."""
    n = x.shape[0]
    y = np.zeros((2 * n,) + x.shape[1:])
    i = np.arange(n)
    for m, a in enumerate(mask, start):
        np.add.at(y, (2 * i + m) % (2 * n), float(a) * x)
    return y


def oracle_norm(mask, start, k):
    """||S^k||: maximal absolute row sum of the matrix of S^k (periodic, no aliasing)."""
    n = 2 * len(mask) + 4
    x = np.eye(n)
    for _ in range(k):
        x = apply_rule(mask, start, x)
    return float(np.max(np.sum(np.abs(x), axis=1)))


def oracle_norms(scheme, order, kmax):
    d = np_derived(scheme.mask, scheme.start, order)
    if d is None:
        return None
    return [oracle_norm(d[0], d[1], k) for k in range(1, kmax + 1)]


def less(x, y):
    """x < y, with float rounding of x counted against it (equality is no proof)."""
    return x < y * (1 - 1e-9)


def oracle_theorem5(scheme, kmax):
    n1, n2, n3 = (oracle_norms(scheme, j, kmax) for j in (1, 2, 3))

    def first(test):
        return next((k for k in range(1, kmax + 1) if test(k - 1, 2.0**k)), None)

    cont = first(lambda i, t: less(n1[i], t)) if n1 else None
    c1 = first(lambda i, t: less(n1[i], t**0.5) and less(n2[i], t)) if n2 else None
    c2 = None
    if n3:
        c2 = first(
            lambda i, t: less(n1[i], t ** (1 / 3)) and less(n1[i] * n2[i], t) and less(n3[i], t)
        )
    return {"continuous": cont, "C1": c1, "C2": c2}


def moment_form_4_12(scheme):
    """The form of (4.12) in the proof of Lemma 2:
    (sum_j j a_{1-2j})^2 - (sum_j j a_{-2j})^2 = sum_j j^2 (a_{1-2j} - a_{-2j})."""
    a = scheme.coefficient
    r = range(-abs(scheme.start) - abs(scheme.stop) - 2, abs(scheme.start) + abs(scheme.stop) + 3)
    lhs = sum(j * a(1 - 2 * j) for j in r) ** 2 - sum(j * a(-2 * j) for j in r) ** 2
    rhs = sum(j * j * (a(1 - 2 * j) - a(-2 * j)) for j in r)
    return lhs == rhs


def poly_mul(p, q):
    out = [Fraction(0)] * (len(p) + len(q) - 1)
    for i, x in enumerate(p):
        for j, y in enumerate(q):
            out[i + j] += x * y
    return out


def example4(n):
    """Symbol (1+z)(1+z^2)^n / 2^n of Example 4 (C^(n-1), only S_1 exists)."""
    c = [Fraction(1), Fraction(1)]
    for _ in range(n):
        c = poly_mul(c, [Fraction(1), Fraction(0), Fraction(1)])
    return Scheme.from_mask([x / 2**n for x in c], 0, name=f"example4_{n}")


def random_scheme(coeffs, start, factors=2):
    """Affinely invariant scheme with symbol (1+z)^factors b(z), b from coeffs, a(1) = 2."""
    c = [Fraction(x) for x in coeffs]
    for _ in range(factors):
        c = poly_mul(c, [Fraction(1), Fraction(1)])
    total = sum(c)
    return Scheme.from_mask([2 * x / total for x in c], start, name="random")


random_coeffs = st.lists(st.integers(-4, 6), min_size=1, max_size=5).filter(lambda b: sum(b) != 0)


# ----------------------------------------------------------------------------- derived schemes
@pytest.mark.parametrize("name", REGISTRY)
def test_derived_masks_multiply_back_and_match_numpy_division(name):
    s = get_scheme(name)
    assert analysis.derived(s, 0) is s
    for order in range(1, 8):
        d = analysis.derived(s, order)
        ref = np_derived(s.mask, s.start, order)
        assert (d is None) == (ref is None), order
        if d is None:
            continue
        assert d.order == order and d.name == s.name
        assert d.start == ref[1]
        np.testing.assert_allclose([float(c) for c in d.mask], ref[0], rtol=0, atol=1e-12)
        # exact: (1+z)^order d(z) z^(d.start) == 2^order z^order a(z) z^(s.start)
        back = list(d.mask)
        for _ in range(order):
            back = poly_mul(back, [Fraction(1), Fraction(1)])
        assert d.start == s.start + order
        assert back == [2**order * c for c in s.mask]


@pytest.mark.parametrize("name", REGISTRY)
def test_derived_scheme_satisfies_commutation_relation(name):
    """S_k(Delta p) = 2 Delta S_{k-1} p (section 3.2) on random periodic data."""
    rng = np.random.default_rng(7)
    s = get_scheme(name)
    prev = s
    for order in range(1, 4):
        d = analysis.derived(s, order)
        if d is None:
            break
        p = rng.normal(size=(23, 3))
        delta = np.roll(p, -1, axis=0) - p
        lhs = apply_rule(d.mask, d.start, delta)
        sp = apply_rule(prev.mask, prev.start, p)
        rhs = 2 * (np.roll(sp, -1, axis=0) - sp)
        np.testing.assert_allclose(lhs, rhs, atol=1e-12)
        prev = d


def test_derived_of_derived_composes():
    s = get_scheme("six_point")
    one = analysis.derived(s, 1)
    assert isinstance(one, analysis.DerivedScheme)
    assert analysis.derived(one, 2) == analysis.derived(s, 3)
    assert analysis.derived(one, 0) is one
    assert analysis.derived("six_point", 2) == analysis.derived(s, 2)
    assert one.coefficient(one.start) == one.mask[0]
    assert one.coefficient(one.stop + 1) == 0
    assert "S_1 of six_point" in str(one)


@pytest.mark.parametrize("degree", range(1, 9))
def test_bspline_derived_schemes_exist_exactly_up_to_degree_plus_one(degree):
    s = Scheme.bspline(degree)
    assert analysis.factor_count(s) == degree + 1
    assert analysis.derived(s, degree + 1) is not None
    assert analysis.derived(s, degree + 2) is None
    # S_j = 2^j z^j (1+z)^(n+1-j) / (2^n z^m): nonnegative, even and odd parts sum to 1
    # for j <= n, so every iterate has norm 1; S_(n+1) = 2 z^(n+1-m) has ||S^k|| = 2^k.
    for j in range(degree + 1):
        assert analysis.iterate_norms(s, j, 5) == (1, 1, 1, 1, 1)
    assert analysis.iterate_norms(s, degree + 1, 5) == tuple(Fraction(2**k) for k in range(1, 6))
    with pytest.raises(ValueError, match=rf"S_{degree + 2} of"):
        analysis.iterate_norm(s, degree + 2, 1)


def test_masks_without_factor_have_no_derived_scheme():
    s = example4(3)
    assert analysis.factor_count(s) == 1
    assert analysis.derived(s, 1) is not None
    assert analysis.derived(s, 2) is None
    assert analysis.derived(s, 3) is None
    with pytest.raises(ValueError, match="does not exist"):
        analysis.iterate_norm(s, 2, 3)
    with pytest.raises(ValueError, match="does not exist"):
        analysis.iterate_norms(s, 3, 3)
    result = analysis.theorem5(s)
    assert result["C1"] is None and result["C2"] is None
    four = Scheme.four_point(Fraction(1, 32))  # w != 1/16: only (1+z)^2
    assert analysis.factor_count(four) == 2
    assert analysis.derived(four, 3) is None


# ----------------------------------------------------------------------------- norms
@pytest.mark.parametrize("name", REGISTRY)
def test_norms_equal_operator_norm_of_the_iterated_rule(name):
    s = get_scheme(name)
    for order in range(4):
        ref = oracle_norms(s, order, 8)
        if ref is None:
            with pytest.raises(ValueError):
                analysis.iterate_norms(s, order, 8)
            continue
        got = analysis.iterate_norms(s, order, 8)
        assert all(isinstance(x, Fraction) for x in got)
        np.testing.assert_allclose([float(x) for x in got], ref, rtol=1e-12)
        for k in (1, 3, 8):
            assert analysis.iterate_norm(s, order, k) == got[k - 1]
        assert analysis.iterate_norm(s, order, 0) == 1


def test_cubic_bspline_all_derived_norms_one_and_c2_at_k1():
    s = get_scheme("cubic_bspline")
    for j in range(4):
        for k in range(1, 9):
            assert analysis.iterate_norm(s, j, k) == 1
    assert analysis.theorem5(s) == {"continuous": 1, "C1": 1, "C2": 1, "condition_4_12": True}
    assert analysis.verdict(s) == "C2 for dense keys (Theorem 5, k = 1)"


def test_norms_do_not_depend_on_the_mask_shift():
    s = get_scheme("dfh")
    for shift in (-3, -1, 1, 2, 5):
        t = Scheme.from_mask(s.mask, s.start + shift)
        for j in range(4):
            assert analysis.iterate_norms(t, j, 6) == analysis.iterate_norms(s, j, 6)
        assert analysis.theorem5(t) == analysis.theorem5(s)


@settings(max_examples=60, deadline=None)
@given(random_coeffs, st.integers(-6, 4))
def test_norm_properties_on_random_masks(coeffs, start):
    s = random_scheme(coeffs, start)
    for j in range(3):  # S_0, S_1, S_2 exist
        d = analysis.derived(s, j)
        norms = analysis.iterate_norms(s, j, 6)
        # every symbol here has a(1) = 2: 2^k in total over 2^k residue classes
        assert all(x >= 1 for x in norms)
        # submultiplicativity ||S^(k1+k2)|| <= ||S^k1|| ||S^k2||
        for k1 in range(1, 6):
            for k2 in range(1, 7 - k1):
                assert norms[k1 + k2 - 1] <= norms[k1 - 1] * norms[k2 - 1]
        # spectral lower bound: the block (a_{i-2m}) on indices -stop..-start is invariant
        idx = np.arange(-d.stop, -d.start + 1)
        block = np.array([[float(d.coefficient(i - 2 * m)) for m in idx] for i in idx])
        rho = max(abs(np.linalg.eigvals(block)))
        for k, x in enumerate(norms, 1):
            assert float(x) >= rho**k * (1 - 1e-9)
        # and the operator norm of the iterated rule
        np.testing.assert_allclose(
            [float(x) for x in norms[:4]],
            [oracle_norm(d.mask, d.start, k) for k in range(1, 5)],
            rtol=1e-11,
        )


# ----------------------------------------------------------------------------- (4.12)
@pytest.mark.parametrize("name", REGISTRY)
def test_condition_4_12_holds_with_cubic_factor(name):
    s = get_scheme(name)
    assert analysis.factor_count(s) >= 3
    assert analysis.condition_4_12(s)
    assert moment_form_4_12(s)


def test_condition_4_12_example4_and_a_failing_case():
    for n in range(1, 6):  # the paper's Example 4: (4.12) holds although S_2 does not exist
        assert moment_form_4_12(example4(n))
        assert analysis.condition_4_12(example4(n))
    four = Scheme.four_point(Fraction(1, 32))  # (1+z)^2 only: a'(-1) = 0, a''(-1) != 0
    assert not moment_form_4_12(four)
    assert not analysis.condition_4_12(four)
    assert analysis.theorem5(four)["condition_4_12"] is False


@settings(max_examples=80, deadline=None)
@given(random_coeffs, st.integers(-6, 4), st.integers(1, 3), st.integers(-5, 5))
def test_condition_4_12_matches_moment_form_and_is_shift_invariant(coeffs, start, f, shift):
    s = random_scheme(coeffs, start, factors=f)
    expected = moment_form_4_12(s)
    assert analysis.condition_4_12(s) == expected
    shifted = Scheme.from_mask(s.mask, s.start + shift)
    assert moment_form_4_12(shifted) == expected
    assert analysis.condition_4_12(shifted) == expected
    if f == 3:
        assert expected


# ----------------------------------------------------------------------------- Theorem 5
@pytest.mark.parametrize("name", REGISTRY)
def test_theorem5_matches_oracle(name):
    s = get_scheme(name)
    result = analysis.theorem5(s, kmax=8)
    expected = oracle_theorem5(s, 8)
    assert {k: result[k] for k in ("continuous", "C1", "C2")} == expected
    found = [result[k] for k in ("continuous", "C1", "C2") if result[k] is not None]
    assert found == sorted(found)  # a k proving C2 also proves C1 and continuity


@pytest.mark.parametrize(
    ("name", "c2"),
    [("cubic_bspline", True), ("chaikin", False), ("four_point", False),
     ("six_point", True), ("dfh", True)],
)  # fmt: skip
def test_theorem5_verdicts(name, c2):
    s = get_scheme(name)
    result = analysis.theorem5(s)
    assert result["continuous"] is not None and result["C1"] is not None
    assert (result["C2"] is not None) == c2
    text = analysis.verdict(s)
    if c2:
        assert text == f"C2 for dense keys (Theorem 5, k = {result['C2']})"
    else:
        assert text == f"C1 for dense keys (Theorem 5, k = {result['C1']}); C2 not shown"


def test_four_point_c2_never_shown():
    """||S_3^k|| >= 2^k for all k: S_3 has the eigenvalue 2 (the scheme is not C^2)."""
    s = get_scheme("four_point")
    d = analysis.derived(s, 3)
    assert d is not None and analysis.derived(s, 4) is not None
    assert analysis.theorem5(s, kmax=10)["C2"] is None
    for k, x in enumerate(analysis.iterate_norms(s, 3, 10), 1):
        assert x >= 2**k


def test_chaikin_c1():
    s = get_scheme("chaikin")
    result = analysis.theorem5(s)
    assert result["C1"] == 1 and result["C2"] is None
    assert analysis.verdict(s) == "C1 for dense keys (Theorem 5, k = 1); C2 not shown"


def test_linear_bspline_only_continuous():
    s = Scheme.bspline(1)
    assert analysis.theorem5(s) == {
        "continuous": 1, "C1": None, "C2": None, "condition_4_12": False,
    }  # fmt: skip
    assert moment_form_4_12(s) is False
    assert analysis.verdict(s) == "continuous for dense keys (Theorem 5, k = 1); C1 not shown"


def test_continuity_not_shown_for_a_divergent_scheme():
    s = Scheme.four_point(Fraction(1, 2))  # a tension far outside the convergent range
    n1 = oracle_norms(s, 1, 8)
    assert all(not less(x, 2.0**k) for k, x in enumerate(n1, 1))
    assert analysis.theorem5(s)["continuous"] is None
    assert analysis.verdict(s) == "continuity not shown"


def test_example2_claims():
    """Example 2: four-point ||S_1^2|| < 2, ||S_2^2|| < 4; the scheme of [5] (DFH) meets the
    C^2 bounds at k = 2. The values are the oracle's; the text's 17/16 for ||S_1^2|| of the
    four-point scheme is not what the definition of section 3.3 gives (see below)."""
    four = get_scheme("four_point")
    n1, n2 = oracle_norms(four, 1, 2), oracle_norms(four, 2, 2)
    assert less(n1[1], 2.0) and less(n2[1], 4.0)
    assert analysis.iterate_norm(four, 1, 2) == Fraction(n1[1]).limit_denominator(2**20)
    assert analysis.iterate_norm(four, 1, 2) != Fraction(17, 16)
    assert analysis.theorem5(four)["C1"] == 2
    dfh = get_scheme("dfh")
    m1, m2, m3 = (oracle_norms(dfh, j, 2) for j in (1, 2, 3))
    assert less(m3[1], 4.0) and less(m1[1] * m2[1], 4.0) and less(m1[1] ** 3, 4.0)
    assert analysis.theorem5(dfh)["C2"] == 2


def test_theorem5_of_registry_name_and_fresh_dict():
    a = analysis.theorem5("four_point")
    a["C2"] = 99
    assert analysis.theorem5("four_point")["C2"] is None
    assert analysis.verdict("four_point") == analysis.verdict(get_scheme("four_point"))


def test_bad_arguments():
    s = get_scheme("cubic_bspline")
    with pytest.raises(ValueError, match="order"):
        analysis.derived(s, -1)
    with pytest.raises(TypeError, match="order"):
        analysis.derived(s, 1.5)
    with pytest.raises(TypeError, match="order"):
        analysis.derived(s, True)
    with pytest.raises(ValueError, match="kmax"):
        analysis.theorem5(s, kmax=0)
    with pytest.raises(ValueError, match="kmax"):
        analysis.iterate_norms(s, 1, analysis.KMAX_LIMIT + 1)
    with pytest.raises(ValueError, match="iterate k"):
        analysis.iterate_norm(s, 1, -1)
    with pytest.raises(TypeError, match="derived scheme S_1"):
        analysis.theorem5(analysis.derived(s, 1))
    with pytest.raises(TypeError, match="derived scheme S_2"):
        analysis.condition_4_12(analysis.derived(s, 2))
    with pytest.raises(TypeError, match="Scheme"):
        analysis.derived([1, 2, 1], 1)
    with pytest.raises(ValueError, match="unknown scheme"):
        analysis.theorem5("quintic")


# ----------------------------------------------------------------------------- command line
def run_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "liesub_addon.core.analysis", *args],
        capture_output=True, text=True, cwd=REPO, check=False,
    )  # fmt: skip


def test_cli_prints_table_and_verdict():
    out = run_cli("four_point", "--kmax", "3")
    assert out.returncode == 0, out.stderr
    assert "verdict: C1 for dense keys (Theorem 5, k = 2); C2 not shown" in out.stdout
    norm = analysis.iterate_norm(get_scheme("four_point"), 1, 2)
    row = [line.split() for line in out.stdout.splitlines() if line.split()[:2] == ["1", "2"]]
    assert row and row[0][2] == str(norm)
    assert math.isclose(float(row[0][3]), float(norm), rel_tol=1e-9)


def test_cli_custom_mask_and_parameters():
    out = run_cli("--mask", "1/8, 1/2, 3/4, 1/2, 1/8", "--start", "-2", "--kmax", "2")
    assert out.returncode == 0, out.stderr
    assert "verdict: C2 for dense keys (Theorem 5, k = 1)" in out.stdout
    out = run_cli("bspline", "--degree", "1", "--kmax", "2")
    assert out.returncode == 0, out.stderr
    assert "S_3 does not exist" in out.stdout
    assert "verdict: continuous for dense keys (Theorem 5, k = 1); C1 not shown" in out.stdout
    out = run_cli("four_point", "--tension", "1/32", "--kmax", "4")
    assert out.returncode == 0, out.stderr
    assert "condition (4.12): fails" in out.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("quintic",), "unknown scheme"),
        (("--mask", "1, 1, 1", "--start", "0"), "not affinely invariant"),
        (("--mask", "1, x", "--start", "0"), "not a rational number"),
        (("four_point", "--degree", "3"), "--degree"),
        (("cubic_bspline", "--kmax", "0"), "--kmax"),
        (("bspline", "--degree", "99"), "degree"),
        ((), "scheme name or --mask"),
    ],
)
def test_cli_bad_input_exits_2(args, message):
    out = run_cli(*args)
    assert out.returncode == 2
    assert message in out.stderr
