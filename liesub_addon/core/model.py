"""Choosing the fit model: the scheme, group, end rule and rounds that store the fewest numbers.

:func:`choose_model` fits dense motion with several candidate models (:func:`candidates`)
and keeps the one whose control poses store the fewest numbers while every dense pose stays
within the tolerance. Every candidate is a fit (:func:`.fit.fit_controls`), so the search is
pruned:

1. **Exact refinements.** When the dense times are uniform and their count is that of a
   refinement, ``(m - 1) 2^r + 1`` open or ``m 2^r`` closed, each model is fitted at exactly
   ``m`` controls with ``r`` rounds (and ``k`` more on each side for a model with ``k``
   controls past the ends; the fewest controls first; no split at impacts: a fit that
   holds the tolerance on every frame with one piece needs none). A model that reproduces
   the dense poses (to ``EXACT`` of the tolerance, or to ``PRECISION``: keys in
   single precision) is the count to beat: the dense keys are its refinement, and its
   controls are the ones refined; it wins ties. (A motion that many models reproduce, a
   parabola under the four-point scheme, may take fewer controls than the aligned count.)
   A probe that holds the tolerance without reproducing them is a candidate like the
   others.
2. **Screen.** Every model at the table's 3 rounds in SO(3) x R3 (the cheaper group: its
   translation is linear), then in SE(3), the twins of the ``SE3_SCREENED`` best of
   those first, then other rounds for the ``ROUNDS_SCREENED`` best (up while the count
   falls). A model is searched only when it may beat the best so far (``PRUNE``). On long
   motion (more than ``SCREEN_FRAMES`` frames) the screen fits every ``k``-th frame only:
   the count a smooth model needs depends on the motion, not on its frames.
3. **Final.** The best screened models are fitted on every frame, in order of their screened
   numbers; a model whose screened numbers exceed the best final one's by more than
   ``MARGIN`` is not fitted (its count can no longer win), and at most ``FINALS``
   are. On short motion the screen's fits are the final ones.
4. **Polish.** The winner, when it is one piece, is fitted again at its count to full
   convergence (the count search stops once the tolerance holds); the polished controls are
   kept when they hold the tolerance too.

Numbers stored (:func:`numbers_per_control`): per control pose, its frame and its pose's
numbers as written: a quaternion (4) or Euler angles or an axis-angle (3 or 4) and the
location (3), and the scale (3) when it is keyed. The controls past the ends count like the
others. Ties go to the smaller error, then to the earlier candidate.

The choice is made per item; a motion split at impacts keeps one model for all its pieces
(the refinement that plays it has one scheme, group and end rule).

The stages and the constants named above are in :mod:`._model_search`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ._fit_input import DEFAULT_TOLERANCE, check_input, check_tolerance
from ._model_search import exact_refinement, finals, rank_key, screen, screen_step
from .fit import default_overhang, fit_controls
from .groups import get_group
from .noise import Noise, measure_noise
from .schemes import get_scheme

__all__ = ["Model", "ModelChoice", "Trial", "candidates", "choose_model",
           "numbers_per_control", "numbers_stored"]

#: Numbers a rotation written as keys takes, by Blender rotation mode (Euler orders: 3).
ROTATION_NUMBERS = {"QUATERNION": 4, "AXIS_ANGLE": 4}


def numbers_per_control(rotation_mode: str = "QUATERNION", scale: bool = False) -> int:
    """Numbers one control pose stores as written: its frame, its rotation (4 for a
    quaternion or an axis-angle, 3 for Euler angles), its location (3), and its scale (3)
    when ``scale``. The one definition of the numbers stored (:func:`numbers_stored`)."""
    return 1 + ROTATION_NUMBERS.get(str(rotation_mode).upper(), 3) + 3 + (3 if scale else 0)


def numbers_stored(count: int, rotation_mode: str = "QUATERNION", scale: bool = False) -> int:
    """Numbers ``count`` control poses store (:func:`numbers_per_control` each)."""
    return int(count) * numbers_per_control(rotation_mode, scale)


@dataclass(frozen=True, slots=True)
class Model:
    """One fit model: ``scheme`` (``"four_point"``, ``"cubic_bspline"`` or ``"bspline"`` of
    ``degree``), ``group`` (``"SE3"`` or ``"SO3xR3"``), ``ends`` (``"reflect"`` or
    ``"extrapolate"``), ``overhang`` (controls past each end, 0: none) and ``rounds``."""

    scheme: str
    degree: int
    group: str
    ends: str
    overhang: int
    rounds: int

    def core_scheme(self):
        """The :class:`~.schemes.Scheme`."""
        if self.scheme == "bspline":
            return get_scheme("bspline", degree=self.degree)
        return get_scheme(self.scheme)

    def with_rounds(self, rounds: int) -> Model:
        return Model(self.scheme, self.degree, self.group, self.ends, self.overhang, rounds)

    def with_group(self, group: str) -> Model:
        return Model(self.scheme, self.degree, group, self.ends, self.overhang, self.rounds)

    @property
    def end_mode(self) -> str:
        """``"reflect"``, ``"extrapolate"`` or ``"overhang"`` (controls past the ends, with
        either end rule beyond them)."""
        return "overhang" if self.overhang else self.ends

    def label(self) -> str:
        """``"four-point, SO(3) x R3, extrapolated ends, 3 rounds"`` and the like."""
        name = {"four_point": "four-point", "cubic_bspline": "cubic B-spline"}.get(
            self.scheme, f"B-spline of degree {self.degree}")
        group = {"SE3": "SE(3)", "SO3xR3": "SO(3) x R3"}[self.group]
        ends = {"reflect": "reflected ends", "extrapolate": "extrapolated ends"}[self.ends]
        if self.overhang:
            ends = (f"{self.overhang} control{'s' if self.overhang > 1 else ''} past each "
                    f"end")
        return f"{name}, {group}, {ends}, {self.rounds} rounds"

    def as_dict(self) -> dict:
        return {"scheme": self.scheme, "degree": self.degree, "group": self.group,
                "ends": self.ends, "overhang": self.overhang, "rounds": self.rounds}


@dataclass(frozen=True, slots=True)
class Trial:
    """One fit tried: its ``model``, ``stage`` (``"exact"``, ``"screen"``, ``"final"`` or
    ``"polish"``), the dense ``frames`` it was fitted on, its control ``count`` and
    ``numbers`` stored, whether it ``met`` the tolerance, its worst ``error`` as a share of
    the tolerance (the larger of translation and rotation), its worst errors themselves
    (``error_translation``, ``error_rotation`` in radians) and the ``seconds`` it took."""

    model: Model
    stage: str
    frames: int
    count: int
    numbers: int
    met: bool
    error: float
    error_translation: float
    error_rotation: float
    seconds: float

    def as_dict(self) -> dict:
        return {**self.model.as_dict(), "stage": self.stage, "frames": self.frames,
                "count": self.count, "numbers": self.numbers, "met": self.met,
                "error": self.error, "error_translation": self.error_translation,
                "error_rotation": self.error_rotation, "seconds": self.seconds}


@dataclass(slots=True)
class ModelChoice:
    """What :func:`choose_model` chose: the ``fit`` (:class:`~.fit.FitResult`) of the chosen
    ``model``, its ``numbers`` stored (``per_control`` each), every fit ``trials`` in the
    order tried, ``reason`` (a sentence: why this model) and the ``seconds`` it all took."""

    fit: object
    model: Model
    numbers: int
    per_control: int
    trials: tuple = ()
    reason: str = ""
    seconds: float = 0.0
    exact: bool = False
    screened_every: int = 1

    def record(self) -> dict:
        """The choice as plain data (a report's ``fit_model_choice``)."""
        return {**self.model.as_dict(), "count": int(self.fit.count),
                "numbers": self.numbers, "per_control": self.per_control,
                "exact": self.exact, "reason": self.reason, "seconds": self.seconds,
                "screened_every": self.screened_every,
                "candidates": [t.as_dict() for t in self.trials]}


def candidates(closed: bool = False, rounds: int = 3, groups=("SO3xR3", "SE3")) -> tuple:
    """The candidate models at ``rounds``, in the order they are tried: per group, the
    four-point scheme (extrapolated ends, reflected ends, one control past each end), the
    cubic B-spline and the B-spline of degree 5 (reflected ends, and controls past each
    end, :func:`.fit.default_overhang`). Closed motion has no ends: the
    three schemes."""
    out = []
    for group in groups:
        for scheme, degree in (("four_point", 3), ("cubic_bspline", 3), ("bspline", 5)):
            if closed:
                out.append(Model(scheme, degree, group, "reflect", 0, rounds))
                continue
            m = Model(scheme, degree, group, "reflect", 0, rounds)
            over = default_overhang(m.core_scheme())
            # past the ends, the end rule acts outside the dense frames only: one of them
            ends = (("extrapolate", 0), ("reflect", 0), ("extrapolate", over)) \
                if scheme == "four_point" else (("reflect", 0), ("reflect", over))
            out.extend(Model(scheme, degree, group, e, k, rounds) for e, k in ends)
    return tuple(out)


@dataclass(slots=True)
class _Search:
    """The state of one :func:`choose_model` run."""

    t: np.ndarray
    P: np.ndarray
    differences: object
    closed: bool
    period: object
    tol: tuple
    kwargs: dict
    per_control: int
    count: object
    trials: list = field(default_factory=list)

    def fit(self, model, stage, t=None, P=None, differences=None, **more):
        """Fit ``model`` (on ``t, P`` when given, a subsample); returns ``(trial, fit)``
        (``fit`` None when the model cannot fit this motion)."""
        t = self.t if t is None else t
        P, diffs = (self.P, self.differences) if P is None else (P, differences)
        if isinstance(diffs, dict):
            diffs = diffs[model.group]
        start = time.perf_counter()
        args = dict(self.kwargs, **more)
        args.setdefault("count", self.count)
        try:
            fit = fit_controls(t, P, model.core_scheme(), model.rounds, model.group,
                               self.closed, period=self.period, differences=diffs,
                               ends=model.ends, overhang=model.overhang, **args)
        except ValueError:  # too few frames for the count, or a count below the model's
            return None, None
        tol = fit.tolerance
        error = max(fit.error_translation / tol[0], fit.error_rotation / tol[1])
        trial = Trial(model, stage, len(t), int(fit.count),
                      int(fit.count) * self.per_control, bool(fit.met), float(error),
                      float(fit.error_translation), float(fit.error_rotation),
                      time.perf_counter() - start)
        self.trials.append(trial)
        return trial, fit


def choose_model(times, poses, closed=False, period=None, tolerance=None, count=None,
                 differences=None, impacts=True, impact_threshold=0.5, max_turn=None,
                 above_noise=False, noise=None, rotation_mode="QUATERNION", scale=False,
                 max_iterations=30, models=None, group="SE3", cancel=None) -> ModelChoice:
    """Fit dense motion with the model that stores the fewest numbers within the tolerance.

    The arguments are those of :func:`.fit.fit_controls` (the motion, the tolerance, the
    impacts, the noise), without the model: the scheme, rounds, group, end rule and
    controls past the ends are chosen (see the module); ``differences``, when given, are
    in ``group`` (their rotation part, the spins' branch, carries over to the other group).
    ``cancel``: as :func:`.fit.fit_controls`'s (:class:`.fit.FitCancelled` from any
    candidate's fit).
    ``rotation_mode`` and ``scale``:
    how the controls are written, for the numbers stored (:func:`numbers_per_control`).
    ``count``: exactly this many controls; the model with the smallest error at that count
    wins. ``models``: the candidates at 3 rounds (default :func:`candidates`); other rounds
    are tried on the best of them. Returns a :class:`ModelChoice`; raises ValueError for bad
    input as :func:`.fit.fit_controls` does.
    """
    start = time.perf_counter()
    G = get_group(group)
    if not G.rigid:
        raise ValueError(f"differences are in SE3 or SO3xR3, not {G.name}")
    t, P, V, period = check_input(times, poses, G, bool(closed), period, differences)
    closed = bool(closed)
    diffs = None if differences is None else {
        name: V if name == G.name else carried_differences(P, V, name, closed)
        for name in ("SE3", "SO3xR3")}
    tol = check_tolerance(DEFAULT_TOLERANCE if tolerance is None else tolerance)
    if noise is None:  # measured once, for every candidate (each fit would measure it again)
        noise = measure_noise(t, P, V, tol, float(impact_threshold),
                              period if closed else None)
    elif not isinstance(noise, Noise):
        raise TypeError(f"noise must be a Noise (see noise_level), got {type(noise).__name__}")
    kwargs = dict(tolerance=tol, impacts=impacts, impact_threshold=impact_threshold,
                  max_turn=max_turn, above_noise=above_noise, noise=noise,
                  max_iterations=max_iterations, cancel=cancel)
    per = numbers_per_control(rotation_mode, scale)
    search = _Search(t, P, diffs, closed, period, tol, kwargs, per, count)
    base = tuple(candidates(closed) if models is None else models)
    if not base:
        raise ValueError("choose_model needs at least one candidate model")
    order = {m: i for i, m in enumerate(base)}
    results = {}  # trial -> fit (full frames only)

    def keep(trial, fit):
        if trial is not None:
            results[trial] = fit
        return trial

    exact = None if count is not None else exact_refinement(search, base, keep)
    every = screen_step(t, V, closed)
    screened = screen(search, base, every, keep, order, exact)
    finals(search, screened, every, keep, exact)
    best = min(results, key=lambda tr: rank_key(tr, order.get(tr.model.with_rounds(3), 0), count))
    if exact is not None and exact.numbers <= best.numbers:
        best = exact   # ties go to the model whose refinement the dense keys are
    else:
        exact = None
    fit = results[best]
    polished = False
    if not exact and best.met and count is None and len(fit.pieces) == 1:
        trial, again = search.fit(best.model, "polish", count=int(fit.count))
        if trial is not None and trial.met and trial.error <= best.error:
            best, fit, polished = trial, again, True
    return ModelChoice(fit, best.model, best.numbers, per, tuple(search.trials),
                       _reason(best, search.trials, exact, every, count, polished),
                       time.perf_counter() - start, exact is not None, every)


def carried_differences(P, V, group, closed):
    """Difference vectors ``V`` (rotation first) of poses ``P`` in ``group``: the same
    rotation part (the branch of each spin), the translation part of ``group``."""
    G = get_group(group)
    rel = G.compose(G.inverse(P), np.roll(P, -1, axis=0))[: None if closed else -1]
    near = G.log(rel)
    near[:, :3] = V[:, :3]
    return G.log_near(rel, near)


def _reason(best, trials, exact, every, count, polished) -> str:
    """Why ``best`` was chosen, in a sentence."""
    model = best.model.label()
    if exact is not None:
        return (f"the dense keys are the refinement of {best.count} control poses with "
                f"{model} (worst error {best.error:.1e} of the tolerance)")
    rivals = {}
    for tr in trials:
        if tr.stage in ("final", "screen", "polish") and tr.model != best.model and (
                tr.frames == best.frames):
            old = rivals.get(tr.model)
            if old is None or rank_key(tr, 0) < rank_key(old, 0):
                rivals[tr.model] = tr
    ranked = sorted(rivals.values(), key=lambda tr: rank_key(tr, 0))
    if count is not None:
        text = (f"{model}: the smallest error at {count} control poses "
                f"({best.error:.2g} of the tolerance)")
    elif not best.met:
        text = (f"{model}: no candidate met the tolerance; this one came closest "
                f"({best.error:.2g} times the tolerance)")
    else:
        text = (f"{model}: the fewest numbers stored within the tolerance, {best.numbers} "
                f"({best.count} control poses)")
    if ranked and count is None:
        nxt = ranked[0]
        text += (f"; next best {nxt.model.label()}, {nxt.numbers} "
                 f"({nxt.count}{'' if nxt.met else ', not met'})")
    tried = len({tr.model for tr in trials})
    text += f"; {tried} models tried"
    if every > 1:
        text += f", screened on every {every}th frame"
    return text
