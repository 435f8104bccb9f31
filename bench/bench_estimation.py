"""Side-by-side benchmark of the chapter 9 stiffness estimator: C (runtime/c/estimator.c) vs the Python reference.

Streams: vsa2 (3 encoders at 4096 counts, 2 residuals, 2 RLS with n = 4) from zeros under
u = (0.01 sin(0.1 pi t), 0.01 sin(0.2 pi t)) N m, and awas (encoders 4096/4096/1024, 1 residual, one separable
RLS with n m = 6 x 3 = 18, p = {g0: 0}) from x0 = (0, 0, 0.03/b, 0, 0, 0) under
u = (0.3 sin(0.2 pi t), 8e-3 sin(0.2 pi t)); both simulated with the generated rk4 (10 x 0.1 ms per 1 ms
sample), encoders floored to their counts, seeded torque noise; RESIDUAL mode, default settings otherwise.
Measured in one run and written as markdown to bench/results_estimation.md:
  1. one estimator update: (a) per update inside the C batch loop (`run`, one call over the stream),
     (b) one `CStiffnessEstimator.update` ctypes call from Python, (b') the bare ctypes call with the inputs
     already in its buffer, (c) the Python reference `StiffnessEstimator.update`;
  2. a full 20 s estimation scenario at 1 kHz (simulate, then estimate): C batch vs Python, x real time.
Times are medians of repeated passes after a warm-up pass. No asserts: the goal is reported as met or NOT met.
"""

from __future__ import annotations

import datetime
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import generated  # noqa: E402
from generated._support import find_compiler  # noqa: E402
from report import emit, goal, lines  # noqa: E402
from runtime.c_estimator import CStiffnessEstimator, library_path  # noqa: E402
from runtime.estimation import mse_msrep  # noqa: E402
from runtime.stiffness_estimation import EstimatorSettings, StiffnessEstimator  # noqa: E402

PERIOD, T_UPDATE, T_SCENARIO = 1e-3, 3.0, 20.0
REPEATS, PY_REPEATS, SCENARIO_PY_REPEATS = 15, 5, 3
GOAL_US = 2.0  # one update (residual + filter + RLS, n = 4) in C called from Python
OUT = ROOT / "bench" / "results_estimation.md"

SETUPS = {  # model: (counts, settings, p, x0(fns), u(t), torque noise sd)
    "vsa2": ({"q": 4096, "theta1": 4096, "theta2": 4096}, EstimatorSettings(), None,
             lambda f: np.zeros(6),
             lambda t: (0.01 * math.sin(0.1 * math.pi * t), 0.01 * math.sin(0.2 * math.pi * t)), (1e-4, 1e-4)),
    "awas": ({"q": 4096, "theta": 4096, "theta_c": 1024}, EstimatorSettings(n=6, m=3), {"g0": 0.0},
             lambda f: np.array([0.0, 0.0, 0.03 / f.module.PARAMS["b"], 0.0, 0.0, 0.0]),
             lambda t: (0.3 * math.sin(0.2 * math.pi * t), 8e-3 * math.sin(0.2 * math.pi * t)), (3e-3, 8e-5)),
}


def stream(name: str, seconds: float):
    """(fns, X, Z, TAU): true states, quantized encoder readings, noisy torques, one row per 1 ms sample."""
    fns = generated.load(name)
    counts, _, p, x0, u_of, noise = SETUPS[name]
    pv, step = fns.param_vector(p), np.array([1e-4, 10.0])
    n = int(round(seconds / PERIOD))
    X, U = np.empty((n, 6)), np.empty((n, 2))
    x = x0(fns)
    for k in range(n):
        X[k], U[k] = x, u_of(k * PERIOD)
        x = fns.rk4(x, U[k], step, p=pv)
    res = 2 * np.pi / np.array([counts[s] for s in fns.module.STATE[:3]])
    Z = np.floor(X[:, :3] / res) * res
    TAU = U + np.random.default_rng(7).normal(size=U.shape) * noise
    return fns, X, Z, TAU


def estimators(name: str, fns):
    counts, settings, p, *_ = SETUPS[name]
    return (lambda: CStiffnessEstimator(fns, counts, settings, p=p),
            lambda: StiffnessEstimator(fns, counts, settings, p=p))


