"""vsa2 dynamic gravity cancellation per call from Python: C backend (Newton included) vs casadi.

States are taken along the gravity_vsa2 scenario (the loaded VSA-II under the cancellation law, 10 s),
called in order as a controller would, so that Newton warm-starts from the previous solution; a cold
start (guess = the motor positions of x) is reported too. Medians of repeated passes; results in
bench/results_gravity.md. Goal: C <= 3 us per call.
"""

from __future__ import annotations

import datetime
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
from runtime.scenarios import gravity as gravity_scenarios  # noqa: E402

GOAL_US = 3.0


def per_call_us(fn, rows, repeats: int = 9) -> float:
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for x, u0 in rows:
            fn(x, u0)
        samples.append((time.perf_counter() - t0) / len(rows) * 1e6)
    return statistics.median(samples)


def main() -> None:
    states = gravity_scenarios.gravity_vsa2()["cancellation"].states  # 1 ms apart, as at 1 kHz
    rng = np.random.default_rng(0)
    rows = [(np.ascontiguousarray(x), rng.uniform(-0.05, 0.05, 2)) for x in states]
    c, k = generated.load("vsa2", "c"), generated.load("vsa2", "casadi")
    iters = [c.gravity_cancellation(x, u0)[2]["iterations"] for x, u0 in rows]
    warm = per_call_us(c.gravity_cancellation, rows)
    cold = per_call_us(lambda x, u0: c.gravity_cancellation(x, u0, guess=x[1:3]), rows)
    raw = c._gravity_cancellation
    raw_us = per_call_us(lambda x, u0: raw(x, u0, x[1:3]), rows)
    cas = per_call_us(k.gravity_cancellation, rows[::50], repeats=3)
    diff = max(np.abs(c.gravity_cancellation(x, u0)[0] - k.gravity_cancellation(x, u0)[0]).max()
               for x, u0 in rows[::50])
    lines = [
        "# bench_gravity results", "",
        f"- date: {datetime.datetime.now().isoformat(timespec='seconds')}",
        f"- machine: {platform.machine()}, cpu_count={os.cpu_count()}, python {platform.python_version()}",
        f"- {len(rows)} states along the gravity_vsa2 scenario, in order; Newton iterations per call: median "
        f"{statistics.median(iters):.0f}, max {max(iters)}",
        "",
        "| vsa2 gravity_cancellation | us per call | vs C warm |",
        "|---|---:|---|",
        f"| C, warm start (previous solution) | {warm:.2f} | 1x |",
        f"| C, cold start (guess = motor positions of x) | {cold:.2f} | {cold / warm:.2f}x |",
        f"| C raw call (no split, no warm-start logic), cold | {raw_us:.2f} | {raw_us / warm:.2f}x |",
        f"| casadi backend (unrolled Newton) | {cas:.1f} | {cas / warm:.0f}x slower |",
        "",
        f"- max |u_C - u_casadi| = {diff:.2e} N m",
        f"- goal C <= {GOAL_US} us per call: **{'met' if warm <= GOAL_US else 'NOT met'}** ({warm:.2f} us warm)",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    (ROOT / "bench" / "results_gravity.md").write_text(text)


if __name__ == "__main__":
    main()
