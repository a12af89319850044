"""refine_keys, resample, path_differences: key times, poses and scales together."""

import numpy as np
import oracles as o
import pytest
from scipy.spatial.transform import RigidTransform, Rotation

from liesub_addon.core import (
    KeysError,
    RefinedKeys,
    path_differences,
    refine_keys,
    refine_many,
    resample,
    resampled_differences,
    subdivide,
    subdivide_params,
)
from liesub_addon.core.groups import SE3, get_group

SCHEMES = o.REGISTRY
PRIMAL = [s for s in SCHEMES if o.PRIMAL[s]]
PI = np.pi


def exp6(xi):
    return RigidTransform.from_exp_coords(np.atleast_2d(xi)).as_matrix()


def log6(g):
    return RigidTransform.from_matrix(np.asarray(g)).as_exp_coords()


def keys(rng, n, h=2.5, t0=10.0):
    times = t0 + h * np.arange(n)
    poses = o.random_curve(rng, n, "SE3", max_angle=0.9)
    scales = o.random_curve(rng, n, "scale")
    return times, poses, scales


# --------------------------------------------------------------------------- uniform keys


@pytest.mark.parametrize("rounds", [1, 2, 3])
@pytest.mark.parametrize("scheme", PRIMAL)
def test_uniform_times_stay_uniform_open(rng, scheme, rounds):
    n, h, t0 = 6, 2.5, 10.0
    times, poses, scales = keys(rng, n, h, t0)
    out = refine_keys(times, poses, scales, scheme, rounds)
    assert isinstance(out, RefinedKeys)
    m = (n - 1) * 2**rounds + 1
    np.testing.assert_allclose(out.times, t0 + h / 2**rounds * np.arange(m), rtol=0,
                               atol=1e-12)
    np.testing.assert_allclose(out.poses, subdivide(poses, scheme, rounds), atol=1e-13)
    np.testing.assert_allclose(out.scales, subdivide(scales, scheme, rounds, group="scale"),
                               rtol=1e-13)
    assert out.poses.shape == (m, 4, 4) and out.scales.shape == (m, 3)
    assert not out.monotone_fallback


@pytest.mark.parametrize("scheme", ["chaikin", "dfh"])
def test_dual_times_follow_the_parameters(rng, scheme):
    n, h, t0, rounds = 5, 4.0, -3.0, 2
    times, poses, scales = keys(rng, n, h, t0)
    out = refine_keys(times, poses, scales, scheme, rounds)
    s = o.params(n, scheme, rounds)
    np.testing.assert_allclose(out.times, t0 + h * s, atol=1e-12)
    np.testing.assert_allclose(out.times, t0 + h * subdivide_params(n, scheme, rounds),
                               atol=1e-12)
    assert np.all(np.diff(out.times) > 0)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_open_keeps_first_and_last_key(rng, scheme):
    times = np.array([0.0, 3.0, 4.0, 9.0, 11.0, 20.0])
    poses = o.random_curve(rng, 6, "SE3", max_angle=1.2)
    scales = o.random_curve(rng, 6, "scale")
    out = refine_keys(times, poses, scales, scheme, 3)
    assert out.times[0] == times[0] and out.times[-1] == times[-1]
    np.testing.assert_array_equal(out.poses[0], poses[0])
    np.testing.assert_array_equal(out.poses[-1], poses[-1])
    np.testing.assert_allclose(out.scales[0], scales[0], rtol=1e-15)
    np.testing.assert_allclose(out.scales[-1], scales[-1], rtol=1e-15)
    assert np.all(np.diff(out.times) > 0)
    assert len(out.times) == len(out.poses) == len(out.scales)


def test_times_use_the_linear_rule_on_uneven_keys(rng):
    times = np.array([0.0, 3.0, 4.0, 9.0, 11.0, 20.0])
    poses = o.random_curve(rng, 6)
    scales = np.ones((6, 3))
    out = refine_keys(times, poses, scales, "cubic_bspline", 2)
    np.testing.assert_allclose(out.times, o.linear_mask_subdivide(times, "cubic_bspline", 2),
                               atol=1e-12)
    assert not out.monotone_fallback


