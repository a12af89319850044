"""The samples of the played motion (rotation_path KEYED) against a slow reference: every
sample of every round evaluated by FCurve.evaluate, one frame at a time, each item on its
own (blender/spins.py samples all items of a batch at once, tables the F-curves once,
evaluates in numpy and, when a round doubles the samples, evaluates only the new ones).

The samples, the refined keys and the keys the operator writes must be bit for bit those of
the reference: Euler spins of several whole turns between keys (the rounds double m; one
item reaches the largest m, where the last round is not a doubling), quaternion keys with
sign flips (the long way played), an easing key and a dragged handle.
"""

from __future__ import annotations

import math

import bpy
import helpers as h
import numpy as np
import pytest
from mathutils import Euler

from liesub_addon.blender.items import ChannelError
from liesub_addon.blender.read import curves as cv
from liesub_addon.blender.read import keys as read_module
from liesub_addon.blender.refine import plan as refine
from liesub_addon.core import conversions as conv

pytestmark = pytest.mark.bpy

FRAMES = [1.0, 9.0, 17.0, 25.0, 33.0, 41.0, 49.0]
SAFE = 0.9 * math.pi            # intervals that may turn this far are sampled
STEP = math.pi / 4              # the largest rotation between consecutive samples
FIRST_M, MAX_M = 16, 1025


def _walk(rng, n, scale):
    return np.cumsum(rng.normal(scale=scale, size=(n, 3)), axis=0)


def build(prefix, seed=7):
    """Keyed empties (Blender's default Bezier keys); the same seed gives the same keys."""
    rng = np.random.default_rng(seed)
    objs = []
    specs = ([("XYZ", 3)] * 6 + [("ZXY", 2)] * 2 + [("XYZ", 70)] + [("QUATERNION", 0)] * 5
             + [("XYZ", 1)])
    for i, (mode, turns) in enumerate(specs):
        ob = h.new_object(f"{prefix}{i:02d}", mode)
        n = len(FRAMES)
        loc = _walk(rng, n, 1.0)
        rot = _walk(rng, n, 0.3)
        scl = np.exp(_walk(rng, n, 0.1))
        if mode == "QUATERNION":
            q = np.array([tuple(Euler(v, "XYZ").to_quaternion()) for v in rot.tolist()])
            for k in range(1, n):
                if np.dot(q[k], q[k - 1]) < 0:
                    q[k] = -q[k]
            q[1::2] *= -1.0                       # sign flips: played the long way
            rot = q
        else:
            rot[:, 2] += 2 * math.pi * turns * np.arange(n)
        h.insert_keys(ob, FRAMES, location=[tuple(v) for v in loc],
                      rotation=[tuple(v) for v in rot], scale=[tuple(v) for v in scl])
        objs.append(ob)
    # Curves keyed at other frames than the item's others (segments searched, the frame
    # geometry of other curves): an extra location key, a scale key removed.
    objs[2].location[0] += 0.5
    objs[2].keyframe_insert("location", index=0, frame=13.0)
    kp = h.item_fcurve(objs[3], "scale", 1).keyframe_points
    kp.remove(kp[3])
    last = objs[-1]                               # an easing key and a dragged handle
    kp = h.item_fcurve(last, "rotation_euler", 0).keyframe_points
    kp[2].interpolation = "SINE"
    kp = h.item_fcurve(last, "rotation_euler", 1).keyframe_points
    kp[3].handle_right_type = "FREE"
    kp[3].handle_right = (kp[3].co[0] + 3.0, kp[3].co[1] + 6.0)
    kp = h.item_fcurve(last, "location", 1).keyframe_points
    kp[4].interpolation = "LINEAR"
    kp[1].interpolation = "CONSTANT"
    return objs


def _start(bound):
    big = bound[(bound >= SAFE) & np.isfinite(bound)]
    if not big.size:
        return FIRST_M
    return int(np.clip(np.ceil(big.max() / STEP) + 1, FIRST_M, MAX_M))


def _angles(a, b):
    c = (np.einsum("...ij,...ij->...", a, b) - 1.0) / 2.0
    return np.arccos(np.clip(c, -1.0, 1.0))


