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
   the dense poses (to :data:`EXACT` of the tolerance, or to :data:`PRECISION`: keys in
   single precision) is the count to beat: the dense keys are its refinement, and its
   controls are the ones refined; it wins ties. (A motion that many models reproduce, a
   parabola under the four-point scheme, may take fewer controls than the aligned count.)
   A probe that holds the tolerance without reproducing them is a candidate like the
   others.
2. **Screen.** Every model at the table's 3 rounds in SO(3) x R3 (the cheaper group: its
   translation is linear), then in SE(3), the twins of the :data:`SE3_SCREENED` best of
   those first, then other rounds for the :data:`ROUNDS_SCREENED` best (up while the count
   falls). A model is searched only when it may beat the best so far (:data:`PRUNE`). On long
   motion (more than :data:`SCREEN_FRAMES` frames) the screen fits every ``k``-th frame only:
   the count a smooth model needs depends on the motion, not on its frames.
3. **Final.** The best screened models are fitted on every frame, in order of their screened
   numbers; a model whose screened numbers exceed the best final one's by more than
   :data:`MARGIN` is not fitted (its count can no longer win), and at most :data:`FINALS`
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
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from ._fit_input import DEFAULT_TOLERANCE, check_input, check_tolerance
from .fit import default_overhang, fit_controls
from .groups import get_group
from .noise import Noise, measure_noise
from .schemes import get_scheme

__all__ = ["Model", "ModelChoice", "Trial", "candidates", "choose_model",
           "numbers_per_control", "numbers_stored"]

#: Numbers a rotation written as keys takes, by Blender rotation mode (Euler orders: 3).
ROTATION_NUMBERS = {"QUATERNION": 4, "AXIS_ANGLE": 4}
#: A dense motion this much longer (frames) is screened on every k-th frame.
SCREEN_FRAMES = 400
#: Frames the screen keeps at least (every k-th frame: k = frames // SCREEN_KEEP).
SCREEN_KEEP = 200
#: Models of the SO(3) x R3 screen whose SE(3) twins are screened first.
SE3_SCREENED = 2
#: A model is not searched when, fitted at one control fewer than the best screened count
#: (:data:`PRUNE_ITERATIONS` steps), its worst error is above this many tolerances: its
#: count can no longer win.
PRUNE = 3.0
PRUNE_ITERATIONS = 4
#: Models screened at other rounds than 3.
ROUNDS_SCREENED = 2
#: Rounds tried (the option table's range is 1 to 8).
ROUNDS = (2, 3, 4, 5, 6)
#: A screened model is fitted on every frame while its screened numbers are at most this
#: share above the best final numbers.
MARGIN = 0.15
#: Most models fitted on every frame after a screen.
FINALS = 3
#: A model whose worst error is at most this share of the tolerance, or within
#: :data:`PRECISION` of the dense poses, reproduces them: they are its refinement.
EXACT = 1e-6
#: The precision of dense poses read from keys: single precision (about 6e-8 relative) with
#: room for a few roundings; translation relative to the largest location (plus one), and
#: rotation in radians.
PRECISION = 1e-6
#: Levenberg-Marquardt steps of an exact-refinement probe: an exact refinement converges
#: quadratically, to within :data:`NEAR` of the tolerance in 4 steps (to 1e-3 of it in 3
#: on most of the sharp random motions of the tests); a probe that gets there is converged
#: to the end (it holds the tolerance, and is a candidate, whether exact or not).
PROBE_ITERATIONS = 4
NEAR = 0.5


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


def _key(trial, order, count=None):
    """Sort key of a trial: met first, then the fewest numbers, the fewest rounds (the
    cheaper refinement), the smallest error, the earlier candidate. With a given ``count``
    every trial stores the same numbers: the smallest error wins."""
    if count is not None:
        return (not trial.met, trial.error, trial.model.rounds, order)
    return (not trial.met, trial.numbers, trial.model.rounds, trial.error, order)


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
    if G.name not in ("SE3", "SO3xR3"):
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

    exact = None if count is not None else _exact(search, base, keep)
    every = _screen_step(t, V, closed)
    screened = _screen(search, base, every, keep, order, exact)
    _finals(search, screened, every, keep, exact)
    best = min(results, key=lambda tr: _key(tr, order.get(tr.model.with_rounds(3), 0), count))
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


def _exact(search, base, keep):
    """The trial of a model whose refinement the dense poses are (see the module), or
    None. Probes the counts of uniform dense times that are a refinement's, the fewest
    controls first."""
    t, n, closed = search.t, len(search.t), search.closed
    h = np.diff(t)
    if not np.all(np.abs(h - h[0]) <= 1e-9 * max(1.0, abs(h[0]))):
        return None
    probes = []
    for r in ROUNDS:
        span = n if closed else n - 1
        if span % 2 ** r:
            continue
        m = span // 2 ** r + (0 if closed else 1)
        if m < (3 if closed else 2):
            continue
        # controls past the ends: the dense frames are the refinement's middle, cropped
        probes += [(m + 2 * model.overhang, model.with_rounds(r)) for model in base]
    probes.sort(key=lambda p: p[0])  # stable: the candidates' order within a count
    # SO(3) x R3 first: its rotations are refined as SE(3)'s are (the rotation part of the
    # log-exp rule in SE(3) is the rule in SO(3)), and fitted apart from its translations:
    # an SE(3) model is probed only where its SO(3) x R3 twin got the rotations exactly
    rotations = {}
    for m, model in sorted(probes, key=lambda p: (p[0], p[1].group != "SO3xR3")):
        twin = (m, model.with_group("SO3xR3"))
        if model.group == "SE3" and twin in rotations and rotations[twin] > NEAR:
            continue
        trial, fit = search.fit(model, "exact", count=m, impacts=False,
                                max_iterations=PROBE_ITERATIONS)
        if trial is None:
            continue
        if model.group == "SO3xR3":
            rotations[(m, model)] = trial.error_rotation / fit.tolerance[1]
        if trial.error <= NEAR:  # converging on it: to the end
            again, fit2 = search.fit(model, "polish", count=m, impacts=False)
            if again is not None and again.error <= trial.error:
                trial, fit = again, fit2
            if _reproduces(search, trial):
                return keep(trial, fit)
        if trial.met:  # a candidate like the others
            keep(trial, fit)
    return None


