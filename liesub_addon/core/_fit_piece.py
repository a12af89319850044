"""One piece's fit for :mod:`.fit`: its control count searched, its control times placed, its
ends.

- Count search (:func:`_fit_piece`): the fewest uniform controls meeting the tolerance,
  grown by a power-law prediction from the worst errors (or from a count known to be near,
  a warm start), then a bracket closed to within :data:`_SLACK`; the counts whose control
  times fall on dense frames (a refinement's own, :func:`_aligned_counts`) screened last.
- Control times placed (:func:`_fit_adaptive`, ``spacing="adaptive"``): every control
  interval holding a frame out of tolerance halved, the worst first.
- Ends: a piece that overhangs also fitted without its overhang (:func:`fit_end`); a few
  steps at the motion's ends split off where that saves controls (:func:`released`).

The module's internal interface, imported by :mod:`.fit`: :class:`FitPiece` (public,
exported by :mod:`.fit`), :func:`fit_end` and :func:`released`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._fit_solver import PieceModel, solve

#: A count search under a cap (the fit without the overhang, below the overhanging fit's
#: count) solves the cap first and, where it fails, skips the uniform counts below it
#: (False: search up from the fewest, as without a cap).
_CAP_FIRST = True
#: The count search stops once the fewest passing and the most failing counts lie within
#: this share of the passing one (at least one apart): the error of a noisy motion is not
#: monotone in the count, and bisecting it to the last control costs more solves than the
#: controls it saves.
_SLACK = 0.01


@dataclass(slots=True)
class FitPiece:
    """The controls of one piece between splits (dense frames ``first .. last``, inclusive)."""

    first: int
    last: int
    times: np.ndarray
    poses: np.ndarray
    differences: np.ndarray
    iterations: int
    met: bool
    #: The dense frame (an index into the whole motion) where the most controls tried that
    #: missed the tolerance missed it most: where the piece needs its controls; -1 when the
    #: fewest controls tried met it, None when no count was searched (a given count,
    #: adaptive spacing).
    limit_frame: int | None = None


def fit_end(ctx, piece, count, most=None, near=None):
    """Fit a piece, and a piece that overhangs (``fit_controls``' overhang) also without it,
    searched below the overhanging fit's count: the fewer controls that meet the tolerance
    win (a motion rough on the scale of its frames gains nothing from the free ends, and
    the count search is not exact). A given count, or adaptive spacing, fits once.
    ``most`` and ``near`` as in :func:`_fit_piece` (None when neither fit meets the
    tolerance within ``most``)."""
    fit = _fit_piece(ctx, piece, count, most=most, near=near)
    if count is not None or not _extra(ctx, piece) or ctx.spacing == "adaptive":
        return fit
    plain = {k: v for k, v in piece.items() if k not in ("lead", "trail")}
    cap = len(fit[0].times) - 1 if fit is not None and fit[0].met else most
    other = _fit_piece(ctx, plain, None, most=cap)
    if other is None or not other[0].met:
        return fit
    if fit is not None:
        other[0].iterations += fit[0].iterations
    return other


def _fit_piece(ctx, piece, count, spacing=None, most=None, near=None):
    """Fit one piece; ``count`` None searches the fewest controls meeting the tolerance
    (``spacing``: ``ctx.spacing`` unless given), up to ``most`` controls when given (None
    when none up to it meets the tolerance), from ``near`` when given (a count expected
    close to the answer: the count of the same frames at another tolerance).

    The search predicts the count from the worst error with a power law in the number of
    intervals (``error ~ intervals^-p``, ``p`` from the last two failures, 4 at first), grows
    until the tolerance holds, then closes the bracket between the largest failing and the
    smallest passing count by the prediction (the midpoint when one end moved twice
    running), until the two lie within :data:`_SLACK` of each other. From a ``near`` count
    it grows the same way where that count fails; where it meets the tolerance, it steps
    down instead (by twice :data:`_SLACK`, each step three times the last) until a count
    fails.

    The error is not monotone in the count where the dense motion is itself a refinement:
    ``m`` controls refined reproduce it exactly, ``m + 1`` do not. So the smaller counts a
    refinement of ``ctx.rounds`` rounds can reproduce (:func:`_aligned_counts`) are tried
    last, each with a few iterations (:func:`_screen`), and the fewest that meets wins.
    Under a cap (``most``, without ``near``) the cap is solved first (:data:`_CAP_FIRST`):
    where even it fails, the uniform counts below it are not solved, only the aligned ones
    are screened (the known case of an error not monotone in the count; elsewhere a count
    below a failing cap may still meet the tolerance, and the capped search then misses
    it, keeping the uncapped fit); where the cap meets it, the search grows from the fewest
    as without a cap.
    """
    t, D = piece["t"], piece["D"]
    extra = _extra(ctx, piece)
    n = len(t) + extra
    lo = 3 if ctx.closed else 2 + extra
    gap = 0 if ctx.closed else 1 + extra  # intervals over the dense frames = m - gap
    tried = {}

    def attempt(m, most=None):
        if m not in tried:
            ctx.check()
            model = PieceModel(ctx, piece, m)
            C, R, et, er, it = solve(ctx, model, D, model.C0.copy(), count is None, most)
            worst = max(et.max() / ctx.tol[0], er.max() / ctx.tol[1], _turned(ctx, model))
            tried[m] = (model, C, R, et, er, it, bool(worst <= 1.0), worst)
        return tried[m]

    def predict(a, b):
        """The count where the power law through (a, e_a) and (b, e_b) reaches 1."""
        ea, eb = tried[a][7], tried[b][7]
        ka, kb = a - gap, b - gap
        p = math.log(ea / eb) / math.log(kb / ka) if ea > 0 and eb > 0 and ea != eb else 4.0
        p = min(max(p, 1.0), 8.0)
        return gap + kb * max(eb, 1e-300) ** (1.0 / p)

    if count is None and not ctx.closed and (spacing or ctx.spacing) == "adaptive":
        return _fit_adaptive(ctx, piece)
    if count is not None:
        best = count
        attempt(best)
    else:
        cap = n if most is None else min(n, most)
        low = max(lo, _spin_minimum(ctx, piece) + extra)
        if low > cap:
            return None
        m = low if near is None else min(max(int(near), low), cap)
        prev = None
        if _CAP_FIRST and near is None and most is not None and m < cap and \
                not attempt(cap)[6]:
            m = cap  # screened: the cap itself fails, so the search below it is skipped
        if near is not None and attempt(m)[6]:
            step = max(1, math.ceil(2 * _SLACK * m))
            while m > low and attempt(max(low, m - step))[6]:
                m, step = max(low, m - step), 3 * step
        else:
            while not attempt(m)[6] and m < cap:
                if prev is None:
                    k = (m - gap) * tried[m][7] ** 0.25
                else:
                    k = predict(prev, m) - gap
                prev, m = m, min(cap, max(m + 1, min(4 * m, math.ceil(1.1 * k + gap))))
        if most is not None and not tried[m][6]:  # none up to the cap: its refinements?
            for k in _aligned_counts(t, ctx.closed, lo - extra, cap - extra + 1,
                                      ctx.rounds):
                if attempt(k + extra, _screen(ctx))[6]:
                    m = k + extra
                    break
            else:
                return None
        ok = m
        fail = max((k for k, v in tried.items() if not v[6] and k < ok), default=lo - 1)
        sides = []  # which end of the bracket moved: twice the same end, bisect
        while tried[ok][6] and ok - fail > max(1, int(_SLACK * ok)):
            if fail >= lo and sides[-2:] not in ([True, True], [False, False]):
                mid = min(max(math.ceil(predict(fail, ok)), fail + 1), ok - 1)
            else:
                mid = (ok + fail) // 2
            sides.append(attempt(mid)[6])
            if sides[-1]:
                ok = mid
            else:
                fail = mid
        best = ok
        for m in _aligned_counts(t, ctx.closed, lo - extra, best - extra, ctx.rounds):
            if attempt(m + extra, _screen(ctx))[6]:
                best = m + extra
                break
    model, C, R, et, er = tried[best][:5]
    iterations = sum(v[5] for v in tried.values())
    V = model._diffs(C[None])[0]
    below = [k for k in tried if k < best and not tried[k][6]]
    limit = None if count is not None else -1
    if count is None and below:
        miss = tried[max(below)]
        limit = int(piece["first"]) + int(np.argmax(np.maximum(miss[3] / ctx.tol[0],
                                                               miss[4] / ctx.tol[1])))
    return FitPiece(int(piece["first"]), int(piece["last"]), model.T.copy(), C, V,
                    iterations, tried[best][6], limit), R, et, er


#: Levenberg-Marquardt steps for a count tried because its control times fall on frames
#: (B-splines; an exact count converges in a handful, within the tolerance in two).
_SCREEN_ITERATIONS = 2


def _screen(ctx) -> int:
    """Steps for an aligned count: none for an interpolatory scheme, whose initial guess
    (the dense poses at the control times) is the answer when the count is exact."""
    return 0 if ctx.scheme.is_interpolatory else _SCREEN_ITERATIONS


def _aligned_counts(t, closed, lo, below, rounds=None):
    """The uniform control counts from ``lo`` to ``below - 1`` whose control times all fall
    on dense frames, fewest first (evenly spaced frames only: the control intervals
    divide the frame intervals, ``n - 1`` open or ``n`` closed). With ``rounds``, only those
    a refinement of that many rounds can reproduce: ``q`` frames per control interval with
    ``q`` dividing ``2**rounds`` (the frames are refined poses) or a multiple of it (the
    refined poses are frames, played between them as written keys are)."""
    h = np.diff(t)
    if not len(h) or np.ptp(h) > 1e-9 * max(1.0, float(np.abs(h).max())):
        return []
    k = len(t) if closed else len(t) - 1
    gap = 0 if closed else 1
    step = None if rounds is None else 2 ** int(rounds)
    return [d + gap for d in range(1, k + 1) if k % d == 0 and lo <= d + gap < below and (
        step is None or step % (k // d) == 0 or (k // d) % step == 0)]


def _fit_adaptive(ctx, piece):
    """Open piece, control times placed where needed: from uniform controls (the fewest that
    follow a spin), every control interval holding a frame out of tolerance is halved
    until every frame is within it. The count stays within the piece's frames (when fewer
    halvings fit, those of the worst intervals come first); when the halvings run out of
    room before the tolerance holds, the uniform search takes over and the better fit stays:
    the one that meets the tolerance with fewer controls, else the smaller worst error."""
    t, D = piece["t"], piece["D"]
    n = len(t)
    extra = _extra(ctx, piece)
    T = np.linspace(t[0], t[-1], min(n, max(2, _spin_minimum(ctx, piece))))
    iterations = 0
    while True:
        model = PieceModel(ctx, piece, 0, T)  # T: the control times over the dense frames
        C, R, et, er, it = solve(ctx, model, D, model.C0.copy(), True)
        iterations += it
        worst = np.maximum(et / ctx.tol[0], er / ctx.tol[1])
        inner = model.Vref[model.before:len(model.Vref) - model.after]
        turn = (np.linalg.norm(inner[:, :3], axis=1) / ctx.max_turn
                if ctx.max_turn is not None else np.zeros(len(T) - 1))
        if (worst.max() <= 1.0 and turn.max() <= 1.0) or len(T) >= n:
            break
        gap = np.clip(np.searchsorted(T, t, side="right") - 1, 0, len(T) - 2)
        over = turn.copy()
        np.maximum.at(over, gap, worst)
        gaps = np.flatnonzero(over > 1.0)
        gaps = gaps[np.argsort(-over[gaps], kind="stable")][: n - len(T)]  # worst first
        T = _graded(np.union1d(T, 0.5 * (T[gaps] + T[gaps + 1])), n)
    met = bool(worst.max() <= 1.0 and turn.max() <= 1.0)
    adaptive = (FitPiece(int(piece["first"]), int(piece["last"]), model.T.copy(), C,
                         model._diffs(C[None])[0], iterations, met), R, et, er)
    if met:
        for m in _aligned_counts(t, False, 2, len(T)):  # a refinement, or a lucky count
            model = PieceModel(ctx, piece, m + extra)
            C, R, et, er, it = solve(ctx, model, D, model.C0.copy(), True, _screen(ctx))
            adaptive[0].iterations += it
            if et.max() <= ctx.tol[0] and er.max() <= ctx.tol[1] and _turned(ctx, model) <= 1:
                return (FitPiece(int(piece["first"]), int(piece["last"]), model.T.copy(), C,
                                 model._diffs(C[None])[0], adaptive[0].iterations, True),
                        R, et, er)
        return adaptive
    uniform = _fit_piece(ctx, piece, None, "uniform")
    uniform[0].iterations += iterations
    if uniform[0].met:
        return uniform
    err = [max(f[2].max() / ctx.tol[0], f[3].max() / ctx.tol[1]) for f in (adaptive, uniform)]
    return adaptive if err[0] <= err[1] else uniform


def _graded(T, most):
    """Halve every interval more than twice as long as a neighbour, until none is."""
    while len(T) < most:
        h = np.diff(T)
        long = np.zeros(len(h), dtype=bool)
        long[1:] |= h[1:] > 2.0 * h[:-1] * (1 + 1e-9)
        long[:-1] |= h[:-1] > 2.0 * h[1:] * (1 + 1e-9)
        if not long.any():
            break
        T = np.union1d(T, (0.5 * (T[:-1] + T[1:]))[long][: most - len(T)])
    return T


def _spin_minimum(ctx, piece):
    """The fewest uniform controls whose intervals each turn by less than the most a control
    step may turn (:func:`_most_turn`) on the path, were the turning even."""
    most = _most_turn(ctx)
    if most is None:
        return 0
    angle = np.linalg.norm(piece["V"][:, :3], axis=1)
    total = float(angle.sum())
    return int(math.ceil(total / most)) + (0 if ctx.closed else 1)


def _extra(ctx, piece) -> int:
    """The controls of an open piece past its dense frames (``fit_controls``' overhang)."""
    return 0 if ctx.closed else piece.get("lead", 0) + piece.get("trail", 0)


def _most_turn(ctx):
    """The most one control step may turn: the group's ``step_turn`` (0.9 pi in SE3, a
    screw with sideways travel degenerates at whole turns), ``max_turn`` when given (the
    smaller of the two)."""
    most = ctx.G.step_turn
    if ctx.max_turn is not None:
        most = ctx.max_turn if most is None else min(most, ctx.max_turn)
    return most


def _turned(ctx, model) -> float:
    """The largest turn of a control step of ``model`` over ``max_turn`` (0 without)."""
    if ctx.max_turn is None:
        return 0.0
    return float(np.linalg.norm(model.Vref[:, :3], axis=1).max()) / ctx.max_turn


def released(ctx, pieces, fitted):
    """The motion's first and last piece with up to three steps at the motion's end split
    off, where that saves controls: a simulated body is often released from a few keyed
    frames (Blender's Animated rigid body, for an initial velocity), and its acceleration
    jumps there, which no smooth piece follows. Tried where the piece's fit misses the
    tolerance, or misses it at fewer controls within :data:`_RELEASE_REACH` frames of that
    end (elsewhere the end is not what holds the count up). The split-off steps are fitted
    first: where they miss the tolerance, the rest of the piece is not fitted; the rest is
    searched under the count that would save controls. Returns the pieces, their fits and
    the new split frames."""
    pieces, fitted, cut = list(pieces), list(fitted), []
    for side in (0, -1):
        piece, fit = pieces[side], fitted[side]
        if len(fit[0].times) <= 4 or piece["last"] - piece["first"] < 8:
            continue
        miss = fit[0].limit_frame  # fewer controls miss far from this end: no gain
        if fit[0].met and miss is not None and (miss < 0 or _RELEASE_REACH < (
                miss - piece["first"] if side == 0 else piece["last"] - miss)):
            continue
        best = None
        for k in (1, 2, 3):
            at = piece["first"] + k if side == 0 else piece["last"] - k
            parts = [_part(piece, piece["first"], at), _part(piece, at, piece["last"])]
            small = 0 if side == 0 else 1  # the split-off steps: fitted first, cheaply
            fits = [None, None]
            fits[small] = fit_end(ctx, parts[small], None)
            if not fits[small][0].met:
                continue
            # the rest: only a count that saves controls is of use, searched down from it
            cap = min(len(fit[0].times) - 1, best[0] if best else len(fit[0].times)) - \
                len(fits[small][0].times)
            fits[1 - small] = fit_end(ctx, parts[1 - small], None, most=cap)
            if fits[1 - small] is None or not fits[1 - small][0].met:
                continue
            total = sum(len(f[0].times) for f in fits) - 1  # (adaptive spacing: no cap)
            if total < len(fit[0].times) - 1 and (best is None or total < best[0]):
                best = (total, at, parts, fits)
        if best is None:
            continue
        _, at, parts, fits = best
        cut.append(at)
        i = 0 if side == 0 else len(pieces) - 1
        pieces[i:i + 1], fitted[i:i + 1] = parts, fits
    return pieces, fitted, np.array(cut, dtype=np.intp)


#: Frames from a motion's end within which a fit must miss the tolerance at fewer controls
#: for :func:`released` to split steps off that end.
_RELEASE_REACH = 8


def _part(piece, a, b):
    """The frames ``a .. b`` (dense indices) of ``piece`` as a piece of their own."""
    i, j = a - piece["first"], b - piece["first"]
    out = dict(t=piece["t"][i:j + 1], D=piece["D"][i:j + 1], V=piece["V"][i:j], first=a,
               last=b)
    if a == piece["first"] and piece.get("lead"):
        out["lead"] = piece["lead"]
    if b == piece["last"] and piece.get("trail"):
        out["trail"] = piece["trail"]
    return out

