"""Section 1: SE(3) and SO(3) exp and log, LieSub against pytransform3d, scipy and expm/logm.

Data (the same for every implementation): N random rotation vectors with angles uniform on
[0, 2 pi] for exp (beyond pi: exp takes any angle) and rigid transforms with rotation angles
uniform on [0, pi] for log, built with scipy; 2 % of each set lies near pi
(pi - 10^-u, u uniform on [2, 12]), and a few log inputs are rotations by exactly pi.
Translations and the v part of twists are standard normal.

Accuracy: exp rows give max |exp(x) - exp_scipy(x)| over all inputs and over the near-pi
ones; log rows give the round trip max |exp_scipy(log(g)) - g| (all inputs, exactly pi
included) and max |log(g) - log_scipy(g)| (exactly pi left out: there the sign of the axis
is a free choice), all and near pi. The per-pose expm/logm loop runs on a subset of the
data (near-pi inputs included) and its time is scaled to N.

Run alone: ``.venv/bin/python bench/kernels.py``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common import CLOCK, CLOCK_NAME, QUICK, Section, interleaved, load, sci, sig, table  # noqa: E402,E501

N = 20_000 if QUICK else 100_000
N_LOOP_EXP = 200 if QUICK else 1_000
N_LOOP_LOG = 20 if QUICK else 60
K = 3 if QUICK else 7


def make_data(seed=1):
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)

    def axes(n):
        a = rng.normal(size=(n, 3))
        return a / np.linalg.norm(a, axis=1, keepdims=True)

    n_near = N // 50
    # exp inputs: angles on [0, 2 pi], near pi for the last n_near
    ang_exp = rng.uniform(0.0, 2 * np.pi, N)
    ang_exp[-n_near:] = np.pi - 10.0 ** -rng.uniform(2, 12, n_near)
    w_exp = axes(N) * ang_exp[:, None]
    xi = np.concatenate((w_exp, rng.normal(size=(N, 3))), axis=1)
    # log inputs: angles on [0, pi]; near pi; 8 rotations by exactly pi at the end
    ang_log = rng.uniform(0.0, np.pi, N)
    ang_log[-n_near:] = np.pi - 10.0 ** -rng.uniform(2, 12, n_near)
    ang_log[-8:] = np.pi
    R = Rotation.from_rotvec(axes(N) * ang_log[:, None]).as_matrix()
    T = np.zeros((N, 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = rng.normal(size=(N, 3))
    T[:, 3, 3] = 1.0
    near_exp = np.zeros(N, bool)
    near_exp[-n_near:] = True
    near_log = np.zeros(N, bool)
    near_log[-n_near:] = True
    exact_pi = np.zeros(N, bool)
    exact_pi[-8:] = True
    return dict(xi=xi, w=xi[:, :3].copy(), T=T, R=np.ascontiguousarray(T[:, :3, :3]),
                near_exp=near_exp, near_log=near_log, exact_pi=exact_pi)


def loop_subset(n_loop):
    """Indices of the inputs of the per-pose loop: ordinary ones, 2 % near pi, 2 exactly pi."""
    n_near = max(2, n_loop // 50)
    return np.concatenate((np.arange(n_loop - n_near - 2), np.arange(N - 8 - n_near, N - 8),
                           [N - 2, N - 1]))


def hat_se3(x):
    M = np.zeros((len(x), 4, 4))
    w, v = x[:, :3], x[:, 3:]
    M[:, 0, 1], M[:, 0, 2], M[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    M[:, 1, 0], M[:, 2, 0], M[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
    M[:, :3, 3] = v
    return M


def vee_se3(M):
    return np.stack((M[:, 2, 1], M[:, 0, 2], M[:, 1, 0], M[:, 0, 3], M[:, 1, 3], M[:, 2, 3]),
                    axis=1)


def implementations():
    """{group: {op: {name: callable(x) -> result}}}."""
    import pytransform3d.batch_rotations as p3r
    import pytransform3d.trajectories as p3t
    from scipy.linalg import expm, logm
    from scipy.spatial.transform import RigidTransform, Rotation

    from liesub_addon.core.groups import SE3, SO3

    def p3_so3_log(R):
        a = p3r.axis_angles_from_matrices(R)
        return a[:, :3] * a[:, 3:]

    def loop_exp_se3(x):
        return np.array([expm(m) for m in hat_se3(x)])

    def loop_log_se3(T):
        return vee_se3(np.array([np.real(logm(m)) for m in T]))

    def loop_exp_so3(w):
        return np.array([expm(m) for m in hat_se3(np.concatenate((w, 0 * w), 1))[:, :3, :3]])

    def loop_log_so3(R):
        L = np.array([np.real(logm(m)) for m in R])
        return np.stack((L[:, 2, 1], L[:, 0, 2], L[:, 1, 0]), axis=1)

    return {
        "SE(3)": {
            "exp": {
                "LieSub SE3.exp": SE3.exp,
                "pytransform3d transforms_from_exponential_coordinates":
                    p3t.transforms_from_exponential_coordinates,
                "scipy RigidTransform.from_exp_coords().as_matrix()":
                    lambda x: RigidTransform.from_exp_coords(x).as_matrix(),
                "loop scipy.linalg.expm": loop_exp_se3,
            },
            "log": {
                "LieSub SE3.log": SE3.log,
                "pytransform3d exponential_coordinates_from_transforms":
                    p3t.exponential_coordinates_from_transforms,
                "scipy RigidTransform.from_matrix().as_exp_coords()":
                    lambda T: RigidTransform.from_matrix(T).as_exp_coords(),
                "loop scipy.linalg.logm": loop_log_se3,
            },
        },
        "SO(3)": {
            "exp": {
                "LieSub SO3.exp": SO3.exp,
                "pytransform3d batch_rotations.matrices_from_compact_axis_angles":
                    p3r.matrices_from_compact_axis_angles,
                "scipy Rotation.from_rotvec().as_matrix()":
                    lambda w: Rotation.from_rotvec(w).as_matrix(),
                "loop scipy.linalg.expm": loop_exp_so3,
            },
            "log": {
                "LieSub SO3.log": SO3.log,
                "pytransform3d batch_rotations.axis_angles_from_matrices (x angle)": p3_so3_log,
                "scipy Rotation.from_matrix().as_rotvec()":
                    lambda R: Rotation.from_matrix(R).as_rotvec(),
                "loop scipy.linalg.logm": loop_log_so3,
            },
        },
    }


def references():
    from scipy.spatial.transform import RigidTransform, Rotation

    return {
        "SE(3)": {
            "exp": lambda x: RigidTransform.from_exp_coords(x).as_matrix(),
            "log": lambda T: RigidTransform.from_matrix(T).as_exp_coords(),
        },
        "SO(3)": {
            "exp": lambda w: Rotation.from_rotvec(w).as_matrix(),
            "log": lambda R: Rotation.from_matrix(R).as_rotvec(),
        },
    }


def run(results=None):
    sec = Section("1. Lie group kernels: exp and log throughput and accuracy")
    sec.say(f"{load()} (start); N = {N} per call, {CLOCK_NAME}, min of {K} interleaved repeats; "
            f"the expm/logm loop on {N_LOOP_EXP} (expm) / {N_LOOP_LOG} (logm) of the inputs "
            "(2 % near pi and 2 exactly pi among them), min of 2, time scaled to N.")
    d = make_data()
    impls = implementations()
    refs = references()
    inputs = {("SE(3)", "exp"): d["xi"], ("SE(3)", "log"): d["T"],
              ("SO(3)", "exp"): d["w"], ("SO(3)", "log"): d["R"]}
    out = {}
    rows = []
    for group in ("SE(3)", "SO(3)"):
        for op in ("exp", "log"):
            x = inputs[(group, op)]
            alts = impls[group][op]
            n_loop = N_LOOP_EXP if op == "exp" else N_LOOP_LOG
            sub = loop_subset(n_loop)
            calls = {}
            for name, f in alts.items():
                if name.startswith("loop"):
                    calls[name] = (lambda f=f, xs=x[sub]: f(xs))
                else:
                    calls[name] = (lambda f=f, x=x: f(x))
            fast = {nm: c for nm, c in calls.items() if not nm.startswith("loop")}
            slow = {nm: c for nm, c in calls.items() if nm not in fast}
            values = {}
            times = interleaved(fast, K, keep=values, clock=CLOCK)
            # The slow per-pose loop: 2 repeats, its time scaled to N.
            times.update({nm: t * N / len(sub)
                          for nm, t in interleaved(slow, 2, keep=values, clock=CLOCK).items()})
            ref = refs[group][op]
            p3 = next(t for nm, t in times.items() if nm.startswith("pytransform3d"))
            for name in alts:
                idx = sub if name.startswith("loop") else slice(None)
                xs, y = x[idx], values[name]
                if op == "exp":
                    near = d["near_exp"][idx]
                    dev = np.abs(y - ref(xs)).reshape(len(xs), -1).max(axis=1)
                    acc = ("-", "-", sci(dev.max()), sci(dev[near].max()))
                else:
                    near, exact = d["near_log"][idx], d["exact_pi"][idx]
                    back = refs[group]["exp"](y)
                    rt = np.abs(back - xs).reshape(len(xs), -1).max(axis=1)
                    dev = np.where(exact, 0.0, np.abs(y - ref(xs)).max(axis=1))
                    is_ref = name.startswith("scipy")
                    acc = (sci(rt[~exact].max()), sci(rt[exact].max()),
                           "ref" if is_ref else sci(dev.max()),
                           "ref" if is_ref else sci(dev[near].max()))
                t = times[name]
                ratio = p3 / t
                rows.append([group, op, name, sig(t * 1e3), sig(N / t / 1e6), f"{ratio:.2f}x",
                             *acc])
                out[(group, op, name)] = dict(seconds=t, ratio_vs_p3d=ratio)
    sec.say(table(["group", "op", "implementation", "ms / N", "M poses/s", "vs p3d",
                   "exp(log g)-g", "same, at pi", "dev vs scipy", "dev near pi"], rows,
                  align=["l", "l", "l", "r", "r", "r", "r", "r", "r", "r"]))
    sec.say()
    sec.say("vs p3d: pytransform3d's time over this row's time (higher is faster). "
            "exp(log g)-g: max |exp_scipy(log(g)) - g| over the log inputs except the "
            "rotations by exactly pi, which the next column covers; dev vs scipy: max "
            "|exp(x) - exp_scipy(x)| (exp rows) or |log(g) - log_scipy(g)| (log rows, exactly "
            "pi left out: the sign of the axis is free there); dev near pi: the same over the "
            "inputs within 1e-2 of pi. "
            "pytransform3d has no separate SO(3) log-from-matrix batch function returning "
            "rotation vectors; axis_angles_from_matrices (axis, angle) times the angle is "
            "used, the product included in its time.")
    checks = []
    for group in ("SE(3)", "SO(3)"):
        for op in ("exp", "log"):
            name = next(nm for nm in impls[group][op] if nm.startswith("LieSub"))
            r = out[(group, op, name)]["ratio_vs_p3d"]
            checks.append(f"{group} {op}: LieSub {r:.2f}x pytransform3d "
                          f"({'met' if r >= 2 else 'MISSED'}, target >= 2x)")
    sec.say()
    for c in checks:
        sec.say(f"- {c}")
    sec.say()
    sec.say(f"{load()} (end)")
    if results is not None:
        results["kernels"] = out
    return sec.text()


if __name__ == "__main__":
    run()
