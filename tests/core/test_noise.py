"""noise_level and fit_controls(above_noise=True): the jitter of captured motion."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.stats import chi
from test_fit import (  # shared motions and measures
    TOL,
    H,
    bounce,
    camera,
    controls,
    dense_of,
    pose_errors,
    rigid,
)

from liesub_addon.core import Noise, find_impacts, fit_controls, noise_level, refine_keys
from liesub_addon.core.groups import get_group
from liesub_addon.core.noise import MIN_FRAMES, chi3_quantile
from liesub_addon.core.schemes import get_scheme, scheme_names


def jitter(rng, P, mm, deg):
    """``P`` with white noise: ``mm`` millimetres per axis of translation, ``deg`` degrees
    per axis of rotation (right perturbations)."""
    Q = P.copy()
    Q[:, :3, 3] += rng.normal(0.0, mm * 1e-3, (len(P), 3))
    turn = Rotation.from_rotvec(rng.normal(0.0, np.radians(deg), (len(P), 3))).as_matrix()
    Q[:, :3, :3] = np.matmul(P[:, :3, :3], turn)
    return Q


SPIN = np.radians(200.0)  # a frame


def spinning(n=400, step=SPIN, own_axis=True):
    """A prop turning 200 degrees a frame about its own axis as it wobbles (``own_axis``;
    else about the world's z axis), with its spin-aware differences (the principal
    logarithm would read every step the short way back)."""
    t = np.arange(n, dtype=np.float64)
    wob = Rotation.from_rotvec(np.stack([0.2 * np.sin(t / 60), 0 * t, 0 * t], axis=1))
    spin = Rotation.from_rotvec(np.outer(step * t, [0.0, 0.0, 1.0]))
    R = (wob * spin if own_axis else spin * wob).as_matrix()
    P = rigid(R, np.stack([0.01 * t, np.sin(t / 50), 0 * t], axis=1))
    G = get_group("SO3xR3")
    rel = G.compose(G.inverse(P[:-1]), P[1:])
    V = G.log(rel)
    # the branch of each step: the one near the spin
    V[:, :3] = get_group("SO3").log_near(rel[:, :3, :3], np.tile([0.0, 0.0, step], (n - 1, 1)))
    return t, P, V


# ----------------------------------------------------------------------------- quantile
@pytest.mark.parametrize("p", [0.5, 0.1, 1e-3, 4e-5, 1e-9])
def test_chi3_quantile_matches_scipy(p):
    assert chi3_quantile(p) == pytest.approx(chi(3).isf(p), rel=1e-12)


@pytest.mark.parametrize("p", [0.0, 1.0, -0.1, 2.0])
def test_chi3_quantile_refuses_probabilities_outside_0_1(p):
    with pytest.raises(ValueError, match="strictly between 0 and 1"):
        chi3_quantile(p)


# ----------------------------------------------------------------------------- measure
# "The value" of a jitter: the standard deviation per axis of the normal law it is drawn
# from (``jitter``'s ``mm`` and ``deg``), which the noise's ``translation`` and
# ``rotation`` estimate (the root mean square over the axes of the per-axis estimates).
SEEDS = 16
LEVELS = [(0.1, 0.05), (0.5, 0.2), (2.0, 0.5), (5.0, 1.0)]


def refined(group, scheme="four_point", m=40, seed=0):
    """The exact refinement (3 rounds, a frame per refined pose) of ``m`` random controls,
    coarse steps of about 1.7 m and 25 degrees: sharp at every coarse pose."""
    C, V = controls(np.random.default_rng(1000 + seed), m, group, False, False)
    return dense_of(H * np.arange(m), C, V, scheme, group, False)


def turn(sharp, n=240):
    """Driving at 0.1 a frame, a turn of 90 degrees over 2 frames (``sharp``) or 60."""
    t = np.arange(n, dtype=np.float64)
    yaw = np.clip((t - 100) * (np.pi / 2) / (2.0 if sharp else 60.0), 0, np.pi / 2)
    d = 0.1 * np.stack([np.cos(yaw), np.sin(yaw), 0 * t], axis=1)
    p = np.concatenate([[np.zeros(3)], np.cumsum(d[:-1], axis=0)])
    return t, rigid(Rotation.from_euler("z", yaw[:, None]).as_matrix(), p)


JITTERED = {  # motion of a seed, group measured in
    "smooth camera": (lambda s: camera(400), "SE3"),
    "smooth turn": (lambda s: turn(False), "SE3"),
    "sharp turn": (lambda s: turn(True), "SE3"),
    "bounces": (lambda s: bounce(), "SE3"),
    "four-point SE3": (lambda s: refined("SE3", seed=s), "SE3"),
    "four-point SO3xR3": (lambda s: refined("SO3xR3", seed=s), "SO3xR3"),
    "six-point SE3": (lambda s: refined("SE3", "six_point", seed=s), "SE3"),
}


@pytest.mark.parametrize("mm,deg", LEVELS)
@pytest.mark.parametrize("motion", list(JITTERED))
def test_noise_level_recovers_white_noise(motion, mm, deg):
    """Each seed within 30 % of the value; the mean over the seeds within 4 % (the
    measure's own bias: a few residuals' finite-sample bias, the SE(3) rule's rotation
    errors) plus three standard errors of the mean (the seeds' spread over sqrt(SEEDS),
    1 to 2 %) of it: a bias of 10 % fails."""
    make, group = JITTERED[motion]
    read_t, read_r = [], []
    for seed in range(SEEDS):
        t, P = make(seed)
        noise = noise_level(t, jitter(np.random.default_rng(seed), P, mm, deg), group,
                            tolerance=TOL)
        read_t.append(noise.translation * 1e3 / mm)
        read_r.append(np.degrees(noise.rotation) / deg)
        assert noise.worst == pytest.approx((chi(3).isf(1.0 / len(t)) * noise.translation,
                                             chi(3).isf(1.0 / len(t)) * noise.rotation))
    for read in (read_t, read_r):
        assert all(0.7 < x < 1.3 for x in read), read
        band = max(3 * np.std(read) / np.sqrt(SEEDS), 0.01)
        assert abs(np.mean(read) - 1.0) < band + 0.04, (np.mean(read), band)
        assert band < 0.06  # (so that a bias of 10 % cannot pass)


@pytest.mark.parametrize("scheme", [*(n for n in scheme_names() if n != "bspline"),
                                    get_scheme("bspline", degree=5)])
@pytest.mark.parametrize("group", ["SE3", "SO3xR3"])
@pytest.mark.parametrize("closed", [False, True])
def test_exact_refinements_of_random_poses_read_no_noise(scheme, group, closed):
    """Sharp but exact: 8 random poses refined by every shipped scheme (3 rounds, a frame
    per refined pose), read in either group. The differences alone read them as 0.3 to
    1.5 mm and 0.017 degrees of noise (four-point)."""
    for seed in range(3):
        C, V = controls(np.random.default_rng(seed), 8, group, closed, False)
        t, D = dense_of(H * np.arange(8), C, V, scheme, group, closed)
        for read_in in ("SE3", "SO3xR3"):
            noise = noise_level(t, D, read_in)
            assert noise.translation <= 0.05e-3 and noise.rotation <= np.radians(0.01), (
                seed, read_in, noise)
            assert noise_level(t, D, read_in, tolerance=TOL).worst_translation <= 0.2e-3


@pytest.mark.parametrize("group", ["SE3", "SO3xR3"])
def test_the_fit_above_the_noise_holds_the_asked_tolerance_on_an_exact_refinement(group):
    """The four-point refinement (3 rounds) of 8 random poses, fitted at the defaults above
    the noise: the tolerance is not raised, and the controls' refinement (made again here,
    not the fit's own) plays within it of every key."""
    C, V = controls(np.random.default_rng(0), 8, group, False, False)
    t, D = dense_of(H * np.arange(8), C, V, "four_point", group, False)
    fit = fit_controls(t, D, group=group, above_noise=True)
    assert fit.asked == pytest.approx(TOL) and fit.tolerance == pytest.approx(TOL, rel=0.05)
    played = np.concatenate([
        refine_keys(p.times, p.poses, np.ones((len(p.times), 3)), "cubic_bspline", 3, group,
                    differences=p.differences, placement="frames").poses[: (
                        None if k == len(fit.pieces) - 1 else -1)]
        for k, p in enumerate(fit.pieces)])
    assert len(played) == len(t)
    dist, ang = pose_errors(played, D)
    assert dist.max() <= TOL[0] * (1 + 1e-6) and ang.max() <= TOL[1] * (1 + 1e-6)


