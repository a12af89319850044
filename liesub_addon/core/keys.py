"""Key animation: refine keyed rigid-body motion (key times, poses and scales together).

Poses are refined by :mod:`.subdivide` in SE(3) or SO(3) x R3, scales in the positive-scale
group, and key times by the scheme's linear rule on the same parameters (with a monotone
fallback where that rule would make them go backwards). ``refine_many`` refines a batch of
sequences with the same number of keys in one set of array operations per round;
``refine_keys`` is the batch of one. ``placement="frames"`` samples the refined motion at
whole frames instead (:func:`.paths.resample`).

A bad sequence raises :class:`KeysError`, whose fields say which sequence and what is wrong.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .groups import Rn, Scale, get_group
from .paths import resample, resampled_differences
from .schemes import Scheme, get_scheme
from .subdivide import bad_differences, check_rounds, relative_steps, round_rules, run_rounds

__all__ = ["refine_keys", "refine_many", "RefinedKeys", "KeysError"]


@dataclass(slots=True)
class RefinedKeys:
    """Refined keys: ``times (m,)``, ``poses (m, 4, 4)``, ``scales (m, 3)``.

    ``monotone_fallback`` is True when the scheme's rule would have made the key times
    non-monotone and the times were refined by the monotone B-spline rule of the same kind
    (linear interpolation for primal schemes, Chaikin for dual ones) instead.
    ``differences`` are the difference vectors of the refined poses.
    """

    times: np.ndarray
    poses: np.ndarray
    scales: np.ndarray
    monotone_fallback: bool = False
    differences: np.ndarray | None = None


class KeysError(ValueError):
    """Bad keys given to :func:`refine_many` or :func:`refine_keys`.

    ``index``: the sequence at fault (None: the whole batch, or the one sequence of
    :func:`refine_keys`); ``reason``: what is wrong, one of :attr:`REASONS`; ``message``: the
    explanation, without the sequence. ``str(err)`` is ``"sequence {index}: {message}"``, or
    the message alone when ``index`` is None.
    """

    REASONS = (
        "too_few_keys",        # fewer than 2 keys (3 when closed)
        "shape",               # poses, scales or differences do not fit the key times
        "times_not_increasing",
        "period",              # a closed animation's period is not longer than its keys span
        "poses",               # not finite, or not rigid
        "scales",              # not finite, or not positive
        "differences",         # not finite, or not carrying each pose to the next
    )

    def __init__(self, index, reason, message):
        if reason not in self.REASONS:
            raise ValueError(f"unknown KeysError reason {reason!r}")
        super().__init__(f"sequence {index}: {message}" if index is not None else message)
        self.index = index
        self.reason = reason
        self.message = message


def refine_times(times, rules, rounds, closed, period):
    """Key times (B, n) refined by the scheme's linear rule; per sequence, where that is not
    increasing, by the monotone B-spline rule of the same kind. Returns (times, fallback)."""
    ends = times[:, :1] + period[:, None] if closed else times[:, :0]
    steps = np.diff(np.concatenate((times, ends), axis=1), axis=1)
    t = run_rounds(Rn, rules, times[:, :, None], steps[:, :, None], rounds, closed, "difference")[0]
    t = t[:, :, 0]
    ok = np.all(np.diff(t, axis=1) > 0, axis=1)
    if closed:
        ok &= t[:, 0] + period > t[:, -1]
    if np.all(ok):
        return t, ~ok
    fallback = round_rules(Scheme.bspline(1) if rules.scheme.is_primal else Scheme.bspline(2))
    tf = run_rounds(Rn, fallback, times[:, :, None], steps[:, :, None], rounds, closed,
              "difference")[0][:, :, 0]
    return np.where(ok[:, None], t, tf), ~ok


def _check_keys(t, P, S, closed, period):
    """Validate batched keys; raises :class:`KeysError` naming the first bad sequence."""
    B, n = t.shape
    if n < 2:
        raise KeysError(None, "too_few_keys", f"refining keys needs at least 2 keys, got {n}")
    if P.shape[:2] != (B, n) or S.shape != (B, n, 3):
        lead = (n,) if B == 1 else (B, n)
        got_p, got_s = (P.shape[1:], S.shape[1:]) if B == 1 else (P.shape, S.shape)
        raise KeysError(None, "shape", f"poses must have shape {lead + (4, 4)} and scales "
                        f"{lead + (3,)} for the key times, got {got_p} and {got_s}")
    dt = np.diff(t, axis=1)
    bad = np.flatnonzero(np.any(dt <= 0, axis=1))
    if bad.size:
        b = int(bad[0])
        i = int(np.argmax(dt[b] <= 0))
        raise KeysError(b, "times_not_increasing", f"key times must increase: "
                        f"times[{i + 1}] = {t[b, i + 1]} <= {t[b, i]}")
    if closed:
        if n < 3:
            raise KeysError(None, "too_few_keys",
                            f"a closed animation needs at least 3 distinct keys, got {n}")
        span = t[:, -1] - t[:, 0]
        bad = np.flatnonzero(~np.isfinite(period) | (period <= span))
        if bad.size:
            b = int(bad[0])
            raise KeysError(b, "period", "a closed animation needs a period longer than its "
                            f"keys span ({span[b]}), got {period[b]}")


def _check_values(G, P, S):
    """Poses in ``G`` and positive scales; a KeysError names the first sequence at fault."""
    try:
        G.validate(P, "poses")
        Scale.validate(S, "scales")
        return
    except ValueError:
        pass
    # Find the sequence at fault (only on the error path).
    for b in range(len(P)):
        for reason, check, X in (("poses", G.validate, P), ("scales", Scale.validate, S)):
            try:
                check(X[b], reason)
            except ValueError as err:
                raise KeysError(b, reason, str(err)) from err


def _batch_differences(G, P, closed, differences):
    """Initial differences (B, k, dof): principal logs, or the given ones checked."""
    rel = relative_steps(G, P, closed)
    if differences is None:
        return G.log(rel)
    B, k = rel.shape[:2]
    V = np.asarray(differences, dtype=np.float64)
    want = (B, k) + tuple(G.tangent_shape)
    if V.shape != want:
        raise KeysError(None, "shape", f"differences must have shape {want}, got {V.shape}")
    bad = bad_differences(G, V, rel, P.shape[1], "pose")
    if bad is not None:
        raise KeysError(bad[0], "differences", bad[1])
    return V


def refine_many(times, poses, scales, scheme, rounds, group="SE3", closed=False, period=None,
               differences=None, placement="subdivision", ends="reflect", also_at=None):
    """:func:`refine_keys` for a batch of B sequences with the same number of keys at once.

    ``times (B, n)``, ``poses (B, n, 4, 4)``, ``scales (B, n, 3)``, ``period (B,)`` when
    closed, ``differences (B, n-1 or n, 6)`` or None, ``also_at`` None or per sequence None
    or times. Every round is one set of array operations over the whole batch. Returns a
    list of B :class:`RefinedKeys`. Raises :class:`KeysError` (a ValueError) whose ``index``
    names a bad sequence.
    """
    if placement not in ("subdivision", "frames"):
        raise ValueError(f"placement must be 'subdivision' or 'frames', got {placement!r}")
    check_also_at(also_at, placement)
    G = get_group(group)
    if not G.rigid:
        raise ValueError(f"refine_keys refines rigid poses in SE3 or SO3xR3, not {G.name}")
    sch = get_scheme(scheme)
    rules = round_rules(sch, ends)
    rounds = check_rounds(rounds)
    closed = bool(closed)
    t = Rn.validate(times, "key times")
    if t.ndim != 2:
        raise ValueError(f"key times must have shape (B, n), got {t.shape}")
    P = np.asarray(poses, dtype=np.float64)
    S = np.asarray(scales, dtype=np.float64)
    period = (np.full(len(t), np.nan) if period is None
              else np.broadcast_to(np.asarray(period, dtype=np.float64), (len(t),)))
    _check_keys(t, P, S, closed, period)
    _check_values(G, P, S)
    V = _batch_differences(G, P, closed, differences)
    Q, W = run_rounds(G, rules, P, V, rounds, closed, "difference")
    Vs = _batch_differences(Scale, S, closed, None)
    Sq, Ws = run_rounds(Scale, rules, S, Vs, rounds, closed, "difference")
    new_t, fallback = refine_times(t, round_rules(sch), rounds, closed, period)
    if closed:
        new_t = np.concatenate((new_t, new_t[:, :1] + period[:, None]), axis=1)
        Q = np.concatenate((Q, Q[:, :1]), axis=1)
        Sq = np.concatenate((Sq, Sq[:, :1]), axis=1)
    out = []
    for b in range(len(t)):
        if placement == "frames":
            out.append(_frames(new_t[b], Q[b], Sq[b], W[b], Ws[b], G.name, closed, period[b],
                               bool(fallback[b]), None if also_at is None else also_at[b]))
        else:
            out.append(RefinedKeys(new_t[b], Q[b], Sq[b], bool(fallback[b]), W[b]))
    return out


def check_also_at(also_at, placement) -> None:
    """``also_at`` is given with ``placement="frames"`` only."""
    if also_at is not None and placement != "frames":
        raise ValueError("also_at samples the refined motion between whole frames; it "
                         "needs placement='frames'")


#: A whole frame this close (frames) to a time of ``also_at`` is left out for it: keys a
#: rounding apart (a 120 fps capture in a 24 fps scene keys 1.99996) would be doubled.
_MERGE = 1e-2


def _frames(new_t, Q, Sq, W, Ws, group, closed, period, fallback, also=None):
    """The refined motion sampled at whole frames (geodesics between refined poses), and at
    the times ``also`` that fall between whole frames inside its span (closed: taken into
    the period), which replace the whole frames within ``_MERGE`` of them (not the ends)."""
    extra = _between_frames(also)
    if closed:
        first = math.ceil(new_t[0] - 1e-9)
        frames = np.arange(first, first + period + 1e-9)
        if len(extra):
            extra = first + np.mod(extra - first, period)
            extra = np.unique(extra[extra < first + period - 1e-6])
            keep = ~_near(frames, extra)
            keep[[0, -1]] = True         # the first frame and the closing key stay
            frames = np.union1d(frames[keep], extra)
        local = new_t[0] + np.mod(frames - new_t[0], period)
    else:
        inner = np.arange(math.ceil(new_t[0] - 1e-9), math.floor(new_t[-1] + 1e-9) + 1.0)
        extra = np.unique(extra[(extra > new_t[0] + 1e-6) & (extra < new_t[-1] - 1e-6)])
        inner = inner[~_near(inner, extra)]
        frames = np.unique(np.concatenate(([new_t[0]], inner, extra, [new_t[-1]])))
        local = frames
    # Closed: W has one difference per refined pose, the last one reaching the closing key.
    Qf = resample(new_t, Q, local, group, differences=W)
    Sf = resample(new_t, Sq, local, "scale", differences=Ws)
    # the frames' own steps, spin-aware (a refined step of more than half a turn per frame
    # would otherwise be read the short way back)
    Vf = resampled_differences(new_t, Q, local, Qf, group, differences=W,
                               period=period if closed else None)
    return RefinedKeys(frames.astype(np.float64), Qf, Sf, fallback, Vf)


def _near(frames, times) -> np.ndarray:
    """Which ``frames`` lie within ``_MERGE`` of one of the sorted ``times``."""
    if not len(times) or not len(frames):
        return np.zeros(len(frames), dtype=bool)
    i = np.clip(np.searchsorted(times, frames), 1, len(times))
    left = np.abs(frames - times[i - 1])
    right = np.abs(frames - times[np.minimum(i, len(times) - 1)])
    return np.minimum(left, right) < _MERGE


def _between_frames(times) -> np.ndarray:
    """The finite ``times`` more than 1e-6 from a whole frame."""
    if times is None:
        return np.zeros(0)
    a = np.asarray(times, dtype=np.float64).ravel()
    a = a[np.isfinite(a)]
    return a[np.abs(a - np.round(a)) > 1e-6]


# The parameters of refine_many, for one sequence: refine_keys is its batch of one.
def refine_keys(times, poses, scales, scheme, rounds, group="SE3", closed=False, period=None,
              differences=None, placement="subdivision", ends="reflect", also_at=None):
    """Refine keyed rigid-body motion: key times, poses and scales together.

    ``times (n,)`` increasing key times; ``poses (n, 4, 4)`` rigid transforms; ``scales (n, 3)``
    positive. Poses are refined in ``group`` (``"SE3"`` or ``"SO3xR3"``), scales in the
    positive-scale group, times by the linear rule of the same scheme (with a monotone
    fallback, see :class:`RefinedKeys`). ``closed``: the keys are one period of a cycle of
    length ``period`` (the closing key not included); the result ends with the closing key,
    equal to the first refined pose, one period after the first refined time.
    ``placement="frames"`` samples the refined motion at every whole frame (geodesics between
    refined poses) and keeps the exact first and last key times of an open animation;
    ``also_at`` (times, with ``placement="frames"`` only) samples it at those times too where
    they fall between whole frames inside its span (the dense keys of a fit at half frames:
    the motion then plays through them, not along a chord between two whole frames); a
    whole frame within 0.01 frames of one of them is left out for it.
    ``ends``: how an open animation continues past its first and last key
    (:func:`~.subdivide.subdivide`); the key times always reflect.
    :func:`refine_many` does the same for many sequences at once. Bad keys raise a
    :class:`KeysError` with ``index`` None.
    """
    t = Rn.validate(times, "key times")
    if t.ndim != 1:
        raise ValueError(f"key times must have shape (n,), got {t.shape}")
    if closed and (period is None or not math.isfinite(period)):
        raise ValueError(f"a closed animation needs a finite period, got {period}")
    diffs = None if differences is None else np.asarray(differences, dtype=np.float64)[None]
    try:
        return refine_many(t[None], np.asarray(poses, dtype=np.float64)[None],
                           np.asarray(scales, dtype=np.float64)[None], scheme, rounds,
                           group, closed, None if period is None else [period], diffs,
                           placement, ends, None if also_at is None else [also_at])[0]
    except KeysError as err:
        raise KeysError(None, err.reason, err.message) from None
