"""Shared helpers: the symbolic reference of every generated function, its sympy expressions evaluated with numpy."""

from __future__ import annotations

import ctypes
import functools
import importlib
import logging
import re
import sys
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from symbolic import catalog  # noqa: E402
from symbolic.derive.functions import model_functions  # noqa: E402

MODELS = tuple(catalog.BUILTIN)
ARMS = tuple(n for n in MODELS if importlib.import_module(f"generated.{n}").TYPOLOGY == "arm")  # builds no model
ONE_DOF = tuple(n for n in MODELS if n not in ARMS)


@lru_cache(maxsize=None)
def specs(name: str):
    return {s.name: s for s in model_functions(catalog.get(name))}


def reference(model, spec, arrays, p):
    """The un-CSE'd sympy expressions of `spec` at the rows of `arrays`: their trees walked with numpy (_Numeric),
    the arm's program definitions as they are needed and the solves' unknowns by numpy's LU, row by row."""
    env = {}
    for a, arr in zip(spec.args, arrays):
        for j, s in enumerate(a.symbols):
            env.setdefault(s, arr[:, j])  # x0 shares q and dq with x: the first binding wins, as in the backends
    env.update({s: float(v) for s, v in zip(model.param_symbols, p)})
    n = arrays[0].shape[0]
    ev = _Numeric(env, spec.program, n)
    for sv in spec.solves:  # nested evaluation: each solve's unknowns before the expressions that use them
        k = sv.matrix.shape[0]
        A = np.stack([np.stack([ev(sv.matrix[i, j]) for j in range(k)], -1) for i in range(k)], -2)
        R = np.stack([np.stack([ev(e) for e in sv.rhs.row(i)], -1) for i in range(k)], -2)
        X = np.linalg.solve(A, R).reshape(n, -1)
        ev.bind(dict(zip(sv.unknowns, X.T)))
    return np.stack([ev(e) for e in spec.out], -1).reshape(n, len(spec.out))


class _Numeric:
    """Sympy expressions evaluated by walking their trees with numpy, each node once (memo): the reference is
    sympy's own expression, read node by node, with no printer in between (neither ours nor lambdify's, whose
    printing was most of the cost: an arm's program is thousands of definitions). The program's definitions are
    evaluated where an expression first needs them. A node type without a rule here goes through lambdify."""

    FUNCTIONS = {"sin": np.sin, "cos": np.cos, "tan": np.tan, "asin": np.arcsin, "acos": np.arccos,
                 "atan": np.arctan, "atan2": np.arctan2, "exp": np.exp, "log": np.log, "sinh": np.sinh,
                 "cosh": np.cosh, "tanh": np.tanh, "Abs": np.abs, "sign": np.sign, "Max": np.maximum,
                 "Min": np.minimum, "StrictLessThan": np.less, "LessThan": np.less_equal,
                 "StrictGreaterThan": np.greater, "GreaterThan": np.greater_equal, "Equality": np.equal,
                 "Unequality": np.not_equal, "And": np.logical_and, "Or": np.logical_or, "Not": np.logical_not}

    def __init__(self, env: dict, program, n: int):
        self.env, self.defs, self.n, self.memo = env, dict(program), n, {}

    def bind(self, values: dict) -> None:
        self.env.update(values)

    def __call__(self, e) -> np.ndarray:
        return np.broadcast_to(np.asarray(self.value(e), dtype=float), (self.n,))

    def value(self, e):
        if e in self.memo:
            return self.memo[e]
        if e.is_Symbol:
            v = self.env[e] if e in self.env else self.value(self.defs[e])
        elif e.is_Number or e.is_NumberSymbol:
            v = float(e)
        elif e.is_Boolean and e.is_Atom:  # true, false
            v = bool(e)
        elif e.is_Add or e.is_Mul:
            op = np.add if e.is_Add else np.multiply
            args = [self.value(a) for a in e.args]
            v = args[0]
            for a in args[1:]:
                v = op(v, a)
        elif e.is_Pow:
            v = np.power(np.asarray(self.value(e.base), dtype=float), self.value(e.exp))
        elif type(e).__name__ == "Piecewise":
            conds = [np.broadcast_to(self.value(c), (self.n,)) for _, c in e.args]
            v = np.select(conds, [np.broadcast_to(self.value(x), (self.n,)) for x, _ in e.args], np.nan)
        elif type(e).__name__ == "Heaviside":
            v = np.heaviside(self.value(e.args[0]), float(e.args[1]) if len(e.args) > 1 else 0.5)
        elif type(e).__name__ in self.FUNCTIONS:
            f, args = self.FUNCTIONS[type(e).__name__], [self.value(a) for a in e.args]
            v = f(*args) if len(args) <= 2 else functools.reduce(f, args)
        else:
            free = sorted(e.free_symbols, key=lambda s: s.name)
            v = _lambdify(tuple(free), e)(*[self.value(s) for s in free])
        self.memo[e] = v
        return v


