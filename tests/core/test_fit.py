"""fit_controls / find_impacts: control poses fitted to dense motion."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from liesub_addon.core import (
    FitResult,
    _fit_piece,
    _fit_solver,
    find_impacts,
    fit_controls,
    get_scheme,
    refine_keys,
)
from liesub_addon.core.groups import get_group

H = 8.0  # frames between generating controls: 3 rounds put the refined poses on frames
TOL = (1e-3, np.radians(0.5))


def rigid(R, p):
    P = np.zeros((len(p), 4, 4))
    P[:, :3, :3], P[:, :3, 3], P[:, 3, 3] = R, p, 1.0
    return P


def controls(rng, m, group, closed, spin):
    """Random controls and their difference vectors; ``spin``: about 270 degrees a step."""
    G = get_group(group)
    k = m if closed else m - 1
    V = rng.normal(size=(k, 6)) * [0.25, 0.25, 0.25, 1.0, 1.0, 1.0]
    if spin:
        V[:, 2] += np.radians(270.0)
    C = [np.eye(4)]
    for v in V[: m - 1]:
        C.append(G.compose(C[-1], G.exp(v)))
    C = np.array(C)
    if closed:  # the closing step on the branch nearest the others
        V[-1] = G.log_near(G.compose(G.inverse(C[-1]), C[0]), V[-2])
    return C, V


def dense_of(T, C, V, scheme, group, closed, rounds=3, ends="reflect"):
    m = len(T)
    out = refine_keys(T, C, np.ones((m, 3)), scheme, rounds, group, closed,
                      period=m * H if closed else None, differences=V, placement="frames",
                      ends=ends)
    if closed:  # one period: the closing frame repeats the first
        return out.times[:-1], out.poses[:-1]
    return out.times, out.poses


def pose_errors(A, B):
    """Translation distances and rotation angles (scipy) between pose arrays."""
    dt = np.linalg.norm(A[:, :3, 3] - B[:, :3, 3], axis=1)
    rel = Rotation.from_matrix(A[:, :3, :3]).inv() * Rotation.from_matrix(B[:, :3, :3])
    return dt, rel.magnitude()


def angles(V):
    return np.linalg.norm(np.asarray(V)[:, :3], axis=1)


# --------------------------------------------------------------------------- recovery


@pytest.mark.parametrize("group", ["SE3", "SO3xR3"])
@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("scheme", ["four_point", "six_point", "cubic_bspline"])
@pytest.mark.parametrize("spin", [False, True])
def test_fit_recovers_known_controls(rng, scheme, closed, group, spin):
    m = 7
    T = H * np.arange(m)
    C, V = controls(rng, m, group, closed, spin)
    t, D = dense_of(T, C, V, scheme, group, closed)
    r = fit_controls(t, D, scheme, 3, group, closed, count=m, impacts=False,
                     period=m * H if closed else None)
    assert isinstance(r, FitResult) and r.count == m and r.met
    np.testing.assert_allclose(r.times, T, atol=1e-12)
    np.testing.assert_allclose(r.poses, C, atol=1e-7)
    # spins stay spins: the fitted differences take the branch of the generating ones
    np.testing.assert_allclose(r.differences, V, atol=1e-6)
    if spin:
        assert np.all(angles(r.differences[: m - 1]) > np.radians(200))
    np.testing.assert_allclose(r.refined, D, atol=1e-7)
    assert r.error_translation < 1e-7 and r.error_rotation < 1e-7
    if scheme == "cubic_bspline":
        # the B-spline's controls lie off its motion: the fit had to move them there
        inner = slice(None) if closed else slice(1, -1)
        dt, _ = pose_errors(C[inner], D[np.searchsorted(t, T)][inner])
        assert dt.min() > 1e-3


@pytest.mark.parametrize("group", ["SE3", "SO3xR3"])
@pytest.mark.parametrize("scheme", ["four_point", "six_point"])
@pytest.mark.parametrize("spin", [False, True])
def test_fit_recovers_controls_refined_with_extrapolated_ends(rng, scheme, group, spin):
    m = 6
    T = H * np.arange(m)
    C, V = controls(rng, m, group, False, spin)
    t, D = dense_of(T, C, V, scheme, group, False, ends="extrapolate")
    # the reflected ends cannot follow this motion next to its ends
    assert not fit_controls(t, D, scheme, 3, group, count=m, impacts=False).met
    r = fit_controls(t, D, scheme, 3, group, count=m, impacts=False, ends="extrapolate")
    assert r.met and r.count == m
    np.testing.assert_allclose(r.poses, C, atol=1e-7)
    np.testing.assert_allclose(r.differences, V, atol=1e-6)
    np.testing.assert_allclose(r.refined, D, atol=1e-7)
    searched = fit_controls(t, D, scheme, 3, group, impacts=False, ends="extrapolate")
    assert searched.met and searched.count == m


def test_extrapolated_ends_need_an_interpolatory_scheme_to_fit():
    t, D = bounce()
    with pytest.raises(ValueError, match="cubic_bspline"):
        fit_controls(t, D, "cubic_bspline", 3, "SO3xR3", ends="extrapolate")


@pytest.mark.parametrize("group", ["SE3", "SO3xR3"])
@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("scheme", ["four_point", "six_point", "cubic_bspline"])
@pytest.mark.parametrize("spacing", ["uniform", "adaptive"])
@pytest.mark.parametrize("m", [4, 6])
def test_the_count_search_finds_the_count_a_refinement_came_from(rng, scheme, closed, group,
                                                                 spacing, m):
    # The error is not monotone in the count here: m controls reproduce the refinement
    # exactly, m + 1 uniform controls do not, so a search for the fewest meeting the
    # tolerance must still come back to m (not to a count several times larger).
    T = H * np.arange(m)
    C, V = controls(rng, m, group, closed, False)
    t, D = dense_of(T, C, V, scheme, group, closed)
    r = fit_controls(t, D, scheme, 3, group, closed, impacts=False, spacing=spacing,
                     period=m * H if closed else None)
    assert r.met and r.count == m
    np.testing.assert_allclose(r.times, T, atol=1e-9)
    dt, dr = pose_errors(r.refined, D)
    assert dt.max() <= TOL[0] and dr.max() <= TOL[1]


def test_aligned_counts_are_the_divisors_of_the_frame_intervals():
    t = np.arange(25.0)                       # 24 intervals
    assert _fit_piece._aligned_counts(t, False, 2, 13) == [2, 3, 4, 5, 7, 9]
    assert _fit_piece._aligned_counts(t, True, 3, 13) == [5]        # 25 frames in a period
    assert _fit_piece._aligned_counts(t, True, 3, 30) == [5, 25]
    uneven = np.concatenate((t[:10], t[10:] + 0.5))
    assert _fit_piece._aligned_counts(uneven, False, 2, 20) == []


@settings(max_examples=8)
@given(seed=st.integers(0, 2**32 - 1), m=st.integers(3, 9), rounds=st.integers(2, 4))
def test_fit_recovers_four_point_controls_any_count(seed, m, rounds):
    rng = np.random.default_rng(seed)
    h = 2.0**rounds
    T = h * np.arange(m)
    C, V = controls(rng, m, "SE3", False, False)
    out = refine_keys(T, C, np.ones((m, 3)), "four_point", rounds, differences=V,
                      placement="frames")
    r = fit_controls(out.times, out.poses, "four_point", rounds, count=m, impacts=False)
    np.testing.assert_allclose(r.poses, C, atol=1e-7)


# --------------------------------------------------------------------------- tolerance


def camera(n):
    u = np.linspace(0.0, 1.0, n)
    p = np.stack([4 * np.sin(2 * np.pi * u) + 0.5 * np.sin(6 * np.pi * u),
                  3 * np.cos(2 * np.pi * u), 1.5 + 0.3 * np.sin(4 * np.pi * u)], axis=1)
    ang = np.stack([0.3 * np.sin(2 * np.pi * u), 0.2 * np.cos(4 * np.pi * u),
                    1.6 * np.pi * u], axis=1)
    return np.arange(n, dtype=np.float64), rigid(Rotation.from_euler("xyz", ang).as_matrix(), p)


@pytest.mark.parametrize("scheme,group,tol", [
    ("cubic_bspline", "SE3", (1e-2, np.radians(0.5))),
    ("four_point", "SO3xR3", (5e-3, np.radians(0.2))),
])
def test_tolerance_holds_on_every_dense_frame(scheme, group, tol):
    t, D = camera(240)
    r = fit_controls(t, D, scheme, 3, group, tolerance=tol)
    assert r.met and len(r.splits) == 0
    assert 4 <= r.count < len(t) // 4
    # refine the controls independently, at every frame, and compare with scipy
    out = refine_keys(r.times, r.poses, np.ones((r.count, 3)), scheme, 3, group,
                      differences=r.differences, placement="frames")
    np.testing.assert_array_equal(out.times, t)
    np.testing.assert_allclose(out.poses, r.refined, atol=1e-9)
    dt, da = pose_errors(out.poses, D)
    assert dt.max() <= tol[0] * (1 + 1e-9) and da.max() <= tol[1] * (1 + 1e-9)
    np.testing.assert_allclose(r.errors_translation, dt, atol=1e-9)
    np.testing.assert_allclose(r.errors_rotation, da, atol=1e-9)
    assert r.error_translation == pytest.approx(dt.max(), abs=1e-12)
    assert r.frame_translation == int(np.argmax(r.errors_translation))
    assert r.frame_rotation == int(np.argmax(r.errors_rotation))
    assert r.time_rotation == t[r.frame_rotation]
    # the ends are the dense ends, exactly
    np.testing.assert_array_equal(r.poses[0], D[0])
    np.testing.assert_array_equal(r.poses[-1], D[-1])


def test_adaptive_spacing_meets_the_tolerance_with_uneven_times():
    t, D = camera(240)
    tol = (5e-3, np.radians(0.5))
    r = fit_controls(t, D, "cubic_bspline", 3, "SO3xR3", tolerance=tol, spacing="adaptive")
    gaps = np.diff(r.times)
    assert r.met and gaps.max() > 1.5 * gaps.min()
    out = refine_keys(r.times, r.poses, np.ones((r.count, 3)), "cubic_bspline", 3, "SO3xR3",
                      differences=r.differences, placement="frames")
    dt, da = pose_errors(out.poses, D)
    assert dt.max() <= tol[0] * (1 + 1e-9) and da.max() <= tol[1] * (1 + 1e-9)


def kinked_throw(n=18):
    """A short throw, spinning about a fixed axis, whose spin jumps in its last two steps (a
    contact too close to the end to be split at): SE(3) couples the jump to the travel."""
    t = np.arange(n, dtype=np.float64)
    steps = np.full(n - 1, 0.42)
    steps[-2:] = 0.65, 0.1
    ang = np.concatenate(([0.0], np.cumsum(steps)))
    p = np.stack([0.08 * t, 0.03 * t, 0.6 + 0.12 * t - 0.012 * t**2], axis=1)
    return t, rigid(Rotation.from_rotvec(np.outer(ang, [0.6, 0.8, 0.0])).as_matrix(), p)


@pytest.mark.parametrize("group", ["SE3", "SO3xR3"])
@pytest.mark.parametrize("n", [18, 12])
def test_adaptive_spacing_grows_until_the_tolerance_holds(group, n):
    """The halvings that still fit within the piece's frames go to the worst intervals (here
    the kink at the end, not the stiff start); when they run out of room (12 frames in
    SE(3)), the uniform search takes over. The tolerance holds on every frame."""
    t, D = kinked_throw(n)
    r = fit_controls(t, D, "cubic_bspline", 3, group, tolerance=TOL, spacing="adaptive",
                     impacts=False)
    assert r.met and r.count <= len(t)
    out = refine_keys(r.times, r.poses, np.ones((r.count, 3)), "cubic_bspline", 3, group,
                      differences=r.differences, placement="frames")
    dt, da = pose_errors(out.poses, D)
    assert dt.max() <= TOL[0] * (1 + 1e-9) and da.max() <= TOL[1] * (1 + 1e-9)


def test_tighter_tolerance_needs_more_controls():
    t, D = camera(240)
    loose = fit_controls(t, D, "cubic_bspline", 3, tolerance=(2e-2, np.radians(1.0)))
    tight = fit_controls(t, D, "cubic_bspline", 3, tolerance=(2e-3, np.radians(0.1)))
    assert loose.met and tight.met and tight.count > loose.count


def test_closed_spinning_prop_within_tolerance():
    n, turns = 180, 3
    u = np.arange(n) / n
    rv = np.stack([0.2 * np.sin(2 * np.pi * u), 0.1 * np.cos(2 * np.pi * u),
                   2 * np.pi * turns * u], axis=1)
    p = np.stack([np.cos(2 * np.pi * u), np.sin(2 * np.pi * u), 0 * u], axis=1)
    D = rigid(Rotation.from_euler("xyz", rv).as_matrix(), p)
    t = np.arange(n, dtype=np.float64)
    tol = (2e-3, np.radians(0.5))
    r = fit_controls(t, D, "cubic_bspline", 3, "SO3xR3", closed=True, tolerance=tol)
    assert r.met and r.closed and r.differences.shape == (r.count, 6)
    # three turns in all, not the principal rotations of the control steps
    assert np.sum(r.differences[:, 2]) == pytest.approx(2 * np.pi * turns, abs=0.2)
    dt, da = pose_errors(r.refined, D)
    assert dt.max() <= tol[0] * (1 + 1e-9) and da.max() <= tol[1] * (1 + 1e-9)


# --------------------------------------------------------------------------- the Jacobian


@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("scheme", ["cubic_bspline", "chaikin", "four_point", "six_point",
                                    "dfh"])
def test_shared_perturbations_never_meet_on_a_frame(rng, scheme, closed):
    """Controls perturbed in one batched evaluation influence disjoint dense frames, and
    each frame's change is credited to the control that caused it."""
    m, group = 24, "SE3"
    T = H * np.arange(m)
    C, V = controls(rng, m, group, closed, False)
    t, D = dense_of(T, C, V, scheme, group, closed)
    G = get_group(group)
    ctx = _fit_solver.FitContext(G, get_scheme(scheme), 3, closed,
                                 m * H if closed else None, TOL, True, 5)
    piece = dict(t=t, D=D, V=G.log(G.compose(G.inverse(D[:-1]), D[1:])) if not closed else
                 G.log(G.compose(G.inverse(D), np.roll(D, -1, axis=0))), first=0,
                 last=len(t) - 1)
    model = _fit_solver.PieceModel(ctx, piece, m)
    base = model.evaluate(model.C0[None])[0]
    assert model.owner.shape[0] < len(model.free)  # some sharing happens
    for k, i in enumerate(model.free):
        Cp = model.C0.copy()
        Cp[i] = Cp[i] @ G.exp(np.array([1e-3, -1e-3, 1e-3, 1e-2, 1e-2, -1e-2]))
        moved = np.flatnonzero(np.abs(model.evaluate(Cp[None])[0] - base).max(axis=(1, 2))
                               > 1e-13)
        assert moved.size
        assert np.all(model.owner[model.colour[k], moved] == k)


