"""A user arm mixing a serial VSA (AwAS) and a cubic SAFT: generated into a temporary package, C and casadi equal
the sympy expressions (solves by numpy), the FBL law inverts y^[r] = b + A u, and the residual sees tau_ext."""

from __future__ import annotations

import importlib
import sys

import numpy as np
import pytest

from conftest import call_single, random_args, reference, rel_err
from symbolic import models, pipeline
from symbolic.derive.functions import model_functions
from symbolic.spatial.planar import arm

CHECKED = ("dynamics", "linearizing_coordinates", "decoupling_matrix", "drift", "fbl", "gravity_free_newton",
           "gravity_free_rates", "gravity_cancellation_law", "momentum_rate", "residual_update", "energy")


def mixed_arm():
    links = [{"m": 1.0, "l": 0.4, "d": 0.2, "I": 0.01}, {"m": 0.5, "l": 0.3, "d": 0.15, "I": 5e-3}]
    return arm("arm2_mixed", links=links,
               joints=[models.awas(), models.saft_cubic()], description="AwAS on joint 1, cubic SAFT on joint 2")


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    out = tmp_path_factory.mktemp("pkgs") / "mixed_pkg"
    model = mixed_arm()
    pipeline.generate([model], out_dir=out, progress=lambda s: None)
    sys.path.insert(0, str(out.parent))
    mod = importlib.import_module("mixed_pkg.arm2_mixed")
    return model, mod, {s.name: s for s in model_functions(model)}


@pytest.mark.parametrize("backend", ["c", "casadi"])
def test_mixed_arm_matches_sympy(mixed, backend):
    model, mod, specs = mixed
    fns = mod.load(backend)
    assert mod.RELATIVE_DEGREES == (4, 4, 2) and mod.INPUT == ("tau_1", "tau_c_1", "tau_2")
    for k, name in enumerate(CHECKED):
        spec = specs[name]
        arrays = random_args(mod, spec, 40, seed=200 + k)
        ref = reference(model, spec, arrays, fns.param_vector())
        assert np.all(np.isfinite(ref)), name
        got = fns.batch(name, *arrays).reshape(40, -1)
        assert rel_err(got, ref) <= 1e-9, (name, backend, rel_err(got, ref))
        row = [a[3] for a in arrays]
        assert rel_err(call_single(fns, spec, row), ref[3]) <= 1e-9, name


def test_mixed_arm_fbl_and_residual(mixed):
    _, mod, _ = mixed
    f = mod.load("c")
    rng = np.random.default_rng(0)
    for x in mod.sample_states(8, seed=1):
        v = rng.uniform(-1, 1, 3)
        u = f.fbl(x, v)
        b, A = f.drift(x), f.decoupling_matrix(x)
        assert np.all(np.abs(b + A @ u - v) <= 1e-11 * (np.abs(b) + np.abs(A) @ np.abs(u)) + 1e-12)
        ext = rng.uniform(-1, 1, 2)
        dx = f.dynamics(x, u, tau_ext=ext)
        h = 1e-6
        dp = (f.momentum(x + h * dx) - f.momentum(x - h * dx)) / (2 * h)
        assert np.allclose(dp, f.momentum_rate(x, u) + ext, rtol=1e-6, atol=1e-7)
