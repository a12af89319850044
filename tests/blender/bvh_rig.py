"""A small capture written as BVH (a chain of joints with smooth motion and a little
jitter), and what Blender plays of an armature: the test material of the rig fits."""

from __future__ import annotations

import bpy
import numpy as np

#: The chain: (joint, offset from its parent in centimetres). The hips carry a travel.
CHAIN = (("Hips", (0.0, 0.0, 0.0)), ("UpLeg", (9.0, -6.0, 0.0)), ("Leg", (0.0, -42.0, 0.0)),
         ("Foot", (0.0, -40.0, 0.0)), ("Toe", (0.0, -6.0, 12.0)), ("ToeTip", (0.0, 0.0, 6.0)))


def write_bvh(path, n=300, fps=120, jitter=0.05, seed=1, bones=CHAIN, missing=None):
    """A BVH capture of the joints ``bones`` (a chain, the first the root with position
    channels), ``n`` frames at ``fps``: a walk-like swing of every joint plus Gaussian
    jitter of ``jitter`` degrees (and centimetres on the hips' position). ``missing``:
    frames whose values are written as ``nan``. Returns the path."""
    rng = np.random.default_rng(seed)
    lines = ["HIERARCHY"]
    depth = 0
    for k, (name, off) in enumerate(bones):
        pad = "  " * depth
        lines += [f"{pad}{'ROOT' if k == 0 else 'JOINT'} {name}", f"{pad}{{",
                  f"{pad}  OFFSET {off[0]:.4f} {off[1]:.4f} {off[2]:.4f}"]
        lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation "
                     "Yrotation" if k == 0 else f"{pad}  CHANNELS 3 Zrotation Xrotation "
                     "Yrotation")
        depth += 1
    pad = "  " * depth
    lines += [f"{pad}End Site", f"{pad}{{", f"{pad}  OFFSET 0 -5 0", f"{pad}}}"]
    for d in range(depth - 1, -1, -1):
        lines.append("  " * d + "}")
    lines += ["MOTION", f"Frames: {n}", f"Frame Time: {1 / fps:.6f}"]
    t = np.arange(n) / fps
    w = 2 * np.pi * t           # one stride a second
    cols = [20 * t, 95 + 2 * np.sin(2 * w), 3 * np.sin(w)]
    cols += [4 * np.sin(w), 3 * np.cos(w), 10 * np.sin(w)]
    for k in range(1, len(bones)):
        amp = 25.0 / k
        cols += [5 * np.sin(w + k), amp * np.sin(w + 0.7 * k) + 10, 4 * np.cos(2 * w + k)]
    values = np.stack(cols, axis=1)
    values += jitter * rng.standard_normal(values.shape)
    text = [" ".join(f"{v:.5f}" for v in row) for row in values]
    for f in missing or ():
        text[f] = " ".join(["nan"] * values.shape[1])
    lines += text
    path.write_text("\n".join(lines) + "\n")
    return path


def import_bvh(path, scene=None):
    """Blender's own BVH import (the io_anim_bvh add-on, enabled if needed) at 0.01 (cm to
    m), its other options at their defaults; returns the armature object."""
    import addon_utils

    addon_utils.enable("io_anim_bvh", default_set=False)
    assert bpy.ops.import_anim.bvh(filepath=str(path), global_scale=0.01) == {"FINISHED"}
    scene = scene or bpy.context.scene
    return next(ob for ob in scene.objects if ob.type == "ARMATURE")


def played(arm, frames, scene=None):
    """What Blender plays of every bone at ``frames``: ``(frames, bones, 3, 4)`` world
    points, per bone its head, tail and orientation axes: ``[head, tail, x, z]`` rows of
    (frames, bones, 4, 3)."""
    scene = scene or bpy.context.scene
    out = []
    for f in frames:
        scene.frame_set(int(f))
        W = np.array(arm.matrix_world, dtype=np.float64)
        row = []
        for pb in arm.pose.bones:
            M = W @ np.array(pb.matrix, dtype=np.float64)
            tail = M @ np.array([0.0, pb.bone.length, 0.0, 1.0])
            row.append(np.concatenate((M[:3, :4].T[[3]], tail[None, :3], M[:3, :3].T)))
        out.append(row)
    return np.array(out)        # (frames, bones, 5, 3): head, tail, x, y, z axes


def armature_errors(before, after):
    """Per bone: the worst distance (metres) of its head and tail, and the worst angle
    (degrees) between its orientations, over the frames."""
    dist = np.linalg.norm(after[:, :, :2] - before[:, :, :2], axis=3).max(axis=(0, 2))
    Ra, Rb = after[:, :, 2:], before[:, :, 2:]            # rows: the axes
    R = np.einsum("fbki,fbkj->fbij", Ra, Rb)              # Ra^-1 Rb (columns: the axes)
    skew = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                     R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    # atan2 of sine and cosine: accurate for small angles (arccos of single precision is not)
    ang = np.degrees(np.arctan2(np.linalg.norm(skew, axis=-1) / 2,
                                (np.trace(R, axis1=-2, axis2=-1) - 1) / 2)).max(axis=0)
    return dist, ang
