"""Blender's evaluation of an F-curve key segment, redone in numpy in float32.

BKE ``fcurve_eval_keyframes_interpolate`` for CONSTANT, LINEAR and BEZIER segments, as
Blender computes it per frame: the handles shortened to the segment
(BKE_fcurve_correct_bezpart), the frame cubic's float32 coefficients, its root found as
Blender's ``findzero`` finds it (Cardano's formulas in float64, the first root in range in
Blender's order), the value cubic evaluated there. :func:`segment_table` computes the parts
that do not depend on the frame once per segment; :func:`table_values` evaluates segments
at frames; :func:`segment_values` does both. :mod:`.curves` reads the curves and decides
which frames come from here and which from ``FCurve.evaluate``.
"""

from __future__ import annotations

import bpy
import numpy as np

__all__ = ["BEZIER", "CONSTANT", "EXACT_GAP", "LINEAR", "SEGMENT_BEZIER", "SEGMENT_BLENDER",
           "SEGMENT_HOLD", "SEGMENT_LINEAR", "bezier_parameter", "bezier_parameters",
           "segment_table", "segment_values", "table_values"]

_KEY_PROPS = bpy.types.Keyframe.bl_rna.properties
LINEAR = _KEY_PROPS["interpolation"].enum_items["LINEAR"].value
CONSTANT = _KEY_PROPS["interpolation"].enum_items["CONSTANT"].value
BEZIER = _KEY_PROPS["interpolation"].enum_items["BEZIER"].value

# Blender's evaluation of a key segment (BKE fcurve_eval_keyframes_interpolate), in float32
# as Blender computes it. A time within EXACT_GAP of a key takes that key's value (Blender's
# binary search threshold); the cubic root search accepts roots in [ROOT_LO, ROOT_HI].
_F32 = np.float32
EXACT_GAP = _F32(0.0001)
_FLAT = _F32(np.finfo(np.float32).eps)
ROOT_LO = _F32(-1.0e-10)
ROOT_HI = _F32(1.000001)


def _cube_root(d):
    """Blender's real cube root, float64: exp(log(|d|) / 3) with the sign of d (0 at 0:
    exp(-inf))."""
    with np.errstate(divide="ignore"):
        return np.copysign(np.exp(np.log(np.abs(d)) / 3.0), d)


def _first_root(u, found, rows, *candidates):
    """u[rows], found[rows]: the first of ``candidates`` (float64, Blender's order) that
    lies in [ROOT_LO, ROOT_HI] once rounded to float32."""
    best = np.zeros(len(rows), dtype=np.float32)
    ok = np.zeros(len(rows), dtype=bool)
    for r in candidates:
        r32 = r.astype(np.float32)
        new = ~ok & (r32 >= ROOT_LO) & (r32 <= ROOT_HI)
        best[new] = r32[new]
        ok |= new
    u[rows] = best
    found[rows] = ok


def bezier_parameter(x, q0, q1, q2, q3):
    """(u, found): the parameter u (float32) of a Bezier segment whose frames are the
    control values q0..q3 (float32, handles corrected) where it reaches frame ``x``, as
    Blender's root search finds it: the cubic's coefficients in float32, its roots in
    float64 by Cardano's formulas (one branch by the sign of the discriminant, a quadratic,
    linear or constant equation when the leading terms vanish), rounded to float32, the first
    root in [ROOT_LO, ROOT_HI] in Blender's order. ``found`` is False where no root lies
    there (Blender then returns 0.0; the callers evaluate those through Blender). Each
    branch is computed on its own samples only."""
    f3 = _F32(3.0)
    c0 = (q0 - x).astype(np.float64)
    c1 = (f3 * (q1 - q0)).astype(np.float64)
    c2 = (f3 * (q0 - _F32(2.0) * q1 + q2)).astype(np.float64)
    c3 = (q3 - q0 + f3 * (q1 - q2)).astype(np.float64)
    n = len(c0)
    u = np.zeros(n, dtype=np.float32)
    found = np.zeros(n, dtype=bool)
    cubic = c3 != 0.0
    with np.errstate(all="ignore"):
        i = np.flatnonzero(cubic)
        if i.size:
            d3 = c3[i]
            a = c2[i] / d3
            b = c1[i] / d3
            c = c0[i] / d3
            a = a / 3
            p = b / 3 - a * a
            q = (2 * a * a * a - a * b + c) / 2
            d = q * q + p * p * p
            _cardano(u, found, i, a, q, d, lambda j: (np.sqrt(-(p[j] * p[j] * p[j])),
                                                      np.sqrt(-p[j])))
        i = np.flatnonzero(~cubic)
        if i.size:                        # c2 u^2 + c1 u + c0 = 0
            a, b, c = c2[i], c1[i], c0[i]
            quad = a != 0.0
            disc = b * b - 4 * a * c
            j = np.flatnonzero(quad & (disc > 0))
            if j.size:
                sq = np.sqrt(disc[j])
                _first_root(u, found, i[j], (-b[j] - sq) / (2 * a[j]),
                            (-b[j] + sq) / (2 * a[j]))
            j = np.flatnonzero(quad & (disc == 0))
            if j.size:
                _first_root(u, found, i[j], -b[j] / (2 * a[j]))
            j = np.flatnonzero(~quad & (b != 0.0))
            if j.size:
                _first_root(u, found, i[j], -c[j] / b[j])
            j = np.flatnonzero(~quad & (b == 0.0) & (c == 0.0))
            found[i[j]] = True            # u = 0
    return u, found


