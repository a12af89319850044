"""Shared helpers of the benchmark scripts: interleaved min-of-k timing, load, tables.

Timings on a shared machine are noisy. Every comparison here runs its alternatives
interleaved (A, B, C, A, B, C, ...) so that they see the same load, and keeps the minimum of
``k`` repeats, measured with :func:`time.perf_counter` (the numpy sections: :data:`CLOCK`).
All published figures are ratios from one run on the same data.
"""

from __future__ import annotations

import gc
import math
import os
import platform
import time
from pathlib import Path

import numpy as np

BENCH = Path(__file__).resolve().parent
REPO = BENCH.parent

#: ``LIESUB_BENCH_QUICK=1``: smaller sizes and fewer repeats (a smoke run of the scripts).
QUICK = os.environ.get("LIESUB_BENCH_QUICK", "") not in ("", "0")


def load() -> str:
    """The 1, 5 and 15 minute load averages, e.g. ``"load 3.1 / 2.9 / 2.4 on 2 cores"``."""
    try:
        a, b, c = os.getloadavg()
    except OSError:
        return "load unknown"
    return f"load {a:.1f} / {b:.1f} / {c:.1f} on {os.cpu_count()} cores"


def machine() -> str:
    import numpy
    import scipy

    return (f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python "
            f"{platform.python_version()}, numpy {numpy.__version__}, scipy {scipy.__version__}")


#: The clock of the numpy sections (kernels, subdivision): the process's CPU time
#: (``time.process_time``), which leaves out the time spent waiting for a core on a loaded
#: machine (their kernels are single-threaded); ``LIESUB_BENCH_CLOCK=wall`` takes wall time.
#: The Blender and batch sections always take wall time.
CLOCK = (time.perf_counter if os.environ.get("LIESUB_BENCH_CLOCK", "") == "wall"
         else time.process_time)
CLOCK_NAME = ("CPU time (time.process_time)" if CLOCK is time.process_time
              else "wall time (time.perf_counter)")


def interleaved(alternatives, k, setup=None, number=None, keep=None,
                clock=time.perf_counter):
    """Min-of-``k`` seconds of each callable in ``alternatives`` (a dict name -> callable).

    The alternatives run interleaved, round by round (the order is reversed every other
    round). ``setup(name)``, when given, runs untimed before each call. ``number``: a dict
    name -> calls per timing (for very short calls); the time returned is per call.
    ``keep``: a dict that receives each callable's last return value. ``clock``: wall time
    unless given (the numpy sections pass :data:`CLOCK`).
    Returns ``{name: seconds}``.
    """
    best = {name: math.inf for name in alternatives}
    names = list(alternatives)
    for r in range(k):
        for name in (names if r % 2 == 0 else names[::-1]):
            if setup is not None:
                setup(name)
            reps = 1 if number is None else number.get(name, 1)
            gc.collect()
            gc.disable()
            try:
                t0 = clock()
                for _ in range(reps):
                    value = alternatives[name]()
                dt = (clock() - t0) / reps
            finally:
                gc.enable()
            if keep is not None:
                keep[name] = value
            value = None
            best[name] = min(best[name], dt)
    return best


def table(headers, rows, align=None) -> str:
    """A Markdown table (also readable as plain text)."""
    cells = [[str(c) for c in row] for row in rows]
    widths = [max(len(h), *(len(r[i]) for r in cells)) if cells else len(h)
              for i, h in enumerate(headers)]
    align = align or ["l"] + ["r"] * (len(headers) - 1)

    def fmt(row):
        out = []
        for c, w, a in zip(row, widths, align, strict=True):
            out.append(c.ljust(w) if a == "l" else c.rjust(w))
        return "| " + " | ".join(out) + " |"

    sep = "|" + "|".join(("-" * (w + 1) + ":") if a == "r" else ("-" * (w + 2))
                         for w, a in zip(widths, align, strict=True)) + "|"
    return "\n".join([fmt(headers), sep] + [fmt(r) for r in cells])


def fit_exponent(sizes, times) -> float:
    """Least-squares slope of log(time) against log(size)."""
    x = np.log(np.asarray(sizes, dtype=np.float64))
    y = np.log(np.asarray(times, dtype=np.float64))
    return float(np.polyfit(x, y, 1)[0])


def sig(x, digits=3) -> str:
    """``x`` to ``digits`` significant digits, plain notation where reasonable."""
    if x == 0 or not math.isfinite(x):
        return str(x)
    mag = math.floor(math.log10(abs(x)))
    if -3 <= mag < 6:
        return f"{x:.{max(digits - 1 - mag, 0)}f}"
    return f"{x:.{digits - 1}e}"


def sci(x) -> str:
    return f"{x:.1e}"


class Section:
    """Collects the printed text of one benchmark section (the same goes into results.md)."""

    def __init__(self, title):
        self.title = title
        self.parts = [f"## {title}", ""]
        print(f"\n## {title}\n", flush=True)

    def say(self, text=""):
        print(text, flush=True)
        self.parts.append(text)

    def text(self) -> str:
        return "\n".join(self.parts) + "\n"
