"""Rotation conversions against scipy.spatial.transform.Rotation (no bpy needed)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from liesub_addon.core import conversions as C

ORDERS = C.EULER_ORDERS


def scipy_euler_matrix(angles, order):
    """Blender order "XYZ" (x applied first) is scipy's extrinsic "xyz" with angles in order."""
    perm = ["XYZ".index(ch) for ch in order]
    return Rotation.from_euler(order.lower(), np.asarray(angles)[..., perm]).as_matrix()


def rotation_angle(ra, rb):
    """Geodesic distance between rotation matrices (scipy as oracle)."""
    rel = Rotation.from_matrix(np.swapaxes(ra, -1, -2) @ rb)
    return rel.magnitude()


def alt_euler(e, order):
    """The second Euler solution (a + pi, pi - b, c + pi) in the axis slots of ``order``."""
    i, j, k = ("XYZ".index(ch) for ch in order)
    out = np.array(e, dtype=float)
    out[..., i] += np.pi
    out[..., j] = np.pi - out[..., j]
    out[..., k] += np.pi
    return out


def wrapped_equal(a, b, atol):
    d = (np.asarray(a) - np.asarray(b) + np.pi) % (2 * np.pi) - np.pi
    return np.all(np.abs(d) < atol, axis=-1)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


# ----------------------------------------------------------------------------- Euler


@pytest.mark.parametrize("order", ORDERS)
def test_euler_to_matrix_matches_scipy(order, rng):
    e = rng.uniform(-10, 10, (500, 3))
    np.testing.assert_allclose(C.euler_to_matrix(e, order), scipy_euler_matrix(e, order),
                               atol=1e-14)


def test_euler_xyz_is_rz_ry_rx():
    x, y, z = 0.3, -1.1, 2.5
    rx = Rotation.from_rotvec([x, 0, 0]).as_matrix()
    ry = Rotation.from_rotvec([0, y, 0]).as_matrix()
    rz = Rotation.from_rotvec([0, 0, z]).as_matrix()
    np.testing.assert_allclose(C.euler_to_matrix([x, y, z], "XYZ"), rz @ ry @ rx, atol=1e-15)
    np.testing.assert_allclose(C.euler_to_matrix([x, y, z], "ZYX"), rx @ ry @ rz, atol=1e-15)


def test_euler_batch_shapes():
    e = np.zeros((2, 5, 3))
    assert C.euler_to_matrix(e, "YZX").shape == (2, 5, 3, 3)
    assert C.matrix_to_euler(np.broadcast_to(np.eye(3), (2, 5, 3, 3)), "YZX").shape == (2, 5, 3)
    with pytest.raises(ValueError, match="order"):
        C.euler_to_matrix([0, 0, 0], "XXY")


@pytest.mark.parametrize("order", ORDERS)
def test_matrix_to_euler_reconstructs_and_matches_scipy_solution(order, rng):
    r = Rotation.random(2000, random_state=7).as_matrix()
    e = C.matrix_to_euler(r, order)
    np.testing.assert_allclose(C.euler_to_matrix(e, order), r, atol=2e-15)
    assert np.all(np.abs(e) <= np.pi + 1e-15)
    perm = ["XYZ".index(ch) for ch in order]
    s = np.empty_like(e)
    s[:, perm] = Rotation.from_matrix(r).as_euler(order.lower())
    same = wrapped_equal(e, s, 1e-9)
    other = wrapped_equal(e, alt_euler(s, order), 1e-9)
    assert np.all(same | other)
    # Blender's rule: of the two solutions, the one with the smaller sum of |angles|.
    alt = (alt_euler(e, order) + np.pi) % (2 * np.pi) - np.pi
    assert np.all(np.abs(e).sum(-1) <= np.abs(alt).sum(-1) + 1e-12)


