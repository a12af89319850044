"""F-curve values in numpy (blender/curves.py: sample_values, numpy_values) against
Blender's own ``FCurve.evaluate``.

Blender evaluates in float32; the numpy evaluation redoes its operations in float32 (the
handle correction, the cubic root search in float64, the value cubic), so the bound asked
here is float32 rounding: a relative difference of 1e-6 of max(1, |value|). (On bpy 4.2,
4.4 and 5.0 the values were found bit for bit equal; the bound leaves room for a libm whose
exp, log, acos or cos round differently in the last bit.)
"""

from __future__ import annotations

import helpers as h
import numpy as np
import pytest

from liesub_addon.blender.read import curves as cv

pytestmark = pytest.mark.bpy

REL = 1e-6
HANDLES = ("AUTO_CLAMPED", "AUTO", "VECTOR", "ALIGNED", "FREE")


@pytest.fixture
def curve_kit(clean_scene):
    """make(frames, values, interpolation(s), handle types, handles=None) -> Curve of a
    fresh F-curve (location x of a new empty)."""
    made = []

    def make(frames, values, interpolation="BEZIER", handle_types="AUTO_CLAMPED",
             handles=None, easing=None):
        ob = h.new_object(f"Curve{len(made)}", "XYZ", scene=clean_scene)
        ob.keyframe_insert("location", index=0, frame=1)
        fc = h.fcurve(ob, "location", 0)
        kp = fc.keyframe_points
        kp.clear()
        kp.add(len(frames))
        k = len(frames)
        ipo = [interpolation] * k if isinstance(interpolation, str) else interpolation
        types = [handle_types] * k if isinstance(handle_types, str) else handle_types
        for i, kf in enumerate(kp):
            kf.co = (frames[i], values[i])
            kf.interpolation = ipo[i]
            kf.handle_left_type = kf.handle_right_type = types[i]
            if easing is not None:
                kf.easing = easing
        fc.update()
        if handles is not None:          # free handles set after the automatic ones
            for i, kf in enumerate(kp):
                if handles[i] is not None:
                    kf.handle_left_type = kf.handle_right_type = "FREE"
                    kf.handle_left, kf.handle_right = handles[i]
        c = cv.read_curve(fc, 0)
        made.append(c)
        return c

    return make


def blender_values(c, times):
    return np.array([c.fcurve.evaluate(t) for t in np.asarray(times).tolist()])


def inner_times(rng, c, n=300):
    """Random frames inside the key range, every key, and frames just beside the keys
    (within and beyond Blender's 0.0001 key threshold)."""
    kt = c.co[:, 0]
    t = np.concatenate([rng.uniform(kt[0], kt[-1], n), kt, kt + 5e-5, kt - 5e-5,
                        kt + 3e-4, kt - 3e-4])
    return np.sort(t[(t > kt[0]) & (t < kt[-1])])


def assert_matches(c, times):
    """numpy_values did every frame, and within float32 rounding of FCurve.evaluate."""
    values, done = cv.numpy_values([c], np.zeros(len(times), dtype=np.intp), times)
    assert done.all(), f"{(~done).sum()} of {len(times)} frames left to Blender"
    want = blender_values(c, times)
    err = np.abs(values - want) / np.maximum(1.0, np.abs(want))
    assert err.max() <= REL, (err.max(), times[err.argmax()])
    return err.max()


def random_curve(curve_kit, rng, spins=False):
    k = int(rng.integers(2, 10))
    gaps = rng.choice([0.02, 0.3, 1.0, 4.0, 12.0, 60.0], size=k - 1)
    frames = 1.0 + np.concatenate([[0.0], np.cumsum(gaps * rng.uniform(0.7, 1.3, k - 1))])
    scale = rng.choice([0.01, 1.0, 100.0, 1e4])
    values = rng.normal(size=k) * scale
    if spins:                       # several whole turns between keys
        values += np.cumsum(2 * np.pi * rng.integers(1, 30, size=k))
    types = rng.choice(HANDLES, size=k).tolist()
    return curve_kit(frames, values, "BEZIER", types)