def test_scales_1_4_16_under_four_point():
    times = np.array([0.0, 1.0, 2.0])
    poses = np.tile(np.eye(4), (3, 1, 1))
    scales = np.array([[1.0] * 3, [4.0] * 3, [16.0] * 3])
    out = refine_keys(times, poses, scales, "four_point", 1)
    np.testing.assert_allclose(out.scales[:, 0], [1, 2, 4, 8, 16], rtol=1e-14)
    np.testing.assert_allclose(out.scales, np.repeat(out.scales[:, :1], 3, axis=1), rtol=0)
    np.testing.assert_allclose(out.times, [0, 0.5, 1, 1.5, 2], atol=1e-15)
    out = refine_keys(times, poses, scales, "four_point", 2)
    np.testing.assert_allclose(out.scales[:, 1], 2.0 ** (np.arange(9) / 2.0), rtol=1e-13)


# --------------------------------------------------------------------------- closed


@pytest.mark.parametrize("scheme", PRIMAL)
def test_closed_ends_with_closing_key(rng, scheme):
    n, h, t0, rounds = 5, 3.0, 2.0, 2
    times, poses, scales = keys(rng, n, h, t0)
    period = n * h
    out = refine_keys(times, poses, scales, scheme, rounds, closed=True, period=period)
    m = n * 2**rounds
    assert out.poses.shape == (m + 1, 4, 4) and out.scales.shape == (m + 1, 3)
    np.testing.assert_allclose(out.times, t0 + h / 2**rounds * np.arange(m + 1), atol=1e-12)
    assert out.times[-1] == pytest.approx(times[0] + period, abs=1e-12)
    np.testing.assert_allclose(out.poses[-1], out.poses[0], atol=1e-15)
    np.testing.assert_allclose(out.scales[-1], out.scales[0], rtol=1e-15)
    np.testing.assert_allclose(out.poses[:-1], subdivide(poses, scheme, rounds, closed=True),
                               atol=1e-13)
    if o.INTERPOLATORY[scheme]:
        np.testing.assert_allclose(out.poses[-1], poses[0], atol=1e-13)


@pytest.mark.parametrize("scheme", ["chaikin", "dfh"])
def test_closed_dual_ends_one_period_after_its_first_key(rng, scheme):
    n, h, t0, rounds = 5, 3.0, 2.0, 2
    times, poses, scales = keys(rng, n, h, t0)
    out = refine_keys(times, poses, scales, scheme, rounds, closed=True, period=n * h)
    assert len(out.times) == n * 2**rounds + 1
    assert np.all(np.diff(out.times) > 0)
    assert out.times[-1] == pytest.approx(out.times[0] + n * h, abs=1e-12)
    np.testing.assert_allclose(out.poses[-1], out.poses[0], atol=1e-15)


def test_closed_non_uniform_times_are_periodic(rng):
    times = np.array([0.0, 2.0, 3.0, 7.0])
    period = 10.0
    poses = o.random_curve(rng, 4)
    out = refine_keys(times, poses, np.ones((4, 3)), "cubic_bspline", 1, closed=True,
                      period=period)
    # the linear rule on the lifted times t_{k+n} = t_k + period
    lifted = np.concatenate([times - period, times, times + period])
    ref = o.linear_mask_subdivide(lifted, "cubic_bspline", 1)[8:16]
    np.testing.assert_allclose(out.times[:-1], ref, atol=1e-12)
    assert out.times[-1] == pytest.approx(ref[0] + period)


def test_closed_spin_with_differences():
    # a propeller keyed at frames 0, 10, 20 (identical poses), one full turn per key, cyclic
    n, h = 3, 10.0
    poses = np.tile(np.eye(4), (n, 1, 1))
    v = np.array([0.0, 0.0, 2 * PI, 0.0, 0.0, 0.0])
    out = refine_keys(h * np.arange(n), poses, np.ones((n, 3)), "cubic_bspline", 3,
                      closed=True, period=n * h, differences=np.tile(v, (n, 1)))
    ang = 2 * PI * out.times / h
    expected = Rotation.from_rotvec(np.outer(ang, [0, 0, 1.0])).as_matrix()
    np.testing.assert_allclose(out.poses[:, :3, :3], expected, atol=1e-12)


