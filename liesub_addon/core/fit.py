"""Fitting control poses to dense motion: the inverse of refinement.

:func:`fit_controls` finds control poses ``C`` at control times ``T`` whose refinement (the
scheme, rounds and group of ``refine_many``, followed along the geodesics between refined
poses as ``placement="frames"`` does) passes within a tolerance of every dense pose ``D_j``.

- Residuals: ``r_j = log(D_j^-1 R_j(C))`` in SO(3) x R3 (the rotation vector of
  ``R_Dj^T R_Rj`` and ``t_Rj - t_Dj``), each part divided by its tolerance, whatever group
  refines. Levenberg-Marquardt over right perturbations ``C_i exp(delta_i)``.
- Jacobian: forward differences in one batched refinement. A control moves only the frames
  under its basis function (the linear rule on unit impulses, widened by one control on each
  side because ``v_i`` involves ``C_i`` and ``C_{i+1}``); controls whose frames do not
  overlap share one sequence of the batch ("colours"): ``6 * colours`` evaluations.
- Normal equations: block-banded (a frame sees a few consecutive controls), accumulated
  and solved by block elimination (:mod:`._banded`), in SO(3) x R3 apart for rotations
  and translations; linear in the controls. Closed motion keeps the dense ones.
- Many items: :func:`fit_many`; ``progress=`` and ``cancel=`` (:class:`FitCancelled`).
- Initial guess: the dense motion at the control times. Interpolatory schemes start (nearly)
  at the answer; B-spline controls lie off the motion and the solver moves them there.
- Control times: uniform over each piece (open) or one period (closed, phased so that the
  first refined pose falls on the first dense frame). Open pieces keep the first and last
  dense poses as fixed end controls, so pieces share their end poses. ``spacing="adaptive"``
  (open pieces): start uniform and halve every control interval holding a frame out of
  tolerance, the worst first when fewer halvings fit within the piece's frames; if the
  tolerance still fails at as many controls as frames, the uniform search takes over. This
  helps B-splines near the ends, while interpolatory schemes on uneven times wiggle and need
  more controls.
- Control count: ``count=N`` exactly; otherwise the fewest uniform controls meeting the
  tolerance on every frame, by a power-law prediction from the worst errors, then a bracket.
- Spins: the dense motion's difference vectors (principal logs of consecutive dense steps, or
  ``differences``) are followed: ``path_differences`` of the dense motion over each control
  interval fixes that control difference's branch, and every iterate takes the branch nearest
  it (``log_near``), never the principal logarithm across a half turn.
- Impacts (:func:`find_impacts`): frames where the finite-difference linear or angular
  velocity jumps beyond its local trend (a running median of the changes, which removes
  gravity) by more than ``impact_threshold`` times the RMS speed, and by more than the
  tolerance can see (twice the tolerance per frame step: a body at rest has a tiny RMS
  speed, and its noise would count); the frames next to an impact with jumps above half the
  threshold are impacts too (a contact between frames, or over a few). Each piece between
  impacts is fitted on its own, the split pose ending one piece and starting the next. A
  motion with impacts may also be split one to three steps from its first or last frame,
  where that saves controls (a body released from a few keyed frames). With
  ``ends="extrapolate"`` (interpolatory schemes) a piece keeps its acceleration up to its
  end poses: free flight between contacts takes a few controls, where the reflected ends
  (no acceleration at the split poses) need many.
- Controls past the ends (``overhang=k``, open motion): ``k`` free controls before the first
  and after the last dense frame, at the spacing of the end interval, and the control on
  the end frame free too; the refinement is followed over the dense frames only (cropped,
  ``refine_pieces(crops=...)``), so the end rule acts outside them and a B-spline keeps its
  full order up to the ends. Not at splits and not at a rest. A piece that overhangs is
  also fitted without it (below the overhanging count); the fewer controls win.
- Noise (``above_noise=True``, a capture's jitter, :func:`noise_level`): the tolerance is
  counted from the noise's worst, and an impact must stand out of the noise as well.
- Rests (open motion): a run of at least 8 frames within half the tolerance of one pose
  (a body lying still) is a piece of its own, so that it takes two controls (the geodesic
  between its end poses) and the moving piece before it keeps its controls where it moves.

The motion is checked in :mod:`._fit_input`, each piece's count searched and its ends fitted
in :mod:`._fit_piece`, and each count solved in :mod:`._fit_solver`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._fit_input import DEFAULT_TOLERANCE, check_input, check_tolerance
from ._fit_piece import FitPiece, fit_end, released
from ._fit_solver import FitCancelled, FitContext
from .groups import SO3, get_group
from .impacts import closed_velocity_jumps, velocity_jumps
from .impacts import visible_jump as _visible
from .noise import Noise, measure_noise, noise_level
from .schemes import get_scheme
from .subdivide import round_rules as _rules

__all__ = ["FitCancelled", "FitPiece", "FitResult", "Noise", "default_overhang", "fit_controls",
           "fit_many", "find_impacts", "noise_level"]

#: The fewest frames of a rest that is fitted as a piece of its own (see :func:`_rests`).
_REST_FRAMES = 8


@dataclass(slots=True)
class FitResult:
    """What :func:`fit_controls` found.

    ``times (m,)``, ``poses (m, 4, 4)`` and ``differences`` (spin-aware, ``p_{i+1} = p_i
    exp(v_i)``; ``(m-1, 6)`` open, ``(m, 6)`` closed) are the control poses of all pieces in
    order, each split pose once. Refine each piece of ``pieces`` on its own (open) to get
    ``refined``, the refined motion at the dense frames. ``error_translation`` /
    ``error_rotation`` (radians) are the worst errors, at dense frame index
    ``frame_translation`` / ``frame_rotation`` (times ``time_translation`` /
    ``time_rotation``); ``errors_translation`` / ``errors_rotation`` hold every frame's.
    ``splits`` are the dense frame indices where the motion was split at impacts (and where
    a body is released near the motion's ends, see :func:`._fit_piece.released`); ``rests``
    ``(k, 2)`` the first and last dense frame of each rest (open motion: a run of frames that
    stays within half the tolerance of one pose), each fitted as a piece of its own (two
    controls, when its end poses' geodesic holds it within the tolerance). ``met``:
    the tolerance holds on every dense frame. ``iterations``: Levenberg-Marquardt steps taken,
    over every control count tried. ``closed``: the controls form one periodic sequence of
    ``period``; a periodic motion split at impacts gives open pieces instead, from the first
    split around to it again (times past the period continue by ``period``).
    ``tolerance`` (translation, rotation in radians) is the tolerance the fit met or missed:
    the one asked for, plus the noise's worst with ``above_noise``; ``asked`` the one asked
    for; ``noise`` the :class:`~.noise.Noise` of the dense poses.
    """

    times: np.ndarray
    poses: np.ndarray
    differences: np.ndarray
    refined: np.ndarray
    error_translation: float
    error_rotation: float
    frame_translation: int
    frame_rotation: int
    time_translation: float
    time_rotation: float
    errors_translation: np.ndarray
    errors_rotation: np.ndarray
    iterations: int
    splits: np.ndarray
    pieces: tuple
    met: bool
    closed: bool
    period: float | None
    rests: np.ndarray
    tolerance: tuple
    noise: Noise
    asked: tuple = ()

    @property
    def count(self) -> int:
        return len(self.times)


# ----------------------------------------------------------------------------- impacts
def find_impacts(times, poses, threshold=0.5, group="SE3", differences=None, min_frames=4,
                 tolerance=None):
    """Dense frame indices where the motion's velocity jumps (impacts, contacts).

    At frame ``j`` the velocity changes by ``dv_j = v_j - v_{j-1}`` (finite differences of the
    world linear and angular velocity over each step). The jump is the part of ``dv_j``
    beyond the running median of ``dv`` over five frames, relative to the motion's RMS speed
    (linear and angular each on their own); frames where it exceeds ``threshold`` and is a
    local maximum are impacts. Impacts closer than ``min_frames - 1`` frames to each other or
    to the ends are dropped (the weaker first). A contact that falls between two frames, or
    lasts a few (rolling, sliding), changes the velocity at each of them: the frames next to
    an impact whose jumps exceed half the threshold are impacts too (grown as edges are with
    hysteresis), so that each step of the contact is a piece of its own and the free motion
    on either side stays smooth. With ``tolerance`` (translation, rotation in
    radians) a jump counts only where the tolerance can see it
    (:func:`.impacts.visible_jump`): a
    motion that barely moves has a small RMS speed, and its noise would otherwise count.
    """
    G = get_group(group)
    t, P, V, _ = check_input(times, poses, G, False, None, differences)
    floor = None if tolerance is None else _visible(t, check_tolerance(tolerance))
    return velocity_jumps(t, P, V, float(threshold), int(min_frames), floor)


def _rests(t, P, tol, splits):
    """Runs where the motion rests: ``(k, 2)`` first and last dense frame of each run of at
    least :data:`_REST_FRAMES` frames whose every pose lies within half the tolerance of the
    run's last pose (so the geodesic between the run's end poses, two controls, passes
    within the tolerance of every frame: exactly so in SO(3) x R3, where its translation is
    the straight line; the fit checks, and adds controls if not). Each run is fitted as a
    piece of its own; a run's end
    closer than ``_REST_FRAMES // 2`` frames to an impact or a motion end is moved there."""
    n = len(t)
    R = P[:, :3, :3]
    step_t = np.linalg.norm(P[1:, :3, 3] - P[:-1, :3, 3], axis=1)
    step_r = np.linalg.norm(SO3.log(np.matmul(np.swapaxes(R[:-1], -1, -2), R[1:])), axis=1)
    still = np.concatenate(([False], (step_t <= 0.5 * tol[0]) & (step_r <= 0.5 * tol[1]),
                            [False]))
    edges = np.flatnonzero(np.diff(still.astype(np.int8)))
    ends = np.concatenate(([0, n - 1], splits))
    out = []
    for a, b in zip(edges[::2], edges[1::2], strict=True):  # still steps a..b-1: frames a..b
        if b - a + 1 < _REST_FRAMES:
            continue
        d_t = np.linalg.norm(P[a:b + 1, :3, 3] - P[b, :3, 3], axis=1)
        d_r = np.linalg.norm(SO3.log(np.matmul(np.swapaxes(R[a:b + 1], -1, -2), R[b])),
                             axis=1)
        far = np.flatnonzero((d_t > 0.5 * tol[0]) | (d_r > 0.5 * tol[1]))
        a = a + int(far[-1]) + 1 if far.size else a
        if b - a + 1 < _REST_FRAMES:
            continue
        near = np.abs(ends[:, None] - np.array([a, b])[None]) < _REST_FRAMES // 2
        a = int(ends[near[:, 0]][0]) if near[:, 0].any() else a
        b = int(ends[near[:, 1]][0]) if near[:, 1].any() else b
        out.append((a, b))
    return np.array(out, dtype=np.intp).reshape(-1, 2)


def default_overhang(scheme) -> int:
    """The controls past each end that free a scheme's refinement from its end rule over the
    dense frames: an interpolatory scheme, 1 (the end interval's own pair of ghosts is then
    followed by a control); an approximating scheme, half its mask beyond the point it
    keeps, ``ceil((len(mask) - 3) / 2)`` and at least 1 (cubic B-spline 1, degree 4 and 5
    2): the ghost points past those no longer reach the dense frames but through a round's
    spread."""
    sch = get_scheme(scheme)
    if sch.is_interpolatory:
        return 1
    return max(1, math.ceil((len(sch.mask) - 3) / 2))


def fit_controls(times, poses, scheme="cubic_bspline", rounds=3, group="SE3", closed=False,
                 tolerance=None, count=None, period=None, differences=None, impacts=True,
                 impact_threshold=0.5, spacing="uniform", max_iterations=30, ends="reflect",
                 max_turn=None, overhang=0, above_noise=False, noise=None, progress=None,
                 cancel=None, warm_start=None):
    """Control poses whose refinement reproduces dense motion (see the module docstring).

    Parameters
    ----------
    times, poses : arrays ``(n,)``, ``(n, 4, 4)``
        The dense motion: increasing times (frames), rigid poses.
    scheme, rounds, group
        How the controls are refined (``group`` ``"SE3"`` or ``"SO3xR3"``).
    closed, period
        Periodic motion (``period`` defaults to the span plus the median frame step).
    tolerance : (translation, rotation in radians)
        Default 1e-3 (1 mm in metres) and 0.5 degrees. Without ``count`` the fewest uniform
        controls that meet it on every dense frame are sought; with ``count`` it only weights
        rotation against translation.
    count : int, optional
        Exactly this many controls in all (split poses counted once).
    differences : ``(n-1, 6)`` open or ``(n, 6)`` closed, optional
        Difference vectors between consecutive dense poses (spins faster than half a turn
        per frame); default principal logarithms.
    impacts, impact_threshold
        Split at velocity jumps (:func:`find_impacts`, at ``tolerance``); ``impacts=False``
        never splits at impacts (rests are pieces of their own all the same).
    spacing : {"uniform", "adaptive"}
        Control times of an open piece searched for a tolerance: uniform, or halving the
        control intervals that hold frames out of tolerance.
    max_iterations : int
        Levenberg-Marquardt steps per control count tried.
    ends : {"reflect", "extrapolate"}
        The refinement's end rule at the ends of every open piece
        (:func:`~.subdivide.subdivide`); ``"extrapolate"`` (interpolatory schemes) lets
        each piece accelerate up to its end poses, so that free flight between impacts
        takes few controls.
    max_turn : float, optional
        The most (radians) the dense path may turn between two consecutive controls: keys
        that store a rotation as a quaternion hold less than a whole turn between two keys
        (half a turn read the short way), so controls written as such keys must not turn
        further. Default: no limit (SE3 keeps its own 0.9 pi).
    overhang : int
        Controls past each end of an open motion, at the spacing of the end interval (not
        at splits, and not at a rest). They are free like the others, and so is the
        control on the end frame: the refinement is then followed only over the dense
        times, ``times[0] .. times[-1]`` (``refine_pieces(crops=...)``). The end rule
        no longer bends the motion near its ends: a B-spline keeps its full order of
        approximation up to them. Counted in ``count`` and in the result's ``count``.
    above_noise : bool
        Count the tolerance from the noise of the dense poses (the jitter of a capture,
        :func:`noise_level`): every dense pose may then be off by the tolerance plus the
        noise's worst, the distance some pose's noise alone reaches, so that the fit follows
        the motion, not its noise; impacts must stand out of the noise as well. The result's
        ``tolerance`` is the tolerance used, its ``noise`` the noise measured either way.
    noise : Noise, optional
        The noise to count instead of the one measured on ``poses``: :func:`noise_level` of
        other poses (the dense keys, when ``poses`` are made from them with a smooth
        correction whose kinks would read as noise).
    progress : callable, optional
        ``progress(fraction)``, called with the share of the pieces fitted so far
        (0 to 1).
    cancel : callable, optional
        ``cancel()`` is asked before every control count tried and every solver step;
        when it returns True the fit stops with :class:`FitCancelled` and returns nothing.
    warm_start : FitResult, optional
        A fit of the same dense frames (at another tolerance, say): each piece's count
        search starts from the controls that fit spends on the piece's frames (scaled by
        the square root of the ratio of the two tolerances), and steps down or grows from
        there, instead of growing from the fewest. The result is a fit
        at this call's own settings; only the counts tried differ.
    """
    G = get_group(group)
    if not G.rigid:
        raise ValueError(f"fitting refines rigid poses in SE3 or SO3xR3, not {G.name}")
    sch = get_scheme(scheme)
    if isinstance(rounds, bool) or not isinstance(rounds, (int, np.integer)) or rounds < 0:
        raise ValueError(f"rounds must be an int >= 0, got {rounds!r}")
    closed = bool(closed)
    t, P, V, period = check_input(times, poses, G, closed, period, differences)
    tol = check_tolerance(DEFAULT_TOLERANCE if tolerance is None else tolerance)
    n = len(t)
    if noise is None:   # without the frames of the contacts that stand out of it
        noise = measure_noise(t, P, V, tol, float(impact_threshold),
                              period if closed else None)
    elif not isinstance(noise, Noise):
        raise TypeError(f"noise must be a Noise (see noise_level), got {type(noise).__name__}")
    seen = tol  # the tolerance an impact must stand out of
    if above_noise:
        tol = (tol[0] + noise.worst_translation, tol[1] + noise.worst_rotation)
        seen = (tol[0] + noise.worst_translation, tol[1] + noise.worst_rotation)
    if isinstance(overhang, bool) or not isinstance(overhang, (int, np.integer)) or \
            overhang < 0:
        raise ValueError(f"overhang must be an int >= 0, got {overhang!r}")
    overhang = 0 if closed else int(overhang)
    lo = 3 if closed else 2 + 2 * overhang
    if count is not None:
        if isinstance(count, bool) or not isinstance(count, (int, np.integer)):
            raise ValueError(f"count must be an int, got {count!r}")
        if not lo <= count <= n + 2 * overhang:
            raise ValueError(f"count must lie between {lo} and the number of dense frames "
                             f"({n}{f' plus 2 x {overhang} overhanging' if overhang else ''})"
                             f", got {count}")
    if spacing not in ("adaptive", "uniform"):
        raise ValueError(f"spacing must be 'adaptive' or 'uniform', got {spacing!r}")
    ctx = FitContext(G, sch, int(rounds), closed, period, tol, count is not None, max_iterations)
    ctx.spacing = spacing
    ctx.ends = _rules(sch, ends).ends  # checked against the scheme
    if max_turn is not None:
        max_turn = float(max_turn)
        if not (math.isfinite(max_turn) and max_turn > 0):
            raise ValueError(f"max_turn must be a positive angle, got {max_turn!r}")
    ctx.max_turn = max_turn
    if cancel is not None and not callable(cancel):
        raise TypeError(f"cancel must be callable, got {type(cancel).__name__}")
    if progress is not None and not callable(progress):
        raise TypeError(f"progress must be callable, got {type(progress).__name__}")
    if warm_start is not None and not (isinstance(warm_start, FitResult)
                                       and len(warm_start.errors_translation) == len(t)):
        raise TypeError("warm_start must be the FitResult of a fit of the same "
                        f"{len(t)} dense frames")
    ctx.cancel = cancel
    ctx.check()
    splits = np.zeros(0, dtype=np.intp)
    if impacts:
        floor = _visible(t, seen)
        splits = (closed_velocity_jumps(t, P, V, period, float(impact_threshold), floor)
                  if closed else velocity_jumps(t, P, V, float(impact_threshold), 4, floor))
    rests = np.zeros((0, 2), dtype=np.intp) if closed else _rests(t, P, tol, splits)
    inside = ((splits[:, None] > rests[:, 0]) & (splits[:, None] < rests[:, 1])).any(axis=1)
    splits = splits[~inside]  # a rest has no impacts
    cuts = np.union1d(splits, rests[(rests > 0) & (rests < n - 1)])
    t0 = t
    if len(cuts) == 0:
        pieces = [dict(t=t, D=P, V=V, first=0, last=n - 1)]
    else:
        if closed:  # one open motion from the first split around to it again
            s0 = int(splits[0])
            order = np.concatenate((np.arange(s0, n), np.arange(0, s0 + 1)))
            t = np.concatenate((t[s0:], t[: s0 + 1] + period))
            P, V = P[order], np.concatenate((V[s0:], V[:s0]))
            bounds = np.append(np.sort((splits - s0) % n), n)
        else:
            bounds = np.concatenate(([0], cuts, [n - 1]))
        ctx.closed = False
        pieces = [dict(t=t[a:b + 1], D=P[a:b + 1], V=V[a:b], first=a, last=b)
                  for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
    if overhang:  # the motion's own ends, unless a rest ends it there
        rest = {(int(a), int(b)) for a, b in rests}
        if (pieces[0]["first"], pieces[0]["last"]) not in rest:
            pieces[0]["lead"] = overhang
        if (pieces[-1]["first"], pieces[-1]["last"]) not in rest:
            pieces[-1]["trail"] = overhang
    extras = [p.get("lead", 0) + p.get("trail", 0) for p in pieces]
    counts = ([None] * len(pieces) if count is None else
              [c + e for c, e in zip(_share(count - sum(extras),
                                            [p["last"] - p["first"] + 1 for p in pieces]),
                                     extras, strict=True)])
    fitted = []
    for k, (p, c) in enumerate(zip(pieces, counts, strict=True)):
        near = None if c is not None or warm_start is None or (closed and len(splits)) \
            else _near(warm_start, t0, p["first"], p["last"], tol) + extras[k]
        fitted.append(fit_end(ctx, p, c, near=near))
        if progress is not None:
            progress((k + 1) / len(pieces))
    if count is None and len(splits) and not closed:  # a motion with impacts: its two ends
        pieces, fitted, cut = released(ctx, pieces, fitted)
        splits = np.union1d(splits, cut).astype(np.intp)
    done = tuple(f[0] for f in fitted)
    R, et, er = (np.concatenate([f[k][:-1] for f in fitted[:-1]] + [fitted[-1][k]])
                 for k in (1, 2, 3))
    if len(splits) and closed:  # back to the original frame order (the closing frame drops)
        back = np.empty(n, dtype=np.intp)
        back[order[:-1]] = np.arange(n)
        R, et, er = R[back], et[back], er[back]
        done = tuple(FitPiece(int(order[p.first]), int(order[p.last]), p.times, p.poses,
                              p.differences, p.iterations, p.met,
                              p.limit_frame if p.limit_frame is None or p.limit_frame < 0
                              else int(order[p.limit_frame])) for p in done)
    cat = [p.times[:-1] for p in done[:-1]] + [done[-1].times]
    pos = [p.poses[:-1] for p in done[:-1]] + [done[-1].poses]
    ft, fr = int(np.argmax(et)), int(np.argmax(er))
    return FitResult(
        np.concatenate(cat), np.concatenate(pos),
        np.concatenate([p.differences for p in done]), R, float(et[ft]), float(er[fr]), ft,
        fr, float(t0[ft]), float(t0[fr]), et, er, sum(p.iterations for p in done),
        np.asarray(splits, dtype=np.intp), done, all(p.met for p in done),
        closed and len(splits) == 0, period, rests, tol, noise,
        check_tolerance(DEFAULT_TOLERANCE if tolerance is None else tolerance))


def fit_many(items, progress=None, cancel=None, **options):
    """:func:`fit_controls` of many items: ``items`` a sequence of dicts of its arguments
    (each with ``times`` and ``poses``; any other argument of its own), ``options`` the
    arguments shared by all (an item's own win). Returns the :class:`FitResult` of each
    item, in order, each equal to ``fit_controls(**{**options, **item})``.

    ``progress(fraction)`` reports the share done over all items (by their dense frames);
    ``cancel()`` is asked as in :func:`fit_controls`: True stops every fit with
    :class:`FitCancelled` and nothing is returned. A ``ValueError`` names the item (its
    ``label``, when given, else its index).
    """
    items = list(items)
    if cancel is not None and not callable(cancel):
        raise TypeError(f"cancel must be callable, got {type(cancel).__name__}")
    sizes = np.array([len(np.asarray(it.get("times", ()))) for it in items], dtype=float)
    total = max(float(sizes.sum()), 1.0)
    done = np.concatenate(([0.0], np.cumsum(sizes))) / total
    out = []
    for i, item in enumerate(items):
        args = {**options, **{k: v for k, v in item.items() if k != "label"}}
        if progress is not None:
            args["progress"] = (lambda f, i=i: progress(float(done[i] + f * (done[i + 1]
                                                                         - done[i]))))
        try:
            out.append(fit_controls(cancel=cancel, **args))
        except ValueError as err:
            raise ValueError(f"{item.get('label', f'item {i}')}: {err}") from err
    return out


def _near(warm, t, first, last, tol):
    """The controls the fit ``warm`` of the dense times ``t`` spends on the dense frames
    ``first .. last``: its pieces' control intervals in proportion to the frames they share
    with them, plus one, its overhang left out; at the tolerance ``tol``, the intervals
    scaled by the square root of the larger ratio of the tolerances (between a noisy
    motion's count, which grows about as that ratio, and a smooth one's, as its fourth
    root)."""
    ratio = max(warm.tolerance[0] / tol[0], warm.tolerance[1] / tol[1]) ** 0.5
    if warm.closed:
        return max(3, round(len(warm.times) * ratio))
    share = 0.0
    for p in warm.pieces:
        inner = int(np.count_nonzero((p.times >= t[p.first]) & (p.times <= t[p.last])))
        both = min(last, p.last) - max(first, p.first)
        if both > 0:
            share += (inner - 1) * both / max(p.last - p.first, 1)
    return max(2, round(share * ratio) + 1)


def _share(count, sizes):
    """Split ``count`` controls (shared ends counted once) over pieces of ``sizes`` frames,
    in proportion to their frames, at least 2 and at most ``sizes`` each."""
    if count is None:
        return [None] * len(sizes)
    k, sizes = len(sizes), np.asarray(sizes)
    total = count + k - 1  # the shared ends counted in both pieces
    if total < 2 * k:
        raise ValueError(f"count {count} is too small for {k} pieces (at least {k + 1})")
    share = np.minimum(np.maximum(2, (total * sizes) // sizes.sum()), sizes)
    while share.sum() != total:  # one control at a time to or from the best-suited piece
        up = share.sum() < total
        room = np.where(share < sizes if up else share > 2, sizes / share, np.nan)
        share[int(np.nanargmax(room) if up else np.nanargmin(room))] += 1 if up else -1
    return share.tolist()
