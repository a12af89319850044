"""The end rule of open curves: ends="reflect" (point reflection) and ends="extrapolate"."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from liesub_addon.core import refine_keys, subdivide, subdivide_params
from liesub_addon.core.groups import get_group
from liesub_addon.core.holds import refine_pieces

INTERPOLATORY = ["four_point", "six_point"]


def cubic(u):
    return np.stack([u**3 - 2 * u, 0.5 * u**2 - u, 3 - 0.25 * u**3 + u], axis=-1)


def translations(X):
    P = np.tile(np.eye(4), (len(X), 1, 1))
    P[:, :3, 3] = X
    return P


@pytest.mark.parametrize("scheme", INTERPOLATORY)
@pytest.mark.parametrize("n", [4, 5, 9])
@pytest.mark.parametrize("rounds", [1, 3])
def test_extrapolated_ends_reproduce_cubics_up_to_the_ends(scheme, n, rounds):
    X = cubic(np.arange(n, dtype=np.float64))
    u = subdivide_params(n, scheme, rounds)
    out = subdivide(X, scheme, rounds, "Rn", ends="extrapolate")
    np.testing.assert_allclose(out, cubic(u), atol=1e-12)
    # the reflection bends the ends: the same points do not follow the cubic there
    assert np.abs(subdivide(X, scheme, rounds, "Rn") - cubic(u)).max() > 1e-2


@pytest.mark.parametrize("scheme", INTERPOLATORY)
@pytest.mark.parametrize("n", [2, 3, 4, 6])
def test_few_points_continue_the_polynomial_through_all_of_them(scheme, n):
    u0 = np.arange(n, dtype=np.float64)
    X = np.stack([0.3 * u0**min(n - 1, 3), u0, 0 * u0], axis=1)  # degree n - 1 (at most 3)
    u = subdivide_params(n, scheme, 2)
    want = np.stack([0.3 * u**min(n - 1, 3), u, 0 * u], axis=1)
    np.testing.assert_allclose(subdivide(X, scheme, 2, "Rn", ends="extrapolate"), want,
                               atol=1e-12)


@pytest.mark.parametrize("scheme", INTERPOLATORY)
@pytest.mark.parametrize("group", ["SE3", "SO3xR3"])
@pytest.mark.parametrize("n", [2, 3, 4, 5, 8])
def test_lie_rounds_match_the_linear_rule_on_translations(rng, scheme, group, n):
    X = rng.normal(size=(n, 3))
    for rounds in (1, 2, 4):
        want = subdivide(X, scheme, rounds, "Rn", ends="extrapolate")
        got, W = subdivide(translations(X), scheme, rounds, group, ends="extrapolate",
                           return_differences=True)
        np.testing.assert_allclose(got[:, :3, 3], want, atol=1e-12)
        np.testing.assert_allclose(got[:, :3, :3], np.broadcast_to(np.eye(3), (len(got), 3, 3)),
                                   atol=1e-15)
        np.testing.assert_allclose(W[:, 3:], np.diff(want, axis=0), atol=1e-12)


def _four_point_round(P, G, w=1 / 16):
    """One round of the log-exp four-point rule, written out: v_{-1} and v_{n-1} continue
    the quadratic through the three nearest differences."""
    V = G.log(G.compose(G.inverse(P[:-1]), P[1:]))
    k = len(V)
    c = (3.0, -3.0, 1.0) if k >= 3 else (2.0, -1.0) if k == 2 else (1.0,)
    left = sum(ci * V[j] for j, ci in enumerate(c))
    right = sum(ci * V[k - 1 - j] for j, ci in enumerate(c))
    Vx = np.concatenate((left[None], V, right[None]))  # Vx[i + 1] = v_i
    out = [P[0]]
    for i in range(k):
        x = w * Vx[i] + 0.5 * Vx[i + 1] - w * Vx[i + 2]
        out += [G.compose(P[i], G.exp(x)), P[i + 1]]
    return np.array(out)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 9),
       group=st.sampled_from(["SE3", "SO3xR3"]))
def test_one_round_is_the_written_out_rule(seed, n, group):
    rng = np.random.default_rng(seed)
    G = get_group(group)
    P = translations(rng.normal(size=(n, 3)))
    P[:, :3, :3] = Rotation.from_rotvec(rng.normal(size=(n, 3)) * 0.8).as_matrix()
    got = subdivide(P, "four_point", 1, group, ends="extrapolate")
    np.testing.assert_allclose(got, _four_point_round(P, G), atol=1e-12)


@pytest.mark.parametrize("group", ["SE3", "SO3xR3"])
@pytest.mark.parametrize("scheme", INTERPOLATORY)
def test_a_spin_stays_a_spin(group, scheme):
    """A one-parameter motion turning 200 degrees a step (beyond the principal logarithm):
    with its differences given, the refinement is the same motion at the new parameters."""
    G = get_group(group)
    xi = np.array([0.0, 0.0, np.radians(200.0), 0.3, -0.1, 0.2])
    n = 6
    P = G.exp(np.outer(np.arange(n), xi))
    V = np.tile(xi, (n - 1, 1))
    u = subdivide_params(n, scheme, 3)
    got = subdivide(P, scheme, 3, group, differences=V, ends="extrapolate")
    np.testing.assert_allclose(got, G.exp(np.outer(u, xi)), atol=1e-12)


@pytest.mark.parametrize("scheme", INTERPOLATORY)
def test_every_control_is_kept_exactly(rng, scheme):
    P = translations(rng.normal(size=(7, 3)))
    P[:, :3, :3] = Rotation.from_rotvec(rng.normal(size=(7, 3))).as_matrix()
    out = subdivide(P, scheme, 3, "SE3", ends="extrapolate")
    np.testing.assert_array_equal(out[::8], P)


def test_closed_curves_have_no_ends(rng):
    P = translations(rng.normal(size=(6, 3)))
    np.testing.assert_array_equal(subdivide(P, "four_point", 2, "SE3", closed=True),
                                  subdivide(P, "four_point", 2, "SE3", closed=True,
                                            ends="extrapolate"))


@pytest.mark.parametrize("scheme", ["cubic_bspline", "chaikin", "dfh"])
def test_extrapolated_ends_need_an_interpolatory_scheme(scheme):
    with pytest.raises(ValueError, match=scheme):
        subdivide(np.zeros((4, 3)), scheme, 1, "Rn", ends="extrapolate")


def test_unknown_end_rule():
    with pytest.raises(ValueError, match="ends must be one of"):
        subdivide(np.zeros((4, 3)), "four_point", 1, "Rn", ends="mirror")


def test_refine_keys_extrapolates_poses_and_scales_not_times():
    t = np.array([0.0, 4.0, 10.0, 12.0, 20.0])
    u = np.arange(5, dtype=np.float64)
    P = translations(cubic(u))
    S = 1.0 + 0.1 * cubic(u) ** 2
    ext = refine_keys(t, P, S, "four_point", 2, "SO3xR3", ends="extrapolate")
    ref = refine_keys(t, P, S, "four_point", 2, "SO3xR3")
    np.testing.assert_array_equal(ext.times, ref.times)
    np.testing.assert_allclose(ext.poses[:, :3, 3], cubic(subdivide_params(5, "four_point", 2)),
                               atol=1e-12)
    np.testing.assert_array_equal(ext.poses[::4], P)
    assert np.abs(ext.scales - ref.scales).max() > 1e-3
    np.testing.assert_array_equal(ext.scales[::4], S)


def test_refine_pieces_extrapolates_each_stretch():
    """A hold in the middle: each stretch beside it ends at the hold with its own rule."""
    u = np.arange(5, dtype=np.float64)
    X = np.concatenate((cubic(u), cubic(u)[-1:], cubic(u)[-1:] + cubic(u) - cubic(u)[:1]))
    t = np.arange(len(X), dtype=np.float64) * 4
    P = translations(X)
    S = np.ones((len(X), 3))
    out = refine_pieces([(t, P, S, None)], "four_point", 2, group="SE3",
                        ends="extrapolate")[0]
    first = np.searchsorted(out.times, t[4])
    np.testing.assert_allclose(out.poses[: first + 1, :3, 3],
                               cubic(np.linspace(0, 4, first + 1)), atol=1e-12)
