"""Impacts: frames where a dense rigid motion's velocity jumps (contacts, bounces).

Used by :mod:`.fit` to split a motion before fitting control poses to each piece.
"""

from __future__ import annotations

import math

import numpy as np


def _excess(dv):
    """|dv_j - running median of dv over 5 changes| (the jump beyond the local trend)."""
    pad = np.pad(dv, ((2, 2), (0, 0)), mode="edge")
    win = np.lib.stride_tricks.sliding_window_view(pad, 5, axis=0)
    return np.linalg.norm(dv - np.median(win, axis=-1), axis=1)


def visible_jump(t, tol):
    """The smallest linear and angular velocity jump the tolerance ``tol`` (translation,
    rotation) can see: a jump ``dv`` at a frame puts it ``dv * dt / 2`` off the chord of its
    two neighbours, so jumps below ``2 * tol / dt`` (the median step ``dt``) are smoothed
    over within the tolerance."""
    dt = float(np.median(np.diff(t)))
    return 2.0 * tol[0] / dt, 2.0 * tol[1] / dt


def velocity_jumps(t, P, V, threshold, min_frames, floor=None):
    """Frames of ``t`` (n,) / poses ``P`` (n, 4, 4) with differences ``V`` where the velocity
    jumps (see :func:`liesub_addon.core.fit.find_impacts` for the rule). ``floor``: the
    smallest linear and angular jump (velocity units) that counts, or None."""
    n = len(t)
    if n < 4:
        return np.zeros(0, dtype=np.intp)
    dt = np.diff(t)[:, None]  # world linear and angular velocities per step (spin-aware)
    lin = (P[1:, :3, 3] - P[:-1, :3, 3]) / dt
    ang = np.einsum("kij,kj->ki", P[:-1, :3, :3], V[: n - 1, :3]) / dt
    score = np.zeros(n)
    extent = float(np.ptp(P[:, :3, 3], axis=0).max())
    least = (0.0, 0.0) if floor is None else floor
    for vel, still, low in ((lin, 1e-9 * max(extent, 1e-12), least[0]),
                            (ang, 1e-9, least[1])):
        rms = math.sqrt(float(np.mean(np.sum(vel * vel, axis=1))))
        if rms <= still:
            continue
        jump = _excess(np.diff(vel, axis=0))
        score[1:-1] = np.maximum(score[1:-1], np.where(jump > low, jump / rms, 0.0))
    peak = (score > threshold) & (score >= np.roll(score, 1)) & (score > np.roll(score, -1))
    cand = np.flatnonzero(peak)
    keep = []
    for j in cand[np.argsort(-score[cand], kind="stable")]:  # strongest first
        if min(j, n - 1 - j) >= min_frames - 1 and all(
                abs(j - k) >= min_frames - 1 for k in keep):
            keep.append(int(j))
    # A contact between two frames changes the velocity at both (the step across it mixes
    # the motions before and after), and a rolling or sliding contact at several in a row:
    # every frame of a run above half the threshold that holds an impact is one (grown as
    # edges are, with hysteresis), each step of the run a piece of its own.
    above = np.zeros(n, dtype=bool)
    above[1:-1] = score[1:-1] > 0.5 * threshold
    run = np.cumsum(above & ~np.roll(above, 1))  # the run each frame above belongs to
    found = np.zeros(n, dtype=bool)
    found[keep] = True
    found |= above & np.isin(run, run[found & above])
    return np.flatnonzero(found).astype(np.intp)


def closed_velocity_jumps(t, P, V, period, threshold, floor=None):
    """Impacts of periodic motion: frames of one period, the seam included."""
    n = len(t)
    ext = np.concatenate((np.arange(n), np.arange(n), np.arange(n)))
    tt = np.concatenate((t - period, t, t + period))
    PP, VV = P[ext], np.concatenate((V, V, V))[: 3 * n - 1]
    found = velocity_jumps(tt, PP, VV, threshold, 4, floor)
    return np.unique(ext[found[(found >= n) & (found < 2 * n)]])
