"""The count search of a fit: warm starts from another fit, the bracket closed to within
``_SLACK``, the counts screened as a refinement's own, and the release tried only where an
end holds the count up."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_fit import TOL, bounce, camera, pose_errors, rigid

from liesub_addon.core import _fit_piece, _fit_solver, fit_controls


def _jittered(n=600, mm=0.3, seed=5):
    """The camera path with Gaussian jitter of ``mm`` millimetres and a tenth as many
    degrees per axis: a capture-like motion whose error is not monotone in the count."""
    t, D = camera(n)
    rng = np.random.default_rng(seed)
    R = Rotation.from_matrix(D[:, :3, :3]) * Rotation.from_rotvec(
        np.radians(mm / 10) * rng.normal(size=(n, 3)))
    return t, rigid(R.as_matrix(), D[:, :3, 3] + 1e-3 * mm * rng.normal(size=(n, 3)))


@pytest.fixture
def built(monkeypatch):
    """The control counts of every model the fit builds, in order."""
    counts = []
    init = _fit_solver.PieceModel.__init__

    def spy(self, ctx, piece, m, T=None):
        counts.append(m)
        init(self, ctx, piece, m, T)

    monkeypatch.setattr(_fit_solver.PieceModel, "__init__", spy)
    return counts


KW = dict(scheme="four_point", rounds=3, group="SO3xR3", ends="extrapolate", overhang=1)


def _cold_and_warm(built, t, D, loose_tol, tight, **kw):
    """A fit at ``loose_tol``, then at ``tight`` from the fewest (cold) and from the loose
    fit (warm): ``(loose, cold, models the cold search built, warm)``; ``built`` holds the
    warm search's models afterwards."""
    loose = fit_controls(t, D, tolerance=loose_tol, **kw)
    built.clear()
    cold = fit_controls(t, D, tolerance=tight, **kw)
    cold_models = len(built)
    built.clear()
    return loose, cold, cold_models, fit_controls(t, D, tolerance=tight, warm_start=loose,
                                                  **kw)


def test_a_warm_start_meets_the_tolerance_with_fewer_models(built):
    """Refitting at a tighter tolerance from the fit before it (as the armature hold
    does): the fit meets the new tolerance, its count within the bracket's slack of the
    cold search's, and its search builds fewer models."""
    t, D = _jittered()
    tight = (1e-3, np.radians(0.5))
    loose, cold, cold_models, warm = _cold_and_warm(built, t, D, (2e-3, np.radians(1.0)),
                                                    tight, **KW)
    assert loose.met and cold.met and warm.met
    dt, da = pose_errors(warm.refined, D)           # measured, not the fit's own figures
    assert dt.max() <= tight[0] * (1 + 1e-9) and da.max() <= tight[1] * (1 + 1e-9)
    assert loose.count < cold.count
    assert abs(warm.count - cold.count) <= max(2, int(0.03 * cold.count))
    assert len(built) < cold_models
    assert built[0] >= loose.pieces[0].times.size - 2   # from the looser count, scaled up


def test_a_warm_start_of_closed_motion_meets_the_tolerance(built):
    """A cycle (one periodic piece): the warm search starts from the looser fit's count,
    scaled up for the tighter tolerance, and ends within the slack of the cold search's,
    building no more models."""
    n = 240
    u = np.arange(n) / n
    p = np.stack([np.cos(2 * np.pi * u), np.sin(2 * np.pi * u), 0.2 * np.sin(6 * np.pi * u)],
                 axis=1)
    turn = np.outer(2 * np.pi * u, [0, 0, 1]) + np.outer(0.2 * np.sin(4 * np.pi * u),
                                                          [1, 0, 0])
    t, D = np.arange(float(n)), rigid(Rotation.from_rotvec(turn).as_matrix(), p)
    kw = dict(scheme="cubic_bspline", rounds=3, group="SO3xR3", closed=True)
    loose, cold, cold_models, warm = _cold_and_warm(built, t, D, (5e-3, np.radians(1.0)),
                                                    (1e-3, np.radians(0.2)), **kw)
    assert loose.closed and warm.closed and cold.met and warm.met
    assert loose.count < cold.count and abs(warm.count - cold.count) <= 2
    assert loose.count < built[0] <= cold.count and len(built) <= cold_models


