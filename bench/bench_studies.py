"""Side-by-side benchmark of the study engine (runtime.studies) on the built-in fbl_robustness study (10,000
closed-loop runs of the VSA-II 5 s tracking at 1 kHz, plant M, B, k, D_q perturbed by up to +-20 %), and the
per-sample cost of collision_map and estimation_noise. Measured in one run and written to bench/results_studies.md:

  1. the batched C rollout (f.rollouts, every state, one call per chunk of 250 rows, one thread) in a loop, and
     rollouts_summary (what the chunk function runs: only what the metrics need, range and outputs in C; 8 rows
     at a time in SIMD lanes where the machine has them), and the same summary without the lanes (the library of
     the same source built without CM_LANES_OK: the loop of single rollouts, what the chunk ran before them),
  2. the study's chunk function (rollout + metrics + range check) called directly in a loop, one process, and
     the same loop in 2 independent processes at once (half the chunks each, no Dask): the machine's own
     ceiling for 2 workers (2 vCPUs that share a physical core, or another tenant, scale below 2x),
  3. studies.run() with the synchronous scheduler (Parquet per chunk, no Dask),
  4. studies.run() on a LocalCluster with 1 worker process, then 2 (the default on this machine): the whole call,
     cluster start and Parquet included, and its compute part (first chunk started, here while the cluster starts
     or on it, to last chunk written),
  5. the same 2-worker call as the first study of a fresh Python process (its worker server started cold: the
     calls of 4 after the first reuse it, see engine._forkserver); the wall goal is judged on it.

Medians of REPEATS rounds, each running every variant once in turn (round robin, so that a change of load hits
all alike); the load average (uptime) before, after each round and after is reported: the machine is shared.
No asserts: each goal is reported as met or NOT met.
"""

from __future__ import annotations

import datetime
import json
import subprocess
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path


ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from report import emit, goal, lines  # noqa: E402

from generated import _support  # noqa: E402
from runtime import studies  # noqa: E402
from runtime.studies import kernels, sampling  # noqa: E402

REPEATS = int(os.environ.get("BENCH_REPEATS", "3"))
OUT = ROOT / "bench" / "results_studies.md"
GOAL_WALL, GOAL_SCALING, GOAL_OVERHEAD = 10.0, 1.7, 0.15
PAIR = """
import json, sys, time
sys.path.insert(0, {root!r})
from runtime import studies
from runtime.studies import kernels, sampling
spec = studies.load("fbl_robustness")
d = spec.as_dict()
todo = range({part}, spec.n_chunks, 2)
kernels.run_chunk_at(d, todo[0])  # warm: the first chunk's setup is not the loop's
print("ready", flush=True)
sys.stdin.readline()
t0 = time.perf_counter()
for i in todo:
    kernels.run_chunk_at(d, i)
print(json.dumps(time.perf_counter() - t0), flush=True)
"""
COLD = """
import json, sys
sys.path.insert(0, {root!r})
from runtime import studies
spec = studies.load("fbl_robustness")
r = studies.run(spec, {folder!r}, workers=2, fresh=True, plots=False)
print(json.dumps([r.wall_s, r.compute_s]))
"""


