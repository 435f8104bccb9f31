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


@lru_cache(maxsize=None)
def specs(name: str):
    return {s.name: s for s in model_functions(models.get(name))}


def reference(model, spec, arrays, p):
    """Evaluate the un-CSE'd sympy expressions of `spec` with lambdify (numpy), rows of `arrays`."""
    import sympy as sp

    syms = [s for a in spec.args for s in a.symbols] + list(model.param_symbols)
    cols = [a[:, j] for a in arrays for j in range(a.shape[1])] + [np.full(arrays[0].shape[0], v) for v in p]
    n = arrays[0].shape[0]
    out = np.empty((n, len(spec.out)))
    for k, e in enumerate(spec.out):
        out[:, k] = np.broadcast_to(sp.lambdify(syms, e, modules="numpy")(*cols), (n,))
    return out


def random_args(mod, spec, n: int, seed: int):
    """n rows per argument: states from the model's DOMAIN, other inputs uniform in [-1, 1]."""
    rng = np.random.default_rng(seed)
    arrays = [mod.sample_states(n, seed)]
    for a in spec.args[1:]:
        arrays.append(rng.uniform(-1.0, 1.0, size=(n, len(a.symbols))))
    return arrays


def call_single(fns, spec, row_args, p=None):
    """Call the public method with one row per argument (tau_ext passed by keyword)."""
    plain = [r for a, r in zip(spec.args, row_args) if a.name != "tau_ext"]
    kw = {a.name: r for a, r in zip(spec.args, row_args) if a.name == "tau_ext"}
    return np.ravel(getattr(fns, spec.name)(*plain, p=p, **kw))


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b| relative to the largest |b| of the output (per row for batches)."""
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    scale = np.maximum(np.abs(b).max(axis=1, keepdims=True), 1e-300)
    return float((np.abs(a - b) / scale).max())


@pytest.fixture(params=MODELS)
def model_name(request):
    return request.param


def gen_module(name: str):
    return importlib.import_module(f"generated.{name}")
