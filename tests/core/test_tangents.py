"""key_slopes and bezier_handles: tangents of keyed channel values from the keys alone."""

import numpy as np
import pytest

from liesub_addon.core.tangents import bezier_handles, key_slopes, seam_signs


def uneven(n, span=10.0, wobble=0.3):
    """n increasing, smoothly uneven times on [0, span]."""
    u = np.linspace(0.0, 2 * np.pi, n)
    return span * (u + wobble * np.sin(u)) / (2 * np.pi)


def bezier(p0, p1, p2, p3, u):
    u = np.asarray(u)[:, None]
    return ((1 - u) ** 3 * p0 + 3 * (1 - u) ** 2 * u * p1 + 3 * (1 - u) * u ** 2 * p2
            + u ** 3 * p3)


def test_quadratics_are_exact_on_uneven_times_ends_included(rng):
    t = np.sort(rng.uniform(0, 10, 9))
    t = t[np.concatenate(([True], np.diff(t) > 0.05))]
    a, b, c = rng.normal(size=(3, 4))
    v = np.outer(t ** 2, a) + np.outer(t, b) + c
    np.testing.assert_allclose(key_slopes(t, v), 2 * np.outer(t, a) + b, rtol=1e-10,
                               atol=1e-10)


def test_two_keys_take_the_secant():
    d = key_slopes([1.0, 3.0], [[0.0, 5.0], [4.0, 1.0]])
    np.testing.assert_allclose(d, [[2.0, -2.0], [2.0, -2.0]])


@pytest.mark.parametrize("closed", [False, True])
def test_second_order_on_uneven_times(closed):
    """Halving the steps divides the slope error by about 4, at the ends too."""
    errors = []
    for n in (33, 65, 129):
        t = uneven(n)
        if closed:
            v = np.sin(2 * np.pi * t / 10.0)
            exact = 2 * np.pi / 10.0 * np.cos(2 * np.pi * t / 10.0)
        else:
            v = np.sin(0.7 * t)
            exact = 0.7 * np.cos(0.7 * t)
        errors.append(np.abs(key_slopes(t, v, closed=closed) - exact).max())
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all((ratios > 3.5) & (ratios < 4.6)), ratios


def periodic_extension(t, v, signs):
    """The keys of three periods (offsets and signs applied), closing keys dropped."""
    period = t[-1] - t[0]
    offset = v[-1] - signs * v[0]
    one_t, one_v = t[:-1], v[:-1]
    before = (one_t - period, signs * (one_v - offset))
    after = (one_t + period, signs * one_v + offset)
    return (np.concatenate((before[0], one_t, after[0], [t[-1] + period])),
            np.concatenate((before[1], one_v, after[1], [signs * v[-1] + offset])))


