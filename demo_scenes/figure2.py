"""Figure 2 of the paper: the log-exponential cubic B-spline T in SE(3), applied 3 and 6
times to a periodic sequence of poses of a rigid body.

A small aircraft is keyed at six control poses around a closed loop (the last key repeats
the first; a Cycles modifier makes the animation periodic) and refined by the LieSub
operator, the way a user does it::

    bpy.ops.anim.liesub_subdivide(scheme='CUBIC_BSPLINE', rounds=R, group='SE3', cyclic='ON')

The body is then drawn at the refined poses, read back by evaluating the refined action at
each key time (small, light copies), with the control poses highlighted (full size, strong
colors), the control polygon of the body's origin (thin, dark) and the trajectory of the
origin through all refined poses (thin). With many rounds every k-th refined pose is drawn
so the picture stays readable.

    python demo_scenes/figure2.py [--rounds 3 6] [--scheme cubic_bspline]
                                  [--resolution 1920 1080] [--samples 8] [--out DIR]
    blender -b --python demo_scenes/figure2.py -- [same options]

Writes ``figure2_rounds<R>.png`` for every R and ``figure2.blend`` (play it: the aircraft
of the largest R flies the refined loop; the other rounds are in hidden collections); with
``--animation`` also ``figure2_loop.png``, a looping animated PNG of the refined motion.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bpy  # noqa: E402
import common as C  # noqa: E402
import numpy as np  # noqa: E402

#: Frames between consecutive control keys; the loop has ``len(CONTROLS) * STEP`` frames.
STEP = 12
FIRST_FRAME = 1
#: Half axes of the loop (x, y) and its height variation (z).
RADII = (5.5, 3.6, 1.5)

#: Most refined poses drawn as bodies in one picture; beyond that every k-th pose is drawn.
MAX_GHOSTS = 96
#: Size of the refined-pose bodies relative to the control bodies (64 or fewer drawn).
GHOST_SCALE = 0.55

CONTROL_COLORS = ("#26364f", "#d62828", "#1f9d55", "#f2a900")
GHOST_COLORS = ("#b9c1cd", "#f0a0a0", "#9fd6ae", "#f5d27e")


def control_poses(n: int = 6) -> np.ndarray:
    """The control poses (n, 4, 4): a closed loop with heading, bank and pitch changes.

    Around the loop the aircraft turns once about the vertical (heading +360/n degrees per
    key) and rolls once about its own axis (bank +360/n degrees per key), climbing and
    descending; consecutive poses differ by rotations of 360/n to 1.5 * 360/n degrees.
    """
    k = np.arange(n)
    theta = 2 * np.pi * k / n
    location = np.column_stack([RADII[0] * np.cos(theta), RADII[1] * np.sin(theta),
                                2.0 + RADII[2] * np.sin(2 * theta + 0.5)])
    heading = np.degrees(theta) + 90.0
    bank = 360.0 / n * k
    pitch = 25.0 * np.cos(2 * theta + 0.5)
    return np.array([_attitude(loc, h, p, b)
                     for loc, h, p, b in zip(location, heading, pitch, bank, strict=True)])


def _attitude(location, heading, pitch, bank) -> np.ndarray:
    """Pose from heading (about z), pitch (nose up, about -y) and bank (about x), degrees."""
    from mathutils import Matrix

    R = (Matrix.Rotation(np.radians(heading), 3, "Z")
         @ Matrix.Rotation(-np.radians(pitch), 3, "Y")
         @ Matrix.Rotation(np.radians(bank), 3, "X"))
    M = np.eye(4)
    M[:3, :3] = np.array(R)
    M[:3, 3] = location
    return M


def control_times(n: int) -> np.ndarray:
    """Key frames of the control poses plus the closing key."""
    return FIRST_FRAME + STEP * np.arange(n + 1, dtype=float)


def body_materials(prefix: str, colors) -> list:
    names = ("fuselage", "port wing", "starboard wing", "fin")
    return [C.material(f"{prefix} {n}", c, roughness=0.4) for n, c in zip(names, colors,
                                                                           strict=True)]


def keyed_aircraft(name: str, mesh, poses: np.ndarray, coll) -> object:
    """The animated object: control keys (closing key repeating the first), cyclic."""
    obj = C.link(bpy.data.objects.new(name, mesh), coll)
    obj.rotation_mode = "XYZ"
    closed = np.concatenate([poses, poses[:1]])
    C.key_poses(obj, control_times(len(poses)), closed, cyclic=True)
    return obj


def build(args) -> dict:
    scene = C.reset_scene("Figure 2")
    C.set_world(scene, "#ffffff")
    C.configure_render(scene, args, shadow=False, cavity=True)
    scene.display.shading.studio_light = "paint.sl"
    n_ctrl = len(control_poses())
    scene.frame_start = FIRST_FRAME
    scene.frame_end = FIRST_FRAME + n_ctrl * STEP - 1
    scene.render.fps = 24

    controls = control_poses()
    control_mesh = C.aircraft_mesh("Aircraft (control)", body_materials("Control",
                                                                        CONTROL_COLORS))
    ghost_mesh = C.aircraft_mesh("Aircraft (refined)", body_materials("Refined",
                                                                      GHOST_COLORS))
    line_mat = C.material("Trajectory", "#5b6b82")
    poly_mat = C.material("Control polygon", "#26364f")

    ctrl_coll = C.collection("Control poses")
    C.place_copies("Control pose", control_mesh, controls, coll=ctrl_coll)
    origins = controls[:, :3, 3]
    C.polyline("Control polygon", origins, radius=0.03, mat=poly_mat, closed=True,
               coll=ctrl_coll)

    per_round = {}
    timings = {}
    for rounds in args.rounds:
        coll = C.collection(f"Refined, {rounds} rounds")
        obj = keyed_aircraft(f"Aircraft, {rounds} rounds", control_mesh, controls, coll)
        t0 = time.perf_counter()
        C.refine_with_operator(obj, rounds=rounds, scheme=args.scheme, group="SE3", cyclic="ON")
        timings[rounds] = time.perf_counter() - t0
        times = C.key_times(obj)[:-1]  # the closing key repeats the first pose
        poses = C.sample_motion(obj, times)
        every = max(1, int(np.ceil(len(poses) / MAX_GHOSTS)))
        drawn = poses[::every]
        scale = GHOST_SCALE * min(1.0, np.sqrt(64 / len(drawn)))
        C.place_copies(f"Refined pose R{rounds}", ghost_mesh, drawn, scale=scale, coll=coll)
        C.polyline(f"Trajectory R{rounds}", poses[:, :3, 3], radius=0.012, mat=line_mat,
                   closed=True, coll=coll)
        obj.hide_render = True
        per_round[rounds] = {"object": obj, "collection": coll, "times": times,
                             "poses": poses, "every": every}

    pts = C.transformed(C.mesh_vertices(control_mesh), controls).reshape(-1, 3)
    forward = np.array([-0.2, 0.5, -0.85])
    cam = C.add_camera(scene, pts, forward, lens=50, margin=0.04, reserve_bottom=0.05)
    # A caption at the bottom of the picture, at the depth of the loop's centre.
    ink = C.material("Caption", "#555555")
    depth = float((C.vec(origins.mean(axis=0)) - cam.matrix_world.translation).length)
    name = args.scheme.replace("_", " ").replace("bspline", "B-spline")
    for rounds, info in per_round.items():
        drawn = "all drawn" if info["every"] == 1 else f"1 in {info['every']} drawn"
        text = (f"log-exp {name} in SE(3), {rounds} rounds: {len(controls)} control poses "
                f"(dark), {len(info['poses'])} refined poses ({drawn})")
        C.caption(scene, cam, f"Caption R{rounds}", text, ink, depth=depth,
                  coll=info["collection"])
    scene.frame_set(FIRST_FRAME)
    bpy.context.view_layer.update()
    return {"scene": scene, "rounds": per_round, "controls": controls, "timings": timings}


def show_only(built, rounds) -> None:
    """Render (and view) the refined poses of ``rounds`` only."""
    layers = bpy.context.view_layer.layer_collection.children
    for r, info in built["rounds"].items():
        info["collection"].hide_render = r != rounds
        layers[info["collection"].name].hide_viewport = r != rounds  # the eye icon


def render_loop(built, args, rounds: int, path: Path, *, size=(480, 270), step: int = 2):
    """A looping animated PNG of the refined motion: the aircraft flies the loop over the
    control polygon and the refined trajectory (control and refined bodies hidden)."""
    import tempfile

    scene = built["scene"]
    info = built["rounds"][rounds]
    show_only(built, rounds)
    hidden = [o for o in info["collection"].objects
              if o.name.startswith(("Refined pose", "Caption"))]
    hidden += [o for o in bpy.data.collections["Control poses"].objects if o.type == "MESH"]
    for o in hidden:
        o.hide_render = True
    info["object"].hide_render = False
    line = bpy.data.objects[f"Trajectory R{rounds}"].data
    radius = line.bevel_depth
    line.bevel_depth = 0.04  # visible at the small size
    r = scene.render
    still = (r.resolution_x, r.resolution_y)
    r.resolution_x, r.resolution_y = min(size, still)  # never larger than the stills
    t0 = time.perf_counter()
    step_before, aa_before = scene.frame_step, scene.display.render_aa
    scene.display.render_aa = "FXAA"  # small frames: fast anti-aliasing is enough
    with tempfile.TemporaryDirectory() as tmp:
        # One animation render: the engine is set up once for all frames.
        scene.frame_step = step
        r.filepath = str(Path(tmp) / "frame_####")
        bpy.ops.render.render(animation=True)
        files = sorted(Path(tmp).glob("frame_*.png"))
        frames = [C.read_png(f) for f in files]
    scene.frame_step, scene.display.render_aa = step_before, aa_before
    C.write_apng(frames, path, fps=r.fps / step)
    print(f"[demo] loop: {len(frames)} frames in {time.perf_counter() - t0:.1f} s")
    r.resolution_x, r.resolution_y = still
    for o in hidden:
        o.hide_render = False
    info["object"].hide_render = True
    line.bevel_depth = radius
    scene.frame_set(FIRST_FRAME)


def main(argv=None) -> None:
    args = C.parse_args(__doc__.splitlines()[0], rounds=(3, 6), resolution=(1920, 1080),
                        samples=8, argv=argv, animation=True)
    built = build(args)
    for rounds in args.rounds:
        show_only(built, rounds)
        info = built["rounds"][rounds]
        print(f"[demo] {rounds} rounds: {len(info['poses'])} refined poses "
              f"(operator {built['timings'][rounds]:.2f} s), every {info['every']} drawn")
        C.render(built["scene"], args.out / f"figure2_rounds{rounds}.png")
    if args.animation:
        render_loop(built, args, max(args.rounds), args.out / "figure2_loop.png")
    show_only(built, max(args.rounds))
    if not args.no_blend:
        # Saved to be played: the flying aircraft renders too.
        built["rounds"][max(args.rounds)]["object"].hide_render = False
        C.save_blend(args.out / "figure2.blend")
    if args.docs:
        r = 6 if 6 in args.rounds else max(args.rounds)
        C.write_docs_copy(args.out / f"figure2_rounds{r}.png", args.docs / f"figure2_rounds{r}.png")


if __name__ == "__main__":
    C.run(main)
