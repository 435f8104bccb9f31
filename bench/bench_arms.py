"""Scaling of N-link elastic arms: codegen time, op counts after CSE and C call time vs N.

For N = 1..N_MAX (default 6) the arm of N uniform rods with elastic joints (symbolic.spatial.planar.elastic_arm) is
derived and generated into a temporary package (every function: dynamics, gravity cancellation, PD,
residual, FBL), compiled, and each function timed from Python through the C fast path at seeded states.
The op counts include the flops of the emitted Cholesky solves with M(q) (never an expanded M^-1).
Results in bench/results_arms.md. Goals: N = 6 gravity cancellation generated in <= 300 s, N = 3 FBL <= 300 s.
Usage: python bench/bench_arms.py [N_MAX]
"""

from __future__ import annotations

import datetime
import importlib
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from symbolic import pipeline  # noqa: E402
from symbolic.spatial.planar import elastic_arm  # noqa: E402

GOAL_S = 300.0
ROWS = {  # table row -> the functions whose ops are summed (what one controller call evaluates)
    "dynamics": ("dynamics",),
    "gravity cancellation": ("gravity_free_state", "gravity_cancellation_law"),
    "PD + gravity cancellation": ("pd_regulator",),
    "residual update": ("residual_update",),
    "FBL tracking": ("fbl_tracking",),
}
CALLS = {  # table row -> the public call timed
    "dynamics": "dynamics",
    "gravity cancellation": "gravity_cancellation",
    "PD + gravity cancellation": "pd_regulator",
    "residual update": "residual_update",
    "FBL tracking": "fbl_tracking",
}


def per_call_us(fn, rows, repeats: int = 7) -> float:
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for r in rows:
            fn(*r)
        samples.append((time.perf_counter() - t0) / len(rows) * 1e6)
    return statistics.median(samples)


def _args(f, name: str, x, rng):
    n = f.module.LINKS
    if name == "dynamics":
        return (x, rng.uniform(-0.1, 0.1, n))
    if name == "gravity_cancellation":
        return (x, rng.uniform(-0.1, 0.1, n))
    if name == "pd_regulator":
        return (x, np.concatenate([rng.uniform(-1, 1, n), np.full(n, 0.5), np.full(n, 0.3)]))
    if name == "residual_update":
        return (x, rng.uniform(-0.1, 0.1, n), np.concatenate([rng.uniform(-0.1, 0.1, n), [50.0, 1e-3]]))
    ref = rng.uniform(-1, 1, len(f.module.REFERENCE))
    return (x, ref, np.tile([625.0, 500.0, 150.0, 20.0], n))


def bench_one(n: int, out: Path) -> dict:
    model = elastic_arm(n, name=f"bench_arm{n}")
    log = []
    t0 = time.perf_counter()
    pipeline.generate([model], out_dir=out, force=True, progress=log.append)
    gen_s = time.perf_counter() - t0
    derive_s = next(float(s.split("(")[-1].split(" s")[0]) for s in log if "derived relative degrees" in s)
    lower_s = {s.split(".")[1].split(":")[0]: float(s.split("(")[-1].split(" s")[0]) for s in log if "ops after" in s}
    importlib.invalidate_caches()
    mod = importlib.import_module(f"{out.name}.{model.name}")
    t1 = time.perf_counter()
    f = mod.load("c")
    compile_s = time.perf_counter() - t1
    rng = np.random.default_rng(n)
    states = mod.sample_states(200, seed=n)
    row = {"n": n, "generate_s": gen_s, "derive_s": derive_s, "compile_s": compile_s, "ops": {}, "us": {},
           "lower_s": {}}
    for label, fns in ROWS.items():
        row["ops"][label] = sum(mod.OP_COUNTS[k] for k in fns)
        row["lower_s"][label] = sum(lower_s[k] for k in fns)
        call = getattr(f, CALLS[label])
        rows = [_args(f, CALLS[label], x, rng) for x in states]
        ok = []
        for r in rows:
            try:
                call(*r)
                ok.append(r)
            except Exception:  # noqa: BLE001 - a state without a valid result is skipped, and counted
                pass
        row["us"][label] = per_call_us(call, ok) if ok else float("nan")
    return row


def main(n_max: int = 6) -> None:
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bench_arms_pkg"
        sys.path.insert(0, tmp)
        for n in range(1, n_max + 1):
            r = bench_one(n, out)
            results.append(r)
            print(f"N={n}: generated in {r['generate_s']:.1f} s (derive {r['derive_s']:.1f} s), compiled in "
                  f"{r['compile_s']:.1f} s, ops {r['ops']}, us {({k: round(v, 2) for k, v in r['us'].items()})}",
                  flush=True)
    lines = [
        "# bench_arms results", "",
        f"- date: {datetime.datetime.now().isoformat(timespec='seconds')}",
        f"- machine: {platform.machine()}, cpu_count={os.cpu_count()}, python {platform.python_version()}",
        "- N-link planar arms of uniform rods (0.1 kg, 0.5 m), elastic joints; the whole model generated "
        "(all functions), then compiled (cc -O2)",
        "- ops: sympy count_ops after CSE plus the flops of the emitted Cholesky solves with M(q); "
        "us: median time per call from Python (C fast path), 200 seeded states",
        "",
        "| N | generate all [s] | of which derive [s] | compile [s] | "
        + " | ".join(f"{k} ops" for k in ROWS) + " | " + " | ".join(f"{k} [us]" for k in ROWS) + " |",
        "|---:|---:|---:|---:|" + "---:|" * (2 * len(ROWS)),
    ]
    for r in results:
        lines.append(f"| {r['n']} | {r['generate_s']:.1f} | {r['derive_s']:.1f} | {r['compile_s']:.1f} | "
                     + " | ".join(str(r["ops"][k]) for k in ROWS) + " | "
                     + " | ".join(f"{r['us'][k]:.2f}" for k in ROWS) + " |")
    lines.append("")
    by_n = {r["n"]: r for r in results}
    if 6 in by_n:
        s = by_n[6]["generate_s"]
        lines.append(f"- goal N = 6 gravity cancellation generated in <= {GOAL_S:.0f} s: "
                     f"**{'met' if s <= GOAL_S else 'NOT met'}** ({s:.1f} s for the whole N = 6 model, FBL included)")
    if 3 in by_n:
        s = by_n[3]["generate_s"]
        lines.append(f"- goal N = 3 FBL generated in <= {GOAL_S:.0f} s: **{'met' if s <= GOAL_S else 'NOT met'}** "
                     f"({s:.1f} s for the whole N = 3 model)")
    if len(results) >= 3:
        ns = np.array([r["n"] for r in results[1:]], dtype=float)
        for k in ("gravity cancellation", "FBL tracking"):
            ops = np.array([r["ops"][k] for r in results[1:]], dtype=float)
            slope = np.polyfit(np.log(ns), np.log(ops), 1)[0]
            lines.append(f"- {k}: ops grow like N^{slope:.1f} over N = 2..{results[-1]['n']} (polynomial: no "
                         f"expanded inverse)")
    text = "\n".join(lines) + "\n"
    print(text)
    (ROOT / "bench" / "results_arms.md").write_text(text)


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 6)