def test_a_raised_tolerance_keeps_the_one_asked_for(rng):
    t, P = camera(300)
    fit = fit_controls(t, jitter(rng, P, 0.5, 0.2), "four_point", group="SO3xR3",
                       tolerance=TOL, ends="extrapolate", above_noise=True)
    assert fit.asked == TOL
    assert fit.tolerance[0] > 2.5 * TOL[0] and fit.tolerance[1] > 1.5 * TOL[1]


def test_clean_motion_measures_next_to_no_noise():
    for t, P in (camera(1000), bounce()):
        noise = noise_level(t, P)
        assert noise.worst_translation < 0.01 * TOL[0]
        assert noise.worst_rotation < 0.01 * TOL[1]


def test_the_worst_is_what_the_noise_reaches_about_once(rng):
    """On pure noise the largest error of the frames lies near the worst."""
    t = np.arange(5000, dtype=np.float64)
    P = np.tile(np.eye(4), (len(t), 1, 1))
    Q = jitter(rng, P, 1.0, 0.3)
    noise = noise_level(t, Q)
    dist, ang = pose_errors(Q, P)
    assert 0.75 < dist.max() / noise.worst_translation < 1.35
    assert 0.75 < ang.max() / noise.worst_rotation < 1.35


def test_impacts_do_not_count_as_noise(rng):
    """A bouncing body's velocity jumps are a few frames: the median does not see them."""
    t, P = bounce()
    clean, noisy = noise_level(t, P), noise_level(t, jitter(rng, P, 0.3, 0.1))
    assert clean.worst_translation < 0.02 * TOL[0]
    assert noisy.translation * 1e3 == pytest.approx(0.3, rel=0.2)


