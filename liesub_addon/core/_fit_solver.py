"""The solver of :mod:`.fit`: one piece's model (control times, reference differences,
the refinement sampled at the dense frames, the Jacobian's colouring) and
Levenberg-Marquardt over right perturbations of the free controls.

In SO(3) x R3 the refinement is the scheme on the rotations (in SO(3)) and the linear
scheme on the translations, apart: the model refines the rotations alone and takes the
translations at the dense frames as one fixed linear map of the control translations, so
the Jacobian's translation columns are exact and only its rotation columns are differenced.

The module's internal interface, imported by :mod:`.fit` and :mod:`._fit_piece`:
:class:`FitContext` (the settings of one fit), :class:`PieceModel` (one piece at one control
count), :func:`solve` (Levenberg-Marquardt on a model's free controls) and
:class:`FitCancelled` (public, exported by :mod:`.fit`).
"""

from __future__ import annotations

import numpy as np

from ._banded import banded_diagonal, banded_normal_equations, impulse_band, solve_banded
from .groups import SO3, SO3xR3
from .keys import refine_many, refine_times
from .paths import path_differences, resample
from .subdivide import round_rules as _rules
from .subdivide import run_rounds as _run
from .subdivide import subdivide, subdivide_params

# ----------------------------------------------------------------------------- model
#: Layouts of recent models (:meth:`PieceModel._layout`) by times and settings; bounded.
_LAYOUTS: dict = {}
_LAYOUTS_MAX = 32


def _block_colours(f, s):
    """Colours of ``f`` free controls of which those sharing a frame lie fewer than ``s``
    apart: consecutive blocks of at least ``s`` controls, a control's colour its place in
    its block (each its own colour when fewer than two blocks fit)."""
    blocks = f // s
    if blocks < 2:
        return np.arange(f)
    starts = (np.arange(blocks) * f) // blocks
    return np.arange(f) - starts[np.searchsorted(starts, np.arange(f), "right") - 1]