#: What a key segment evaluates by (:func:`segment_table`): held, linear, Bezier, or by
#: Blender (the easings).
SEGMENT_HOLD, SEGMENT_LINEAR, SEGMENT_BEZIER, SEGMENT_BLENDER = 0, 1, 2, 3


def segment_table(x0, y0, x1, y1, hr, hl, ipo) -> dict:
    """Everything about key segments that does not depend on the frame (float32 inputs, one
    entry per segment: start key (x0, y0), end key (x1, y1), the start key's right handle
    ``hr`` and the end key's left handle ``hl`` ((.., 2) frame, value), the start key's
    interpolation ``ipo``), computed once per segment as Blender computes it per frame.

    CONSTANT (or a segment of no duration) holds the start value; LINEAR is
    ``change * time / duration + begin``; BEZIER holds the start value when keys and handles
    are flat (within float32 epsilon), else its handles are shortened to the segment's
    duration (BKE_fcurve_correct_bezpart: a handle reaching past the other key is scaled
    about its key, frame and value) and the frame cubic's coefficients and the parts of
    Cardano's formulas that depend on them only are kept, with the value cubic's
    coefficients. Other interpolations (the easings) are marked for Blender.
    """
    kind = np.full(len(x0), SEGMENT_BLENDER, dtype=np.int8)
    dur = x1 - x0
    const = (ipo == CONSTANT) | (dur == 0)
    kind[(ipo == BEZIER) & ~const] = SEGMENT_BEZIER
    kind[(ipo == LINEAR) & ~const] = SEGMENT_LINEAR
    v2x, v2y, v3x, v3y = hr[:, 0], hr[:, 1], hl[:, 0], hl[:, 1]
    flat = ((np.abs(y0 - y1) < _FLAT) & (np.abs(v2y - v3y) < _FLAT)
            & (np.abs(v3y - y1) < _FLAT))
    kind[const | ((kind == SEGMENT_BEZIER) & flat)] = SEGMENT_HOLD
    # Handle correction: no handle longer (in frames) than the segment.
    h1x, h1y, h2x, h2y = x0 - v2x, y0 - v2y, x1 - v3x, y1 - v3y
    len1, len2 = np.abs(h1x), np.abs(h2x)
    some = (len1 + len2) != 0
    f3, f2 = _F32(3.0), _F32(2.0)
    with np.errstate(all="ignore"):
        long1, long2 = some & (len1 > dur), some & (len2 > dur)
        fac1, fac2 = dur / len1, dur / len2
        v2x = np.where(long1, x0 - fac1 * h1x, v2x)
        v2y = np.where(long1, y0 - fac1 * h1y, v2y)
        v3x = np.where(long2, x1 - fac2 * h2x, v3x)
        v3y = np.where(long2, y1 - fac2 * h2y, v3y)
        # The frame cubic (findzero: float32 coefficients, float64 solution) ...
        c1 = (f3 * (v2x - x0)).astype(np.float64)
        c2 = (f3 * (x0 - f2 * v2x + v3x)).astype(np.float64)
        c3 = (x1 - x0 + f3 * (v2x - v3x)).astype(np.float64)
        a = c2 / c3
        b = c1 / c3
        a = a / 3
        p = b / 3 - a * a
        p3 = p * p * p
        table = dict(
            kind=kind, x0=x0, y0=y0, y1=y1, change=y1 - y0, dur=dur,
            q=(x0, v2x, v3x, x1), cubic=c3 != 0.0, c3=c3, a=a, p=p, p3=p3,
            aab=2 * a * a * a - a * b, s=np.sqrt(-p3), sp=np.sqrt(-p),
            # ... and the value cubic (berekeny, float32).
            y=(y0, f3 * (v2y - y0), f3 * (y0 - f2 * v2y + v3y), y1 - y0 + f3 * (v2y - v3y)))
    return table


