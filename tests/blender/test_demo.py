"""The demo scenes: each script renders a small picture in a subprocess (this venv's python,
the bpy module), the pictures are not blank and show the body's colors, and the saved scenes
hold the keys the refine operator writes, compared with the core run on the control poses.
"""

from __future__ import annotations

import subprocess
import sys

import bpy
import helpers as h
import numpy as np
import pytest
from mathutils import Euler

pytestmark = pytest.mark.bpy

DEMO = h.REPO / "demo_scenes"
if str(DEMO) not in sys.path:
    sys.path.insert(0, str(DEMO))

import compare  # noqa: E402
import figure1  # noqa: E402
import figure2  # noqa: E402
import fit_die  # noqa: E402

from liesub_addon.core import get_scheme, subdivide  # noqa: E402

SMALL = ["--resolution", "320", "180", "--samples", "1"]
FIG2_ROUNDS = (2, 3)
COMPARE_ROUNDS = 3


def run_scene(name: str, out, *extra):
    proc = subprocess.run(
        [sys.executable, str(DEMO / f"{name}.py"), "--out", str(out), *SMALL, *extra],
        capture_output=True, text=True, cwd=h.REPO,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    """Run the three scenes once (small pictures) into one folder."""
    folder = tmp_path_factory.mktemp("demo")
    run_scene("figure1", folder)
    run_scene("figure2", folder, "--rounds", *map(str, FIG2_ROUNDS), "--docs",
              str(folder / "docs"), "--animation")
    run_scene("compare", folder, "--rounds", str(COMPARE_ROUNDS))
    return folder


def pixels(path) -> np.ndarray:
    """(h, w, 3) floats in 0-1 as the PNG stores them (display values)."""
    img = bpy.data.images.load(str(path), check_existing=False)
    try:
        w, h_ = img.size
        px = np.empty(w * h_ * img.channels, np.float32)
        img.pixels.foreach_get(px)
        return px.reshape(h_, w, img.channels)[..., :3].astype(np.float64)
    finally:
        bpy.data.images.remove(img)


def hue_share(px: np.ndarray, target_hex: str, *, tol: float = 0.09) -> float:
    """Fraction of saturated pixels whose hue is within ``tol`` (of a turn) of the target."""
    target = np.array([int(target_hex[i:i + 2], 16) / 255 for i in (1, 3, 5)])

    def hue(rgb):
        r, g, b = np.moveaxis(rgb, -1, 0)
        mx, mn = rgb.max(-1), rgb.min(-1)
        d = np.where(mx - mn > 1e-9, mx - mn, 1.0)
        hh = np.where(mx == r, ((g - b) / d) % 6, np.where(mx == g, (b - r) / d + 2,
                                                             (r - g) / d + 4))
        return hh / 6, (mx - mn)

    th, _ = hue(target[None, None])
    hh, chroma = hue(px)
    dist = np.abs((hh - th[0, 0] + 0.5) % 1.0 - 0.5)
    return float(np.mean((chroma > 0.25) & (dist < tol)))


def check_not_blank(px: np.ndarray):
    grey = px.mean(-1)
    # a blank or one-colour render has a spread near 0; the scenes on a grey table top,
    # with few objects drawn, near 0.05
    assert grey.std() > 0.02, "picture is (almost) uniform"
    background = np.all(np.abs(px - px[0, 0]) < 0.02, axis=-1)
    drawn = 1.0 - background.mean()
    assert 0.02 < drawn < 0.9, f"{drawn:.1%} of the picture differs from the background"


def test_scene_arguments_are_checked(tmp_path):
    proc = subprocess.run([sys.executable, str(DEMO / "figure2.py"), "--scheme", "nope",
                           "--out", str(tmp_path)], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "--scheme" in proc.stderr
    assert not list(tmp_path.iterdir())


def test_figure1_picture(out):
    px = pixels(out / "figure1.png")
    assert px.shape == (180, 320, 3)
    check_not_blank(px)
    for color in figure1.COLORS:  # one color per panel: S, S^2, S^3, limit curve
        assert hue_share(px, color, tol=0.04) > 0.002, color


def test_figure2_pictures(out):
    for rounds in FIG2_ROUNDS:
        px = pixels(out / f"figure2_rounds{rounds}.png")
        assert px.shape == (180, 320, 3)
        check_not_blank(px)
        # Both wing colors (port red, starboard green) and the fin are visible.
        for color in figure2.CONTROL_COLORS[1:]:
            assert hue_share(px, color, tol=0.04) > 0.002, (rounds, color)


def test_compare_picture(out):
    px = pixels(out / "compare.png")
    check_not_blank(px)
    for color in (*compare.KEY_COLORS[1:3], *(p[3] for p in compare.PANELS)):
        assert hue_share(px, color, tol=0.03) > 0.001, color


def test_fit_die_scene_fits_within_the_tolerance(tmp_path):
    """The fitted die: the printed worst errors are within 1 mm and 0.5 degrees, the caption
    agrees, and the red control dice show in the picture."""
    import re

    proc = run_scene("fit_die", tmp_path, "--no-blend")
    line = next(x for x in proc.stdout.splitlines() if x.startswith("[demo] die:"))
    m = re.search(r"(\d+) control poses, splits \[([\d, ]*)\], worst ([\d.]+) mm / "
                  r"([\d.]+) deg", line)
    assert m, line
    count, splits = int(m[1]), [int(x) for x in m[2].split(",") if x.strip()]
    assert 2 < count < fit_die.FRAMES
    assert len(splits) >= 2  # the bounces split the motion
    assert float(m[3]) <= 1.0 and float(m[4]) <= 0.5
    px = pixels(tmp_path / "fit_die.png")
    check_not_blank(px)
    assert hue_share(px, fit_die.CONTROL_COLOR, tol=0.03) > 0.002


def test_docs_copy_is_a_downscaled_picture(out):
    small = pixels(out / "docs" / f"figure2_rounds{max(FIG2_ROUNDS)}.png")
    big = pixels(out / f"figure2_rounds{max(FIG2_ROUNDS)}.png")
    # 320 px is narrower than the 960 px docs width: copied unscaled.
    assert small.shape == big.shape
    assert np.abs(small - big).max() < 1.5 / 255


@pytest.mark.parametrize("kind", ["noise", "horizontal", "vertical", "plane", "flat", "mixed"])
def test_png_writer_round_trips(tmp_path, kind):
    """The docs copies' PNG encoder: Blender's loader reads back the exact pixels, whichever
    row filter the encoder picked."""
    import common

    rng = np.random.default_rng(7)
    hgt, wid = 37, 53
    yy, xx = np.mgrid[0:hgt, 0:wid]
    img = {
        "noise": rng.integers(0, 256, (hgt, wid, 3)),
        "horizontal": np.stack([xx * 4, xx * 2 + 7, 255 - xx * 3], axis=-1),
        "vertical": np.stack([yy * 5, 200 - yy * 3, yy * 2 + 30], axis=-1),
        "plane": np.stack([(3 * xx + 5 * yy) % 256, (7 * xx + yy) % 256,
                           (xx + 2 * yy) % 256], axis=-1),
        "flat": np.full((hgt, wid, 3), (250, 248, 240)),
        "mixed": np.stack([(xx * yy) % 256, (xx + 3 * yy) % 256, rng.integers(0, 256,
                                                                             (hgt, wid))],
                          axis=-1),
    }[kind].astype(np.uint8)
    path = tmp_path / f"{kind}.png"
    path.write_bytes(common._png_bytes(img))
    np.testing.assert_array_equal(common.read_png(path), img)


def apng_frames(path, tmp_path) -> tuple[int, list[np.ndarray]]:
    """Split an APNG into standalone PNGs (IHDR + the frame's data) read by Blender's loader;
    checks chunk CRCs and the sequence numbers on the way. Returns (acTL frame count, frames)."""
    import struct
    import zlib

    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, chunks = 8, []
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos:pos + 4])
        tag, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + length]
        (crc,) = struct.unpack(">I", data[pos + 8 + length:pos + 12 + length])
        assert crc == zlib.crc32(tag + body) & 0xFFFFFFFF, tag
        chunks.append((tag, body))
        pos += 12 + length
    assert chunks[0][0] == b"IHDR" and chunks[-1][0] == b"IEND"
    ihdr = chunks[0][1]
    (count, plays) = struct.unpack(">II", dict(chunks)[b"acTL"])
    assert plays == 0  # loops forever

    def chunk(tag, body):
        return (struct.pack(">I", len(body)) + tag + body
                + struct.pack(">I", zlib.crc32(tag + body) & 0xFFFFFFFF))

    frames, seqs, current = [], [], None
    for tag, body in chunks[1:]:
        if tag == b"fcTL":
            seqs.append(struct.unpack(">I", body[:4])[0])
            current = []
            frames.append(current)
        elif tag == b"IDAT":
            current.append(body)
        elif tag == b"fdAT":
            seqs.append(struct.unpack(">I", body[:4])[0])
            current.append(body[4:])
    assert seqs == list(range(len(seqs)))
    images = []
    for i, parts in enumerate(frames):
        single = tmp_path / f"frame{i}.png"
        single.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
                           + b"".join(chunk(b"IDAT", p) for p in parts) + chunk(b"IEND", b""))
        images.append(common_module().read_png(single))
    return count, images


