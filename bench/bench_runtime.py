"""Side-by-side benchmark of runtime.simulate() on the vsa2 feedback-linearization tracking scenario.

Scenario: 5 s, q_d(t) = pi/2 / (1 + exp(10 - 4 t)), sigma_d = 3.5 / (1 + 0.5 dq_d), poles (-1, -1, -10, -10)
and (-10, -10), started on the reference (matched_state), controller at 1 kHz. Measured in one run and
written as markdown to bench/results_runtime.md:
  1. simulate(mode="sampled"): the Python loop, zero-order hold + one generated RK4 step per period (C backend),
  2. simulate(mode="compiled"): the same loop in C (with its default reference validation, and without), and the
     raw f.rollout() call alone,
  3. simulate(mode="continuous"): DOP853 at rtol = atol = 1e-12, for information,
  4. baselines a user would write without the toolchain, from the same symbolic model with sympy.lambdify:
     (a) scipy solve_ivp RK45 (rtol = atol = 1e-8) with the controller inside the right-hand side,
     (b) the same 1 kHz ZOH + one RK4 step per period in plain numpy,
  5. the sampled run with the casadi backend, for information (mode="compiled" needs the C backend).
simulate() runs with its defaults (validate=True: the reference checked before each call, its costly parts
once per reference). Wall times are medians (7 repeats; 31 for the ~ms C runs, 3 for casadi) of the call measured
here (and of r.info["wall_time_s"], the run itself);
"x real time" = 5 s / wall. No asserts: each goal is reported as met or NOT met.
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

import casadi
import numpy as np
import scipy
import sympy as sp
from scipy.integrate import solve_ivp

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import generated  # noqa: E402
from report import emit, goal, lines  # noqa: E402
from runtime import FeedbackLinearization, Logistic, StiffWhenSlow, matched_state, simulate  # noqa: E402
from symbolic import catalog  # noqa: E402
from symbolic.derive.functions import model_functions  # noqa: E402

T_FINAL, PERIOD, REPEATS, FAST_REPEATS, SLOW_REPEATS = 5.0, 1e-3, 7, 31, 3
GOAL_SAMPLED, GOAL_COMPILED = 200.0, 1800.0  # x faster than real time, simulate()'s defaults (issue 17)
OUT = ROOT / "bench" / "results_runtime.md"


def measure(fn, repeats: int) -> tuple[float, float | None, object]:
    """One warm-up call, then `repeats`: (median wall of fn(), median r.info['wall_time_s'] or None, last result)."""
    result = fn()
    walls, inner = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = fn()
        walls.append(time.perf_counter() - t0)
        if hasattr(result, "info"):
            inner.append(result.info["wall_time_s"])
    return statistics.median(walls), (statistics.median(inner) if inner else None), result


def faster(t: float, ref: float) -> str:
    return f"{ref / t:.1f}x faster" if t <= ref else f"{t / ref:.1f}x slower"


# ------------------------------------------------------------------------------------------- header
emit("# bench_runtime results: vsa2 feedback-linearization tracking, 5 s at 1 kHz")
emit()
emit(f"- date: {datetime.datetime.now().isoformat(timespec='seconds')}")
emit(f"- machine: processor={platform.processor() or platform.machine()!r}, cpu_count={os.cpu_count()}, "
     f"{platform.system()} {platform.release()}")
emit(f"- python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, "
     f"casadi {casadi.__version__}, sympy {sp.__version__}")
emit(f"- load average (1, 5, 15 min) at the start: {' '.join(f'{v:.2f}' for v in os.getloadavg())} (shared machine)")
emit()

# ------------------------------------------------------------------------------------------ scenario
f, fk = generated.load("vsa2"), generated.load("vsa2", "casadi")
q_d = Logistic(0.0, math.pi / 2, 10.0, 4.0)
sigma_d = StiffWhenSlow(q_d, sigma_init=3.5, c_sigma=0.5)


def controller(fns) -> FeedbackLinearization:
    return FeedbackLinearization(fns, q_d, sigma_d, position_poles=(-1, -1, -10, -10), stiffness_poles=(-10, -10))


c, ck = controller(f), controller(fk)
x0 = matched_state(c)
times = np.arange(int(round(T_FINAL / PERIOD)) + 1) * PERIOD
REF = c.reference(times)  # (5001, 8) reference rows on the 1 ms grid
gains = [float(g) for g in c.gains]


def run(fns, ctrl, mode, **options):
    """simulate() with its defaults (the reference validated before every call), as a user calls it."""
    return lambda: simulate(fns, T_FINAL, x0, ctrl, mode=mode, period=PERIOD, substeps=1, **options)


_, table = c.law(times)
runs: dict[str, tuple[float, float | None, np.ndarray, int]] = {}  # name -> (wall, inner wall, states, repeats)
for name, fn, reps in [
    ("ours: `simulate(mode='sampled')`, C backend (Python loop, ZOH + RK4)", run(f, c, "sampled"), REPEATS),
    ("ours: `simulate(mode='compiled')`, C rollout", run(f, c, "compiled"), FAST_REPEATS),
    ("ours: `simulate(mode='compiled', validate=False)`", run(f, c, "compiled", validate=False), FAST_REPEATS),
    ("ours: raw `f.rollout(x0, table[:-1], gains, [1e-3, 1])`",
     lambda: f.rollout(x0, table[:-1], c.gains, [PERIOD, 1]), FAST_REPEATS),
    ("ours: `simulate(mode='continuous')`, DOP853 rtol = atol = 1e-12", run(f, c, "continuous"), REPEATS),
    ("ours: `simulate(mode='sampled')`, casadi backend", run(fk, ck, "sampled"), SLOW_REPEATS),
]:
    wall, inner, r = measure(fn, reps)
    runs[name] = (wall, inner, r.states, reps)
names = list(runs)
try:
    simulate(fk, T_FINAL, x0, ck, mode="compiled", period=PERIOD)
    casadi_compiled = "ran (unexpected)"
except ValueError as exc:
    casadi_compiled = f"refused, as documented: {exc}"

# ---------------------------------------------------- baselines: sympy.lambdify + scipy / plain numpy
t0 = time.perf_counter()
m = catalog.get("vsa2")
specs = {s.name: s for s in model_functions(m)}
dyn, trk = specs["dynamics"], specs["fbl_tracking"]
xs, us, (te,) = (a.symbols for a in dyn.args)
rs, ks = trk.args[1].symbols, trk.args[2].symbols
psyms, pv = m.param_symbols, [float(p.value) for p in m.params]
if [s.name for s in psyms] != list(f.module.PARAMS) or [s.name for s in rs] != list(f.module.REFERENCE):
    raise SystemExit("symbolic parameter or reference order differs from the generated module")
dyn_l = sp.lambdify([*xs, *us, *psyms], list(dyn.out.subs(te, 0)), modules="numpy", cse=True)
trk_l = sp.lambdify([*xs, *rs, *ks, *psyms], list(trk.out), modules="numpy", cse=True)
build_s = time.perf_counter() - t0
lam_check = max(float(np.max(np.abs(np.array(trk_l(*x0, *REF[0], *gains, *pv), float)
                                      - f.fbl_tracking(x0, REF[0], c.gains)))),
                float(np.max(np.abs(np.array(dyn_l(*x0, 0.1, -0.2, *pv), float)
                                    - f.dynamics(x0, [0.1, -0.2], tau_ext=0.0)))))


def baseline_ivp() -> np.ndarray:
    def rhs(t, x):
        u = trk_l(*x, *c.reference(t), *gains, *pv)
        return np.array(dyn_l(*x, *u, *pv), dtype=float)

    sol = solve_ivp(rhs, (0.0, T_FINAL), x0, method="RK45", rtol=1e-8, atol=1e-8, t_eval=times)
    return sol.y.T


def baseline_zoh() -> np.ndarray:
    def fx(x, u):
        return np.array(dyn_l(*x, *u, *pv), dtype=float)

    ref, h = c.reference(times), PERIOD
    X = np.empty((len(times), len(x0)))
    X[0] = x0
    for k in range(len(times) - 1):
        x = X[k]
        u = trk_l(*x, *ref[k], *gains, *pv)
        k1 = fx(x, u)
        k2 = fx(x + 0.5 * h * k1, u)
        k3 = fx(x + 0.5 * h * k2, u)
        k4 = fx(x + h * k3, u)
        X[k + 1] = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return X


for name, fn in [("baseline: lambdify + `solve_ivp(RK45, rtol = atol = 1e-8)`, controller in the RHS", baseline_ivp),
                 ("baseline: lambdify, 1 kHz ZOH + RK4 loop in plain numpy", baseline_zoh)]:
    wall, _, X = measure(fn, REPEATS)
    runs[name] = (wall, None, X, REPEATS)
S, COMP, NOVAL, RAW, CONT, CAS, IVP, ZOH = names + list(runs)[len(names):]

# ------------------------------------------------------------------------------------------ report
emit(f"## 1. Runs (5 s simulated, {len(times)} output samples; median of N repeats after one warm-up)")
emit()
emit("| run | N | median wall [ms] | run itself, info wall_time_s [ms] | x real time | "
     "x real time (run itself) | max abs(q - q_d) [rad] |")
emit("|---|---:|---:|---:|---:|---:|---:|")
for name, (wall, inner, X, reps) in runs.items():
    err = float(np.max(np.abs(X[:, 0] - REF[:, 0]))) if np.all(np.isfinite(X)) else float("nan")
    inner_ms, inner_x = ("-", "-") if inner is None else (f"{inner * 1e3:.2f}", f"{T_FINAL / inner:,.0f}x")
    emit(f"| {name} | {reps} | {wall * 1e3:.2f} | {inner_ms} | {T_FINAL / wall:,.0f}x | {inner_x} | {err:.3e} |")
emit("| ours: `simulate(mode='compiled')`, casadi backend | - | n/a: needs the C backend | - | - | - | - |")
emit()
emit(f"- casadi compiled: {casadi_compiled}")
emit(f"- baseline build (model_functions + two lambdify, cse=True; not in the times above): {build_s:.2f} s; "
     f"lambdify vs C at x0 (fbl_tracking, dynamics): max abs diff {lam_check:.2e}")
emit("- the baselines take the parameters as float arguments, as the generated code does; `x real time` and the "
     "ratios below use the median wall of the whole call")
emit()

wall = {k: v[0] for k, v in runs.items()}
emit("## 2. Ratios (median wall of the whole call)")
emit()
emit("| comparison | ratio |")
emit("|---|---|")
for a, b, text in [
    (S, ZOH, "our sampled loop vs the lambdify ZOH + RK4 loop (same scheme)"),
    (COMP, ZOH, "our compiled rollout vs the lambdify ZOH + RK4 loop"),
    (S, IVP, "our sampled loop vs lambdify + solve_ivp RK45"),
    (COMP, IVP, "our compiled rollout vs lambdify + solve_ivp RK45"),
    (CONT, IVP, "our continuous DOP853 (1e-12) vs lambdify + solve_ivp RK45 (1e-8), for information"),
    (COMP, S, "our compiled rollout vs our sampled loop"),
    (RAW, COMP, "raw f.rollout vs simulate(mode='compiled')"),
    (NOVAL, COMP, "simulate(mode='compiled'): validate=False vs the default (the reference validation)"),
    (CAS, S, "our sampled loop, casadi backend vs C backend"),
]:
    emit(f"| {text} | {faster(wall[a], wall[b])} |")
emit()


def maxdiff(a: str, b: str, cols=slice(0, 1)) -> str:
    return f"{float(np.max(np.abs(runs[a][2][:, cols] - runs[b][2][:, cols]))):.2e}"


emit("## 3. Agreement (max abs difference over the 5001 samples)")
emit()
emit("| pair | q [rad] | whole state |")
emit("|---|---:|---:|")
for a, b, text in [
    (ZOH, S, "lambdify ZOH + RK4 baseline vs our sampled loop (same equations, same scheme)"),
    (COMP, S, "our compiled rollout vs our sampled loop"),
    (RAW, COMP, "raw f.rollout vs simulate(mode='compiled')"),
    (CAS, S, "casadi sampled vs C sampled"),
    (IVP, CONT, "solve_ivp RK45 (1e-8) baseline vs our continuous DOP853 (1e-12)"),
    (S, CONT, "our sampled (1 kHz ZOH) vs our continuous: the effect of sampling"),
]:
    emit(f"| {text} | {maxdiff(a, b)} | {maxdiff(a, b, slice(None))} |")
emit()

emit("## Goals (x real time of the whole simulate() call)")
emit()
goals = []
for label, key, target in [("sampled Python loop", S, GOAL_SAMPLED), ("compiled rollout", COMP, GOAL_COMPILED),
                           ("compiled rollout, validate=False", NOVAL, GOAL_COMPILED)]:
    x_total, x_run = T_FINAL / wall[key], T_FINAL / runs[key][1]
    goals.append(goal(f"{label} >= {target:g}x real time", x_total >= target,
                      f"{x_total:,.0f}x for the whole call, {x_run:,.0f}x for the run itself "
                      f"(info wall_time_s){', met on the run itself only' if x_run >= target > x_total else ''}"))
emit(f"- load average at the end: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
OUT.write_text("\n".join(lines) + "\n")
print(f"\nwrote {OUT}")