# --------------------------------------------------------------------------- monotone fallback


def uneven_case(rng):
    times = np.array([0.0, 1.0, 2.0, 100.0, 101.0, 102.0])
    poses = o.random_curve(rng, 6)
    return times, poses, np.ones((6, 3))


@pytest.mark.parametrize("scheme", ["four_point", "six_point"])
def test_monotone_fallback_on_very_uneven_keys(rng, scheme):
    times, poses, scales = uneven_case(rng)
    # the plain linear rule really is non-monotone here
    assert np.any(np.diff(o.linear_mask_subdivide(times, scheme, 1)) <= 0)
    out = refine_keys(times, poses, scales, scheme, 2)
    assert out.monotone_fallback is True or out.monotone_fallback == 1
    assert np.all(np.diff(out.times) > 0)
    assert out.times[0] == 0.0 and out.times[-1] == 102.0
    assert len(out.times) == len(out.poses) == (6 - 1) * 4 + 1
    np.testing.assert_array_equal(out.poses[0], poses[0])
    np.testing.assert_array_equal(out.poses[-1], poses[-1])


@pytest.mark.parametrize("scheme", ["four_point", "six_point"])
def test_monotone_fallback_keeps_the_key_times(rng, scheme):
    # an interpolatory scheme reproduces each key pose: it must stay at its key time
    times, poses, scales = uneven_case(rng)
    out = refine_keys(times, poses, scales, scheme, 2)
    np.testing.assert_allclose(out.times[::4], times, atol=1e-12)
    np.testing.assert_allclose(out.poses[::4], poses, atol=1e-13)


# --------------------------------------------------------------------------- frames


@pytest.mark.parametrize("scheme", ["cubic_bspline", "four_point", "dfh"])
def test_frames_placement(rng, scheme):
    times = np.array([1.0, 5.0, 13.0, 25.0])
    poses = o.random_curve(rng, 4, "SE3", max_angle=1.0)
    scales = o.random_curve(rng, 4, "scale")
    out = refine_keys(times, poses, scales, scheme, 2, placement="frames")
    np.testing.assert_allclose(out.times, np.arange(1.0, 26.0), atol=0)
    assert out.poses.shape == (25, 4, 4) and out.scales.shape == (25, 3)
    assert o.is_rigid(out.poses, 1e-12)
    np.testing.assert_array_equal(out.poses[0], poses[0])
    np.testing.assert_array_equal(out.poses[-1], poses[-1])
    # every frame lies on the geodesic between the bracketing refined poses
    ref = refine_keys(times, poses, scales, scheme, 2)
    for f, g in zip(out.times, out.poses, strict=True):
        b = int(np.searchsorted(ref.times, f, side="right"))
        b = min(max(b, 1), len(ref.times) - 1)
        ta, tb = ref.times[b - 1], ref.times[b]
        qa, qb = ref.poses[b - 1], ref.poses[b]
        u = (f - ta) / (tb - ta)
        expected = qa @ exp6(u * log6(np.linalg.inv(qa) @ qb))[0]
        np.testing.assert_allclose(g, expected, atol=1e-11)
    if scheme == "four_point":
        np.testing.assert_allclose(out.poses[(times - 1).astype(int)], poses, atol=1e-12)


def test_frames_placement_non_integer_ends(rng):
    times = np.array([0.5, 4.0, 9.25])
    poses = o.random_curve(rng, 3)
    out = refine_keys(times, poses, np.ones((3, 3)), "cubic_bspline", 2, placement="frames")
    # every whole frame from the first key to the last, and nothing else except (possibly)
    # the end keys themselves
    whole = out.times[out.times == np.round(out.times)]
    np.testing.assert_array_equal(whole, np.arange(1.0, 10.0))
    others = out.times[out.times != np.round(out.times)]
    assert set(others.tolist()) <= {0.5, 9.25}
    assert np.all(np.diff(out.times) > 0)
    assert out.times[0] >= times[0] and out.times[-1] <= times[-1]