@pytest.mark.parametrize("case", ["repeat", "spin", "sign"])
def test_closed_slopes_are_those_of_the_periodic_extension(rng, case):
    """A closed sequence's slopes, the seam included, are the interior slopes of the same
    keys repeated over three periods (a spin repeats with an offset of whole turns; a
    quaternion component whose closing key has the other sign repeats negated)."""
    t = np.cumsum(rng.uniform(0.5, 2.0, 12))
    period = t[-1] - t[0]
    phase = 2 * np.pi * (t - t[0]) / period
    v = np.stack([np.sin(phase) + 0.2 * np.cos(2 * phase), np.cos(phase),
                  rng.normal(size=12)], axis=1)
    v[-1] = v[0]
    signs = np.ones(3)
    if case == "spin":
        v[:, 0] += 2 * np.pi * 2 * (t - t[0]) / period        # two turns per period
        v[-1, 0] = v[0, 0] + 4 * np.pi
    elif case == "sign":
        signs = np.array([-1.0, -1.0, 1.0])
        v[-1] = signs * v[0]
    d = key_slopes(t, v, closed=True, signs=signs)
    et, ev = periodic_extension(t, v, signs)
    de = key_slopes(et, ev)[11:23]
    np.testing.assert_allclose(d[:-1], de[:11], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(d[-1], signs * d[0], rtol=0, atol=0)   # one tangent
    assert np.abs(d[0] - key_slopes(t, v)[0]).max() > 1e-3    # not the open rule


def test_a_batch_is_its_sequences_one_by_one(rng):
    lens = [2, 5, 3, 9, 4, 2]
    closed = [False, True, True, False, True, False]
    seqs, signs = [], []
    for m, c in zip(lens, closed, strict=True):
        t = np.cumsum(rng.uniform(0.1, 3.0, m)) + rng.normal() * 10
        v = rng.normal(size=(m, 4))
        s = np.where(rng.random(4) < 0.5, -1.0, 1.0)
        if c:
            v[-1] = s * v[0]
        seqs.append((t, v))
        signs.append(s)
    t = np.concatenate([q[0] for q in seqs])
    v = np.concatenate([q[1] for q in seqs])
    d = key_slopes(t, v, lens, closed, np.array(signs))
    left, right = bezier_handles(t, v, lens, closed, np.array(signs))
    at = 0
    for (ti, vi), c, s in zip(seqs, closed, signs, strict=True):
        m = len(ti)
        np.testing.assert_array_equal(d[at:at + m], key_slopes(ti, vi, closed=c, signs=s))
        one = bezier_handles(ti, vi, closed=c, signs=s)
        np.testing.assert_array_equal(left[at:at + m], one[0])
        np.testing.assert_array_equal(right[at:at + m], one[1])
        at += m


def test_handles_make_a_c1_curve_that_is_the_hermite_cubic(rng):
    t = uneven(11, wobble=0.5)
    v = np.stack([np.sin(t), np.exp(0.2 * t)], axis=1)
    d = key_slopes(t, v)
    left, right = bezier_handles(t, v)
    # a third of the steps, on the tangent
    np.testing.assert_allclose(right[:-1, 0, 0] - t[:-1], np.diff(t) / 3)
    np.testing.assert_allclose(t[1:] - left[1:, 0, 0], np.diff(t) / 3)
    np.testing.assert_allclose(left[0, 0, 0], t[0] - (t[1] - t[0]) / 3)
    np.testing.assert_allclose(right[-1, 0, 0], t[-1] + (t[-1] - t[-2]) / 3)
    lhs = (v - left[..., 1]) / (t[:, None] - left[..., 0])
    rhs = (right[..., 1] - v) / (right[..., 0] - t[:, None])
    np.testing.assert_allclose(lhs, d, rtol=1e-12)
    np.testing.assert_allclose(rhs, d, rtol=1e-12)
    # Each segment: time linear in the parameter, values the cubic Hermite interpolant.
    u = np.linspace(0, 1, 7)
    h00, h10 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u
    h01, h11 = -2 * u**3 + 3 * u**2, u**3 - u**2
    for i in range(len(t) - 1):
        h = t[i + 1] - t[i]
        for j in range(v.shape[1]):
            curve = bezier(np.array([t[i], v[i, j]]), right[i, j], left[i + 1, j],
                           np.array([t[i + 1], v[i + 1, j]]), u)
            np.testing.assert_allclose(curve[:, 0], t[i] + h * u, rtol=1e-12)
            hermite = (h00 * v[i, j] + h10 * h * d[i, j] + h01 * v[i + 1, j]
                       + h11 * h * d[i + 1, j])
            np.testing.assert_allclose(curve[:, 1], hermite, rtol=1e-12, atol=1e-12)


def between_keys_errors(n):
    """Largest error between the keys of a sine, of the chord and of the Hermite cubic on
    the keys' slopes, at n uneven keys."""
    t = uneven(n)
    d = key_slopes(t, np.sin(t))
    u = np.linspace(0.05, 0.95, 19)[:, None]
    h = np.diff(t)
    v0, v1, d0, d1 = np.sin(t[:-1]), np.sin(t[1:]), d[:-1], d[1:]
    exact = np.sin(t[:-1] + h * u)
    chord = v0 + (v1 - v0) * u
    cubic = ((2 * u**3 - 3 * u**2 + 1) * v0 + (u**3 - 2 * u**2 + u) * h * d0
             + (-2 * u**3 + 3 * u**2) * v1 + (u**3 - u**2) * h * d1)
    return np.abs(chord - exact).max(), np.abs(cubic - exact).max()


def test_bezier_between_keys_converges_an_order_faster_than_linear():
    """Between keys of a smooth curve the chord errs by O(h^2), the Hermite cubic on the
    three-point slopes by O(h^3) (the one-sided ends included): halving the steps divides
    the errors by about 4 and 8, and at 128 keys the cubic is over 10x closer."""
    (l1, b1), (l2, b2), (l3, b3) = (between_keys_errors(n) for n in (33, 65, 129))
    assert 3.5 < l1 / l2 < 4.5 and 3.5 < l2 / l3 < 4.5
    assert b1 / b2 > 7 and b2 / b3 > 7
    assert b3 * 10 < l3


@pytest.mark.parametrize("args, match", [
    (([0.0, 1.0, 2.0], [[0.0], [1.0]]), "values must have shape"),
    (([0.0, 1.0, 2.0], [0.0, 1.0, 2.0], [2, 2]), "lengths must add up"),
    (([0.0, 1.0, 2.0], [0.0, 1.0, 2.0], [1, 2]), "at least 2 keys"),
    (([0.0, 1.0, 1.0], [0.0, 1.0, 2.0]), "times must increase"),
])
def test_bad_input_is_refused(args, match):
    with pytest.raises(ValueError, match=match):
        key_slopes(*args)


def test_times_may_go_back_between_sequences():
    d = key_slopes([5.0, 6.0, 0.0, 2.0], [0.0, 1.0, 0.0, 1.0], [2, 2])
    np.testing.assert_allclose(d, [1.0, 1.0, 0.5, 0.5])


# ------------------------------------------------------------------------- seam signs
def closings(mode, first, rng):
    """Closing channel values of the same rotations as ``first`` (B, nr), in every way a
    continuous conversion can close a cycle, and the signs each one needs."""
    out = []
    b = len(first)
    turns = 2 * np.pi * rng.integers(-2, 3, size=(b, first.shape[1]))
    if mode == "QUATERNION":
        out += [(first, 1.0), (-first, -1.0)]
    elif mode == "AXIS_ANGLE":
        spin = first.copy()
        spin[:, 0] += turns[:, 0]
        out += [(spin, 1.0), (-spin, -1.0)]
    else:
        i, j, k = ("XYZ".index(c) for c in mode)
        other = first.copy()
        other[:, i] += np.pi
        other[:, j] = np.pi - other[:, j]
        other[:, k] += np.pi
        out += [(first + turns, None), (other + turns, j)]
    return out


@pytest.mark.parametrize("mode", ["XYZ", "ZXY", "YZX", "QUATERNION", "AXIS_ANGLE"])
def test_seam_signs_continue_the_values_through_the_same_rotations(rng, mode):
    """The map x -> sign * x + (closing - sign * first) that seam_signs implies takes any
    channel values to values of the same rotation (so the periodic extension is one)."""
    from liesub_addon.core import conversions as conv

    first = conv.matrix_to_rotation(conv.quaternion_to_matrix(rng.normal(size=(6, 4))),
                                    mode)
    for closing, expect in closings(mode, first, rng):
        signs = seam_signs(mode, first, closing)
        if expect is None:
            assert np.all(signs == 1.0)
        elif isinstance(expect, float):
            assert np.all(signs == expect)
        else:
            assert np.all(signs[:, expect] == -1.0) and np.sum(signs == -1.0) == len(first)
        offset = closing - signs * first
        x = conv.matrix_to_rotation(conv.quaternion_to_matrix(rng.normal(size=(6, 4))), mode)
        np.testing.assert_allclose(conv.rotation_to_matrix(signs * x + offset, mode),
                                   conv.rotation_to_matrix(x, mode), atol=1e-12)


def test_seam_signs_refuse_an_unknown_mode():
    with pytest.raises(ValueError, match="unknown rotation mode"):
        seam_signs("XZZ", np.zeros((1, 3)), np.zeros((1, 3)))
