"""Subdivision: the log-exp rule T (3.6)-(3.7), T~ (section 6), the linear rule S, boundaries,
spins, parameters, smoothness and proximity, bad input."""

import numpy as np
import oracles as o
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import RigidTransform, Rotation

from liesub_addon.core import Scheme, subdivide, subdivide_params

SCHEMES = o.REGISTRY
VARIANTS = ("difference", "alternative")
PI = np.pi


def extra_schemes():
    return [Scheme.bspline(4), Scheme.bspline(5), Scheme.four_point("1/10"), Scheme.dfh("1/64")]


def screw(axis, angle, u):
    axis = np.asarray(axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    return np.concatenate([angle * axis, np.asarray(u, dtype=float)])


def se3_exp_exact(xi):
    """exp of twists of any size (scipy's closed form; expm loses digits at big angles)."""
    return RigidTransform.from_exp_coords(np.atleast_2d(xi)).as_matrix()


def geodesic(p0, v, s, group="SE3"):
    """p0 exp(s v) for each parameter s."""
    s = np.asarray(s, dtype=float)[:, None]
    if group == "SE3":
        return p0 @ se3_exp_exact(s * v)
    if group == "SO3":
        return p0 @ Rotation.from_rotvec(s * v).as_matrix()
    if group == "SO3xR3":
        out = np.tile(np.eye(4), (len(s), 1, 1))
        out[:, :3, :3] = p0[:3, :3] @ Rotation.from_rotvec(s * v[:3]).as_matrix()
        out[:, :3, 3] = p0[:3, 3] + s * v[3:]
        return out
    raise ValueError(group)


def second_differences(q, closed=True):
    f = q.reshape(len(q), -1)
    if closed:
        return np.roll(f, -1, 0) - 2 * f + np.roll(f, 1, 0)
    return f[2:] - 2 * f[1:-1] + f[:-2]


# --------------------------------------------------------------------------- oracle agreement


@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("group", ["SE3", "SO3", "SO3xR3"])
def test_agrees_with_expm_logm_oracle(rng, group, scheme, variant, closed):
    # the oracle's logm is slow: two rounds for T, one for T~ (whose rule is wider)
    rounds = 2 if variant == "difference" else 1
    p = o.random_curve(rng, 6, group, max_angle=0.8)
    got = subdivide(p, scheme, rounds=rounds, group=group, closed=closed, variant=variant)
    ref = o.subdivide(p, scheme, rounds=rounds, group=group, closed=closed, variant=variant)
    assert got.shape == ref.shape
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-10)


@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("k", range(4))
def test_agrees_with_oracle_for_scheme_objects(rng, k, variant, closed):
    scheme = extra_schemes()[k]
    rounds = 2 if variant == "difference" else 1
    p = o.random_curve(rng, 7, "SE3", max_angle=0.7)
    got = subdivide(p, scheme, rounds=rounds, closed=closed, variant=variant)
    ref = o.subdivide(p, scheme, rounds=rounds, closed=closed, variant=variant)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-10)


@given(seed=st.integers(0, 2**32 - 1), n=st.integers(4, 6), scheme=st.sampled_from(SCHEMES),
       closed=st.booleans(), variant=st.sampled_from(VARIANTS),
       max_angle=st.sampled_from([1e-6, 0.3, 1.2]))
def test_property_agrees_with_oracle(seed, n, scheme, closed, variant, max_angle):
    rng = np.random.default_rng(seed)
    p = o.random_curve(rng, n, "SE3", max_angle=max_angle)
    got = subdivide(p, scheme, rounds=1, closed=closed, variant=variant)
    ref = o.subdivide(p, scheme, rounds=1, closed=closed, variant=variant)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-10)
    assert o.is_rigid(got, 1e-12)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_two_point_open_curve_is_the_geodesic(rng, scheme):
    # two poses: the mirror-extended difference sequence is constant, so the result is the
    # geodesic from p0 to p1 at the parameters of the linear rule
    p = o.random_curve(rng, 2, "SE3", max_angle=1.5)
    v = RigidTransform.from_matrix(np.linalg.inv(p[0]) @ p[1]).as_exp_coords()
    got = subdivide(p, scheme, rounds=3)
    s = o.params(2, scheme, 3)
    np.testing.assert_allclose(got, geodesic(p[0], v, s), rtol=0, atol=1e-11)


