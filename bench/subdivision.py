"""Section 2: subdivision T (every registry scheme, SE(3)) against its kernels and baselines.

The same (n, 4, 4) rigid motions go through ``subdivide(..., group="SE3")`` (T, (3.6)-(3.7)),
``subdivide(..., group="SE3", variant="alternative")`` (T~, section 6) and
``subdivide(..., group="Rn")`` (the linear rule S (3.1) on the matrix entries), 3 rounds,
closed and open, with n chosen so that the output has about 1e3, 1e4, 1e5 and 1e6 poses.
The input is a smooth random motion (rotation vector and translation random walks, steps of
0.2). Yardsticks, timed interleaved with them on as many poses as the output has:
``SE3.exp`` and ``SE3.log`` (random twists and rigid motions, angles uniform on [0, pi]), and
the same linear rule in plain numpy slicing (``linear_slicing.py``).

Reported: time per output pose (min of k interleaved repeats), T / (exp + log), T~ / (exp +
log), S / slicing, the fitted exponent of time against output size (1 = linear), the
tracemalloc peak per output pose (one 4x4 float64 pose is 128 bytes), and where T's time
goes (the engine's steps timed inside real runs).

Run alone: ``.venv/bin/python bench/subdivision.py``.
"""

from __future__ import annotations

import sys
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common import (  # noqa: E402
    CLOCK,
    CLOCK_NAME,
    QUICK,
    Section,
    fit_exponent,
    interleaved,
    load,
    sig,
    table,
)
from linear_slicing import linear_slicing  # noqa: E402

from liesub_addon.core import subdivide as core_subdivide  # noqa: E402
from liesub_addon.core.groups import SE3  # noqa: E402

SCHEMES = ("cubic_bspline", "chaikin", "four_point", "six_point", "dfh")
SIZES = (1_000, 10_000, 100_000) if QUICK else (1_000, 10_000, 100_000, 1_000_000)
ROUNDS = 3
REPEATS = {1_000: 9, 10_000: 7, 100_000: 7, 1_000_000: 3}
if QUICK:
    REPEATS = {1_000: 3, 10_000: 3, 100_000: 2}
MEM_SIZES = (100_000,) if QUICK else (100_000, 1_000_000)
#: The core's targets: T and T~ against exp + log, S against slicing, bytes per pose, exponent.
T_MAX, ALT_MAX, S_MAX, MEM_MAX, EXP_MAX = 3.0, 4.0, 1.5, 300.0, 1.15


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