class PieceModel:
    """Control times, reference differences, refined-time sampling and the Jacobian's
    colouring for one piece and one control count."""

    def __init__(self, ctx, piece, m, T=None):
        refine_many, resample, path_differences, subdivide, _ = ctx.api
        t, D, Vd, closed = piece["t"], piece["D"], piece["V"], ctx.closed
        # controls past the piece's first / last dense frame (see fit_controls' overhang)
        before, after = (0, 0) if closed else (piece.get("lead", 0), piece.get("trail", 0))
        m = m if T is None else len(T) + before + after
        self.ctx, self.m = ctx, m
        self.before, self.after = before, after
        G = ctx.G
        if closed:  # phased so that the first refined pose falls on the first dense frame
            lead = ctx.api[4](m, ctx.scheme, ctx.rounds, closed=True)[0]
            T = t[0] + ctx.period * (np.arange(m) - lead) / m
            tt = np.append(t, t[0] + ctx.period)
            DD = np.concatenate((D, D[:1]))
        else:
            T = np.linspace(t[0], t[-1], m - before - after) if T is None else T
            # overhanging controls at the spacing of the end intervals
            T = np.concatenate((T[0] - (T[1] - T[0]) * np.arange(before, 0, -1), T,
                                T[-1] + (T[-1] - T[-2]) * np.arange(1, after + 1)))
            tt, DD = t, D
        self.T = T
        ends = np.append(T, T[0] + ctx.period) if closed else T
        # the dense path sampled finely over every control interval: its differences
        per = np.searchsorted(tt, ends[1:]) - np.searchsorted(tt, ends[:-1])
        k = 2 * int(per.max()) + 3
        u = np.linspace(0.0, 1.0, k)
        st = ends[:-1, None] + (ends[1:] - ends[:-1])[:, None] * u
        st[:, -1] = ends[1:]
        st = t[0] + np.mod(st - t[0], ctx.period) if closed else np.clip(st, t[0], t[-1])
        samples = resample(tt, DD, st.ravel(), G.name, differences=Vd)
        samples = samples.reshape(len(st), k, 4, 4)
        self.Vref = path_differences(samples, G.name)
        self.C0 = np.concatenate((samples[:, 0], samples[-1:, -1])) if not closed \
            else samples[:, 0]
        if not closed:
            a, b = before, m - 1 - after  # the controls on the first and last dense frame
            self.C0[a], self.C0[b] = D[0], D[-1]
            # past the dense frames: the end intervals' differences continue (a geodesic)
            self.Vref[:a] = self.Vref[a]
            self.Vref[b:] = self.Vref[b - 1]
            for j in range(a - 1, -1, -1):
                self.C0[j] = G.compose(self.C0[j + 1], G.exp(-self.Vref[j]))
            for j in range(b + 1, m):
                self.C0[j] = G.compose(self.C0[j - 1], G.exp(self.Vref[j - 1]))
        # open: a control on an end frame is fixed (pieces share it) unless it overhangs
        self.free = np.arange(m) if closed else np.arange(0 if before else 1,
                                                            m if after else m - 1)
        self.split = G is SO3xR3  # rotations refined alone, translations by ``weights``
        # where the dense frames fall and the linear basis there: the same for every item
        # with these times and settings (the bones of one capture), so computed once
        key = (t.tobytes(), T.tobytes(), m, before, after, closed, ctx.period, ctx.scheme_key,
               ctx.rounds, ctx.ends, G.name)
        hit = _LAYOUTS.get(key)
        if hit is None:
            hit = self._layout(ctx, t, T, m, closed)
            if len(_LAYOUTS) >= _LAYOUTS_MAX:
                _LAYOUTS.pop(next(iter(_LAYOUTS)))
            _LAYOUTS[key] = hit
        for name, value in hit.items():
            setattr(self, name, value)

    def _layout(self, ctx, t, T, m, closed):
        """The refined times' placement of the dense frames (``idx``, ``s``), the linear
        basis at the dense frames (``weights``, or its band ``lo``, ``band``) and the
        Jacobian's colouring (``colour``, ``owner``, ``span``), as a dict (read only)."""
        subdivide = ctx.api[3]
        # refined times (shared by every batch member) and where each dense frame falls
        # (refine_many's times: the scheme's linear rule on the control times)
        nt = refine_times(T[None], _rules(ctx.scheme), ctx.rounds, closed,
                           np.array([ctx.period if closed else np.nan]))[0][0]
        if closed:
            nt = np.append(nt, nt[0] + ctx.period)
        local = nt[0] + np.mod(t - nt[0], ctx.period) if closed else t
        idx = np.clip(np.searchsorted(nt, local, side="right") - 1, 0, len(nt) - 2)
        s = np.clip((local - nt[idx]) / (nt[idx + 1] - nt[idx]), 0, 1)
        self.idx, self.s = idx, s
        band = None if closed else impulse_band(subdivide, m, ctx.scheme, ctx.rounds,
                                                ctx.ends, idx, s, key=ctx.scheme_key)
        if band is not None:  # open: the basis kept as a band (linear in m)
            lo, values, dep = band
            self.lo = lo
            colour, owner = self._band_colouring(dep, len(t))
            return dict(idx=idx, s=s, lo=lo, band=values, weights=None, colour=colour,
                        owner=owner, span=self.span)
        basis = subdivide(np.eye(m), ctx.scheme, ctx.rounds, "Rn", closed, ends=ctx.ends)
        if closed:
            basis = np.concatenate((basis, basis[:1]))
        # the refinement at the dense frames of a linear scheme: (n_dense, m)
        weights = basis[idx] * (1.0 - s)[:, None] + basis[idx + 1] * s[:, None]
        colour, owner = self._colouring(basis, len(t))
        return dict(idx=idx, s=s, lo=None, band=None, weights=weights, colour=colour,
                    owner=owner, span=self.span)

    def weight_at(self, frames, controls):
        """The linear refinement's weight of ``controls`` at dense ``frames`` (same
        shapes)."""
        if self.weights is not None:
            return self.weights[frames, controls]
        k = controls - self.lo[frames]
        ok = (k >= 0) & (k < self.band.shape[1])
        return np.where(ok, self.band[frames, np.clip(k, 0, self.band.shape[1] - 1)], 0.0)

    def linear(self, X):
        """The linear refinement at the dense frames of control values ``X (B, m, d)``."""
        if self.weights is not None:
            return np.matmul(self.weights, X)
        cols = self.lo[:, None] + np.arange(self.band.shape[1])
        got = X[:, np.clip(cols, 0, self.m - 1)]  # (B, n, W, d); out of range: weight 0
        return np.einsum("jk,bjkd->bjd", self.band, got)

    def _band_colouring(self, dep, n_dense):
        """:meth:`_colouring` from the banded dependencies ``dep (n_dense, W)`` (frame
        ``j`` on control ``lo[j] + k``), without the ``(free, n_dense)`` matrix."""
        free = self.free
        f = len(free)
        jj, kk = np.nonzero(dep)
        ci = self.lo[jj] + kk - (free[0] if f else 0)
        on = (ci >= 0) & (ci < f)
        jj, ci = jj[on], ci[on]
        if f == 0 or not len(ci):
            self.span = 1
            return np.zeros(f, np.intp), np.full((1 if f else 0, n_dense), -1, np.intp)
        first = np.full(n_dense, f, dtype=np.intp)
        last = np.full(n_dense, -1, dtype=np.intp)
        np.minimum.at(first, jj, ci)
        np.maximum.at(last, jj, ci)
        s = int((last - first).max()) + 1
        self.span = s  # free controls sharing a frame lie fewer than ``span`` apart
        colour = _block_colours(f, s)
        nc = int(colour.max()) + 1
        hits = np.bincount(colour[ci] * n_dense + jj, minlength=nc * n_dense)
        if hits.max() > 1:  # cannot happen with the block colouring; stay exact
            colour, nc = np.arange(f), f
        owner = np.full((nc, n_dense), -1, dtype=np.intp)
        owner[colour[ci], jj] = ci
        return colour, owner

    def _diffs(self, C, G=None):
        """The control differences of ``C (B, m, ...)`` in ``G`` (default the fit's group;
        SO(3): rotations alone), each on the branch nearest the reference differences."""
        G = self.ctx.G if G is None else G
        rel = G.compose(G.inverse(C[:, :-1]), C[:, 1:])
        if self.ctx.closed:
            rel = np.concatenate((rel, G.compose(G.inverse(C[:, -1:]), C[:, :1])), axis=1)
        ref = self.Vref[:, :G.dof]  # rotation first: SO(3) takes the rotation part
        return G.log_near(rel, np.broadcast_to(ref, rel.shape[:2] + ref.shape[1:]))

    def _colouring(self, basis, n_dense):
        """Colours of the free controls (no two of a colour influence one dense frame) and
        ``owner (colours, n_dense)``: the free control of each colour behind each frame."""
        ctx, free = self.ctx, self.free
        dep = np.abs(basis) > 1e-14  # the log-exp rule has the linear rule's dependencies
        S = (dep[self.idx] | dep[self.idx + 1])[:, free].T.astype(np.float64)  # (f, n_dense)
        overlap = (S @ S.T) > 0
        f = len(free)
        if f == 0:
            self.span = 1
            return np.zeros(0, np.intp), np.zeros((0, n_dense), np.intp)
        a, b = np.nonzero(overlap)
        d = np.abs(a - b)
        if ctx.closed:
            d = np.minimum(d, f - d)
        s = int(d.max()) + 1
        self.span = s  # free controls sharing a frame lie fewer than ``span`` apart
        colour = _block_colours(f, s)
        same = (colour[:, None] == colour[None, :]) & ~np.eye(f, dtype=bool)
        if np.any(same & overlap):  # cannot happen with the block colouring; stay exact
            colour = np.arange(f)
        nc = int(colour.max()) + 1
        owner = np.full((nc, n_dense), -1, dtype=np.intp)
        ci, jj = np.nonzero(S > 0)
        owner[colour[ci], jj] = ci
        return colour, owner

    def refine(self, C, G=None):
        """Refined poses ``(B, M, 4, 4)`` and their differences for controls ``C`` (in
        ``G``, default the fit's group; SO(3): rotations ``(B, m, 3, 3)`` alone)."""
        ctx = self.ctx
        G = ctx.G if G is None else G
        # The engine's batched rounds: the controls of a Jacobian's batch are valid by
        # construction, so refine_many's per-sequence checks are not repeated here.
        Q, W = _run(G, _rules(ctx.scheme, ctx.ends), C, self._diffs(C, G), ctx.rounds,
                    ctx.closed, "difference")
        if ctx.closed:
            Q = np.concatenate((Q, Q[:, :1]), axis=1)
        return Q, W

    def _at_frames(self, G, Q, W):
        R = G.compose(Q[:, self.idx], G.exp(W[:, self.idx] * self.s[None, :, None]))
        exact = self.s == 0
        R[:, exact] = Q[:, self.idx[exact]]
        return R

    def rotations(self, Rc):
        """SO(3) x R3: the refined rotations at the dense frames for control rotations
        ``Rc (B, m, 3, 3)``."""
        return self._at_frames(SO3, *self.refine(Rc, SO3))

    def evaluate(self, C):
        """Refined motion at the dense frames for controls ``C (B, m, 4, 4)``."""
        if self.split:
            R = np.zeros(C.shape[:1] + (len(self.idx), 4, 4))
            R[..., :3, :3] = self.rotations(C[..., :3, :3])
            R[..., :3, 3] = self.linear(C[..., :3, 3])
            R[..., 3, 3] = 1.0
            return R
        Q, W = self.refine(C)
        return self._at_frames(self.ctx.G, Q, W)


