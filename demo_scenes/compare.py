"""The same keyed poses played three ways: Blender's own interpolation, LieSub in SE(3),
LieSub in SO(3) x R3.

Four keys of a small aircraft with large rotations between them (120 to 150 degrees, with
translation) are keyed three times, side by side:

- "Blender": the keys as they are, played by Blender's per-channel Bezier interpolation of
  location and XYZ Euler angles;
- "LieSub SE(3)": refined by ``anim.liesub_subdivide(group='SE3')``: rotation and
  translation together, so between keys the body follows screw motions;
- "LieSub SO(3) x R3": refined by ``anim.liesub_subdivide(group='SO3_R3')``: the rotation on
  its own and the location by the linear rule, as two separate curves.

The default scheme is the interpolatory four-point scheme, so all three pass through the
keyed poses and differ only in how they get from one to the next. Each panel shows the
keyed poses (strong colors), the body every few frames of the played motion (light), and
the trajectory of the marked port wing tip (a curve in the panel's color).

    python demo_scenes/compare.py [--rounds 5] [--scheme four_point]
                                  [--resolution 1920 1080] [--samples 8] [--out DIR]
    blender -b --python demo_scenes/compare.py -- [same options]

Writes ``compare.png`` and ``compare.blend`` (the three animated aircraft; play it).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bpy  # noqa: E402
import common as C  # noqa: E402
import numpy as np  # noqa: E402

#: Frames between keys.
STEP = 24
FIRST_FRAME = 1
#: The body is drawn every GHOST_EVERY frames of the played motion.
GHOST_EVERY = 6
#: Trajectory samples per frame.
SAMPLES_PER_FRAME = 4
#: Distance between the panels (x).
PANEL_GAP = 7.5

#: (title, subtitle, operator group or None, trajectory color).
PANELS = (
    ("Blender", "Bezier per channel (location, Euler XYZ)", None, "#7c3aed"),
    ("LieSub SE(3)", "screw motions", "SE3", "#1d4ed8"),
    ("LieSub SO(3) x R3", "rotation and location apart", "SO3_R3", "#e0590b"),
)

KEY_COLORS = ("#26364f", "#d62828", "#1f9d55", "#f2a900")
GHOST_COLORS = ("#c3cad4", "#f0a8a8", "#a8dcb6", "#f6d88e")


def key_poses() -> np.ndarray:
    """Four poses (4, 4, 4) moving along +y with rotations of 120-150 degrees between keys."""
    from mathutils import Matrix

    def rot(axis, degrees):
        return np.array(Matrix.Rotation(np.radians(degrees), 3, C.vec(axis)))

    R0 = rot((0, 0, 1), 90.0)  # nose along +y
    R1 = R0 @ rot((0.25, 0.3, 1.0), 150.0)
    R2 = R1 @ rot((1.0, 0.2, 0.6), 130.0)
    R3 = R2 @ rot((-0.3, 0.5, 1.0), 140.0)
    locations = [(0.0, 0.0, 0.0), (1.2, 3.8, 0.6), (-1.0, 7.4, 0.2), (0.5, 11.0, 0.9)]
    out = np.tile(np.eye(4), (4, 1, 1))
    out[:, :3, :3] = [R0, R1, R2, R3]
    out[:, :3, 3] = locations
    return out


def key_frames(n: int) -> np.ndarray:
    return FIRST_FRAME + STEP * np.arange(n, dtype=float)


def body_mesh(name: str, colors, marker_color: str):
    names = ("fuselage", "port wing", "starboard wing", "fin")
    mats = [C.material(f"{name} {n}", c, roughness=0.4) for n, c in zip(names, colors,
                                                                        strict=True)]
    mats.append(C.material(f"{name} wing tip", marker_color, roughness=0.3))
    return C.aircraft_mesh(name, mats, marker=True)


def build(args) -> dict:
    scene = C.reset_scene("Compare")
    C.set_world(scene, "#ffffff")
    C.configure_render(scene, args, shadow=False, cavity=True)
    scene.display.shading.studio_light = "paint.sl"
    poses = key_poses()
    frames = key_frames(len(poses))
    scene.frame_start, scene.frame_end = int(frames[0]), int(frames[-1])
    scene.render.fps = 24
    rounds = args.rounds[0]
    forward = np.array([0.0, 0.42, -1.0])
    cam_rot = C.look_rotation(forward, up=(0.0, 1.0, 0.0))
    ink = C.material("Labels", "#222222")
    grey = C.material("Subtitles", "#666666")

    panels = []
    frame_pts = []
    for i, (title, subtitle, group, color) in enumerate(PANELS):
        dx = (i - (len(PANELS) - 1) / 2) * PANEL_GAP
        offset = np.eye(4)
        offset[0, 3] = dx
        placed = offset @ poses
        coll = C.collection(title)
        key_mesh = body_mesh(f"{title} key", KEY_COLORS, color)
        ghost_mesh = body_mesh(f"{title} played", GHOST_COLORS, color)
        obj = C.link(bpy.data.objects.new(f"Aircraft ({title})", key_mesh), coll)
        obj.rotation_mode = "XYZ"
        C.key_poses(obj, frames, placed)  # Blender's defaults: Bezier, auto-clamped
        if group is not None:
            C.refine_with_operator(obj, rounds=rounds, scheme=args.scheme, group=group,
                                   cyclic="OFF")
        t = np.arange(frames[0], frames[-1] + 1e-9, 1.0 / SAMPLES_PER_FRAME)
        played = C.sample_motion(obj, t)
        tips = C.transformed(np.array([C.WING_TIP]), played)[:, 0]
        path = C.polyline(f"Wing tip path ({title})", tips, radius=0.038,
                          mat=C.material(f"{title} path", color), coll=coll)
        path.show_in_front = True
        ghost_t = np.arange(frames[0], frames[-1] + 1e-9, GHOST_EVERY)
        ghost_t = ghost_t[~np.isin(ghost_t, frames)]
        C.place_copies(f"Played ({title})", ghost_mesh, C.sample_motion(obj, ghost_t),
                       scale=0.7, coll=coll)
        C.place_copies(f"Key ({title})", key_mesh, placed, coll=coll)
        obj.hide_render = True
        pts = C.transformed(C.mesh_vertices(key_mesh), placed).reshape(-1, 3)
        frame_pts.append(np.concatenate([pts, tips]))
        panels.append({"title": title, "subtitle": subtitle, "object": obj, "group": group,
                       "dx": dx, "collection": coll, "times": t, "played": played,
                       "tips": tips})

    allpts = np.concatenate(frame_pts)
    y_top = allpts[:, 1].max() + 0.9
    z_mid = float(np.median(allpts[:, 2]))
    for p in panels:
        loc = np.array([p["dx"], y_top + 0.75, z_mid])
        C.label(f"{p['title']} label", p["title"], loc, size=0.62, mat=ink, rotation=cam_rot,
                coll=p["collection"])
        sub = np.array([p["dx"], y_top, z_mid])
        C.label(f"{p['title']} subtitle", p["subtitle"], sub, size=0.34, mat=grey,
                rotation=cam_rot, coll=p["collection"])
    y_bottom = allpts[:, 1].min() - 0.7
    note = (f"4 keys, rotations of 120-150\u00b0 between them.  LieSub: "
            f"{args.scheme.replace('_', '-')} scheme, {rounds} rounds")
    C.label("Note", note, (0.0, y_bottom, z_mid), size=0.3, mat=grey, rotation=cam_rot)
    label_pts = np.array([[p["dx"] + s * 2.4, y, z_mid] for p in panels
                          for s in (-1, 1) for y in (y_top + 1.1, y_bottom - 0.2)])
    C.add_camera(scene, np.concatenate([allpts, label_pts]), forward, lens=50, margin=0.03,
                 up=(0.0, 1.0, 0.0))
    scene.frame_set(FIRST_FRAME)
    return {"scene": scene, "panels": panels, "poses": poses, "frames": frames,
            "rounds": rounds}


def main(argv=None) -> None:
    args = C.parse_args(__doc__.splitlines()[0], rounds=(5,), scheme="four_point",
                        resolution=(1920, 1080), samples=8, argv=argv)
    built = build(args)
    png = args.out / "compare.png"
    C.render(built["scene"], png)
    if not args.no_blend:
        for panel in built["panels"]:  # saved to be played: the flying aircraft render too
            panel["object"].hide_render = False
        C.save_blend(args.out / "compare.blend")
    if args.docs:
        C.write_docs_copy(png, args.docs / "compare.png")


if __name__ == "__main__":
    C.run(main)
