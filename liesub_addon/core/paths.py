"""Path helpers: points along the geodesics between poses, and differences that follow spins.

``resample`` samples the piecewise-geodesic path through given points at new times (used to
place refined keys on whole frames); ``path_differences`` turns densely sampled paths into
difference vectors on the branch the samples describe, for ``differences=`` of
:func:`.subdivide.subdivide` and :func:`.keys.refine_many`.
"""

from __future__ import annotations

import numpy as np

from .groups import Rn, get_group
from .subdivide import check_points

__all__ = ["resample", "resampled_differences", "path_differences"]


def _where(G, t, P, q, differences):
    """The steps' vectors ``V`` (``differences`` or principal logarithms), and for each new
    time ``q`` its step ``i`` and fraction ``s`` along it."""
    n = len(t)
    if differences is None:
        V = G.log(G.compose(G.inverse(P[:-1]), P[1:]))
    else:
        V = np.asarray(differences, dtype=np.float64)[: n - 1]
    i = np.clip(np.searchsorted(t, q, side="right") - 1, 0, n - 2)
    s = np.clip((q - t[i]) / (t[i + 1] - t[i]), 0.0, 1.0)
    return V, i, s


def resample(times, points, new_times, group="SE3", differences=None):
    """Points at ``new_times`` on the geodesics between consecutive ``points``.

    ``p(t) = p_i exp(s v_i)`` with ``s = (t - t_i) / (t_{i+1} - t_i)`` on ``[t_i, t_{i+1}]``;
    ``differences`` (``(n-1, dof)`` or more) fix the branch of each ``v_i`` (default: principal
    logarithms). Times outside ``[times[0], times[-1]]`` are refused.
    """
    G = get_group(group)
    t = Rn.validate(times, "times")
    P = check_points(G, points, "points")
    q = Rn.validate(new_times, "new times")
    n = len(t)
    if t.ndim != 1 or len(P) != n or n < 2:
        raise ValueError(f"times and points must have the same length >= 2, got {t.shape}, "
                         f"{P.shape}")
    if np.any(np.diff(t) <= 0):
        raise ValueError("times must increase")
    span = t[-1] - t[0]
    if np.any(q < t[0] - 1e-9 * span) or np.any(q > t[-1] + 1e-9 * span):
        raise ValueError(f"new times must lie within [{t[0]}, {t[-1]}]")
    V, i, s = _where(G, t, P, q, differences)
    out = G.compose(P[i], G.exp(V[i] * s.reshape((-1,) + (1,) * (V.ndim - 1))))
    exact = np.isin(q, t)
    if np.any(exact):
        out[exact] = P[np.searchsorted(t, q[exact])]
    return out


def resampled_differences(times, points, new_times, resampled, group="SE3",
                          differences=None, period=None):
    """The difference vectors between consecutive ``resampled`` points (``resample`` of
    ``points`` at ``new_times``), on the branch that follows the path: nearest the sum of
    the pieces of ``differences`` the path passes between them (spins faster than half a
    turn from one new time to the next stay spins; default principal logarithms).

    ``period``: the path is closed and ``new_times`` may wrap (decrease) once, from the end
    of the period to its start; that step goes on forward through the closing interval.
    """
    G = get_group(group)
    t = np.asarray(times, dtype=np.float64)
    P = np.asarray(points, dtype=np.float64)
    q = np.asarray(new_times, dtype=np.float64)
    R = np.asarray(resampled, dtype=np.float64)
    V, i, s = _where(G, t, P, q, differences)
    # the path's summed vector from its start to each new time
    C = np.concatenate((np.zeros((1,) + V.shape[1:]), np.cumsum(V, axis=0)))
    A = C[i] + V[i] * s.reshape((-1,) + (1,) * (V.ndim - 1))
    ref = A[1:] - A[:-1]
    if period is not None:
        back = np.diff(q) < 0
        ref[back] += C[-1]
    return G.log_near(G.compose(G.inverse(R[:-1]), R[1:]), ref)


def path_differences(samples, group="SE3"):
    """Difference vectors that follow sampled paths (spins).

    ``samples`` has shape ``(k, m, 4, 4)`` (``(k, m, 3, 3)`` for ``"SO3"``): for each of ``k``
    segments, ``m >= 2`` poses sampled along the played motion, start and end included.
    Returns ``(k, dof)`` vectors ``v`` with ``start^-1 end = exp(v)``, on the branch nearest
    the sum of the sub-step logarithms (so a keyed 360 degree turn stays a full turn).
    The samples must be dense enough that each sub-step turns by less than pi.
    """
    G = get_group(group)
    S = np.asarray(samples, dtype=np.float64)
    if G.point_shape is None or S.ndim != 2 + len(G.point_shape) or S.shape[1] < 2:
        raise ValueError(
            f"samples must have shape (k, m >= 2, {', '.join(map(str, G.point_shape or ()))}), "
            f"got {S.shape}"
        )
    G.validate(S.reshape((-1,) + G.point_shape), "sampled poses")
    sub = G.log(G.compose(G.inverse(S[:, :-1]), S[:, 1:]))
    pred = sub.sum(axis=1)
    total = G.compose(G.inverse(S[:, 0]), S[:, -1])
    return G.log_near(total, pred)
