"""The fast fit: block-banded normal equations and their solve, the refinement's basis kept
as a band, batched fits of many items (equal to one-at-a-time fits), progress and cancel.

Each fast path is checked against the dense computation it replaces, on the models and
motions the fit really builds."""

import numpy as np
import pytest
from test_fit import camera  # the smooth camera path over frames 0 .. n - 1

from liesub_addon.core import (
    FitCancelled,
    _banded,
    _fit_piece,
    _fit_solver,
    fit_controls,
    fit_many,
    get_scheme,
)
from liesub_addon.core.subdivide import subdivide

SCHEMES = [(get_scheme("four_point"), "extrapolate", 3), (get_scheme("cubic_bspline"),
                                                           "reflect", 3),
           (get_scheme("bspline", degree=5), "reflect", 5), (get_scheme("six_point"),
                                                              "reflect", 2)]


def _dense(Jl, cols, r, nf):
    n, nc, dof, k = Jl.shape
    J = np.zeros((n * k, nf * dof))
    for j in range(n):
        for c in range(nc):
            if cols[j, c] >= 0:
                J[j * k:(j + 1) * k, cols[j, c] * dof:(cols[j, c] + 1) * dof] += Jl[j, c].T
    return J.T @ J, J.T @ r.ravel()


@pytest.mark.parametrize("nf,s,dof", [(10, 3, 6), (7, 4, 3), (1, 2, 6), (13, 5, 6), (9, 1, 6)])
def test_banded_normal_equations_and_solve_match_the_dense_ones(nf, s, dof):
    rng = np.random.default_rng(nf * 10 + s)
    n = 3 * nf
    cols = np.minimum(np.arange(n) // 3, nf - 1)[:, None] + np.arange(s)[None]
    cols = np.where(cols < nf, cols, -1)
    Jl, r = rng.normal(size=(n, s, dof, 6)), rng.normal(size=(n, 6))
    B, g = _banded.banded_normal_equations(Jl, cols, r, nf, s)
    A, gd = _dense(Jl, cols, r, nf)
    np.testing.assert_allclose(g, gd, atol=1e-10)
    np.testing.assert_allclose(_banded.banded_diagonal(B), np.diag(A), atol=1e-10)
    x = rng.normal(size=nf * dof)
    np.testing.assert_allclose(_banded.banded_matvec(B, x), A @ x, atol=1e-10)
    add = np.abs(rng.normal(size=nf * dof)) + 0.1
    want = np.linalg.solve(A + np.diag(add), gd)
    np.testing.assert_allclose(_banded.solve_banded(B, add, gd), want, rtol=1e-8, atol=1e-10)
    # batched: two systems in one pass, each its own answer
    two = _banded.solve_banded(np.stack([B, 2 * B]), np.stack([add, add]), np.stack([gd, gd]))
    np.testing.assert_allclose(two[0], want, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(two[1], np.linalg.solve(2 * A + np.diag(add), gd), rtol=1e-8,
                               atol=1e-10)


@pytest.mark.parametrize("scheme,ends,rounds", SCHEMES, ids=lambda x: getattr(x, "name", x))
def test_the_banded_basis_is_the_dense_basis(scheme, ends, rounds):
    m = 57
    basis = subdivide(np.eye(m), scheme, rounds, "Rn", False, ends=ends)
    rng = np.random.default_rng(3)
    idx = np.sort(rng.integers(0, len(basis) - 1, 300))
    s = rng.random(300)
    s[:20] = 0.0
    want = basis[idx] * (1 - s)[:, None] + basis[idx + 1] * s[:, None]
    dep_want = (np.abs(basis[idx]) > 1e-14) | (np.abs(basis[idx + 1]) > 1e-14)
    lo, band, dep = _banded.impulse_band(subdivide, m, scheme, rounds, ends, idx, s)
    got = np.zeros_like(want)
    dep_got = np.zeros(want.shape, dtype=bool)
    cols = lo[:, None] + np.arange(band.shape[1])
    ok = (cols >= 0) & (cols < m)
    rows = np.broadcast_to(np.arange(len(idx))[:, None], cols.shape)
    np.add.at(got, (rows[ok], cols[ok]), band[ok])
    dep_got[rows[ok], cols[ok]] |= dep[ok]
    np.testing.assert_allclose(got, want, atol=1e-15)
    np.testing.assert_array_equal(dep_got, dep_want)
    assert band.shape[1] < m / 2  # a band indeed, not the dense rows


def _wavy(n=300):
    """A motion that needs many controls (so that the banded paths are taken)."""
    from liesub_addon.core.groups import SE3

    u = np.arange(n) / n * 6
    xi = np.stack([np.sin(6 * u) * 1.2, np.cos(4 * u), u * 3, np.sin(5 * u) * 0.3, u * 0.5,
                   np.cos(7 * u) * 0.2], axis=1)
    return np.arange(n, dtype=float), SE3.exp(xi)


@pytest.mark.parametrize("kw", [
    dict(scheme="four_point", ends="extrapolate", overhang=1, group="SO3xR3"),
    dict(scheme="cubic_bspline", group="SE3"),
    dict(scheme=get_scheme("bspline", degree=5), rounds=5, overhang=2, group="SO3xR3"),
    dict(scheme="cubic_bspline", group="SO3xR3", spacing="adaptive")], ids=str)
def test_fits_with_the_banded_model_equal_the_dense_fits(monkeypatch, kw):
    t, P = _wavy()
    used = []
    band = _banded.impulse_band

    def spy(*a, **k):
        used.append(band(*a, **k))
        return used[-1]

    monkeypatch.setattr(_fit_solver, "impulse_band", spy)
    monkeypatch.setattr(_fit_solver, "_LAYOUTS", {})  # no layout of an earlier fit
    fast = fit_controls(t, P, **kw)
    assert any(u is not None for u in used)  # the band was taken
    monkeypatch.setattr(_fit_solver, "impulse_band", lambda *a, **k: None)
    monkeypatch.setattr(_fit_solver, "_LAYOUTS", {})

    # dense normal equations as well: the open model's banded solve replaced by the dense one
    monkeypatch.setattr(_fit_solver, "solve_banded", _dense_solve)
    slow = fit_controls(t, P, **kw)
    monkeypatch.setattr(_fit_solver, "_BANDED", False)  # the dense normal equations
    dense = fit_controls(t, P, **kw)
    assert dense.count == fast.count
    np.testing.assert_allclose(fast.poses, dense.poses, atol=1e-6)
    assert fast.met and slow.met
    assert fast.count == slow.count
    # the same solve up to rounding (which the solver's steps carry on)
    np.testing.assert_allclose(fast.poses, slow.poses, atol=1e-6)
    np.testing.assert_allclose(fast.errors_translation, slow.errors_translation, atol=1e-7)


def _dense_solve(B, add, g):
    if B.ndim > 4:  # a batch: each on its own
        return np.stack([_dense_solve(b, a, x) for b, a, x in zip(B, add, g, strict=True)])
    return np.linalg.solve(_dense_of(B) + np.diag(add), g)


def _dense_of(B):
    nf, s, dof, _ = B.shape
    A = np.zeros((nf * dof, nf * dof))
    for i in range(nf):
        for o in range(s):
            if i + o < nf:
                A[i * dof:(i + 1) * dof, (i + o) * dof:(i + o + 1) * dof] = B[i, o]
                A[(i + o) * dof:(i + o + 1) * dof, i * dof:(i + 1) * dof] = B[i, o].T
    return A


def test_models_of_equal_times_share_one_layout(monkeypatch):
    """Items with the same dense times (the bones of one capture) reuse the layout of the
    refined times and the basis; the fits equal fits without the shared layout."""
    t, P = _wavy(200)
    Q = P.copy()
    Q[:, :3, 3] *= 1.5
    monkeypatch.setattr(_fit_solver, "_LAYOUTS", {})
    calls = []
    layout = _fit_solver.PieceModel._layout

    def spy(self, *a):
        calls.append(1)
        return layout(self, *a)

    monkeypatch.setattr(_fit_solver.PieceModel, "_layout", spy)
    first = fit_controls(t, P)
    built = len(calls)
    again = fit_controls(t, Q)
    assert len(calls) - built < built  # the second item reuses layouts of the first
    monkeypatch.setattr(_fit_solver, "_LAYOUTS", {})
    alone = fit_controls(t, Q)
    assert again.count == alone.count and first.met
    np.testing.assert_array_equal(again.poses, alone.poses)


def test_fit_many_equals_one_at_a_time_fits():
    t, P = camera(200)
    t2, P2 = _wavy(160)
    items = [dict(times=t, poses=P, label="camera"),
             dict(times=t2, poses=P2, label="wavy", scheme="four_point", ends="extrapolate"),
             dict(times=t[:120], poses=P[:120], closed=True, label="loop")]
    common = dict(group="SO3xR3", tolerance=(1e-3, np.radians(0.5)))
    seen = []
    many = fit_many(items, progress=seen.append, **common)
    for item, got in zip(items, many, strict=True):
        args = {k: v for k, v in item.items() if k != "label"}
        one = fit_controls(**{**common, **args})
        assert got.count == one.count
        np.testing.assert_array_equal(got.poses, one.poses)
        np.testing.assert_array_equal(got.times, one.times)
        assert got.closed == one.closed
    assert seen == sorted(seen) and seen[-1] == pytest.approx(1.0) and seen[0] > 0


def test_fit_many_names_the_item_that_fails():
    t, P = camera(50)
    bad = P.copy()
    bad[7, 0, 3] = np.nan
    with pytest.raises(ValueError, match="hand: .*NaN"):
        fit_many([dict(times=t, poses=P, label="head"), dict(times=t, poses=bad,
                                                             label="hand")])


@pytest.mark.parametrize("after", [0, 3])
def test_cancel_stops_the_fit_with_nothing_returned(after):
    t, P = _wavy(300)
    asked = []

    def cancel():
        asked.append(1)
        return len(asked) > after

    with pytest.raises(FitCancelled):
        fit_controls(t, P, cancel=cancel)
    assert len(asked) == after + 1  # stopped at the first True
    with pytest.raises(FitCancelled):
        fit_many([dict(times=t, poses=P)], cancel=lambda: True)


def test_a_cancel_that_never_fires_changes_nothing():
    t, P = camera(120)
    plain = fit_controls(t, P)
    asked = []
    watched = fit_controls(t, P, cancel=lambda: asked.append(1) and False,
                           progress=asked.append)
    assert watched.count == plain.count and len(asked) > 2
    np.testing.assert_array_equal(watched.poses, plain.poses)


def _walk(n=128, phase=0.3):
    """A hips-like walk (sway, bob and travel) over frames 0 .. n - 1."""
    t = np.arange(float(n))
    a = 0.4 * np.sin(t / 12 + phase)
    P = np.tile(np.eye(4), (n, 1, 1))
    P[:, 0, 0] = P[:, 1, 1] = np.cos(a)
    P[:, 0, 1], P[:, 1, 0] = -np.sin(a), np.sin(a)
    P[:, 0, 3], P[:, 2, 3] = t / 60, 0.05 * np.sin(t / 6 + phase)
    return t, P


@pytest.mark.parametrize("scheme,ends", [("four_point", "extrapolate"),
                                         ("cubic_bspline", "reflect")])
def test_a_capped_search_tries_its_cap_first(monkeypatch, scheme, ends):
    """The search without the overhang, capped below the overhanging fit's count, solves
    the cap first: where the cap fails no uniform count below it is solved (only the
    counts whose control times fall on frames are screened), and the fit is the same."""
    t, P = _walk()  # 127 intervals, prime: no count but 2 has its control times on frames
    built = []
    init = _fit_solver.PieceModel.__init__

    def spy(self, ctx, piece, m, T=None):
        built.append((m, "lead" in piece or "trail" in piece))
        init(self, ctx, piece, m, T)

    monkeypatch.setattr(_fit_solver.PieceModel, "__init__", spy)
    runs = {}
    for first in (False, True):
        monkeypatch.setattr(_fit_piece, "_CAP_FIRST", first)
        built.clear()
        runs[first] = (fit_controls(t, P, scheme, 3, "SO3xR3", ends=ends, overhang=1),
                       [m for m, over in built if not over])
    (off, plain_off), (on, plain_on) = runs[False], runs[True]
    assert on.met and on.count == off.count == on.pieces[0].times.size
    np.testing.assert_array_equal(on.poses, off.poses)
    cap = on.count - 1
    assert plain_on[0] == cap and plain_off[0] < cap
    aligned = set(_fit_piece._aligned_counts(t, False, 2, cap))
    assert set(plain_on[1:]) <= aligned and len(plain_on) < len(plain_off)
    assert set(plain_off) - aligned - {cap}  # without the screen: counts below the cap
