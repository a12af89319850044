"""choose_model: the fit model chosen for the user (liesub_addon.core.model)."""

import numpy as np
import pytest
from test_fit import camera  # shared motions
from test_overhang import BSPLINE5, dense_past, fitted_through_crops, known_controls

from liesub_addon.core import fit_controls, get_scheme, refine_keys, refine_many
from liesub_addon.core.groups import SO3
from liesub_addon.core.model import (
    Model,
    candidates,
    choose_model,
    numbers_per_control,
    numbers_stored,
)

H = 8.0  # frames between known controls: 3 rounds put the refined poses on whole frames
TOL = (1e-3, np.radians(0.5))


def random_controls(rng, m, spread=0.6):
    """``m`` random rigid poses: rotation vectors of ``spread`` radians per axis, locations
    of a metre per axis: sharp motion between them."""
    from scipy.spatial.transform import Rotation

    C = np.tile(np.eye(4), (m, 1, 1))
    C[:, :3, :3] = Rotation.from_rotvec(rng.normal(0.0, spread, (m, 3))).as_matrix()
    C[:, :3, 3] = rng.normal(0.0, 1.0, (m, 3))
    return C


def worst(A, B):
    """Worst translation and rotation distance between pose arrays."""
    rot = SO3.log(np.matmul(np.swapaxes(A[:, :3, :3], -1, -2), B[:, :3, :3]))
    return (float(np.linalg.norm(A[:, :3, 3] - B[:, :3, 3], axis=1).max()),
            float(np.linalg.norm(rot, axis=1).max()))


# ------------------------------------------------------------------- numbers stored


def test_numbers_per_control_counts_the_frame_and_the_pose_as_written():
    assert numbers_per_control() == 1 + 4 + 3          # quaternion and location
    assert numbers_per_control("QUATERNION") == 8
    assert numbers_per_control("XYZ") == 1 + 3 + 3     # Euler angles
    assert numbers_per_control("AXIS_ANGLE") == 8
    assert numbers_per_control("ZXY", scale=True) == 10
    assert numbers_stored(17) == 136 and numbers_stored(17, "XYZ") == 119


def test_candidates_cover_groups_ends_and_schemes():
    models = candidates()
    assert {m.group for m in models} == {"SE3", "SO3xR3"}
    assert {m.end_mode for m in models} == {"reflect", "extrapolate", "overhang"}
    assert {(m.scheme, m.degree) for m in models} == {
        ("four_point", 3), ("cubic_bspline", 3), ("bspline", 5)}
    assert all(m.ends == "reflect" for m in models if m.scheme != "four_point")
    # the Blender fit's old defaults are one of them
    assert Model("four_point", 3, "SO3xR3", "extrapolate", 1, 3) in models
    closed = candidates(closed=True)
    assert len(closed) == 6 and all(m.overhang == 0 for m in closed)


# ------------------------------------------------------------------- exact refinements

MODELS = [  # scheme, group, ends, closed
    (scheme, group, ends, closed)
    for group in ("SE3", "SO3xR3")
    for scheme, ends in (("four_point", "reflect"), ("four_point", "extrapolate"),
                         ("cubic_bspline", "reflect"), (BSPLINE5, "reflect"))
    for closed in (False, True) if not (closed and ends == "extrapolate")
]


def _model_of(scheme):
    sch = get_scheme(scheme)
    if sch.name == "four_point":
        return "four_point", 3
    return ("cubic_bspline", 3) if sch.name == "cubic_bspline" else ("bspline", 5)


@pytest.mark.parametrize("scheme,group,ends,closed", MODELS, ids=[
    f"{getattr(s, 'name', s)}-{g}-{e}-{'closed' if c else 'open'}" for s, g, e, c in MODELS])
def test_exact_refinements_are_recovered_at_the_defaults(rng, scheme, group, ends, closed):
    """Random control poses refined (3 rounds, a control every 8 frames): Auto at its
    defaults finds their model, their count and the poses themselves."""
    m, B = 8, 2
    C = np.stack([random_controls(rng, m) for _ in range(B)])
    T = np.tile(np.arange(m) * H, (B, 1))
    period = [m * H] * B if closed else None
    out = refine_many(T, C, np.ones((B, m, 3)), scheme, 3, group, closed, period, ends=ends)
    for b, r in enumerate(out):
        t, D = (r.times[:-1], r.poses[:-1]) if closed else (r.times, r.poses)
        choice = choose_model(t, D, closed=closed, period=m * H if closed else None)
        fit = choice.fit
        assert fit.count == m and choice.exact and fit.met
        np.testing.assert_allclose(fit.times, T[b], atol=1e-9)
        np.testing.assert_allclose(fit.poses, C[b], atol=1e-6)
        name, degree = _model_of(scheme)
        assert (choice.model.scheme, choice.model.degree, choice.model.group,
                choice.model.rounds, choice.model.overhang) == (name, degree, group, 3, 0)
        if not closed and name == "four_point":
            assert choice.model.ends == ends
        assert choice.numbers == m * numbers_per_control()
        assert "refinement of 8 control poses" in choice.reason


@pytest.mark.parametrize("scheme,rounds,group", [("four_point", 2, "SE3"),
                                                 ("cubic_bspline", 4, "SO3xR3")])
