"""Shared helpers of the demo scenes: arguments, scene, body, camera, lights, rendering.

Every scene script runs both with the bpy module (``python demo_scenes/NAME.py ...``) and
inside Blender (``blender -b --python demo_scenes/NAME.py -- ...``). Importing this module
puts the repository root on ``sys.path`` so that ``liesub_addon`` is found, and
:func:`ensure_liesub` registers the extension when Blender has not done so already.

Rendering uses the Workbench engine by default (fast, runs headless through EGL without a
GPU); ``--engine CYCLES`` renders on the CPU with a few samples and without the denoiser.
"""

from __future__ import annotations

import argparse
import math
import os
import struct
import sys
import time
import traceback
import zlib
from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix, Vector

REPO_ROOT = Path(__file__).resolve().parent.parent
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

from liesub_addon import options as liesub_options  # noqa: E402 - needs the path above
from liesub_addon.blender import compat  # noqa: E402  (the path above finds it)

DEFAULT_OUT = REPO_ROOT / "demo_scenes" / "out"

# The schemes by core registry name, from the add-on's option table (B-spline of a chosen
# degree left out: the scenes have no --degree).
SCHEMES = tuple(name for identifier, name in liesub_options.CORE_SCHEMES.items()
                if identifier not in liesub_options.DEGREE_SCHEMES)


# ----------------------------------------------------------------------------- arguments
def script_args(argv: list[str] | None = None) -> list[str]:
    """The scene's own arguments: those after ``--`` inside Blender, else ``sys.argv[1:]``."""
    argv = sys.argv if argv is None else argv
    if "--" in argv:
        return argv[argv.index("--") + 1 :]
    if bpy.app.binary_path and not Path(argv[0]).name.endswith(".py"):
        # Inside the Blender binary without "--": Blender's own options, none of ours.
        return []
    return argv[1:]


def parse_args(description: str, *, rounds=(3,), resolution=(1920, 1080), samples=16,
               scheme="cubic_bspline", argv=None, animation=False) -> argparse.Namespace:
    """Command line shared by the scenes (defaults given per scene)."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--rounds", type=int, nargs="+", default=list(rounds),
                   help=f"rounds of subdivision (default: {' '.join(map(str, rounds))})")
    p.add_argument("--scheme", default=scheme, type=str.lower, choices=SCHEMES,
                   help=f"subdivision scheme (default: {scheme})")
    p.add_argument("--resolution", type=int, nargs=2, default=list(resolution),
                   metavar=("W", "H"), help="image size in pixels (default: %(default)s)")
    p.add_argument("--samples", type=int, default=samples,
                   help="anti-aliasing samples (Workbench) or path-tracing samples (Cycles)")
    p.add_argument("--engine", default="WORKBENCH", type=str.upper,
                   choices=("WORKBENCH", "CYCLES", "EEVEE"), help="render engine")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder")
    p.add_argument("--docs", type=Path, default=None,
                   help="also write a small (960 px wide) copy of the main picture here")
    p.add_argument("--no-blend", action="store_true", help="do not save the .blend file")
    if animation:
        p.add_argument("--animation", action="store_true",
                       help="also render a short looping animated PNG of the motion")
    args = p.parse_args(script_args(argv))
    if any(r < 0 for r in args.rounds):
        p.error("--rounds must be >= 0")
    if min(args.resolution) < 16:
        p.error("--resolution must be at least 16x16")
    args.out = args.out.resolve()
    args.out.mkdir(parents=True, exist_ok=True)
    return args


# ----------------------------------------------------------------------------- add-on
_registered_here: list = []


def ensure_liesub() -> None:
    """Register the LieSub extension unless Blender already has its operators."""
    if hasattr(bpy.types, "ANIM_OT_liesub_subdivide"):
        return
    import liesub_addon

    liesub_addon.register()
    _registered_here.append(liesub_addon)


def run(main) -> None:
    """Run a scene's ``main()`` and end the process with its exit code.

    Registered here, the extension is unregistered first. With the bpy module the process
    then ends at once (the bpy 4.2 module can crash while the interpreter shuts down after
    Python-defined operators were registered); inside Blender a failure exits non-zero.
    """
    code = 0
    try:
        main()
    except SystemExit as exc:  # argparse: --help, usage errors
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    except Exception:  # noqa: BLE001 - reported, then a non-zero exit code
        traceback.print_exc()
        code = 1
    while _registered_here:
        try:
            _registered_here.pop().unregister()
        except Exception:  # noqa: BLE001 - best effort before exit
            traceback.print_exc()
    sys.stdout.flush()
    sys.stderr.flush()
    if not bpy.app.binary_path:
        os._exit(code)
    if code:
        sys.exit(code)


# ----------------------------------------------------------------------------- scene
def reset_scene(name: str = "LieSub demo", *, liesub: bool = True) -> bpy.types.Scene:
    """An empty scene (factory settings, no objects), then (``liesub``) the extension."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if liesub:
        ensure_liesub()
    scene = bpy.context.scene
    scene.name = name
    return scene