# --------------------------------------------------------------------------- impacts


def bounce(n=160, contacts=(30, 75, 110, 135), g=0.02):
    """A body thrown along x: parabolic arcs touching z = 0 at the contact frames, spinning
    about y more slowly after each contact."""
    t = np.arange(n, dtype=np.float64)
    c = np.concatenate(([-contacts[0]], contacts, [2 * (n - 1) - contacts[-1]]))
    k = np.clip(np.searchsorted(c, t, side="right") - 1, 0, len(c) - 2)
    z = 0.5 * g * (t - c[k]) * (c[k + 1] - t)
    spin = np.linspace(0.08, 0.02, len(c) - 1)[k]
    ang = np.concatenate(([0.0], np.cumsum(spin[:-1])))
    R = Rotation.from_rotvec(np.stack([0 * t, ang, 0 * t], axis=1)).as_matrix()
    return t, rigid(R, np.stack([0.05 * t, 0 * t, z], axis=1))


def test_impacts_are_found_where_they_are():
    t, D = bounce()
    np.testing.assert_array_equal(find_impacts(t, D), [30, 75, 110, 135])


def test_smooth_motion_has_no_impacts():
    t, D = camera(300)
    assert find_impacts(t, D).size == 0
    # a throw under gravity without contact: constant acceleration is no impact
    tt = np.arange(100, dtype=np.float64)
    p = np.stack([0.1 * tt, 0 * tt, 3 + 0.5 * tt - 0.01 * tt**2], axis=1)
    R = Rotation.from_rotvec(np.outer(0.05 * tt, [1.0, 0.0, 0.0])).as_matrix()
    assert find_impacts(tt, rigid(R, p)).size == 0


