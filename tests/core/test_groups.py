"""Lie groups: batched exp, log, compose, inverse, against scipy and matrix exponentials."""

import numpy as np
import oracles as o
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import RigidTransform, Rotation

from liesub_addon.core.groups import SE3, SO3, Rn, Scale, SO3xR3, get_group

PI = np.pi
ANGLES = [0.0, 1e-12, 1e-8, 1e-4, 0.1, 1.0, 2.0, 3.0, PI - 1e-6, PI - 1e-9, PI]
BELOW_PI = [a for a in ANGLES if a < PI]
ABOVE_PI = [PI + 1e-9, 3.5, 4.0, 2 * PI - 1e-9, 2 * PI, 2 * PI + 1e-6, 7.0, 3 * PI, 20.0]
ATOL = 1e-13


def axes(rng, k=16):
    a = rng.normal(size=(k, 3))
    a[:3] = np.eye(3)  # the coordinate axes, where quaternion branches switch
    return a / np.linalg.norm(a, axis=1, keepdims=True)


def exact_half_turns():
    """Rotations by exactly pi whose matrices are exact in floating point."""
    mats = [np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0]),
            np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]),
            np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]]),
            np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])]
    return np.array(mats)


# --------------------------------------------------------------------------- the oracle


class TestOracle:
    """The expm/logm reference itself agrees with scipy's closed forms."""

    @pytest.mark.parametrize("theta", [0.0, 1e-8, 0.1, 1.0, 2.0, 3.0])
    def test_oracle_se3_exp_log(self, rng, theta):
        for a in axes(rng, 6):
            xi = np.concatenate([theta * a, rng.normal(size=3)])
            g = o.se3_exp(xi)
            np.testing.assert_allclose(g, RigidTransform.from_exp_coords(xi).as_matrix(),
                                       atol=1e-14)
            if theta < 3.0:
                np.testing.assert_allclose(o.se3_log(g), xi, atol=1e-12)

    def test_oracle_so3_and_product(self, rng):
        for a in axes(rng, 6):
            w = 1.3 * a
            np.testing.assert_allclose(o.so3_exp(w), Rotation.from_rotvec(w).as_matrix(),
                                       atol=1e-14)
            np.testing.assert_allclose(o.so3_log(o.so3_exp(w)), w, atol=1e-12)
            x = np.concatenate([w, rng.normal(size=3)])
            g = o.OSO3xR3.exp(x)
            np.testing.assert_allclose(o.OSO3xR3.log(g), x, atol=1e-12)

    def test_oracle_random_curve_is_rigid(self, rng):
        p = o.random_curve(rng, 6)
        assert o.is_rigid(p)


# --------------------------------------------------------------------------- SO(3)