@pytest.mark.parametrize("order", ORDERS)
def test_matrix_to_euler_reference_recovers_either_solution(order, rng):
    e = rng.uniform(-12, 12, (1000, 3))
    r = C.euler_to_matrix(e, order)
    got = C.matrix_to_euler(r, order, reference=e + rng.uniform(-0.3, 0.3, e.shape))
    np.testing.assert_allclose(got, e, atol=1e-12)
    alt = alt_euler(e, order)
    got_alt = C.matrix_to_euler(r, order, reference=alt + rng.uniform(-0.3, 0.3, e.shape))
    np.testing.assert_allclose(got_alt, alt, atol=1e-12)


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("offset", [0.0, 1e-13, 1e-9, -1e-7, 1e-4])
def test_matrix_to_euler_near_gimbal_lock_is_accurate(order, offset, rng):
    i, j, k = ("XYZ".index(ch) for ch in order)
    e = rng.uniform(-3, 3, (200, 3))
    e[:, j] = np.pi / 2 + offset
    e[100:, j] = -np.pi / 2 - offset
    r = scipy_euler_matrix(e, order)
    for ref in (None, e):
        got = C.matrix_to_euler(r, order, reference=ref)
        assert np.all(np.isfinite(got))
        assert rotation_angle(C.euler_to_matrix(got, order), r).max() < 1e-9
    # With a reference in exact gimbal lock the last angle is the reference's.
    if offset == 0.0:
        ref = e + 0.01
        got = C.matrix_to_euler(r, order, reference=ref)
        np.testing.assert_allclose(got[:, k], ref[:, k], atol=1e-12)


@pytest.mark.parametrize("order", ORDERS)
def test_euler_continuous_follows_smooth_path_with_spins(order, rng):
    t = np.linspace(0, 1, 400)
    e = np.empty((400, 3))
    i, j, k = ("XYZ".index(ch) for ch in order)
    e[:, i] = 6 * np.pi * t - 1.0        # three turns
    e[:, j] = 0.9 * np.sin(5 * t)        # middle angle away from gimbal lock
    e[:, k] = -4 * np.pi * t + 0.5       # two turns the other way
    r = C.euler_to_matrix(e, order)
    np.testing.assert_allclose(C.euler_continuous(r, order, start=e[0]), e, atol=1e-11)
    # Without start: the same path up to a constant multiple of 2 pi per component.
    got = C.euler_continuous(r, order)
    shift = got[0] - e[0]
    np.testing.assert_allclose(shift / (2 * np.pi), np.round(shift / (2 * np.pi)), atol=1e-12)
    np.testing.assert_allclose(got - shift, e, atol=1e-11)


@pytest.mark.parametrize("order", ORDERS)
def test_euler_continuous_through_gimbal_lock(order):
    # A turn about the middle axis passes gimbal lock twice per turn.
    i, j, k = ("XYZ".index(ch) for ch in order)
    n = 361
    e = np.zeros((n, 3))
    e[:, j] = np.linspace(0, 4 * np.pi, n)    # two full turns, hits +-pi/2 exactly-ish
    r = scipy_euler_matrix(e, order)
    got = C.euler_continuous(r, order, start=[0, 0, 0])
    assert rotation_angle(C.euler_to_matrix(got, order), r).max() < 1e-9
    step = np.abs(np.diff(got, axis=0)).max()
    assert step < 0.05                         # no jump (key step is 0.035 rad)
    np.testing.assert_allclose(got, e, atol=1e-9)


def test_euler_continuous_single_and_empty():
    assert C.euler_continuous(np.zeros((0, 3, 3)), "XYZ").shape == (0, 3)
    r = C.euler_to_matrix([[0.1, 0.2, 0.3]], "XYZ")
    np.testing.assert_allclose(C.euler_continuous(r, "XYZ"), [[0.1, 0.2, 0.3]], atol=1e-15)
    np.testing.assert_allclose(
        C.euler_continuous(r, "XYZ", start=[0.1 + 2 * np.pi, 0.2, 0.3]),
        [[0.1 + 2 * np.pi, 0.2, 0.3]], atol=1e-14)


def test_euler_continuous_random_walk_is_continuous(rng):
    # A random rotation walk with small steps: consecutive triples are within a few steps.
    steps = Rotation.from_rotvec(rng.normal(0, 0.02, (3000, 3)))
    rots = [Rotation.identity()]
    for s in steps:  # building the oracle path, not the code under test
        rots.append(s * rots[-1])
    r = Rotation.concatenate(rots).as_matrix()
    for order in ORDERS:
        got = C.euler_continuous(r, order)
        assert rotation_angle(C.euler_to_matrix(got, order), r).max() < 1e-9
        jumps = np.abs(np.diff(got, axis=0)).sum(-1)
        # Near gimbal lock Euler angles move fast, but never by a 2 pi wrap.
        assert jumps.max() < 3.0


# ------------------------------------------------------------------------ quaternions


def test_quaternion_to_matrix_matches_scipy(rng):
    q = rng.normal(size=(1000, 4)) * rng.uniform(0.1, 10, (1000, 1))   # not normalized
    want = Rotation.from_quat(q, scalar_first=True).as_matrix()
    np.testing.assert_allclose(C.quaternion_to_matrix(q), want, atol=1e-14)
    np.testing.assert_allclose(C.quaternion_to_matrix([0, 0, 0, 0]), np.eye(3))


