"""Holds and frame ranges: core.holds (refine piece by piece)."""

import numpy as np
import pytest
from oracles import se3_exp

from liesub_addon.core import refine_keys
from liesub_addon.core.holds import (
    NEIGHBOURS,
    Piece,
    hold_intervals,
    pieces,
    refine_pieces,
    span_indices,
    split_at,
)
from liesub_addon.core.keys import KeysError


def _motion(rng, n, scale_spread=0.2):
    xi = rng.normal(scale=0.4, size=(n, 6))
    P = np.stack([se3_exp(x) for x in np.cumsum(xi, axis=0)])
    S = np.exp(rng.normal(scale=scale_spread, size=(n, 3)))
    return np.arange(n, dtype=np.float64) * 4.0, P, S


def _with_hold(rng, n, a, e):
    """A motion whose keys a..e are one pose (a hold)."""
    t, P, S = _motion(rng, n)
    P[a:e + 1] = P[a]
    S[a:e + 1] = S[a]
    return t, P, S


def _angle(R0, R1):
    c = (np.einsum("...ij,...ij->...", R0, R1) - 1.0) / 2.0
    return np.arccos(np.clip(c, -1.0, 1.0))


def test_hold_intervals_finds_equal_poses(rng):
    t, P, S = _with_hold(rng, 8, 3, 5)
    still = hold_intervals(P, S)
    assert still.tolist() == [False, False, False, True, True, False, False]


def test_hold_intervals_scale_and_spin_break_a_hold(rng):
    t, P, S = _with_hold(rng, 6, 2, 3)
    S2 = S.copy()
    S2[3] *= 1.01                           # same pose, other scale: moving
    assert not hold_intervals(P, S2)[2]
    V = np.zeros((5, 6))
    V[2, 2] = 2 * np.pi                     # same pose, a keyed whole turn: moving
    assert hold_intervals(P, S)[2] and not hold_intervals(P, S, V)[2]


def test_hold_intervals_tolerance(rng):
    t, P, S = _with_hold(rng, 4, 1, 2)
    P2 = P.copy()
    P2[2, :3, 3] += 1e-9                   # below the tolerance: still a hold
    assert hold_intervals(P2, S)[1]
    P2[2, :3, 3] += 1e-3                   # well above it
    assert not hold_intervals(P2, S)[1]


def test_hold_intervals_batched(rng):
    seqs = [_with_hold(rng, 7, a, a + 2) for a in (0, 2, 4)]
    P = np.stack([s[1] for s in seqs])
    S = np.stack([s[2] for s in seqs])
    batched = hold_intervals(P, S)
    for b, (_, Pb, Sb) in enumerate(seqs):
        assert np.array_equal(batched[b], hold_intervals(Pb, Sb))


def test_pieces_are_runs():
    still = np.array([False, False, True, True, False, True, False])
    assert pieces(still, 0, 7) == [Piece(0, 2, False), Piece(2, 4, True), Piece(4, 5, False),
                                   Piece(5, 6, True), Piece(6, 7, False)]


def test_pieces_take_neighbours_but_not_across_a_hold():
    still = np.zeros(20, dtype=bool)
    assert pieces(still, 8, 12) == [Piece(8 - NEIGHBOURS, 12 + NEIGHBOURS, False)]
    assert pieces(still, 1, 12) == [Piece(0, 12 + NEIGHBOURS, False)]
    still[13] = True
    assert pieces(still, 8, 12) == [Piece(8 - NEIGHBOURS, 13, False)]
    assert pieces(still, 0, 20) == [Piece(0, 13, False), Piece(13, 14, True),
                                    Piece(14, 20, False)]


def test_span_indices():
    t = np.array([0.0, 4.0, 8.0, 12.0])
    assert span_indices(t, 4.0, 12.0) == (1, 3)
    assert span_indices(t, 3.0, 9.0) == (1, 2)
    first, last = span_indices(t, 5.0, 7.0)
    assert last < first


@pytest.mark.parametrize("scheme", ["cubic_bspline", "four_point", "chaikin", "dfh"])
def test_a_hold_stays_still_and_stretches_end_on_it(rng, scheme):
    t, P, S = _with_hold(rng, 11, 4, 6)
    out = refine_pieces([(t, P, S, None)], scheme, 3)[0]
    held = (out.times >= t[4]) & (out.times <= t[6])
    assert np.array_equal(out.poses[held], np.broadcast_to(P[4], (held.sum(), 4, 4)))
    assert np.array_equal(out.scales[held], np.broadcast_to(S[4], (held.sum(), 3)))
    # Every original key time of the hold is a key, and the stretches are open sequences
    # refined on their own: the same keys as refining them alone.
    assert np.all(np.isin(t[4:7], out.times))
    for a, e in ((0, 4), (6, 10)):
        alone = refine_keys(t[a:e + 1], P[a:e + 1], S[a:e + 1], scheme, 3)
        part = (out.times >= t[a]) & (out.times <= t[e])
        np.testing.assert_allclose(out.times[part], alone.times, atol=1e-12)
        np.testing.assert_allclose(out.poses[part], alone.poses, atol=1e-12)
        np.testing.assert_allclose(out.scales[part], alone.scales, atol=1e-12)
    assert np.all(np.diff(out.times) > 0)
    np.testing.assert_array_equal(out.poses[[0, -1]], P[[0, -1]])


