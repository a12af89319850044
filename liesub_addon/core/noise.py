"""The noise of dense motion: how far a capture's keys jitter about the motion under them.

A tracked or captured body's keys carry noise: every frame is off the true motion by a
small random amount. No smooth motion follows it, so a fit whose tolerance lies below the
noise needs about as many control poses as there are frames. :func:`noise_level` measures
the noise from the keys alone.

What is measured: ``s``, the standard deviation per axis of a white (independent from frame
to frame), zero-mean error of the world translations (``translation``) and of the
orientations (``rotation``, radians, the rotation vector of the error), each taken as the
root mean square over the three axes.

How. Noise is white across frames; exact motion is not, even where it is sharp. Every
*annihilator* below is a short linear combination of neighbouring frames that vanishes on
a kind of exact motion, and gives white noise of standard deviation ``s`` a residual of
standard deviation ``|g| s`` (``|g|`` the norm of its weights): each estimates ``s`` from
above (the motion it does not annihilate only adds). They are:

- the ``k``-th differences, ``k`` = 3 to 6 (divided differences on uneven times, brought
  back to the median step; ``|g|^2 = C(2k, k)``), which annihilate the polynomials a smooth
  motion, a spline, a B-spline refinement or a throw under gravity is locally made of;
- the rules of the interpolatory schemes (four-point, six-point), on every other frame, in
  each parity: a round of such a scheme keeps the old poses and puts each new one at
  ``p_i exp(sum_m c_m v_m)`` from the old ones, so the new frames are predicted exactly
  from their neighbours by the same rule, in SE(3) and in SO(3) x R3 (their translations
  apart, as the world sees them). A refinement's frames are its last round, so the rule
  holds on half of them exactly, however sharp the motion (the differences of the
  four-point refinement of random poses stay of the order of its coarse steps over 64: a
  millimetre on steps of a metre);
- the rule of the dual schemes (Chaikin, Dyn-Floater-Hormann) on every other frame: their
  refined poses lie half a frame off the frames, so a frame is the midpoint of two, and
  the alternating flip of the mask times one difference annihilates them (for Chaikin a
  fourth difference), on the world translations (SO(3) x R3) and made a prediction in
  SE(3), the middle frame from the others as ``P_b exp(sum_m a_m log(P_b^-1 P_m))``
  (exact up to the third order of the steps; the translations alone would read the screw
  motion's curvature).

Rotation goes through the angular steps ``log(R_j^T R_{j+1})`` (the spin-aware
differences when given) in the body and in the world frame (a fast spin about an axis
fixed in the body turns the rest of the motion every frame as the world sees it, and one
about a world axis as the body sees it), and through the exact SO(3) rule for the
interpolatory schemes. Translation and rotation are measured apart: a pose's rotation
error never enters the translation measure, except through the SE(3) rule, whose
prediction turns the neighbours' steps by their rotation errors: on a sharp SE(3) motion
that moves ``d`` a frame it reads at least about ``0.2 d`` times the rotation noise in
radians (0.7 mm at 1 degree and 20 cm a frame).

Each annihilator's residuals are measured robustly, per axis: from ``1.4826 MAD`` about
the median (the standard deviation of a normal law), the residuals beyond ``CLIP`` (2.5)
standard deviations are left out and the rest's root mean square, divided by that of a
normal law cut there, is the next estimate (a few rounds). The few frames of an impact, a
contact, a key of a spline or a coarse pose of a refinement do not move it, even when they
are a third of the residuals (the median alone would read such a third 1.6 times high).

Of all the estimates, each with its standard error ``0.75 s sqrt(K / 3N)`` (``N``
residuals over three axes, ``K`` the sum of the squared autocorrelations of the
residuals of white noise), the least upper bound ``s (1 + 2.5 se)`` bounds the noise: the
motion only adds. The estimates that may be of the noise alone (one standard error below
them reaches the bound) are averaged, weighted by ``1 / se^2``. Taking the least estimate
alone would read white noise low (the least of two dozen estimates of one value); on
white noise all are averaged, and on sharp exact motion only the annihilators that vanish
on it are kept. A bound is set only by an estimate of at least a quarter of the most
residuals any has (few residuals left between many contacts are chosen, not sampled).

Then, given a tolerance, again without the contacts: among few frames many contacts do
move the median. The velocity jumps that stand out of the tolerance plus 1.5 times the
noise's worst (``JUMPS``: the noise's own jumps, differences of two steps, reach about
``sqrt(6) / 2`` times its worst) are found, and every
residual whose frames hold one strictly inside is left out. Noise itself stays in: its
jumps do not stand out of it. An annihilator with fewer than ``MIN_FRAMES`` residuals left
out of more tells nothing; with none left the noise is measured with the contacts.

Measured (``tests/core/test_noise.py``, ``docs/noise.md``): the exact refinements (3
rounds, a frame per refined pose) of 8 random poses (coarse steps of 1.7 m and 25 degrees)
by every shipped scheme, SE(3) and SO(3) x R3, open and closed, read at most 0.02 mm and
0.0002 degrees (the differences alone: up to 1.5 mm and 0.018 degrees). Refined 2 rounds
(4 frames a control) the approximating schemes in SE(3) read up to 0.5 mm, and spins of
270 degrees a control more: their steps are too large for the predictions in SE(3). White
noise of 0.1 to 5 mm and 0.05 to 1 degree added to smooth and to sharp exact motion reads
within 20 % on every seed tried, within 5 % on average over them (a C1 spline keyed every
10 frames with 0.1 mm: 11 % high).

The noise's *worst* is the distance from the motion that the noise exceeds about once in
the ``n`` frames: ``s`` times the ``1 - 1/n`` quantile of the chi distribution with three
degrees of freedom (the norm of a three-axis normal error), 4.0 for 1000 frames. A smooth
motion through the keys leaves some key about that far, whatever its control count.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._fit_input import check_input, check_tolerance
from .groups import SE3, SO3, get_group
from .impacts import closed_velocity_jumps, velocity_jumps, visible_jump

__all__ = ["Noise", "chi3_quantile", "measure_noise", "noise_level"]

#: Fewer dense frames than this tell no noise from motion (the estimate is zero); an
#: annihilator with fewer residuals tells nothing.
MIN_FRAMES = 8
#: Orders of the differences.
ORDERS = (3, 4, 5, 6)
#: Odd rules of the interpolatory schemes in difference form: a new pose is
#: ``p_i exp(sum_m c_m v_{i+m})``, ``v_k`` the step between old poses ``k`` and ``k + 1``
#: (:file:`schemes.md`): four-point at its tension 1/16, six-point.
RULES = {
    "four_point": {-1: 1 / 16, 0: 1 / 2, 1: -1 / 16},
    "six_point": {-2: -3 / 256, -1: 11 / 128, 0: 1 / 2, 1: -11 / 128, 2: 3 / 256},
}
#: Masks of the dual schemes (Chaikin's annihilator is a fourth difference: the orders).
DUAL_MASKS = {"dfh": (-5, -7, 35, 105, 105, 35, -7, -5)}
#: An estimate sets the bound only from at least this share of the most residuals any has.
BOUND_SHARE = 0.25
#: A contact left out stands out of the tolerance plus this many times the noise's worst:
#: the noise's own velocity jumps (its second differences over a step) reach about
#: ``sqrt(6)`` times its worst, and a tolerance ``tol`` sees jumps of ``2 tol``.
JUMPS = 1.5
#: An estimate is averaged while this many standard errors below it reach the bound.
KEEP = 1.0
#: The bounds on the noise lie this many standard errors above the estimates.
AGREE = 2.5
#: Rows beyond this many standard deviations from the median are left out of a measure.
CLIP = 2.5
_CLIP_ROUNDS = 3
#: The root mean square of a standard normal law cut at ``CLIP``.
_CLIPPED = math.sqrt(1.0 - 2.0 * CLIP * math.exp(-0.5 * CLIP * CLIP) / math.sqrt(2 * math.pi)
                     / math.erf(CLIP / math.sqrt(2.0)))
#: Standard deviation of :func:`_robust_sigma` of ``N`` normal values, times ``sqrt(N)``.
CLIP_SE = 0.75


@dataclass(frozen=True, slots=True)
class Noise:
    """The noise of ``frames`` dense poses: standard deviation per axis of translation
    (``translation``, in the poses' units) and rotation (``rotation``, radians), and its
    worst over the frames (``worst_translation``, ``worst_rotation``, see the module)."""

    translation: float
    rotation: float
    worst_translation: float
    worst_rotation: float
    frames: int

    @property
    def worst(self) -> tuple[float, float]:
        return self.worst_translation, self.worst_rotation


def chi3_quantile(p: float) -> float:
    """``r`` with ``P(X > r) = p`` for the chi distribution with three degrees of freedom
    (the norm of a standard normal 3-vector), ``0 < p < 1``."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"p must lie strictly between 0 and 1, got {p!r}")

    def tail(r):
        return math.erfc(r / math.sqrt(2.0)) + math.sqrt(2.0 / math.pi) * r * math.exp(
            -0.5 * r * r)

    lo, hi = 0.0, 1.0
    while tail(hi) > p:
        hi *= 2.0
    for _ in range(200):  # the tail decreases: bisection to the last bit
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        lo, hi = (mid, hi) if tail(mid) > p else (lo, mid)
    return 0.5 * (lo + hi)


def _robust_sigma(d) -> float:
    """Standard deviation per axis of the rows of ``d (k, 3)``, the root mean square over
    the axes: from ``1.4826 MAD`` per axis about its median, the rows within ``CLIP``
    standard deviations of the median are kept and their root mean square, divided by that
    of a normal law cut there, is the next estimate (a few rounds). Rows far out (a
    contact, a key of a spline, a coarse pose of a refinement) do not count, even when
    they are many; on normal values it is nearly as precise as the plain standard
    deviation (``CLIP_SE``)."""
    c = d - np.median(d, axis=0)
    a = np.abs(c)
    s = 1.4826 * np.median(a, axis=0)
    for _ in range(_CLIP_ROUNDS):
        kept = a <= CLIP * s
        count = np.maximum(kept.sum(axis=0), 1)
        s = np.sqrt(np.sum(np.where(kept, c * c, 0.0), axis=0) / count) / _CLIPPED
    return float(np.sqrt(np.mean(s ** 2)))


def _divided(values, times, order):
    """``order``-th differences of ``values (k, 3)`` over ``times (k,)``, as the plain
    differences of evenly spaced samples at the median step would be."""
    d, h = values, float(np.median(np.diff(times)))
    for k in range(1, order + 1):
        d = np.diff(d, axis=0) / (times[k:] - times[:-k])[:, None]
    return d * (math.factorial(order) * h ** order)


def _spread(g, step) -> float:
    """``K``: the sum over lags (multiples of ``step``) of the squared autocorrelations of
    the residuals of filter ``g`` on white noise, taken every ``step`` frames."""
    g = np.asarray(g, dtype=np.float64)
    ac = np.correlate(g, g, mode="full")[len(g) - 1:] / float(g @ g)
    return float(1.0 + 2.0 * np.sum(ac[step::step] ** 2))


def _apply(g, x):
    """``sum_m g_m x_{a+m}`` for every ``a`` (rows of ``x``)."""
    m = len(g)
    out = g[0] * x[: len(x) - m + 1]
    for i in range(1, m):
        out = out + g[i] * x[i: len(x) - m + 1 + i]
    return out


class _Candidate:
    """One annihilator's residuals: ``trans``/``rot`` (``(k, 3)`` or None, already divided by
    the weights' norm), the first and last frame of each (``lo``, ``hi``) and ``K``."""

    __slots__ = ("trans", "rot", "lo", "hi", "spread")

    def __init__(self, trans, rot, lo, hi, spread):
        self.trans, self.rot, self.lo, self.hi, self.spread = trans, rot, lo, hi, spread


def _candidates(t, P, V):
    """Every annihilator's residuals on dense times ``t``, poses ``P``, steps ``V``."""
    n = len(t)
    out = []
    # angular velocity per step at the step's middle, in the body and in the world
    mid = 0.5 * (t[1:] + t[:-1])
    body = V[: n - 1, :3] / np.diff(t)[:, None]
    world = np.einsum("kij,kj->ki", P[:-1, :3, :3], body)
    h = float(np.median(np.diff(t)))
    pos = P[:, :3, 3]
    # the group's predictions and the rules hold on frames evenly spaced, as a
    # refinement's are
    even = np.ptp(np.diff(t)) <= 1e-9 * h
    turned = np.concatenate((np.zeros((1, 3)), np.cumsum(V[: n - 1, :3], axis=0)))
    predicted = {}   # the group's predictions of a filter (its weights), made once
    for k in ORDERS:
        if n <= k + 1:
            break
        norm = math.sqrt(math.comb(2 * k, k))
        g = np.array([(-1.0) ** (k - i) * math.comb(k, i) for i in range(k + 1)])
        lo = np.arange(n - k)
        trans = _divided(pos, t, k) / norm
        for w in (body, world):
            out.append(_Candidate(trans, _divided(w, mid, k - 1) * h / norm, lo, lo + k,
                                  _spread(g, 1)))
        if even and k % 2 == 0:  # (centred)
            pt, pr = predicted[tuple(g)] = _predicted(P, turned, g)
            out.append(_Candidate(pt / norm, pr / norm, lo, lo + k, _spread(g, 1)))
    if n < 2 * MIN_FRAMES or not even:
        return out
    # spin-aware steps over two frames, ``log(P_a^-1 P_{a+2})``: rotation, SE(3) twist
    R = P[:, :3, :3]
    rot2 = SO3.log_near(np.matmul(np.swapaxes(R[:-2], 1, 2), R[2:]),
                        V[: n - 2, :3] + V[1: n - 1, :3])
    rel2 = SE3.compose(SE3.inverse(P[:-2]), P[2:])
    tw2 = SE3.log_near(rel2, np.concatenate((rot2, rel2[:, :3, 3]), axis=1))
    for coef in RULES.values():
        lo_m, hi_m = min(coef), max(coef)
        # the weights of the rule on the frames j - 1 + 2 lo_m .. j + 1 + 2 hi_m, minus 1
        # at the predicted frame j
        g = np.zeros(2 * (hi_m - lo_m) + 3)
        for m, c in coef.items():
            g[2 * (m - lo_m) + 2] += c
            g[2 * (m - lo_m)] -= c
        g[-2 * lo_m] += 1.0          # the base frame j - 1
        g = -g
        g[-2 * lo_m + 1] += 1.0      # the predicted frame j
        norm = float(np.linalg.norm(g))
        j = np.arange(1 - 2 * lo_m, n - 1 - 2 * hi_m)  # frames predicted
        base = j - 1
        xi_r = sum(c * rot2[base + 2 * m] for m, c in coef.items())
        xi_se = sum(c * tw2[base + 2 * m] for m, c in coef.items())
        # rotation: log(R_hat^T R_j), R_hat = R_{j-1} exp(xi)
        Rh = np.matmul(R[base], SO3.exp(xi_r))
        rres = SO3.log(np.matmul(np.swapaxes(Rh, 1, 2), R[j])) / norm
        # translation in SO(3) x R3 (the rule on world translations) and in SE(3)
        lin = _apply(g, pos) / norm
        se = (pos[j] - SE3.compose(P[base], SE3.exp(xi_se))[:, :3, 3]) / norm
        for parity in (0, 1):
            sel = (j % 2) == parity
            rot, first, last = rres[sel], j[sel] - 1 + 2 * lo_m, j[sel] + 1 + 2 * hi_m
            for trans in (lin[sel], se[sel]):
                out.append(_Candidate(trans, rot, first, last, _spread(g, 2)))
    duals = [np.array([1.0, -4.0, 6.0, -4.0, 1.0])]  # Chaikin's: a fourth difference
    for mask in DUAL_MASKS.values():
        a = np.asarray(mask, dtype=np.float64)
        flip = np.array([(-1.0) ** i * c for i, c in enumerate(a[::-1])])
        duals.append(np.convolve(flip, [1.0, -1.0]))   # on poses; ``flip`` on the steps
    for g in duals:
        norm = float(np.linalg.norm(g))
        lo = np.arange(n - len(g) + 1)
        on_steps = np.polydiv(g[::-1], [-1.0, 1.0])[0][::-1]  # g = (1 - z) on_steps
        pt, pr = predicted.get(tuple(g)) or _predicted(P, turned, g)
        trans = [_apply(g, pos) / norm, pt / norm]
        rots = [_apply(on_steps, w * h) / norm for w in (body, world)] + [pr / norm]
        for parity in (0, 1):
            sel = (lo % 2) == parity
            tr = [x[sel] for x in trans]
            for a, r in ((tr[0], rots[0]), (tr[0], rots[1]), (tr[1], rots[2])):
                out.append(_Candidate(a, r[sel], lo[sel], lo[sel] + len(g) - 1,
                                      _spread(g, 2)))
    return out


def _predicted(P, turned, g):
    """Residuals of the filter ``g`` (weights summing to zero) made a prediction in the
    group: the middle frame ``c`` of each window from the others, ``P_b exp(sum_m a_m
    log(P_b^-1 P_m))`` with ``a_m = -g_m / g_c`` and ``b = c - 1``, against the frame, in
    SE(3) (the world translation) and in SO(3) (the rotation vector); the logarithms on
    the branches of the summed angular steps ``turned`` (spins). Times ``g_c``: as the
    linear residuals of ``g`` would be, up to the third order of the steps."""
    n, k = len(P), len(g)
    c = k // 2
    b = c - 1
    a = -np.asarray(g, dtype=np.float64) / g[c]
    start = np.arange(n - k + 1)
    base = P[start + b]
    Rt = np.swapaxes(base[:, :3, :3], 1, 2)
    xi = np.zeros((len(start), 6))
    for m in range(k):
        if m == c or a[m] == 0.0:
            continue
        rel = np.zeros((len(start), 4, 4))   # base^-1 P_m
        rel[:, :3, :3] = np.matmul(Rt, P[start + m, :3, :3])
        rel[:, :3, 3] = np.einsum("kij,kj->ki", Rt, P[start + m, :3, 3] - base[:, :3, 3])
        rel[:, 3, 3] = 1.0
        guess = np.concatenate((turned[start + m] - turned[start + b], rel[:, :3, 3]), axis=1)
        xi += a[m] * SE3.log_near(rel, guess)
    at = np.matmul(base, SE3.exp(xi))   # (its rotation is the SO(3) prediction)
    rot = SO3.log(np.matmul(np.swapaxes(at[:, :3, :3], 1, 2), P[start + c, :3, :3]))
    return (P[start + c, :3, 3] - at[:, :3, 3]) * g[c], rot * g[c]


def _pool(estimates) -> float | None:
    """The estimates ``(s, N, K)`` that may be of the noise alone, averaged (see the
    module)."""
    if not estimates:
        return None
    s = np.array([e[0] for e in estimates])
    count = np.array([e[1] for e in estimates])
    se = CLIP_SE * np.sqrt(np.array([e[2] for e in estimates]) / (3.0 * count))
    # the noise is below every bound; one of few residuals left among many says little
    # (its small-sample error is larger than ``se``, and the ones left were chosen)
    bound = float(np.min((s * (1.0 + AGREE * se))[count >= BOUND_SHARE * count.max()]))
    keep = s * (1.0 - KEEP * se) <= bound
    w = 1.0 / se[keep] ** 2
    return float(np.sum(w * s[keep]) / np.sum(w))


def measure_noise(t, P, V, tolerance=None, threshold=0.5, period=None) -> Noise:
    """The :class:`Noise` of checked dense times ``t (n,)``, poses ``P (n, 4, 4)`` and their
    step differences ``V`` (at least ``n - 1`` rows, rotation first; ``n`` when ``period``
    closes the motion); with ``tolerance``, without the contacts that stand out of it and
    the noise (velocity jumps by ``threshold``, see the module)."""
    n = len(t)
    if n < MIN_FRAMES:
        return Noise(0.0, 0.0, 0.0, 0.0, n)
    cands = _candidates(t, P, V)
    first = _measure(cands, n)
    if tolerance is None or n < max(4, MIN_FRAMES):
        return first
    floor = visible_jump(t, (tolerance[0] + JUMPS * first.worst_translation,
                             tolerance[1] + JUMPS * first.worst_rotation))
    jumps = (closed_velocity_jumps(t, P, V, period, threshold, floor) if period is not None
             else velocity_jumps(t, P, V, threshold, 4, floor))
    without = _measure(cands, n, jumps) if len(jumps) else None
    return first if without is None else without


def _measure(cands, n, jumps=None) -> Noise | None:
    """The noise of the annihilators' residuals ``cands`` of ``n`` frames, leaving out the
    residuals that the velocity jumps at the frames ``jumps`` change; None when too few are
    left to tell."""
    # a velocity jump at frame f changes the residuals over frames lo .. hi with
    # lo < f < hi: ``before[x]``, the jump frames before frame x, counts them
    at = np.zeros(n, dtype=np.intp)
    if jumps is not None and len(jumps):
        at[np.asarray(jumps, dtype=np.intp)] = 1
    before = np.concatenate(([0], np.cumsum(at)))
    est_t, est_r, short = [], [], []
    done = {}   # residuals shared by candidates, measured once

    def sigma(x, clean):
        key = id(x)
        if key not in done:
            done[key] = _robust_sigma(x if clean.all() else x[clean])
        return done[key]

    for c in cands:
        clean = (before[c.hi] - before[c.lo + 1]) == 0
        count = int(clean.sum())
        if count == 0:
            continue
        est = ((sigma(c.trans, clean), count, c.spread), (sigma(c.rot, clean), count, c.spread))
        if count >= MIN_FRAMES:
            est_t.append(est[0])
            est_r.append(est[1])
        elif clean.all():   # a short motion: what it has
            short.append(est)
    if not est_t:
        est_t, est_r = [e[0] for e in short], [e[1] for e in short]
    s_t, s_r = _pool(est_t), _pool(est_r)
    if s_t is None:                     # (nearly) every residual spans a jump
        return None
    q = chi3_quantile(1.0 / n)
    return Noise(s_t, s_r, q * s_t, q * s_r, n)


def noise_level(times, poses, group="SE3", differences=None, tolerance=None,
                impact_threshold=0.5) -> Noise:
    """The noise of dense motion (see the module): how far its poses jitter about an exact
    motion, per axis and at worst over its frames; zero below 8 frames.

    ``times``, ``poses`` and ``differences`` as for :func:`.fit.fit_controls` (open motion).
    Exact motion, smooth or sharp (a simulation, an animated path, a refinement) measures
    near zero; a capture's jitter of standard deviation ``s`` per axis measures about
    ``s``. With ``tolerance`` (translation, rotation in radians) the contacts that stand out
    of it and the noise (velocity jumps by ``impact_threshold``, as :func:`.fit.find_impacts`
    finds them) are left out, as :func:`.fit.fit_controls` measures it.
    """
    G = get_group(group)
    t, P, V, _ = check_input(times, poses, G, False, None, differences)
    tol = None if tolerance is None else check_tolerance(tolerance)
    return measure_noise(t, P, V, tol, float(impact_threshold))
