"""F-curve values at and beyond the end keys (blender/curves.py): constant extrapolation
holds the end key's value, computed without Blender and bit for bit what FCurve.evaluate
gives; linear extrapolation and Cycles stay Blender's."""

from __future__ import annotations

import helpers as h
import numpy as np
import pytest

from liesub_addon.blender.read import curves as cv

pytestmark = pytest.mark.bpy


def make_curve(name, frames, values, interpolation):
    ob = h.new_object(name, "XYZ")
    for f, v in zip(frames, values, strict=True):
        ob.location[0] = v
        ob.keyframe_insert("location", index=0, frame=f)
    fc = h.fcurve(ob, "location", 0)
    for k in fc.keyframe_points:
        k.interpolation = interpolation
    return fc


@pytest.fixture
def scene():
    h.reset_scene()
    yield


@pytest.mark.parametrize("interpolation", ["BEZIER", "LINEAR", "CONSTANT"])
def test_constant_extrapolation_holds_the_end_keys(scene, interpolation):
    rng = np.random.default_rng(3)
    frames = np.array([1.0, 9.0, 17.5, 30.0])
    fc = make_curve("Ends", frames, rng.normal(size=4) * 7, interpolation)
    c = cv.read_curve(fc, 0)
    # The end keys exactly, frames beyond them, the end of an interval computed as
    # start + 1.0 * (end - start) (not always the end key in float64), inner frames.
    inner = np.linspace(1.0, 30.0, 59)
    times = np.concatenate([[1.0, 30.0, 1.0 + (30.0 - 1.0), 17.5 + (30.0 - 17.5)],
                            np.linspace(-40.0, 1.0, 17), np.linspace(30.0, 90.0, 17), inner])
    values, done = cv.numpy_values([c], np.zeros(len(times), dtype=np.intp), times)
    assert done[:38].all()
    want = np.array([fc.evaluate(t) for t in times.tolist()])
    np.testing.assert_array_equal(values[:38], want[:38])
    ends = (times <= 1.0) | (times >= 30.0)
    np.testing.assert_array_equal(values[ends & done], np.where(times <= 1.0, c.co[0, 1],
                                                                c.co[-1, 1])[ends & done])
    np.testing.assert_array_equal(cv.sample_values([c], np.zeros(len(times), dtype=np.intp),
                                                   times)[~done], want[~done])


@pytest.mark.parametrize("how", ["linear", "cycles"])
def test_other_extrapolation_at_the_ends_is_blenders(scene, how):
    fc = make_curve("Ends", [1.0, 9.0, 17.0], [0.0, 5.0, 2.0], "BEZIER")
    if how == "linear":
        fc.extrapolation = "LINEAR"
    else:
        fc.modifiers.new("CYCLES")
    c = cv.read_curve(fc, 0)
    times = np.array([-3.0, 1.0, 5.0, 17.0, 25.0])
    _, done = cv.numpy_values([c], np.zeros(len(times), dtype=np.intp), times)
    np.testing.assert_array_equal(done, [False, False, True, False, False])
    want = np.array([fc.evaluate(t) for t in times.tolist()])
    np.testing.assert_array_equal(cv.sample_values([c], np.zeros(5, dtype=np.intp), times),
                                  want)