def test_a_warm_start_from_a_fit_of_other_frames_is_refused():
    t, D = camera(80)
    other = fit_controls(t[:60], D[:60], **KW)
    with pytest.raises(TypeError, match="same 80 dense frames"):
        fit_controls(t, D, warm_start=other, **KW)
    with pytest.raises(TypeError, match="warm_start"):
        fit_controls(t, D, warm_start=12, **KW)


def test_the_bracket_stops_within_its_slack_of_a_failing_count():
    """The count found has a failing count within ``_SLACK`` below it (at least the count
    one below): the search stops there, not at the last control."""
    t, D = _jittered(900)
    r = fit_controls(t, D, "four_point", 3, "SO3xR3", tolerance=(1e-3, np.radians(0.5)),
                     ends="extrapolate")
    assert r.met and len(r.pieces) == 1
    slack = max(1, int(_fit_piece._SLACK * r.count))
    below = [fit_controls(t, D, "four_point", 3, "SO3xR3", ends="extrapolate",
                          tolerance=(1e-3, np.radians(0.5)), count=r.count - k).met
             for k in range(1, slack + 1)]
    assert not all(below)


def test_aligned_counts_with_rounds_are_those_a_refinement_reproduces():
    t = np.arange(97.0)        # 96 intervals: 2^5 * 3
    every = _fit_piece._aligned_counts(t, False, 2, 97)
    assert every == [d + 1 for d in (1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48)]
    # three rounds: 8 frames per control interval, a divisor of 8, or a multiple of 8
    assert _fit_piece._aligned_counts(t, False, 2, 97, rounds=3) == [
        d + 1 for d in (1, 2, 3, 4, 6, 12, 24, 48)]
    # no rounds: the controls are played as they are, every aligned count stays
    assert _fit_piece._aligned_counts(t, False, 2, 97, rounds=0) == every
    # (exact refinements still recovered through this screen: tests/core/test_model.py)


def test_limit_frame_says_where_fewer_controls_miss():
    t, D = _jittered(400)
    r = fit_controls(t, D, "four_point", 3, "SO3xR3", tolerance=(1e-3, np.radians(0.5)),
                     ends="extrapolate")
    (piece,) = r.pieces
    assert 0 <= piece.limit_frame < len(t)
    given = fit_controls(t, D, "four_point", 3, "SO3xR3", ends="extrapolate", count=r.count)
    assert given.pieces[0].limit_frame is None        # no count searched


def test_the_release_is_tried_only_where_an_end_holds_the_count_up(monkeypatch):
    """Bounces with steady keyed frames before the release, turning all along, with a
    sharp turn in the last flight: the first piece misses at fewer controls near the
    release, so its first steps are tried (and split off); the last piece misses at fewer
    controls at the sharp turn, far from its end, and its end is not tried."""
    t, D = bounce(n=220, contacts=(30, 75, 110))
    p = D[:, :3, 3].copy()
    v = p[4] - p[3]
    p[:3] = p[3] - np.outer(3 - np.arange(3), v)
    D = D.copy()
    D[:, :3, 3] = p
    turn = 0.3 * np.sin(t / 9) + 0.05 * np.exp(-(((t - 165) / 3) ** 2))
    D[:, :3, :3] = Rotation.from_rotvec(np.outer(turn, [0, 0, 1])).as_matrix()
    tried = []
    fit_end = _fit_piece.fit_end

    def spy(ctx, piece, count, most=None, near=None):
        if most is not None:        # the rest of a piece with its end steps split off
            tried.append((int(piece["first"]), int(piece["last"])))
        return fit_end(ctx, piece, count, most, near)

    monkeypatch.setattr(_fit_piece, "fit_end", spy)
    r = fit_controls(t, D, "four_point", 3, "SO3xR3", tolerance=TOL, ends="extrapolate")
    assert r.met and r.pieces[0].last in (1, 2, 3) and r.pieces[0].last in r.splits
    last = r.pieces[-1]
    assert last.first == 110 and abs(last.limit_frame - 165) <= 3
    assert tried and all(a < 4 for a, _ in tried)     # the first piece's end only