def test_random_bezier_curves_match_blender(curve_kit):
    rng = np.random.default_rng(11)
    for i in range(40):
        c = random_curve(curve_kit, rng, spins=i % 2 == 1)
        assert_matches(c, inner_times(rng, c))


def test_overshooting_and_free_handles_match_blender(curve_kit):
    """Handles longer than their segment (Blender shortens them), handles past the other
    key, handles on the wrong side of their key, flat handles, keys 0.02 frames apart."""
    rng = np.random.default_rng(12)
    for _ in range(30):
        k = int(rng.integers(2, 8))
        frames = 1.0 + np.concatenate([[0.0], np.cumsum(rng.choice([0.02, 1.0, 5.0, 20.0],
                                                                   size=k - 1))])
        values = rng.normal(size=k) * 10
        handles = []
        for f, v in zip(frames, values, strict=True):
            if rng.random() < 0.2:
                handles.append(None)
                continue
            reach = rng.choice([0.0, 0.3, 3.0, 40.0], size=2) * rng.uniform(0.5, 1.5, 2)
            side = np.where(rng.random(2) < 0.15, -1.0, 1.0)      # sometimes the wrong side
            lift = rng.normal(size=2) * rng.choice([0.0, 1.0, 100.0])
            handles.append(((f - side[0] * reach[0], v + lift[0]),
                            (f + side[1] * reach[1], v + lift[1])))
        c = curve_kit(frames, values, "BEZIER", "FREE", handles=handles)
        # The rare frame whose cubic Blender finds no root for is Blender's (it returns 0).
        times = inner_times(rng, c)
        values_np, done = cv.numpy_values([c], np.zeros(len(times), dtype=np.intp), times)
        assert done.mean() > 0.99
        want = blender_values(c, times)
        err = np.abs(values_np - want)[done] / np.maximum(1.0, np.abs(want[done]))
        assert err.max() <= REL
        np.testing.assert_array_equal(cv.sample_values([c], np.zeros(len(times), int),
                                                       times)[~done], want[~done])


def test_linear_constant_and_mixed_segments_match_blender(curve_kit):
    rng = np.random.default_rng(13)
    for _ in range(20):
        k = int(rng.integers(2, 10))
        frames = 1.0 + np.cumsum(rng.uniform(0.05, 20.0, k))
        values = rng.normal(size=k) * rng.choice([1.0, 1e3]) + np.cumsum(
            2 * np.pi * rng.integers(0, 10, size=k))
        ipo = rng.choice(["LINEAR", "CONSTANT", "BEZIER"], size=k).tolist()
        c = curve_kit(frames, values, ipo, rng.choice(HANDLES, size=k).tolist())
        assert_matches(c, inner_times(rng, c))


def test_blender_default_keys_with_spins(curve_kit):
    """The keys a user inserts (auto-clamped Bezier), z turning by 3 whole turns a key."""
    frames = 1.0 + 8.0 * np.arange(8)
    values = 0.3 * np.sin(np.arange(8)) + 6 * np.pi * np.arange(8)
    c = curve_kit(frames, values)
    times = np.linspace(frames[0], frames[-1], 2001)[1:-1]
    assert_matches(c, times)


@pytest.mark.parametrize("easing_type", ["SINE", "BACK", "ELASTIC", "BOUNCE", "EXPO"])
def test_easing_segments_are_left_to_blender(curve_kit, easing_type):
    """An easing segment is evaluated by FCurve.evaluate (exactly its values); the Bezier
    and linear segments of the same curve stay in numpy."""
    frames = [1.0, 11.0, 21.0, 31.0]
    c = curve_kit(frames, [0.0, 10.0, -5.0, 20.0], ["BEZIER", easing_type, "LINEAR",
                                                     "BEZIER"], easing="EASE_IN_OUT")
    times = np.linspace(1.0, 31.0, 601)[1:-1]
    values, done = cv.numpy_values([c], np.zeros(len(times), dtype=np.intp), times)
    eased = (times > 11.0 + 1e-4) & (times < 21.0 - 1e-4)
    assert not done[eased].any()
    assert done[~eased & (np.abs(times - 11.0) > 1e-4) & (np.abs(times - 21.0) > 1e-4)].all()
    want = blender_values(c, times)
    got = cv.sample_values([c], np.zeros(len(times), dtype=np.intp), times)
    np.testing.assert_array_equal(got[eased], want[eased])
    err = np.abs(got - want) / np.maximum(1.0, np.abs(want))
    assert err.max() <= REL


