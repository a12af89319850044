"""fit_controls(overhang=k): free controls past the ends of open motion, and
refine_pieces(crops=...): the refined motion kept over the dense times only."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from test_fit import angles, bounce, camera, pose_errors  # shared motions and measures

from liesub_addon.core import fit_controls, get_scheme, refine_keys, resample
from liesub_addon.core.groups import get_group
from liesub_addon.core.holds import refine_pieces
from liesub_addon.core.keys import KeysError

H = 8.0  # frames between known controls: 3 rounds put the refined poses on whole frames
BSPLINE5 = get_scheme("bspline", degree=5)


# --------------------------------------------------------------------------- helpers


def rigid(rotvecs, locations):
    P = np.tile(np.eye(4), (len(locations), 1, 1))
    P[:, :3, :3] = Rotation.from_rotvec(rotvecs).as_matrix()
    P[:, :3, 3] = locations
    return P


def walk(group, V):
    """Poses ``C_0 = I``, ``C_{i+1} = C_i exp(V_i)``."""
    G = get_group(group)
    C = [np.eye(4)]
    for v in V:
        C.append(G.compose(C[-1], G.exp(v)))
    return np.array(C)


def known_controls(rng, m, group, spin=False):
    """Random controls; ``spin``: about 270 degrees a control step (several turns)."""
    V = rng.normal(size=(m - 1, 6)) * [0.2, 0.2, 0.2, 0.8, 0.8, 0.8]
    if spin:
        V[:, 2] += np.radians(270.0)
    return walk(group, V), V


def dense_past(T, C, V, scheme, group, lo, hi, ends="reflect"):
    """The refinement of controls ``C`` at ``T`` (3 rounds, on whole frames) over the frames
    ``lo .. hi`` only, with its per-frame differences: the full refinement is cut, no crop."""
    out = refine_keys(T, C, np.ones((len(T), 3)), scheme, 3, group, differences=V, ends=ends)
    frames = np.arange(lo, hi + 0.5)
    i = np.searchsorted(out.times, frames)
    np.testing.assert_allclose(out.times[i], frames, atol=1e-12)  # the setup is as meant
    return frames, out.poses[i], np.asarray(out.differences)[i[:-1]]


def carried(group, poses, differences):
    """``poses[i] exp(differences[i])``: each pose carried by its difference."""
    G = get_group(group)
    return G.compose(poses[:-1], G.exp(np.asarray(differences)))


def fitted_through_crops(r, t, scheme, group, ends="reflect"):
    """The fit's controls refined as the Blender layer does: piece by piece (breaks at the
    splits), on whole frames, kept over the dense times, then sampled at them."""
    out = refine_pieces([(r.times, r.poses, np.ones((r.count, 3)), r.differences)], scheme, 3,
                        group, placement="frames", breaks=[t[r.splits]],
                        crops=[(t[0], t[-1])], ends=ends)[0]
    return out, resample(out.times, out.poses, t, group, differences=out.differences)


# --------------------------------------------------------------------------- recovery

RECOVERY = [  # scheme, overhang, ends, group, spin
    ("cubic_bspline", 1, "reflect", "SE3", False),
    ("cubic_bspline", 1, "reflect", "SO3xR3", False),
    (BSPLINE5, 2, "reflect", "SE3", False),
    (BSPLINE5, 2, "reflect", "SO3xR3", False),
    ("four_point", 1, "extrapolate", "SE3", False),
    ("four_point", 1, "extrapolate", "SO3xR3", False),
    ("cubic_bspline", 1, "reflect", "SO3xR3", True),
    ("four_point", 1, "extrapolate", "SO3xR3", True),
]


@pytest.mark.parametrize("scheme,k,ends,group,spin", RECOVERY,
                         ids=[f"{getattr(c[0], 'name', c[0])}-k{c[1]}-{c[3]}"
                              f"{'-spin' if c[4] else ''}" for c in RECOVERY])
def test_fit_recovers_controls_past_the_ends(rng, scheme, k, ends, group, spin):
    m = 9
    T = 5.0 + H * (np.arange(m) - k)  # k controls before frame 5 and after the last frame
    C, V = known_controls(rng, m, group, spin)
    t, D, Vd = dense_past(T, C, V, scheme, group, T[k], T[-1 - k], ends)
    r = fit_controls(t, D, scheme, 3, group, count=m, impacts=False, overhang=k, ends=ends,
                     differences=Vd)
    assert r.count == m and len(r.times) == m and r.met
    assert r.times[0] < t[0] and r.times[-1] > t[-1]
    np.testing.assert_allclose(r.times, T, atol=1e-9)
    np.testing.assert_allclose(r.poses, C, atol=1e-7)
    np.testing.assert_allclose(r.differences, V, atol=1e-6)
    np.testing.assert_allclose(r.refined, D, atol=1e-7)
    if spin:  # spins stay spins: every control step keeps its 270 degree branch
        assert np.all(angles(r.differences) > np.radians(200))
        assert angles(Vd).sum() > 4 * 2 * np.pi  # several turns over the dense frames
    if get_scheme(scheme).name != "four_point":
        # a B-spline's control on the end frame lies off the motion: it was free to move
        assert np.abs(r.poses[k] - D[0]).max() > 1e-3
        assert np.abs(r.poses[-1 - k] - D[-1]).max() > 1e-3


@pytest.mark.parametrize("scheme,k,ends,group", [
    ("cubic_bspline", 1, "reflect", "SE3"),
    (BSPLINE5, 2, "reflect", "SO3xR3"),
    ("four_point", 1, "extrapolate", "SO3xR3"),
])
def test_the_fit_refines_as_the_crop_pipeline_does(scheme, k, ends, group):
    """FitResult.refined is refine_pieces(placement="frames", crops=dense range) of the
    controls, sampled at the dense frames."""
    t, D = camera(121)
    tol = (5e-3, np.radians(0.5))
    r = fit_controls(t, D, scheme, 3, group, tolerance=tol, overhang=k, ends=ends)
    assert r.met and r.splits.size == 0
    assert np.sum(r.times < t[0]) == k and np.sum(r.times > t[-1]) == k
    out, at = fitted_through_crops(r, t, scheme, group, ends)
    np.testing.assert_array_equal(out.times, t)  # whole dense frames, ends included
    np.testing.assert_allclose(at, r.refined, atol=1e-9)
    np.testing.assert_allclose(out.poses, r.refined, atol=1e-9)


@pytest.mark.parametrize("step", [0.5, 0.4])
def test_dense_keys_between_frames_are_keyed_through_also_at(step):
    """Dense keys between whole frames (a capture at another frame rate): the refinement
    keyed on whole frames and at ``also_at`` the dense times passes through the fit's own
    refined poses at every dense key, where whole frames alone cut the chord."""
    t, D = camera(241)
    t = 1.0 + step * (t - t[0])
    tol = (1e-3, np.radians(0.5))
    r = fit_controls(t, D, "four_point", 3, "SO3xR3", tolerance=tol, overhang=1,
                     ends="extrapolate")
    assert r.met
    pieces = [(r.times, r.poses, np.ones((r.count, 3)), r.differences)]
    kw = dict(placement="frames", breaks=[t[r.splits]], crops=[(t[0], t[-1])],
              ends="extrapolate")
    out = refine_pieces(pieces, "four_point", 3, "SO3xR3", also_at=[t], **kw)[0]
    at = np.isin(out.times, t)
    assert at.sum() == len(t)
    np.testing.assert_allclose(out.poses[at], r.refined, atol=1e-9)
    whole = out.times[~at]
    np.testing.assert_array_equal(whole, np.round(whole))   # the rest: whole frames
    # whole frames alone: played LINEAR between them, the dense keys are off the chord
    plain = refine_pieces(pieces, "four_point", 3, "SO3xR3", **kw)[0]
    chord = np.array([np.interp(t, plain.times, plain.poses[:, i, 3]) for i in range(3)]).T
    assert np.linalg.norm(chord - D[:, :3, 3], axis=1).max() > 1.5 * tol[0]


# --------------------------------------------------------------------------- tolerance


@pytest.mark.parametrize("scheme,k,ends,group,tol", [
    ("cubic_bspline", 1, "reflect", "SE3", (1e-3, np.radians(0.5))),
    (BSPLINE5, 2, "reflect", "SO3xR3", (1e-3, np.radians(0.5))),
    ("four_point", 1, "extrapolate", "SE3", (5e-3, np.radians(0.2))),
])
def test_tolerance_holds_on_every_dense_frame_with_overhang(scheme, k, ends, group, tol):
    t, D = camera(240)
    r = fit_controls(t, D, scheme, 3, group, tolerance=tol, overhang=k, ends=ends)
    assert r.met and r.splits.size == 0
    h = np.diff(r.times)
    # k controls past each end, at the spacing of the end interval
    assert np.sum(r.times < t[0]) == k and np.sum(r.times > t[-1]) == k
    np.testing.assert_allclose(h[:k + 1], h[k], rtol=1e-9)
    np.testing.assert_allclose(h[-k - 1:], h[-k - 1], rtol=1e-9)
    # refine the controls independently (the whole refinement, then its geodesics at the
    # dense frames) and compare with scipy
    out = refine_keys(r.times, r.poses, np.ones((r.count, 3)), scheme, 3, group,
                      differences=r.differences, ends=ends)
    R = resample(out.times, out.poses, t, group, differences=out.differences)
    np.testing.assert_allclose(R, r.refined, atol=1e-9)
    dt, da = pose_errors(R, D)
    assert dt.max() <= tol[0] * (1 + 1e-9) and da.max() <= tol[1] * (1 + 1e-9)
    np.testing.assert_allclose(r.errors_translation, dt, atol=1e-9)
    np.testing.assert_allclose(r.errors_rotation, da, atol=1e-9)


def test_overhang_takes_markedly_fewer_bspline_controls():
    """Without overhang the B-spline's end rule bends the motion at its ends, and only many
    controls bring that within the tolerance."""
    t, D = camera(240)
    tol = (1e-3, np.radians(0.5))
    without = fit_controls(t, D, "cubic_bspline", 3, "SE3", tolerance=tol)
    with_ = fit_controls(t, D, "cubic_bspline", 3, "SE3", tolerance=tol, overhang=1)
    assert without.met and with_.met
    assert with_.count < 0.6 * without.count


# --------------------------------------------------------------------------- pieces


def test_only_the_motion_ends_overhang_at_impacts():
    t, D = bounce()
    tol = (2e-3, np.radians(0.5))
    # a given count overhangs (the search may find the pieces better off without)
    r = fit_controls(t, D, "cubic_bspline", 3, "SO3xR3", tolerance=tol, overhang=1,
                     count=60)
    np.testing.assert_array_equal(r.splits, [30, 75, 110, 135])
    assert len(r.pieces) == 5 and r.count == 60
    first, *inner, last = r.pieces
    assert np.sum(first.times < t[0]) == 1 and first.times[-1] == t[first.last]
    assert last.times[0] == t[last.first] and np.sum(last.times > t[-1]) == 1
    for p in inner:  # no overhang at a split
        assert p.times[0] == t[p.first] and p.times[-1] == t[p.last]
    for a, b in zip(r.pieces[:-1], r.pieces[1:], strict=True):  # split poses shared exactly
        np.testing.assert_array_equal(a.poses[-1], D[a.last])
        np.testing.assert_array_equal(b.poses[0], D[b.first])
    assert r.count == sum(len(p.times) for p in r.pieces) - 4
    np.testing.assert_array_equal(r.refined[r.splits], D[r.splits])
    dt, da = pose_errors(r.refined, D)  # the errors reported are the refinement's
    np.testing.assert_allclose(r.errors_translation, dt, atol=1e-12)
    np.testing.assert_allclose(r.errors_rotation, da, atol=1e-12)
    out, at = fitted_through_crops(r, t, "cubic_bspline", "SO3xR3")
    np.testing.assert_array_equal(out.times, t)
    np.testing.assert_allclose(at, r.refined, atol=1e-9)
    # count: every control, the overhanging ones included
    exact = fit_controls(t, D, "cubic_bspline", 3, "SO3xR3", tolerance=tol, overhang=1,
                         count=40)
    assert exact.count == 40 and len(exact.pieces) == 5
    assert np.sum(exact.times < t[0]) == 1 and np.sum(exact.times > t[-1]) == 1


@pytest.mark.parametrize("motion", ["bounce", "slide", "rough"])
def test_overhang_never_costs_controls(motion):
    """A piece that overhangs is fitted without it too, and the fewer controls win: where
    the other end of the piece is a split (reflected), or the motion is rough on the scale
    of a few frames, the free end gains nothing."""
    if motion == "bounce":
        t, D = bounce()
        tol = (2e-3, np.radians(0.5))
    elif motion == "slide":
        t, D = slide_to_rest()
        tol = (1e-3, np.radians(0.5))
    else:  # a path with a kink every 7 frames: only many controls follow it
        t = np.arange(120, dtype=np.float64)
        x = 0.02 * np.abs(((t + 3) % 7) - 3.5)
        D = rigid(np.outer(0.01 * t, [0.0, 0.0, 1.0]), np.stack([0.01 * t, x, 0 * t], 1))
        tol = (1e-3, np.radians(0.5))
    plain = fit_controls(t, D, "cubic_bspline", 3, "SO3xR3", tolerance=tol)
    over = fit_controls(t, D, "cubic_bspline", 3, "SO3xR3", tolerance=tol, overhang=1)
    assert plain.met and over.met
    assert over.count <= plain.count
    for p in over.pieces:  # each piece as fitted: overhanging by one at most at an end
        assert np.sum(p.times < t[0]) <= 1 and np.sum(p.times > t[-1]) <= 1


def slide_to_rest(moving=40, still=60, a=0.002):
    """A body sliding along x and turning about z, slowing down evenly to rest at frame
    ``moving``, then lying still."""
    t = np.arange(moving + still, dtype=np.float64)
    s = np.minimum(t, moving)
    x = a * moving * s - 0.5 * a * s**2
    return t, rigid(np.outer(8 * x, [0.0, 0.0, 1.0]), np.stack([x, 0.3 + 0 * t, 0 * t], 1))


@pytest.mark.parametrize("reverse", [False, True])
def test_a_rest_end_does_not_overhang(reverse):
    t, D = slide_to_rest()
    if reverse:  # lying still first, then moving off
        D = D[::-1].copy()
    tol = (1e-3, np.radians(0.5))
    # a given count overhangs where it may (the search may find the piece better off
    # without); the rest still takes a share of the count then
    r = fit_controls(t, D, "cubic_bspline", 3, "SO3xR3", tolerance=tol, overhang=1,
                     count=24)
    assert r.splits.size == 0 and len(r.rests) == 1 and len(r.pieces) == 2
    assert r.count == 24
    rest = r.pieces[0] if reverse else r.pieces[1]
    moving = r.pieces[1] if reverse else r.pieces[0]
    assert (rest.first, rest.last) == tuple(r.rests[0])
    np.testing.assert_array_equal(rest.poses[[0, -1]], D[[rest.first, rest.last]])
    np.testing.assert_array_equal(rest.times[[0, -1]], t[[rest.first, rest.last]])
    if reverse:
        assert r.times[0] == t[0] and np.sum(moving.times > t[-1]) == 1
    else:
        assert r.times[-1] == t[-1] and np.sum(moving.times < t[0]) == 1
    # the rest's end poses are the dense poses, and the refinement passes through them
    np.testing.assert_array_equal(r.refined[list(r.rests[0])], D[list(r.rests[0])])


# --------------------------------------------------------------------------- count, checks


@pytest.mark.parametrize("k", [1, 2])
def test_count_includes_the_overhanging_controls(k):
    t, D = camera(17)
    n = len(t)
    for count in (2 + 2 * k, 5 + 2 * k, n + 2 * k):
        r = fit_controls(t, D, "cubic_bspline", 3, "SE3", count=count, overhang=k,
                         impacts=False, max_iterations=5)
        assert r.count == count == len(r.times) == len(r.poses)
        assert np.sum(r.times < t[0]) == k and np.sum(r.times > t[-1]) == k
        assert len(r.differences) == count - 1 and len(r.refined) == n
    for count in (1 + 2 * k, n + 2 * k + 1):
        with pytest.raises(ValueError, match="count must lie between"):
            fit_controls(t, D, "cubic_bspline", 3, "SE3", count=count, overhang=k)


@pytest.mark.parametrize("bad", [-1, 1.0, 1.5, True, False, "1", None])
@pytest.mark.parametrize("closed", [False, True])
def test_bad_overhang(bad, closed):
    t, D = camera(20)
    with pytest.raises(ValueError, match="overhang"):
        fit_controls(t, D, "cubic_bspline", 3, "SE3", closed=closed, count=5, overhang=bad)


def test_a_numpy_integer_overhang_is_an_int():
    t, D = camera(33)
    a = fit_controls(t, D, "cubic_bspline", 3, "SE3", count=6, overhang=np.int64(1))
    b = fit_controls(t, D, "cubic_bspline", 3, "SE3", count=6, overhang=1)
    np.testing.assert_array_equal(a.times, b.times)
    np.testing.assert_array_equal(a.poses, b.poses)


@pytest.mark.parametrize("count", [None, 8])
def test_closed_motion_ignores_overhang(count):
    n = 48
    u = np.arange(n) / n
    p = np.stack([3 * np.cos(2 * np.pi * u), 2 * np.sin(2 * np.pi * u),
                  0.4 * np.sin(4 * np.pi * u)], axis=1)
    D = rigid(np.outer(2 * np.pi * u, [0.0, 0.0, 1.0]), p)
    t = np.arange(n, dtype=np.float64)
    tol = (5e-3, np.radians(0.5))
    plain = fit_controls(t, D, "cubic_bspline", 3, "SE3", closed=True, tolerance=tol,
                         count=count)
    over = fit_controls(t, D, "cubic_bspline", 3, "SE3", closed=True, tolerance=tol,
                        count=count, overhang=2)
    assert plain.closed and over.closed and (plain.met or count is not None)
    for name in ("times", "poses", "differences", "refined"):
        np.testing.assert_array_equal(getattr(over, name), getattr(plain, name))
    assert t[0] <= over.times.min() and over.times.max() < t[0] + n
    # no more controls than dense frames, overhang or not
    with pytest.raises(ValueError, match="count must lie between"):
        fit_controls(t, D, "cubic_bspline", 3, "SE3", closed=True, count=n + 1, overhang=1)


# --------------------------------------------------------------------------- crops

CROP_T = np.array([0.0, 3.0, 7.0, 12.0, 14.0, 20.0])


def crop_keys(group):
    """Keys turning 400 degrees a step (200 a refined step after one round: only their
    differences say which way), with scales."""
    rng = np.random.default_rng(7)
    V = rng.normal(size=(len(CROP_T) - 1, 6)) * [0.2, 0.2, 0.2, 0.5, 0.5, 0.5]
    V[:, 2] += np.radians(400.0)
    S = np.exp(rng.normal(size=(len(CROP_T), 3)) * 0.3)
    return CROP_T, walk(group, V), S, V


def check_crop(group, full, out, lo, hi):
    """``out`` is ``full`` over ``lo .. hi``: end keys at lo and hi on ``full``'s geodesics,
    the keys of ``full`` strictly between them, differences that carry each pose to the
    next, each the part of ``full``'s step that it covers. (An end within about 1e-8 of a
    refined key is that key: hence 1e-6 on 200 degree steps.)"""
    rt, rW = full.times, np.asarray(full.differences)
    assert out.times[0] == lo and out.times[-1] == hi
    np.testing.assert_array_equal(out.times[1:-1], rt[(rt > lo) & (rt < hi)])
    np.testing.assert_allclose(out.poses, resample(rt, full.poses, out.times, group,
                                                   differences=rW), atol=1e-6)
    np.testing.assert_allclose(out.scales, resample(rt, full.scales, out.times, "scale"),
                               atol=1e-7)
    W = np.asarray(out.differences)
    assert W.shape == (len(out.times) - 1, 6)
    np.testing.assert_allclose(carried(group, out.poses, W), out.poses[1:], atol=1e-9)
    mid = 0.5 * (out.times[:-1] + out.times[1:])
    i = np.searchsorted(rt, mid) - 1
    share = np.diff(out.times) / (rt[i + 1] - rt[i])
    np.testing.assert_allclose(W, share[:, None] * rW[i], atol=1e-6)


@pytest.mark.parametrize("group", ["SE3", "SO3xR3"])
@pytest.mark.parametrize("scheme", ["four_point", "cubic_bspline"])
def test_crop_between_refined_keys(group, scheme):
    keys = crop_keys(group)
    full = refine_pieces([keys], scheme, 1, group)[0]
    rt = full.times
    assert np.all(angles(full.differences) > np.radians(180))  # principal logs would fail
    lo, hi = 0.3 * rt[1] + 0.7 * rt[2], 0.6 * rt[-3] + 0.4 * rt[-2]
    out = refine_pieces([keys], scheme, 1, group, crops=[(lo, hi)])[0]
    check_crop(group, full, out, lo, hi)
    # the end keys follow the spin: the shortest geodesic puts them elsewhere
    short = resample(rt, full.poses, [lo, hi], group)
    assert np.abs(short - out.poses[[0, -1]]).max() > 1e-2
    # on refined keys: those keys themselves
    on = refine_pieces([keys], scheme, 1, group, crops=[(rt[2], rt[-3])])[0]
    np.testing.assert_array_equal(on.times, rt[2:-2])
    np.testing.assert_allclose(on.poses, full.poses[2:-2], atol=1e-12)
    np.testing.assert_allclose(on.differences, full.differences[2:-2], atol=1e-12)
    # both ends inside one refined step
    one = refine_pieces([keys], scheme, 1, group, crops=[(0.9 * rt[3] + 0.1 * rt[4],
                                                          0.2 * rt[3] + 0.8 * rt[4])])[0]
    assert len(one.times) == 2
    check_crop(group, full, one, *one.times)


@given(start=st.floats(0.0, 1.0), width=st.floats(1e-4, 1.0),
       group=st.sampled_from(["SE3", "SO3xR3"]),
       scheme=st.sampled_from(["four_point", "cubic_bspline"]))
def test_any_crop_keeps_the_refined_motion(start, width, group, scheme):
    span = CROP_T[-1] - CROP_T[0]
    lo = CROP_T[0] + span * start * (1.0 - width)
    hi = min(lo + span * width, CROP_T[-1])
    keys = crop_keys(group)
    full = refine_pieces([keys], scheme, 1, group)[0]
    out = refine_pieces([keys], scheme, 1, group, crops=[(lo, hi)])[0]
    check_crop(group, full, out, lo, hi)


def test_crops_on_whole_frames():
    keys = crop_keys("SE3")
    full = refine_pieces([keys], "four_point", 2, "SE3", placement="frames")[0]
    np.testing.assert_array_equal(full.times, np.arange(21.0))
    out = refine_pieces([keys], "four_point", 2, "SE3", placement="frames",
                        crops=[(4.0, 17.0)])[0]
    np.testing.assert_array_equal(out.times, np.arange(4.0, 18.0))
    np.testing.assert_array_equal(out.poses, full.poses[4:18])
    np.testing.assert_allclose(carried("SE3", out.poses, out.differences), out.poses[1:],
                               atol=1e-9)
    between = refine_pieces([keys], "four_point", 2, "SE3", placement="frames",
                            crops=[(4.25, 16.5)])[0]
    np.testing.assert_array_equal(between.times, np.concatenate(([4.25], np.arange(5.0, 17.0),
                                                                 [16.5])))
    check_crop("SE3", full, between, 4.25, 16.5)


def test_crops_per_sequence_and_bad_crops():
    keys = crop_keys("SO3xR3")
    other = (keys[0][:4], keys[1][:4], keys[2][:4], keys[3][:3])
    plain = refine_pieces([keys, other], "four_point", 1, "SO3xR3")
    both = refine_pieces([keys, other], "four_point", 1, "SO3xR3", crops=[None, (2.5, 9.0)])
    np.testing.assert_array_equal(both[0].times, plain[0].times)
    np.testing.assert_array_equal(both[0].poses, plain[0].poses)
    np.testing.assert_array_equal(both[0].differences, plain[0].differences)
    check_crop("SO3xR3", plain[1], both[1], 2.5, 9.0)
    end = plain[1].times[-1]
    for bad in ((-0.5, 9.0), (2.5, end + 0.5), (9.0, 2.5), (5.0, 5.0)):
        with pytest.raises(KeysError, match="crop") as err:
            refine_pieces([keys, other], "four_point", 1, "SO3xR3", crops=[None, bad])
        assert err.value.index == 1