@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("group", ["SE3", "SO3xR3"])
def test_frames_placement_keeps_spins_faster_than_half_a_turn_a_frame(closed, group):
    """Keys two frames apart that turn 420 degrees each (six of them close a loop of seven
    turns): every frame turns about 210 degrees, and the frames' differences say so (their
    principal logarithms would read 150 back)."""
    G = get_group(group)
    m, step = 6, np.radians(420.0)
    V = np.zeros((m if closed else m - 1, 6))
    V[:, 2], V[:, 1], V[:, 3] = step, 0.05, 0.3
    C = [np.eye(4)]
    for v in V[: m - 1]:
        C.append(G.compose(C[-1], G.exp(v)))
    if closed:  # the closing step back to the start: the same turn (about z)
        V[-1] = G.log_near(G.compose(G.inverse(C[-1]), C[0]), V[0])
        assert abs(V[-1, 2] - step) < 0.2
    times = 2.0 * np.arange(m)
    out = refine_keys(times, np.array(C), np.ones((m, 3)), "four_point", 3, group, closed,
                      period=2.0 * m if closed else None, differences=V, placement="frames")
    W = out.differences
    assert W is not None and len(W) == len(out.times) - 1
    # every step carries one frame to the next ...
    rel = G.compose(G.inverse(out.poses[:-1]), out.poses[1:])
    np.testing.assert_allclose(G.exp(W), rel, atol=1e-10)
    # ... turning the way of the keys, about 210 degrees a frame, not 150 back
    turn = W[:, 2]
    assert np.all(turn > np.radians(160)) and np.all(turn < np.radians(260))
    # and over all the frames as far as the keys: (m - 1) or, closed, m steps of 420
    np.testing.assert_allclose(turn.sum(), V[:, 2].sum(), rtol=0.02)


@pytest.mark.parametrize("scheme", ["cubic_bspline", "four_point"])
def test_frames_placement_also_at_times_between_frames(rng, scheme):
    """``also_at`` adds the times between whole frames inside the span, on the refined
    motion's geodesics; whole frames, times outside and the end keys stay as they were."""
    times = np.array([1.0, 5.0, 13.0, 25.0])
    poses = o.random_curve(rng, 4, "SE3", max_angle=1.0)
    scales = o.random_curve(rng, 4, "scale")
    plain = refine_keys(times, poses, scales, scheme, 2, placement="frames")
    extra = [2.5, 7.25, 7.25, 9.0, 9.0000000001, 0.5, 24.75, 30.5, np.nan]
    out = refine_keys(times, poses, scales, scheme, 2, placement="frames", also_at=extra)
    want = np.union1d(np.arange(1.0, 26.0), [2.5, 7.25, 24.75])
    np.testing.assert_array_equal(out.times, want)
    whole = np.isin(out.times, plain.times)
    np.testing.assert_allclose(out.poses[whole], plain.poses, atol=1e-13)
    np.testing.assert_allclose(out.scales[whole], plain.scales, atol=1e-13)
    ref = refine_keys(times, poses, scales, scheme, 2)
    between = out.times[~whole]
    np.testing.assert_allclose(out.poses[~whole], resample(ref.times, ref.poses, between),
                               atol=1e-11)
    # the steps still carry each key to the next
    rel = SE3.compose(SE3.inverse(out.poses[:-1]), out.poses[1:])
    np.testing.assert_allclose(SE3.exp(out.differences), rel, atol=1e-10)