# --------------------------------------------------------------------------- the linear case


@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("scheme", SCHEMES)
def test_oracle_difference_form_equals_mask_rule(rng, scheme, closed):
    # the oracle's mirror-reflected differences are the point reflection p_{-j} = 2 p_0 - p_j
    p = rng.normal(size=(8, 2))
    for variant in VARIANTS:
        np.testing.assert_allclose(
            o.subdivide(p, scheme, 2, "Rn", closed, variant),
            o.linear_mask_subdivide(p, scheme, 2, closed), atol=1e-13)


@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("shape", [(), (3,), (2, 3)])
def test_rn_is_the_linear_rule(rng, scheme, closed, shape):
    p = rng.normal(size=(9,) + shape)
    got = subdivide(p, scheme, rounds=3, group="Rn", closed=closed)
    ref = o.linear_mask_subdivide(p, scheme, rounds=3, closed=closed)
    assert got.shape == ref.shape
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("scheme", SCHEMES)
def test_pure_translations_follow_the_linear_rule(rng, scheme, variant, closed):
    t = np.cumsum(rng.normal(size=(8, 3)), axis=0)
    p = np.tile(np.eye(4), (8, 1, 1))
    p[:, :3, 3] = t
    got = subdivide(p, scheme, rounds=3, closed=closed, variant=variant)
    lin_t = o.linear_mask_subdivide(t, scheme, rounds=3, closed=closed)
    lin_p = subdivide(p, scheme, rounds=3, group="Rn", closed=closed)
    np.testing.assert_allclose(got[:, :3, 3], lin_t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got[:, :3, :3], np.broadcast_to(np.eye(3), (len(got), 3, 3)),
                               atol=1e-15)
    np.testing.assert_allclose(got, lin_p, rtol=0, atol=1e-12)


@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("scheme", SCHEMES)
def test_scale_group_is_linear_rule_on_log_scale(rng, scheme, closed):
    s = o.random_curve(rng, 7, "scale")
    got = subdivide(s, scheme, rounds=2, group="scale", closed=closed)
    ref = np.exp(o.linear_mask_subdivide(np.log(s), scheme, rounds=2, closed=closed))
    np.testing.assert_allclose(got, ref, rtol=1e-12)
    assert np.all(got > 0)


@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("scheme", SCHEMES)
def test_product_group_refines_rotation_and_translation_separately(rng, scheme, closed):
    p = o.random_curve(rng, 7, "SO3xR3", max_angle=1.0)
    got = subdivide(p, scheme, rounds=2, group="SO3xR3", closed=closed)
    rot = subdivide(p[:, :3, :3], scheme, rounds=2, group="SO3", closed=closed)
    tr = o.linear_mask_subdivide(p[:, :3, 3], scheme, rounds=2, closed=closed)
    np.testing.assert_allclose(got[:, :3, :3], rot, atol=1e-13)
    np.testing.assert_allclose(got[:, :3, 3], tr, atol=1e-12)
    np.testing.assert_array_equal(got[:, 3], np.broadcast_to([0.0, 0, 0, 1], (len(got), 4)))


# --------------------------------------------------------------------------- invariance


@given(seed=st.integers(0, 2**32 - 1), scheme=st.sampled_from(SCHEMES), closed=st.booleans(),
       variant=st.sampled_from(VARIANTS), group=st.sampled_from(["SE3", "SO3", "SO3xR3"]),
       rounds=st.integers(1, 2))
