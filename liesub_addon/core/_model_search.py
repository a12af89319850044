"""The stages of :func:`.model.choose_model`'s search, on the state of one run (its
``Search``): the exact-refinement probes, the screen (on a subsample of long motion) and the
final fits, with the constants that prune them (see :mod:`.model` for the stages).

Public names, imported by :mod:`.model`: :func:`rank_key`, :func:`exact_refinement`,
:func:`screen_step`, :func:`screen` and :func:`finals`.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

#: A dense motion this much longer (frames) is screened on every k-th frame.
SCREEN_FRAMES = 400
#: Frames the screen keeps at least (every k-th frame: k = frames // SCREEN_KEEP).
SCREEN_KEEP = 200
#: Models of the SO(3) x R3 screen whose SE(3) twins are screened first.
SE3_SCREENED = 2
#: A model is not searched when, fitted at one control fewer than the best screened count
#: (:data:`PRUNE_ITERATIONS` steps), its worst error is above this many tolerances: its
#: count can no longer win.
PRUNE = 3.0
PRUNE_ITERATIONS = 4
#: Models screened at other rounds than 3.
ROUNDS_SCREENED = 2
#: Rounds tried (the option table's range is 1 to 8).
ROUNDS = (2, 3, 4, 5, 6)
#: A screened model is fitted on every frame while its screened numbers are at most this
#: share above the best final numbers.
MARGIN = 0.15
#: Most models fitted on every frame after a screen.
FINALS = 3
#: A model whose worst error is at most this share of the tolerance, or within
#: :data:`PRECISION` of the dense poses, reproduces them: they are its refinement.
EXACT = 1e-6
#: The precision of dense poses read from keys: single precision (about 6e-8 relative) with
#: room for a few roundings; translation relative to the largest location (plus one), and
#: rotation in radians.
PRECISION = 1e-6
#: Levenberg-Marquardt steps of an exact-refinement probe: an exact refinement converges
#: quadratically, to within :data:`NEAR` of the tolerance in 4 steps (to 1e-3 of it in 3
#: on most of the sharp random motions of the tests); a probe that gets there is converged
#: to the end (it holds the tolerance, and is a candidate, whether exact or not).
PROBE_ITERATIONS = 4
NEAR = 0.5


def rank_key(trial, order, count=None):
    """Sort key of a trial: met first, then the fewest numbers, the fewest rounds (the
    cheaper refinement), the smallest error, the earlier candidate. With a given ``count``
    every trial stores the same numbers: the smallest error wins."""
    if count is not None:
        return (not trial.met, trial.error, trial.model.rounds, order)
    return (not trial.met, trial.numbers, trial.model.rounds, trial.error, order)


def exact_refinement(search, base, keep):
    """The trial of a model whose refinement the dense poses are (see :mod:`.model`), or
    None. Probes the counts of uniform dense times that are a refinement's, the fewest
    controls first."""
    t, n, closed = search.t, len(search.t), search.closed
    h = np.diff(t)
    if not np.all(np.abs(h - h[0]) <= 1e-9 * max(1.0, abs(h[0]))):
        return None
    probes = []
    for r in ROUNDS:
        span = n if closed else n - 1
        if span % 2 ** r:
            continue
        m = span // 2 ** r + (0 if closed else 1)
        if m < (3 if closed else 2):
            continue
        # controls past the ends: the dense frames are the refinement's middle, cropped
        probes += [(m + 2 * model.overhang, model.with_rounds(r)) for model in base]
    probes.sort(key=lambda p: p[0])  # stable: the candidates' order within a count
    # SO(3) x R3 first: its rotations are refined as SE(3)'s are (the rotation part of the
    # log-exp rule in SE(3) is the rule in SO(3)), and fitted apart from its translations:
    # an SE(3) model is probed only where its SO(3) x R3 twin got the rotations exactly
    rotations = {}
    for m, model in sorted(probes, key=lambda p: (p[0], p[1].group != "SO3xR3")):
        twin = (m, model.with_group("SO3xR3"))
        if model.group == "SE3" and twin in rotations and rotations[twin] > NEAR:
            continue
        trial, fit = search.fit(model, "exact", count=m, impacts=False,
                                max_iterations=PROBE_ITERATIONS)
        if trial is None:
            continue
        if model.group == "SO3xR3":
            rotations[(m, model)] = trial.error_rotation / fit.tolerance[1]
        if trial.error <= NEAR:  # converging on it: to the end
            again, fit2 = search.fit(model, "polish", count=m, impacts=False)
            if again is not None and again.error <= trial.error:
                trial, fit = again, fit2
            if _reproduces(search, trial):
                return keep(trial, fit)
        if trial.met:  # a candidate like the others
            keep(trial, fit)
    return None


def _reproduces(search, trial) -> bool:
    """The trial's refinement reproduces the dense poses (:data:`EXACT`, :data:`PRECISION`)."""
    tol = search.kwargs["tolerance"]
    extent = 1.0 + float(np.abs(search.P[:, :3, 3]).max())
    return (trial.error_translation <= max(EXACT * tol[0], PRECISION * extent)
            and trial.error_rotation <= max(EXACT * tol[1], PRECISION))


