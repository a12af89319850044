"""Fitting control poses to a simulated die: Blender's rigid-body world throws a die onto a
table (one pose per frame, ``rigid_die.py``, the same throw as ``bench/fit.py``), and
LieSub's core fit (``fit_controls``) finds the few control poses whose refinement
reproduces it within 1 mm and 0.5 degrees, splitting the motion at the contacts it finds.

The picture shows the dense motion (the die every few frames, light, and the path of its
centre, thick and light), the fitted control poses (red dice), the refined motion (the path
of its centre, thin and dark, on top of the dense one) and the contacts where the fit split
the motion (small yellow balls on the table, under the die); the caption gives the counts
and the worst errors. Dice are drawn at half size.

    python demo_scenes/fit_die.py [--rounds 3] [--scheme four_point]
                                  [--resolution 1920 1080] [--samples 8] [--out DIR]
    blender -b --python demo_scenes/fit_die.py -- [same options]

Writes ``fit_die.png`` and ``fit_die.blend`` (the die plays the refined motion).
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bpy  # noqa: E402
import common as C  # noqa: E402
import numpy as np  # noqa: E402
import rigid_die  # noqa: E402

from liesub_addon.core import fit_controls  # noqa: E402

FRAMES = 250
GROUP = "SO3xR3"
SPACING = "uniform"
#: The interpolatory schemes fit with extrapolated ends (each flight keeps its fall up to its
#: contacts); the others with the reflection they allow.
EXTRAPOLATING = ("four_point", "six_point")
ENDS_LABEL = {"extrapolate": "extrapolated", "reflect": "reflected"}
TOLERANCE = (1e-3, math.radians(0.5))
#: The dense motion is drawn every DENSE_EVERY frames while the die moves.
DENSE_EVERY = 4
CONTROL_COLOR = "#c8102e"
#: Dice are drawn at this fraction of the die's size (the control poses crowd near contacts).
DRAW_SCALE = 0.5

# Pips of a die: face normal axis, sign, and the pip positions (in units of a third of the
# half edge) for 1 .. 6, opposite faces adding up to 7.
_PIPS = {1: [(0, 0)], 2: [(-1, -1), (1, 1)], 3: [(-1, -1), (0, 0), (1, 1)],
         4: [(-1, -1), (-1, 1), (1, -1), (1, 1)],
         5: [(-1, -1), (-1, 1), (0, 0), (1, -1), (1, 1)],
         6: [(-1, -1), (-1, 0), (-1, 1), (1, -1), (1, 0), (1, 1)]}
_FACES = {1: (2, 1), 6: (2, -1), 2: (0, 1), 5: (0, -1), 3: (1, 1), 4: (1, -1)}


def die_mesh(name: str, size: float, body, pip) -> bpy.types.Mesh:
    """A die of edge ``size``: a bevelled cube (material 0) with dark pips (material 1)."""
    import bmesh
    from mathutils import Matrix

    bm = bmesh.new()
    bmesh.ops.create_cube(bm, size=size)
    bmesh.ops.bevel(bm, geom=list(bm.edges), offset=0.08 * size, segments=2,
                    affect="EDGES")
    for f in bm.faces:
        f.material_index = 0
    h, r = size / 2, 0.09 * size
    for count, (axis, sign) in _FACES.items():
        for u, v in _PIPS[count]:
            p = [0.0, 0.0, 0.0]
            others = [a for a in range(3) if a != axis]
            p[axis] = sign * h
            p[others[0]], p[others[1]] = u * h / 2, v * h / 2
            flat = [1.0, 1.0, 1.0]
            flat[axis] = 0.35
            part = bmesh.ops.create_uvsphere(
                bm, u_segments=10, v_segments=6, radius=r,
                matrix=Matrix.Translation(p) @ Matrix.Diagonal((*flat, 1.0)))
            for f in {f for vtx in part["verts"] for f in vtx.link_faces}:
                f.material_index = 1
    mesh = bpy.data.meshes.new(name)
    bm.to_mesh(mesh)
    bm.free()
    mesh.materials.append(body)
    mesh.materials.append(pip)
    return mesh


def moving_range(poses: np.ndarray, still: float = 1e-4) -> int:
    """Index of the last frame at which the die still moves (then it lies at rest)."""
    step = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    moving = np.flatnonzero(step > still)
    return int(moving.max()) + 1 if moving.size else 0


def build(args) -> dict:
    scene = C.reset_scene("Fit die", liesub=False)
    C.set_world(scene, "#ffffff")
    C.configure_render(scene, args, shadow=True, cavity=True)
    scene.display.shading.studio_light = "paint.sl"
    scene.render.fps = 24
    thrown = rigid_die.throw(scene, frames=FRAMES)
    frames, dense = thrown.frames, thrown.poses
    t0 = time.perf_counter()
    ends = "extrapolate" if args.scheme in EXTRAPOLATING else "reflect"
    fit = fit_controls(frames, dense, args.scheme, args.rounds[0], GROUP,
                       tolerance=TOLERANCE, spacing=SPACING, ends=ends)
    seconds = time.perf_counter() - t0
    # The simulated bodies leave the picture; a table top of the same place catches shadows.
    thrown.table.hide_render = True
    thrown.die.hide_render = True
    C.floor("Table top", 200.0, 0.0, C.material("Table", "#d9d4cc", roughness=0.8))

    size = thrown.size
    body = C.material("Control die", CONTROL_COLOR, roughness=0.35)
    pip = C.material("Pip", "#ffffff", roughness=0.4)
    ghost_body = C.material("Dense die", "#dfe3ea", roughness=0.6)
    ghost_pip = C.material("Dense pip", "#7b8494", roughness=0.6)
    control_mesh = die_mesh("Die (control)", size, body, pip)
    ghost_mesh = die_mesh("Die (dense)", size, ghost_body, ghost_pip)

    last = moving_range(dense)
    dense_coll = C.collection("Dense motion")
    drawn = np.arange(0, last + 1, DENSE_EVERY)
    C.place_copies("Dense pose", ghost_mesh, dense[drawn], scale=DRAW_SCALE, coll=dense_coll)
    C.polyline("Dense path", dense[: last + 1, :3, 3], radius=0.018,
               mat=C.material("Dense path", "#9aa5b5"), coll=dense_coll)
    ctrl_coll = C.collection("Control poses")
    moving_ctrl = fit.poses[fit.times <= frames[last]]
    C.place_copies("Control pose", control_mesh, moving_ctrl, scale=DRAW_SCALE,
                   coll=ctrl_coll)
    refined_coll = C.collection("Refined motion")
    C.polyline("Refined path", fit.refined[: last + 1, :3, 3], radius=0.006,
               mat=C.material("Refined path", "#1b2a41"), coll=refined_coll)
    if len(fit.splits):
        where = dense[fit.splits, :3, 3] * np.array([1.0, 1.0, 0.0])  # on the table
        C.spheres("Contacts", where, radius=0.04,
                  mat=C.material("Contact", "#f2a900", emission=0.0), coll=refined_coll)

    pts = np.concatenate([dense[: last + 1, :3, 3] + d for d in
                          (np.array([x, y, z]) * size / 2 for x in (-1, 1) for y in (-1, 1)
                           for z in (-1, 1))])
    forward = np.array([0.12, 1.0, -0.3])  # from the side: the bounces read as arcs
    cam = C.add_camera(scene, pts, forward, lens=70, margin=0.04, reserve_bottom=0.1)
    ink = C.material("Caption", "#444444")
    # In front of the table top, which fills the lower part of the view.
    depth = 0.3 * float((C.vec(pts.mean(axis=0)) - cam.matrix_world.translation).length)
    group = "SO(3) x R3" if GROUP == "SO3xR3" else "SE(3)"
    name = args.scheme.replace("_", " ").replace("bspline", "B-spline")
    at_rest = fit.count - len(moving_ctrl)
    rest = (f"still from frame {frames[fit.rests[-1, 0]]:.0f} on: {at_rest} more control "
            f"pose{'' if at_rest == 1 else 's'} (not drawn)" if len(fit.rests) else
            f"{at_rest} more control poses while it lies still (not drawn)")
    lines = [
        f"Blender rigid-body die, {FRAMES} frames, one pose each: {fit.count} control poses "
        f"(red; {name}, {ENDS_LABEL[ends]} ends, {args.rounds[0]} rounds, {group}), split at "
        f"{len(fit.splits)} frames (yellow)",
        f"worst error {fit.error_translation * 1e3:.2f} mm (frame "
        f"{fit.time_translation:.0f}) and {math.degrees(fit.error_rotation):.2f} deg (frame "
        f"{fit.time_rotation:.0f}); tolerance 1 mm, 0.5 deg; {rest}; dice at half size; "
        f"fit {seconds:.2f} s",
    ]
    for i, text in enumerate(lines):
        C.caption(scene, cam, f"Caption {i}", text, ink, depth=depth, height=0.024,
                  y=-0.86 - 0.07 * i)

    # The die of the .blend plays the refined motion: keys on every dense frame.
    player = C.link(bpy.data.objects.new("Die (refined)", control_mesh))
    player.rotation_mode = "QUATERNION"
    C.key_poses(player, frames, fit.refined)
    player.hide_render = True
    scene.frame_set(1)
    return {"scene": scene, "fit": fit, "seconds": seconds, "dense": dense, "last": last}


def main(argv=None) -> None:
    args = C.parse_args(__doc__.splitlines()[0], rounds=(3,), resolution=(1920, 1080),
                        samples=8, scheme="four_point", argv=argv)
    built = build(args)
    fit = built["fit"]
    print(f"[demo] die: {len(built['dense'])} dense frames, {fit.count} control poses, "
          f"splits {fit.splits.tolist()}, worst {fit.error_translation * 1e3:.3f} mm / "
          f"{math.degrees(fit.error_rotation):.3f} deg (fit {built['seconds']:.2f} s)")
    C.render(built["scene"], args.out / "fit_die.png")
    if not args.no_blend:
        C.save_blend(args.out / "fit_die.blend")
    if args.docs:
        C.write_docs_copy(args.out / "fit_die.png", args.docs / "fit_die.png")


if __name__ == "__main__":
    C.run(main)