def test_many_contacts_among_few_frames_are_left_out_with_a_tolerance():
    """A body bouncing every third frame over 60 frames: most differences span a contact,
    so the median reads the contacts as noise; given the tolerance, the contacts that stand
    out of it are left out and the jitter is what is measured, as the fit measures it."""
    t, P = bounce(n=60, contacts=tuple(range(6, 57, 3)))
    kw = dict(scheme="four_point", rounds=3, group="SO3xR3", tolerance=TOL,
              ends="extrapolate", above_noise=True)
    plain, left_out = [], []
    for seed in range(6):
        Q = jitter(np.random.default_rng(seed), P, 0.3, 0.1)
        plain.append(noise_level(t, Q).translation * 1e3)
        noise = noise_level(t, Q, tolerance=TOL)
        left_out.append(noise.translation * 1e3)
        assert fit_controls(t, Q, **kw).noise == noise
    # (the median alone would read the contacts as about 0.5 mm of noise: the measure
    # leaves out the residuals far from the rest, and then the contacts' own)
    for read in (plain, left_out):
        assert all(0.7 * 0.3 < x < 1.3 * 0.3 for x in read)
    assert np.mean(left_out) == pytest.approx(0.3, abs=3 * np.std(left_out) / np.sqrt(6))
    # clean, the same motion reads next to no noise either way
    assert noise_level(t, P, tolerance=TOL).worst_translation < 0.02 * TOL[0]


def test_contacts_that_leave_too_few_differences_are_measured_with():
    """Sixteen frames, a contact every fourth: left out, the contacts would leave fewer
    differences than tell a noise, so the noise is measured with them (not as zero)."""
    t, P = bounce(n=16, contacts=(4, 8, 12), g=0.05)
    Q = jitter(np.random.default_rng(0), P, 0.05, 0.02)
    assert find_impacts(t, Q, tolerance=TOL).tolist() == [4, 8, 12]
    noise = noise_level(t, Q, tolerance=TOL)
    assert noise == noise_level(t, Q) and noise.translation > 0


