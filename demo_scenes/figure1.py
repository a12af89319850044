"""Figure 1 of the paper: the linear cubic B-spline rule S, its iterates S^2, S^3, and the
limit curve, applied to a periodic planar polygon.

Four panels from left to right, as in the paper: the control polygon p (grey) with S p,
S^2 p, S^3 p (colored points and polygons), and at right the limit curve (approximated by
many rounds). The refinement is the core's linear rule: ``subdivide(p, "cubic_bspline",
rounds=k, group="Rn", closed=True)``.

    python demo_scenes/figure1.py [--rounds 1 2 3] [--resolution 1920 720] [--out DIR]
    blender -b --python demo_scenes/figure1.py -- [same options]
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import common as C  # noqa: E402
import numpy as np  # noqa: E402

#: The periodic control polygon (planar, in the xy plane), about 4 units across.
POLYGON = np.array([
    [-1.9, -1.2], [-0.2, -1.7], [1.6, -1.5], [1.1, -0.1],
    [1.9, 1.5], [0.1, 1.0], [-1.3, 1.7], [-1.0, 0.1],
])

#: Rounds of the limit-curve approximation (2**8 points per control point).
LIMIT_ROUNDS = 8

COLORS = ("#1f6fd1", "#16a34a", "#ea7a0c", "#c81e4a")


def refined_polygons(polygon: np.ndarray, rounds, scheme: str) -> list[np.ndarray]:
    """``S^k p`` for every k in ``rounds`` and the limit approximation (last entry)."""
    from liesub_addon.core import subdivide

    out = [subdivide(polygon, scheme, rounds=k, group="Rn", closed=True) for k in rounds]
    out.append(subdivide(polygon, scheme, rounds=LIMIT_ROUNDS, group="Rn", closed=True))
    return out


def superscript(k: int) -> str:
    return "" if k == 1 else str(k).translate(str.maketrans("0123456789", "⁰¹²³⁴⁵⁶⁷⁸⁹"))


def build(args) -> dict:
    scene = C.reset_scene("Figure 1", liesub=False)
    C.set_world(scene, "#ffffff")
    C.configure_render(scene, args, shadow=False, cavity=False)
    scene.display.shading.light = "FLAT"

    grey = C.material("Control polygon", "#9a9a9a")
    dark = C.material("Control points", "#3b3b3b")
    ink = C.material("Labels", "#222222")
    refined = refined_polygons(POLYGON, args.rounds, args.scheme)
    titles = [f"S{superscript(k)} p" for k in args.rounds] + ["limit curve"]

    gap = 4.5
    n_panels = len(refined)
    offsets = (np.arange(n_panels) - (n_panels - 1) / 2) * gap
    frame_points = []
    for i, (pts, title, dx) in enumerate(zip(refined, titles, offsets, strict=True)):
        coll = C.collection(title)
        shift = np.array([dx, 0.0])
        ctrl = np.column_stack([POLYGON + shift, np.zeros(len(POLYGON))])
        C.polyline(f"Control polygon {i}", ctrl, radius=0.018, mat=grey, closed=True, coll=coll)
        C.spheres(f"Control points {i}", ctrl, radius=0.07, mat=dark, coll=coll)
        color = C.material(f"{title} color", COLORS[i % len(COLORS)])
        line = np.column_stack([pts + shift, np.full(len(pts), 0.01)])
        is_limit = i == n_panels - 1
        C.polyline(f"{title} polygon", line, radius=0.045 if is_limit else 0.03, mat=color,
                   closed=True, coll=coll)
        if not is_limit:
            radius = 0.085 * 0.78 ** (args.rounds[i] - 1)
            C.spheres(f"{title} points", line + [0, 0, 0.01], radius=radius, mat=color, coll=coll)
        C.label(f"{title} label", title, (dx, -2.55, 0.0), size=0.55, mat=ink, coll=coll)
        frame_points.append(ctrl)
    frame_points = np.concatenate(frame_points + [np.array([[0, -2.9, 0.0], [0, 1.9, 0]])])
    C.add_camera(scene, frame_points, (0.0, 0.0, -1.0), ortho=True, up=(0.0, 1.0, 0.0),
                 margin=0.03)
    return {"scene": scene}


def main(argv=None) -> None:
    args = C.parse_args(__doc__.splitlines()[0], rounds=(1, 2, 3), resolution=(1920, 720),
                        samples=16, argv=argv)
    built = build(args)
    png = args.out / "figure1.png"
    C.render(built["scene"], png)
    if not args.no_blend:
        C.save_blend(args.out / "figure1.blend")
    if args.docs:
        C.write_docs_copy(png, args.docs / "figure1.png")


if __name__ == "__main__":
    C.run(main)
