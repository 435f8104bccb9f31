"""The samples of a study: a grid (every combination of the axes' values), uniform random draws, a Latin
hypercube or a scrambled Sobol sequence (scipy.stats.qmc), all from the spec's seed. Each sample also gets its
own noise seed from (spec seed, sample index), so a sample's result does not depend on where it runs.

The samples are drawn per chunk (chunk(spec, i), on the worker that runs it): a grid row from its index, random
and Sobol points by skipping ahead in their sequence, so no process ever holds every sample. Only a Latin
hypercube is drawn whole (its strata are a permutation of all samples), once per process, as an (N, axes) array.
"""

from __future__ import annotations

import functools
import warnings

import numpy as np
from scipy.stats import qmc

from .base import Spec


@functools.lru_cache(maxsize=2)
def _lhs(d: int, n: int, seed: int) -> np.ndarray:
    return qmc.LatinHypercube(d=d, seed=seed).random(n)


def unit_points(spec: Spec, start: int = 0, stop: int | None = None) -> np.ndarray:
    """Points start..stop-1 (default all) in [0, 1) for random / lhs / sobol, shape (stop - start, axes); the same
    rows as drawing all points at once."""
    d, n = len(spec.axes), spec.samples
    stop = n if stop is None else min(stop, n)
    if spec.method == "random":  # default_rng(seed).random((n, d)) draws one 64-bit output per value, row-major
        bits = np.random.PCG64(spec.seed)
        bits.advance(start * d)
        return np.random.Generator(bits).random((stop - start, d))
    if spec.method == "lhs":
        return _lhs(d, n, spec.seed)[start:stop]
    sobol = qmc.Sobol(d=d, scramble=True, seed=spec.seed)
    if start:
        sobol.fast_forward(start)
    with warnings.catch_warnings():  # "balance properties ... power of 2": true of the whole set, said per chunk
        warnings.simplefilter("ignore", UserWarning)
        return sobol.random(stop - start)


def _grid_rows(spec: Spec, start: int, stop: int) -> list[np.ndarray]:
    """Per axis, the values of grid rows start..stop-1 (itertools.product order: the last axis fastest)."""
    grids = [np.asarray(a.grid()) for a in spec.axes]
    idx = np.unravel_index(np.arange(start, stop), [len(g) for g in grids])
    return [g[i] for g, i in zip(grids, idx)]


def chunk(spec: Spec, i: int) -> dict[str, np.ndarray]:
    """Chunk i (samples i*chunk .. ): columns sample, noise_seed, then one per axis (the value the sample runs with;
    a relative axis holds the perturbation u, the parameter being nominal * (1 + u))."""
    start, stop = i * spec.chunk, min((i + 1) * spec.chunk, spec.samples)
    if spec.method == "grid":
        values = _grid_rows(spec, start, stop)
    else:
        pts = unit_points(spec, start, stop)
        values = [np.array([a.at(u) for u in pts[:, j]]) for j, a in enumerate(spec.axes)]
    cols = {"sample": np.arange(start, stop, dtype=np.int64),
            "noise_seed": np.array([np.random.SeedSequence([spec.seed, k]).generate_state(1)[0]
                                    for k in range(start, stop)], dtype=np.int64)}
    for a, v in zip(spec.axes, values):
        cols[a.name] = v
    return cols


def samples(spec: Spec) -> dict[str, np.ndarray]:
    """Every sample's columns (chunk's, concatenated): for tests and small studies; a study draws per chunk."""
    parts = [chunk(spec, i) for i in range(spec.n_chunks)]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def chunks(spec: Spec, cols: dict[str, np.ndarray]) -> list[dict[str, np.ndarray]]:
    """The columns split into consecutive chunks of spec.chunk."""
    n = len(cols["sample"])
    return [{k: v[i:i + spec.chunk] for k, v in cols.items()} for i in range(0, n, spec.chunk)]