def test_frames_placement_also_at_a_closed_motion_takes_them_into_its_period(rng):
    m = 5
    times = 4.0 * np.arange(m)   # period 20 from frame 0
    poses = o.random_curve(rng, m, "SE3", max_angle=0.8)
    scales = np.ones((m, 3))
    plain = refine_keys(times, poses, scales, "cubic_bspline", 3, closed=True, period=20.0,
                        placement="frames")
    out = refine_keys(times, poses, scales, "cubic_bspline", 3, closed=True, period=20.0,
                      placement="frames", also_at=[3.5, 23.5, 41.25, -0.5])
    np.testing.assert_array_equal(out.times, np.union1d(plain.times, [3.5, 19.5, 1.25]))
    ref = refine_keys(times, poses, scales, "cubic_bspline", 3, closed=True, period=20.0)
    at = np.isin(out.times, [1.25, 3.5, 19.5])
    np.testing.assert_allclose(out.poses[at], resample(ref.times, ref.poses, [1.25, 3.5, 19.5]),
                               atol=1e-11)
    np.testing.assert_allclose(out.poses[-1], out.poses[0], atol=0)   # the closing key


@pytest.mark.parametrize("closed", [False, True])
def test_also_at_a_rounding_from_a_whole_frame_takes_its_place(rng, closed):
    """A capture at 120 keys a second in a 24 fps scene keys 1.99996, not 2: that time is
    keyed, and the whole frame a rounding from it is left out (no doubled keys), except
    the first frame and a cycle's closing key."""
    m = 5
    times = 4.0 * np.arange(m) + 1.0
    poses = o.random_curve(rng, m, "SE3", max_angle=0.8)
    kw = dict(closed=closed, period=20.0 if closed else None, placement="frames")
    off = [1.004, 5.99996, 9.5, 12.995]
    out = refine_keys(times, poses, np.ones((m, 3)), "cubic_bspline", 3, also_at=off, **kw)
    ends = [1.0, 21.0] if closed else [1.0, 17.0]
    want = np.union1d(np.setdiff1d(np.arange(ends[0], ends[1] + 0.5), [6.0, 13.0]), off)
    np.testing.assert_array_equal(out.times, want)
    assert np.diff(out.times).min() > 0.004 - 1e-12
    ref = refine_keys(times, poses, np.ones((m, 3)), "cubic_bspline", 3, closed=closed,
                      period=20.0 if closed else None)
    at = np.isin(out.times, off)
    np.testing.assert_allclose(out.poses[at], resample(ref.times, ref.poses, off), atol=1e-11)


def test_also_at_needs_frames_placement(rng):
    times, poses, scales = keys(rng, 4)
    with pytest.raises(ValueError, match="placement='frames'"):
        refine_keys(times, poses, scales, "cubic_bspline", 2, also_at=[11.5])


def test_resampled_differences_within_one_step_are_its_part():
    """Two new times on one geodesic: the difference is the step's own part, on its
    branch."""
    P = np.stack([np.eye(4), SE3.exp(np.array([0, 0, 3 * PI, 1.0, 0, 0]))])
    V = np.array([[0, 0, 3 * PI, 1.0, 0, 0]])
    q = np.array([0.0, 0.25, 0.5, 1.0])
    R = resample([0.0, 1.0], P, q, "SE3", differences=V)
    W = resampled_differences([0.0, 1.0], P, q, R, "SE3", differences=V)
    np.testing.assert_allclose(W, np.diff(q)[:, None] * V, atol=1e-12)
    # without the differences: the principal logarithm (3 pi is read as pi)
    R0 = resample([0.0, 1.0], P, q, "SE3")
    W0 = resampled_differences([0.0, 1.0], P, q, R0, "SE3")
    assert np.all(np.abs(W0[:, 2]) <= PI + 1e-12)


# --------------------------------------------------------------------------- bad input


