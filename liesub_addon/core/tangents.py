"""Tangents of keyed channel values and the Bezier handles that follow them.

A refined sequence of keys, written channel by channel (location, rotation channel values,
scale), plays LINEAR between its keys: continuous, with a corner at every key. With Bezier
keys whose handles lie on the tangent of the refined motion the played curve is C1 across
keys and stays on the smooth curve through the keys to first order between them.

:func:`key_slopes` estimates d value / d time at every key from the keys themselves, by the
three-point rule on a nonuniform grid: the derivative, at the middle time, of the parabola
through a key and its two neighbours,

    d_i = (h_r s_l + h_l s_r) / (h_l + h_r),

with ``s_l``, ``s_r`` the secants and ``h_l``, ``h_r`` the time steps on the left and the
right of key i (second order, exact for quadratics on any grid). At the first and the last
key of an open sequence the parabola through the first (last) three keys is differentiated
there: ``d_0 = s_0 + (s_0 - s_1) h_0 / (h_0 + h_1)`` (the secant alone for two keys). A
closed (periodic) sequence ends with its closing key, one period after the first key and
the same pose: its first key takes the last interval as its left neighbour, and the closing
key the first key's slope, so the tangent is one across the seam.

:func:`bezier_handles` puts each key's handles at a third of the neighbouring time steps on
that tangent: ``(t - h_l / 3, v - d h_l / 3)`` and ``(t + h_r / 3, v + d h_r / 3)``. The
time of a Bezier segment is then linear in its parameter and the segment is the cubic
Hermite interpolant of the two keys' values and slopes.

Sequences are given one after the other with their lengths, so many items of one kind are
handled in one set of array operations (no loop over sequences or keys).
:func:`seam_signs` says how rotation channel values continue past a closed sequence's seam.
Nothing here imports Blender.
"""

from __future__ import annotations

import numpy as np

from .conversions import ROTATION_MODES

__all__ = ["bezier_handles", "key_slopes", "seam_signs"]

# A whole-turn offset of an Euler angle is taken as one within this many radians.
_TURN_TOL = 1e-4