def test_matrix_to_quaternion_matches_scipy(rng):
    rot = Rotation.random(5000, random_state=3)
    got = C.matrix_to_quaternion(rot.as_matrix())
    want = rot.as_quat(canonical=True, scalar_first=True)
    np.testing.assert_allclose(got, want, atol=1e-15)
    assert np.all(got[:, 0] >= 0)


@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-6, np.pi / 2, np.pi - 1e-6, np.pi - 1e-12,
                                   np.pi])
def test_matrix_to_quaternion_accurate_at_every_angle(angle, rng):
    axes = rng.normal(size=(300, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    rot = Rotation.from_rotvec(axes * angle)
    r = rot.as_matrix()
    q = C.matrix_to_quaternion(r)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)
    np.testing.assert_allclose(C.quaternion_to_matrix(q), r, atol=2e-15)
    # Same rotation as the oracle, either sign (at pi the sign of w = 0 is free).
    want = rot.as_quat(scalar_first=True)
    assert np.all(np.minimum(np.abs(q - want).max(1), np.abs(q + want).max(1)) < 1e-15)
    # Angle recovered accurately from the quaternion (atan2, not arccos).
    ang = 2 * np.arctan2(np.linalg.norm(q[:, 1:], axis=1), q[:, 0])
    np.testing.assert_allclose(ang, angle, atol=2e-15)


def test_matrix_to_quaternion_reference_sign(rng):
    rot = Rotation.random(200, random_state=4)
    ref = -rot.as_quat(canonical=True, scalar_first=True)
    got = C.matrix_to_quaternion(rot.as_matrix(), reference=ref)
    np.testing.assert_allclose(got, ref, atol=1e-15)


def test_quaternion_continuous_removes_random_flips(rng):
    t = np.linspace(0, 1, 500)
    rot = Rotation.from_rotvec(np.outer(10 * np.pi * t, [0.3, -0.5, 0.8]) / np.sqrt(0.98))
    q = rot.as_quat(scalar_first=True)
    smooth = q.copy()
    # Make the oracle path continuous (the long spin flips sign every turn otherwise).
    for idx in range(1, len(smooth)):  # oracle construction only
        if np.dot(smooth[idx], smooth[idx - 1]) < 0:
            smooth[idx] = -smooth[idx]
    flips = rng.choice([-1.0, 1.0], size=500)
    got = C.quaternion_continuous(smooth * flips[:, None], start=smooth[0])
    np.testing.assert_allclose(got, smooth, atol=0)
    got2 = C.quaternion_continuous(smooth * flips[:, None], start=-smooth[0])
    np.testing.assert_allclose(got2, -smooth, atol=0)
    assert np.all(np.sum(got[1:] * got[:-1], axis=1) > 0)


def test_quaternion_nlerp_short_way():
    q0 = np.array([1.0, 0, 0, 0])
    q1 = -Rotation.from_rotvec([0, 0, 2.0]).as_quat(scalar_first=True)  # long-way sign
    s = np.linspace(0, 1, 9)
    path = C.quaternion_nlerp(q0, q1, s)
    ang = Rotation.from_quat(path, scalar_first=True).magnitude()
    assert np.all(np.diff(ang) > 0) and abs(ang[-1] - 2.0) < 1e-12


# ------------------------------------------------------------------------- axis-angle


def test_axis_angle_to_matrix_matches_scipy(rng):
    angle = rng.uniform(-20, 20, 1000)
    axis = rng.normal(size=(1000, 3)) * rng.uniform(0.01, 5, (1000, 1))
    unit = axis / np.linalg.norm(axis, axis=1, keepdims=True)
    want = Rotation.from_rotvec(unit * angle[:, None]).as_matrix()
    got = C.axis_angle_to_matrix(np.column_stack([angle, axis]))
    np.testing.assert_allclose(got, want, atol=1e-13)
    np.testing.assert_allclose(C.axis_angle_to_matrix([1.0, 0, 0, 0]), np.eye(3))


def test_matrix_to_axis_angle_round_trip(rng):
    rot = Rotation.random(2000, random_state=5)
    aa = C.matrix_to_axis_angle(rot.as_matrix())
    assert np.all((aa[:, 0] >= 0) & (aa[:, 0] <= np.pi))
    np.testing.assert_allclose(aa[:, 0], rot.magnitude(), atol=1e-14)
    np.testing.assert_allclose(C.axis_angle_to_matrix(aa), rot.as_matrix(), atol=2e-15)
    np.testing.assert_allclose(C.matrix_to_axis_angle(np.eye(3)), [0, 0, 1, 0])


def test_matrix_to_axis_angle_reference(rng):
    angle = rng.uniform(-15, 15, 500)
    axis = rng.normal(size=(500, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    aa = np.column_stack([angle, axis])
    r = C.axis_angle_to_matrix(aa)
    ref = aa + rng.uniform(-0.2, 0.2, aa.shape)
    np.testing.assert_allclose(C.matrix_to_axis_angle(r, reference=ref), aa, atol=1e-11)
    # The flipped representation (-angle, -axis) is recovered from a flipped reference.
    np.testing.assert_allclose(C.matrix_to_axis_angle(r, reference=-ref), -aa, atol=1e-11)
    # Identity with a reference keeps the reference axis and the nearest 2 pi multiple.
    got = C.matrix_to_axis_angle(np.eye(3), reference=[6.0, 0, 0, 2.0])
    np.testing.assert_allclose(got, [2 * np.pi, 0, 0, 1], atol=1e-15)


def test_axis_angle_continuous_spin_keeps_growing():
    n = 241
    angle = np.linspace(0, 8 * np.pi, n)           # four turns, passes identity 5 times
    axis = np.array([0.2, -0.4, 0.9]) / np.linalg.norm([0.2, -0.4, 0.9])
    aa = np.column_stack([angle, np.broadcast_to(axis, (n, 3))])
    r = Rotation.from_rotvec(angle[:, None] * axis).as_matrix()
    got = C.axis_angle_continuous(r, start=aa[0])
    np.testing.assert_allclose(got, aa, atol=1e-10)
    back = C.axis_angle_continuous(r[::-1], start=aa[-1])
    np.testing.assert_allclose(back, aa[::-1], atol=1e-10)


def test_axis_angle_continuous_varying_axis(rng):
    t = np.linspace(0, 1, 300)
    angle = 1.0 + 9.0 * t
    axis = np.column_stack([np.cos(t), np.sin(t), 0.5 + 0 * t])
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    r = Rotation.from_rotvec(angle[:, None] * axis).as_matrix()
    got = C.axis_angle_continuous(r)
    np.testing.assert_allclose(got[:, 0], angle, atol=1e-10)
    np.testing.assert_allclose(got[:, 1:], axis, atol=1e-10)


# ---------------------------------------------------------------- dispatch and rigid


@pytest.mark.parametrize("mode", [*ORDERS, "QUATERNION", "AXIS_ANGLE"])
def test_rotation_mode_dispatch_round_trip(mode, rng):
    rot = Rotation.from_rotvec(np.outer(np.linspace(0, 5 * np.pi, 200), [0.6, 0.0, 0.8]))
    r = rot.as_matrix()
    vals = C.matrix_to_rotation(r, mode)
    assert vals.shape == (200, C.rotation_size(mode))
    np.testing.assert_allclose(C.rotation_to_matrix(vals, mode), r, atol=1e-12)
    # Continuous: consecutive channel values close (the rotation step is 0.08 rad; Euler
    # rates can be a few times larger than the rotation rate, but never a 2 pi wrap).
    bound = 0.2 if mode in ("QUATERNION", "AXIS_ANGLE") else 1.0
    assert np.abs(np.diff(vals, axis=0)).max() < bound


def test_compose_decompose():
    rng = np.random.default_rng(1)
    loc = rng.normal(size=(10, 3))
    r = Rotation.random(10, random_state=2).as_matrix()
    s = rng.uniform(0.2, 3, (10, 3))
    p = C.compose_rigid(loc, r)
    assert p.shape == (10, 4, 4)
    np.testing.assert_allclose(p[:, 3], np.tile([0, 0, 0, 1.0], (10, 1)))
    l2, r2 = C.decompose_rigid(p)
    np.testing.assert_allclose(l2, loc)
    np.testing.assert_allclose(r2, r)
    m = C.compose_trs(loc, r, s)
    np.testing.assert_allclose(m[:, :3, :3], r @ (s[:, :, None] * np.eye(3)), atol=1e-15)
    l3, r3, s3 = C.decompose_trs(m)
    np.testing.assert_allclose(l3, loc)
    np.testing.assert_allclose(r3, r, atol=1e-15)
    np.testing.assert_allclose(s3, s, atol=1e-15)