def test_property_left_invariance(seed, scheme, closed, variant, group, rounds):
    rng = np.random.default_rng(seed)
    p = o.random_curve(rng, 6, group, max_angle=1.2)
    G = o.GROUPS[group]
    g = o.random_curve(rng, 1, group)[0]
    gp = np.array([G.compose(g, x) for x in p])
    lhs = subdivide(gp, scheme, rounds=rounds, group=group, closed=closed, variant=variant)
    tp = subdivide(p, scheme, rounds=rounds, group=group, closed=closed, variant=variant)
    rhs = np.array([G.compose(g, x) for x in tp])
    np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-10)


# --------------------------------------------------------------------------- interpolation, ends


@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("scheme", ["four_point", "six_point"])
def test_interpolatory_schemes_pass_through_control_points(rng, scheme, variant, closed):
    p = o.random_curve(rng, 7, "SE3", max_angle=1.5)
    for rounds in (1, 2, 3):
        got = subdivide(p, scheme, rounds=rounds, closed=closed, variant=variant)
        np.testing.assert_allclose(got[:: 2**rounds], p, rtol=0, atol=1e-13)


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("scheme", list(SCHEMES) + extra_schemes())
@pytest.mark.parametrize("group", ["SE3", "SO3", "SO3xR3", "scale", "Rn"])
def test_open_curves_keep_end_poses_exactly(rng, group, scheme, variant):
    p = o.random_curve(rng, 6, group, max_angle=1.5)
    for rounds in (1, 2, 3):
        got = subdivide(p, scheme, rounds=rounds, group=group, variant=variant)
        np.testing.assert_array_equal(got[0], p[0])
        np.testing.assert_array_equal(got[-1], p[-1])


def test_input_is_not_modified(rng):
    p = o.random_curve(rng, 6)
    keep = p.copy()
    subdivide(p, "dfh", rounds=2)
    subdivide(p, "four_point", rounds=2, closed=True, variant="alternative")
    np.testing.assert_array_equal(p, keep)


# --------------------------------------------------------------------------- geodesics


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("group", ["SE3", "SO3", "SO3xR3"])
def test_open_geodesic_stays_the_geodesic(rng, group, scheme, variant):
    n, rounds = 6, 3
    dof = 3 if group == "SO3" else 6
    v = screw(rng.normal(size=3), 0.9, rng.normal(size=3))[:dof]
    p0 = o.random_curve(rng, 1, group)[0]
    p = geodesic(p0, v, np.arange(n), group)
    got = subdivide(p, scheme, rounds=rounds, group=group, variant=variant)
    s = o.params(n, scheme, rounds)
    np.testing.assert_allclose(got, geodesic(p0, v, s, group), rtol=0, atol=1e-11)
    np.testing.assert_allclose(subdivide_params(n, scheme, rounds), s, atol=1e-14)


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("group", ["SE3", "SO3", "SO3xR3"])
def test_closed_geodesic_stays_the_geodesic(rng, group, scheme, variant):
    # a zero-pitch screw turning 2 pi in n steps closes up exactly
    n, rounds = 5, 3
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    u = np.cross(axis, rng.normal(size=3)) if group == "SE3" else np.zeros(3)
    v = screw(axis, 2 * PI / n, u)[: 3 if group == "SO3" else 6]
    p0 = o.random_curve(rng, 1, group)[0]
    p = geodesic(p0, v, np.arange(n), group)
    np.testing.assert_allclose(geodesic(p0, v, [n], group)[0], p0, atol=1e-13)
    got = subdivide(p, scheme, rounds=rounds, group=group, closed=True, variant=variant)
    s = o.params(n, scheme, rounds, closed=True)
    assert len(got) == n * 2**rounds
    np.testing.assert_allclose(got, geodesic(p0, v, s, group), rtol=0, atol=1e-11)


# --------------------------------------------------------------------------- spins


