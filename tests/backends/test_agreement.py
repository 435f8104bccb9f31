"""C and casadi equal the sympy expressions of every function of every model at seeded random states."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import call_single, gen_module, random_args, reference, rel_err, specs
from symbolic import models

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
    model = models.get(model_name)
    assert set(mod.FUNCTIONS) == set(specs(model_name))
    for k, (fname, spec) in enumerate(specs(model_name).items()):
        for p in (None, _perturbed(mod, k)):
            arrays = random_args(mod, spec, N, seed=100 + k)
            pvec = fns.param_vector(p)
            ref = reference(model, spec, arrays, pvec)
            assert np.all(np.isfinite(ref)), f"{model_name}.{fname}: reference not finite in the domain"
            batch = fns.batch(fname, *arrays, p=p).reshape(N, -1)
            assert rel_err(batch, ref) <= TOL, f"{model_name}.{fname} ({backend}, batch): {rel_err(batch, ref)}"
            rows = range(N) if backend == "c" else range(0, N, 12)  # casadi calls are slow; sample them
            single = np.array([call_single(fns, spec, [a[i] for a in arrays], p=p) for i in rows])
            err = rel_err(single, ref[list(rows)])
            assert err <= TOL, f"{model_name}.{fname} ({backend}, single): {err}"


def test_c_and_casadi_agree_bitwise_close(model_name):
    """Both backends evaluate the same CSE'd sequence: they agree far below the test tolerance."""
    mod = gen_module(model_name)
    c, k = mod.load("c"), mod.load("casadi")
    for fname, spec in specs(model_name).items():
        arrays = random_args(mod, spec, 50, seed=7)
        a, b = c.batch(fname, *arrays).reshape(50, -1), k.batch(fname, *arrays).reshape(50, -1)
        assert rel_err(a, b) <= 1e-13, fname