def linear_to_srgb_inverse(c: float) -> float:
    """Linear value whose sRGB display is ``c`` (colors below are given as seen, 0-1)."""
    return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4


def srgb(hex_or_rgb) -> tuple[float, float, float]:
    """Linear RGB from a display color '#rrggbb' or an (r, g, b) tuple in 0-1."""
    if isinstance(hex_or_rgb, str):
        h = hex_or_rgb.lstrip("#")
        rgb = tuple(int(h[i : i + 2], 16) / 255 for i in (0, 2, 4))
    else:
        rgb = tuple(hex_or_rgb)
    return tuple(linear_to_srgb_inverse(c) for c in rgb)


def material(name: str, color, *, roughness: float = 0.5, emission: float = 0.0):
    """A material with the same color in Workbench (viewport color) and Cycles/EEVEE."""
    mat = bpy.data.materials.get(name) or bpy.data.materials.new(name)
    rgb = srgb(color)
    mat.diffuse_color = (*rgb, 1.0)
    mat.roughness = roughness
    compat.enable_nodes(mat)
    bsdf = mat.node_tree.nodes.get("Principled BSDF") if mat.node_tree else None
    if bsdf is not None:
        bsdf.inputs["Base Color"].default_value = (*rgb, 1.0)
        bsdf.inputs["Roughness"].default_value = roughness
        if emission > 0:
            bsdf.inputs["Emission Color"].default_value = (*rgb, 1.0)
            bsdf.inputs["Emission Strength"].default_value = emission
    return mat


def set_world(scene, color="#ffffff", strength: float = 1.0) -> None:
    """Plain background color (Workbench uses the world color; Cycles its background)."""
    world = bpy.data.worlds.new("Background")
    scene.world = world
    rgb = srgb(color)
    world.color = rgb
    compat.enable_nodes(world)
    bg = world.node_tree.nodes.get("Background") if world.node_tree else None
    if bg is not None:
        bg.inputs["Color"].default_value = (*rgb, 1.0)
        bg.inputs["Strength"].default_value = strength


def collection(name: str, parent=None) -> bpy.types.Collection:
    coll = bpy.data.collections.new(name)
    (parent or bpy.context.scene.collection).children.link(coll)
    return coll


def link(obj, coll=None):
    (coll or bpy.context.scene.collection).objects.link(obj)
    return obj


