"""Shared helpers: the symbolic reference of every generated function, evaluated with sympy.lambdify."""

from __future__ import annotations

import importlib
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from symbolic import models  # noqa: E402
from symbolic.derive.functions import model_functions  # noqa: E402

MODELS = tuple(models.BUILTIN)
ARMS = tuple(n for n in MODELS if models.get(n).typology == "arm")
ONE_DOF = tuple(n for n in MODELS if n not in ARMS)


@lru_cache(maxsize=None)
def specs(name: str):
    return {s.name: s for s in model_functions(models.get(name))}


def reference(model, spec, arrays, p):
    """Evaluate the un-CSE'd sympy expressions of `spec` with lambdify (numpy), rows of `arrays`."""
    import sympy as sp

    syms, cols = [], []
    for a, arr in zip(spec.args, arrays):
        for j, s in enumerate(a.symbols):
            if s not in syms:  # x0 shares q and dq with x: the first binding wins, as in the backends
                syms.append(s)
                cols.append(arr[:, j])
    syms += list(model.param_symbols)
    cols += [np.full(arrays[0].shape[0], v) for v in p]
    n = arrays[0].shape[0]
    for sv in spec.solves:  # nested evaluation: the unknowns by numpy's LU, row by row, then as columns
        def ev(e, syms=tuple(syms), cols=tuple(cols)):
            return np.broadcast_to(sp.lambdify(syms, e, modules="numpy")(*cols), (n,)).astype(float)

        k = sv.matrix.shape[0]
        A = np.stack([np.stack([ev(sv.matrix[i, j]) for j in range(k)], -1) for i in range(k)], -2)
        R = np.stack([np.stack([ev(e) for e in sv.rhs.row(i)], -1) for i in range(k)], -2)
        X = np.linalg.solve(A, R).reshape(n, -1)
        syms += list(sv.unknowns)
        cols += [X[:, j] for j in range(X.shape[1])]
    out = np.empty((n, len(spec.out)))
    for k, e in enumerate(spec.out):
        out[:, k] = np.broadcast_to(sp.lambdify(syms, e, modules="numpy")(*cols), (n,))
    return out


def random_args(mod, spec, n: int, seed: int):
    """n rows per argument: states from the model's DOMAIN; motor positions (w, guess) and gravity-free
    states (x0) near those of x; set-points and gains (pd) positive; other inputs uniform in [-1, 1]."""
    rng = np.random.default_rng(seed)
    X = mod.sample_states(n, seed)
    npos, links = X.shape[1] // 2, mod.LINKS
    arrays = [X]
    for a in spec.args[1:]:
        size = len(a.symbols)
        if a.name in ("w", "guess"):
            arrays.append(X[:, links:npos] + rng.uniform(-0.02, 0.02, size=(n, size)))
        elif a.name == "x0":
            arrays.append(X + np.hstack([np.zeros((n, links)), rng.uniform(-0.02, 0.02, (n, npos - links)),
                                         np.zeros((n, links)), rng.uniform(-0.1, 0.1, (n, npos - links))]))
        elif a.name == "pd":
            arrays.append(rng.uniform(0.1, 1.0, size=(n, size)))
        elif a.name == "step":
            arrays.append(np.tile([1e-3, 2.0], (n, 1)))
        else:
            arrays.append(rng.uniform(-1.0, 1.0, size=(n, size)))
    return arrays


def call_single(fns, spec, row_args, p=None):
    """Call the function with one row per argument (tau_ext by keyword): the public method, or for
    functions with split outputs (parts) the raw one, which takes every argument positionally."""
    plain = [r for a, r in zip(spec.args, row_args) if a.name != "tau_ext"]
    kw = {a.name: r for a, r in zip(spec.args, row_args) if a.name == "tau_ext"}
    fn = getattr(fns, ("_" if spec.parts else "") + spec.name)
    return np.ravel(fn(*plain, p=p, **kw))


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b| relative to the largest |b| of the output (per row for batches)."""
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    scale = np.maximum(np.abs(b).max(axis=1, keepdims=True), 1e-300)
    return float((np.abs(a - b) / scale).max())


# arm2_vsa2's references (lambdify of the VSA-II arm's fourth derivatives) take over 20 s per backend
@pytest.fixture(params=[pytest.param(n, marks=pytest.mark.slow) if n == "arm2_vsa2" else n for n in MODELS])
def model_name(request):
    return request.param


def gen_module(name: str):
    return importlib.import_module(f"generated.{name}")