def test_exact_refinements_at_other_rounds_are_recovered(rng, scheme, rounds, group):
    m = 7
    C = random_controls(rng, m)
    T = np.arange(m) * 2.0 ** rounds
    r = refine_keys(T, C, np.ones((m, 3)), scheme, rounds, group)
    choice = choose_model(r.times, r.poses)
    assert choice.fit.count == m and choice.model.rounds == rounds
    assert choice.model.group == group
    np.testing.assert_allclose(choice.fit.poses, C, atol=1e-6)


def test_exact_refinement_past_the_ends_is_recovered(rng):
    """The middle of a refinement (its first and last control outside the dense frames):
    found with one control past each end."""
    m, k = 9, 1
    T = 5.0 + H * (np.arange(m) - k)
    C, V = known_controls(rng, m, "SO3xR3")
    t, D, Vd = dense_past(T, C, V, "cubic_bspline", "SO3xR3", T[k], T[-1 - k])
    choice = choose_model(t, D, differences=Vd, group="SO3xR3")
    assert choice.fit.count == m and choice.model.overhang == k and choice.exact
    np.testing.assert_allclose(choice.fit.poses, C, atol=1e-6)


def test_exact_refinement_with_noise_read_on_it_is_still_recovered(rng):
    """Above the noise: the noise estimate may read sharp exact motion as jitter and raise
    the tolerance; the exact refinement is found all the same (its error is ~0)."""
    m = 8
    C = random_controls(rng, m)
    r = refine_keys(np.arange(m) * H, C, np.ones((m, 3)), "four_point", 3, "SE3")
    choice = choose_model(r.times, r.poses, above_noise=True)
    assert choice.fit.count == m
    np.testing.assert_allclose(choice.fit.poses, C, atol=1e-6)


# ------------------------------------------------------------------- against fixed models


def prop(n):
    """A translating prop that spins twice about the world's z axis with a small wobble."""
    from scipy.spatial.transform import Rotation

    u = np.linspace(0.0, 1.0, n)
    wobble = Rotation.from_euler("xyz", np.stack([0.2 * np.sin(2 * np.pi * u),
                                                  0.1 * np.cos(2 * np.pi * u), 0 * u], 1))
    spin = Rotation.from_rotvec(np.outer(4 * np.pi * u, [0.0, 0.0, 1.0]))
    P = np.tile(np.eye(4), (n, 1, 1))
    P[:, :3, :3] = (spin * wobble).as_matrix()
    P[:, :3, 3] = np.stack([5 * u, np.sin(2 * np.pi * u), 0.5 * u * u], axis=1)
    return np.arange(n, dtype=np.float64), P


@pytest.mark.parametrize("motion", ["camera", "prop"])
def test_auto_stores_no_more_than_any_fixed_candidate(motion):
    """Every candidate model fitted on its own (fit_controls, 3 rounds) stores at least as
    many numbers as Auto's choice, and Auto's controls, refined as the Blender layer
    plays them, hold the tolerance on every dense frame."""
    t, D = camera(240) if motion == "camera" else prop(600)  # prop: the screen subsamples
    choice = choose_model(t, D, tolerance=TOL)
    assert choice.fit.met
    for model in candidates():
        fit = fit_controls(t, D, model.core_scheme(), 3, model.group, tolerance=TOL,
                           ends=model.ends, overhang=model.overhang)
        if fit.met:
            assert choice.numbers <= fit.count * numbers_per_control(), model.label()
    # the old defaults of the Blender fit, beaten here
    old = fit_controls(t, D, "four_point", 3, "SO3xR3", tolerance=TOL, ends="extrapolate",
                       overhang=1)
    assert choice.fit.count < old.count
    m = choice.model
    out, at = fitted_through_crops(choice.fit, t, m.core_scheme(), m.group, m.ends) \
        if m.rounds == 3 else _played(choice.fit, t, m)
    err = worst(at, D)
    assert err[0] <= TOL[0] * (1 + 1e-9) and err[1] <= TOL[1] * (1 + 1e-9)
    # the record names every candidate tried, the chosen one among them
    rec = choice.record()
    assert rec["count"] == choice.fit.count and rec["numbers"] == choice.numbers
    assert any(c["count"] == choice.fit.count and c["rounds"] == m.rounds
               and c["scheme"] == m.scheme for c in rec["candidates"])
    assert choice.model.label() in choice.reason


def _played(fit, t, model):
    """``fitted_through_crops`` at the model's rounds."""
    from liesub_addon.core import resample
    from liesub_addon.core.holds import refine_pieces

    out = refine_pieces([(fit.times, fit.poses, np.ones((fit.count, 3)), fit.differences)],
                        model.core_scheme(), model.rounds, model.group, placement="frames",
                        breaks=[t[fit.splits]], crops=[(t[0], t[-1])], ends=model.ends)[0]
    return out, resample(out.times, out.poses, t, model.group, differences=out.differences)


def test_a_given_count_takes_the_smallest_error(rng):
    t, D = camera(121)
    choice = choose_model(t, D, tolerance=TOL, count=12)
    assert choice.fit.count == 12
    for model in candidates():
        fit = fit_controls(t, D, model.core_scheme(), 3, model.group, tolerance=TOL,
                           ends=model.ends, overhang=model.overhang, count=12)
        e = max(fit.error_translation / TOL[0], fit.error_rotation / TOL[1])
        assert choice.trials and min(tr.error for tr in choice.trials
                                     if tr.model == choice.model) <= e * (1 + 1e-6)