def test_fit_splits_at_impacts_with_shared_end_poses():
    t, D = bounce()
    tol = (2e-3, np.radians(0.5))
    r = fit_controls(t, D, "cubic_bspline", 3, "SO3xR3", tolerance=tol)
    np.testing.assert_array_equal(r.splits, [30, 75, 110, 135])
    assert r.met and len(r.pieces) == 5
    assert [(p.first, p.last) for p in r.pieces] == [(0, 30), (30, 75), (75, 110),
                                                     (110, 135), (135, 159)]
    for a, b in zip(r.pieces[:-1], r.pieces[1:], strict=True):
        np.testing.assert_array_equal(a.poses[-1], D[a.last])
        np.testing.assert_array_equal(b.poses[0], D[b.first])
        assert a.times[-1] == b.times[0] == t[a.last]
    assert r.count == sum(len(p.times) for p in r.pieces) - 4
    np.testing.assert_array_equal(r.refined[r.splits], D[r.splits])
    # every piece refined on its own reproduces its frames within tolerance
    for p in r.pieces:
        out = refine_keys(p.times, p.poses, np.ones((len(p.times), 3)), "cubic_bspline", 3,
                          "SO3xR3", differences=p.differences, placement="frames")
        np.testing.assert_allclose(out.poses, r.refined[p.first:p.last + 1], atol=1e-9)
    dt, da = pose_errors(r.refined, D)
    assert dt.max() <= tol[0] * (1 + 1e-9) and da.max() <= tol[1] * (1 + 1e-9)
    # without the split the same tolerance takes far more controls
    whole = fit_controls(t, D, "cubic_bspline", 3, "SO3xR3", tolerance=tol, impacts=False)
    assert whole.splits.size == 0 and whole.count > r.count


