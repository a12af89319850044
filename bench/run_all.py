"""Run every benchmark section in one process, write bench/results.md and docs/scaling.png.

    .venv/bin/python bench/run_all.py            # what ``make bench`` runs
    LIESUB_BENCH_QUICK=1 .venv/bin/python bench/run_all.py   # a quick smoke run

Sections: 1 kernels (exp/log), 2 subdivision (T and T~ against exp + log, S against plain
slicing, memory, where the time goes), 3 Blender end to end (operator,
nla.bake, foreach_set floor), 4 batch, 5 playback between the written keys (LINEAR against
BEZIER; deviations, not times), live refresh of controls, fitting control poses against
Blender's Decimate, the batch as an Open Job Description bundle run by openjd run (by chunk
size). All figures are ratios from this one run on the same data; see bench/README.md for
how each one is measured.
"""

from __future__ import annotations

import os

# The per-pose scipy.linalg.logm/expm baseline calls LAPACK on 4x4 matrices; with OpenBLAS
# threads on a loaded 2-core machine each call is several times slower. One thread gives
# that baseline its best time (LieSub's kernels do not use BLAS). Set before numpy loads.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import batch  # noqa: E402
import blender_e2e  # noqa: E402
import controls_live  # noqa: E402
import farm  # noqa: E402
import fit  # noqa: E402
import kernels  # noqa: E402
import playback  # noqa: E402
import subdivision  # noqa: E402
from common import BENCH, QUICK, REPO, load, machine, table  # noqa: E402

PLOT = REPO / "docs" / "scaling.png"
RESULTS = BENCH / "results.md"


def targets(res) -> list[list[str]]:
    rows = []
    k = res.get("kernels", {})
    for group, op in (("SE(3)", "exp"), ("SE(3)", "log"), ("SO(3)", "exp"), ("SO(3)", "log")):
        entry = next((v for (g, o, name), v in k.items()
                      if g == group and o == op and name.startswith("LieSub")), None)
        if entry:
            r = entry["ratio_vs_p3d"]
            rows.append([f"{group} {op} vs pytransform3d", ">= 2x", f"{r:.2f}x",
                         "met" if r >= 2 else "missed"])
    s = res.get("subdivision")
    if s:
        for label, wanted, measured, met, where in s["targets"]:
            rows.append([f"{label} ({where})", wanted, measured, "met" if met else "missed"])
    b = res.get("blender", {}).get("100 objects")
    if b:
        r1 = b["bake"] / b["operator"]
        r2 = b["operator"] / b["floor"]
        rows.append(["operator vs nla.bake, 100 objects", ">= 5x faster", f"{r1:.2f}x",
                     "met" if r1 >= 5 else "missed"])
        rows.append(["operator / foreach_set floor, 100 objects", "<= 3x", f"{r2:.2f}x",
                     "met" if r2 <= 3 else "missed"])
        rows.append(["(nla.bake / floor, 100 objects: the best bake / operator possible)",
                     "-", f"{b['bake'] / b['floor']:.2f}x", "-"])
    for case, r in res.get("blender_input", {}).items():
        ratio = r["ratio"]
        rows.append([f"operator, 100 objects, {case} / clean keys (default options)",
                     "<= 1.3x", f"{ratio:.2f}x", "met" if ratio <= 1.3 else "missed"])
    # One row per input class: the operator with default options against nla.bake of the
    # same dense frames and the I/O floor, both measured in the same run.
    for case, r in res.get("blender_classes", {}).items():
        op = r["operator"]
        rows.append([f"operator (default options), {case}",
                     f">= {blender_e2e.WANT_BAKE:g}x faster than nla.bake, "
                     f"<= {blender_e2e.WANT_FLOOR:g}x floor",
                     f"{_ms(op)}: {r['bake'] / op:.2f}x, {op / r['floor']:.2f}x floor",
                     blender_e2e.verdict(r["met_bake"], r["met_floor"])])
    ratio = res.get("blender_spins_vs_clean")
    if ratio is not None:
        rows.append(["operator, Euler spins (rotation_path=KEYED) / clean quaternion keys",
                     "<= 1x", f"{ratio:.2f}x", "met" if ratio <= 1.0 else "missed"])
    for case, r in res.get("blender_dense_read", {}).items():
        rows.append([f"reading dense keys, {case}",
                     f"<= {blender_e2e.WANT_READ:g}x its foreach_get floor",
                     f"{_ms(r['read'])}: {r['ratio']:.2f}x",
                     "met" if r["met"] else "missed"])
    bt = res.get("batch")
    if bt and bt.get("many"):
        rate = bt["files"] / bt["many"]
        rows.append([f"batch, {bt['files']} small files in one process", ">= 10 files/s",
                     f"{rate:.1f} files/s", "met" if rate >= 10 else "missed"])
        if bt.get("fixed"):
            per = (bt["many"] - bt["fixed"]) / bt["files"]
            rows.append([f"(batch: per file in that process, its fixed cost of "
                         f"{bt['fixed']:.2f} s taken out)", "-",
                         f"{1 / per:.1f} files/s", "-"])
    live = res.get("controls_live")
    if live:
        ms = live["refresh"] * 1e3
        rows.append([f"live refresh, one item with {controls_live.KEYS} control keys",
                     f"<= {controls_live.TARGET_MS:g} ms", f"{ms:.2f} ms",
                     "met" if ms <= controls_live.TARGET_MS else "missed"])
    # Fitting control poses (bench/fit.py): against Blender's Decimate, and the fit time.
    rows += fit.targets(res)
    rows += fit.fast_targets(res)
    p = res.get("playback")
    if p:
        r = p["worst_ratio"]
        rows.append(["BEZIER vs LINEAR deviation between keys (interpolatory schemes, worst)",
                     f">= {playback.WANTED:g}x closer", f"{r:.1f}x",
                     "met" if r >= playback.WANTED else "missed"])
    return rows


