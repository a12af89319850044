"""Dense keys read without sorting (blender/read/key_times.py, ``union_times``): an item whose
curves all hold the same key times takes them as its key times; every other item's keys
are sorted. Both must give what the plain union gives (sorted, times within 1e-6 one
time), and a capture read either way must read the same, bit for bit."""

from __future__ import annotations

import helpers as h
import numpy as np
import pytest

from liesub_addon.blender.read import keys as read_module

pytestmark = pytest.mark.bpy

FRAMES = 1.0 + np.arange(120, dtype=np.float64)


def reference_union(curve_times):
    """The plain union: every key time of every curve, sorted, a time within 1e-6 of the
    one before it dropped."""
    t = np.sort(np.concatenate(curve_times))
    keep = np.ones(len(t), dtype=bool)
    keep[1:] = np.diff(t) > 1e-6
    return t[keep]


def _capture(rng, mode="ZYX"):
    """Three pose bones keyed on every frame (location and rotation), LINEAR."""
    arm = h.new_armature("Capture", ["Hips", "Spine", "Head"])
    rot = "rotation_quaternion" if mode == "QUATERNION" else "rotation_euler"
    for pb in arm.pose.bones:
        pb.rotation_mode = mode
        for path in ("location", rot):
            pb.keyframe_insert(path, frame=1)
    for fc in h.id_fcurves(arm):
        kp = fc.keyframe_points
        kp.clear()
        kp.add(len(FRAMES))
        co = np.empty((len(FRAMES), 2), dtype=np.float32)
        co[:, 0] = FRAMES
        co[:, 1] = (1.0 if fc.data_path.endswith("quaternion") and fc.array_index == 0
                    else 0.0) + 0.1 * np.cumsum(rng.normal(size=len(FRAMES)))
        kp.foreach_set("co", co.ravel())
        for k in kp:
            k.interpolation = "LINEAR"
        fc.update()
    return arm


def _sorted_only(monkeypatch):
    """Make every item take the sorted path (no item is simple)."""
    plain = read_module.union_times

    def union(*args):
        return plain(*args, shared=False)

    monkeypatch.setattr(read_module, "union_times", union)


@pytest.mark.parametrize("mode", ["ZYX", "QUATERNION"])
def test_capture_reads_the_same_without_sorting(clean_scene, monkeypatch, mode):
    rng = np.random.default_rng(31)
    arm = _capture(rng, mode)
    bones = list(arm.pose.bones)
    spy = []
    plain = read_module.union_times

    def watch(*args):
        out = plain(*args)
        spy.append(out[2].copy())
        return out

    monkeypatch.setattr(read_module, "union_times", watch)
    fast = read_module.read_items(bones)
    assert spy and spy[-1].all()                   # every bone took its curves' times
    monkeypatch.setattr(read_module, "union_times", plain)
    _sorted_only(monkeypatch)
    slow = read_module.read_items(bones)
    for a, b in zip(fast, slow, strict=True):
        np.testing.assert_array_equal(a.times, FRAMES)
        np.testing.assert_array_equal(a.times, b.times)
        np.testing.assert_array_equal(a.poses, b.poses)
        np.testing.assert_array_equal(a.scales, b.scales)
        np.testing.assert_array_equal(a.rotation_values, b.rotation_values)
        assert (a.segment_samples is None) == (b.segment_samples is None)
        # Read as what Blender plays at the keys.
        poses, _ = h.evaluated_poses(a.item, FRAMES[::17])
        np.testing.assert_allclose(a.poses[::17], poses, atol=1e-6)


def test_union_of_curves_with_shared_and_other_times(clean_scene):
    """Items of every kind in one read: curves with the same times (taken as they are), a
    curve with one more key, a curve with fewer keys, a curve whose keys are out of time
    order, keys 1e-7 apart (one time): each item's times are the plain union."""
    lens_of = [(5, 5, 5), (5, 6, 5), (5, 3, 5), (4, 4), (6, 6)]
    base = [1.0, 3.0, 4.5, 8.0, 10.0]
    curve_times = [
        [base, base, base],
        [base, sorted(base + [6.0]), base],
        [base, [1.0, 4.5, 10.0], base],
        [[1.0, 2.0, 3.0, 4.0], [1.0, 3.0, 2.0, 4.0]],        # out of order: sorted path
        [[1.0, 2.0, 2.0000001, 3.0, 4.0, 5.0]] * 2,          # within 1e-6: one time
    ]
    for lens, times in zip(lens_of, curve_times, strict=True):
        assert tuple(len(t) for t in times) == lens
    co = np.concatenate([np.column_stack([t, np.zeros(len(t))]) for ts in curve_times
                         for t in ts])
    lens = np.array([len(t) for ts in curve_times for t in ts], dtype=np.intp)
    per_source = np.array([len(ts) for ts in curve_times], dtype=np.intp)
    owner = np.repeat(np.repeat(np.arange(len(curve_times)), per_source), lens)
    good = np.ones(len(curve_times), dtype=bool)
    times, counts, simple, smallest = read_module.union_times(co, lens, per_source, owner,
                                                               good, len(curve_times))
    np.testing.assert_array_equal(simple, [True, False, False, False, False])
    for b, ts in enumerate(curve_times):
        want = reference_union([np.array(t) for t in ts])
        np.testing.assert_array_equal(times[b], want)
        assert counts[b] == len(want)
    # The smallest key step of each curve (keys more than KEY_GAP apart are exact).
    want_steps = [np.min(np.diff(t)) for ts in curve_times for t in ts]
    np.testing.assert_allclose(smallest, want_steps)