def test_noise_near_the_tolerance_is_not_left_out_as_contacts(rng):
    """Jitter near the tolerance makes velocity jumps that the tolerance sees on many
    frames (held to it, the fit splits at them); they do not stand out of the noise, so
    they stay in the measure."""
    t, P = camera(400)
    Q = jitter(rng, P, 0.8, 0.3)
    assert find_impacts(t, Q, tolerance=TOL).size > 10
    assert noise_level(t, Q, tolerance=TOL) == noise_level(t, Q)


def test_uneven_frame_times(rng):
    t = np.arange(1000.0) + rng.uniform(-0.3, 0.3, 1000)  # sub-frame capture times
    u = t / 999.0
    R = Rotation.from_euler("xyz", np.stack([0.3 * np.sin(2 * np.pi * u), 0 * u,
                                             1.6 * np.pi * u], axis=1)).as_matrix()
    P = rigid(R, np.stack([4 * np.sin(2 * np.pi * u), 3 * np.cos(2 * np.pi * u), u], axis=1))
    assert noise_level(t, P).worst_translation < 0.01 * TOL[0]
    noise = noise_level(t, jitter(rng, P, 0.5, 0.2))
    assert noise.translation * 1e3 == pytest.approx(0.5, rel=0.15)


@pytest.mark.parametrize("own_axis", [True, False])
def test_fast_spins_about_the_own_or_the_world_axis(rng, own_axis):
    """A fast spin turns the rest of the motion every frame, as the world sees it (own
    axis) or as the body does (world axis): neither is noise."""
    t, P, V = spinning(own_axis=own_axis)
    # (the axis drifts by 3.5 radians a frame times its tilt: a little curvature remains)
    assert noise_level(t, P, "SO3xR3", differences=V).worst_rotation < 0.02 * TOL[1]
    Q = jitter(rng, P, 0.4, 0.15)
    G = get_group("SO3xR3")
    VQ = G.log(G.compose(G.inverse(Q[:-1]), Q[1:]))
    VQ[:, :3] = get_group("SO3").log_near(
        G.compose(G.inverse(Q[:-1]), Q[1:])[:, :3, :3], V[:, :3])
    noise = noise_level(t, Q, "SO3xR3", differences=VQ)
    # a step of 200 degrees turns one frame's noise against the next one's: the noise
    # across the spin axis partly cancels in the steps' differences, measured a little low
    assert 0.7 * 0.15 < np.degrees(noise.rotation) < 1.1 * 0.15
    assert noise.translation * 1e3 == pytest.approx(0.4, rel=0.15)


def test_too_few_frames_tell_no_noise(rng):
    t, P = camera(MIN_FRAMES - 1)
    assert noise_level(t, jitter(rng, P, 5.0, 2.0)) == Noise(0.0, 0.0, 0.0, 0.0,
                                                             MIN_FRAMES - 1)
    t, P = camera(MIN_FRAMES)
    assert noise_level(t, jitter(rng, P, 5.0, 2.0)).translation > 0


