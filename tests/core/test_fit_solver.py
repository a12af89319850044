"""The fit's solver in SO(3) x R3: rotations refined alone, translations through the
linear weights, and the Jacobian's translation columns taken from those weights.

Each model is the one ``fit_controls`` builds itself (captured while it fits), so the test
covers the pieces, control times, overhang and periodic phase the fit really uses."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_fit import camera, rigid  # the smooth camera path over frames 0 .. n - 1

from liesub_addon.core import _fit_piece, _fit_solver, fit_controls, get_scheme
from liesub_addon.core.groups import SE3, SO3xR3

TOL = (1e-3, np.radians(0.5))
CASES = [("cubic_bspline", "reflect", 1), ("four_point", "extrapolate", 1),
         (get_scheme("bspline", degree=5), "reflect", 2), ("six_point", "reflect", 0),
         ("dfh", "reflect", 0)]


def _name(scheme):
    return scheme if isinstance(scheme, str) else scheme.name


def models_of(monkeypatch, *args, **kwargs):
    """The solver models one ``fit_controls(*args, **kwargs)`` call builds."""
    made = []
    build = _fit_piece.PieceModel

    def record(*a, **k):
        made.append(build(*a, **k))
        return made[-1]

    monkeypatch.setattr(_fit_piece, "PieceModel", record)
    fit_controls(*args, **kwargs)
    monkeypatch.setattr(_fit_piece, "PieceModel", build)
    return made


def periodic_camera(n=240):
    """A closed camera loop: frame ``n`` would repeat frame 0."""
    t, D = camera(n + 1)
    return t[:-1], D[:-1]


def perturbed(model, rng, size=0.05):
    C = model.C0.copy()
    return SO3xR3.compose(C, SO3xR3.exp(rng.normal(0.0, size, (len(C), 6))))


@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("case", CASES, ids=lambda c: _name(c[0]))
def test_split_model_is_the_product_group_refinement(monkeypatch, case, closed):
    scheme, ends, overhang = case
    if closed:
        t, D = periodic_camera()
        kw = dict(closed=True, period=240.0, impacts=False)
    else:
        t, D = camera(241)
        kw = dict(ends=ends, overhang=overhang)
    model = models_of(monkeypatch, t, D, scheme, 3, "SO3xR3", tolerance=TOL, count=14,
                      max_iterations=1, **kw)[-1]
    assert model.split and model.ctx.closed == closed
    rng = np.random.default_rng(7)
    C = np.stack([perturbed(model, rng), perturbed(model, rng)])
    split = model.evaluate(C)
    Q, W = model.refine(C)  # the engine's rounds on the 4x4 product group itself
    full = model._at_frames(SO3xR3, Q, W)
    assert split.shape == full.shape == (2, len(t), 4, 4)
    assert np.abs(split - full).max() < 1e-12
    # and the controls did move the motion: the comparison is not between two rest poses
    assert np.abs(split - model.evaluate(model.C0[None])).max() > 1e-2


def spinning_prop(n=400, turns=10):
    """Ten turns about a wobbling axis while translating: far more than half a turn
    between the controls of a small count."""
    u = np.linspace(0.0, 1.0, n)
    rv = np.stack([0.2 * np.sin(2 * np.pi * u), 0.1 * np.cos(2 * np.pi * u),
                   2 * np.pi * turns * u], axis=1)
    p = np.stack([5 * u, np.sin(2 * np.pi * u), 0.5 * u * u], axis=1)
    return np.arange(n, dtype=np.float64), rigid(Rotation.from_euler("xyz", rv).as_matrix(), p)


def test_split_model_keeps_spins(monkeypatch):
    t, D = spinning_prop()
    model = models_of(monkeypatch, t, D, "cubic_bspline", 3, "SO3xR3", tolerance=TOL,
                      count=14, max_iterations=1, overhang=1)[-1]
    turn = np.linalg.norm(model.Vref[:, :3], axis=1)
    assert turn.max() > 1.2 * np.pi  # well past the principal logarithm's branch
    C = perturbed(model, np.random.default_rng(5), 0.01)[None]
    Q, W = model.refine(C)
    assert np.abs(model.evaluate(C) - model._at_frames(SO3xR3, Q, W)).max() < 1e-12


@pytest.mark.parametrize("case", CASES[:3], ids=lambda c: _name(c[0]))
def test_split_jacobian_matches_differences_on_the_product_group(monkeypatch, case):
    scheme, ends, overhang = case
    t, D = camera(241)
    model = models_of(monkeypatch, t, D, scheme, 3, "SO3xR3", tolerance=TOL, count=12,
                      max_iterations=1, ends=ends, overhang=overhang)[-1]
    ctx = model.ctx
    C = perturbed(model, np.random.default_rng(3), 0.02)
    r = _fit_solver._residual(ctx, model.evaluate(C[None]), D)[0][0]
    h = np.array([1e-6] * 3 + [1e-6 * 8.0] * 3)
    split = _fit_solver._jacobian(ctx, model, D, C, r, h)
    model.split = False  # forward differences of every axis through the 4x4 refinement
    full = _fit_solver._jacobian(ctx, model, D, C, r, h)
    model.split = True
    scale = np.abs(full).max()
    assert scale > 1.0
    # rotation columns: the same differences on the rotations alone
    assert np.abs(split[:, :3] - full[:, :3]).max() < 1e-6 * scale
    # translation columns: exact weights against differences of a linear map
    assert np.abs(split[:, 3:] - full[:, 3:]).max() < 1e-6 * scale
    # the translation columns have no rotation part and the rotation columns no
    # translation part (the product group), both in the exact and in the differenced form
    assert np.abs(full[:, 3:, :, :3]).max() < 1e-6 * scale
    assert np.abs(split[:, :3, :, 3:]).max() == 0.0
    assert np.abs(split[:, 3:, :, 3:]).max() > 1.0


def test_fit_with_and_without_the_split_agree(monkeypatch):
    t, D = camera(400)
    kw = dict(tolerance=TOL, ends="extrapolate", overhang=1)
    fast = fit_controls(t, D, "four_point", 3, "SO3xR3", **kw)
    monkeypatch.setattr(_fit_solver, "SO3xR3", None)  # no model is split
    slow = fit_controls(t, D, "four_point", 3, "SO3xR3", **kw)
    assert fast.met and slow.met
    assert fast.count == slow.count
    assert np.isclose(fast.error_translation, slow.error_translation, rtol=1e-4, atol=1e-9)
    assert np.isclose(fast.error_rotation, slow.error_rotation, rtol=1e-4, atol=1e-12)
    assert np.abs(fast.poses - slow.poses).max() < 1e-6


def test_se3_models_are_not_split(monkeypatch):
    t, D = camera(200)
    model = models_of(monkeypatch, t, D, "cubic_bspline", 3, "SE3", tolerance=TOL,
                      count=10, max_iterations=1)[-1]
    assert model.ctx.G is SE3 and not model.split
