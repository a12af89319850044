"""Profiles behind the benchmark misses (not part of ``make bench``).

    .venv/bin/python bench/profile_hotspots.py [kernels] [operator] [keyed] [fit]

kernels: line profile (line_profiler, if installed) or cProfile of ``SE3.log`` and
``SE3.exp`` on the section 1 data. operator: cProfile of the operator's read, compute and
write steps on 100 keyed objects and on a 200-bone armature (the section 3 scenes), the
functions with the largest own time first. keyed: cProfile of the read with
``rotation_path='KEYED'`` (the played motion sampled) on the input-class scenes of 100
objects with Euler spins (3 whole turns between keys) and with quaternion sign flips. fit:
cProfile of ``api.fit`` of the hips of the captured walk (``bench/fit.py``'s capture,
imported by Blender's BVH importer) and of ``fit_controls`` on the 2000-frame synthetic
walk of the fit's scaling table.
"""

from __future__ import annotations

import cProfile
import io
import pstats
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _top(profile, n=15):
    buf = io.StringIO()
    pstats.Stats(profile, stream=buf).sort_stats("tottime").print_stats(n)
    lines = [ln for ln in buf.getvalue().splitlines() if ln.strip()]
    return "\n".join(lines[2:])


def kernels():
    import kernels as k

    from liesub_addon.core import _kernels as kern
    from liesub_addon.core import groups as g

    d = k.make_data()
    try:
        from line_profiler import LineProfiler
    except ImportError:
        LineProfiler = None
    if LineProfiler is None:
        pr = cProfile.Profile()
        pr.enable()
        for _ in range(10):
            g.SE3.log(d["T"])
            g.SE3.exp(d["xi"])
        pr.disable()
        print(_top(pr))
        return
    lp = LineProfiler()
    for f in (g._map_rows, kern._se3_log_rows, kern._log_rows, kern._jinv_rows, kern._se3_rows,
              kern._rot_rows):
        lp.add_function(f)
    lp.enable()
    for _ in range(10):
        g.SE3.log(d["T"])
        g.SE3.exp(d["xi"])
    lp.disable()
    lp.print_stats(output_unit=1e-3, stripzeros=True)


def operator():
    import blender_e2e as e2e
    import bpy

    from liesub_addon.blender import items
    from liesub_addon.blender.read import keys as read
    from liesub_addon.blender.refine import plan as refine

    options = refine.Options(scheme="CUBIC_BSPLINE", rounds=3, keep_original=False)
    for label, build in (("100 objects", lambda: e2e.build_objects(100)),
                         ("armature, 200 bones", lambda: e2e.build_armature(200))):
        e2e.reset_scene()
        built, keys = build()
        if isinstance(built, list):
            e2e._select(built)
        selected = items.selected_items(bpy.context)
        plans, _ = refine.plan_items(selected, options)
        for step, fn in (
            ("read", lambda items=selected: read.read_items(items)),
            ("read + compute", lambda items=selected: refine.plan_items(items, options)),
            ("write", lambda plans=plans: refine.write_plans(plans, False)),
        ):
            keys.restore()
            pr = cProfile.Profile()
            pr.enable()
            fn()
            pr.disable()
            print(f"\n### {label}: {step}\n")
            print(_top(pr))
        keys.restore()


def keyed():
    import blender_e2e as e2e
    import bpy

    from liesub_addon.blender import items
    from liesub_addon.blender.read import keys as read

    for kind, kw in (("euler spins", {"turns": e2e.SPIN_TURNS}), ("quaternion flips", {})):
        e2e.reset_scene()
        objs, _ = e2e.build_input_objects(100, kind, **kw)
        e2e._select(objs)
        selected = items.selected_items(bpy.context)
        read.read_items(selected, rotation_path="KEYED")        # once, untimed
        pr = cProfile.Profile()
        pr.enable()
        for _ in range(3):
            read.read_items(selected, rotation_path="KEYED")
        pr.disable()
        print(f"\n### 100 objects, {kind}: read, rotation_path=KEYED (3 runs)\n")
        print(_top(pr))


def fit():
    import fit as bench_fit

    arm = bench_fit.import_capture(bench_fit._bvh_file(bench_fit.CAPTURE_FRAMES))
    hips = arm.pose.bones[0].name
    pr = cProfile.Profile()
    pr.enable()
    secs, report = bench_fit.fit_armature(arm, {hips})
    pr.disable()
    print(f"\n### api.fit of the hips ({report.items[0].fit_controls} control poses for "
          f"{report.items[0].fit_dense_keys} keys, {secs:.2f} s)\n")
    print(_top(pr, 25))
    t, D = bench_fit.walk_clip(2000)
    pr = cProfile.Profile()
    pr.enable()
    r = bench_fit._blender_defaults_fit(t, D)
    pr.disable()
    print(f"\n### fit_controls, synthetic walk, 2000 frames ({r.count} control poses)\n")
    print(_top(pr, 25))


if __name__ == "__main__":
    which = sys.argv[1:] or ["kernels", "operator", "keyed"]
    if "kernels" in which:
        kernels()
    if "operator" in which:
        operator()
    if "keyed" in which:
        keyed()
    if "fit" in which:
        fit()
