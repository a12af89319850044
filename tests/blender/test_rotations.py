"""The rotation conversions of the core against mathutils (Euler.to_matrix,
Matrix.to_euler(order, compat), Quaternion, Matrix.Rotation)."""

from __future__ import annotations

import numpy as np
import pytest
from channel_checks import (
    EULER_ORDERS,
    F32,
)
from mathutils import Euler, Matrix, Quaternion, Vector
from scipy.spatial.transform import Rotation

from liesub_addon.core import conversions as conv

pytestmark = pytest.mark.bpy


@pytest.mark.parametrize("order", EULER_ORDERS)
def test_euler_to_matrix_matches_mathutils(order):
    rng = np.random.default_rng(1)
    e = rng.uniform(-7, 7, (300, 3))
    want = np.array([np.array(Euler(v, order).to_matrix()) for v in e])
    np.testing.assert_allclose(conv.euler_to_matrix(e, order), want, atol=F32)


@pytest.mark.parametrize("order", EULER_ORDERS)
def test_matrix_to_euler_matches_mathutils(order):
    rng = np.random.default_rng(2)
    r = Rotation.random(300, random_state=3).as_matrix()
    want = np.array([np.array(Matrix(m.tolist()).to_euler(order)) for m in r])
    np.testing.assert_allclose(conv.matrix_to_euler(r, order), want, atol=2e-5)
    # Compatible Euler: nearest equivalent triple to a reference, as to_euler(order, compat).
    e = rng.uniform(-9, 9, (300, 3))
    r = conv.euler_to_matrix(e, order)
    ref = e + rng.normal(0, 0.4, e.shape)
    want = np.array([np.array(Matrix(m.tolist()).to_euler(order, Euler(c, order)))
                     for m, c in zip(r, ref, strict=True)])
    got = conv.matrix_to_euler(r, order, reference=ref)
    np.testing.assert_allclose(got, want, atol=2e-5)
    np.testing.assert_allclose(got, e, atol=1e-10)


def test_quaternion_and_axis_angle_match_mathutils():
    rng = np.random.default_rng(4)
    q = rng.normal(size=(200, 4))
    want = np.array([np.array(Quaternion(v).normalized().to_matrix()) for v in q])
    np.testing.assert_allclose(conv.quaternion_to_matrix(q), want, atol=F32)
    r = Rotation.random(200, random_state=5).as_matrix()
    mq = np.array([np.array(Matrix(m.tolist()).to_quaternion()) for m in r])
    got = conv.matrix_to_quaternion(r, reference=mq)
    np.testing.assert_allclose(got, mq, atol=F32)
    aa = np.column_stack([rng.uniform(-12, 12, 200), rng.normal(size=(200, 3))])
    want = np.array([np.array(Matrix.Rotation(a[0], 3, Vector(a[1:]).normalized()))
                     for a in aa])
    np.testing.assert_allclose(conv.axis_angle_to_matrix(aa), want, atol=2e-6)
    back = conv.matrix_to_axis_angle(want)
    for m, b in zip(want, back, strict=True):
        # mathutils works in float32 with acos (about 2e-5 off at small angles).
        ax, ang = Matrix(m.tolist()).to_quaternion().to_axis_angle()
        assert abs(ang - b[0]) < 1e-4 and np.allclose(np.array(ax), b[1:], atol=1e-3)
