"""Section 2: subdivision T (every registry scheme, SE(3)) against the linear rule S.

The same (n, 4, 4) rigid motions go through ``subdivide(..., group="SE3")`` (T, (3.6)-(3.7)),
``subdivide(..., group="Rn")`` (the linear rule S (3.1) on the matrix entries) and
``subdivide(..., group="SE3", variant="alternative")`` (T~, section 6), 3 rounds, closed and
open, with n chosen so that the output has about 1e3, 1e4, 1e5 and 1e6 poses. The input is a
smooth random motion (rotation vector and translation random walks, steps of 0.2).

Reported: time per output pose (min of k interleaved repeats T, S, T~), T/S, the fitted
exponent of time against output size (1 = linear), and the tracemalloc peak per output pose
(one 4x4 float64 pose is 128 bytes).

Run alone: ``.venv/bin/python bench/subdivision.py``.
"""

from __future__ import annotations

import sys
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common import QUICK, Section, fit_exponent, interleaved, load, sig, table  # noqa: E402

from liesub_addon.core import subdivide as core_subdivide  # noqa: E402

SCHEMES = ("cubic_bspline", "chaikin", "four_point", "six_point", "dfh")
SIZES = (1_000, 10_000, 100_000) if QUICK else (1_000, 10_000, 100_000, 1_000_000)
ROUNDS = 3
REPEATS = {1_000: 9, 10_000: 7, 100_000: 7, 1_000_000: 3}
if QUICK:
    REPEATS = {1_000: 3, 10_000: 3, 100_000: 2}
#: T~ at 1e6 output poses only for these (scheme, closed) pairs (time budget).
ALT_AT_1E6 = {("cubic_bspline", True), ("four_point", False)}
MEM_SIZES = (100_000,) if QUICK else (100_000, 1_000_000)