def _layout(times, values, lens, closed, signs):
    t = np.asarray(times, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    if t.ndim != 1:
        raise ValueError(f"times must have shape (T,), got {t.shape}")
    flat = v.ndim == 1
    if flat:
        v = v[:, None]
    if v.ndim != 2 or len(v) != len(t):
        raise ValueError(f"values must have shape ({len(t)},) or ({len(t)}, c), got "
                         f"{np.shape(values)}")
    lens = np.array([len(t)] if lens is None else lens, dtype=np.intp).reshape(-1)
    if np.any(lens < 2) or lens.sum() != len(t):
        raise ValueError(f"every sequence needs at least 2 keys and the lengths must add up "
                         f"to {len(t)}, got {lens.tolist()}")
    first = np.concatenate(([0], np.cumsum(lens)[:-1])).astype(np.intp)
    last = first + lens - 1
    closed = np.broadcast_to(np.asarray(closed, dtype=bool), lens.shape)
    if signs is None:
        s = np.ones((len(lens), v.shape[1]))
    else:
        s = np.broadcast_to(np.asarray(signs, dtype=np.float64), (len(lens), v.shape[1]))
    inside = np.ones(len(t), dtype=bool)
    inside[last] = False
    if np.any(np.diff(t)[inside[:-1]] <= 0):
        raise ValueError("times must increase within each sequence")
    return t, v, flat, lens, first, last, closed, s, inside


def _steps(t, first, last, closed):
    """Time steps on the left and the right of every key (an open end: the one step it
    has, so that its handles are symmetric)."""
    h = np.diff(t)
    left = np.empty_like(t)
    right = np.empty_like(t)
    left[1:] = h
    right[:-1] = h
    left[first] = np.where(closed, t[last] - t[last - 1], t[first + 1] - t[first])
    right[last] = np.where(closed, t[first + 1] - t[first], t[last] - t[last - 1])
    return left, right


def key_slopes(times, values, lens=None, closed=False, signs=None) -> np.ndarray:
    """d value / d time at every key (see the module text for the rule).

    ``times (T,)`` and ``values (T,)`` or ``(T, c)``: sequences one after the other, each
    with increasing times; ``lens (B,)`` their lengths (each at least 2; default one
    sequence). ``closed`` (bool or ``(B,)``): the sequence is periodic and its last key is
    the closing key, one period after the first. ``signs`` (``(c,)`` or ``(B, c)``, +1 or
    -1; default +1) say how a closed sequence's channel values continue past the seam:
    ``v(t + period) = sign * v(t) + (v_closing - sign * v_first)``. +1 is a channel that
    repeats, or repeats with an offset (a spin: Euler angles that grow by whole turns);
    -1 a quaternion component whose closing key has the other sign.

    Returns the slopes, the shape of ``values``.
    """
    t, v, flat, lens, first, last, closed, s, inside = _layout(times, values, lens, closed,
                                                               signs)
    h = np.where(inside[:-1], np.diff(t), 1.0)    # the step from one sequence to the next
    sec = np.diff(v, axis=0) / h[:, None]
    hl, hr = _steps(t, first, last, closed)
    sl = np.empty_like(v)
    sr = np.empty_like(v)
    sl[1:] = sec
    sr[:-1] = sec
    # Seams: the secant of the last interval, carried over by the sign, left of the first
    # key (the closing key is not used: its slope is the first key's).
    sl[first] = s * sec[last - 1]
    sr[last] = sec[last - 1]
    d = (hr[:, None] * sl + hl[:, None] * sr) / (hl + hr)[:, None]
    d[last] = s * d[first]
    # Open ends: the parabola through the end's three keys (two keys: the secant).
    op = ~closed
    three = op & (lens >= 3)
    a, z = first[three], last[three]
    h0, h1 = hr[a], hr[a + 1]
    d[a] = sec[a] + (sec[a] - sec[a + 1]) * (h0 / (h0 + h1))[:, None]
    h0, h1 = hl[z], hl[z - 1]
    d[z] = sec[z - 1] + (sec[z - 1] - sec[z - 2]) * (h0 / (h0 + h1))[:, None]
    two = op & (lens == 2)
    d[first[two]] = sec[first[two]]
    d[last[two]] = sec[first[two]]
    return d[:, 0] if flat else d


def bezier_handles(times, values, lens=None, closed=False, signs=None):
    """Left and right Bezier handles of every key on its :func:`key_slopes` tangent.

    Arguments as for :func:`key_slopes`. Returns ``(left, right)``, each ``(T, c, 2)``
    (``(T, 2)`` for values ``(T,)``): per key and channel the handle's (time, value),
    ``(t - h_l / 3, v - d h_l / 3)`` and ``(t + h_r / 3, v + d h_r / 3)`` with ``h_l``,
    ``h_r`` the time steps to the neighbouring keys (across the seam of a closed sequence;
    an open end's missing step is its one step, so the handles stay on the tangent).
    """
    t, v, flat, lens, first, last, closed, s, _ = _layout(times, values, lens, closed, signs)
    d = key_slopes(t, v, lens, closed, s)
    hl, hr = _steps(t, first, last, closed)
    left = np.empty(v.shape + (2,))
    right = np.empty(v.shape + (2,))
    left[..., 0] = (t - hl / 3.0)[:, None]
    right[..., 0] = (t + hr / 3.0)[:, None]
    left[..., 1] = v - d * (hl / 3.0)[:, None]
    right[..., 1] = v + d * (hr / 3.0)[:, None]
    if flat:
        return left[:, 0], right[:, 0]
    return left, right


def seam_signs(mode: str, first, closing) -> np.ndarray:
    """How rotation channel values continue past the seam of closed sequences.

    ``first``, ``closing`` ``(B, nr)``: the channel values (``mode`` as in
    :mod:`.conversions`) of each sequence's first and closing key, the same rotation.
    Returns ``signs (B, nr)`` for :func:`key_slopes`: the closing values are
    ``sign * first + offset`` and the whole sequence continues that way. A quaternion
    whose closing key has the other sign: -1 on every component. Axis-angle whose closing
    axis points the other way, ``(-angle, -axis)`` up to whole turns: -1 on every
    component. Euler angles that close on the other one of the two solutions
    ``(a + pi, pi - b, c + pi)``: -1 on the middle angle. Otherwise +1 (the values repeat,
    or grow by whole turns: a spin).
    """
    if mode not in ROTATION_MODES:
        raise ValueError(f"unknown rotation mode {mode!r}; expected one of {ROTATION_MODES}")
    a = np.asarray(first, dtype=np.float64)
    z = np.asarray(closing, dtype=np.float64)
    signs = np.ones(a.shape)
    if mode == "QUATERNION":
        signs[np.sum(a * z, axis=1) < 0] = -1.0
    elif mode == "AXIS_ANGLE":
        signs[np.sum(a[:, 1:] * z[:, 1:], axis=1) < 0] = -1.0
    else:
        j = "XYZ".index(mode[1])
        step = z[:, j] - a[:, j]
        turns = np.abs(step - 2 * np.pi * np.round(step / (2 * np.pi))) < _TURN_TOL
        signs[~turns, j] = -1.0
    return signs