@pytest.mark.parametrize("turns", [1, 2, 3])
@pytest.mark.parametrize("scheme", SCHEMES)
def test_spin_geodesic_with_differences_open(rng, scheme, turns):
    # 360, 720, 1080 degrees per step: all rotations coincide; only v tells the motion
    n, rounds = 5, 3
    v = screw(rng.normal(size=3), 2 * PI * turns, rng.normal(size=3))
    p0 = o.random_pose(rng)
    p = geodesic(p0, v, np.arange(n))
    V = np.tile(v, (n - 1, 1))
    got = subdivide(p, scheme, rounds=rounds, differences=V)
    s = o.params(n, scheme, rounds)
    np.testing.assert_allclose(got, geodesic(p0, v, s), rtol=0, atol=1e-9)


@pytest.mark.parametrize("turns", [1, 3])
@pytest.mark.parametrize("scheme", SCHEMES)
def test_spin_geodesic_with_differences_closed(rng, scheme, turns):
    # identical poses, each step a full turn about an axis through an offset point:
    # the refined motion orbits that axis
    n, rounds = 4, 3
    axis = np.array([0.0, 0.0, 1.0])
    v = screw(axis, 2 * PI * turns, [1.5, -0.5, 0.0])
    p0 = o.random_pose(rng)
    p = np.tile(p0, (n, 1, 1))
    got = subdivide(p, scheme, rounds=rounds, closed=True, differences=np.tile(v, (n, 1)))
    s = o.params(n, scheme, rounds, closed=True)
    np.testing.assert_allclose(got, geodesic(p0, v, s), rtol=0, atol=1e-9)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_propeller_keyed_at_0_360_720(scheme):
    p = np.tile(np.eye(4), (3, 1, 1))
    v = np.array([0.0, 0.0, 2 * PI, 0.0, 0.0, 0.0])
    rounds = 3
    got, diffs = subdivide(p, scheme, rounds=rounds, differences=np.tile(v, (2, 1)),
                           return_differences=True)
    s = o.params(3, scheme, rounds)
    expected = np.tile(np.eye(4), (len(s), 1, 1))
    expected[:, :3, :3] = Rotation.from_rotvec(np.outer(s, v[:3])).as_matrix()
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
    assert diffs.shape == (len(s) - 1, 6)
    np.testing.assert_allclose(diffs, np.outer(np.diff(s), v), rtol=0, atol=1e-12)


@pytest.mark.parametrize("scheme", ["cubic_bspline", "four_point", "dfh"])
def test_spin_in_so3_and_product_group(scheme):
    n, rounds = 4, 3
    w = np.array([0.0, 2 * PI, 0.0])
    s = o.params(n, scheme, rounds)
    r = np.tile(np.eye(3), (n, 1, 1))
    got = subdivide(r, scheme, rounds=rounds, group="SO3", differences=np.tile(w, (n - 1, 1)))
    np.testing.assert_allclose(got, Rotation.from_rotvec(np.outer(s, w)).as_matrix(), atol=1e-12)
    g = np.tile(np.eye(4), (n, 1, 1))
    d = np.array([0.5, 0.0, -1.0])
    g[:, :3, 3] = np.outer(np.arange(n), d)
    x = np.concatenate([w, d])
    got = subdivide(g, scheme, rounds=rounds, group="SO3xR3",
                    differences=np.tile(x, (n - 1, 1)))
    np.testing.assert_allclose(got, geodesic(np.eye(4), x, s, "SO3xR3"), atol=1e-12)


@pytest.mark.parametrize("closed", [False, True])
def test_return_differences_connect_the_output(rng, closed):
    p = o.random_curve(rng, 6, max_angle=1.0)
    q, d = subdivide(p, "cubic_bspline", rounds=2, closed=closed, return_differences=True)
    m = len(q)
    assert d.shape == ((m if closed else m - 1), 6)
    nxt = np.roll(q, -1, axis=0)[: len(d)]
    np.testing.assert_allclose(q[: len(d)] @ se3_exp_exact(d), nxt, atol=1e-12)


# --------------------------------------------------------------------------- counts, params