def load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def main() -> None:
    spec = studies.load("fbl_robustness")
    parts = sampling.chunks(spec, sampling.samples(spec))
    emit("# bench_studies results: fbl_robustness (10,000 VSA-II 5 s runs at 1 kHz) on Dask")
    emit()
    emit(f"- date: {datetime.datetime.now().isoformat(timespec='seconds')}")
    emit(f"- machine: cpu_count={os.cpu_count()}, {platform.system()} {platform.release()}, python "
         f"{platform.python_version()}; load average (1, 5, 15 min) before: {load()}")
    emit(f"- study: {spec.samples} samples in {len(parts)} chunks of {spec.chunk}; median of {REPEATS} runs each")
    emit()
    f = kernels._model(spec.model)
    t = kernels._template(spec)
    c, x0, table = kernels._tracking_loop(spec.model, json.dumps(t, sort_keys=True), spec.duration, spec.period)
    step = [spec.period / spec.substeps, spec.substeps]

    def raw_loop():
        for p in parts:
            P = kernels._params(f, spec, p, "plant.")
            f.rollouts(x0, table[:-1], c.gains, step, p=P, pc=f.param_vector(), threads=1)

    def summary_loop():
        for p in parts:
            P = kernels._params(f, spec, p, "plant.")
            f.rollouts_summary(x0, table[:-1], c.gains, step, p=P, pc=f.param_vector(), every=kernels.SIGMA_EVERY,
                               threads=1)

    # the same summary on the loop of single rollouts: the library of the same source without the SIMD lanes, at the
    # runtime's flags otherwise (-O3 for a one-joint model): what the chunk ran before the lanes
    scalar = _support.ModelFunctions(f.module, "c", lanes=False)

    def scalar_loop():
        for p in parts:
            P = kernels._params(f, spec, p, "plant.")
            scalar.rollouts_summary(x0, table[:-1], c.gains, step, p=P, pc=f.param_vector(),
                                    every=kernels.SIGMA_EVERY, threads=1)

    def pair():  # 2 processes, each the chunk loop over every other chunk, started together once both are ready
        procs = [subprocess.Popen([sys.executable, "-c", PAIR.format(root=str(ROOT), part=k)], stdin=subprocess.PIPE,
                                  stdout=subprocess.PIPE, text=True) for k in (0, 1)]
        for pr in procs:
            assert pr.stdout.readline().strip() == "ready"
        t0 = time.perf_counter()
        for pr in procs:
            pr.stdin.write("go\n")
            pr.stdin.flush()
        for pr in procs:
            pr.stdout.readline()
        wall = time.perf_counter() - t0
        for pr in procs:
            pr.wait()
        return wall

    def chunk_loop():
        for p in parts:
            kernels.run_chunk(spec.as_dict(), p)

    folder = Path(tempfile.mkdtemp(prefix="bench_studies_"))
    compute = {}

    def study(scheduler, workers):
        def go():
            r = studies.run(spec, folder / f"{scheduler}-{workers}", scheduler=scheduler, workers=workers,
                            fresh=True, plots=False)
            compute.setdefault((scheduler, workers), []).append(r.compute_s)
            return r
        return go

    def cold():  # the whole studies.run() call as timed in the fresh process (not its interpreter start)
        out = subprocess.run([sys.executable, "-c", COLD.format(root=str(ROOT), folder=str(folder / "cold"))],
                             capture_output=True, text=True, check=True).stdout
        wall, comp = json.loads(out.splitlines()[-1])
        compute.setdefault("cold", []).append(comp)
        return wall

    variants = [("batched rollout (f.rollouts per chunk, every state) in a loop, 1 process", raw_loop),
                ("rollouts_summary per chunk (what the chunk runs) in a loop, 1 process", summary_loop),
                ("the same without SIMD lanes (the loop of single rollouts), 1 process", scalar_loop),
                ("chunk function (rollout + metrics + range check) in a loop, 1 process", chunk_loop),
                ("chunk function in a loop, 2 independent processes at once (half each, no Dask)", pair)]
    for name, sched, w in [("studies.run, synchronous scheduler", "synchronous", None),
                           ("studies.run, LocalCluster 1 worker", None, 1),
                           ("studies.run, LocalCluster 2 workers (default here)", None, 2)]:
        variants.append((name, study(sched, w)))
    variants.append(("studies.run, LocalCluster 2 workers, first study of a fresh process", cold))
    walls: dict[str, list[float]] = {name: [] for name, _ in variants}
    loads, result = [], None
    for _ in range(REPEATS):  # round robin: a change of the machine's load hits every variant alike
        for name, fn in variants:
            t0 = time.perf_counter()
            out = fn()
            wall = time.perf_counter() - t0
            if isinstance(out, float):  # timed inside its own process
                wall, out = out, None
            walls[name].append(wall)
            result = out if out is not None else result
        loads.append(os.getloadavg()[0])
    rows = {name: statistics.median(w) for name, w in walls.items()}
    failed = result.failed_samples
    emit("## Runs")
    emit()
    emit("| run | median wall [s] | compute part [s] | per sample [ms] | samples/s |")
    emit("|---|---:|---:|---:|---:|")
    comp = {k: statistics.median(v) for k, v in compute.items()}
    keys = [None, None, None, None, None, ("synchronous", None), (None, 1), (None, 2), "cold"]
    for (name, wall), k in zip(rows.items(), keys):
        cp = f"{comp[k]:.2f}" if k in comp else "-"
        emit(f"| {name} | {wall:.2f} | {cp} | {wall / spec.samples * 1e3:.3f} | {spec.samples / wall:,.0f} |")
    emit()
    emit(f"- {failed} of {spec.samples} samples failed (recorded with their error: k below about -6 % drives "
         "the link into the four-bar stop); the times include them")
    names = list(rows)
    raw, summ, nolanes, kern, pair2, sync, one, two, cold2 = (rows[n] for n in names)
    emit(f"- load average after: {load()}; 1-min load after each round: {', '.join(f'{x:.2f}' for x in loads)}")
    for n, w in walls.items():
        emit(f"- every wall of {n} [s]: {', '.join(f'{x:.2f}' for x in w)}")
    emit()
    emit("## Ratios")
    emit()
    emit("| comparison | ratio |")
    emit("|---|---:|")
    emit(f"| 2 workers vs 1 worker, throughput of the whole call | {one / two:.2f}x |")
    emit(f"| 2 independent processes vs 1, the chunk loop (the ceiling for 2 workers) | {kern / pair2:.2f}x |")
    emit(f"| 2 workers vs 1 worker, throughput of the compute part | {comp[(None, 1)] / comp[(None, 2)]:.2f}x |")
    emit(f"| 2 workers: a fresh process's first study vs a later one | {cold2 / two - 1:+.1%} |")
    emit(f"| 1 worker (whole call) vs the batched rollout in a loop | {one / raw - 1:+.1%} |")
    emit(f"| 1 worker (whole call) vs the chunk function in a loop (Dask + Parquet alone) | {one / kern - 1:+.1%} |")
    emit(f"| chunk function vs the bare rollout (metrics, range check) | {kern / raw - 1:+.1%} |")
    emit(f"| chunk function vs rollouts_summary (the Python part of a chunk) | {kern / summ - 1:+.1%} |")
    emit(f"| rollouts_summary vs f.rollouts (every state) | {summ / raw - 1:+.1%} |")
    emit(f"| rollouts_summary in SIMD lanes vs without (the loop of single rollouts) | {nolanes / summ:.2f}x |")
    emit(f"| synchronous run vs the chunk function in a loop (Parquet, sampling) | {sync / kern - 1:+.1%} |")
    emit()
    emit("## Per-sample cost of the other built-in studies (one process, chunk function, a few samples)")
    emit()
    emit("| study | per sample [s] | what a sample runs |")
    emit("|---|---:|---|")
    rows = [("collision_map", [0, 1, 2], "the compiled collision loop (runtime/c/collision_loop.c), 3.5 s, 10 RK4 "
             "substeps, obstacle, residual, detection and reaction in C (the calibration counted)"),
            ("estimation_noise", [0, 1, 2], "the compiled estimation loop (runtime/c/estimation_loop.c): encoders + "
             "noise, the C estimator in RESIDUAL and SENSOR mode (the recording counted)")]
    for name, k, what in rows:
        s = studies.load(name)
        cols = {key: v[k] for key, v in sampling.samples(s).items()}
        kernels._calibration.cache_clear()
        kernels._motion.cache_clear()
        t0 = time.perf_counter()
        kernels.run_chunk(s.as_dict(), cols)
        emit(f"| {name} | {(time.perf_counter() - t0) / len(k):.3f} | {what} |")
    emit()
    emit("## Goals")
    emit()
    goal(f"fbl_robustness in <= {GOAL_WALL:g} s wall on 2 cores", max(two, cold2) <= GOAL_WALL,
         f"{cold2:.2f} s for the whole studies.run() call as a fresh process's first study, {two:.2f} s as a later "
         "one, cluster start included")
    goal(f"2 workers >= {GOAL_SCALING}x the throughput of 1 worker", one / two >= GOAL_SCALING,
         f"{one / two:.2f}x (whole call), {comp[(None, 1)] / comp[(None, 2)]:.2f}x (compute part); 2 independent "
         f"processes without Dask: {kern / pair2:.2f}x")
    goal(f"Dask overhead <= {GOAL_OVERHEAD:.0%} over the chunk loop", one / kern - 1 <= GOAL_OVERHEAD,
         f"1 worker's whole call {one / kern - 1:+.1%} over the chunk function in a loop ({one / raw - 1:+.1%} over "
         "the bare rollouts)")
    OUT.write_text("\n".join(lines) + "\n")
    print(f"\nwrote {OUT}")


if __name__ == "__main__":  # the LocalCluster starts worker processes that import this module
    main()