# ----------------------------------------------------------------------------- render
def configure_render(scene, args, *, shadow: bool = True, cavity: bool = True) -> None:
    """Resolution, engine, color management and output format (8-bit RGB PNG)."""
    r = scene.render
    r.resolution_x, r.resolution_y = args.resolution
    r.resolution_percentage = 100
    r.film_transparent = False
    r.image_settings.file_format = "PNG"
    r.image_settings.color_mode = "RGB"
    r.image_settings.color_depth = "8"
    r.image_settings.compression = 90
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    if args.engine == "WORKBENCH":
        r.engine = "BLENDER_WORKBENCH"
        shading = scene.display.shading
        shading.light = "STUDIO"
        shading.color_type = "MATERIAL"
        shading.show_shadows = shadow
        shading.shadow_intensity = 0.35
        shading.show_cavity = cavity
        shading.cavity_type = "WORLD"
        shading.cavity_ridge_factor = 0.6
        shading.cavity_valley_factor = 0.6
        shading.show_specular_highlight = True
        scene.display.light_direction = (0.35, -0.35, 0.87)
        scene.display.shadow_shift = 0.05
        scene.display.shadow_focus = 0.15
        levels = (1, 5, 8, 11, 16, 32)
        aa = ("FXAA", "5", "8", "11", "16", "32")
        scene.display.render_aa = aa[int(np.searchsorted(levels, max(args.samples, 1)))
                                     if args.samples < 32 else -1]
    elif args.engine == "CYCLES":
        r.engine = "CYCLES"
        scene.cycles.device = "CPU"
        scene.cycles.samples = max(args.samples, 1)
        scene.cycles.use_denoising = False
        scene.cycles.max_bounces = 4
        add_lights(scene)
    else:
        r.engine = compat.EEVEE_ENGINE
        scene.eevee.taa_render_samples = max(args.samples, 1)
        add_lights(scene)


def add_lights(scene) -> None:
    """Sun and soft world light for the engines that need lights (Cycles, EEVEE).

    The world lights the scene at reduced strength but shows at full strength to the
    camera, so the background keeps its color and the materials are not washed out.
    """
    sun = bpy.data.lights.new("Sun", "SUN")
    sun.energy = 2.0
    sun.angle = math.radians(8)
    obj = link(bpy.data.objects.new("Sun", sun))
    obj.rotation_euler = (math.radians(35), math.radians(10), math.radians(30))
    tree = scene.world.node_tree if scene.world is not None else None
    bg = tree.nodes.get("Background") if tree is not None else None
    out = tree.nodes.get("World Output") if tree is not None else None
    if bg is None or out is None:
        return
    dim = tree.nodes.new("ShaderNodeBackground")
    dim.inputs["Color"].default_value = bg.inputs["Color"].default_value[:]
    dim.inputs["Strength"].default_value = 0.45
    path = tree.nodes.new("ShaderNodeLightPath")
    mix = tree.nodes.new("ShaderNodeMixShader")
    tree.links.new(path.outputs["Is Camera Ray"], mix.inputs["Fac"])
    tree.links.new(dim.outputs["Background"], mix.inputs[1])
    tree.links.new(bg.outputs["Background"], mix.inputs[2])
    tree.links.new(mix.outputs["Shader"], out.inputs["Surface"])


def render(scene, path: Path) -> float:
    """Render a still to ``path``; returns the render time in seconds."""
    scene.render.filepath = str(path)
    t0 = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    dt = time.perf_counter() - t0
    print(f"[demo] wrote {path} ({dt:.1f} s)")
    return dt


def save_blend(path: Path) -> None:
    bpy.context.preferences.filepaths.save_version = 0  # no .blend1 backups
    bpy.ops.wm.save_as_mainfile(filepath=str(path), compress=True)
    print(f"[demo] wrote {path}")


# ----------------------------------------------------------------------------- docs copy
def _idat(rgb: np.ndarray, level: int = 9) -> bytes:
    """zlib stream of the filtered scanlines of an (h, w, 3) uint8 image: filter None, Sub,
    Up or Paeth for the whole image, whichever compresses best (tried at zlib level 6, the
    chosen one compressed at ``level``)."""
    h, w, _ = rgb.shape
    raw = rgb.astype(np.int16).reshape(h, w * 3)  # one row of bytes per scanline
    a = np.zeros_like(raw)  # byte of the pixel to the left (3 bytes back)
    a[:, 3:] = raw[:, :-3]
    b = np.zeros_like(raw)  # byte above
    b[1:] = raw[:-1]
    c = np.zeros_like(raw)  # byte above-left
    c[1:, 3:] = raw[:-1, :-3]
    p = a + b - c
    pa, pb, pc = np.abs(p - a), np.abs(p - b), np.abs(p - c)
    paeth = np.where((pa <= pb) & (pa <= pc), a, np.where(pb <= pc, b, c))
    best = None
    for ftype, pred in ((0, 0), (1, a), (2, b), (4, paeth)):
        filt = ((raw - pred) % 256).astype(np.uint8)
        rows = np.concatenate([np.full((h, 1), ftype, np.uint8), filt], axis=1).tobytes()
        data = zlib.compress(rows, 6)
        if best is None or len(data) < len(best[0]):
            best = (data, rows)
    return best[0] if level == 6 else zlib.compress(best[1], level)