def slow_samples(items, mode):
    """The reference of ``spin_samples`` (same arguments): each item on its own, every
    round's samples all evaluated by FCurve.evaluate (no modifiers here to mute)."""
    out = []
    for label, curve_of_col, static_values, times, poses, closed_extra, bound in items:
        need = np.any(bound >= SAFE) or (
            closed_extra and _angles(poses[-1, :3, :3], poses[0, :3, :3]) >= SAFE)
        if not need:
            out.append(None)
            continue
        k = len(times) - 1
        m = _start(bound)
        while True:
            s = np.linspace(0.0, 1.0, m)
            t = (times[:-1, None] + s[None, :] * (times[1:] - times[:-1])[:, None]).ravel()
            values = np.empty((len(t), len(curve_of_col)))
            for col, c in enumerate(curve_of_col):
                assert c is None or not c.modifiers
                values[:, col] = (static_values[col] if c is None
                                  else [c.fcurve.evaluate(x) for x in t.tolist()])
            if not np.isfinite(values).all():
                out.append(ChannelError(label, "not finite", "not_finite"))
                break
            nr = conv.rotation_size(mode)
            rigid = conv.compose_rigid(values[:, :3],
                                       conv.rotation_to_matrix(values[:, 3:3 + nr], mode))
            rigid = rigid.reshape(k, m, 4, 4)
            with np.errstate(invalid="ignore"):
                big = _angles(rigid[:, :-1, :3, :3], rigid[:, 1:, :3, :3]).max()
            if m < MAX_M and big > STEP:
                m = min(2 * m - 1, MAX_M)
                continue
            rigid[:, 0] = poses[:-1]
            rigid[:, -1] = poses[1:]
            assert not closed_extra                # no cyclic item in these scenes
            out.append(rigid)
            break
    return out


@pytest.fixture
def scene():
    h.ensure_registered()
    h.reset_scene()
    yield


