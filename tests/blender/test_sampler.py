"""curves.Sampler with lead frames: frames of curves keyed at the same frames may take the
Bezier parameter of a lead frame; the values are bit for bit those without leads (and
FCurve.evaluate's within float32 rounding), whatever the leads say, and the parameter is
searched fewer times where the frame geometry is the same."""

from __future__ import annotations

import helpers as h
import numpy as np
import pytest

from liesub_addon.blender.read import curves as cv
from liesub_addon.blender.read import segments

pytestmark = pytest.mark.bpy

FRAMES = [1.0, 7.0, 15.0, 22.0, 40.0]


@pytest.fixture
def scene():
    h.reset_scene()
    yield


def keyed_curves(rng):
    """Curves of one empty keyed at the same frames: automatic handles (the same handle
    frames), one with a dragged free handle, one LINEAR, some with other frames, one with
    a modifier."""
    ob = h.new_object("Keys")
    for f in FRAMES:
        ob.location = rng.normal(size=3) * 5
        ob.rotation_euler = rng.normal(size=3) * 3
        ob.keyframe_insert("location", frame=f)
        ob.keyframe_insert("rotation_euler", frame=f)
    for f in (3.0, 19.0, 33.0):
        ob.scale = np.exp(rng.normal(size=3) * 0.2)
        ob.keyframe_insert("scale", frame=f)
    kp = h.item_fcurve(ob, "rotation_euler", 1).keyframe_points
    kp[2].handle_right_type = "FREE"
    kp[2].handle_right = (kp[2].co[0] + 4.0, kp[2].co[1] + 2.0)
    for k in h.item_fcurve(ob, "rotation_euler", 2).keyframe_points:
        k.interpolation = "LINEAR"
    # A curve Blender evaluates (a value-changing modifier, muted while evaluated): not
    # every frame is numpy's, a lead may be one of Blender's.
    h.item_fcurve(ob, "scale", 2).modifiers.new("NOISE")
    return [cv.read_curve(fc, 0) for fc in h.curves(ob)]


def test_leads_never_change_values(scene, monkeypatch):
    rng = np.random.default_rng(21)
    curves = keyed_curves(rng)
    t = np.sort(rng.uniform(0.0, 45.0, 300))
    n = len(curves)
    which = np.repeat(np.arange(n), len(t))
    times = np.tile(t, n)
    sampler = cv.Sampler(curves)
    plain = sampler.values(which, times)
    with cv.without_modifiers(curves):          # the keys' own motion
        want = np.array([curves[w].fcurve.evaluate(x) for w, x in zip(which.tolist(),
                                                                      times.tolist(),
                                                                      strict=True)])
    err = np.abs(plain - want) / np.maximum(1.0, np.abs(want))
    assert err.max() <= 1e-6
    searched = []
    search = segments.bezier_parameters

    def counted(table, g, tt):
        searched.append(len(g))
        return search(table, g, tt)

    monkeypatch.setattr(segments, "bezier_parameters", counted)
    cv.Sampler(curves).values(which, times)
    alone = sum(searched)
    # The same frame of the first curve leads (what the spin sampling gives); random
    # leads (other frames, other curves); a frame leading a frame that leads another.
    same_frame = np.tile(np.arange(len(t)), n)
    chain = np.where(which >= 2, np.tile(np.arange(len(t)), n) + len(t), same_frame)
    for lead in (same_frame, rng.integers(0, len(times), len(times)), chain,
                 np.arange(len(times))):
        searched.clear()
        got = cv.Sampler(curves).values(which, times, lead=lead)
        np.testing.assert_array_equal(got, plain)
        assert sum(searched) <= alone
    searched.clear()
    cv.Sampler(curves).values(which, times, lead=same_frame)
    # location y, z and rotation x (automatic handles, the frames of location x) share
    # location x's parameter at every frame; rotation y away from its dragged handle.
    assert sum(searched) < alone - 3 * len(t)