def test_refine_keys_bad_input(rng):
    times, poses, scales = keys(rng, 5)
    with pytest.raises(ValueError, match="(?i)time|length|match|shape"):
        refine_keys(times[:4], poses, scales, "cubic_bspline", 1)
    with pytest.raises(ValueError, match="(?i)scale|shape"):
        refine_keys(times, poses, scales[:3], "cubic_bspline", 1)
    with pytest.raises(ValueError, match="(?i)increas|monoton|order|time"):
        refine_keys(times[::-1].copy(), poses, scales, "cubic_bspline", 1)
    bad = times.copy()
    bad[2] = bad[1]
    with pytest.raises(ValueError, match="(?i)increas|monoton|order|time|distinct"):
        refine_keys(bad, poses, scales, "cubic_bspline", 1)
    bad = times.copy()
    bad[0] = np.nan
    with pytest.raises(ValueError, match="(?i)nan|finite|time"):
        refine_keys(bad, poses, scales, "cubic_bspline", 1)
    neg = scales.copy()
    neg[1, 1] = -1.0
    with pytest.raises(ValueError, match="(?i)positive|scale"):
        refine_keys(times, poses, neg, "cubic_bspline", 1)
    with pytest.raises(ValueError, match="(?i)period"):
        refine_keys(times, poses, scales, "cubic_bspline", 1, closed=True)
    with pytest.raises(ValueError, match="(?i)period"):
        refine_keys(times, poses, scales, "cubic_bspline", 1, closed=True,
                    period=times[-1] - times[0])
    with pytest.raises(ValueError, match="(?i)placement"):
        refine_keys(times, poses, scales, "cubic_bspline", 1, placement="anywhere")
    with pytest.raises(ValueError, match="(?i)round"):
        refine_keys(times, poses, scales, "cubic_bspline", -1)


# --------------------------------------------------------------------------- resample, path


def test_resample_is_geodesic_interpolation(rng):
    p0 = o.random_pose(rng)
    v = np.array([0.15, -0.25, 0.4, 1.0, 2.0, -1.0])  # 4 |omega| < pi: principal logs
    times = np.array([0.0, 2.0, 3.0, 7.0])
    # poses on a geodesic at parameters equal to the times
    p = p0 @ exp6(np.outer(times, v))
    new_times = np.array([0.0, 0.5, 1.0, 2.0, 2.75, 5.0, 7.0])
    got = resample(times, p, new_times)
    np.testing.assert_allclose(got, p0 @ exp6(np.outer(new_times, v)), atol=1e-12)
    # between general keys: the geodesic between the neighbours
    q = o.random_curve(rng, 4, "SE3", max_angle=1.0)
    got = resample(times, q, np.array([1.0, 3.0, 6.0]))
    np.testing.assert_allclose(got[1], q[2], atol=1e-13)
    exp_a = q[0] @ exp6(0.5 * log6(np.linalg.inv(q[0]) @ q[1]))[0]
    exp_b = q[2] @ exp6(0.75 * log6(np.linalg.inv(q[2]) @ q[3]))[0]
    np.testing.assert_allclose(got[0], exp_a, atol=1e-12)
    np.testing.assert_allclose(got[2], exp_b, atol=1e-12)


def test_resample_with_spin_differences():
    times = np.array([0.0, 10.0])
    p = np.tile(np.eye(4), (2, 1, 1))
    v = np.array([[0.0, 0.0, 4 * PI, 0.0, 0.0, 0.0]])
    got = resample(times, p, np.array([2.5, 5.0, 6.0]), differences=v)
    expected = Rotation.from_rotvec(np.outer([PI, 2 * PI, 2.4 * PI], [0, 0, 1])).as_matrix()
    np.testing.assert_allclose(got[:, :3, :3], expected, atol=1e-12)