class TestSO3:
    @pytest.mark.parametrize("theta", ANGLES + ABOVE_PI)
    def test_exp_matches_scipy(self, rng, theta):
        w = theta * axes(rng)
        got = SO3.exp(w)
        assert got.shape == (len(w), 3, 3)
        np.testing.assert_allclose(got, Rotation.from_rotvec(w).as_matrix(), rtol=0, atol=ATOL)

    @pytest.mark.parametrize("theta", BELOW_PI)
    def test_log_matches_scipy_and_inverts_exp(self, rng, theta):
        w = theta * axes(rng)
        r = Rotation.from_rotvec(w).as_matrix()
        got = SO3.log(r)
        assert np.all(np.isfinite(got))
        np.testing.assert_allclose(got, Rotation.from_matrix(r).as_rotvec(), rtol=0, atol=1e-12)
        # relative accuracy: no cancellation at small angles
        err = np.linalg.norm(got - w, axis=-1)
        assert np.all(err <= 1e-12 * max(theta, 1e-300) + (0.0 if theta < 1e-3 else 1e-12))

    @pytest.mark.parametrize("theta", ANGLES)
    def test_exp_log_roundtrip_every_angle(self, rng, theta):
        r = Rotation.from_rotvec(theta * axes(rng)).as_matrix()
        w = SO3.log(r)
        assert np.all(np.isfinite(w))
        assert np.all(np.linalg.norm(w, axis=-1) <= PI + 1e-12)
        np.testing.assert_allclose(SO3.exp(w), r, rtol=0, atol=ATOL)

    def test_exactly_pi(self):
        r = exact_half_turns()
        w = SO3.log(r)
        assert np.all(np.isfinite(w))
        np.testing.assert_allclose(np.linalg.norm(w, axis=-1), PI, atol=1e-12)
        np.testing.assert_allclose(SO3.exp(w), r, rtol=0, atol=ATOL)

    @pytest.mark.parametrize("theta", ABOVE_PI)
    def test_log_of_big_rotation_is_principal(self, rng, theta):
        w = theta * axes(rng)
        r = SO3.exp(w)
        lw = SO3.log(r)
        assert np.all(np.linalg.norm(lw, axis=-1) <= PI + 1e-12)
        np.testing.assert_allclose(SO3.exp(lw), r, rtol=0, atol=ATOL)

    def test_batch_shapes(self, rng):
        w = rng.normal(size=(2, 3, 5, 3))
        r = SO3.exp(w)
        assert r.shape == (2, 3, 5, 3, 3)
        ref = Rotation.from_rotvec(w.reshape(-1, 3)).as_matrix().reshape(r.shape)
        np.testing.assert_allclose(r, ref, atol=ATOL)
        lw = SO3.log(r)
        assert lw.shape == w.shape
        np.testing.assert_allclose(SO3.exp(lw), r, atol=ATOL)
        assert SO3.exp(w[0, 0, 0]).shape == (3, 3)
        assert SO3.log(r[0, 0, 0]).shape == (3,)
        s = SO3.exp(rng.normal(size=(2, 3, 5, 3)))
        np.testing.assert_allclose(SO3.compose(r, s), r @ s, atol=1e-15)
        np.testing.assert_allclose(SO3.inverse(r), np.swapaxes(r, -1, -2), atol=1e-15)
        np.testing.assert_allclose(SO3.compose(r, SO3.inverse(r)),
                                   np.broadcast_to(np.eye(3), r.shape), atol=1e-14)


# --------------------------------------------------------------------------- SE(3)