def test_keyed_samples_are_those_of_fcurve_evaluate(scene, monkeypatch):
    objs = build("Spin")
    seen = []
    fast = read_module.spin_samples

    def spy(items, mode):
        got = fast(items, mode)
        seen.append((items, mode, got))
        return got

    monkeypatch.setattr(read_module, "spin_samples", spy)
    keys = read_module.read_items(objs, rotation_path="KEYED")
    assert all(isinstance(k, read_module.ItemKeys) for k in keys)
    assert sorted(mode for _, mode, _ in seen) == ["QUATERNION", "XYZ", "ZXY"]  # batches
    ms = set()
    for items, mode, got in seen:
        want = slow_samples(items, mode)
        for item, a, b in zip(items, got, want, strict=True):
            assert b is not None, item[0]            # every item here is a spin
            np.testing.assert_array_equal(a, b, err_msg=item[0])
            ms.add((_start(item[6]), a.shape[1]))
    # Doubling rounds (m -> 2 m - 1) and an item whose last round is not one (m = 1025).
    assert any(m == 2 * m0 - 1 for m0, m in ms)
    assert any(m == MAX_M and (MAX_M + 1) // 2 < m0 < MAX_M for m0, m in ms), ms
    by_label = {k.label: k for k in keys}
    for items, _, got in seen:
        for item, a in zip(items, got, strict=True):
            assert by_label[item[0]].segment_samples is a


def test_keyed_refined_and_written_keys_are_those_of_the_slow_path(scene, monkeypatch):
    fast_objs = build("Fast")
    slow_objs = build("Slow")
    options = refine.Options(scheme="CUBIC_BSPLINE", rounds=3, rotation_path="KEYED")
    fast_plans, _ = refine.plan_items(fast_objs, options)
    with monkeypatch.context() as patch:
        patch.setattr(read_module, "spin_samples", slow_samples)
        slow_plans, _ = refine.plan_items(slow_objs, options)
    assert len(fast_plans) == len(slow_plans) == len(fast_objs)
    for a, b in zip(fast_plans, slow_plans, strict=True):
        assert a.keys.segment_samples is not None
        for name in ("times", "poses", "scales"):
            np.testing.assert_array_equal(getattr(a.refined, name), getattr(b.refined, name),
                                          err_msg=a.keys.label)
    # The operator writes them: the same keys on every F-curve.
    for objs, patched in ((fast_objs, False), (slow_objs, True)):
        h.select_objects(objs)
        with monkeypatch.context() as patch:
            if patched:
                patch.setattr(read_module, "spin_samples", slow_samples)
            result = bpy.ops.anim.liesub_subdivide(scheme="CUBIC_BSPLINE", rounds=3,
                                                   rotation_path="KEYED",
                                                   keep_original=False)
        assert result == {"FINISHED"}
    for a, b in zip(fast_objs, slow_objs, strict=True):
        ca, cb = h.curves(a), h.curves(b)
        assert [(fc.data_path, fc.array_index) for fc in ca] == \
            [(fc.data_path, fc.array_index) for fc in cb]
        for fa, fb in zip(ca, cb, strict=True):
            assert len(fa.keyframe_points) > len(FRAMES)
            np.testing.assert_array_equal(h.key_coords(fa), h.key_coords(fb),
                                          err_msg=f"{a.name} {fa.data_path}")


def _curve(ob, path, index, values, frames=(1.0, 26.0, 51.0), interpolation="BEZIER"):
    for f, v in zip(frames, values, strict=True):
        getattr(ob, path)[index] = v
        ob.keyframe_insert(path, index=index, frame=f)
    fc = h.item_fcurve(ob, path, index)
    for k in fc.keyframe_points:
        k.interpolation = interpolation
    return fc


def test_finite_everywhere_holds_where_proven(scene):
    """Sampler.finite_everywhere: proven only where FCurve.evaluate is finite at every frame
    (checked densely here, inside and outside the key range), and proven for plain keys."""
    ob = h.new_object("Curves")
    cases = {}                      # name: (F-curve, proven expected)
    cases["bezier"] = (_curve(ob, "location", 0, [0.0, 5.0, -2.0]), True)
    cases["linear"] = (_curve(ob, "location", 1, [1.0, 1e30, 3.0],
                              interpolation="LINEAR"), True)
    cases["constant"] = (_curve(ob, "location", 2, [1.0, 1e30, -1e30],
                                interpolation="CONSTANT"), True)
    # The change times the time into a LINEAR segment overflows float32 (inf mid-way).
    cases["linear overflow"] = (_curve(ob, "scale", 0, [-1e38, 1e38, 0.0],
                                       interpolation="LINEAR"), False)
    # The value cubic's coefficients overflow (NaN between the keys).
    cases["bezier overflow"] = (_curve(ob, "scale", 1, [-1e38, 1e38, 0.0]), False)
    fc = _curve(ob, "scale", 2, [1.0, 2.0, 1.5])
    fc.keyframe_points[1].interpolation = "SINE"
    cases["easing"] = (fc, False)
    fc = _curve(ob, "rotation_euler", 0, [0.0, 1.0, 2.0])
    fc.extrapolation = "LINEAR"
    cases["linear extrapolation"] = (fc, False)
    fc = _curve(ob, "rotation_euler", 1, [0.0, 1.0, 2.0])
    fc.modifiers.new("CYCLES")
    cases["cycles"] = (fc, False)
    fc = _curve(ob, "rotation_euler", 2, [0.0, 1.0, 2.0])
    fc.modifiers.new("NOISE")
    cases["noise"] = (fc, False)
    curves = [cv.read_curve(fc, 0) for fc, _ in cases.values()]
    proven = cv.Sampler(curves).finite_everywhere()
    frames = np.linspace(-20.0, 80.0, 4001)
    for (name, (fc, want)), got in zip(cases.items(), proven.tolist(), strict=True):
        assert got == want, name
        if got:
            values = np.array([fc.evaluate(f) for f in frames.tolist()])
            assert cv.finite(values).all(), name
    for name in ("linear overflow", "bezier overflow"):
        fc = cases[name][0]
        assert not cv.finite(np.array([fc.evaluate(f) for f in frames.tolist()])).all()


def test_a_spin_whose_scale_is_not_finite_between_keys_is_an_error(scene, monkeypatch):
    """Scale curves proven finite are not sampled; one that is not (its values overflow
    between the keys) still makes the spin's item an error, as the reference finds."""
    objs = build("Spin")[:2]
    _curve(objs[1], "scale", 2, [1e38, 1e38, 1e38], frames=(1.0, 25.0, 49.0),
           interpolation="LINEAR")
    fast = read_module.spin_samples
    reference = []

    def spy(items, mode):
        reference.extend(slow_samples(items, mode))
        return fast(items, mode)

    monkeypatch.setattr(read_module, "spin_samples", spy)
    got = read_module.read_items(objs, rotation_path="KEYED")
    assert isinstance(reference[0], np.ndarray) and isinstance(reference[1], ChannelError)
    assert isinstance(got[0], read_module.ItemKeys)
    assert isinstance(got[1], ChannelError) and got[1].reason == "not_finite"
    assert "not finite between two keys" in got[1].message
