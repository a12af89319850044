"""Holds and frame ranges: refine keyed motion piece by piece.

A *hold* is a run of two or more consecutive keys with the same pose and scale (within
:data:`HOLD_TOL`). With ``holds=True`` a hold stays exactly still: its keys all get the
hold's first pose, and each *moving stretch* between holds (and the ends) is refined on its
own as an open sequence, so it starts and ends exactly at the poses around it.

A *span* ``(lo, hi)`` limits the refinement to the keys with ``lo <= t <= hi``. The keys
just outside it (up to :data:`NEIGHBOURS` on each side, never across a hold) are refined
with the keys inside, so the scheme sees the motion on both sides; the result keeps the
refined keys strictly inside the span, and is then bent back, by a correction that fades
across the span (a log-linear blend in the group), so that its first and last keys are the
first and last keys inside the span exactly. The keys outside the span are not part of the
result: the caller keeps them as they are.

:func:`refine_pieces` refines many sequences (of any lengths) this way: every piece of
every sequence is cut out with array operations, the pieces with the same number of keys
are refined together by :func:`.keys.refine_many`, and each sequence's result is put
together from its pieces. Only open sequences: a cyclic sequence is opened by the caller
(its closing key appended).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .groups import get_group
from .keys import KeysError, RefinedKeys, check_also_at, refine_many
from .paths import resample

__all__ = ["HOLD_TOL", "NEIGHBOURS", "Piece", "hold_intervals", "pieces", "refine_pieces",
           "span_indices", "split_at"]

#: Two keys are the same pose when the rotation between them is below this angle (radians),
#: their locations differ by at most this times max(1, |location|), and their scales by at
#: most this ratio (log).
HOLD_TOL = 1e-6

#: Keys outside a span refined with it on each side. With 4, the keys that the four-point
#: and the six-point scheme give strictly inside a span are exactly those of refining the
#: whole sequence (their end rule no longer reaches them); approximating schemes are then
#: bent onto the span's end keys (see the module docstring).
NEIGHBOURS = 4


def hold_intervals(poses, scales, differences=None, tol=HOLD_TOL) -> np.ndarray:
    """Per key interval, whether its two keys are the same pose: ``(..., n - 1)`` bool.

    ``poses (..., n, 4, 4)``, ``scales (..., n, 3)``. With ``differences (..., n - 1, 6)``
    (the motion between the keys, e.g. a keyed whole turn) an interval is still only when
    its difference is zero too, so a keyed 360 degree spin is not a hold.
    """
    P = np.asarray(poses, dtype=np.float64)
    S = np.asarray(scales, dtype=np.float64)
    R0, R1 = P[..., :-1, :3, :3], P[..., 1:, :3, :3]
    cos = (np.einsum("...ij,...ij->...", R0, R1) - 1.0) / 2.0
    # 1 - cos(a) ~ a^2 / 2: compare in that form (the angle itself is lost below 1e-8).
    still = (1.0 - cos) <= 0.5 * tol * tol
    t0, t1 = P[..., :-1, :3, 3], P[..., 1:, :3, 3]
    size = np.maximum(1.0, np.maximum(np.abs(t0).max(axis=-1), np.abs(t1).max(axis=-1)))
    still &= np.abs(t1 - t0).max(axis=-1) <= tol * size
    still &= np.abs(np.log(S[..., 1:, :]) - np.log(S[..., :-1, :])).max(axis=-1) <= tol
    if differences is not None:
        V = np.asarray(differences, dtype=np.float64)[..., : P.shape[-3] - 1, :]
        still &= np.abs(V).max(axis=-1) <= tol
    return still


def span_indices(times, lo, hi, eps=1e-6):
    """``(first, last)`` index of the keys inside ``[lo, hi]`` (``last < first``: none)."""
    t = np.asarray(times, dtype=np.float64)
    return (int(np.searchsorted(t, lo - eps, side="left")),
            int(np.searchsorted(t, hi + eps, side="right")) - 1)


@dataclass(frozen=True, slots=True)
class Piece:
    """Keys ``start..end`` (inclusive) of one sequence: a hold, or a stretch to refine."""

    start: int
    end: int
    hold: bool


def pieces(still, first, last, neighbours=NEIGHBOURS) -> list[Piece]:
    """The pieces covering keys ``first..last`` of one sequence.

    ``still (n - 1,)`` marks the hold intervals (all False: no holds). Holds are the runs of
    still intervals; stretches the runs of moving ones, the first and the last extended by
    up to ``neighbours`` keys outside ``first..last`` (never into a hold). Runs are found
    with array operations; the list has one entry per run.
    """
    still = np.asarray(still, dtype=bool)
    n = len(still) + 1
    lo = first
    while lo > 0 and first - lo < neighbours and not still[lo - 1]:
        lo -= 1
    hi = last
    while hi < n - 1 and hi - last < neighbours and not still[hi]:
        hi += 1
    s = still[lo:hi]
    if s.size == 0:
        return []
    change = np.flatnonzero(s[1:] != s[:-1]) + 1
    starts = np.concatenate(([0], change))
    ends = np.concatenate((change, [len(s)]))
    return [Piece(lo + int(a), lo + int(b), bool(s[a]))
            for a, b in zip(starts.tolist(), ends.tolist(), strict=True)]


def _blend(G, times, Q, S, t0, t1, fix0, fix1, sfix0, sfix1):
    """Bend refined keys by a correction fading from ``fix0`` at ``t0`` to ``fix1`` at
    ``t1`` (log-linear in the group; scales likewise in log-scale)."""
    u = np.clip((times - t0) / (t1 - t0), 0.0, 1.0)
    x = (1.0 - u)[:, None] * G.log(fix0)[None] + u[:, None] * G.log(fix1)[None]
    xs = (1.0 - u)[:, None] * np.log(sfix0)[None] + u[:, None] * np.log(sfix1)[None]
    return G.compose(G.exp(x), Q), S * np.exp(xs)


def _steps(G, Q, preds):
    """Differences ``(m - 1, dof)`` of poses ``Q`` (m, 4, 4): each step's logarithm on the
    branch nearest its prediction (the principal one where the prediction is NaN)."""
    if len(Q) < 2:
        return np.zeros((0, G.dof))
    step = G.compose(G.inverse(Q[:-1]), Q[1:])
    pred = np.concatenate(preds) if preds else np.full((len(Q) - 1, G.dof), np.nan)
    principal = G.log(step)
    known = np.isfinite(pred).all(axis=1)
    if known.any():
        principal[known] = G.log_near(step[known], pred[known])
    return principal


def split_at(parts, keys) -> list[Piece]:
    """``parts`` with every stretch that holds one of the key indices ``keys`` strictly
    inside cut there: the key ends one stretch and starts the next."""
    keys = np.asarray(keys, dtype=np.intp)
    out = []
    for piece in parts:
        inner = keys[(keys > piece.start) & (keys < piece.end)] if not piece.hold else keys[:0]
        bounds = [piece.start, *np.unique(inner).tolist(), piece.end]
        out.extend(Piece(a, b, piece.hold) for a, b in zip(bounds[:-1], bounds[1:],
                                                             strict=True))
    return out


def refine_pieces(sequences, scheme, rounds, group="SE3", placement="subdivision",
                  holds=True, spans=None, neighbours=NEIGHBOURS, tol=HOLD_TOL, breaks=None,
                  ends="reflect", crops=None, also_at=None):
    """Refine open sequences piece by piece: holds stay still, spans keep their ends.

    ``sequences``: a list of ``(times (n,), poses (n, 4, 4), scales (n, 3), differences
    (n - 1, 6) or None)``, lengths may differ; ``spans``: None, or one ``(lo, hi)`` or None
    per sequence. Returns one :class:`~.keys.RefinedKeys` per sequence covering the keys
    inside its span (all keys when None): it starts and ends at the first and last of them
    exactly, and every hold inside it is written as its first pose at each of its key
    times. Raises :class:`~.keys.KeysError` whose ``index`` names the sequence (fewer than
    two keys inside its span: ``"too_few_keys"``). ``breaks``: None, or per sequence the
    key times (None or empty: none) where its motion is cut: each stretch is refined up to
    such a key and again from it, as at a hold (fitted motion split at impacts).
    ``ends``: the end rule of every stretch (:func:`~.subdivide.subdivide`). ``crops``: None,
    or per sequence None or ``(lo, hi)``: the refined motion is kept only over
    ``lo <= t <= hi`` (within the first and last key), its poses at ``lo`` and
    ``hi`` taken on the refined motion's geodesics (controls fitted past the ends of dense
    motion, :func:`~.fit.fit_controls` ``overhang``). ``also_at``: None, or per sequence
    None or times sampled too with ``placement="frames"`` (:func:`~.keys.refine_keys`).
    """
    check_also_at(also_at, placement)
    G = get_group(group)
    work = []           # (sequence, piece, times, poses, scales, differences)
    plans = []          # per sequence: (first, last, [pieces])
    for b, (t, P, S, V) in enumerate(sequences):
        t = np.asarray(t, dtype=np.float64)
        P = np.asarray(P, dtype=np.float64)
        S = np.asarray(S, dtype=np.float64)
        n = len(t)
        span = None if spans is None else spans[b]
        first, last = (0, n - 1) if span is None else span_indices(t, *span)
        if last - first < 1:
            raise KeysError(b, "too_few_keys",
                            "fewer than 2 keys inside the frame range "
                            f"{span[0]:g}..{span[1]:g}" if span is not None else
                            f"refining keys needs at least 2 keys, got {n}")
        still = (hold_intervals(P, S, V, tol) if holds and n > 1
                 else np.zeros(max(n - 1, 0), dtype=bool))
        parts = pieces(still, first, last, neighbours)
        cut = None if breaks is None else breaks[b]
        if cut is not None and len(cut):
            cut = np.asarray(cut, dtype=np.float64)
            at = np.searchsorted(t, cut - 1e-3)
            at = at[(at < n) & (np.abs(t[np.minimum(at, n - 1)] - cut) <= 1e-3)]
            parts = split_at(parts, at)
        plans.append((t, P, S, first, last, parts))
        for piece in parts:
            if not piece.hold:
                a, e = piece.start, piece.end
                work.append((b, piece, t[a:e + 1], P[a:e + 1], S[a:e + 1],
                             None if V is None else np.asarray(V)[a:e]))
    # Stretches with the same key count (and differences or not) in one core call.
    refined = {}
    kinds: dict = {}
    for w in work:
        kinds.setdefault((len(w[2]), w[5] is None), []).append(w)
    for members in kinds.values():
        diffs = None if members[0][5] is None else np.stack([w[5] for w in members])
        try:
            out = refine_many(np.stack([w[2] for w in members]),
                              np.stack([w[3] for w in members]),
                              np.stack([w[4] for w in members]), scheme, rounds,
                              group=group, differences=diffs, placement=placement,
                              ends=ends, also_at=None if also_at is None else
                              [also_at[w[0]] for w in members])
        except KeysError as err:
            index = members[err.index][0] if err.index is not None else members[0][0]
            raise KeysError(index, err.reason, err.message) from err
        for w, r in zip(members, out, strict=True):
            refined[(w[0], w[1].start)] = r
    results = []
    for b, (t, P, S, first, last, parts) in enumerate(plans):
        t0, t1 = t[first], t[last]
        ts, Ps, Ss = [t[first:first + 1]], [P[first:first + 1]], [S[first:first + 1]]
        # Predicted difference of each step between consecutive output poses (NaN: none),
        # for the branch of the logarithm of spins: none over a hold, the stretch's refined
        # differences inside a stretch.
        preds = []
        fallback = False
        for piece in parts:
            if piece.hold:
                a, e = max(piece.start, first), min(piece.end, last)
                if e <= a:
                    continue
                ts.append(t[a + 1:e + 1])
                Ps.append(np.broadcast_to(P[a], (e - a, 4, 4)))
                Ss.append(np.broadcast_to(S[a], (e - a, 3)))
                preds.append(np.zeros((e - a, G.dof)))
                continue
            r = refined[(b, piece.start)]
            fallback |= r.monotone_fallback
            rt, rQ, rS = r.times, r.poses, r.scales
            lo = max(t[piece.start], t0)
            hi = min(t[piece.end], t1)
            if piece.start < first or piece.end > last:
                # The ends of the span lie inside this stretch: bend it onto them.
                ends = np.array([lo, hi])
                at = resample(rt, rQ, ends, G.name)
                sat = resample(rt, rS, ends, "scale")
                e0 = first if piece.start < first else piece.start
                e1 = last if piece.end > last else piece.end
                fix0 = G.compose(P[e0], G.inverse(at[0]))
                fix1 = G.compose(P[e1], G.inverse(at[1]))
                rQ, rS = _blend(G, rt, rQ, rS, lo, hi, fix0, fix1, S[e0] / sat[0],
                                S[e1] / sat[1])
            inside = (rt > lo) & (rt < hi)
            idx = np.flatnonzero(inside)
            pred = np.full((len(idx) + 1, G.dof), np.nan)
            if r.differences is not None and len(idx) and idx[0] >= 1:
                # steps: previous pose -> rQ[idx[0]] -> ... -> rQ[idx[-1]] -> the end pose
                pred[:] = np.asarray(r.differences)[idx[0] - 1:idx[-1] + 1]
            preds.append(pred)
            ts += [rt[inside], [hi]]
            e1 = last if piece.end > last else piece.end
            Ps += [rQ[inside], P[e1:e1 + 1]]
            Ss += [rS[inside], S[e1:e1 + 1]]
        Q = np.concatenate(Ps)
        out = RefinedKeys(np.concatenate(ts).astype(np.float64), Q, np.concatenate(Ss),
                          fallback, _steps(G, Q, preds))
        crop = None if crops is None else crops[b]
        results.append(out if crop is None else _cropped(G, out, *crop, b))
    return results


def _cropped(G, r: RefinedKeys, lo: float, hi: float, index: int) -> RefinedKeys:
    """``r`` over ``lo <= t <= hi`` only, with a key at ``lo`` and at ``hi`` (on the
    geodesic of the step that holds it, ``p_i exp(s v_i)``; the cut step keeps the rest of
    its difference, ``(1 - s) v_i``)."""
    t = r.times
    lo, hi = float(lo), float(hi)
    if not (t[0] <= lo < hi <= t[-1]):
        raise KeysError(index, "too_few_keys",
                        f"the crop {lo:g}..{hi:g} is not inside the refined keys' times "
                        f"{t[0]:g}..{t[-1]:g}")
    eps = 1e-9 * max(1.0, abs(t[0]), abs(t[-1]))
    V = r.differences
    i0 = min(int(np.searchsorted(t, lo + eps, side="right")) - 1, len(t) - 2)
    i1 = max(int(np.searchsorted(t, hi - eps, side="left")), 1)  # t[i1 - 1] < hi <= t[i1]
    # a crop end within eps (time) of a refined key is that key
    s0 = 0.0 if lo - t[i0] <= eps else (lo - t[i0]) / (t[i0 + 1] - t[i0])
    s1 = 1.0 if t[i1] - hi <= eps else (hi - t[i1 - 1]) / (t[i1] - t[i1 - 1])

    def at(i, s):
        if s == 0.0:
            return r.poses[i], r.scales[i]
        if s == 1.0:
            return r.poses[i + 1], r.scales[i + 1]
        ratio = r.scales[i + 1] / r.scales[i]
        return G.compose(r.poses[i], G.exp(s * V[i])), r.scales[i] * ratio ** s

    p0, c0 = at(i0, s0)
    p1, c1 = at(i1 - 1, s1)
    if i1 - 1 == i0:  # both ends on one step
        times = np.array([lo, hi])
        return RefinedKeys(times, np.stack((p0, p1)), np.stack((c0, c1)),
                           r.monotone_fallback, ((s1 - s0) * V[i0])[None])
    times = np.concatenate(([lo], t[i0 + 1:i1], [hi]))
    poses = np.concatenate((p0[None], r.poses[i0 + 1:i1], p1[None]))
    scales = np.concatenate((c0[None], r.scales[i0 + 1:i1], c1[None]))
    diffs = np.concatenate((((1.0 - s0) * V[i0])[None], V[i0 + 1:i1 - 1], (s1 * V[i1 - 1])[None]))
    return RefinedKeys(times, poses, scales, r.monotone_fallback, diffs)