def _chunk(tag: bytes, payload: bytes) -> bytes:
    return (struct.pack(">I", len(payload)) + tag + payload
            + struct.pack(">I", zlib.crc32(tag + payload) & 0xFFFFFFFF))


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _png_bytes(rgb: np.ndarray) -> bytes:
    """Encode an (h, w, 3) uint8 image as an 8-bit RGB PNG."""
    h, w, _ = rgb.shape
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return (_PNG_SIGNATURE + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", _idat(rgb))
            + _chunk(b"IEND", b""))


def write_apng(frames: list[np.ndarray], path: Path, fps: float) -> None:
    """A looping animated PNG (APNG) of equally sized (h, w, 3) uint8 frames."""
    h, w, _ = frames[0].shape
    delay = struct.pack(">HH", 1, max(1, round(fps)))  # 1/fps seconds
    out = [_PNG_SIGNATURE, _chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)),
           _chunk(b"acTL", struct.pack(">II", len(frames), 0))]  # 0 plays: loop forever
    seq = 0
    for i, frame in enumerate(frames):
        if frame.shape != (h, w, 3):
            raise ValueError(f"frame {i} has shape {frame.shape}, expected {(h, w, 3)}")
        out.append(_chunk(b"fcTL", struct.pack(">IIIII", seq, w, h, 0, 0) + delay
                          + bytes((0, 0))))
        seq += 1
        data = _idat(frame, level=6)
        if i == 0:
            out.append(_chunk(b"IDAT", data))
        else:
            out.append(_chunk(b"fdAT", struct.pack(">I", seq) + data))
            seq += 1
    out.append(_chunk(b"IEND", b""))
    path.write_bytes(b"".join(out))
    print(f"[demo] wrote {path} ({len(frames)} frames)")


def read_png(path: Path) -> np.ndarray:
    """(h, w, 3) uint8 pixels of a PNG (top row first), read with Blender's image loader."""
    img = bpy.data.images.load(str(path), check_existing=False)
    try:
        w, h = img.size
        px = np.empty(w * h * img.channels, np.float32)
        img.pixels.foreach_get(px)
        px = px.reshape(h, w, img.channels)[::-1, :, :3]
        return np.clip(np.rint(px * 255), 0, 255).astype(np.uint8)
    finally:
        bpy.data.images.remove(img)


def write_docs_copy(src: Path, dst: Path, width: int = 960) -> None:
    """Box-filtered downscale of ``src`` to ``width`` pixels, written as a compact PNG."""
    rgb = read_png(src).astype(np.float64)
    h, w, _ = rgb.shape
    if w > width:
        height = max(1, round(h * width / w))
        # Area average: each output pixel is the mean of the source pixels it covers.
        xs = np.linspace(0, w, width + 1)
        ys = np.linspace(0, h, height + 1)
        cx = np.clip(np.minimum(xs[1:, None], np.arange(1, w + 1)) -
                     np.maximum(xs[:-1, None], np.arange(w)), 0, None)
        cy = np.clip(np.minimum(ys[1:, None], np.arange(1, h + 1)) -
                     np.maximum(ys[:-1, None], np.arange(h)), 0, None)
        cx /= cx.sum(axis=1, keepdims=True)
        cy /= cy.sum(axis=1, keepdims=True)
        rows = (cy @ rgb.reshape(h, w * 3)).reshape(height, w, 3)
        rgb = np.einsum("xj,yjc->yxc", cx, rows, optimize=True)
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_bytes(_png_bytes(np.clip(np.rint(rgb), 0, 255).astype(np.uint8)))
    print(f"[demo] wrote {dst}")