def test_a_bspline_drifts_through_a_hold_without_the_split(rng):
    """The failure the split fixes: one B-spline over the whole sequence moves in a hold."""
    t, P, S = _with_hold(rng, 11, 4, 6)
    whole = refine_keys(t, P, S, "cubic_bspline", 3)
    held = (whole.times > t[4]) & (whole.times < t[6])
    assert np.max(np.abs(whole.poses[held, :3, 3] - P[4, :3, 3])) > 1e-3


def test_batched_pieces_match_one_by_one(rng):
    seqs = [(*_with_hold(rng, n, a, a + k), None) for n, a, k in
            ((9, 2, 2), (9, 5, 1), (12, 3, 3), (6, 0, 1))]
    together = refine_pieces(seqs, "four_point", 2)
    for seq, r in zip(seqs, together, strict=True):
        alone = refine_pieces([seq], "four_point", 2)[0]
        np.testing.assert_array_equal(r.times, alone.times)
        np.testing.assert_array_equal(r.poses, alone.poses)


def test_without_holds_the_whole_sequence_is_one_stretch(rng):
    t, P, S = _with_hold(rng, 9, 3, 5)
    out = refine_pieces([(t, P, S, None)], "cubic_bspline", 2, holds=False)[0]
    whole = refine_keys(t, P, S, "cubic_bspline", 2)
    np.testing.assert_allclose(out.poses, whole.poses, atol=1e-12)


def test_span_keeps_its_end_keys_and_stays_inside(rng):
    t, P, S = _motion(rng, 16)
    out = refine_pieces([(t, P, S, None)], "cubic_bspline", 3, spans=[(t[5], t[10])])[0]
    assert out.times[0] == t[5] and out.times[-1] == t[10]
    np.testing.assert_array_equal(out.poses[[0, -1]], P[[5, 10]])
    np.testing.assert_array_equal(out.scales[[0, -1]], S[[5, 10]])
    assert np.all(np.diff(out.times) > 0)
    # Continuous joins: the first and last refined steps are no bigger than the refined
    # steps elsewhere in the span.
    step = np.linalg.norm(np.diff(out.poses[:, :3, 3], axis=0), axis=1)
    assert max(step[0], step[-1]) <= 2.0 * np.median(step)
    ang = _angle(out.poses[:-1, :3, :3], out.poses[1:, :3, :3])
    assert max(ang[0], ang[-1]) <= 2.0 * np.median(ang) + 1e-12


@pytest.mark.parametrize("scheme", ["four_point", "six_point"])
def test_span_of_an_interpolatory_scheme_is_the_whole_refinement_inside(rng, scheme):
    """With 4 neighbours the keys inside the span are the same as refining the whole
    sequence (the end rule does not reach them), so the joins are as smooth as elsewhere."""
    t, P, S = _motion(rng, 20)
    out = refine_pieces([(t, P, S, None)], scheme, 3, spans=[(t[7], t[12])])[0]
    whole = refine_keys(t, P, S, scheme, 3)
    inside = (whole.times >= t[7]) & (whole.times <= t[12])
    np.testing.assert_allclose(out.times, whole.times[inside], atol=1e-12)
    np.testing.assert_allclose(out.poses, whole.poses[inside], atol=1e-9)
    np.testing.assert_allclose(out.scales, whole.scales[inside], atol=1e-9)


def test_span_between_keys_uses_the_keys_inside(rng):
    t, P, S = _motion(rng, 10)
    out = refine_pieces([(t, P, S, None)], "chaikin", 2, spans=[(t[2] - 1, t[6] + 1)])[0]
    assert out.times[0] == t[2] and out.times[-1] == t[6]


def test_span_with_a_hold(rng):
    t, P, S = _with_hold(rng, 14, 6, 8)
    out = refine_pieces([(t, P, S, None)], "cubic_bspline", 2, spans=[(t[3], t[11])])[0]
    held = (out.times >= t[6]) & (out.times <= t[8])
    assert np.array_equal(out.poses[held], np.broadcast_to(P[6], (held.sum(), 4, 4)))
    np.testing.assert_array_equal(out.poses[[0, -1]], P[[3, 11]])


