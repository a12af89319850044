"""The noise of dense motion: how far a capture's keys jitter about the motion under them.

A tracked or captured body's keys carry noise: every frame is off the true motion by a
small random amount. No smooth motion follows it, so a fit whose tolerance lies below the
noise needs about as many control poses as there are frames. :func:`noise_level` measures
the noise from the keys alone:

- Translation: the ``k``-th differences of the positions, ``k`` = 3 to 6 (divided
  differences on uneven times, brought back to the median step). A smooth motion's are of
  the order of ``h^k`` (``h`` the frame step over the motion's own time scale), gravity's
  are zero; white noise of standard deviation ``s`` per axis gives ``k``-th differences of
  standard deviation ``sqrt(C(2k, k)) s`` (``sqrt(20) s`` for the third). Each order
  estimates ``s``; the motion adds to each, less the higher the order while the motion is
  smooth at the frame step, so the least estimate is taken (a fast motion, or one rough at
  the frame step, still adds some).
- Rotation: the same differences of the orientation, as differences of the angular steps
  ``log(R_j^T R_{j+1})`` (the spin-aware differences when given), in the body and in the
  world frame; the least of them (a fast spin about an axis fixed in the body turns the
  rest of the motion every frame as the world sees it, and one about a world axis as the
  body sees it).
- All through the median absolute deviation (``1.4826 MAD`` is the standard deviation of
  a normal law), per axis: the few frames of an impact or a contact do not move it.
- Then, given a tolerance, again without the contacts: among few frames many contacts do
  move the median. The velocity jumps that stand out of the tolerance plus the noise's
  worst (those :func:`.fit.fit_controls` splits at above the noise) are found, and every
  difference whose frames hold one strictly inside (the differences it changes) is left
  out. Measured on a simulated die baked with Blender's Bake To Keyframes (which removes
  the keys of its rests: 62 keys): 0.082 mm with the contacts, 0.013 mm without; baked
  every third frame (24 keys), 0.30 mm and 0.070 mm. Noise itself stays in: its jumps do
  not stand out of it. An order with fewer than ``MIN_FRAMES`` differences left out of
  more tells nothing; with no order left the noise is measured with the contacts.

The noise's *worst* is the distance from the motion that the noise exceeds about once in
the ``n`` frames: ``s`` times the ``1 - 1/n`` quantile of the chi distribution with three
degrees of freedom (the norm of a three-axis normal error), 4.0 for 1000 frames. A smooth
motion through the keys leaves some key about that far, whatever its control count.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._fit_input import _check_input, _check_tolerance
from .groups import get_group
from .impacts import closed_velocity_jumps, velocity_jumps, visible_jump

__all__ = ["Noise", "chi3_quantile", "measure_noise", "noise_level"]

#: Fewer dense frames than this tell no noise from motion (the estimate is zero).
MIN_FRAMES = 8
#: Orders of the differences: the noise is the least of their estimates.
ORDERS = (3, 4, 5, 6)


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
    """Standard deviation per axis of the rows of ``d (k, 3)``: 1.4826 MAD per axis about
    its median, the root mean square over the axes."""
    mad = np.median(np.abs(d - np.median(d, axis=0)), axis=0)
    return float(np.sqrt(np.mean((1.4826 * mad) ** 2)))


def _divided(values, times, order):
    """``order``-th differences of ``values (k, 3)`` over ``times (k,)``, as the plain
    differences of evenly spaced samples at the median step would be."""
    d, h = values, float(np.median(np.diff(times)))
    for k in range(1, order + 1):
        d = np.diff(d, axis=0) / (times[k:] - times[:-k])[:, None]
    return d * (math.factorial(order) * h ** order)


def measure_noise(t, P, V, tolerance=None, threshold=0.5, period=None) -> Noise:
    """The :class:`Noise` of checked dense times ``t (n,)``, poses ``P (n, 4, 4)`` and their
    step differences ``V`` (at least ``n - 1`` rows, rotation first; ``n`` when ``period``
    closes the motion); with ``tolerance``, without the contacts that stand out of it and
    the noise (velocity jumps by ``threshold``, see the module)."""
    first = _measure(t, P, V)
    if tolerance is None or len(t) < max(4, MIN_FRAMES):
        return first
    floor = visible_jump(t, (tolerance[0] + first.worst_translation,
                             tolerance[1] + first.worst_rotation))
    jumps = (closed_velocity_jumps(t, P, V, period, threshold, floor) if period is not None
             else velocity_jumps(t, P, V, threshold, 4, floor))
    without = _measure(t, P, V, jumps) if len(jumps) else None
    return first if without is None else without


def _measure(t, P, V, jumps=None) -> Noise | None:
    """:func:`measure_noise` leaving out the differences that the velocity jumps at the
    frames ``jumps`` change; None when too few are left to tell."""
    n = len(t)
    if n < MIN_FRAMES:
        return Noise(0.0, 0.0, 0.0, 0.0, n)
    # a velocity jump at frame j changes the k-th differences over frames a .. a + k with
    # a < j < a + k (and the (k-1)-th of the steps a .. a + k - 1): ``before[x]``, the jump
    # frames before frame x, counts them
    at = np.zeros(n, dtype=np.intp)
    if jumps is not None and len(jumps):
        at[np.asarray(jumps, dtype=np.intp)] = 1
    before = np.concatenate(([0], np.cumsum(at)))
    # angular velocity per step at the step's middle, in the body and in the world. A spin
    # about an axis fixed in the body is smooth in the world, one about an axis fixed in the
    # world is smooth in the body (the other frame sees the rest of the motion turned by
    # the spin, every frame): the smoother one tells the noise.
    mid = 0.5 * (t[1:] + t[:-1])
    body = V[: n - 1, :3] / np.diff(t)[:, None]
    world = np.einsum("kij,kj->ki", P[:-1, :3, :3], body)
    h = float(np.median(np.diff(t)))
    s_t = s_r = math.inf
    for k in ORDERS:
        if n <= k + 1:
            break
        # the k-th differences over frames a .. a + k with no jump frame strictly inside
        clean = (before[k:n] - before[1:n - k + 1]) == 0
        if not clean.all() and clean.sum() < MIN_FRAMES:
            continue
        # the standard deviation of a k-th difference of unit white noise: sqrt(C(2k, k))
        norm = math.sqrt(math.comb(2 * k, k))
        s_t = min(s_t, _robust_sigma(_divided(P[:, :3, 3], t, k)[clean]) / norm)
        s_r = min(s_r, *(_robust_sigma((_divided(w, mid, k - 1) * h)[clean]) / norm
                         for w in (body, world)))
    if not math.isfinite(s_t):          # (nearly) every difference spans a jump
        return None
    q = chi3_quantile(1.0 / n)
    return Noise(s_t, s_r, q * s_t, q * s_r, n)


def noise_level(times, poses, group="SE3", differences=None, tolerance=None,
                impact_threshold=0.5) -> Noise:
    """The noise of dense motion (see the module): how far its poses jitter about a smooth
    motion, per axis and at worst over its frames; zero below 8 frames.

    ``times``, ``poses`` and ``differences`` as for :func:`.fit.fit_controls` (open motion).
    Clean motion (a simulation, an animated path) measures near zero; a capture's
    jitter of standard deviation ``s`` per axis measures about ``s``. With ``tolerance``
    (translation, rotation in radians) the contacts that stand out of it and the noise
    (velocity jumps by ``impact_threshold``, as :func:`.fit.find_impacts` finds them) are
    left out, as :func:`.fit.fit_controls` measures it.
    """
    G = get_group(group)
    t, P, V, _ = _check_input(times, poses, G, False, None, differences)
    tol = None if tolerance is None else _check_tolerance(tolerance)
    return measure_noise(t, P, V, tol, float(impact_threshold))