def common_module():
    import common

    return common


def test_apng_writer_round_trips(tmp_path):
    rng = np.random.default_rng(3)
    frames = [rng.integers(0, 256, (21, 34, 3)).astype(np.uint8) for _ in range(4)]
    frames.append(np.full((21, 34, 3), 255, np.uint8))
    common_module().write_apng(frames, tmp_path / "anim.png", fps=12)
    count, got = apng_frames(tmp_path / "anim.png", tmp_path)
    assert count == len(frames) == len(got)
    for a, b in zip(frames, got, strict=True):
        np.testing.assert_array_equal(a, b)


def test_figure2_loop_animation(out, tmp_path):
    count, frames = apng_frames(out / "figure2_loop.png", tmp_path)
    n = len(figure2.control_poses())
    assert count == len(frames) == n * figure2.STEP // 2  # every 2nd frame of one period
    assert frames[0].shape == (180, 320, 3)
    moved = [np.abs(a.astype(int) - b).sum(-1).astype(bool).mean()
             for a, b in zip(frames, frames[1:], strict=False)]
    assert min(moved) > 0.001  # the aircraft moves in every frame
    for frame in (frames[0], frames[len(frames) // 2]):
        for color in figure2.CONTROL_COLORS[1:3]:  # both wings of the flying body
            assert hue_share(frame / 255.0, color, tol=0.04) > 0.0005, color


def test_docs_copy_downscales_by_area(tmp_path):
    import common

    yy, xx = np.mgrid[0:40, 0:80]
    img = np.stack([(xx // 2) * 6, (yy // 2) * 12, np.full_like(xx, 99)], -1).astype(np.uint8)
    (tmp_path / "big.png").write_bytes(common._png_bytes(img))
    common.write_docs_copy(tmp_path / "big.png", tmp_path / "small.png", width=40)
    small = common.read_png(tmp_path / "small.png")
    assert small.shape == (20, 40, 3)
    np.testing.assert_array_equal(small, img[::2, ::2])  # 2x2 blocks of equal pixels


# ------------------------------------------------------------------------- the written keys
def euler_curves(obj) -> tuple[np.ndarray, np.ndarray]:
    """Key times (m,) and (location, Euler) values (m, 6) of the object's transform curves."""
    curves = {}
    for fc in h.id_fcurves(obj):
        co = np.empty(2 * len(fc.keyframe_points))
        fc.keyframe_points.foreach_get("co", co)
        curves[(fc.data_path, fc.array_index)] = co.reshape(-1, 2)
        assert all(kp.interpolation == "LINEAR" for kp in fc.keyframe_points), fc.data_path
    keys = [curves[(path, i)] for path in ("location", "rotation_euler") for i in range(3)]
    times = keys[0][:, 0]
    for k in keys:
        np.testing.assert_allclose(k[:, 0], times, atol=1e-4)
    return times, np.column_stack([k[:, 1] for k in keys])


def matrices(values: np.ndarray) -> np.ndarray:
    out = np.tile(np.eye(4), (len(values), 1, 1))
    for i, v in enumerate(values):
        out[i, :3, :3] = np.array(Euler(v[3:], "XYZ").to_matrix())
        out[i, :3, 3] = v[:3]
    return out


@pytest.fixture(scope="module")
def fig2_blend(out):
    bpy.ops.wm.open_mainfile(filepath=str(out / "figure2.blend"))
    return bpy.data


def test_figure2_keys_are_the_log_exp_refinement(fig2_blend):
    controls = figure2.control_poses()
    n = len(controls)
    for rounds in FIG2_ROUNDS:
        obj = fig2_blend.objects[f"Aircraft, {rounds} rounds"]
        times, values = euler_curves(obj)
        m = n * 2**rounds
        # The cubic B-spline keeps uniform times uniform; one closing key after the period.
        np.testing.assert_allclose(
            times, figure2.FIRST_FRAME + figure2.STEP * np.arange(m + 1) / 2**rounds,
            atol=1e-4)
        poses = matrices(values)
        # Oracle: the scheme T (3.6)-(3.7) round by round with scipy's expm / logm.
        expected = h.oracle(controls, "cubic_bspline", rounds, closed=True)
        np.testing.assert_allclose(poses[:m], expected, atol=2e-5)
        np.testing.assert_allclose(poses[m], expected[0], atol=2e-5)
        # The Cycles modifier stays, so the refined loop plays periodically.
        assert all(any(mod.type == "CYCLES" for mod in fc.modifiers)
                   for fc in h.id_fcurves(obj))


def test_figure2_refined_bodies_sit_at_the_refined_poses(fig2_blend):
    controls = figure2.control_poses()
    for rounds in FIG2_ROUNDS:
        expected = subdivide(controls, "cubic_bspline", rounds=rounds, group="SE3",
                             closed=True)
        coll = fig2_blend.collections[f"Refined, {rounds} rounds"]
        bodies = sorted((o for o in coll.objects if o.name.startswith("Refined pose")),
                        key=lambda o: o.name)
        assert len(bodies) == len(expected)  # every refined pose (at most MAX_GHOSTS of them)
        for obj, pose in zip(bodies, expected, strict=True):
            M = np.array(obj.matrix_basis)
            s = np.linalg.norm(M[:3, 0])
            assert 0.2 < s < 1.0  # drawn smaller than the control bodies
            np.testing.assert_allclose(M[:3, :3] / s, pose[:3, :3], atol=1e-5)
            np.testing.assert_allclose(M[:3, 3], pose[:3, 3], atol=1e-5)
    ctrl = [o for o in fig2_blend.collections["Control poses"].objects if o.type == "MESH"]
    assert len(ctrl) == len(controls)
    for obj, pose in zip(sorted(ctrl, key=lambda o: o.name), controls, strict=True):
        np.testing.assert_allclose(np.array(obj.matrix_basis), pose, atol=1e-5)


def test_compare_keys(out):
    bpy.ops.wm.open_mainfile(filepath=str(out / "compare.blend"))
    poses = compare.key_poses()
    frames = compare.key_frames(len(poses))
    scheme = get_scheme("four_point")
    for i, (title, _, group, _) in enumerate(compare.PANELS):
        offset = np.eye(4)
        offset[0, 3] = (i - (len(compare.PANELS) - 1) / 2) * compare.PANEL_GAP
        keyed = offset @ poses
        obj = bpy.data.objects[f"Aircraft ({title})"]
        if group is None:
            # Blender's own: the four keys as keyed, Bezier.
            co = [np.array([kp.co[0] for kp in fc.keyframe_points]) for fc in
                  h.id_fcurves(obj)]
            for c in co:
                np.testing.assert_allclose(c, frames)
            assert all(kp.interpolation == "BEZIER" for fc in h.id_fcurves(obj)
                       for kp in fc.keyframe_points)
            continue
        times, values = euler_curves(obj)
        m = (len(poses) - 1) * 2**COMPARE_ROUNDS + 1
        np.testing.assert_allclose(times, np.linspace(frames[0], frames[-1], m), atol=1e-4)
        if group == "SE3":
            expected = h.oracle(keyed, "four_point", COMPARE_ROUNDS)
        else:
            expected = subdivide(keyed, scheme, rounds=COMPARE_ROUNDS, group="SO3xR3")
        got = matrices(values)
        np.testing.assert_allclose(got, expected, atol=2e-5)
        # Interpolatory scheme: the keyed poses are kept.
        np.testing.assert_allclose(got[:: 2**COMPARE_ROUNDS], keyed, atol=2e-5)


def test_compare_se3_and_so3xr3_differ_between_keys():
    """The two groups give different motions between keys (the point of the picture)."""
    poses = compare.key_poses()
    scheme = get_scheme("four_point")
    a = subdivide(poses, scheme, rounds=COMPARE_ROUNDS, group="SE3")
    b = subdivide(poses, scheme, rounds=COMPARE_ROUNDS, group="SO3xR3")
    gap = np.linalg.norm(a[:, :3, 3] - b[:, :3, 3], axis=1)
    assert gap.max() > 0.5  # units; the bodies are about 2 units long
