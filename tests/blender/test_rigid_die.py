"""The die thrown by Blender's rigid-body world (``demo_scenes/rigid_die.py``), shared by the
fit demo and ``bench/fit.py``: the poses are exactly rigid, the die leaves with the keyed
velocity, flies under gravity, bounces where it touches the table (and ``find_impacts``
finds the first bounce there) and comes to rest lying on a face."""

from __future__ import annotations

import sys

import bpy
import helpers as h
import numpy as np
import pytest

pytestmark = pytest.mark.bpy

DEMO = h.REPO / "demo_scenes"
if str(DEMO) not in sys.path:
    sys.path.insert(0, str(DEMO))

import rigid_die  # noqa: E402

from liesub_addon.core import find_impacts  # noqa: E402

FRAMES = 250
FPS = 24.0


@pytest.fixture(scope="module")
def thrown():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.context.scene.render.fps = int(FPS)
    th = rigid_die.throw(frames=FRAMES)
    return th.frames.copy(), th.poses.copy(), th.size


def bounces(P, size):
    """Frame indices where the centre, falling, starts to rise (in free flight it never
    does) with the lowest corner within one frame's fall (plus 1 cm) of the table."""
    low, vz = lowest_corner(P, size), np.diff(P[:, 2, 3])
    return [j for j in range(1, len(vz)) if vz[j - 1] < 0 < vz[j]
            and low[j] < max(-vz[j - 1], vz[j]) + 0.01]


def lowest_corner(poses, size):
    """Height of the die's lowest corner above the table (z = 0) at every frame."""
    s = size / 2
    corners = np.array([(x, y, z) for x in (-s, s) for y in (-s, s) for z in (-s, s)])
    return (np.einsum("nij,kj->nki", poses[:, :3, :3], corners)
            + poses[:, None, :3, 3])[..., 2].min(axis=1)


def test_poses_are_rigid_in_double_precision(thrown):
    frames, P, _ = thrown
    assert P.dtype == np.float64 and P.shape == (FRAMES, 4, 4)
    np.testing.assert_array_equal(frames, np.arange(1, FRAMES + 1))
    R = P[:, :3, :3]
    np.testing.assert_allclose(np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-13)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-13)
    np.testing.assert_array_equal(P[:, 3], np.broadcast_to([0.0, 0.0, 0.0, 1.0], (FRAMES, 4)))


def test_the_die_leaves_with_the_keyed_velocity_and_falls_under_gravity(thrown):
    _, P, _ = thrown
    z = P[:, 2, 3]
    step = np.diff(P[:, :3, 3], axis=0)
    # Keyed (animated) frames 1 .. RELEASE: the default throw's velocity, per frame.
    want = np.array([1.68, 0.6, 2.88]) / FPS
    np.testing.assert_allclose(step[: rigid_die.RELEASE - 1], np.broadcast_to(
        want, (rigid_die.RELEASE - 1, 3)), atol=2e-5)
    # Then free flight until the first touch: the height's second difference is -g per
    # frame squared (within the world's damping and single precision).
    first = bounces(P, 0.3)[0]
    acc = np.diff(z[rigid_die.RELEASE + 1: first - 1], 2)
    assert len(acc) >= 8
    np.testing.assert_allclose(acc, -9.81 / FPS**2, rtol=0.06)
    # It rises first (thrown upwards), then comes down.
    assert z.max() > z[0] + 0.2


def test_find_impacts_finds_the_first_bounce_where_the_die_touches_the_table(thrown):
    frames, P, size = thrown
    touch = bounces(P, size)
    assert len(touch) >= 2, "the die bounces less than twice"
    impacts = find_impacts(frames, P)
    assert len(impacts) >= 2  # more than one contact
    assert np.min(np.abs(impacts - touch[0])) <= 2, (impacts, touch[0])
    # No impact before the die has come down to the table.
    assert impacts.min() >= touch[0] - 2


def test_the_die_comes_to_rest_on_a_face(thrown):
    _, P, size = thrown
    rest = P[-50:]
    assert np.abs(np.diff(rest[:, :3, 3], axis=0)).max() < 1e-4
    assert abs(rest[-1, 2, 3] - size / 2) < 2e-3
    up = np.abs(rest[-1, 2, :3])  # the world z row: one body axis points (nearly) up
    assert up.max() > np.cos(np.radians(1.0))
    assert lowest_corner(rest[-1:], size)[0] > -2e-3