def test_frames_placement_in_a_span(rng):
    t, P, S = _motion(rng, 12)
    out = refine_pieces([(t, P, S, None)], "cubic_bspline", 2, placement="frames",
                        spans=[(t[3], t[8])])[0]
    np.testing.assert_array_equal(out.times, np.arange(t[3], t[8] + 1))
    np.testing.assert_array_equal(out.poses[[0, -1]], P[[3, 8]])


def test_too_few_keys_in_a_span_names_the_sequence(rng):
    seqs = [(*_motion(rng, 6), None), (*_motion(rng, 6), None)]
    with pytest.raises(KeysError) as info:
        refine_pieces(seqs, "cubic_bspline", 2, spans=[None, (4.5, 7.5)])
    assert info.value.index == 1 and info.value.reason == "too_few_keys"


def test_stretches_of_equal_key_counts_are_one_core_call(rng, monkeypatch):
    from liesub_addon.core import holds

    calls = []
    real = holds.refine_many

    def counting(times, *args, **kw):
        calls.append(np.shape(times))
        return real(times, *args, **kw)

    monkeypatch.setattr(holds, "refine_many", counting)
    # three sequences, each: a stretch of 5 keys, a hold, a stretch of 5 keys
    seqs = [(*_with_hold(rng, 11, 4, 6), None) for _ in range(3)]
    seqs.append((*_motion(rng, 7), None))                  # one stretch of 7 keys
    refine_pieces(seqs, "cubic_bspline", 2)
    assert sorted(calls) == [(1, 7), (6, 5)]


@pytest.mark.parametrize("span", [None, (2.0, 6.0)])
def test_pieces_carry_the_spin_in_their_differences(span):
    # A whole turn about z per key (every key the same rotation): the refined differences
    # of the pieces add up to the keyed turns, where the poses alone say nothing.
    n = 7
    t = np.arange(n, dtype=np.float64)
    P = np.tile(np.eye(4), (n, 1, 1))
    P[:, 0, 3] = t                            # translation along x, one unit per key
    V = np.zeros((n - 1, 6))
    V[:, 2] = 2 * np.pi
    V[:, 3] = 1.0
    (r,) = refine_pieces([(t, P, np.ones((n, 3)), V)], "four_point", 2, group="SO3xR3",
                         spans=None if span is None else [span])
    lo, hi = (0.0, n - 1.0) if span is None else span
    assert r.differences.shape == (len(r.times) - 1, 6)
    np.testing.assert_allclose(r.differences[:, 2].sum(), 2 * np.pi * (hi - lo), atol=1e-9)
    np.testing.assert_allclose(r.differences[:, 2], 2 * np.pi * np.diff(r.times), atol=1e-9)


def test_split_at_cuts_stretches_at_the_keys_inside():
    parts = [Piece(0, 4, False), Piece(4, 6, True), Piece(6, 12, False)]
    assert split_at(parts, [2, 5, 6, 9, 12]) == [
        Piece(0, 2, False), Piece(2, 4, False), Piece(4, 6, True), Piece(6, 9, False),
        Piece(9, 12, False)]
    assert split_at(parts, []) == parts


@pytest.mark.parametrize("scheme", ["cubic_bspline", "four_point", "chaikin"])
@pytest.mark.parametrize("placement", ["subdivision", "frames"])
def test_breaks_refine_each_piece_alone_and_keep_the_break_pose(rng, scheme, placement):
    t, P, S = _motion(rng, 12)
    out = refine_pieces([(t, P, S, None)], scheme, 3, holds=False, placement=placement,
                        breaks=[[t[5], t[8] + 1e-4]])[0]
    for a, e in ((0, 5), (5, 8), (8, 11)):
        alone = refine_keys(t[a:e + 1], P[a:e + 1], S[a:e + 1], scheme, 3,
                            placement=placement)
        part = (out.times >= t[a]) & (out.times <= t[e])
        np.testing.assert_allclose(out.times[part], alone.times, atol=1e-12)
        np.testing.assert_allclose(out.poses[part], alone.poses, atol=1e-12)
    whole = refine_pieces([(t, P, S, None)], scheme, 3, holds=False, placement=placement)[0]
    # the break changes the motion (dual schemes: the key count too)
    assert whole.poses.shape != out.poses.shape or np.abs(whole.poses - out.poses).max() > 1e-6
    # a break time that is no key time cuts nothing
    none = refine_pieces([(t, P, S, None)], scheme, 3, holds=False, placement=placement,
                         breaks=[[t[5] + 1.0]])[0]
    np.testing.assert_array_equal(none.poses, whole.poses)