def motion(n, seed=2):
    """A smooth random rigid motion, (n, 4, 4) (scipy builds it, not LieSub)."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    w = np.cumsum(rng.normal(scale=0.2, size=(n, 3)), axis=0)
    t = np.cumsum(rng.normal(scale=0.2, size=(n, 3)), axis=0)
    P = np.zeros((n, 4, 4))
    P[:, :3, :3] = Rotation.from_rotvec(w).as_matrix()
    P[:, :3, 3] = t
    P[:, 3, 3] = 1.0
    return P


def input_count(size, scheme, closed):
    """Input n such that ROUNDS rounds give about ``size`` output poses."""
    from liesub_addon.core import get_scheme

    f = 2 ** ROUNDS
    if closed or get_scheme(scheme).is_dual:
        return max(3, round(size / f))
    return max(2, round((size - 1) / f) + 1)


def peak_bytes(fn):
    tracemalloc.start()
    tracemalloc.reset_peak()
    try:
        out = fn()
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return peak, len(out)


def subdivide(P, **kw):
    return core_subdivide(P, **kw)


def run(results=None):
    sec = Section("2. Subdivision: T (SE(3)) against the linear rule S, 1e3 to 1e6 poses")
    sec.say(f"{load()} (start); {ROUNDS} rounds; min of k interleaved repeats T, S, T~ "
            f"(k = {', '.join(f'{k} at {s:.0e}' for s, k in REPEATS.items())}); "
            "T~ at 1e6 only for " + ", ".join(
                f"{s} {'closed' if c else 'open'}" for s, c in sorted(ALT_AT_1E6)) + ".")
    data = {}
    rows = []
    for scheme in SCHEMES:
        for closed in (True, False):
            per = data.setdefault((scheme, closed), {})
            for size in SIZES:
                n = input_count(size, scheme, closed)
                P = motion(n)
                a = dict(P=P, scheme=scheme, rounds=ROUNDS, closed=closed)
                alts = {
                    "T": lambda a=a: subdivide(group="SE3", **a),
                    "S": lambda a=a: subdivide(group="Rn", **a),
                }
                if size < 1_000_000 or (scheme, closed) in ALT_AT_1E6:
                    alts["T~"] = lambda a=a: subdivide(group="SE3", variant="alternative", **a)
                kept = {}
                times = interleaved(alts, REPEATS[size], keep=kept)
                m = len(kept["T"])
                assert all(len(v) == m for v in kept.values())
                kept.clear()
                per[size] = dict(n=n, m=m, **{k: v / m for k, v in times.items()})
                r = per[size]
                rows.append([scheme, "closed" if closed else "open", n, m,
                             sig(r["T"] * 1e9), sig(r["S"] * 1e9), f"{r['T'] / r['S']:.2f}",
                             sig(r["T~"] * 1e9) if "T~" in r else "-",
                             f"{r['T~'] / r['S']:.2f}" if "T~" in r else "-"])
            sec.say(f"  ... {scheme} {'closed' if closed else 'open'} done ({load()})")
    sec.say()
    sec.say(table(["scheme", "curve", "n in", "poses out", "T ns/pose", "S ns/pose", "T/S",
                   "T~ ns/pose", "T~/S"], rows,
                  align=["l", "l", "r", "r", "r", "r", "r", "r", "r"]))
    sec.say()

    # Memory: tracemalloc peak (numpy reports its buffers to tracemalloc).
    mem = {}
    for scheme in SCHEMES:
        for closed in (True, False):
            for size in MEM_SIZES:
                if size == 1_000_000 and (scheme, closed) != ("cubic_bspline", True):
                    continue
                n = input_count(size, scheme, closed)
                P = motion(n)
                entry = {}
                for name, kw in (("T", dict(group="SE3")), ("S", dict(group="Rn")),
                                 ("T~", dict(group="SE3", variant="alternative"))):
                    if size == 1_000_000 and name == "T~":
                        continue
                    kw = dict(kw, P=P, scheme=scheme, rounds=ROUNDS, closed=closed)
                    peak, m = peak_bytes(lambda kw=kw: subdivide(**kw))
                    entry[name] = peak / m
                mem[(scheme, closed, size)] = entry

    srows = []
    summary = {}
    for (scheme, closed), per in data.items():
        sizes = sorted(per)
        big = [s for s in sizes if s >= 10_000]
        tt = [per[s]["T"] * per[s]["m"] for s in sizes]
        ms = [per[s]["m"] for s in sizes]
        tb = [per[s]["T"] * per[s]["m"] for s in big]
        sb = [per[s]["S"] * per[s]["m"] for s in big]
        mb = [per[s]["m"] for s in big]
        e_t, e_s = fit_exponent(mb, tb), fit_exponent(mb, sb)
        e_t_all = fit_exponent(ms, tt)
        ratios = {s: per[s]["T"] / per[s]["S"] for s in sizes}
        m5 = mem.get((scheme, closed, 100_000), {})
        m6 = mem.get((scheme, closed, 1_000_000), {})
        summary[(scheme, closed)] = dict(exp_T=e_t, exp_S=e_s, exp_T_all=e_t_all,
                                         ratios=ratios, mem=m5, mem6=m6)
        srows.append([scheme, "closed" if closed else "open", f"{e_t:.2f}", f"{e_t_all:.2f}",
                      f"{e_s:.2f}",
                      *(f"{ratios[s]:.2f}" for s in sizes if s >= 100_000),
                      f"{m5.get('T', 0):.0f}", f"{m5.get('S', 0):.0f}", f"{m5.get('T~', 0):.0f}"])
    big_sizes = [s for s in SIZES if s >= 100_000]
    sec.say(table(["scheme", "curve", "exp. T (1e4-1e6)", "exp. T (all)", "exp. S (1e4-1e6)",
                   *(f"T/S at {s:.0e}" for s in big_sizes),
                   "peak B/pose T", "peak B/pose S", "peak B/pose T~"], srows,
                  align=["l", "l"] + ["r"] * (6 + len(big_sizes))))
    sec.say()
    sec.say("exp.: least-squares slope of log(time) against log(output poses) (1.00 = linear). "
            "peak B/pose: tracemalloc peak during the call over the output poses, at 1e5 "
            "output poses (the output array itself is 128 B/pose).")
    if (("cubic_bspline", True, 1_000_000)) in mem:
        e = mem[("cubic_bspline", True, 1_000_000)]
        sec.say(f"At 1e6 (cubic_bspline, closed): T {e['T']:.0f} B/pose, S {e['S']:.0f} B/pose.")
    worst = max((r for v in summary.values() for s, r in v["ratios"].items() if s >= 100_000))
    worst_exp = max(v["exp_T"] for v in summary.values())
    sec.say()
    sec.say(f"- T/S at >= 1e5 output poses: at most {worst:.2f} "
            f"({'met' if worst <= 6 else 'MISSED'}, target <= 6)")
    sec.say(f"- linear cost: fitted exponent of T over 1e4-1e6 at most {worst_exp:.2f} "
            f"({'met' if worst_exp <= 1.15 else 'MISSED'}, taken as linear up to 1.15)")
    sec.say()
    sec.say(f"{load()} (end)")
    if results is not None:
        results["subdivision"] = dict(data=data, summary=summary, mem=mem)
    return sec.text()


if __name__ == "__main__":
    run()