def test_a_contact_between_frames_is_an_impact_at_both():
    t, D = bounce(contacts=(30.5, 75.5, 110.25, 135.75))
    np.testing.assert_array_equal(find_impacts(t, D, tolerance=TOL),
                                  [30, 31, 75, 76, 110, 111, 135, 136])
    r = fit_controls(t, D, "four_point", 3, "SO3xR3", tolerance=TOL, ends="extrapolate")
    assert r.met
    # each step across a contact is a piece of its own: its two end poses
    steps = [p for p in r.pieces if p.last == p.first + 1]
    assert [p.first for p in steps] == [30, 75, 110, 135]
    assert all(len(p.times) == 2 for p in steps)
    dt, da = pose_errors(r.refined, D)
    assert dt.max() <= TOL[0] * (1 + 1e-9) and da.max() <= TOL[1] * (1 + 1e-9)


@pytest.mark.parametrize("contacts", [(30, 75, 110, 135), (30.5, 75.5, 110.25, 135.75)])
def test_free_flight_keeps_its_acceleration_with_extrapolated_ends(contacts):
    """Parabolic arcs between contacts: with the reflected ends every arc must bend to no
    acceleration at its contacts and takes many controls; extrapolated, a few."""
    t, D = bounce(contacts=contacts)
    ext = fit_controls(t, D, "four_point", 3, "SO3xR3", tolerance=TOL, ends="extrapolate")
    ref = fit_controls(t, D, "four_point", 3, "SO3xR3", tolerance=TOL)
    assert ext.met and ref.met
    arcs = [p for p in ext.pieces if p.last - p.first > 1]
    assert len(arcs) == 5 and all(len(p.times) <= 10 for p in arcs)
    assert 2 * ext.count < ref.count


