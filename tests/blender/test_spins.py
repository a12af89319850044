"""Spin bounds and the samples of the played motion (blender/spins.py, through read_item),
against what Blender plays between the keys."""

from __future__ import annotations

import math

import numpy as np
import pytest
from channel_checks import (
    modifiers_muted,
    rot_attr,
    rotation_angle,
)
from mathutils import Quaternion
from scipy.spatial.transform import Rotation

from liesub_addon.blender.read.keys import read_item
from liesub_addon.core import conversions as conv

pytestmark = pytest.mark.bpy


def test_euler_spin_is_sampled_along_the_played_motion(kit):
    ob = kit.empty("Propeller", "XYZ")
    frames = [1, 11, 21, 31]
    z = [0.0, 2 * math.pi, 4 * math.pi, 4 * math.pi + 0.5]
    kit.key(ob, frames, rotation=[(0.0, 0.0, v) for v in z],
            location=[(0, 0, f / 10) for f in frames])
    keys = read_item(ob, rotation_path="KEYED")
    samples = keys.segment_samples
    assert samples is not None and samples.shape[0] == 3 and samples.shape[2:] == (4, 4)
    m = samples.shape[1]
    assert m >= 16
    # Every sample is the pose Blender plays at that time.
    s = np.linspace(0, 1, m)
    for i in range(3):
        t = frames[i] + s * (frames[i + 1] - frames[i])
        played, _ = kit.played(ob, t)
        assert rotation_angle(samples[i, :, :3, :3], played[:, :3, :3]).max() < 1e-5
        np.testing.assert_allclose(samples[i, :, :3, 3], played[:, :3, 3], atol=1e-5)
    # End points are the key poses; the first two intervals turn by 2 pi each.
    np.testing.assert_allclose(samples[:, 0], keys.poses[:-1])
    np.testing.assert_allclose(samples[:, -1], keys.poses[1:])
    steps = rotation_angle(samples[:, :-1, :3, :3], samples[:, 1:, :3, :3]).sum(axis=1)
    np.testing.assert_allclose(steps[:2], 2 * math.pi, atol=1e-4)
    assert read_item(ob, sample_spins=False).segment_samples is None
    assert read_item(ob, rotation_path="SHORTEST").segment_samples is None


def test_euler_spin_follows_the_keyed_values(kit):
    """AUTO: the samples are the keyed values' path (each channel linear from key to key),
    whatever the interpolation; the spin's turns are kept."""
    ob = kit.empty("Propeller", "XYZ")
    frames = [1, 11, 21, 31]
    z = [0.0, 2 * math.pi, 4 * math.pi, 4 * math.pi + 0.5]
    x = [0.0, 0.3, 0.1, 0.2]
    kit.key(ob, frames, rotation=[(a, 0.0, v) for a, v in zip(x, z, strict=True)],
            location=[(0, 0, f / 10) for f in frames])
    keys = read_item(ob)
    samples = keys.segment_samples
    assert samples is not None and samples.shape[0] == 3
    m = samples.shape[1]
    s = np.linspace(0, 1, m)
    for i in range(3):
        ex = x[i] + s * (x[i + 1] - x[i])
        ez = z[i] + s * (z[i + 1] - z[i])
        want = Rotation.from_euler("xyz", np.stack([ex, 0 * s, ez], axis=1)).as_matrix()
        assert rotation_angle(samples[i, :, :3, :3], want).max() < 1e-6
        np.testing.assert_allclose(samples[i, :, 2, 3], (frames[i] + s * 10) / 10, atol=1e-6)
    assert rotation_angle(samples[:, :-1, :3, :3], samples[:, 1:, :3, :3]).max() <= math.pi / 2
    np.testing.assert_array_equal(samples[:, 0], keys.poses[:-1])
    np.testing.assert_array_equal(samples[:, -1], keys.poses[1:])


