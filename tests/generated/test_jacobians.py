"""The exact Jacobians of every model, both backends: dynamics_jacobian [df/dx | df/du] and outputs_jacobian dy/dx
against central differences of the generated dynamics and outputs (1e-7 relative), C (our symbolic forward mode,
dynamics_tangent over the unit directions) against casadi (its own AD of the dynamics), three independent routes;
dynamics_tangent against J [dx; du]."""

from __future__ import annotations

import importlib

import numpy as np
import pytest

from conftest import MODELS
from generated import arm2_elastic
from generated._support import ModelInputError

N_STATES = 6
FD_TOL = 1e-7  # central differences: truncation ~h^2, rounding ~eps/h, at h ~ 1e-5 relative
AD_TOL = 1e-12  # C forward mode vs casadi AD: the same derivatives, other operation orders


def _points(mod, seed: int):
    rng = np.random.default_rng(seed)
    X = mod.sample_states(N_STATES, seed)
    U = rng.uniform(-1.0, 1.0, (N_STATES, len(mod.INPUT)))
    T = rng.uniform(-0.5, 0.5, (N_STATES, len(mod.EXTERNAL)))
    return X, U, T


def _central(fn, z, n_first, h_rel=1e-5):
    """Central differences of fn(z[:n_first], z[n_first:]) (rows of columns), steps relative to |z_j|."""
    cols = []
    for j in range(len(z)):
        h = h_rel * max(1.0, abs(z[j]))
        e = np.zeros(len(z))
        e[j] = h
        cols.append((fn((z + e)[:n_first], (z + e)[n_first:]) - fn((z - e)[:n_first], (z - e)[n_first:])) / (2 * h))
    return np.stack(cols, axis=-1)


def _rel(a, b) -> float:
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


@pytest.fixture(scope="module", params=MODELS)
def loaded(request):
    mod = importlib.import_module(f"generated.{request.param}")
    return mod, mod.load("c"), mod.load("casadi")


@pytest.mark.parametrize("backend", ["c", "casadi"])
def test_dynamics_jacobian_equals_central_differences(loaded, backend):
    mod, c, k = loaded
    f = c if backend == "c" else k
    nx = len(mod.STATE)
    X, U, T = _points(mod, 11)
    ext = (lambda t: t[0]) if len(mod.EXTERNAL) == 1 else (lambda t: t)
    worst = 0.0
    for x, u, t in zip(X, U, T):
        J = f.dynamics_jacobian(x, u, tau_ext=ext(t))
        assert J.shape == (nx, nx + len(mod.INPUT))
        fd = _central(lambda a, b, t=t: c.dynamics(a, b, tau_ext=ext(t)), np.concatenate([x, u]), nx)
        worst = max(worst, _rel(J, fd))
    assert worst <= FD_TOL, f"{mod.MODEL} ({backend}): {worst:.3g}"


@pytest.mark.parametrize("backend", ["c", "casadi"])
def test_outputs_jacobian_equals_central_differences(loaded, backend):
    mod, c, k = loaded
    f = c if backend == "c" else k
    X, _, _ = _points(mod, 12)
    for x in X:
        C = f.outputs_jacobian(x)
        assert C.shape == (len(mod.OUTPUT), len(mod.STATE))
        fd = _central(lambda a, b: c.outputs(a), x, len(x))
        assert _rel(C, fd) <= FD_TOL, f"{mod.MODEL} ({backend}): {_rel(C, fd):.3g}"


def test_c_forward_mode_equals_casadi_ad(loaded):
    """C loops the symbolic tangent (dynamics_tangent); casadi differentiates its dynamics graph (ca.jacobian)."""
    mod, c, k = loaded
    X, U, T = _points(mod, 13)
    Jc = c.batch("dynamics_jacobian", X, U, T)
    Jk = k.batch("dynamics_jacobian", X, U, T)
    for a, b in zip(Jc, Jk):
        assert _rel(a, b) <= AD_TOL, f"{mod.MODEL}: {_rel(a, b):.3g}"
    assert _rel(c.batch("outputs_jacobian", X), k.batch("outputs_jacobian", X)) <= AD_TOL


def test_dynamics_tangent_is_the_jacobian_times_the_direction(loaded):
    mod, c, k = loaded
    X, U, T = _points(mod, 14)
    rng = np.random.default_rng(15)
    DX, DU = rng.uniform(-1, 1, X.shape), rng.uniform(-1, 1, U.shape)
    J = c.batch("dynamics_jacobian", X, U, T)
    want = np.einsum("nij,nj->ni", J, np.hstack([DX, DU]))
    for f in (c, k):
        got = f.batch("dynamics_tangent", X, U, T, DX, DU)
        assert _rel(got, want) <= AD_TOL, f"{mod.MODEL} ({f.backend}): {_rel(got, want):.3g}"


@pytest.mark.parametrize("backend", ["c", "casadi"])
def test_a_singular_mass_matrix_fails_the_jacobian_as_the_dynamics(backend):
    """The tangent solves repeat the dynamics' solve with M(q): its failure is reported as the dynamics' own."""
    f = arm2_elastic.load(backend)
    x = np.array(arm2_elastic.NOMINAL_STATE)
    p = {"m_2": 0.0, "I_2": 0.0}
    with pytest.raises(ModelInputError, match=r"dynamics_jacobian: .*singular at every configuration"):
        f.dynamics_jacobian(x, [0.0, 0.0], p=p)
    assert arm2_elastic.FUNCTIONS["dynamics_jacobian"].checks == arm2_elastic.FUNCTIONS["dynamics"].checks