def yardstick_data(m, seed=3):
    """``m`` random twists and ``m`` random rigid motions (angles uniform on [0, pi])."""
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=(m, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    w = axis * rng.uniform(0.0, np.pi, (m, 1))
    xi = np.concatenate((w, rng.normal(size=(m, 3))), axis=1)
    return xi, SE3.exp(xi[::-1].copy())


def where_time_goes(scheme="cubic_bspline", closed=True, size=100_000, repeats=3):
    """T's time split into the engine's steps: each step's kernel timed inside real runs
    (CPU or wall time as the rest of the section). Returns ``(total, {step: seconds})`` per
    run; steps nest in none of the others except as stated in the table's notes."""
    sd = sys.modules["liesub_addon.core.subdivide"]
    lie = sys.modules["liesub_addon.core._lie_rounds"]  # the fused rounds look names up here
    n = input_count(size, scheme, closed)
    P = motion(n)
    acc = {}

    def timed(name, f):
        def g(*a, **k):
            t = CLOCK()
            try:
                return f(*a, **k)
            finally:
                acc[name] = acc.get(name, 0.0) + CLOCK() - t
        return g

    saved_sd = sd._prepare
    saved_mod = {k: getattr(lie, k) for k in ("_principal", "extend_tangents", "_tangents",
                                                "_tangent_pair")}
    saved_lie = lie.LIE_KERNELS["SE3"]
    L = saved_lie
    try:
        sd._prepare = timed("checks and setup", saved_sd)
        lie._principal = timed("initial differences (invmul + log)", saved_mod["_principal"])
        lie.extend_tangents = timed("extended differences", saved_mod["extend_tangents"])
        lie._tangents = timed("tangent vectors x (combinations of v)", saved_mod["_tangents"])
        lie._tangent_pair = timed("tangent vectors x (combinations of v)",
                                  saved_mod["_tangent_pair"])
        lie.LIE_KERNELS["SE3"] = type(L)(
            L.rows, L.dof, timed("exp of x", L.exp), timed("compose p exp(x)", L.mul),
            timed("q_a^-1 q_b for the new differences", L.invmul),
            timed("log nearest the prediction", L.log_near), L.log, L.order, L.width)
        total = 0.0
        for _ in range(repeats):
            acc.clear()
            t = CLOCK()
            m = len(core_subdivide(P, scheme, ROUNDS, closed=closed))
            total_r = CLOCK() - t
            if not total or total_r < total:
                total, best = total_r, dict(acc)
    finally:
        sd._prepare = saved_sd
        for k, v in saved_mod.items():
            setattr(lie, k, v)
        lie.LIE_KERNELS["SE3"] = saved_lie
    return m, total, best


def run(results=None):
    sec = Section("2. Subdivision: T and T~ (SE(3)) against exp + log, S against plain slicing")
    sec.say(f"{load()} (start); {ROUNDS} rounds; {CLOCK_NAME}; min of k interleaved repeats "
            "T, T~, S, slicing, exp, log "
            f"(k = {', '.join(f'{k} at {s:.0e}' for s, k in REPEATS.items())}); exp and log "
            "on as many poses as the output has.")
    data = {}
    rows = []
    for scheme in SCHEMES:
        for closed in (True, False):
            per = data.setdefault((scheme, closed), {})
            for size in SIZES:
                n = input_count(size, scheme, closed)
                P = motion(n)
                a = dict(P=P, scheme=scheme, rounds=ROUNDS, closed=closed)
                m = len(subdivide(group="Rn", **a))
                xi, G = yardstick_data(m)
                alts = {
                    "T": lambda a=a: subdivide(group="SE3", **a),
                    "T~": lambda a=a: subdivide(group="SE3", variant="alternative", **a),
                    "S": lambda a=a: subdivide(group="Rn", **a),
                    "slicing": lambda P=P, s=scheme, c=closed: linear_slicing(P, s, ROUNDS, c),
                    "exp": lambda xi=xi: SE3.exp(xi),
                    "log": lambda G=G: SE3.log(G),
                }
                kept = {}
                times = interleaved(alts, REPEATS[size], keep=kept, clock=CLOCK)
                assert all(len(v) == m for k, v in kept.items() if k in ("T", "T~", "S",
                                                                          "slicing"))
                kept.clear()
                per[size] = dict(n=n, m=m, **{k: v / m for k, v in times.items()})
                r = per[size]
                el = r["exp"] + r["log"]
                rows.append([scheme, "closed" if closed else "open", n, m,
                             sig(r["T"] * 1e9), sig(r["T~"] * 1e9), sig(el * 1e9),
                             f"{r['T'] / el:.2f}", f"{r['T~'] / el:.2f}",
                             sig(r["S"] * 1e9), sig(r["slicing"] * 1e9),
                             f"{r['S'] / r['slicing']:.2f}"])
            sec.say(f"  ... {scheme} {'closed' if closed else 'open'} done ({load()})")
    sec.say()
    sec.say(table(["scheme", "curve", "n in", "poses out", "T ns/pose", "T~ ns/pose",
                   "exp+log ns/pose", "T/(exp+log)", "T~/(exp+log)", "S ns/pose",
                   "slicing ns/pose", "S/slicing"], rows,
                  align=["l", "l"] + ["r"] * 10))
    sec.say()
    sec.say("exp+log: SE3.exp plus SE3.log per pose, on as many poses as the output, timed "
            "with the others. slicing: the same linear rule in plain numpy slicing "
            "(bench/linear_slicing.py).")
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
        ab = [per[s]["T~"] * per[s]["m"] for s in big]
        mb = [per[s]["m"] for s in big]
        e_t, e_s, e_a = fit_exponent(mb, tb), fit_exponent(mb, sb), fit_exponent(mb, ab)
        e_t_all = fit_exponent(ms, tt)
        el = {s: per[s]["exp"] + per[s]["log"] for s in sizes}
        ratios = {s: per[s]["T"] / el[s] for s in sizes}
        alt = {s: per[s]["T~"] / el[s] for s in sizes}
        lin = {s: per[s]["S"] / per[s]["slicing"] for s in sizes}
        m5 = mem.get((scheme, closed, 100_000), {})
        m6 = mem.get((scheme, closed, 1_000_000), {})
        summary[(scheme, closed)] = dict(exp_T=e_t, exp_S=e_s, exp_alt=e_a, exp_T_all=e_t_all,
                                         ratios=ratios, alt=alt, lin=lin, mem=m5, mem6=m6)
        srows.append([scheme, "closed" if closed else "open", f"{e_t:.2f}", f"{e_a:.2f}",
                      f"{e_s:.2f}", f"{e_t_all:.2f}",
                      *(f"{ratios[s]:.2f}" for s in sizes if s >= 100_000),
                      f"{m5.get('T', 0):.0f}", f"{m5.get('T~', 0):.0f}", f"{m5.get('S', 0):.0f}"])
    big_sizes = [s for s in SIZES if s >= 100_000]
    sec.say(table(["scheme", "curve", "exp. T", "exp. T~", "exp. S", "exp. T (from 1e3)",
                   *(f"T/(exp+log) at {s:.0e}" for s in big_sizes),
                   "peak B/pose T", "peak B/pose T~", "peak B/pose S"], srows,
                  align=["l", "l"] + ["r"] * (7 + len(big_sizes))))
    sec.say()
    sec.say("exp.: least-squares slope of log(time) against log(output poses) over 1e4-1e6 "
            "(1.00 = linear; the last column from 1e3, where fixed costs still count). peak "
            "B/pose: tracemalloc peak during the call over the output poses, at 1e5 output "
            "poses (the output array itself is 128 B/pose).")
    if (("cubic_bspline", True, 1_000_000)) in mem:
        e = mem[("cubic_bspline", True, 1_000_000)]
        sec.say(f"At 1e6 (cubic_bspline, closed): T {e['T']:.0f}, T~ {e['T~']:.0f}, "
                f"S {e['S']:.0f} B/pose.")
    sec.say()

    # Where the time goes: the engine's steps inside T (cubic B-spline, closed, 1e5).
    m, total, steps = where_time_goes()
    prow = [[k, sig(v / m * 1e9), f"{100 * v / total:.0f} %"]
            for k, v in sorted(steps.items(), key=lambda kv: -kv[1])]
    rest = total - sum(steps.values())
    prow.append(["the rest (Python, stores into the output and the next blocks, ends)",
                 sig(rest / m * 1e9), f"{100 * rest / total:.0f} %"])
    prow.append(["total T", sig(total / m * 1e9), "100 %"])
    sec.say(f"Where T's time goes (cubic_bspline, closed, {m} output poses, min of 3 runs):")
    sec.say()
    sec.say(table(["step", "ns / output pose", "share"], prow, align=["l", "r", "r"]))
    sec.say()

    worst = {}
    for key, which, sizes_of in (("T", "ratios", big_sizes), ("T~", "alt", big_sizes),
                                 ("S", "lin", big_sizes)):
        worst[key] = max(((v[which][s], sch, c, s) for (sch, c), v in summary.items()
                          for s in sizes_of), key=lambda t: t[0])
    worst_exp = max(((v["exp_T"], sch, c) for (sch, c), v in summary.items()),
                    key=lambda t: t[0])
    worst_mem = max(((v["mem"].get("T", 0), sch, c) for (sch, c), v in summary.items()),
                    key=lambda t: t[0])
    targets = [
        ("T / (SE3.exp + SE3.log) per output pose, 1e5 and 1e6, worst scheme",
         f"<= {T_MAX:g}", worst["T"], worst["T"][0] <= T_MAX),
        ("T~ / (SE3.exp + SE3.log) per output pose, 1e5 and 1e6, worst scheme",
         f"<= {ALT_MAX:g}", worst["T~"], worst["T~"][0] <= ALT_MAX),
        ("S (Rn) / plain numpy slicing, 1e5 and 1e6, worst scheme",
         f"<= {S_MAX:g}", worst["S"], worst["S"][0] <= S_MAX),
        ("T peak memory per output pose (B), 1e5, worst scheme",
         f"<= {MEM_MAX:g}", worst_mem, worst_mem[0] <= MEM_MAX),
        ("T cost exponent 1e4-1e6, worst scheme", f"<= {EXP_MAX:g}", worst_exp,
         worst_exp[0] <= EXP_MAX),
    ]
    out_targets = []
    for label, wanted, (value, sch, c, *size), met in targets:
        where = f"{sch} {'closed' if c else 'open'}" + (f" {size[0]:.0e}" if size else "")
        fmt = f"{value:.0f}" if "memory" in label else f"{value:.2f}"
        sec.say(f"- {label}: {fmt} at {where} ({'met' if met else 'MISSED'}, wanted {wanted})")
        out_targets.append((label, wanted, fmt, met, where))
    sec.say()
    sec.say(f"{load()} (end)")
    if results is not None:
        results["subdivision"] = dict(data=data, summary=summary, mem=mem,
                                      targets=out_targets, where=(m, total, steps))
    return sec.text()


if __name__ == "__main__":
    run()