def where_section(res) -> list[str]:
    """Where T's time goes: the instrumented split of section 2, and what bounds it."""
    s = res.get("subdivision")
    if not s:
        return []
    m, total, steps = s["where"]
    rows = [[k, f"{v / m * 1e9:.0f}", f"{100 * v / total:.0f} %"]
            for k, v in sorted(steps.items(), key=lambda kv: -kv[1])]
    rest = total - sum(steps.values())
    rows.append(["the rest: Python per chunk, stores into the next blocks and the output",
                 f"{rest / m * 1e9:.0f}", f"{100 * rest / total:.0f} %"])
    rows.append(["total", f"{total / m * 1e9:.0f}", "100 %"])
    return [
        "## Where the time goes",
        "",
        f"T, cubic B-spline, closed, 3 rounds, {m} output poses; each step of the engine timed "
        "inside real runs (min of 3).",
        "",
        table(["step", "ns / output pose", "share"], rows, align=["l", "r", "r"]),
        "",
        "Three rounds make 1.75 new poses per output pose (1 + 1/2 + 1/4): each one exp and "
        "one product with its base pose; the first two rounds also make 0.75 new differences "
        "per output pose (one q_a^-1 q_b and one logarithm each), the last round none. So "
        "T costs about 1.75 exp + 0.75 log plus the products (each about half an exp) per "
        "output pose: the kernels (exp, products, logarithms, combinations) are about 70 % of "
        "the time; the rest is numpy call overhead per chunk, the input checks and the copies "
        "of a chunk's new poses into their strided places. Interpolatory schemes "
        "(four_point, six_point) keep p_i and need no exp, product or logarithm for their "
        "even points, hence their lower ratios. T~ adds one exp of the differences, one "
        "product and one logarithm per chain of two or more links per round (dfh, "
        "six_point), shared by the even and the odd points.",
        "",
    ]