def test_modifiers_and_extrapolation_are_left_to_blender(curve_kit):
    """A value-changing modifier: the curve is Blender's, evaluated with the modifier muted
    (the flag restored); frames at and beyond the end keys (extrapolation, Cycles) are
    Blender's too."""
    frames = [1.0, 9.0, 17.0]
    c = curve_kit(frames, [0.0, 5.0, 2.0])
    noise = c.fcurve.modifiers.new("NOISE")
    c = cv.read_curve(c.fcurve, 0)
    times = np.linspace(-5.0, 25.0, 121)
    _, done = cv.numpy_values([c], np.zeros(len(times), dtype=np.intp), times)
    assert not done.any()
    noise.mute = True
    want = blender_values(c, times)
    noise.mute = False
    got = cv.sample_values([c], np.zeros(len(times), dtype=np.intp), times)
    np.testing.assert_array_equal(got, want)
    assert not noise.mute

    c.fcurve.modifiers.remove(noise)
    c.fcurve.modifiers.new("CYCLES")
    c.fcurve.extrapolation = "LINEAR"
    c = cv.read_curve(c.fcurve, 0)
    assert c.cycles
    _, done = cv.numpy_values([c], np.zeros(len(times), dtype=np.intp), times)
    np.testing.assert_array_equal(done, (times > 1.0) & (times < 17.0))
    want = blender_values(c, times)
    got = cv.sample_values([c], np.zeros(len(times), dtype=np.intp), times)
    np.testing.assert_array_equal(got[~done], want[~done])
    err = np.abs(got - want) / np.maximum(1.0, np.abs(want))
    assert err.max() <= REL


def test_many_curves_at_once_with_segment_hints(curve_kit):
    """Frames of several curves in one call, the segment given for some (as the spin
    sampling gives it for curves keyed at the item's times) and searched for the others."""
    rng = np.random.default_rng(14)
    cs = [random_curve(curve_kit, rng, spins=True) for _ in range(6)]
    which, times, seg = [], [], []
    for i, c in enumerate(cs):
        t = inner_times(rng, c, 100)
        which.append(np.full(len(t), i))
        times.append(t)
        s = np.searchsorted(c.co[:, 0], t.astype(np.float32)) - 1
        seg.append(s if i % 2 else np.full(len(t), -1))
    which, times, seg = map(np.concatenate, (which, times, seg))
    order = rng.permutation(len(times))
    which, times, seg = which[order], times[order], seg[order]
    got = cv.sample_values(cs, which, times, seg)
    want = np.array([cs[w].fcurve.evaluate(t) for w, t in zip(which.tolist(), times.tolist(),
                                                              strict=True)])
    err = np.abs(got - want) / np.maximum(1.0, np.abs(want))
    assert err.max() <= REL


#: Every interpolation a key can have: numpy evaluates the first three, Blender the easings.
NUMPY_IPO = ("CONSTANT", "LINEAR", "BEZIER")
EASINGS = ("SINE", "QUAD", "CUBIC", "QUART", "QUINT", "EXPO", "CIRC", "BACK", "BOUNCE",
           "ELASTIC")