def median_pass(fn, repeats: int) -> tuple[float, float]:
    """One warm-up call, then the medians [s] of the wall and of the process CPU time of `repeats` calls of fn()
    (each makes its own estimator). The machine is shared: CPU time leaves out the time other jobs hold the core."""
    fn()
    runs = [fn() for _ in range(repeats)]
    return statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs)


def timed(make, body):
    def one() -> tuple[float, float]:
        est = make()
        t0, c0 = time.perf_counter(), time.process_time()
        body(est)
        return time.perf_counter() - t0, time.process_time() - c0
    return one


def per_update(name: str) -> dict[str, float]:
    """us per update: C batch, C update from Python, bare ctypes call, Python reference."""
    fns, _, Z, TAU = stream(name, T_UPDATE)
    make_c, make_py = estimators(name, fns)
    rows = [(np.ascontiguousarray(z), np.ascontiguousarray(t)) for z, t in zip(Z, TAU)]
    n = len(rows)

    def c_loop(est):
        upd = est.update
        for z, t in rows:
            upd(z, t)

    def bare(est):  # the inputs stay in the buffer: the C update and the ctypes call alone
        est.update(*rows[0])
        fn, args = est._update_fn, est._update_args
        for _ in range(n):
            fn(*args)

    def py_loop(est):
        upd = est.update
        for z, t in rows[: n // 3]:
            upd(z, t)

    us = {}
    for key, make, body, reps, count in [("batch", make_c, lambda est: est.run(Z, TAU), REPEATS, n),
                                         ("update", make_c, c_loop, REPEATS, n), ("bare", make_c, bare, REPEATS, n),
                                         ("python", make_py, py_loop, PY_REPEATS, n // 3)]:
        wall, cpu = median_pass(timed(make, body), reps)
        us[key], us[key + "_cpu"] = wall / count * 1e6, cpu / count * 1e6
    c, py = make_c(), make_py()  # agreement over the stream, one update at a time
    s_c = np.array([c.update(z, t) for z, t in rows])
    s_py = np.array([py.update(z, t) for z, t in rows])
    us["agree"] = float(np.max(np.abs(s_c - s_py)) / np.max(np.abs(s_py)))
    return us


def scenario(name: str) -> dict[str, float]:
    t0 = time.perf_counter()
    fns, X, Z, TAU = stream(name, T_SCENARIO)
    sim = time.perf_counter() - t0
    make_c, make_py = estimators(name, fns)
    c_wall, c_cpu = median_pass(timed(make_c, lambda est: est.run(Z, TAU)), REPEATS)

    def py_run(est):
        upd = est.update
        for z, t in zip(Z, TAU):
            upd(z, t)

    py_wall, py_cpu = median_pass(timed(make_py, py_run), SCENARIO_PY_REPEATS)
    s_c = make_c().run(Z, TAU)["stiffness"]
    py = make_py()
    s_py = np.array([py.update(z, t) for z, t in zip(Z, TAU)])
    p = SETUPS[name][2]
    true = fns.batch("stiffness", X, p=fns.param_vector(p))
    last = slice(-5000, None)
    _, msrep = mse_msrep(true[last], s_c[last])
    return {"sim": sim, "c": c_wall, "py": py_wall, "c_cpu": c_cpu, "py_cpu": py_cpu,
            "agree": float(np.max(np.abs(s_c - s_py)) / np.max(np.abs(s_py))),
            "msrep": msrep, "final_est": float(s_c[-1]), "final_true": float(true[-1])}


def faster(t: float, ref: float) -> str:
    return f"{ref / t:.1f}x faster" if t <= ref else f"{t / ref:.1f}x slower"


def main() -> None:
    emit("# bench_estimation results: chapter 9 stiffness estimator, C vs the Python reference")
    emit()
    emit(f"- date: {datetime.datetime.now().isoformat(timespec='seconds')}")
    emit(f"- machine: processor={platform.processor() or platform.machine()!r}, cpu_count={os.cpu_count()}, "
         f"{platform.system()} {platform.release()} (shared with other jobs: medians, not minima)")
    emit(f"- python {platform.python_version()}, numpy {np.__version__}; C library {library_path().name} built with "
         f"{os.path.basename(find_compiler())} and the flags of generated/_support.py")
    emit("- RESIDUAL mode, EstimatorSettings defaults (T = 1 ms, K_I = 300, P0 = 1e6, c = 1e-5, V_a = 10); "
         "awas with n = 6, m = 3")
    emit()
    per = {name: per_update(name) for name in SETUPS}
    emit(f"## 1. One estimator update ({T_UPDATE:g} s stream, {int(T_UPDATE / PERIOD)} samples; median of "
         f"{REPEATS} passes, Python {PY_REPEATS} passes over a third of it)")
    emit()
    emit("Each cell: median wall / median process CPU time, us per update.")
    emit()
    emit("| model | estimator | (a) C batch loop | (b) C `update` from Python | (b') bare ctypes call "
         "| (c) Python `StiffnessEstimator.update` | (c)/(a) | (c)/(b) | (b)/(a) | max rel. diff C vs Python |")
    emit("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    what = {"vsa2": "3 MKKF channels + 2 residuals + 2 RLS, n = 4", "awas": "3 MKKF channels + 1 residual + 1 RLS, "
            "n m = 18"}
    for name, u in per.items():
        cells = " | ".join(f"{u[k]:.{d}f} / {u[k + '_cpu']:.{d}f}" for k, d in (("batch", 3), ("update", 3),
                                                                                ("bare", 3), ("python", 1)))
        emit(f"| {name} | {what[name]} | {cells} | {u['python'] / u['batch']:,.0f}x | "
             f"{u['python'] / u['update']:,.0f}x | {u['update'] / u['batch']:.1f}x | {u['agree']:.1e} |")
    emit()
    emit("- ratios from the wall medians")
    emit("- (a) includes the transmission quantities (tau_e, sigma, dsigma, d2sigma), state and residual written per "
         "sample; (b) copies z and tau into the ctypes buffer, one `est_update_packed` call, and returns the "
         "stiffness; (b') is that call alone")
    emit()
    scen = {name: scenario(name) for name in SETUPS}
    emit(f"## 2. Full {T_SCENARIO:g} s estimation scenario at 1 kHz ({int(T_SCENARIO / PERIOD)} samples; C median of "
         f"{REPEATS}, Python of {SCENARIO_PY_REPEATS})")
    emit()
    emit("| model | simulate (rk4, for information) [ms] | C `run` [ms] | Python loop [ms] | C x real time "
         "| Python x real time | C vs Python | max rel. diff | MSREP last 5 s [%] | sigma at 20 s: estimate / true |")
    emit("|---|---:|---:|---:|---:|---:|---|---:|---:|---|")
    for name, s in scen.items():
        emit(f"| {name} | {s['sim'] * 1e3:.0f} | {s['c'] * 1e3:.2f} (CPU {s['c_cpu'] * 1e3:.2f}) | "
             f"{s['py'] * 1e3:,.0f} (CPU {s['py_cpu'] * 1e3:,.0f}) | "
             f"{T_SCENARIO / s['c']:,.0f}x | {T_SCENARIO / s['py']:.1f}x | {faster(s['c'], s['py'])} | "
             f"{s['agree']:.1e} | {s['msrep']:.3g} | {s['final_est']:.4g} / {s['final_true']:.4g} |")
    emit()
    emit("## Goal")
    emit()
    u = per["vsa2"]
    ok_wall, ok_cpu = u["update"] <= GOAL_US, u["update_cpu"] <= GOAL_US
    goal(f"one update (residual + filter + RLS, n = 4) <= {GOAL_US:g} us in C called from Python", ok_wall,
         f"vsa2: {u['update']:.2f} us median wall, {u['update_cpu']:.2f} us median CPU time per `update` call from "
         f"Python; the bare ctypes call {u['bare']:.2f} us, the C work {u['batch']:.2f} us (batch loop)"
         + ("; met on CPU time only: other jobs on this shared machine inflate the wall" if ok_cpu and not ok_wall
            else ""))
    OUT.write_text("\n".join(lines) + "\n")
    print(f"\nwrote {OUT}")


if __name__ == "__main__":
    main()