@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("scheme", SCHEMES)
def test_output_counts(rng, scheme, closed):
    n = 5
    p = o.random_curve(rng, n)
    for rounds in range(4):
        got = subdivide(p, scheme, rounds=rounds, closed=closed)
        if closed:
            expected = n * 2**rounds
        elif o.PRIMAL[scheme]:
            expected = (n - 1) * 2**rounds + 1
        else:
            expected = n * 2**rounds
        assert got.shape == (expected, 4, 4)
        assert len(subdivide_params(n, scheme, rounds, closed=closed)) == expected
    np.testing.assert_array_equal(subdivide(p, scheme, rounds=0, closed=closed), p)


@pytest.mark.parametrize("rounds", [1, 2, 4])
@pytest.mark.parametrize("scheme", ["cubic_bspline", "four_point", "six_point"])
def test_params_uniform_for_primal(scheme, rounds):
    n = 6
    h = 2.0**-rounds
    np.testing.assert_allclose(subdivide_params(n, scheme, rounds),
                               np.arange((n - 1) * 2**rounds + 1) * h, rtol=0, atol=1e-14)
    np.testing.assert_allclose(subdivide_params(n, scheme, rounds, closed=True),
                               np.arange(n * 2**rounds) * h, rtol=0, atol=1e-14)


@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("scheme", list(SCHEMES) + extra_schemes())
def test_params_are_the_linear_rule_on_arange(scheme, closed):
    n, rounds = 7, 3
    got = np.asarray(subdivide_params(n, scheme, rounds, closed=closed), dtype=float)
    ref = o.params(n, scheme, rounds, closed=closed)
    if closed:
        # periodic with period n: the same points of the circle, in order, within one period
        np.testing.assert_allclose(np.mod(got - ref + n / 2, n), n / 2, atol=1e-12)
        assert np.all(np.diff(got) > 0) and got[-1] - got[0] < n
    else:
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-13)
    lin = subdivide(np.arange(n, dtype=float), scheme, rounds=rounds, group="Rn", closed=closed)
    if not closed:
        np.testing.assert_allclose(got, lin, atol=1e-13)


def test_dual_open_params_spell_out():
    # chaikin on 0, 1, 2: p_0, the interval points at i + 1/4, i + 3/4, p_{n-1}
    np.testing.assert_allclose(subdivide_params(3, "chaikin", 1), [0, 0.25, 0.75, 1.25, 1.75, 2])
    np.testing.assert_allclose(subdivide_params(3, "chaikin", 1, closed=True),
                               [0.25, 0.75, 1.25, 1.75, 2.25, 2.75])


# --------------------------------------------------------------------------- proximity


def fit_slope(x, y):
    return np.polyfit(np.log(x), np.log(y), 1)[0]


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("scheme", SCHEMES)
def test_proximity_order_two_on_sampled_curve(rng, scheme, variant):
    # Proposition 3: ||Sp - Tp|| <= C d(p)^2. Samples of a smooth curve at step h, d ~ h.
    a = screw(rng.normal(size=3), 1.0, rng.normal(size=3))
    b = screw(rng.normal(size=3), 0.7, rng.normal(size=3))
    p0 = o.random_pose(rng)
    hs = 0.2 * 2.0 ** -np.arange(5)
    errs, ds = [], []
    for h in hs:
        t = h * np.arange(8)
        p = p0 @ se3_exp_exact(np.outer(t, a)) @ se3_exp_exact(np.outer(t * t, b))
        tp = subdivide(p, scheme, rounds=1, variant=variant)
        sp = subdivide(p, scheme, rounds=1, group="Rn")
        errs.append(np.abs(tp - sp).max())
        steps = RigidTransform.from_matrix(np.linalg.inv(p[:-1]) @ p[1:]).as_exp_coords()
        ds.append(np.linalg.norm(steps, axis=1).max())
    slope = fit_slope(ds, errs)
    assert 1.8 < slope < 2.2, (slope, errs)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_proximity_order_two_on_scaled_closed_data(rng, scheme):
    base = o.random_pose(rng)
    xis = np.array([o.random_twist(rng, 1.0, 1.0) for _ in range(7)])
    scales = 0.1 * 2.0 ** -np.arange(5)
    errs = []
    for s in scales:
        p = base @ se3_exp_exact(s * xis)
        tp = subdivide(p, scheme, rounds=1, closed=True)
        sp = subdivide(p, scheme, rounds=1, group="Rn", closed=True)
        errs.append(np.abs(tp - sp).max())
    slope = fit_slope(scales, errs)
    assert 1.8 < slope < 2.2, (slope, errs)


