"""The checks of dense motion given to :mod:`.fit` and :mod:`.noise`: times, poses, spin-aware
differences, period and tolerance, each a ``ValueError`` naming the problem.

The module's internal interface, imported by :mod:`.fit`, :mod:`.model` and :mod:`.noise`:
:func:`check_input`, :func:`check_tolerance` and :data:`DEFAULT_TOLERANCE`."""

from __future__ import annotations

import math

import numpy as np

#: The tolerance (translation, rotation in radians) of a fit given none: 1e-3 (1 mm in
#: metres) and 0.5 degrees.
DEFAULT_TOLERANCE = (1e-3, math.radians(0.5))


def check_input(times, poses, G, closed, period, differences):
    """Validated ``t, P, V`` (dense step differences) and ``period``; ValueError otherwise."""
    try:
        t, P = np.asarray(times, dtype=np.float64), np.asarray(poses, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError("times and poses must be arrays of numbers") from exc
    if t.ndim != 1:
        raise ValueError(f"dense times must have shape (n,), got {t.shape}")
    if P.shape != (len(t), 4, 4):
        raise ValueError(f"dense poses must have shape {(len(t), 4, 4)} for {len(t)} dense "
                         f"times, got {P.shape}")
    for arr, what in ((t, "times"), (P.reshape(len(P), -1), "poses")):
        ok = np.isfinite(arr).reshape(len(arr), -1).all(axis=1)
        if not ok.all():
            raise ValueError(f"dense {what} contain NaN or infinite values (first at frame "
                             f"{int(np.argmin(ok))})")
    need = 3 if closed else 2
    if len(t) < need:
        raise ValueError(f"fitting {'closed' if closed else 'open'} motion needs at least "
                         f"{need} dense frames, got {len(t)}")
    if np.any(np.diff(t) <= 0):
        i = int(np.argmax(np.diff(t) <= 0))
        raise ValueError(f"dense times must increase: times[{i + 1}] = {t[i + 1]} <= {t[i]}")
    G.validate(P, "dense poses")
    if closed:
        period = t[-1] - t[0] + float(np.median(np.diff(t))) if period is None else period
        period = float(period)
        if not math.isfinite(period) or period <= t[-1] - t[0]:
            raise ValueError(f"period must be longer than the dense times' span "
                             f"({t[-1] - t[0]}), got {period}")
    else:
        period = None
    rel = G.compose(G.inverse(P), np.roll(P, -1, axis=0))[: None if closed else -1]
    if differences is None:
        return t, P, G.log(rel), period
    V = np.asarray(differences, dtype=np.float64)
    if V.shape != (len(rel), 6) or not np.all(np.isfinite(V)):
        raise ValueError(f"differences must have shape {(len(rel), 6)} for {len(t)} "
                         f"{'closed' if closed else 'open'} dense frames and be finite, got "
                         f"{V.shape}")
    err = np.abs(G.exp(V) - rel).reshape(len(V), -1).max(axis=1)
    if np.any(err > 1e-6 * (1.0 + np.abs(rel).reshape(len(V), -1).max(axis=1))):
        i = int(np.argmax(err))
        raise ValueError(f"differences[{i}] does not carry dense pose {i} to the next one")
    return t, P, V, period


def check_tolerance(tolerance):
    """The tolerance as a pair of positive finite floats; ValueError otherwise."""
    try:
        tol_t, tol_r = (float(x) for x in tolerance)
    except (TypeError, ValueError) as exc:
        raise ValueError("tolerance must be a pair (translation, rotation in radians), got "
                         f"{tolerance!r}") from exc
    if not (math.isfinite(tol_t) and math.isfinite(tol_r)) or tol_t <= 0 or tol_r <= 0:
        raise ValueError(f"tolerance must be positive and finite, got translation {tol_t} "
                         f"and rotation {tol_r}")
    return tol_t, tol_r
