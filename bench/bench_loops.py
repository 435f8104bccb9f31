"""Per-sample cost of the collision and estimation studies: the Python loop (one simulate(mode="sampled") per
sample; motion + measure + C estimator per sample) against the compiled loops (runtime/c/collision_loop.c,
runtime/c/estimation_loop.c), on the built-in studies' own samples, in one run.

  1. collision_map (vsa2, 3.5 s at 1 kHz, 10 RK4 substeps, encoders + alpha-beta, residual, detection, reaction):
     the kernel on the first SAMPLES samples of chunk 0 (one encoder resolution: one calibration run, counted in
     the per-sample cost as the study pays it), both caches of calibrations cleared every round;
  2. estimation_noise (vsa2, 20 s at 1 kHz): the kernel on the first SAMPLES samples of chunk 0 (one excitation)
     with the motion cached, as a worker has it; the motion itself (once per excitation and worker) apart.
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
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from report import emit, goal, lines  # noqa: E402
from runtime.studies import kernels, sampling, spec  # noqa: E402

OUT = ROOT / "bench" / "results_loops.md"
SAMPLES, ROUNDS, GOAL = 5, 3, 20.0


def load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def timed(fn) -> tuple[float, dict]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def diff(a: dict, b: dict, metrics) -> float:
    assert a["error"] == b["error"], (a["error"], b["error"])
    return max(float(np.nanmax(np.abs(np.asarray(a[m]) - np.asarray(b[m])), initial=0.0)) for m in metrics)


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
    times = {k: [] for k in ("col_py", "col_c", "est_py", "est_c", "mot_py", "mot_c")}
    loads, d_col, d_est = [], 0.0, 0.0
    for _ in range(ROUNDS):
        clear()
        t, a = timed(lambda: kernels._collision_python(col, ccols))
        times["col_py"].append(t / SAMPLES)
        clear()
        t, b = timed(lambda: kernels._collision(col, ccols))
        times["col_c"].append(t / SAMPLES)
        d_col = max(d_col, diff(a, b, kernels.METRICS["collision"]))
        t, a = timed(lambda: kernels._estimation_python(est, ecols))
        times["est_py"].append(t / SAMPLES)
        t, b = timed(lambda: kernels._estimation(est, ecols))
        times["est_c"].append(t / SAMPLES)
        d_est = max(d_est, diff(a, b, kernels.METRICS["estimation"]))
        kernels._motion.cache_clear()
        kernels._compiled_motion.cache_clear()
        times["mot_py"].append(timed(lambda: kernels._motion(ejson, scale))[0])
        times["mot_c"].append(timed(lambda: kernels._compiled_motion(ejson, scale))[0])
        loads.append(load())
    med = {k: statistics.median(v) for k, v in times.items()}
    emit(f"- load average after each round: {'; '.join(loads)}")
    emit(f"- {SAMPLES} samples per path and round, medians of {ROUNDS} rounds; per sample = the kernel's wall / "
         f"{SAMPLES}")
    emit()
    emit("| study | Python loop per sample [ms] | compiled loop per sample [ms] | ratio | max metric difference |")
    emit("|---|---:|---:|---:|---:|")
    emit(f"| collision_map (incl. 1 calibration run per {SAMPLES} samples) | {med['col_py'] * 1e3:.1f} | "
         f"{med['col_c'] * 1e3:.2f} | {med['col_py'] / med['col_c']:.1f}x | {d_col:.1e} |")
    emit(f"| estimation_noise (motion cached) | {med['est_py'] * 1e3:.1f} | {med['est_c'] * 1e3:.2f} | "
         f"{med['est_py'] / med['est_c']:.1f}x | {d_est:.1e} |")
    emit(f"| estimation_noise motion (once per excitation and worker, for information) | {med['mot_py'] * 1e3:.0f} "
         f"| {med['mot_c'] * 1e3:.0f} | {med['mot_py'] / med['mot_c']:.1f}x | |")
    emit()
    emit("## Goals")
    emit()
    goal(f"collision_map per-sample cost >= {GOAL:g}x lower", med["col_py"] / med["col_c"] >= GOAL,
         f"{med['col_py'] / med['col_c']:.1f}x: {med['col_py'] * 1e3:.0f} ms -> {med['col_c'] * 1e3:.1f} ms")
    goal(f"estimation_noise per-sample cost >= {GOAL:g}x lower", med["est_py"] / med["est_c"] >= GOAL,
         f"{med['est_py'] / med['est_c']:.1f}x: {med['est_py'] * 1e3:.0f} ms -> {med['est_c'] * 1e3:.1f} ms; the "
         "compiled sample is the C estimator's two passes over 20,001 samples (est_run, RESIDUAL and SENSOR) plus "
         "the noise draws, so more needs a faster estimator.c")
    emit(f"- load average at the end: {load()}")
    OUT.write_text("\n".join(lines) + "\n")
    print(f"\nwrote {OUT}")


if __name__ == "__main__":
    main()