def table_values(table, g, t, parameters=None):
    """(values float32, done): key segments ``g`` of ``table`` at frames ``t`` (float32),
    strictly inside them; done is False where Blender must be asked (an easing, no root).
    ``parameters(i)``: (u, found) of the rows i (those of Bezier segments) when already
    known (:func:`bezier_parameters` of the same segments and frames), else searched."""
    kind = table["kind"][g]
    values = table["y0"][g].copy()
    done = kind != SEGMENT_BLENDER
    i = np.flatnonzero(kind == SEGMENT_LINEAR)
    if i.size:
        gi = g[i]
        values[i] = table["change"][gi] * (t[i] - table["x0"][gi]) / table["dur"][gi] \
            + table["y0"][gi]
    i = np.flatnonzero(kind == SEGMENT_BEZIER)
    if i.size:
        gi = g[i]
        u, found = (bezier_parameters(table, gi, t[i]) if parameters is None
                    else parameters(i))
        y0, y1, y2, y3 = (c[gi] for c in table["y"])
        uu = u * u
        values[i] = y0 + u * y1 + uu * y2 + uu * u * y3
        done[i] = found
    return values, done


def bezier_parameters(table, g, t):
    """(u float32, found): the parameter of Bezier segments ``g`` of ``table`` where they
    reach frames ``t`` (float32), as :func:`bezier_parameter` finds it. A function of the
    segment's frame geometry (its corrected frames ``table["q"]``) and the frame only."""
    u = np.zeros(len(g), dtype=np.float32)
    found = np.zeros(len(g), dtype=bool)
    cubic = table["cubic"][g]
    j = np.flatnonzero(cubic)
    if j.size:
        _cubic_parameter(table, g[j], t[j], u, found, j)
    j = np.flatnonzero(~cubic)
    if j.size:                     # a segment whose frame cubic is of lower degree
        q0, q1, q2, q3 = (q[g[j]] for q in table["q"])
        u[j], found[j] = bezier_parameter(t[j], q0, q1, q2, q3)
    return u, found


def _cubic_parameter(table, g, t, u, found, rows):
    """u[rows], found[rows]: :func:`bezier_parameter` for segments whose frame cubic is
    cubic, from the segment parts of ``table`` (the same float64 operations)."""
    c0 = (table["q"][0][g] - t).astype(np.float64)
    with np.errstate(all="ignore"):
        a = table["a"][g]
        q = (table["aab"][g] + c0 / table["c3"][g]) / 2
        d = q * q + table["p3"][g]
        _cardano(u, found, rows, a, q, d, lambda j: (table["s"][g[j]], table["sp"][g[j]]))


def _cardano(u, found, rows, a, q, d, trig):
    """u[rows], found[rows]: the root of Blender's solve_cubic for the depressed cubic of
    ``a`` (c2 / c3 / 3), ``q`` and the discriminant ``d`` (float64, one per row), by the
    branch of the sign of d. ``trig(j)``: sqrt(-p^3) and sqrt(-p) of rows j (d < 0)."""
    pos = d > 0.0
    zero = d == 0.0
    j = np.flatnonzero(pos)
    if j.size:                    # one real root
        t = np.sqrt(d[j])
        qj = q[j]
        _first_root(u, found, rows[j], _cube_root(-qj + t) + _cube_root(-qj - t) - a[j])
    j = np.flatnonzero(zero)
    if j.size:                    # a double root
        t = _cube_root(-q[j])
        _first_root(u, found, rows[j], 2 * t - a[j], -t - a[j])
    j = np.flatnonzero(~pos & ~zero)
    if j.size:                    # three real roots
        s, t = trig(j)
        phi = np.arccos(-q[j] / s)
        pc = np.cos(phi / 3)
        qc = np.sqrt(3 - 3 * pc * pc)
        aj = a[j]
        _first_root(u, found, rows[j], 2 * t * pc - aj, -t * (pc + qc) - aj, -t * (pc - qc) - aj)


def segment_values(t, x0, y0, x1, y1, hr, hl, ipo):
    """(values, done): Blender's values of key segments at frames ``t`` (float32 arrays of
    one length: the frames, each segment's start key (x0, y0), end key (x1, y1), the start
    key's right handle ``hr`` and the end key's left handle ``hl`` ((.., 2) frame, value),
    and the start key's interpolation ``ipo``), for frames strictly between the two keys
    (:func:`segment_table`, the parameter by :func:`bezier_parameter`'s formulas, the
    value at it), all in float32 as Blender computes it. ``done`` is False where Blender's
    own evaluation must be asked: other interpolations (the easings), no root found.
    """
    table = segment_table(x0, y0, x1, y1, hr, hl, ipo)
    return table_values(table, np.arange(len(t)), t)
