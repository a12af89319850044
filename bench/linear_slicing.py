"""The linear rule S (3.1) in plain numpy slicing: the yardstick of ``subdivide(group="Rn")``.

``Sp_j = sum_i a_{j-2i} p_i`` on (n, ...) points, one round at a time: the points are padded
(periodically, or by point reflection ``p_{-j} = 2 p_0 - p_j``, ``p_{n-1+j} = 2 p_{n-1} -
p_{n-1-j}`` for open data), and the even and the odd new points are each a sum of
coefficient times slice of the padded array, written into ``out[0::2]`` and ``out[1::2]``.
Open data keeps the new points with parameters in ``[0, n-1]`` and puts the old end points
at both ends, as LieSub's boundary rule does. The mask is indexed as in LieSub (the even new
point of ``p_i`` is the one at parameter ``i + tau_0`` with ``0 <= tau_0 < 1``).

Run alone: ``.venv/bin/python bench/linear_slicing.py`` checks it against LieSub.
"""

from __future__ import annotations

import sys
from fractions import Fraction
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from liesub_addon.core import get_scheme  # noqa: E402


def _indexed(scheme):
    """The mask re-indexed so that ``0 <= tau_0 < 1`` (the smallest such) and
    ``tau_0 < tau_1 < tau_0 + 1``."""
    s = get_scheme(scheme)
    mask = [Fraction(c) for c in s.mask]
    best = None
    for start in range(s.start - 2 * len(mask) - 8, s.start + 2 * len(mask) + 9):
        def coef(j, start=start):
            k = j - start
            return mask[k] if 0 <= k < len(mask) else Fraction(0)

        def tau(eps, start=start, coef=coef):
            ks = range(-((start + len(mask) - 1 - eps) // 2), (eps - start) // 2 + 1)
            return sum((k * coef(eps - 2 * k) for k in ks), Fraction(0))

        t0, t1 = tau(0), tau(1)
        if 0 <= t0 < 1 and t0 < t1 < t0 + 1 and (best is None or t0 < best[1]):
            best = (start, t0, t1)
    start, t0, t1 = best
    rows = []
    for eps in (0, 1):
        ks = [k for k in range(-((start + len(mask) - 1 - eps) // 2), (eps - start) // 2 + 1)
              if 0 <= eps - 2 * k - start < len(mask) and mask[eps - 2 * k - start] != 0]
        rows.append((ks, [float(mask[eps - 2 * k - start]) for k in ks]))
    return rows, float(t0), float(t1)


def _pad(P, left, right, closed):
    n = len(P)
    if closed:
        return np.concatenate((P[n - left:], P, P[:right]))
    lo = 2 * P[0] - P[left:0:-1]
    hi = 2 * P[-1] - P[n - 2: n - 2 - right: -1] if right else P[:0]
    return np.concatenate((lo, P, hi))


def linear_round(P, rows, t0, t1, closed):
    n = len(P)
    left = max(0, -min(rows[0][0][0], rows[1][0][0]))
    right = max(0, max(rows[0][0][-1], rows[1][0][-1]))
    X = _pad(P, left, right, closed)
    out = np.empty((2 * n,) + P.shape[1:])
    for eps, (ks, cs) in enumerate(rows):
        acc = cs[0] * X[left + ks[0]: left + ks[0] + n]
        for k, c in zip(ks[1:], cs[1:], strict=True):
            acc += c * X[left + k: left + k + n]
        out[eps::2] = acc
    if closed:
        return out
    param = np.repeat(np.arange(n), 2) + np.tile([t0, t1], n)
    keep = np.flatnonzero((param >= 0) & (param <= n - 1))
    out = out[keep[0]: keep[-1] + 1]
    if param[keep[0]] != 0:
        out = np.concatenate((P[:1], out))
    if param[keep[-1]] != n - 1:
        out = np.concatenate((out, P[-1:]))
    out[0], out[-1] = P[0], P[-1]
    return out


def linear_slicing(P, scheme, rounds, closed):
    """``rounds`` rounds of the linear rule of ``scheme`` on ``P`` (n, ...)."""
    rows, t0, t1 = _indexed(scheme)
    P = np.asarray(P, dtype=np.float64)
    for _ in range(rounds):
        P = linear_round(P, rows, t0, t1, closed)
    return P


if __name__ == "__main__":
    from liesub_addon.core import subdivide

    rng = np.random.default_rng(0)
    for scheme in ("cubic_bspline", "chaikin", "four_point", "six_point", "dfh"):
        for closed in (True, False):
            P = rng.normal(size=(40, 4, 4))
            a = linear_slicing(P, scheme, 3, closed)
            b = subdivide(P, scheme, 3, group="Rn", closed=closed)
            print(scheme, "closed" if closed else "open", a.shape,
                  f"max |baseline - LieSub| = {np.abs(a - b).max():.1e}")