def test_noise_level_checks_its_input():
    t, P = camera(20)
    P[5, 0, 3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        noise_level(t, P)
    with pytest.raises(ValueError, match="increase"):
        noise_level(t[::-1], camera(20)[1])


# ----------------------------------------------------------------------------- fitting
def test_above_noise_fits_the_motion_not_its_noise(rng):
    t, P = camera(300)
    Q = jitter(rng, P, 0.3, 0.1)
    kw = dict(scheme="four_point", rounds=3, group="SO3xR3", tolerance=TOL,
              ends="extrapolate", overhang=1)
    clean = fit_controls(t, P, **kw)
    plain = fit_controls(t, Q, **kw)
    above = fit_controls(t, Q, **kw, above_noise=True)
    assert plain.tolerance == TOL and above.noise == plain.noise
    assert above.tolerance == pytest.approx((TOL[0] + above.noise.worst_translation,
                                             TOL[1] + above.noise.worst_rotation))
    assert above.met and plain.met
    assert np.all(above.errors_translation <= above.tolerance[0])
    assert np.all(above.errors_rotation <= above.tolerance[1])
    # the noise alone would take a control every few frames; above it, about the clean count
    assert plain.count > 2 * above.count
    assert above.count <= clean.count + 2
    # and the fitted motion stays near the motion under the noise
    dist, ang = pose_errors(above.refined, P)
    assert dist.max() < above.tolerance[0] and ang.max() < above.tolerance[1]


def test_a_noise_given_is_counted_instead_of_the_one_measured(rng):
    """``noise=``: the noise of other poses (the dense keys a target was made from)."""
    t, P = camera(300)
    measured = noise_level(t, jitter(rng, P, 0.3, 0.1), "SO3xR3")
    kw = dict(scheme="four_point", rounds=3, group="SO3xR3", tolerance=TOL,
              ends="extrapolate", overhang=1)
    given = fit_controls(t, P, **kw, above_noise=True, noise=measured)
    assert given.noise == measured
    assert given.tolerance == pytest.approx((TOL[0] + measured.worst_translation,
                                             TOL[1] + measured.worst_rotation))
    own = fit_controls(t, P, **kw, above_noise=True)
    assert own.noise.translation < 1e-3 * measured.translation
    assert given.count < own.count                 # the larger tolerance takes fewer
    with pytest.raises(TypeError, match="noise must be a Noise"):
        fit_controls(t, P, **kw, noise=(0.1, 0.1))


def test_above_noise_changes_nothing_on_clean_motion():
    for (t, P), kw in ((camera(300), dict(scheme="cubic_bspline", overhang=1)),
                       (bounce(), dict(scheme="four_point", ends="extrapolate"))):
        a = fit_controls(t, P, group="SO3xR3", tolerance=TOL, **kw)
        b = fit_controls(t, P, group="SO3xR3", tolerance=TOL, above_noise=True, **kw)
        assert a.count == b.count
        np.testing.assert_array_equal(a.splits, b.splits)
        np.testing.assert_allclose(a.poses, b.poses, atol=1e-6)


@pytest.mark.parametrize("seed", range(3))
def test_impacts_stand_out_of_the_noise(seed):
    """Noise near the tolerance makes velocity jumps of its own at some frames; above the
    noise only the contacts are impacts."""
    rng = np.random.default_rng(seed)
    kw = dict(scheme="four_point", rounds=3, group="SO3xR3", tolerance=TOL,
              ends="extrapolate", above_noise=True)
    t, P = bounce()
    fit = fit_controls(t, jitter(rng, P, 0.8, 0.3), **kw)
    np.testing.assert_array_equal(fit.splits, [30, 75, 110, 135])
    t, P = camera(400)  # smooth: its noise makes no impact
    fit = fit_controls(t, jitter(rng, P, 0.8, 0.3), **kw)
    assert fit.splits.size == 0 and fit.met


def test_a_noisy_loop_stays_one_closed_sequence_above_its_noise(rng):
    """A closed path with noise near the tolerance: held to the tolerance the noise's jumps
    split it into open pieces; above the noise it is fitted as one loop of a few controls."""
    n = 240
    t = np.arange(n, dtype=np.float64)
    u = t / n
    R = Rotation.from_euler("xyz", np.stack([0.2 * np.sin(2 * np.pi * u), 0 * u,
                                             2 * np.pi * u], axis=1)).as_matrix()
    P = rigid(R, np.stack([np.cos(2 * np.pi * u), np.sin(2 * np.pi * u),
                           0.1 * np.sin(4 * np.pi * u)], axis=1))
    Q = jitter(rng, P, 0.4, 0.15)
    kw = dict(scheme="cubic_bspline", rounds=3, group="SO3xR3", closed=True, tolerance=TOL)
    above = fit_controls(t, Q, **kw, above_noise=True)
    assert above.closed and above.splits.size == 0 and above.met
    clean = fit_controls(t, P, **kw)
    assert above.count <= clean.count + 2
    plain = fit_controls(t, Q, **kw)
    assert plain.count > 3 * above.count