def test_quaternion_sign_flip_plays_the_long_way(kit):
    ob = kit.empty("Flip", "QUATERNION")
    q1 = Quaternion((0, 0, 1), 1.0)
    kit.key(ob, [1, 9, 17], rotation=[(1, 0, 0, 0), tuple(-q1), tuple(-q1)],
            interpolation="LINEAR")
    # AUTO and SHORTEST: poses, the flip counted, nothing sampled.
    for path in ("AUTO", "SHORTEST"):
        keys = read_item(ob, rotation_path=path)
        assert keys.segment_samples is None and keys.sign_flips == 1
    keys = read_item(ob, rotation_path="KEYED")
    assert keys.sign_flips == 0
    samples = keys.segment_samples
    assert samples is not None and samples.shape[0] == 2
    t = np.linspace(1, 9, samples.shape[1])
    played, _ = kit.played(ob, t)
    assert rotation_angle(samples[0, :, :3, :3], played[:, :3, :3]).max() < 1e-5
    # The played path from 1 to 9 turns by 2 pi - 1 (the long way).
    turned = rotation_angle(samples[0, :-1, :3, :3], samples[0, 1:, :3, :3]).sum()
    assert turned == pytest.approx(2 * math.pi - 1.0, abs=1e-3)
    # The second interval does not move: its samples stay at the key pose.
    assert rotation_angle(samples[1, :, :3, :3], samples[1, :1, :3, :3]).max() < 1e-6


@pytest.mark.parametrize("mode", ["XYZ", "QUATERNION"])
def test_small_steps_need_no_samples(kit, mode):
    ob = kit.empty("Calm", mode)
    r = Rotation.from_rotvec(np.outer([0.0, 0.5, 1.2, 1.9], [0.6, 0.0, 0.8])).as_matrix()
    vals = [tuple(conv.matrix_to_rotation(r, mode)[i]) for i in range(4)]
    kit.key(ob, [1, 5, 9, 13], rotation=vals)
    assert read_item(ob).segment_samples is None


def test_axis_angle_spin_and_small_steps(kit):
    ob = kit.empty("AA", "AXIS_ANGLE")
    kit.key(ob, [1, 5, 9], rotation=[(0.0, 0, 0, 1), (0.5, 0, 0, 1), (1.0, 0, 0.1, 1)])
    assert read_item(ob).segment_samples is None
    ob2 = kit.empty("AASpin", "AXIS_ANGLE")
    kit.key(ob2, [1, 5], rotation=[(0.0, 1, 0, 0), (4 * math.pi, 1, 0, 0)])
    samples = read_item(ob2).segment_samples
    assert samples is not None
    turned = rotation_angle(samples[0, :-1, :3, :3], samples[0, 1:, :3, :3]).sum()
    assert turned == pytest.approx(4 * math.pi, abs=1e-3)


def test_cyclic_spin_samples_every_interval_including_closing(kit):
    ob = kit.empty("Wheel", "XYZ")
    kit.key(ob, [1, 11, 21], rotation=[(0, 0, 0), (0, 0, math.pi), (0, 0, 2 * math.pi)],
            interpolation="LINEAR")
    kit.add_cycles(ob)
    keys = read_item(ob)
    assert keys.cyclic and keys.period == 20.0 and len(keys.times) == 2
    samples = keys.segment_samples
    assert samples is not None and samples.shape[0] == 2     # closed: one per distinct key
    turned = rotation_angle(samples[:, :-1, :3, :3], samples[:, 1:, :3, :3]).sum(axis=1)
    np.testing.assert_allclose(turned, [math.pi, math.pi], atol=1e-4)