def test_a_body_released_from_keyed_frames_is_split_where_it_is_released():
    """Three keyed frames of steady motion (a kinematic throw), then free flight and
    bounces: the acceleration jumps at the release, which no smooth piece follows."""
    t, D = bounce(contacts=(30, 75, 110, 135))
    p = D[:, :3, 3].copy()
    v = p[4] - p[3]
    p[:3] = p[3] - np.outer(3 - np.arange(3), v)  # steady before the release at frame 3
    D = D.copy()
    D[:, :3, 3] = p
    r = fit_controls(t, D, "four_point", 3, "SO3xR3", tolerance=TOL, ends="extrapolate")
    assert r.met
    assert r.pieces[0].last in (1, 2, 3) and r.pieces[0].first == 0
    assert r.pieces[0].last in r.splits
    kept = fit_controls(t[3:], D[3:], "four_point", 3, "SO3xR3", tolerance=TOL,
                        ends="extrapolate")
    assert r.count <= kept.count + 2


def slide_to_rest(rng, moving=40, still=160, a=0.002, noise=1e-6):
    """A body sliding along x and turning about z, both slowing down evenly until frame
    ``moving``, then lying still for ``still`` frames with noise of ``noise`` (metres and
    radians, like a simulation's jitter)."""
    t = np.arange(moving + still, dtype=np.float64)
    s = np.minimum(t, moving)
    x = a * moving * s - 0.5 * a * s**2  # the speed falls to zero at frame `moving`
    p = np.stack([x, 0.3 + 0 * t, 0.15 + 0 * t], axis=1) + noise * rng.normal(size=(len(t), 3))
    rv = np.outer(8 * x, [0.0, 0.0, 1.0]) + noise * rng.normal(size=(len(t), 3))
    return t, rigid(Rotation.from_rotvec(rv).as_matrix(), p)