def _reproduces(search, trial) -> bool:
    """The trial's refinement reproduces the dense poses (:data:`EXACT`, :data:`PRECISION`)."""
    tol = search.kwargs["tolerance"]
    extent = 1.0 + float(np.abs(search.P[:, :3, 3]).max())
    return (trial.error_translation <= max(EXACT * tol[0], PRECISION * extent)
            and trial.error_rotation <= max(EXACT * tol[1], PRECISION))


def _screen_step(t, V, closed) -> int:
    """Every how many frames the screen fits: 1 up to :data:`SCREEN_FRAMES` frames; else
    keeping :data:`SCREEN_KEEP` frames at least, and fewer than a quarter turn (summed) per
    step of the subsample, so that its principal logarithms follow the dense path."""
    n = len(t)
    if n <= SCREEN_FRAMES:
        return 1
    k = max(1, n // SCREEN_KEEP)
    turn = np.linalg.norm(V[:, :3], axis=1)
    while k > 1:
        c = np.concatenate(([0.0], np.cumsum(turn)))
        idx = _subsample(n, k, closed)
        ends = np.append(idx, n) if closed else idx
        if np.max(c[np.minimum(ends[1:], len(turn))] - c[ends[:-1]]) < 0.5 * math.pi:
            return k
        k //= 2
    return 1


def _subsample(n, k, closed):
    """Every ``k``-th frame index (open: and the last)."""
    idx = np.arange(0, n, k)
    if not closed and idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    return idx


def _screen(search, base, every, keep, order, exact=None):
    """The screened trials, best first (see the module: stage 2); ``exact``: the trial of
    an exact refinement, the count to beat."""
    if every > 1:
        idx = _subsample(len(search.t), every, search.closed)
        sub = dict(t=search.t[idx], P=search.P[idx], differences=None)
    else:
        sub = {}
    count = search.count

    def rank(trials):
        return sorted((tr for tr in trials if tr is not None),
                      key=lambda tr: _key(tr, order.get(tr.model.with_rounds(3), 0), count))

    def run(model):
        lead = rank([tr for tr in search.trials if tr.stage == "screen"]
                    + ([exact] if exact is not None and every == 1 else []))
        if count is None and lead and lead[0].met and not _can_win(search, model, lead[0],
                                                                   sub):
            return None
        trial, fit = search.fit(model, "screen", **sub)
        if trial is not None and every == 1:
            keep(trial, fit)
        return trial

    cheap = [m for m in base if m.group == "SO3xR3"]
    rest = [m for m in base if m.group != "SO3xR3"]
    done = [run(m) for m in cheap]
    # SE(3): the twins of the best SO(3) x R3 models first, then the others (pruned)
    lead = [tr.model.with_group("SE3") for tr in rank(done)[:SE3_SCREENED]]
    done += [run(m) for m in sorted(rest, key=lambda m: m not in lead)]
    for tr in rank(done)[:ROUNDS_SCREENED]:
        first = tr
        for rounds in (4, 5, 6):  # up while the count falls
            more = run(tr.model.with_rounds(rounds))
            if more is None or not more.met or more.numbers >= tr.numbers:
                break
            tr = more
        if tr is first:
            run(tr.model.with_rounds(2))
    return rank(tr for tr in search.trials if tr.stage == "screen")


def _can_win(search, model, lead, sub) -> bool:
    """Whether ``model`` may need fewer controls than the screened ``lead``: fitted at one
    control fewer with a few steps, its worst error is within :data:`PRUNE` tolerances (a
    trial of stage ``"pruned"`` records it when not)."""
    frames = len(sub.get("t", search.t))
    lo = 3 if search.closed else 2 + 2 * model.overhang
    m = lead.count - 1
    if m < lo or m > frames + 2 * model.overhang:
        return m >= lo
    trial, _ = search.fit(model, "probe", count=m, max_iterations=PRUNE_ITERATIONS, **sub)
    if trial is None:  # fewer controls than the pieces it splits into need: cannot win
        return False
    if trial.error <= PRUNE:
        return True
    search.trials[-1] = replace(trial, stage="pruned")
    return False


def _finals(search, screened, every, keep, exact=None):
    """Fit the best screened models on every frame (see the module: stage 3)."""
    if every == 1:
        return
    best, seen = exact, set()
    for tr in screened:
        if len(seen) >= FINALS or tr.model in seen:
            continue
        if best is not None and tr.numbers > (1.0 + MARGIN) * best.numbers:
            break
        seen.add(tr.model)
        trial, fit = search.fit(tr.model, "final")
        keep(trial, fit)
        if trial is not None and trial.met and (best is None or trial.numbers < best.numbers):
            best = trial
    if exact is None and not any(tr.stage == "final" for tr in search.trials):
        keep(*search.fit(screened[0].model, "final"))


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
            if old is None or _key(tr, 0) < _key(old, 0):
                rivals[tr.model] = tr
    ranked = sorted(rivals.values(), key=lambda tr: _key(tr, 0))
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
