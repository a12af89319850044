"""Draw docs/captures.png: a small capture (tests/blender/bvh_rig.py) imported with Blender's
BVH importer, fitted at the defaults and with Channels Alone; the capture and each fit drawn
over each other (side view of the chain at a few frames), and the error per bone in the
armature. Run: PYTHONPATH=. python docs/captures_figure.py"""

import pathlib
import sys
import tempfile
import time

sys.path.insert(0, str(pathlib.Path(__file__).parents[1] / "tests" / "blender"))

import bpy  # noqa: E402
import bvh_rig as rig  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from liesub_addon import api  # noqa: E402

FRAMES = range(1, 301)
path = rig.write_bvh(pathlib.Path(tempfile.mkdtemp()) / "walk.bvh", jitter=0.01)
runs = {}
for name, kw in (("Channels Alone", {"fit_channels_alone": True}), ("default", {})):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    arm = rig.import_bvh(path)
    before = rig.played(arm, FRAMES)
    start = time.perf_counter()
    report = api.fit(list(arm.pose.bones), **kw)
    seconds = time.perf_counter() - start
    after = rig.played(arm, FRAMES)
    dist, ang = rig.armature_errors(before, after)
    runs[name] = (before, after, dist * 1e3, ang, report, seconds)
    print(name, f"{seconds:.1f} s",
          [f"{d:.2f} mm {a:.2f} deg" for d, a in zip(dist * 1e3, ang, strict=True)])

labels = [r.label.split(": ")[-1] for r in runs["default"][4].items]
fig, axes = plt.subplots(1, 4, figsize=(16, 4.2),
                         gridspec_kw={"width_ratios": [1.0, 1.0, 1, 1]})
before, after_def = runs["default"][0], runs["default"][1]
after_alone = runs["Channels Alone"][1]
ax = axes[0]
for f in (40, 110, 180, 250):
    for data, style, lab in ((before, "k-", "capture"), (after_alone, "r--", "Channels Alone"),
                             (after_def, "b:", "held in the armature")):
        pts = np.concatenate((data[f, :, 0], data[f, -1:, 1]))   # heads, last tail
        ax.plot(pts[:, 1], pts[:, 2], style, lw=1.2, label=lab if f == 40 else None)
ax.set_aspect("equal")
ax.set_title("The capture and the fits (side view, 4 frames)")
ax.set_xlabel("y (m)")
ax.set_ylabel("z (m)")
ax.legend(fontsize=8)
ax = axes[1]     # the toe tip's distance from the capture, frame by frame
for data, style, lab in ((after_alone, "r-", "Channels Alone"),
                         (after_def, "b-", "held in the armature")):
    gap = np.linalg.norm(data[:, -1, :2] - before[:, -1, :2], axis=2).max(axis=1) * 1e3
    ax.plot(list(FRAMES), gap, style, lw=1, label=lab)
ax.axhline(runs["default"][4].items[-1].fit_tolerance_distance, color="k", ls="--", lw=1,
           label="tolerance used")
ax.set_title(f"{labels[-1]}: distance from the capture (mm)")
ax.set_xlabel("frame")
ax.legend(fontsize=8)
x = np.arange(len(labels))
for ax, k, unit, tol in ((axes[2], 2, "mm", [r.fit_tolerance_distance
                                             for r in runs["default"][4].items]),
                         (axes[3], 3, "degrees", [r.fit_tolerance_angle
                                                  for r in runs["default"][4].items])):
    ax.bar(x - 0.2, runs["Channels Alone"][k], 0.4, color="tab:red", label="Channels Alone")
    ax.bar(x + 0.2, runs["default"][k], 0.4, color="tab:blue", label="held in the armature")
    ax.step(np.append(x, x[-1] + 1) - 0.5, np.append(tol, tol[-1]), "k--", where="post",
            lw=1, label="tolerance used")
    ax.set_xticks(x, labels, rotation=30)
    ax.set_title(f"Worst error in the armature ({unit})")
    ax.legend(fontsize=8)
fig.tight_layout()
out = pathlib.Path(__file__).with_name("captures.png")
fig.savefig(out, dpi=110)
print("wrote", out)