@lru_cache(maxsize=None)
def _lambdify(args: tuple, e):
    """sympy.lambdify(args, e) with numpy, once per process."""
    import sympy as sp

    return sp.lambdify(list(args), e, modules="numpy")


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


def cpu_flags() -> set[str]:
    """The CPU's feature flags (/proc/cpuinfo; empty where there is none): what the runtime reads for its flags."""
    from generated._support import _cpu_flags

    return _cpu_flags()


def lanes_expected(flags) -> bool:
    """Whether a library built with `flags` runs its batches in SIMD lanes here: built with them, on a CPU with
    AVX2."""
    from generated._support import LANE_FLAGS

    return LANE_FLAGS[-1] in flags and "avx2" in cpu_flags()


def lane_functions(mod) -> list[str]:
    """The functions whose batch has lanes in the model's generated C."""
    src = (Path(mod.__file__).parent / f"{mod.MODEL}.c").read_text()
    return re.findall(r"static int (\w+)_lanes\(long n", src)


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b| relative to the largest |b| of the output (per row for batches)."""
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    scale = np.maximum(np.abs(b).max(axis=1, keepdims=True), 1e-300)
    return float((np.abs(a - b) / scale).max())


# arm2_vsa2 (the VSA-II arm's fourth derivatives: its derivation and calls) is slow. Of the spatial arms only the
# Panda runs the generic checks: the UR5 would add as much again, and it is checked against Pinocchio in
# tests/spatial like the Panda.
@pytest.fixture(params=[pytest.param(n, marks=pytest.mark.slow) if n == "arm2_vsa2" else n for n in MODELS
                        if n != "ur5_saft"])
def model_name(request):
    return request.param


def gen_module(name: str):
    return importlib.import_module(f"generated.{name}")


@pytest.fixture
def lane_free(monkeypatch):
    """$COMPLIANT_NO_LANES=1 for a test that builds models of its own and runs no batch (their children inherit it):
    its one-joint libraries compile in a third of the time. The lanes are tested on the built-ins
    (tests/generated/test_lanes.py) and on four of the spring zoo's models."""
    from generated import _support

    monkeypatch.setenv(_support.NO_LANES_ENV, "1")


def scalar_library(mod) -> ctypes.CDLL:
    """The model's library without lanes: every batch the loop of single calls, rollouts_summary the loop of
    single rollouts."""
    from generated import _support

    return _support.load_library(mod, lanes=False)


def scalar_summary(f):
    """A binding of f's model on its library without lanes: rollouts_summary bit for bit the runs of rollouts()
    (the lanes' summary is within ulps of it: tests/studies/test_tracking_summary.py)."""
    from generated._support import ModelFunctions

    return ModelFunctions(f.module, "c", lanes=False)


@contextmanager
def local_cluster(n_workers: int):
    """A Dask client on a LocalCluster of n_workers single-threaded worker processes (the studies' tests)."""
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                                       dashboard_address=":0", scheduler_kwargs={"dashboard": False},
                                       silence_logs=logging.ERROR)
    client = distributed.Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()