def test_every_interpolation_and_handle_type_at_random(curve_kit):
    """Seeded random curves whose keys take every interpolation and every handle type (and
    every easing mode), frames all over their key range: numpy evaluates every frame of a
    CONSTANT, LINEAR or BEZIER segment, within float32 rounding of FCurve.evaluate; every
    frame strictly inside an easing segment is left to Blender (reported not done) and
    then is exactly Blender's value."""
    rng = np.random.default_rng(21)
    kinds = NUMPY_IPO * 4 + EASINGS           # numpy's three more often
    seen = set()
    for _ in range(40):
        k = int(rng.integers(3, 12))
        frames = 1.0 + np.concatenate([[0.0], np.cumsum(rng.choice([0.05, 1.0, 6.0, 30.0],
                                                                   size=k - 1))])
        values = rng.normal(size=k) * rng.choice([0.1, 10.0, 1e3])
        ipo = rng.choice(kinds, size=k).tolist()
        handles = rng.choice(HANDLES, size=k).tolist()
        easing = str(rng.choice(["AUTO", "EASE_IN", "EASE_OUT", "EASE_IN_OUT"]))
        c = curve_kit(frames, values, ipo, handles, easing=easing)
        seen.update((i, hnd) for i, hnd in zip(ipo[:-1], handles[:-1], strict=True))
        times = inner_times(rng, c)
        values_np, done = cv.numpy_values([c], np.zeros(len(times), dtype=np.intp), times)
        seg = np.searchsorted(frames, times.astype(np.float32), side="right") - 1
        eased = np.isin(np.array(ipo)[np.clip(seg, 0, k - 1)], EASINGS)
        near = np.min(np.abs(times[:, None] - frames[None, :]), axis=1) <= 1e-4
        assert done[~eased].all()                  # numpy's segments: every frame
        assert not done[eased & ~near].any()       # easing segments: Blender's
        want = blender_values(c, times)
        err = np.abs(values_np - want)[done] / np.maximum(1.0, np.abs(want[done]))
        assert err.max() <= REL, (err.max(), times[done][err.argmax()])
        got = cv.sample_values([c], np.zeros(len(times), dtype=np.intp), times)
        np.testing.assert_array_equal(got[~done], want[~done])
    # Every numpy interpolation met every handle type.
    assert {(i, hnd) for i in NUMPY_IPO for hnd in HANDLES} <= seen


@pytest.mark.parametrize("extrapolation", ["CONSTANT", "LINEAR"])
@pytest.mark.parametrize("cycles", [None, "REPEAT", "REPEAT_OFFSET", "MIRROR"])
def test_extrapolation_and_cycles_at_and_beyond_the_end_keys(curve_kit, extrapolation,
                                                            cycles):
    """Frames before, at and after the end keys, with constant or linear extrapolation and
    a Cycles modifier of each mode: numpy evaluates inside the key range (a Cycles modifier
    changes no frame there) and holds the end keys' values beyond them only with constant
    extrapolation and no Cycles; everything else is FCurve.evaluate's, and the values are
    Blender's everywhere."""
    rng = np.random.default_rng(22)
    frames = [1.0, 7.0, 12.0, 20.0]
    c = curve_kit(frames, rng.normal(size=4) * 5, ["BEZIER", "LINEAR", "BEZIER", "BEZIER"],
                  ["AUTO_CLAMPED", "VECTOR", "ALIGNED", "AUTO"])
    c.fcurve.extrapolation = extrapolation
    if cycles is not None:
        mod = c.fcurve.modifiers.new("CYCLES")
        mod.mode_before = mod.mode_after = cycles
    c = cv.read_curve(c.fcurve, 0)
    times = np.concatenate([np.linspace(-40.0, 60.0, 401), frames])
    values, done = cv.numpy_values([c], np.zeros(len(times), dtype=np.intp), times)
    inside = (times > frames[0]) & (times < frames[-1])
    assert done[inside].all()
    held = extrapolation == "CONSTANT" and cycles is None
    assert done[~inside].all() == held and done[~inside].any() == held
    want = blender_values(c, times)
    got = cv.sample_values([c], np.zeros(len(times), dtype=np.intp), times)
    np.testing.assert_array_equal(got[~done], want[~done])
    err = np.abs(got - want) / np.maximum(1.0, np.abs(want))
    assert err.max() <= REL
    if held:                                       # the end keys' values, as stored
        np.testing.assert_array_equal(got[times <= frames[0]], c.co[0, 1])
        np.testing.assert_array_equal(got[times >= frames[-1]], c.co[-1, 1])