def test_bezier_handle_overshoot_is_sampled(kit):
    """Keys 0.1 rad apart, one handle dragged far: Blender swings past pi in between."""
    ob = kit.empty("Swing", "XYZ")
    kit.key(ob, [1, 11, 21], rotation=[(0, 0, 0.0), (0, 0, 0.1), (0, 0, 0.2)])
    calm = read_item(ob, rotation_path="KEYED")
    assert calm.segment_samples is None
    k = kit.fcurve(ob, "rotation_euler", 2).keyframe_points[0]
    k.handle_left_type = k.handle_right_type = "FREE"
    k.handle_right = (4.0, 9.0)
    assert read_item(ob).segment_samples is None        # AUTO: the keyed values decide
    keys = read_item(ob, rotation_path="KEYED")
    samples = keys.segment_samples
    assert samples is not None and samples.shape[0] == 2
    s = np.linspace(0, 1, samples.shape[1])
    played, _ = kit.played(ob, 1 + 10 * s)
    assert rotation_angle(samples[0, :, :3, :3], played[:, :3, :3]).max() < 1e-5
    turned = rotation_angle(samples[0, :-1, :3, :3], samples[0, 1:, :3, :3]).sum()
    assert turned > math.pi


@pytest.mark.parametrize("mode", ["XYZ", "QUATERNION"])
def test_easing_interpolation_is_sampled(kit, mode):
    """Small key steps, one elastic segment: easing is not bounded by the keys."""
    ob = kit.empty("Elastic", mode)
    r = Rotation.from_rotvec(np.outer([0.0, 0.2, 0.4], [0.0, 0.6, 0.8])).as_matrix()
    vals = [tuple(conv.matrix_to_rotation(r, mode)[i]) for i in range(3)]
    kit.key(ob, [1, 9, 17], rotation=vals)
    assert read_item(ob, rotation_path="KEYED").segment_samples is None
    kit.fcurve(ob, rot_attr(mode), 2).keyframe_points[1].interpolation = "ELASTIC"
    assert read_item(ob).segment_samples is None        # AUTO: the keyed values decide
    samples = read_item(ob, rotation_path="KEYED").segment_samples
    assert samples is not None and samples.shape[0] == 2
    played, _ = kit.played(ob, np.linspace(9, 17, samples.shape[1]))
    assert rotation_angle(samples[1, :, :3, :3], played[:, :3, :3]).max() < 1e-5


@pytest.mark.parametrize("mode", ["XYZ", "QUATERNION"])
def test_modifier_on_a_rotation_curve_is_not_the_keys_motion(kit, mode):
    """Small key steps and a strong noise modifier: the keys' own motion is refined, so
    nothing is sampled; where the keys' motion is sampled (a handle overshoot, KEYED), the
    samples are what Blender plays with the noise muted, and the noise is left on."""
    ob = kit.empty("Shaky", mode)
    r = Rotation.from_rotvec(np.outer([0.0, 0.2, 0.4], [0.0, 0.6, 0.8])).as_matrix()
    vals = [tuple(conv.matrix_to_rotation(r, mode)[i]) for i in range(3)]
    kit.key(ob, [1, 9, 17], rotation=vals)
    fc = kit.fcurve(ob, rot_attr(mode), 1)
    noise = fc.modifiers.new("NOISE")
    noise.strength = 4.0
    for path in ("AUTO", "KEYED"):
        assert read_item(ob, rotation_path=path).segment_samples is None
    k = fc.keyframe_points[0]
    k.handle_left_type = k.handle_right_type = "FREE"
    k.handle_right = (4.0, 12.0)
    samples = read_item(ob, rotation_path="KEYED").segment_samples
    assert samples is not None and samples.shape[0] == 2 and not noise.mute
    s = np.linspace(0, 1, samples.shape[1])
    for i, t0 in enumerate((1, 9)):
        with modifiers_muted([fc]):
            bare, _ = kit.played(ob, t0 + 8 * s)
        assert rotation_angle(samples[i, 1:-1, :3, :3], bare[1:-1, :3, :3]).max() < 1e-5
    shaken, _ = kit.played(ob, 1 + 8 * s)
    assert rotation_angle(samples[0, 1:-1, :3, :3], shaken[1:-1, :3, :3]).max() > 1e-2