class FitContext:
    """The settings of one fit."""

    __slots__ = ("G", "scheme", "rounds", "closed", "period", "tol", "api",
                 "max_iterations", "converge", "spacing", "ends", "max_turn", "cancel",
                 "scheme_key")

    def __init__(self, G, scheme, rounds, closed, period, tol, exact_count, max_iterations):
        self.G, self.scheme, self.rounds, self.closed = G, scheme, rounds, closed
        self.scheme_key = repr(scheme)  # hashed cheaply (a Scheme hashes its Fractions)
        self.period, self.tol = period, tol
        self.api = (refine_many, resample, path_differences, subdivide, subdivide_params)
        self.max_iterations = int(max_iterations)
        # a given count converges fully; a count search stops once a count is judged
        self.converge = 1e-12 if exact_count else 1e-2
        self.spacing = "uniform"
        self.ends = "reflect"
        self.max_turn = None
        self.cancel = None  # a callable: True stops the fit (FitCancelled)

    def check(self):
        """Raise :class:`FitCancelled` when the fit's ``cancel`` callable says so."""
        if self.cancel is not None and self.cancel():
            raise FitCancelled("the fit was cancelled")


class FitCancelled(Exception):
    """A fit stopped by its ``cancel`` callable; nothing is returned."""


def _residual(ctx, R, D):
    """Weighted residuals (B, n, 6), translation errors (B, n), rotation errors (B, n)."""
    rot = SO3.log(np.matmul(np.swapaxes(D[..., :3, :3], -1, -2), R[..., :3, :3]))
    dtr = R[..., :3, 3] - D[..., :3, 3]
    r = np.concatenate((rot / ctx.tol[1], dtr / ctx.tol[0]), axis=-1)
    return r, np.linalg.norm(dtr, axis=-1), np.linalg.norm(rot, axis=-1)


