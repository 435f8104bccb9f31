"""Shared helpers: the symbolic reference of every generated function, evaluated with sympy.lambdify."""

from __future__ import annotations

import ctypes
import importlib
import logging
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
ARMS = tuple(n for n in MODELS if catalog.get(n).typology == "arm")
ONE_DOF = tuple(n for n in MODELS if n not in ARMS)


@lru_cache(maxsize=None)
def specs(name: str):
    return {s.name: s for s in model_functions(catalog.get(name))}


def reference(model, spec, arrays, p):
    """Evaluate the un-CSE'd sympy expressions of `spec` with lambdify (numpy), rows of `arrays`."""

    syms, cols = [], []
    for a, arr in zip(spec.args, arrays):
        for j, s in enumerate(a.symbols):
            if s not in syms:  # x0 shares q and dq with x: the first binding wins, as in the backends
                syms.append(s)
                cols.append(arr[:, j])
    syms += list(model.param_symbols)
    cols += [np.full(arrays[0].shape[0], v) for v in p]
    n = arrays[0].shape[0]
    program = _Program(spec, syms, cols, n)  # a spatial arm's straight-line program, level by level
    program.run(0)
    for level, sv in enumerate(spec.solves, 1):  # nested evaluation: the unknowns by numpy's LU, row by row
        def ev(e, syms=tuple(syms), cols=tuple(cols)):
            return _lambdified(e, syms, cols, n)

        k = sv.matrix.shape[0]
        A = np.stack([np.stack([ev(sv.matrix[i, j]) for j in range(k)], -1) for i in range(k)], -2)
        R = np.stack([np.stack([ev(e) for e in sv.rhs.row(i)], -1) for i in range(k)], -2)
        X = np.linalg.solve(A, R).reshape(n, -1)
        syms += list(sv.unknowns)
        cols += [X[:, j] for j in range(X.shape[1])]
        program.run(level)
    out = np.empty((n, len(spec.out)))
    for k, e in enumerate(spec.out):
        out[:, k] = _lambdified(e, syms, cols, n)
    return out


def _lambdified(e, syms, cols, n: int) -> np.ndarray:
    """e at the rows of cols, lambdify over the symbols it uses only (a spatial arm binds thousands)."""
    free = e.free_symbols
    used = [(s, c) for s, c in zip(syms, cols) if s in free]
    f = _lambdify(tuple(s for s, _ in used), e)
    return np.broadcast_to(f(*[c for _, c in used]), (n,)).astype(float)


@lru_cache(maxsize=None)
def _lambdify(args: tuple, e):
    """sympy.lambdify(args, e) with numpy, once per process: printing the expression is nearly all of a
    reference's cost, and every expression is evaluated at two parameter sets and for both backends."""
    import sympy as sp

    return sp.lambdify(list(args), e, modules="numpy")


class _Program:
    """The definitions of spec.program that the function uses, evaluated in order as extra columns (numpy); level
    k: those that need the unknowns of solve k (evaluated after it)."""

    def __init__(self, spec, syms: list, cols: list, n: int):
        from sympy.printing.numpy import NumPyPrinter

        from symbolic.backends.lowering import needed_definitions, straight_line

        exprs = [*spec.out, *[c.expr for c in spec.checks], *[e for sv in spec.solves for e in (*sv.matrix, *sv.rhs)]]
        self.defs = straight_line(needed_definitions(spec.program, exprs))
        level = {u: k for k, sv in enumerate(spec.solves, 1) for u in sv.unknowns}
        for s, e in self.defs:
            level[s] = max([level.get(t, 0) for t in e.free_symbols], default=0)
        self.level, self.syms, self.cols, self.n, self.printer = level, syms, cols, n, NumPyPrinter()

    _printed: dict = {}  # (symbol, definition) -> its line: every function of an arm shares the program

    def line(self, s, e) -> str:
        key = (s, e)
        if key not in self._printed:
            self._printed[key] = f"{s.name} = {self.printer.doprint(e)}"
        return self._printed[key]

    def run(self, k: int) -> None:
        todo = [(s, e) for s, e in self.defs if self.level[s] == k]
        if not todo:
            return
        env = {"numpy": np, **{s.name: c for s, c in zip(self.syms, self.cols)}}
        exec("\n".join(self.line(s, e) for s, e in todo), env)  # noqa: S102
        for s, _ in todo:
            self.syms.append(s)
            self.cols.append(np.broadcast_to(np.asarray(env[s.name], float), (self.n,)))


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


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b| relative to the largest |b| of the output (per row for batches)."""
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    scale = np.maximum(np.abs(b).max(axis=1, keepdims=True), 1e-300)
    return float((np.abs(a - b) / scale).max())


# arm2_vsa2's references (lambdify of the VSA-II arm's fourth derivatives) take over 20 s per backend. Of the
# spatial arms only the Panda runs the generic checks (about 40 s): the UR5 would add as much again, and it is
# checked against Pinocchio in tests/spatial like the Panda.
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
