"""Per-sample cost of the collision and estimation studies: the Python loop (one simulate(mode="sampled") per
sample; motion + measure + C estimator per sample) against the compiled loops (runtime/c/collision_loop.c,
runtime/c/estimation_loop.c), on the built-in studies' own samples, in one run.

  1. collision_map (vsa2, 3.5 s at 1 kHz, 10 RK4 substeps, encoders + alpha-beta, residual, detection, reaction):
     the kernel on the first SAMPLES samples of chunk 0 (one encoder resolution: one calibration run, counted in
     the per-sample cost as the study pays it), both caches of calibrations cleared every round;
  2. estimation_noise (vsa2, 20 s at 1 kHz): the kernel on the first SAMPLES samples of chunk 0 (one excitation)
     with the motion cached, as a worker has it; the motion itself (once per excitation and worker) apart. The
     Python loop calls today's C estimator (the study's kernel before the compiled loop, but with a faster
     estimator.c), so the kernel of the issue's baseline commit BASELINE (its pow()-based estimator.c) is timed
     too, in a subprocess from a worktree of that commit: the goal is judged against it.
Medians of ROUNDS rounds, each running both paths in turn (round robin: a change of the shared machine's load
hits both alike); the load average before, after each round and at the end is printed. The metrics of the two
paths are compared (max |difference|). No asserts: the goals are reported as met or NOT met. Written to
bench/results_loops.md.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from report import emit, goal, lines, worktree  # noqa: E402
from runtime.studies import kernels, sampling, spec  # noqa: E402

OUT = ROOT / "bench" / "results_loops.md"
SAMPLES, ROUNDS, GOAL = 5, 3, 20.0
BASELINE = "223152c"  # main when the speed issue was filed
BASELINE_RUN = """
import json, sys, time
from runtime.studies import kernels, sampling, spec
est = spec.load("estimation_noise")
cols = {k: v[:%d] for k, v in sampling.chunk(est, 0).items()}
kernels._estimation(est, {k: v[:1] for k, v in cols.items()})  # libraries built, the motion cached
t0 = time.perf_counter()
out = kernels._estimation(est, cols)
metrics = {m: list(out[m]) for m in kernels.METRICS["estimation"]}
print(json.dumps({"seconds": time.perf_counter() - t0, "metrics": metrics, "error": out["error"]}))
""" % SAMPLES


def load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def timed(fn) -> tuple[float, dict]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def diff(a: dict, b: dict, metrics, relative: bool = False) -> float:
    """max |a - b| over the metrics (relative: / max(|b|, 1e-300)); the error texts must agree."""
    assert a["error"] == b["error"], (a["error"], b["error"])
    worst = 0.0
    for m in metrics:
        x, y = np.asarray(a[m], dtype=float), np.asarray(b[m], dtype=float)
        d = np.abs(x - y) / (np.maximum(np.abs(y), 1e-300) if relative else 1.0)
        worst = max(worst, float(np.nanmax(d, initial=0.0)))
    return worst


def baseline_estimation(tree: Path) -> tuple[float, dict]:
    """(seconds, result) of the baseline commit's estimation kernel on the samples, in a fresh process."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    proc = subprocess.run([sys.executable, "-c", BASELINE_RUN], cwd=tree, env=env, check=True, capture_output=True,
                          text=True)
    out = json.loads(proc.stdout.splitlines()[-1])
    return out["seconds"], {**{m: np.array(v, dtype=float) for m, v in out["metrics"].items()}, "error": out["error"]}