# --------------------------------------------------------------------------- smoothness


def measured_decay(scheme, rounds=7, seed=3):
    rng = np.random.default_rng(seed)
    q = o.random_curve(rng, 8, "SE3", max_angle=0.8)
    d1, d2, d3 = [], [], []
    for _ in range(rounds):
        q = subdivide(q, scheme, rounds=1, closed=True)
        f = q.reshape(len(q), -1)
        d1.append(np.abs(np.roll(f, -1, 0) - f).max())
        s2 = second_differences(q)
        d2.append(np.abs(s2).max())
        d3.append(np.abs(np.roll(s2, -1, 0) - s2).max())
    return np.array(d1), np.array(d2), np.array(d3)


@pytest.mark.parametrize("scheme", ["cubic_bspline", "dfh"])
def test_second_differences_decay_like_c2(scheme):
    d1, d2, d3 = measured_decay(scheme)
    ratios = d2[1:] / d2[:-1]
    assert np.all(np.abs(ratios[-3:] - 0.25) < 0.005), ratios
    scaled = d2 * 4.0 ** np.arange(1, len(d2) + 1)  # ~ max |second derivative|: converges
    assert abs(scaled[-1] - scaled[-2]) < 0.005 * scaled[-1], scaled
    # third differences decay strictly faster than h^2: the second derivative is continuous
    assert np.all(d3[-3:] / d3[-4:-1] < 0.21), d3[1:] / d3[:-1]


def test_four_point_is_c1_but_not_c2():
    d1, d2, d3 = measured_decay("four_point")
    # C^1: first differences halve, 2^k max |first difference| converges
    r1 = d1[1:] / d1[:-1]
    assert np.all(np.abs(r1[-3:] - 0.5) < 0.01), r1
    # not C^2: second differences decay slower than 4^-k, 4^k max|second difference| grows
    # by about the same amount every round (a log(1/h) blow-up of the second derivative)
    ratios = d2[1:] / d2[:-1]
    assert np.all(ratios > 0.265), ratios
    scaled = d2 * 4.0 ** np.arange(1, len(d2) + 1)
    inc = np.diff(scaled)
    assert np.all(inc > 0) and inc[-1] > 0.7 * inc[0], scaled


def test_chaikin_second_derivative_jumps():
    # Chaikin's limit is piecewise quadratic, C^1 with jumps in the second derivative: third
    # differences decay only like h^2, not faster
    d1, d2, d3 = measured_decay("chaikin")
    r3 = d3[1:] / d3[:-1]
    assert np.all(np.abs(r3[-3:] - 0.25) < 0.01), r3


# --------------------------------------------------------------------------- robustness


@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("scheme", SCHEMES)
def test_half_turns_and_repeats_give_finite_rigid_output(rng, scheme, variant, closed):
    # steps of exactly pi (any log will do, but nothing may become NaN), repeated poses,
    # and tiny steps
    half = np.eye(4)
    half[:3, :3] = np.diag([1.0, -1.0, -1.0])
    p0 = o.random_pose(rng)
    p = [p0, p0 @ half, p0 @ half @ half, p0 @ half @ half, p0 @ half @ half]
    tiny = np.eye(4)
    tiny[:3, :3] = Rotation.from_rotvec([1e-13, 0, 0]).as_matrix()
    p.append(p[-1] @ tiny)
    p = np.array(p)
    p[:, 3] = [0.0, 0.0, 0.0, 1.0]
    got = subdivide(p, scheme, rounds=3, closed=closed, variant=variant)
    assert np.all(np.isfinite(got))
    assert o.is_rigid(got, 1e-12)


