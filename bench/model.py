"""The fit model chosen for the user (``choose_model``, the fit's Auto) against the Blender
fit's old defaults, on the motions of ``bench/fit.py`` and on exact refinements.

- Motions: (a) the die thrown by Blender's rigid-body world (250 frames), (b) the smooth
  camera path (1000 frames), (c) the spinning prop, spin about the world's z axis, (d) the
  prop spinning about its own axis (1000 frames each); and exact refinements: 8 random
  control poses (a metre and 0.6 radians per axis apart) refined with 3 rounds by the
  four-point scheme in SE(3), reflected ends, and by the cubic B-spline in SO(3) x R3
  (57 dense poses each). Tolerance 1 mm and 0.5 degrees; Above the Noise off (the noise
  estimate reads the sharp exact motions as jitter).
- Old defaults: ``fit_controls`` with the four-point scheme, SO(3) x R3, extrapolated ends,
  one control past each end, 3 rounds (what the Blender fit used before Auto).
- Reported: control poses and numbers stored (8 a control: frame, quaternion, location),
  the model Auto chose, both fit times and their ratio (one run each: a fit takes seconds;
  both on the same data, one after the other).

Run alone: ``.venv/bin/python bench/model.py`` (the die needs the bpy module; without it
the die is left out).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common import load  # noqa: E402
from fit import camera, prop  # noqa: E402

from liesub_addon.core import fit_controls, refine_keys  # noqa: E402
from liesub_addon.core.model import choose_model, numbers_per_control  # noqa: E402

TOL = (1e-3, np.radians(0.5))
OLD = dict(scheme="four_point", rounds=3, group="SO3xR3", ends="extrapolate", overhang=1)


def exact(scheme, group, seed=1, m=8):
    rng = np.random.default_rng(seed)
    C = np.tile(np.eye(4), (m, 1, 1))
    C[:, :3, :3] = Rotation.from_rotvec(rng.normal(0.0, 0.6, (m, 3))).as_matrix()
    C[:, :3, 3] = rng.normal(0.0, 1.0, (m, 3))
    r = refine_keys(np.arange(m) * 8.0, C, np.ones((m, 3)), scheme, 3, group)
    return r.times, r.poses


def motions():
    out = []
    try:
        from fit import die

        out.append(("(a) die", *die()))
    except ImportError as err:
        print(f"die left out: {err}")
    out += [("(b) camera", *camera()), ("(c) prop, world axis", *prop()),
            ("(d) prop, own axis", *prop(own_axis=True)),
            ("exact: four-point SE(3)", *exact("four_point", "SE3")),
            ("exact: cubic B-spline SO(3) x R3", *exact("cubic_bspline", "SO3xR3"))]
    return out


def main():
    per = numbers_per_control()
    print(f"# Auto against the old fit defaults ({load()})\n")
    print("| motion | frames | old: controls | old: numbers | Auto: controls | "
          "Auto: numbers | Auto's model | old s | Auto s | time ratio |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, t, P in motions():
        s = time.perf_counter()
        old = fit_controls(t, P, OLD["scheme"], OLD["rounds"], OLD["group"], tolerance=TOL,
                           ends=OLD["ends"], overhang=OLD["overhang"])
        t_old = time.perf_counter() - s
        s = time.perf_counter()
        choice = choose_model(t, P, tolerance=TOL)
        t_auto = time.perf_counter() - s
        mark = "" if old.met else " (not met)"
        print(f"| {name} | {len(t)} | {old.count}{mark} | {old.count * per} | "
              f"{choice.fit.count} | {choice.numbers} | {choice.model.label()} | "
              f"{t_old:.2f} | {t_auto:.2f} | {t_auto / t_old:.1f} |", flush=True)


if __name__ == "__main__":
    main()