def main() -> None:
    emit(f"# Compiled collision and estimation loops ({datetime.datetime.now():%Y-%m-%d %H:%M})")
    emit()
    emit(f"- machine: cpu_count={os.cpu_count()}, {platform.system()} {platform.release()}, python "
         f"{platform.python_version()}; load average (1, 5, 15 min) before: {load()}")
    col = spec.load("collision_map")
    est = spec.load("estimation_noise")
    ccols = {k: v[:SAMPLES] for k, v in sampling.chunk(col, 0).items()}
    ecols = {k: v[:SAMPLES] for k, v in sampling.chunk(est, 0).items()}
    ejson = json.dumps(est.as_dict(), sort_keys=True)
    scale = float(ecols["excitation"][0])

    def clear():
        kernels._calibration.cache_clear()
        kernels._CALIBRATED.clear()

    # warm-up: libraries built and loaded, the motions of both paths cached
    kernels._collision(col, {k: v[:1] for k, v in ccols.items()})
    kernels._estimation(est, {k: v[:1] for k, v in ecols.items()})
    kernels._estimation_python(est, {k: v[:1] for k, v in ecols.items()})
    times = {k: [] for k in ("col_py", "col_c", "est_base", "est_py", "est_c", "mot_py", "mot_c")}
    loads, d = [], {"col": 0.0, "est": 0.0, "base": 0.0}
    with worktree(BASELINE) as tree:
        baseline_estimation(tree)  # its libraries built outside the timing
        for _ in range(ROUNDS):  # round robin: a change of the machine's load hits every path alike
            t, base = baseline_estimation(tree)
            times["est_base"].append(t / SAMPLES)
            clear()
            t, a = timed(lambda: kernels._collision_python(col, ccols))
            times["col_py"].append(t / SAMPLES)
            clear()
            t, b = timed(lambda: kernels._collision(col, ccols))
            times["col_c"].append(t / SAMPLES)
            d["col"] = max(d["col"], diff(a, b, kernels.METRICS["collision"]))
            t, a = timed(lambda: kernels._estimation_python(est, ecols))
            times["est_py"].append(t / SAMPLES)
            t, b = timed(lambda: kernels._estimation(est, ecols))
            times["est_c"].append(t / SAMPLES)
            d["est"] = max(d["est"], diff(a, b, kernels.METRICS["estimation"]))
            d["base"] = max(d["base"], diff(base, b, kernels.METRICS["estimation"], relative=True))
            kernels._motion.cache_clear()
            kernels._compiled_motion.cache_clear()
            times["mot_py"].append(timed(lambda: kernels._motion(ejson, scale))[0])
            times["mot_c"].append(timed(lambda: kernels._compiled_motion(ejson, scale))[0])
            loads.append(load())
    report(times, loads, d)


def report(times: dict, loads: list, d: dict) -> None:
    med = {k: statistics.median(v) for k, v in times.items()}
    emit(f"- load average after each round: {'; '.join(loads)}")
    emit(f"- {SAMPLES} samples per path and round, medians of {ROUNDS} rounds; per sample = the kernel's wall / "
         f"{SAMPLES}; baseline: commit {BASELINE}'s kernel (the Python loop with its C estimator), in a subprocess")
    emit()
    emit("| study | baseline per sample [ms] | Python loop per sample [ms] | compiled loop per sample [ms] | "
         "compiled vs baseline | compiled vs Python loop | max metric difference |")
    emit("|---|---:|---:|---:|---:|---:|---:|")
    emit(f"| collision_map (incl. 1 calibration run per {SAMPLES} samples) | = Python loop | {med['col_py'] * 1e3:.1f} "
         f"| {med['col_c'] * 1e3:.2f} | | {med['col_py'] / med['col_c']:.1f}x | {d['col']:.1e} |")
    emit(f"| estimation_noise (motion cached) | {med['est_base'] * 1e3:.1f} | {med['est_py'] * 1e3:.1f} | "
         f"{med['est_c'] * 1e3:.2f} | {med['est_base'] / med['est_c']:.1f}x | {med['est_py'] / med['est_c']:.1f}x | "
         f"{d['est']:.1e} (vs the baseline, relative: {d['base']:.1e}) |")
    emit(f"| estimation_noise motion (once per excitation and worker, for information) | | "
         f"{med['mot_py'] * 1e3:.0f} | {med['mot_c'] * 1e3:.0f} | | {med['mot_py'] / med['mot_c']:.1f}x | |")
    emit()
    emit("- collision: the baseline's kernel is the Python loop of today (runtime/collision.py unchanged since).")
    emit("- estimation: the compiled sample is encoders + noise + its share of one est_run_group pass over 20,001 "
         "samples (both modes and the rows of one encoder resolution: 3 + 2 of the 5 samples; the filters, "
         "regressors and RLS gains computed once per sample for all of them); the Python loop is measure() + "
         "two est_run calls of today's estimator; the baseline's estimator used pow() for the powers, today's "
         "repeated products (hence the relative metric difference against it).")
    emit()
    emit("## Goals")
    emit()
    goal(f"collision_map per-sample cost >= {GOAL:g}x lower", med["col_py"] / med["col_c"] >= GOAL,
         f"{med['col_py'] / med['col_c']:.1f}x: {med['col_py'] * 1e3:.0f} ms -> {med['col_c'] * 1e3:.1f} ms")
    goal(f"estimation_noise per-sample cost >= {GOAL:g}x lower than the baseline",
         med["est_base"] / med["est_c"] >= GOAL,
         f"{med['est_base'] / med['est_c']:.1f}x: {med['est_base'] * 1e3:.0f} ms -> {med['est_c'] * 1e3:.1f} ms "
         f"({med['est_py'] / med['est_c']:.1f}x against today's Python loop, {med['est_py'] * 1e3:.0f} ms)")
    emit(f"- load average at the end: {load()}")
    OUT.write_text("\n".join(lines) + "\n")
    print(f"\nwrote {OUT}")


if __name__ == "__main__":
    main()