# ----------------------------------------------------------------------------- camera
def look_rotation(forward, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Camera rotation (3x3, columns = camera x, y, z axes) looking along ``forward``."""
    f = np.asarray(forward, float)
    f = f / np.linalg.norm(f)
    x = np.cross(f, up)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(f, (0.0, 1.0, 0.0))
    x /= np.linalg.norm(x)
    y = np.cross(x, f)
    return np.column_stack([x, y, -f])


def add_camera(scene, points, forward, *, lens: float = 50.0, ortho: bool = False,
               margin: float = 0.06, up=(0.0, 0.0, 1.0), reserve_bottom: float = 0.0):
    """A camera looking along ``forward`` that frames all ``points`` (k, 3) exactly.

    For a perspective camera the distance is the smallest at which every point lies inside
    the view, shrunk by ``margin`` (a fraction of the image size) on each side and by
    ``reserve_bottom`` more at the bottom (room for a :func:`caption`); the lateral position
    then centres the points' extreme rays. Orthographic: the scale fits the points' extent.
    """
    cam_data = bpy.data.cameras.new("Camera")
    cam = link(bpy.data.objects.new("Camera", cam_data))
    scene.camera = cam
    R = look_rotation(forward, up)
    pts = np.asarray(points, float).reshape(-1, 3) @ R  # camera-axis coordinates
    x, y, z = pts[:, 0], pts[:, 1], -pts[:, 2]  # z: depth along the view direction
    w, h = scene.render.resolution_x, scene.render.resolution_y
    aspect = h / w
    cam_data.sensor_fit = "HORIZONTAL"
    cam_data.clip_start = 0.01
    cam_data.clip_end = 1000.0
    if ortho:
        cam_data.type = "ORTHO"
        half_w = max(np.ptp(x) / 2, np.ptp(y) / 2 / aspect) / (1 - 2 * margin)
        cam_data.ortho_scale = 2 * half_w
        cx, cy = (x.max() + x.min()) / 2, (y.max() + y.min()) / 2
        cam_pos = np.array([cx, cy, z.min() - 10.0])
        cam_data.clip_end = float(z.max() - z.min() + 20.0)
    else:
        cam_data.lens = lens
        full = cam_data.sensor_width / (2 * lens)
        tx = full * (1 - 2 * margin)
        top = full * aspect * (1 - 2 * margin)
        bottom = full * aspect * (1 - 2 * margin - 2 * reserve_bottom)

        def fit(u, lo, hi):
            # Smallest distance d with  -lo (z + d) <= u - c <= hi (z + d)  for some c.
            d = (np.max(u - hi * z) - np.min(u + lo * z)) / (lo + hi)
            return d, lambda dist: (np.max(u - hi * (z + dist)) + np.min(u + lo * (z + dist))) / 2

        dx, centre_x = fit(x, tx, tx)
        dy, centre_y = fit(y, bottom, top)
        dist = max(dx, dy)
        cam_pos = np.array([centre_x(dist), centre_y(dist), -dist])
        cam_data.clip_end = float(dist + z.max() + 100.0)
    world_pos = R @ np.array([cam_pos[0], cam_pos[1], -cam_pos[2]])
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = world_pos
    cam.matrix_world = Matrix(M.tolist())
    return cam


def caption(scene, cam, name: str, text: str, mat, *, depth: float, height: float = 0.03,
            y: float = -0.92, coll=None):
    """A text line facing the perspective camera ``cam``, ``depth`` in front of it, centred
    horizontally, at height ``y`` of the image (-1 bottom, 1 top); ``height``: the font size
    as a fraction of the image height."""
    M = np.array(cam.matrix_world)
    R, pos = M[:3, :3], M[:3, 3]
    data = cam.data
    half_h = depth * data.sensor_width / (2 * data.lens) * (
        scene.render.resolution_y / scene.render.resolution_x)
    loc = pos + R @ np.array([0.0, y * half_h, -depth])
    return label(name, text, loc, size=height * 2 * half_h, mat=mat, rotation=R, coll=coll)


# ----------------------------------------------------------------------------- geometry
def _faces_of(verts) -> set:
    return {f for v in verts for f in v.link_faces}


def _add_part(bm, verts, mat_index: int) -> None:
    for f in _faces_of(verts):
        f.material_index = mat_index
        f.smooth = False


def aircraft_mesh(name: str, materials: list, *, marker: bool = False) -> bpy.types.Mesh:
    """A small aircraft, nose along +x, port wing along +y, fin up +z (about 2 units long).

    Material slots: 0 fuselage and stabilizer, 1 port (left, +y) wing, 2 starboard wing,
    3 fin and canopy, and with ``marker`` 4 a small ball at the port wing tip (the point
    whose trajectory the comparison scene draws, at :data:`WING_TIP`).
    """
    import bmesh

    bm = bmesh.new()
    # Fuselage: a cylinder along x with a cone nose and a tapered tail cone.
    rx = Matrix.Rotation(math.pi / 2, 4, "Y")
    part = bmesh.ops.create_cone(bm, cap_ends=True, segments=20, radius1=0.13, radius2=0.13,
                                 depth=1.0, matrix=Matrix.Translation((0.2, 0, 0)) @ rx)
    _add_part(bm, part["verts"], 0)
    part = bmesh.ops.create_cone(bm, cap_ends=True, segments=20, radius1=0.13, radius2=0.0,
                                 depth=0.35, matrix=Matrix.Translation((0.875, 0, 0)) @ rx)
    _add_part(bm, part["verts"], 0)
    part = bmesh.ops.create_cone(bm, cap_ends=True, segments=20, radius1=0.05, radius2=0.13,
                                 depth=0.8, matrix=Matrix.Translation((-0.7, 0, 0)) @ rx)
    _add_part(bm, part["verts"], 0)

    def hull(points, mat_index):
        verts = [bm.verts.new(p) for p in points]
        bmesh.ops.convex_hull(bm, input=verts)
        _add_part(bm, verts, mat_index)

    # Main wings, slightly swept and tapered, 0.04 thick.
    t = 0.025
    for side, mat_index in ((1.0, 1), (-1.0, 2)):
        hull([(0.38, 0.1 * side, t), (0.38, 0.1 * side, -t), (-0.05, 0.1 * side, t),
              (-0.05, 0.1 * side, -t), (0.18, 1.05 * side, t * 0.6), (0.18, 1.05 * side, -t * 0.6),
              (-0.02, 1.05 * side, t * 0.6), (-0.02, 1.05 * side, -t * 0.6)], mat_index)
    # Horizontal stabilizer.
    hull([(-0.85, 0.4, 0.015), (-0.85, -0.4, 0.015), (-0.85, 0.4, -0.015),
          (-0.85, -0.4, -0.015), (-0.65, 0.08, 0.015), (-0.65, -0.08, 0.015),
          (-0.65, 0.08, -0.015), (-0.65, -0.08, -0.015),
          (-1.02, 0.4, 0.015), (-1.02, -0.4, 0.015), (-1.02, 0.4, -0.015),
          (-1.02, -0.4, -0.015)], 0)
    # Vertical fin: tall, swept back, on top only, so up and down read at a glance.
    hull([(-0.62, 0.02, 0.05), (-0.62, -0.02, 0.05), (-1.05, 0.02, 0.05), (-1.05, -0.02, 0.05),
          (-0.95, 0.015, 0.5), (-0.95, -0.015, 0.5), (-1.1, 0.015, 0.5), (-1.1, -0.015, 0.5)],
         3)
    # Canopy on top of the fuselage, ahead of the wing.
    part = bmesh.ops.create_uvsphere(bm, u_segments=16, v_segments=8, radius=1.0,
                                     matrix=Matrix.Translation((0.45, 0, 0.1))
                                     @ Matrix.Diagonal((0.22, 0.08, 0.09, 1.0)))
    _add_part(bm, part["verts"], 3)
    if marker:
        part = bmesh.ops.create_uvsphere(bm, u_segments=12, v_segments=8, radius=0.07,
                                         matrix=Matrix.Translation(WING_TIP))
        _add_part(bm, part["verts"], 4)
    mesh = bpy.data.meshes.new(name)
    bm.to_mesh(mesh)
    bm.free()
    for mat in materials:
        mesh.materials.append(mat)
    return mesh


WING_TIP = (0.08, 1.05, 0.0)


def mesh_vertices(mesh) -> np.ndarray:
    co = np.empty(len(mesh.vertices) * 3)
    mesh.vertices.foreach_get("co", co)
    return co.reshape(-1, 3)


def transformed(points: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Points (k, 3) placed by each pose (n, 4, 4): (n, k, 3)."""
    return np.einsum("nij,kj->nki", poses[:, :3, :3], points) + poses[:, None, :3, 3]


def polyline(name: str, points, *, radius: float, mat, closed: bool = False,
             coll=None) -> bpy.types.Object:
    """A poly curve through ``points`` (k, 3) with a round bevel of ``radius``."""
    pts = np.asarray(points, float)
    curve = bpy.data.curves.new(name, "CURVE")
    curve.dimensions = "3D"
    curve.bevel_depth = radius
    curve.bevel_resolution = 3
    curve.use_fill_caps = True
    spline = curve.splines.new("POLY")
    spline.points.add(len(pts) - 1)
    co = np.concatenate([pts, np.ones((len(pts), 1))], axis=1)
    spline.points.foreach_set("co", co.ravel())
    spline.use_cyclic_u = closed
    curve.materials.append(mat)
    return link(bpy.data.objects.new(name, curve), coll)


def spheres(name: str, centers, *, radius: float, mat, coll=None,
            subdivisions: int = 2) -> bpy.types.Object:
    """One mesh object holding a small ico-sphere at every centre (k, 3)."""
    import bmesh

    bm = bmesh.new()
    bmesh.ops.create_icosphere(bm, subdivisions=subdivisions, radius=radius)
    base = np.array([v.co[:] for v in bm.verts])
    tris = np.array([[v.index for v in f.verts] for f in bm.faces])
    bm.free()
    c = np.asarray(centers, float).reshape(-1, 3)
    verts = (c[:, None, :] + base[None]).reshape(-1, 3)
    faces = (tris[None] + len(base) * np.arange(len(c))[:, None, None]).reshape(-1, 3)
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(verts))
    mesh.vertices.foreach_set("co", verts.ravel())
    mesh.loops.add(faces.size)
    mesh.loops.foreach_set("vertex_index", faces.ravel())
    mesh.polygons.add(len(faces))
    mesh.polygons.foreach_set("loop_start", np.arange(0, faces.size, 3))
    mesh.update(calc_edges=True)
    mesh.shade_smooth()
    mesh.materials.append(mat)
    return link(bpy.data.objects.new(name, mesh), coll)