def _normal_equations(dR, owner, r, nf):
    """``J^T J`` and ``J^T r`` from the colour-batched differences ``dR (nc, dof, n, 6)``.

    Frame ``j`` sees, per colour, only the free control ``owner[c, j]`` (or none), so its
    rows of ``J`` have ``nc * dof`` entries. ``J^T J`` is summed over chunks of consecutive
    frames, each touching a few controls only (one small dense product per chunk), never
    through the mostly zero ``(6n, dof * nf)`` matrix.
    """
    nc, dof, n, _ = dR.shape
    P = nf * dof
    Jl = np.transpose(dR, (2, 0, 1, 3)) * (owner.T >= 0)[:, :, None, None]  # (n, nc, dof, 6)
    cols = np.where(owner.T[:, :, None] >= 0, owner.T[:, :, None] * dof + np.arange(dof), P)
    Jl = Jl.reshape(n, nc * dof, 6)
    cols = cols.reshape(n, nc * dof)
    g = np.bincount(cols.ravel(), np.matmul(Jl, r[:, :, None])[:, :, 0].ravel(),
                    minlength=P + 1)[:P]
    A = np.zeros((P + 1, P + 1))
    edges = np.linspace(0, n, max(1, min(n, nf // max(1, nc))) + 1).astype(int)
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        idx, pos = np.unique(cols[a:b], return_inverse=True)
        Jd = np.zeros((b - a, len(idx), 6))
        Jd[np.arange(b - a)[:, None], pos.reshape(b - a, -1)] = Jl[a:b]
        Jd = Jd.transpose(0, 2, 1).reshape(-1, len(idx))
        A[np.ix_(idx, idx)] += Jd.T @ Jd
    return A[:P, :P], g


def _jacobian(ctx, model, D, C, r, h):
    """``dR (colours, 6, n, 6)``: the residuals' change when every free control of colour
    ``c`` moves along axis ``d``, per unit. Forward differences in one batch; in SO(3) x R3
    only the rotation axes are differenced (on the rotations alone), the translation axes
    are the linear weights themselves."""
    G, free, n = ctx.G, model.free, len(D)
    nc = model.owner.shape[0]
    dof = 3 if model.split else 6
    step = np.zeros((nc, dof, model.m, dof))
    for d in range(dof):
        step[model.colour, d, free, d] = h[d]
    step = step.reshape(nc * dof, model.m, dof)
    if not model.split:
        dR = (_residual(ctx, model.evaluate(G.compose(C[None], G.exp(step))), D)[0] - r)
        return dR.reshape(nc, 6, n, 6) / h[None, :, None, None]
    Rb = model.rotations(SO3.compose(C[None, :, :3, :3], SO3.exp(step)))
    rot = SO3.log(np.matmul(np.swapaxes(D[..., :3, :3], -1, -2), Rb)) / ctx.tol[1]
    dR = np.zeros((nc, 6, n, 6))
    dR[:, :3, :, :3] = (rot - r[:, :3]).reshape(nc, 3, n, 3) / h[None, :3, None, None]
    own = model.owner
    frames = np.broadcast_to(np.arange(n)[None], own.shape)
    w = np.where(own >= 0, model.weight_at(frames, free[np.maximum(own, 0)]), 0.0)
    for d in range(3):
        dR[:, 3 + d, :, 3 + d] = w / ctx.tol[0]
    return dR


#: Open motion's normal equations block-banded (False: the dense ones, as closed motion).
_BANDED = True


def _banded_system(model, dR, r, nf):
    """The block-banded normal equations (:mod:`._banded`) of ``dR (colours, 6, n, 6)``:
    ``(B, g, diag)``. In SO(3) x R3 the rotation and translation axes do not mix (the
    rotation columns move the rotation residuals only, a translation axis its own residual
    by the linear weight): ``B`` is then the pair (rotation blocks ``3 x 3``, one scalar
    band shared by the three translation axes) and ``g`` the pair of their right-hand
    sides; ``diag`` is ``J^T J``'s diagonal in the order of the unknowns (control, axis)."""
    cols = model.owner.T
    if not model.split:
        B, g = banded_normal_equations(np.transpose(dR, (2, 0, 1, 3)), cols, r, nf,
                                       model.span)
        return B, g, banded_diagonal(B)
    Br, gr = banded_normal_equations(np.transpose(dR[:, :3, :, :3], (2, 0, 1, 3)), cols,
                                     r[:, :3], nf, model.span)
    w = np.transpose(dR[:, 3, :, 3])[:, :, None, None]  # (n, colours, 1, 1)
    Bt, gx = banded_normal_equations(w, cols, r[:, 3:4], nf, model.span)
    gy = banded_normal_equations(w, cols, r[:, 4:5], nf, model.span)[1]
    gz = banded_normal_equations(w, cols, r[:, 5:6], nf, model.span)[1]
    gt = np.stack((gx, gy, gz))  # (3, nf)
    g = np.concatenate((gr.reshape(nf, 3), gt.T), axis=1).ravel()
    dt = banded_diagonal(Bt)
    diag = np.concatenate((banded_diagonal(Br).reshape(nf, 3),
                           np.repeat(dt[:, None], 3, axis=1)), axis=1).ravel()
    return (Br, Bt), (gr, gt), diag


def _banded_delta(B, add, g):
    """The solve of :func:`_banded_system`'s equations damped by ``add`` (its order)."""
    if not isinstance(B, tuple):
        return solve_banded(B, add, g)
    (Br, Bt), (gr, gt) = B, g
    nf = Br.shape[0]
    add = add.reshape(nf, 6)
    xr = solve_banded(Br, add[:, :3].ravel(), gr).reshape(nf, 3)
    xt = solve_banded(np.broadcast_to(Bt, (3,) + Bt.shape), add[:, 3:].T, gt)  # (3, nf)
    return np.concatenate((xr, xt.T), axis=1).ravel()


def _damped(A, add):
    """``A + diag(add)`` (a copy)."""
    out = A.copy()
    out[np.diag_indices_from(out)] += add
    return out


def solve(ctx, model, D, C, stop_when_met, most=None):
    """Levenberg-Marquardt on the free controls (at most ``most`` steps, default
    ``ctx.max_iterations``); returns (C, R, e_t, e_r, iterations)."""
    G, free, dof = ctx.G, model.free, 6
    R = model.evaluate(C[None])
    r, et, er = _residual(ctx, R, D)
    r, et, er, R = r[0], et[0], er[0], R[0]
    cost = float(np.sum(r * r))
    lam, it = 1e-3, 0
    ext = max(float(np.ptp(D[:, :3, 3], axis=0).max()), ctx.tol[0])
    h = np.array([1e-6] * 3 + [1e-6 * ext] * 3)
    nf, n = len(free), len(D)
    # open motion: the block-banded normal equations (see ._banded); a closed one's band
    # wraps around the period, solved dense
    banded = _BANDED and not ctx.closed and nf > 0
    most = ctx.max_iterations if most is None else min(most, ctx.max_iterations)
    while it < most and nf:
        ctx.check()
        met = et.max() <= ctx.tol[0] and er.max() <= ctx.tol[1]
        if met and stop_when_met:
            break
        dR = _jacobian(ctx, model, D, C, r, h)
        if banded:
            B, g, diag = _banded_system(model, dR, r, nf)
        else:
            A, g = _normal_equations(dR, model.owner, r, nf)
            diag = np.diag(A).copy()
        diag = diag + 1e-12 * (diag.mean() + 1e-300)
        accepted = False
        for _ in range(12):
            try:
                delta = -(_banded_delta(B, lam * diag, g) if banded else
                          np.linalg.solve(_damped(A, lam * diag), g))
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            Cn = C.copy()
            Cn[free] = G.compose(C[free], G.exp(delta.reshape(nf, dof)))
            Rn = model.evaluate(Cn[None])
            rn, etn, ern = (x[0] for x in _residual(ctx, Rn, D))
            cn = float(np.sum(rn * rn))
            if cn < cost:
                accepted = True
                break
            lam *= 4.0
        it += 1
        if not accepted:
            break
        gain, small = (cost - cn) / cost, cost - cn <= 1e-18 * n
        C, R, r, et, er, cost = Cn, Rn[0], rn, etn, ern, cn
        lam = max(lam / 3.0, 1e-12)
        if gain < ctx.converge or small:
            break
    return C, R, et, er, it
