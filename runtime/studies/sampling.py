"""The samples of a study: a grid (every combination of the axes' values), uniform random draws, a Latin
hypercube or a scrambled Sobol sequence (scipy.stats.qmc), all from the spec's seed. Each sample also gets its
own noise seed from (spec seed, sample index), so a sample's result does not depend on where it runs."""

from __future__ import annotations

import itertools

import numpy as np
from scipy.stats import qmc

from .spec import Spec


def unit_points(spec: Spec) -> np.ndarray:
    """(samples, axes) points in [0, 1) for random / lhs / sobol."""
    d, n = len(spec.axes), spec.samples
    if spec.method == "random":
        return np.random.default_rng(spec.seed).random((n, d))
    if spec.method == "lhs":
        return qmc.LatinHypercube(d=d, seed=spec.seed).random(n)
    return qmc.Sobol(d=d, scramble=True, seed=spec.seed).random(n)


def samples(spec: Spec) -> dict[str, np.ndarray]:
    """Columns: sample (0..N-1), noise_seed, then one per axis (the value the sample runs with; a relative axis
    holds the perturbation u, the parameter being nominal * (1 + u))."""
    if spec.method == "grid":
        rows = list(itertools.product(*(a.grid() for a in spec.axes)))
    else:
        rows = [[a.at(u) for a, u in zip(spec.axes, point)] for point in unit_points(spec)]
    cols = {"sample": np.arange(len(rows), dtype=np.int64),
            "noise_seed": np.array([np.random.SeedSequence([spec.seed, i]).generate_state(1)[0]
                                    for i in range(len(rows))], dtype=np.int64)}
    for j, a in enumerate(spec.axes):
        cols[a.name] = np.array([r[j] for r in rows])
    return cols


def chunks(spec: Spec, cols: dict[str, np.ndarray]) -> list[dict[str, np.ndarray]]:
    """The samples split into consecutive chunks of spec.chunk."""
    n = len(cols["sample"])
    return [{k: v[i:i + spec.chunk] for k, v in cols.items()} for i in range(0, n, spec.chunk)]