def test_noise_at_rest_is_no_impact_at_the_tolerance(rng):
    t, D = slide_to_rest(rng, moving=0)  # lying still: noise only
    assert find_impacts(t, D).size > 0  # relative to the RMS speed, noise jumps
    assert find_impacts(t, D, tolerance=TOL).size == 0
    r = fit_controls(t, D, "cubic_bspline", 3, "SO3xR3", tolerance=TOL)
    assert r.met and r.count == 2 and r.splits.size == 0


@pytest.mark.parametrize("spacing", ["uniform", "adaptive"])
def test_a_rest_is_one_piece_of_two_controls(rng, spacing):
    t, D = slide_to_rest(rng)
    r = fit_controls(t, D, "cubic_bspline", 3, "SO3xR3", tolerance=TOL, spacing=spacing)
    assert r.met and r.splits.size == 0
    (a, b), = r.rests
    assert 38 <= a <= 41 and b == len(t) - 1
    assert [(p.first, p.last) for p in r.pieces] == [(0, a), (a, b)]
    assert len(r.pieces[1].times) == 2
    dt, da = pose_errors(r.refined, D)
    assert dt.max() <= TOL[0] * (1 + 1e-9) and da.max() <= TOL[1] * (1 + 1e-9)
    # lying still costs one control: the moving part alone takes one fewer
    alone = fit_controls(t[: a + 1], D[: a + 1], "cubic_bspline", 3, "SO3xR3",
                         tolerance=TOL, spacing=spacing)
    assert alone.rests.size == 0 and r.count == alone.count + 1


def test_closed_bounce_splits_at_the_seam_too():
    L = 40
    t = np.arange(2 * L, dtype=np.float64)
    s = np.mod(t, L)
    z = 0.01 * s * (L - s)
    D = rigid(np.broadcast_to(np.eye(3), (2 * L, 3, 3)), np.stack([0 * t, 0 * t, z], axis=1))
    r = fit_controls(t, D, "four_point", 3, "SE3", closed=True, tolerance=(1e-3, 1e-3))
    np.testing.assert_array_equal(r.splits, [0, L])
    assert [(p.first, p.last) for p in r.pieces] == [(0, L), (L, 0)]
    assert r.met and not r.closed
    np.testing.assert_allclose(r.refined, D, atol=1e-3)
    np.testing.assert_array_equal(r.refined[[0, L]], D[[0, L]])


def test_count_is_shared_among_pieces():
    t, D = bounce()
    r = fit_controls(t, D, "cubic_bspline", 3, "SO3xR3", count=21)
    assert r.count == 21 and len(r.pieces) == 5
    sizes = np.array([p.last - p.first + 1 for p in r.pieces])
    counts = np.array([len(p.times) for p in r.pieces])
    assert counts.sum() - 4 == 21 and np.all(counts >= 2)
    # in proportion to the pieces' frames (shared ends counted in both): within one control
    share = (21 + 4) * sizes / sizes.sum()
    assert np.abs(counts - share).max() < 1.5
    # what the result says it plays is the refinement of its pieces, and its errors are
    # the distances of that motion from the dense poses, measured here
    for p in r.pieces:
        out = refine_keys(p.times, p.poses, np.ones((len(p.times), 3)), "cubic_bspline", 3,
                          "SO3xR3", differences=p.differences, placement="frames")
        np.testing.assert_allclose(out.poses, r.refined[p.first:p.last + 1], atol=1e-9)
    dt, da = pose_errors(r.refined, D)
    np.testing.assert_allclose(r.errors_translation, dt, atol=1e-12)
    np.testing.assert_allclose(r.errors_rotation, da, atol=1e-9)
    assert r.met == bool(dt.max() <= 1e-3 and da.max() <= np.radians(0.5))