class TestSE3:
    @pytest.mark.parametrize("theta", ANGLES + ABOVE_PI)
    def test_exp_matches_scipy(self, rng, theta):
        ax = axes(rng)
        xi = np.concatenate([theta * ax, rng.normal(size=ax.shape)], axis=1)
        got = SE3.exp(xi)
        assert got.shape == (len(xi), 4, 4)
        ref = RigidTransform.from_exp_coords(xi).as_matrix()
        np.testing.assert_allclose(got, ref, rtol=0, atol=ATOL * 4)
        np.testing.assert_array_equal(got[:, 3, :], np.broadcast_to([0.0, 0.0, 0.0, 1.0], (16, 4)))

    @pytest.mark.parametrize("theta", BELOW_PI)
    def test_log_matches_scipy(self, rng, theta):
        ax = axes(rng)
        xi = np.concatenate([theta * ax, rng.normal(size=ax.shape)], axis=1)
        g = RigidTransform.from_exp_coords(xi).as_matrix()
        got = SE3.log(g)
        assert got.shape == (16, 6)
        np.testing.assert_allclose(got, RigidTransform.from_matrix(g).as_exp_coords(),
                                   rtol=0, atol=1e-12)
        rot_err = np.linalg.norm(got[:, :3] - xi[:, :3], axis=-1)
        if theta < 1e-3:
            assert np.all(rot_err <= 1e-12 * max(theta, 1e-300))
        np.testing.assert_allclose(got[:, 3:], xi[:, 3:], rtol=0, atol=1e-12)

    @pytest.mark.parametrize("theta", [1e-12, 1e-8, 1e-6, 1e-4])
    def test_small_angle_translation_without_cancellation(self, rng, theta):
        # exp((omega, v)) has translation V v, V = I + (1-cos)/th^2 W + (th-sin)/th^3 W^2;
        # naive formulas lose the W term completely at these angles.
        ax = axes(rng)
        v = 100.0 * rng.normal(size=ax.shape)
        xi = np.concatenate([theta * ax, v], axis=1)
        t = SE3.exp(xi)[:, :3, 3]
        w = theta * ax
        t2 = theta * theta
        a = 0.5 - t2 / 24.0 + t2 * t2 / 720.0  # (1 - cos)/th^2, series
        b = 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0  # (th - sin)/th^3, series
        ref = v + a * np.cross(w, v) + b * np.cross(w, np.cross(w, v))
        np.testing.assert_allclose(t, ref, rtol=0, atol=1e-13 * 100)

    @pytest.mark.parametrize("theta", ANGLES)
    def test_exp_log_roundtrip(self, rng, theta):
        ax = axes(rng)
        xi = np.concatenate([theta * ax, 3.0 * rng.normal(size=ax.shape)], axis=1)
        g = RigidTransform.from_exp_coords(xi).as_matrix()
        lg = SE3.log(g)
        assert np.all(np.isfinite(lg))
        assert np.all(np.linalg.norm(lg[:, :3], axis=-1) <= PI + 1e-12)
        np.testing.assert_allclose(SE3.exp(lg), g, rtol=0, atol=ATOL * 10)

    def test_exactly_pi(self, rng):
        r = exact_half_turns()
        g = np.tile(np.eye(4), (len(r), 1, 1))
        g[:, :3, :3] = r
        g[:, :3, 3] = rng.normal(size=(len(r), 3))
        lg = SE3.log(g)
        assert np.all(np.isfinite(lg))
        np.testing.assert_allclose(np.linalg.norm(lg[:, :3], axis=-1), PI, atol=1e-12)
        np.testing.assert_allclose(SE3.exp(lg), g, rtol=0, atol=ATOL * 10)

    @pytest.mark.parametrize("theta", ABOVE_PI)
    def test_big_angles(self, rng, theta):
        ax = axes(rng)
        xi = np.concatenate([theta * ax, rng.normal(size=ax.shape)], axis=1)
        g = SE3.exp(xi)
        assert o.is_rigid(g, 1e-12)
        lg = SE3.log(g)
        assert np.all(np.linalg.norm(lg[:, :3], axis=-1) <= PI + 1e-12)
        np.testing.assert_allclose(SE3.exp(lg), g, rtol=0, atol=ATOL * 10)

    def test_full_turn_is_screw_along_axis(self):
        # exp of a 2 pi twist: identity rotation, translation = axial part of v.
        axis = np.array([0.0, 0.6, 0.8])
        v = np.array([1.0, 2.0, -0.5])
        g = SE3.exp(np.concatenate([2 * PI * axis, v]))
        np.testing.assert_allclose(g[:3, :3], np.eye(3), atol=1e-14)
        np.testing.assert_allclose(g[:3, 3], axis * (axis @ v), atol=1e-14)

    def test_batch_shapes_compose_inverse(self, rng):
        xi = rng.normal(size=(2, 3, 4, 6))
        g = SE3.exp(xi)
        assert g.shape == (2, 3, 4, 4, 4)
        ref = RigidTransform.from_exp_coords(xi.reshape(-1, 6)).as_matrix().reshape(g.shape)
        np.testing.assert_allclose(g, ref, atol=1e-12)
        lg = SE3.log(g)
        assert lg.shape == xi.shape
        np.testing.assert_allclose(SE3.exp(lg), g, atol=1e-12)
        h = SE3.exp(rng.normal(size=(2, 3, 4, 6)))
        np.testing.assert_allclose(SE3.compose(g, h), g @ h, atol=1e-14)
        np.testing.assert_allclose(SE3.inverse(g), np.linalg.inv(g), atol=1e-12)
        np.testing.assert_allclose(SE3.compose(g, SE3.inverse(g)),
                                   np.broadcast_to(np.eye(4), g.shape), atol=1e-13)
        assert SE3.exp(xi[0, 0, 0]).shape == (4, 4)
        assert SE3.log(g[0, 0, 0]).shape == (6,)

    @given(seed=st.integers(0, 2**32 - 1), shape=st.sampled_from([(), (1,), (3,), (2, 2)]),
           scale=st.sampled_from([1e-9, 1e-3, 0.5, 1.0, 3.0]))
    def test_property_roundtrip(self, seed, shape, scale):
        rng = np.random.default_rng(seed)
        xi = rng.normal(size=shape + (6,))
        w = xi[..., :3]
        nrm = np.linalg.norm(w, axis=-1, keepdims=True)
        # keep rotation angle below pi - 1e-3 so that log(exp(xi)) == xi
        xi[..., :3] = w / np.maximum(nrm, 1e-300) * np.minimum(nrm * scale, PI - 1e-3)
        g = SE3.exp(xi)
        assert g.shape == shape + (4, 4)
        np.testing.assert_allclose(SE3.log(g), xi, rtol=0, atol=1e-11)
        gm = np.array([o.se3_exp(x) for x in xi.reshape(-1, 6)]).reshape(g.shape)
        np.testing.assert_allclose(g, gm, atol=1e-12)