def label(name: str, text: str, location, *, size: float, mat, rotation=None,
          align: str = "CENTER", coll=None) -> bpy.types.Object:
    """A flat text object (rotation: a 3x3 matrix, e.g. the camera's, to face it)."""
    curve = bpy.data.curves.new(name, "FONT")
    curve.body = text
    curve.size = size
    curve.align_x = align
    curve.align_y = "CENTER"
    curve.materials.append(mat)
    obj = link(bpy.data.objects.new(name, curve), coll)
    M = np.eye(4)
    if rotation is not None:
        M[:3, :3] = rotation
    M[:3, 3] = location
    obj.matrix_world = Matrix(M.tolist())
    return obj


def floor(name: str, size: float, z: float, mat, center=(0.0, 0.0), coll=None):
    """A square floor plane that catches the shadows."""
    mesh = bpy.data.meshes.new(name)
    h = size / 2
    cx, cy = center
    mesh.from_pydata([(cx - h, cy - h, z), (cx + h, cy - h, z), (cx + h, cy + h, z),
                      (cx - h, cy + h, z)], [], [(0, 1, 2, 3)])
    mesh.materials.append(mat)
    return link(bpy.data.objects.new(name, mesh), coll)


# ----------------------------------------------------------------------------- animation
def pose_matrix(location, rotation_xyz_deg) -> np.ndarray:
    """4x4 pose from a location and XYZ Euler angles in degrees (Blender convention)."""
    from mathutils import Euler

    M = np.eye(4)
    M[:3, :3] = np.array(Euler([math.radians(a) for a in rotation_xyz_deg], "XYZ").to_matrix())
    M[:3, 3] = location
    return M


