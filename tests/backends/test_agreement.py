"""C and casadi equal the sympy expressions of every function of every model at seeded random states."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import call_single, gen_module, random_args, reference, rel_err, specs
from generated._support import CheckError
from symbolic import catalog

N = 120
TOL = 1e-10


def _perturbed(mod, seed):
    """Every parameter scaled by [0.8, 1]: a smaller R/L only widens the VSA-II range (phi_max grows)."""
    rng = np.random.default_rng(seed)
    return {k: v * rng.uniform(0.8, 1.0) for k, v in mod.PARAMS.items()}


@pytest.mark.parametrize("backend", ["c", "casadi"])
def test_every_function_matches_sympy(model_name, backend):
    mod = gen_module(model_name)
    fns = mod.load(backend)
    model = catalog.get(model_name)
    assert set(mod.FUNCTIONS) == set(specs(model_name))
    for k, (fname, spec) in enumerate(specs(model_name).items()):
        if spec.template:  # rk4: checked against a numpy RK4 below
            continue
        for p in (None, _perturbed(mod, k)):
            arrays = random_args(mod, spec, N, seed=100 + k)
            pvec = fns.param_vector(p)
            with np.errstate(invalid="ignore"):  # arccos of (7.36) where no gravity-free state exists: NaN rows
                ref = reference(model, spec, arrays, pvec)
            finite = np.isfinite(ref).all(axis=1)
            if spec.parts and not finite.all():  # a closed-form gravity-free state (7.36): only where one exists
                assert finite.sum() >= N // 3, f"{model_name}.{fname}: only {finite.sum()} of {N} rows have one"
                arrays, ref = [a[finite] for a in arrays], ref[finite]
            assert np.all(np.isfinite(ref)), f"{model_name}.{fname}: reference not finite in the domain"
            n_rows = len(ref)
            batch = fns.batch(fname, *arrays, p=p).reshape(n_rows, -1)
            assert rel_err(batch, ref) <= TOL, f"{model_name}.{fname} ({backend}, batch): {rel_err(batch, ref)}"
            rows = range(n_rows) if backend == "c" else range(0, n_rows, 12)  # casadi calls are slow; sample them
            single = np.array([call_single(fns, spec, [a[i] for a in arrays], p=p) for i in rows])
            err = rel_err(single, ref[list(rows)])
            assert err <= TOL, f"{model_name}.{fname} ({backend}, single): {err}"


def test_c_and_casadi_agree_bitwise_close(model_name):
    """Both backends evaluate the same CSE'd sequence: they agree far below the test tolerance. Newton-based
    functions are compared at the rows where a gravity-free state exists (C succeeds); most rows do."""
    mod = gen_module(model_name)
    c, k = mod.load("c"), mod.load("casadi")
    for fname, spec in specs(model_name).items():
        arrays = random_args(mod, spec, 50, seed=7)
        if spec.template in ("newton", "cancellation") or spec.parts:
            ok = []
            for i in range(50):
                row = [a[i] for a in arrays]
                try:
                    ok.append((call_single(c, spec, row), call_single(k, spec, row)))
                except CheckError:
                    continue
            assert len(ok) >= 20, f"{model_name}.{fname}: only {len(ok)} of 50 rows have a gravity-free state"
            a, b = np.array([o[0] for o in ok]), np.array([o[1] for o in ok])
            assert rel_err(a, b) <= 1e-12, fname
            continue
        # C's single calls: its batches may run in SIMD lanes with libmvec (tests/generated/test_lanes.py)
        a = np.array([call_single(c, spec, [x[i] for x in arrays]) for i in range(50)])
        b = k.batch(fname, *arrays).reshape(50, -1)
        assert rel_err(a, b) <= 1e-13, fname


@pytest.mark.parametrize("backend", ["c", "casadi"])
def test_rk4_equals_numpy_rk4_on_dynamics(model_name, backend):
    mod = gen_module(model_name)
    f = mod.load(backend)
    rng = np.random.default_rng(1)
    for x in mod.sample_states(10, seed=3):
        u, h = rng.uniform(-1, 1, len(mod.INPUT)), 2e-4
        ext = float(rng.uniform(-1, 1)) if len(mod.EXTERNAL) == 1 else rng.uniform(-1, 1, len(mod.EXTERNAL))
        y = x.copy()
        for _ in range(3):
            k1 = f.dynamics(y, u, tau_ext=ext)
            k2 = f.dynamics(y + h / 2 * k1, u, tau_ext=ext)
            k3 = f.dynamics(y + h / 2 * k2, u, tau_ext=ext)
            k4 = f.dynamics(y + h * k3, u, tau_ext=ext)
            y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        got = f.rk4(x, u, np.array([h, 3.0]), tau_ext=ext)
        assert rel_err(got, y) <= 1e-13
    x = mod.sample_states(1)[0]
    for bad in ([0.0, 1.0], [1e-3, 0.0], [1e-3, 1.5], [1e-3, 17.0]):
        with pytest.raises(CheckError, match="step must be"):
            f.rk4(x, np.zeros(len(mod.INPUT)), np.array(bad))