# --------------------------------------------------------------------------- bad input


def poses(rng, n=5):
    return o.random_curve(rng, n)


def test_nan_and_inf_refused(rng):
    for bad in (np.nan, np.inf, -np.inf):
        p = poses(rng)
        p[2, 0, 3] = bad
        with pytest.raises(ValueError, match="(?i)nan|finite|inf"):
            subdivide(p, "cubic_bspline")
    s = np.ones((4, 3))
    s[1, 1] = np.nan
    with pytest.raises(ValueError, match="(?i)nan|finite"):
        subdivide(s, "cubic_bspline", group="scale")
    x = np.zeros((4, 2))
    x[0, 0] = np.inf
    with pytest.raises(ValueError, match="(?i)nan|finite|inf"):
        subdivide(x, "cubic_bspline", group="Rn")


@pytest.mark.parametrize("group,shape", [
    ("SE3", (5, 3, 3)), ("SE3", (5, 4)), ("SE3", (4, 4)), ("SE3", (5, 4, 4, 1)),
    ("SE3", (5, 3, 4)), ("SO3", (5, 4, 4)), ("SO3", (5, 3)), ("SO3xR3", (5, 3, 3)),
])
def test_wrong_shapes_refused(group, shape):
    p = np.zeros(shape)
    with pytest.raises(ValueError, match="(?i)shape|expected|must be"):
        subdivide(p, "cubic_bspline", group=group)


def test_non_rigid_matrices_refused(rng):
    p = poses(rng)
    p[1, :3, :3] *= 1.01
    with pytest.raises(ValueError, match="(?i)orthonormal|orthogonal|rotation|rigid"):
        subdivide(p, "cubic_bspline")
    p = poses(rng)
    p[1, 0, 1] += 0.1
    with pytest.raises(ValueError, match="(?i)orthonormal|orthogonal|rotation|rigid"):
        subdivide(p, "cubic_bspline")
    r = o.random_curve(rng, 4, "SO3")
    r[3] = r[3] * 0.5
    with pytest.raises(ValueError, match="(?i)orthonormal|orthogonal|rotation"):
        subdivide(r, "cubic_bspline", group="SO3")


def test_reflection_refused(rng):
    p = poses(rng)
    p[2, :3, :3] = p[2, :3, :3] @ np.diag([1.0, 1.0, -1.0])
    with pytest.raises(ValueError, match="(?i)det|reflect|orient|handed|proper"):
        subdivide(p, "cubic_bspline")
    r = o.random_curve(rng, 4, "SO3")
    r[0] = -r[0]
    with pytest.raises(ValueError, match="(?i)det|reflect|orient|handed|proper"):
        subdivide(r, "cubic_bspline", group="SO3")


@pytest.mark.parametrize("group", ["SE3", "SO3xR3"])
@pytest.mark.parametrize("row", [[0.0, 0.0, 0.0, 2.0], [0.1, 0.0, 0.0, 1.0], [0, 0, 0, 0]])
def test_bottom_row_checked(rng, group, row):
    p = poses(rng)
    p[3, 3] = row
    with pytest.raises(ValueError, match="(?i)bottom|last row|row"):
        subdivide(p, "cubic_bspline", group=group)


def test_nonpositive_scales_refused():
    s = np.ones((4, 3))
    s[2, 0] = 0.0
    with pytest.raises(ValueError, match="(?i)positive"):
        subdivide(s, "cubic_bspline", group="scale")
    s[2, 0] = -1.0
    with pytest.raises(ValueError, match="(?i)positive"):
        subdivide(s, "cubic_bspline", group="scale")