def key_poses(obj, frames, poses: np.ndarray, *, interpolation: str | None = None,
              cyclic: bool = False) -> None:
    """Insert location and rotation keys (obj's rotation mode) at ``frames``.

    Euler angles are made continuous along the sequence (each nearest the previous), so
    the keyed curves play the motion the poses describe. ``cyclic`` adds a Cycles modifier
    to the transform curves (periodic animation).
    """
    prev = None
    for f, P in zip(frames, poses, strict=True):
        M = Matrix(P.tolist())
        obj.location = M.to_translation()
        if obj.rotation_mode == "QUATERNION":
            q = M.to_quaternion()
            if prev is not None and q.dot(prev) < 0:
                q.negate()
            obj.rotation_quaternion = q
            prev = q
            obj.keyframe_insert("rotation_quaternion", frame=f)
        else:
            e = M.to_euler(obj.rotation_mode, prev) if prev is not None else \
                M.to_euler(obj.rotation_mode)
            obj.rotation_euler = e
            prev = e
            obj.keyframe_insert("rotation_euler", frame=f)
        obj.keyframe_insert("location", frame=f)
    for fc in action_fcurves(obj):
        for kp in fc.keyframe_points:
            if interpolation:
                kp.interpolation = interpolation
        if cyclic and not any(m.type == "CYCLES" for m in fc.modifiers):
            fc.modifiers.new("CYCLES")
        fc.update()