# --------------------------------------------------------------------------- bad input


def test_bad_input():
    t, D = camera(30)
    with pytest.raises(ValueError, match="at least 2 dense frames"):
        fit_controls(t[:1], D[:1])
    with pytest.raises(ValueError, match="at least 3 dense frames"):
        fit_controls(t[:2], D[:2], closed=True)
    bad = D.copy()
    bad[7, 1, 3] = np.nan
    with pytest.raises(ValueError, match="NaN.*frame 7"):
        fit_controls(t, bad)
    tn = t.copy()
    tn[4] = np.nan
    with pytest.raises(ValueError, match="times contain NaN"):
        fit_controls(tn, D)
    for tol in [(0.0, 0.01), (1e-3, -1.0), (np.inf, 0.1)]:
        with pytest.raises(ValueError, match="tolerance must be positive"):
            fit_controls(t, D, tolerance=tol)
    with pytest.raises(ValueError, match="tolerance must be a pair"):
        fit_controls(t, D, tolerance=0.1)
    with pytest.raises(ValueError, match=r"shape \(30, 4, 4\)"):
        fit_controls(t, D[:-1])
    with pytest.raises(ValueError, match="count must lie between 2"):
        fit_controls(t, D, count=31)
    with pytest.raises(ValueError, match="count must lie between 3"):
        fit_controls(t, D, closed=True, count=2)
    with pytest.raises(ValueError, match="must increase"):
        fit_controls(t[::-1], D)
    with pytest.raises(ValueError, match="SE3 or SO3xR3"):
        fit_controls(t, D, group="SO3")
    with pytest.raises(ValueError, match="differences must have shape"):
        fit_controls(t, D, differences=np.zeros((30, 6)))
    with pytest.raises(ValueError, match="period"):
        fit_controls(t, D, closed=True, period=10.0)
    with pytest.raises(ValueError, match="spacing"):
        fit_controls(t, D, spacing="chebyshev")
    with pytest.raises(ValueError, match="rigid"):
        skew = D.copy()
        skew[3, :3, :3] *= 2.0
        fit_controls(t, skew)


@pytest.mark.parametrize("spacing", ["uniform", "adaptive"])
def test_max_turn_bounds_every_control_step(spacing):
    """A prop turning 30 degrees a frame: without a limit SO3xR3 lets controls turn far
    apart; with ``max_turn`` every control step turns less, and the tolerance still holds."""
    t = np.arange(120, dtype=np.float64)
    rv = np.stack([0.2 * np.sin(t / 20), 0 * t, np.radians(30.0) * t], axis=1)
    p = np.stack([0.02 * t, np.sin(t / 30), 0 * t], axis=1)
    D = rigid(Rotation.from_euler("xyz", rv).as_matrix(), p)
    free = fit_controls(t, D, "four_point", 3, "SO3xR3", tolerance=TOL, ends="extrapolate",
                        spacing=spacing)
    most = np.radians(90.0)
    capped = fit_controls(t, D, "four_point", 3, "SO3xR3", tolerance=TOL, ends="extrapolate",
                          spacing=spacing, max_turn=most)
    assert free.met and capped.met
    assert angles(free.differences).max() > most
    assert angles(capped.differences).max() <= most * (1 + 1e-6)
    assert capped.count > free.count
    dt, da = pose_errors(capped.refined, D)
    assert dt.max() <= TOL[0] * (1 + 1e-9) and da.max() <= TOL[1] * (1 + 1e-9)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_max_turn_must_be_a_positive_angle(bad):
    t, D = bounce()
    with pytest.raises(ValueError, match="max_turn"):
        fit_controls(t, D, "four_point", 3, "SO3xR3", max_turn=bad)