def test_too_few_points_refused(rng):
    with pytest.raises(ValueError, match="(?i)point|at least|few|empty"):
        subdivide(np.zeros((0, 4, 4)), "cubic_bspline")
    with pytest.raises(ValueError, match="(?i)point|at least|few"):
        subdivide(poses(rng, 1), "cubic_bspline")
    with pytest.raises(ValueError, match="(?i)point|at least|few|empty"):
        subdivide(np.zeros((0, 4, 4)), "cubic_bspline", closed=True)
    with pytest.raises(ValueError, match="(?i)point|at least|few"):
        subdivide_params(1, "cubic_bspline", 1)
    with pytest.raises(ValueError, match="(?i)point|at least|few|empty"):
        subdivide_params(0, "cubic_bspline", 1, closed=True)


def test_bad_rounds_refused(rng):
    p = poses(rng)
    with pytest.raises(ValueError, match="(?i)round"):
        subdivide(p, "cubic_bspline", rounds=-1)
    with pytest.raises((TypeError, ValueError), match="(?i)round"):
        subdivide(p, "cubic_bspline", rounds=1.5)
    with pytest.raises((TypeError, ValueError), match="(?i)round"):
        subdivide(p, "cubic_bspline", rounds="2")
    with pytest.raises(ValueError, match="(?i)round"):
        subdivide_params(5, "cubic_bspline", -2)


def test_unknown_names_refused(rng):
    p = poses(rng)
    with pytest.raises(ValueError, match="quintic"):
        subdivide(p, "quintic")
    with pytest.raises(TypeError):
        subdivide(p, 42)
    with pytest.raises(ValueError, match="(?i)group"):
        subdivide(p, "cubic_bspline", group="SL2")
    with pytest.raises(ValueError, match="(?i)variant"):
        subdivide(p, "cubic_bspline", variant="fancy")
    with pytest.raises(ValueError, match="quintic"):
        subdivide_params(5, "quintic", 1)


@pytest.mark.parametrize("closed,shape", [
    (False, (5, 6)), (False, (4, 3)), (False, (3, 6)), (True, (4, 6)), (True, (5, 3)),
    (False, (4,)), (False, (4, 6, 1)),
])
def test_wrong_differences_shape_refused(rng, closed, shape):
    p = poses(rng, 5)
    with pytest.raises(ValueError, match="(?i)difference"):
        subdivide(p, "cubic_bspline", closed=closed, differences=np.zeros(shape))


def test_non_finite_differences_refused(rng):
    p = poses(rng, 5)
    d = np.zeros((4, 6))
    d[1, 2] = np.nan
    with pytest.raises(ValueError, match="(?i)difference|nan|finite"):
        subdivide(p, "cubic_bspline", differences=d)
    with pytest.raises(ValueError, match="(?i)difference|shape"):
        subdivide(o.random_curve(rng, 5, "SO3"), "cubic_bspline", group="SO3",
                  differences=np.zeros((4, 6)))


def test_differences_that_do_not_connect_the_points_refused(rng):
    p = poses(rng, 5)
    with pytest.raises(ValueError, match="(?i)difference"):
        subdivide(p, "cubic_bspline", differences=np.zeros((4, 6)))


@given(seed=st.integers(0, 2**32 - 1), scheme=st.sampled_from(SCHEMES), closed=st.booleans(),
       variant=st.sampled_from(VARIANTS), max_angle=st.floats(0.0, PI),
       group=st.sampled_from(["SE3", "SO3", "SO3xR3"]))
def test_property_output_finite_and_in_the_group(seed, scheme, closed, variant, max_angle,
                                                  group):
    rng = np.random.default_rng(seed)
    p = o.random_curve(rng, 6, group, max_angle=max_angle, max_trans=5.0)
    got = subdivide(p, scheme, rounds=2, group=group, closed=closed, variant=variant)
    assert np.all(np.isfinite(got))
    assert o.is_rigid(got, 1e-11)
    if not closed:
        np.testing.assert_array_equal(got[0], p[0])
        np.testing.assert_array_equal(got[-1], p[-1])