def operator_where(res) -> list[str]:
    """Where the operator's time goes on each input class (the instrumented split of
    section 3) and what bounds the two operator targets, from this run's figures."""
    classes = res.get("blender_classes")
    if not classes:
        return []
    rows, steps = [], ("read", "compute", "write", "links", "other")
    for case, r in classes.items():
        st, op = r["stages"], r["operator"]
        total = sum(st[k] for k in steps)
        rows.append([case, f"{op * 1e3:.3g}",
                     *(f"{st[k] * 1e3:.3g} ({100 * st[k] / total:.0f} %)" for k in steps),
                     f"{st['write_plan'] * 1e3:.3g}", f"{r['floor'] * 1e3:.3g}",
                     f"{st['write'] / r['floor']:.2f}x", f"{r['bake'] / r['floor']:.2f}x"])
    worst_bake = min(r["bake"] / r["floor"] for r in classes.values())
    best_bake = max(r["bake"] / r["floor"] for r in classes.values())
    write_floor = [classes[c]["stages"]["write"] / classes[c]["floor"] for c in classes]
    out = [
        "## Where the operator's time goes",
        "",
        "The operator with default options on each input class (section 3); each step timed "
        "inside instrumented runs (min of k each, so the steps need not add up to the "
        "operator's time), its share of their sum in brackets.",
        "",
        table(["case", "operator ms", "read ms", "compute ms", "write ms", "links ms",
               "other ms", "of write: planning ms", "floor ms", "write / floor",
               "bake / floor"], rows, align=["l"] + ["r"] * 10),
        "",
        "read: the control keys (one foreach_get per F-curve) and their checks; compute: "
        "spin differences and the core refinement; write: the dense keys, planned in numpy "
        "(channel values, continuous Euler / axis-angle / quaternion channels, per rotation "
        "mode) and written as one batch for all F-curves (per F-curve two foreach_get of "
        "the old keys for their key types and the static channels, clear, add, three "
        "foreach_set: co, key type, interpolation, and "
        "update()); links: the control-pose model (the generated action copied from the "
        "control action, assigned, one record per item with a fingerprint of its control "
        "keys: four foreach_get per control F-curve); other: options, selection, the "
        "report and Blender's own view-layer update after the operator.",
        "",
        f"What limits the operator targets: the write step alone is {min(write_floor):.2f}x "
        f"to {max(write_floor):.2f}x the whole floor (the floor writes the same keys with "
        "two foreach_set and reads them with one foreach_get, nothing else), so with "
        "read, compute, the control-pose links and the key types the operator cannot come "
        f"within {blender_e2e.WANT_FLOOR:g}x of it. nla.bake is {worst_bake:.2f}x to "
        f"{best_bake:.2f}x the floor on these classes: no operator that writes the same keys "
        "can be more than that faster than nla.bake, and "
        f"{blender_e2e.WANT_BAKE:g}x faster would need the operator within "
        f"{worst_bake / blender_e2e.WANT_BAKE:.2f}x to "
        f"{best_bake / blender_e2e.WANT_BAKE:.2f}x the floor. Euler spins under "
        "rotation_path=KEYED spend their read step sampling the played motion (numpy "
        "evaluation of the F-curves, blender/segments.py, in rounds of doubling samples).",
        "",
    ]
    return out


def batch_where(res) -> list[str]:
    """Where the batch's time goes: the process's fixed cost and each file's steps."""
    bt = res.get("batch")
    if not bt or not bt.get("steps") or not bt.get("fixed"):
        return []
    per = (bt["many"] - bt["fixed"]) / bt["files"]
    steps = ", ".join(f"{k} {v * 1e3:.3g} ms" for k, v in bt["steps"].items())
    return [
        "## Where the batch's time goes",
        "",
        f"One process for {bt['files']} files: {bt['many']:.2f} s, of which the fixed cost of "
        f"the process {bt['fixed']:.2f} s (Python and import bpy {bt['bare']:.2f} s, the "
        f"add-on's import {bt['fixed'] - bt['bare']:.2f} s) and {per * 1e3:.3g} ms per file. "
        f"A file in process (batch.main): {steps}. 10 files/s on {bt['files']} files needs "
        f"the whole run within {bt['files'] / 10:g} s; the fixed cost alone is "
        f"{100 * bt['fixed'] / (bt['files'] / 10):.0f} % of that.",
        "",
    ]


def _ms(seconds) -> str:
    return f"{seconds * 1e3:.2g} ms" if seconds < 0.1 else f"{seconds:.2g} s"


def _than_bake(ratio) -> str:
    """``bake / operator`` in words."""
    return (f"{ratio:.1f}x faster than bake" if ratio >= 1 else
            f"{1 / ratio:.1f}x slower than bake")


def readme_rows(res) -> list[str]:
    """The operator and batch rows of README's speed table, from this run."""
    rows = []
    for case, r in res.get("blender_classes", {}).items():
        op = r["operator"]
        rows.append(f"| operator, default options: {case} ({r['keys'] / 1e3:.0f}k keys) | "
                    f"{_ms(op)} | `nla.bake` {_ms(r['bake'])}; I/O floor {_ms(r['floor'])} | "
                    f"{_than_bake(r['bake'] / op)}; {op / r['floor']:.1f}x the floor "
                    f"(wanted {blender_e2e.WANT_BAKE:g}x faster, within "
                    f"{blender_e2e.WANT_FLOOR:g}x) |")
    bt = res.get("batch")
    if bt and bt.get("many") and bt.get("fixed"):
        per = (bt["many"] - bt["fixed"]) / bt["files"]
        rows.append(f"| batch, {bt['files']} small .blend files | {bt['files'] / bt['many']:.1f} "
                    f"files/s in one process ({1 / per:.0f} files/s without its fixed "
                    f"{bt['fixed']:.2f} s) | one process per file "
                    f"{bt['files'] / bt['subprocess']:.1f} files/s | starting Python, `import "
                    f"bpy` and the add-on's import are {100 * bt['fixed'] / bt['many']:.0f} % "
                    "of the one-process run |")
    if not rows:
        return []
    return ["## Rows of README's speed table", "", "| what | LieSub | against | ratio |",
            "|---|---|---|---|", *rows, ""]