def screen_step(t, V, closed) -> int:
    """Every how many frames the screen fits: 1 up to :data:`SCREEN_FRAMES` frames; else
    keeping :data:`SCREEN_KEEP` frames at least, and fewer than a quarter turn (summed) per
    step of the subsample, so that its principal logarithms follow the dense path."""
    n = len(t)
    if n <= SCREEN_FRAMES:
        return 1
    k = max(1, n // SCREEN_KEEP)
    turn = np.linalg.norm(V[:, :3], axis=1)
    while k > 1:
        c = np.concatenate(([0.0], np.cumsum(turn)))
        idx = _subsample(n, k, closed)
        ends = np.append(idx, n) if closed else idx
        if np.max(c[np.minimum(ends[1:], len(turn))] - c[ends[:-1]]) < 0.5 * math.pi:
            return k
        k //= 2
    return 1


def _subsample(n, k, closed):
    """Every ``k``-th frame index (open: and the last)."""
    idx = np.arange(0, n, k)
    if not closed and idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    return idx


def screen(search, base, every, keep, order, exact=None):
    """The screened trials, best first (see :mod:`.model`: stage 2); ``exact``: the trial of
    an exact refinement, the count to beat."""
    if every > 1:
        idx = _subsample(len(search.t), every, search.closed)
        sub = dict(t=search.t[idx], P=search.P[idx], differences=None)
    else:
        sub = {}
    count = search.count

    def rank(trials):
        return sorted((tr for tr in trials if tr is not None),
                      key=lambda tr: rank_key(tr, order.get(tr.model.with_rounds(3), 0), count))

    def run(model):
        lead = rank([tr for tr in search.trials if tr.stage == "screen"]
                    + ([exact] if exact is not None and every == 1 else []))
        if count is None and lead and lead[0].met and not _can_win(search, model, lead[0],
                                                                   sub):
            return None
        trial, fit = search.fit(model, "screen", **sub)
        if trial is not None and every == 1:
            keep(trial, fit)
        return trial

    cheap = [m for m in base if m.group == "SO3xR3"]
    rest = [m for m in base if m.group != "SO3xR3"]
    done = [run(m) for m in cheap]
    # SE(3): the twins of the best SO(3) x R3 models first, then the others (pruned)
    lead = [tr.model.with_group("SE3") for tr in rank(done)[:SE3_SCREENED]]
    done += [run(m) for m in sorted(rest, key=lambda m: m not in lead)]
    for tr in rank(done)[:ROUNDS_SCREENED]:
        first = tr
        for rounds in (4, 5, 6):  # up while the count falls
            more = run(tr.model.with_rounds(rounds))
            if more is None or not more.met or more.numbers >= tr.numbers:
                break
            tr = more
        if tr is first:
            run(tr.model.with_rounds(2))
    return rank(tr for tr in search.trials if tr.stage == "screen")


def _can_win(search, model, lead, sub) -> bool:
    """Whether ``model`` may need fewer controls than the screened ``lead``: fitted at one
    control fewer with a few steps, its worst error is within :data:`PRUNE` tolerances (a
    trial of stage ``"pruned"`` records it when not)."""
    frames = len(sub.get("t", search.t))
    lo = 3 if search.closed else 2 + 2 * model.overhang
    m = lead.count - 1
    if m < lo or m > frames + 2 * model.overhang:
        return m >= lo
    trial, _ = search.fit(model, "probe", count=m, max_iterations=PRUNE_ITERATIONS, **sub)
    if trial is None:  # fewer controls than the pieces it splits into need: cannot win
        return False
    if trial.error <= PRUNE:
        return True
    search.trials[-1] = replace(trial, stage="pruned")
    return False


def finals(search, screened, every, keep, exact=None):
    """Fit the best screened models on every frame (see :mod:`.model`: stage 3)."""
    if every == 1:
        return
    best, seen = exact, set()
    for tr in screened:
        if len(seen) >= FINALS or tr.model in seen:
            continue
        if best is not None and tr.numbers > (1.0 + MARGIN) * best.numbers:
            break
        seen.add(tr.model)
        trial, fit = search.fit(tr.model, "final")
        keep(trial, fit)
        if trial is not None and trial.met and (best is None or trial.numbers < best.numbers):
            best = trial
    if exact is None and not any(tr.stage == "final" for tr in search.trials):
        keep(*search.fit(screened[0].model, "final"))
