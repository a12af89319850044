"""Refined spins written as spins: steps of half a turn or more between written keys.

A rotation matrix does not say which way a refined step of exactly half a turn went, nor
how many turns a larger one made; the written Euler angles follow the refined difference
vectors, so the played motion keeps the keyed direction and number of turns.
"""

from __future__ import annotations

import math

import bpy
import helpers as h
import numpy as np
import pytest


@pytest.fixture
def scene():
    h.ensure_registered()
    h.reset_scene()
    yield


def spinner(turns_per_key: float, mode="XYZ"):
    ob = h.new_object("Spinner", mode)
    angle = 2 * math.pi * turns_per_key
    h.insert_keys(ob, [1, 11, 21, 31],
                  rotation=[(0.0, 0.0, k * angle) for k in range(4)])
    h.select_objects([ob])
    return ob


@pytest.mark.parametrize("scheme", ["FOUR_POINT", "CUBIC_BSPLINE"])
@pytest.mark.parametrize("turns", [1.0, 3.0])
def test_a_keyed_spin_stays_a_spin_with_one_round(scene, scheme, turns):
    # One round halves each step: exactly half a turn (1 turn per key) or 1.5 turns.
    ob = spinner(turns)
    bpy.ops.anim.liesub_subdivide(scheme=scheme, rounds=1)
    z = h.key_coords(h.fcurve(ob, "rotation_euler", 2))
    # the keyed motion is linear in the angle: the rule keeps it linear in both schemes
    np.testing.assert_allclose(z[:, 1], 2 * math.pi * turns * (z[:, 0] - 1) / 10, atol=1e-5)


def test_a_spin_refined_in_a_frame_range_joins_the_keys_outside(scene):
    ob = spinner(1.0)
    bpy.ops.anim.liesub_subdivide(scheme="FOUR_POINT", rounds=1, frame_range="CUSTOM",
                                  frame_start=11, frame_end=31)
    z = h.key_coords(h.fcurve(ob, "rotation_euler", 2))
    np.testing.assert_allclose(z[:, 0], [1, 11, 16, 21, 26, 31])
    np.testing.assert_allclose(z[:, 1], [0, 2 * math.pi, 3 * math.pi, 4 * math.pi,
                                         5 * math.pi, 6 * math.pi], atol=1e-5)


@pytest.mark.parametrize("rounds", [2, 4])
@pytest.mark.parametrize("keep_holds", [True, False])
def test_whole_frame_keys_keep_a_spin_faster_than_half_a_turn_a_frame(scene, rounds,
                                                                      keep_holds):
    # 1.5 turns per key, 10 frames apart: 54 degrees a frame. 6 turns per key: 216 degrees a
    # frame, which the frames' poses alone read as 144 back.
    for turns in (1.5, 6.0):
        h.reset_scene()
        ob = spinner(turns)
        bpy.ops.anim.liesub_subdivide(scheme="FOUR_POINT", rounds=rounds,
                                      key_placement="FRAMES", keep_holds=keep_holds)
        z = h.key_coords(h.fcurve(ob, "rotation_euler", 2))
        np.testing.assert_array_equal(z[:, 0], np.arange(1, 32))
        np.testing.assert_allclose(z[:, 1], 2 * math.pi * turns * (z[:, 0] - 1) / 10,
                                   atol=1e-4)