def plot(res):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(16, 5.2))
    colors = dict(zip(subdivision.SCHEMES,
                      ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple"),
                      strict=True))
    s = res.get("subdivision")
    if s:
        for ax, closed in ((axes[0], True), (axes[1], False)):
            for scheme in subdivision.SCHEMES:
                per = s["data"].get((scheme, closed))
                if not per:
                    continue
                sizes = sorted(per)
                m = [per[z]["m"] for z in sizes]
                ax.loglog(m, [per[z]["T"] * 1e9 for z in sizes], "-o", color=colors[scheme],
                          label=f"T {scheme}")
                ax.loglog(m, [per[z]["S"] * 1e9 for z in sizes], ":", marker=".",
                          color=colors[scheme], alpha=0.7, label=f"S {scheme}")
            ax.set_xlabel("output poses")
            ax.set_ylabel("time per output pose (ns)")
            ax.set_title(f"Subdivision, {'closed' if closed else 'open'} curves "
                         f"(SE(3), {subdivision.ROUNDS} rounds)")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=7, ncol=2)
    b = res.get("blender")
    if b:
        ax = axes[2]
        objs = sorted((v for v in b.values() if v["kind"] == "objects"), key=lambda v: v["n"])
        n = [v["n"] for v in objs]
        for key, label, style in (("operator", "LieSub operator", "-o"),
                                  ("bake", "nla.bake (same dense frames)", "-s"),
                                  ("floor", "foreach_set floor", "--^")):
            ax.loglog(n, [v[key] * 1e3 for v in objs], style, label=label)
        ax.loglog(n, [v["stages"]["compute"] * 1e3 for v in objs], ":", marker=".",
                  label="operator: compute part")
        ax.set_xlabel("keyed objects N (8 keys -> 57 per F-curve, 9 F-curves)")
        ax.set_ylabel("time (ms)")
        ax.set_title("Blender end to end")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"LieSub benchmarks (one run; {load()})", fontsize=10)
    fig.tight_layout()
    PLOT.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(PLOT, dpi=110)
    plt.close(fig)


def revision() -> str:
    import subprocess

    try:
        r = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=REPO,
                           capture_output=True, text=True, timeout=10)
        return r.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def main():
    t0 = time.perf_counter()
    header = [
        "# LieSub benchmarks",
        "",
        "Written by `make bench` (`bench/run_all.py`); every figure is from one run on one "
        "machine, on the same data for all alternatives; compare ratios, not absolute times.",
        "",
        f"Machine: {machine()}; OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}"
        f"{'; QUICK run (smaller sizes)' if QUICK else ''}.",
        f"Source: {revision()}. Start: {load()}.",
        "",
    ]
    print("\n".join(header), flush=True)
    res = {}
    parts = [kernels.run(res), subdivision.run(res), blender_e2e.run(res), batch.run(res),
             playback.run(res), controls_live.run(res).text(), fit.run(res),
             fit.run_fast(res), farm.run(res)]
    rows = targets(res)
    summary = ["## Targets", "", table(["target", "wanted", "measured", ""], rows), ""]
    summary += where_section(res)
    summary += operator_where(res)
    summary += batch_where(res)
    summary += readme_rows(res)
    print("\n" + "\n".join(summary), flush=True)
    plot(res)
    total = time.perf_counter() - t0
    footer = [f"Total time {total:.0f} s; end: {load()}. Plot: docs/scaling.png.", ""]
    RESULTS.write_text("\n".join(header + summary) + "\n" + "\n".join(parts) + "\n"
                       + "\n".join(footer))
    print("\n".join(footer))
    print(f"wrote {RESULTS.relative_to(REPO)} and {PLOT.relative_to(REPO)}")


if __name__ == "__main__":
    main()