# --------------------------------------------------------------------------- SO(3) x R^3


class TestSO3xR3:
    def test_exp_log_are_the_product(self, rng):
        x = np.concatenate([2.5 * axes(rng), rng.normal(size=(16, 3))], axis=1)
        g = SO3xR3.exp(x)
        assert g.shape == (16, 4, 4)
        np.testing.assert_allclose(g[:, :3, :3], Rotation.from_rotvec(x[:, :3]).as_matrix(),
                                   atol=ATOL)
        np.testing.assert_allclose(g[:, :3, 3], x[:, 3:], atol=0)
        np.testing.assert_array_equal(g[:, 3, :], np.broadcast_to([0.0, 0.0, 0.0, 1.0], (16, 4)))
        np.testing.assert_allclose(SO3xR3.log(g), x, atol=1e-12)

    def test_compose_inverse(self, rng):
        g = SO3xR3.exp(rng.normal(size=(2, 3, 6)))
        h = SO3xR3.exp(rng.normal(size=(2, 3, 6)))
        gh = SO3xR3.compose(g, h)
        assert gh.shape == (2, 3, 4, 4)
        np.testing.assert_allclose(gh[..., :3, :3], g[..., :3, :3] @ h[..., :3, :3], atol=1e-15)
        np.testing.assert_allclose(gh[..., :3, 3], g[..., :3, 3] + h[..., :3, 3], atol=1e-15)
        gi = SO3xR3.inverse(g)
        np.testing.assert_allclose(gi[..., :3, :3], np.swapaxes(g[..., :3, :3], -1, -2),
                                   atol=1e-15)
        np.testing.assert_allclose(gi[..., :3, 3], -g[..., :3, 3], atol=0)

    def test_exactly_pi(self, rng):
        g = np.tile(np.eye(4), (6, 1, 1))
        g[:, :3, :3] = exact_half_turns()
        g[:, :3, 3] = rng.normal(size=(6, 3))
        lg = SO3xR3.log(g)
        assert np.all(np.isfinite(lg))
        np.testing.assert_allclose(SO3xR3.exp(lg), g, atol=ATOL)


# --------------------------------------------------------------------------- scale, R^n


class TestScaleAndRn:
    def test_scale_group(self, rng):
        x = rng.normal(size=(2, 3, 3))
        s = Scale.exp(x)
        np.testing.assert_allclose(s, np.exp(x), rtol=1e-15)
        np.testing.assert_allclose(Scale.log(s), x, atol=1e-15)
        t = Scale.exp(rng.normal(size=(2, 3, 3)))
        np.testing.assert_allclose(Scale.compose(s, t), s * t, rtol=1e-15)
        np.testing.assert_allclose(Scale.inverse(s), 1.0 / s, rtol=1e-15)

    def test_rn_group(self, rng):
        p = rng.normal(size=(5, 4))
        q = rng.normal(size=(5, 4))
        np.testing.assert_allclose(Rn.compose(p, q), p + q, atol=0)
        np.testing.assert_allclose(Rn.inverse(p), -p, atol=0)
        np.testing.assert_allclose(Rn.exp(p), p, atol=0)
        np.testing.assert_allclose(Rn.log(p), p, atol=0)
        np.testing.assert_allclose(Rn.log(Rn.compose(Rn.inverse(p), q)), q - p, atol=1e-15)

    def test_get_group(self, rng):
        x6 = rng.normal(size=(3, 6))
        x3 = rng.normal(size=(3, 3))
        for name, cls, x in [("SE3", SE3, x6), ("SO3", SO3, x3), ("SO3xR3", SO3xR3, x6),
                             ("scale", Scale, x3), ("Rn", Rn, x3)]:
            grp = get_group(name)
            np.testing.assert_array_equal(grp.exp(x), cls.exp(x))
        with pytest.raises(ValueError, match="(?i)group"):
            get_group("SL2")