def test_path_differences_follow_the_sampled_spin():
    # segment 0: a full turn about z, sampled at 8 points; segment 1: a plain small step
    k0 = np.tile(np.eye(4), (8, 1, 1))
    k0[:, :3, :3] = Rotation.from_rotvec(np.outer(np.linspace(0, 2 * PI, 8), [0, 0, 1]))\
        .as_matrix()
    k0[-1, :3, :3] = np.eye(3)
    step = np.array([0.1, 0.2, -0.1, 0.3, 0.0, 0.2])
    k1 = exp6(np.outer(np.linspace(0, 1, 8), step))
    v = path_differences(np.stack([k0, k1]))
    assert v.shape == (2, 6)
    np.testing.assert_allclose(v[0], [0, 0, 2 * PI, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(v[1], step, atol=1e-12)
    # three and a half turns
    ang = np.linspace(0, 7 * PI, 30)
    k = np.tile(np.eye(4), (30, 1, 1))
    k[:, :3, :3] = Rotation.from_rotvec(np.outer(ang, [1.0, 0, 0])).as_matrix()
    v = path_differences(k[None])
    np.testing.assert_allclose(v[0, :3], [7 * PI, 0, 0], atol=1e-10)


# --------------------------------------------------------------------------- batches
@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("scheme", ["cubic_bspline", "dfh", "four_point"])
def test_refine_many_equals_one_sequence_at_a_time(scheme, closed):
    rng = np.random.default_rng(7)
    B, n = 5, 6
    P = SE3.exp(rng.normal(size=(B, n, 6)) * 0.4)
    t = np.cumsum(rng.uniform(1, 3, size=(B, n)), axis=1)
    S = np.exp(rng.normal(size=(B, n, 3)) * 0.2)
    period = t[:, -1] - t[:, 0] + 2.0
    many = refine_many(t, P, S, scheme, 2, closed=closed, period=period if closed else None)
    for b in range(B):
        one = refine_keys(t[b], P[b], S[b], scheme, 2, closed=closed,
                          period=period[b] if closed else None)
        np.testing.assert_allclose(many[b].times, one.times, atol=1e-12)
        np.testing.assert_allclose(many[b].poses, one.poses, atol=1e-12)
        np.testing.assert_allclose(many[b].scales, one.scales, atol=1e-12)
        assert many[b].monotone_fallback == one.monotone_fallback


def test_refine_many_names_the_bad_sequence():
    P = np.tile(np.eye(4), (3, 4, 1, 1))
    t = np.tile(np.arange(4.0), (3, 1))
    S = np.ones((3, 4, 3))
    S[2, 1, 0] = -1.0
    with pytest.raises(KeysError, match="scales must be positive") as info:
        refine_many(t, P, S, "cubic_bspline", 1)
    assert info.value.index == 2
    t[1, 2] = t[1, 1]
    with pytest.raises(KeysError, match="increase") as info:
        refine_many(t, P, np.ones((3, 4, 3)), "cubic_bspline", 1)
    assert info.value.index == 1


# --------------------------------------------------------------------------- KeysError
def _batch(B=3, n=5, seed=3):
    rng = np.random.default_rng(seed)
    P = SE3.exp(rng.normal(size=(B, n, 6)) * 0.3)
    t = np.cumsum(rng.uniform(1, 2, size=(B, n)), axis=1)
    S = np.exp(rng.normal(size=(B, n, 3)) * 0.1)
    return t, P, S


def _keys_error(*args, **kw):
    with pytest.raises(KeysError) as info:
        refine_many(*args, **kw)
    err = info.value
    assert isinstance(err, ValueError)
    assert err.reason in KeysError.REASONS
    assert str(err) == (err.message if err.index is None
                        else f"sequence {err.index}: {err.message}")
    assert not err.message.startswith("sequence")
    return err


def test_keys_error_names_sequence_reason_and_message():
    t, P, S = _batch()
    bad_t = t.copy()
    bad_t[1, 3] = bad_t[1, 2]
    err = _keys_error(bad_t, P, S, "cubic_bspline", 1)
    assert (err.index, err.reason) == (1, "times_not_increasing")
    assert "times[3]" in err.message

    bad_p = P.copy()
    bad_p[2, 4, :3, :3] *= 1.1  # not orthonormal
    err = _keys_error(t, bad_p, S, "cubic_bspline", 1)
    assert (err.index, err.reason) == (2, "poses")
    assert "not rigid" in err.message

    bad_s = S.copy()
    bad_s[1, 0, 2] = 0.0
    err = _keys_error(t, P, bad_s, "cubic_bspline", 1)
    assert (err.index, err.reason) == (1, "scales")
    assert "positive" in err.message

    # the first sequence at fault wins, whatever is wrong with it
    err = _keys_error(t, bad_p, bad_s, "cubic_bspline", 1)
    assert (err.index, err.reason) == (1, "scales")

    period = t[:, -1] - t[:, 0] + 1.0
    period[2] = t[2, -1] - t[2, 0]  # not longer than the keys span
    err = _keys_error(t, P, S, "cubic_bspline", 1, closed=True, period=period)
    assert (err.index, err.reason) == (2, "period")


def test_keys_error_for_the_whole_batch_has_no_index():
    t, P, S = _batch()
    err = _keys_error(t[:, :1], P[:, :1], S[:, :1], "cubic_bspline", 1)
    assert (err.index, err.reason) == (None, "too_few_keys")
    err = _keys_error(t, P[:, :4], S, "cubic_bspline", 1)
    assert (err.index, err.reason) == (None, "shape")
    err = _keys_error(t, P, S, "cubic_bspline", 1, differences=np.zeros((3, 3, 6)))
    assert (err.index, err.reason) == (None, "shape")


def test_keys_error_for_given_differences_names_the_sequence_and_step():
    t, P, S = _batch()
    V = SE3.log(SE3.compose(SE3.inverse(P[:, :-1]), P[:, 1:]))
    good = refine_many(t, P, S, "cubic_bspline", 1, differences=V)
    np.testing.assert_allclose(good[1].poses, refine_keys(t[1], P[1], S[1], "cubic_bspline",
                                                          1).poses, atol=1e-12)
    wrong = V.copy()
    wrong[2, 3, 4] += 0.5
    err = _keys_error(t, P, S, "cubic_bspline", 1, differences=wrong)
    assert (err.index, err.reason) == (2, "differences")
    assert err.message.startswith("differences[3] does not carry pose 3 to pose 4")
    wrong = V.copy()
    wrong[1, 0, 0] = np.nan
    wrong[2, 3, 4] += 0.5
    err = _keys_error(t, P, S, "cubic_bspline", 1, differences=wrong)
    assert (err.index, err.reason) == (1, "differences")
    assert "NaN" in err.message


def test_refine_keys_raises_the_message_without_a_sequence():
    t, P, S = _batch(B=1)
    bad = t[0].copy()
    bad[2] = bad[1] - 1.0
    with pytest.raises(KeysError) as info:
        refine_keys(bad, P[0], S[0], "cubic_bspline", 1)
    err = info.value
    assert (err.index, err.reason) == (None, "times_not_increasing")
    assert str(err) == err.message
    assert err.message.startswith("key times must increase: times[2]")


def test_subdivide_names_the_step_that_given_differences_get_wrong():
    t, P, S = _batch(B=1)
    V = SE3.log(SE3.compose(SE3.inverse(P[0, :-1]), P[0, 1:]))
    V[2, 1] += 0.25
    with pytest.raises(ValueError, match=r"differences\[2\] does not carry point 2 to point 3"):
        subdivide(P[0], "cubic_bspline", 1, differences=V)
    closed = SE3.log(SE3.compose(SE3.inverse(P[0]), np.roll(P[0], -1, axis=0)))
    closed[4, 0] += 0.25  # the closing step
    with pytest.raises(ValueError, match=r"differences\[4\] does not carry point 4 to point 0"):
        subdivide(P[0], "cubic_bspline", 1, closed=True, differences=closed)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_closed_times_follow_the_shared_linear_oracle(rng, scheme):
    # oracles.linear_times (the Blender tests' reference for key times) against the mask
    # rule on lifted times, and the core's refined times against both.
    times = np.array([0.0, 2.0, 3.0, 7.0, 8.5])
    period = 11.0
    ref = o.linear_times(times, scheme, 2, closed=True, period=period)
    lifted = np.concatenate([times + k * period for k in range(-3, 4)])
    mask = o.linear_mask_subdivide(lifted, scheme, 2)
    start = int(np.argmin(np.abs(mask - ref[0])))
    np.testing.assert_allclose(ref, mask[start: start + len(ref)], atol=1e-12)
    out = refine_keys(times, o.random_curve(rng, 5), np.ones((5, 3)), scheme, 2, closed=True,
                      period=period)
    assert not out.monotone_fallback
    np.testing.assert_allclose(out.times[:-1], ref, atol=1e-12)