def action_fcurves(obj) -> list:
    """F-curves of the object's action (its slot's on Blender 4.4+)."""
    fcurves = compat.item_fcurves(obj)
    return [] if fcurves is None else list(fcurves)


def key_times(obj) -> np.ndarray:
    """Sorted union of the key frames of the object's F-curves."""
    times = []
    for fc in action_fcurves(obj):
        co = np.empty(len(fc.keyframe_points) * 2)
        fc.keyframe_points.foreach_get("co", co)
        times.append(co[0::2])
    return np.unique(np.concatenate(times)) if times else np.empty(0)


def sample_motion(obj, times) -> np.ndarray:
    """World matrices (n, 4, 4) of ``obj`` at the (fractional) frames ``times``."""
    scene = bpy.context.scene
    out = np.empty((len(times), 4, 4))
    current = scene.frame_current
    for i, t in enumerate(times):
        f = math.floor(t)
        scene.frame_set(int(f), subframe=float(t - f))
        out[i] = np.array(obj.matrix_world)
    scene.frame_set(current)
    return out


def place_copies(name: str, mesh, poses: np.ndarray, *, scale: float = 1.0, coll=None):
    """Linked duplicates of ``mesh`` at each pose (n, 4, 4), uniformly scaled."""
    objs = []
    S = Matrix.Diagonal((scale, scale, scale, 1.0))
    for i, P in enumerate(poses):
        obj = link(bpy.data.objects.new(f"{name}.{i:03d}", mesh), coll)
        obj.matrix_world = Matrix(P.tolist()) @ S
        objs.append(obj)
    return objs


def vec(v) -> Vector:
    return Vector(tuple(float(x) for x in v))


def refine_with_operator(obj, *, rounds: int, scheme: str, group: str, cyclic: str) -> None:
    """Refine ``obj``'s keys with the LieSub operator, the path users take."""
    for other in bpy.context.view_layer.objects:
        other.select_set(False)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj
    result = bpy.ops.anim.liesub_subdivide(
        scheme=liesub_options.SCHEME_IDENTIFIERS[scheme], rounds=rounds, group=group,
        cyclic=cyclic)
    if result != {"FINISHED"}:
        raise RuntimeError(f"anim.liesub_subdivide on {obj.name!r} returned {result}")
