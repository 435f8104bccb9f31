"""Call latency for the summary table and the benchmarks."""

from __future__ import annotations

import time


def median_us(call, n: int) -> float:
    """Median over 7 rounds of the time of one call in microseconds (n calls a round)."""
    import statistics

    samples = []
    for _ in range(7):
        t0 = time.perf_counter()
        for _ in range(n):
            call()
        samples.append((time.perf_counter() - t0) / n * 1e6)
    return statistics.median(samples)
