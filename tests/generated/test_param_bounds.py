"""Issue 23, section 4: parameters bounded by physics, not by their units.

A parameter some generated function divides by (a link inertia M, a motor inertia B, a spring that a closed
form inverts), or whose zero makes a validity check fail everywhere, must be > 0 (!= 0 where it has no sign);
masses, lengths, inertias, damping and stiffnesses are >= 0; an arm's M(q) must be positive definite as a
whole. An error names the parameter, never the state, where the parameter is the cause: in C (status -3), in
the Python binding (both backends), in simulate, and at generation time (the nominal values)."""

from __future__ import annotations

import ctypes
import dataclasses

import numpy as np
import pytest
import sympy as sp

from generated import _support, arm2_elastic, saft_cubic, vsa2
from generated._support import ModelInputError
from runtime import simulate
from symbolic import models
from symbolic.backends.lowering import lower
from symbolic.backends.params import bounds
from symbolic.derive.functions import derivation_and_functions
from symbolic.models import PHI, TAU, Parameter
from symbolic.spatial.planar import arm
from symbolic.models.base import ModelDefinitionError

X = np.array(vsa2.NOMINAL_STATE)
X_ARM = np.array(arm2_elastic.NOMINAL_STATE)


def test_vsa2_bounds_follow_the_expressions():
    b = vsa2.PARAM_BOUNDS
    assert (b["M"], b["B"], b["k"], b["R_over_L"]) == (">", ">", ">", "!=")  # divided by
    assert (b["m"], b["d"], b["D_q"], b["D_theta"]) == (">=",) * 4  # magnitudes nobody divides by
    assert "g0" not in b
    # the cubic SAFT's closed-form inverse (Cardano) divides by K_c; its linear K may be 0 (a pure cubic)
    assert (saft_cubic.PARAM_BOUNDS["K_c"], saft_cubic.PARAM_BOUNDS["K"]) == (">", ">=")


@pytest.mark.parametrize("backend", ["c", "casadi"])
def test_a_balanced_link_is_valid(backend):
    """m = 0: no gravity torque, exactly as the gravity-free twin g0 = 0."""
    f = vsa2.load(backend)
    u = np.array([0.3, -0.1])
    x = X + np.array([0.4, 0.1, 0.0, 0.2, 0.0, 0.0])
    balanced, twin = f.dynamics(x, u, p={"m": 0.0}), f.dynamics(x, u, p={"g0": 0.0})
    assert np.all(np.isfinite(balanced)) and np.array_equal(balanced, twin)
    assert not np.array_equal(balanced, f.dynamics(x, u))
    assert np.array_equal(f.fbl(x, [0.1, 0.0], p={"m": 0.0}), f.fbl(x, [0.1, 0.0], p={"g0": 0.0}))
    assert f.gravity_torque(x, p={"m": 0.0}) == 0.0
    f.gravity_free_state(x, p={"m": 0.0})
    f.batch("dynamics", np.tile(x, (3, 1)), np.tile(u, (3, 1)), np.zeros((3, 1)), p={"m": 0.0})


def test_a_balanced_link_simulates():
    a = simulate("vsa2", x0=X, t_final=0.05, p={"m": 0.0})
    b = simulate("vsa2", x0=X, t_final=0.05, p={"g0": 0.0})
    assert np.all(np.isfinite(a.states)) and np.allclose(a.states, b.states, rtol=0, atol=1e-12)


def _no_state(message: str) -> None:
    why = message.split(": ", 1)[1]  # after the function's name (gravity_free_state)
    assert "x = (" not in why and "state" not in why and "q=" not in why, message


@pytest.mark.parametrize("backend", ["c", "casadi"])
@pytest.mark.parametrize("name", ["M", "B"])
def test_divided_inertias_are_refused_by_name(backend, name):
    """M = 0 once passed and failed with "the state is outside the model's valid range"."""
    f = vsa2.load(backend)
    calls = [lambda p: f.dynamics(X, [0.0, 0.0], p=p), lambda p: f.fbl(X, [0.0, 0.0], p=p),
             lambda p: f.rk4(X, [0.0, 0.0], [1e-3, 1], p=p), lambda p: f.gravity_free_state(X, p=p),
             lambda p: f.batch("dynamics", np.tile(X, (2, 1)), np.zeros((2, 2)), np.zeros((2, 1)), p=p)]
    for call in calls:
        for p in ({name: 0.0}, vsa2.load(backend).param_vector({name: 0.0})):
            with pytest.raises(ModelInputError, match=rf"parameter '{name}' \[kg m\^2\] = 0.0 must be > 0") as err:
                call(p)
            _no_state(str(err.value))
    with pytest.raises(ModelInputError, match=rf"vsa2: parameter '{name}' .* must be > 0"):
        simulate("vsa2", x0=X, t_final=0.01, p={name: 0.0})


def test_rollout_rows_are_refused_by_name():
    f = vsa2.load("c")
    P = np.tile(f.param_vector(), (3, 1))
    P[1, list(vsa2.PARAMS).index("B")] = 0.0
    ref = np.tile([0.0] * 5 + [1.4, 0.0, 0.0], (4, 1))
    with pytest.raises(ModelInputError, match=r"row 1: parameter 'B' .* must be > 0"):
        f.rollouts(X, ref, [1.0, 4.0, 6.0, 4.0, 100.0, 20.0], [1e-3, 2], p=P)
    P[1] = f.param_vector({"m": 0.0})
    r = f.rollouts(X, ref, [1.0, 4.0, 6.0, 4.0, 100.0, 20.0], [1e-3, 2], p=P)
    assert list(r.status) == [0, 0, 0]


def test_the_c_prologue_applies_the_same_bounds():
    """A C caller gets status -3 for M = 0, B = 0, R_over_L = 0 and 0 for the balanced link m = 0."""
    lib = _support.load_library(vsa2)
    fn = lib.vsa2_dynamics
    fn.restype, fn.argtypes = ctypes.c_int, [ctypes.c_void_p] * 5
    names = list(vsa2.PARAMS)
    x, u, ext, out = X.copy(), np.zeros(2), np.zeros(1), np.zeros(6)

    def status(**values):
        p = np.array([vsa2.PARAMS[n] for n in names])
        for k, v in values.items():
            p[names.index(k)] = v
        return fn(x.ctypes.data, u.ctypes.data, ext.ctypes.data, p.ctypes.data, out.ctypes.data)

    assert status() == 0 and status(m=0.0) == 0 and status(R_over_L=-1.75) == 0
    assert status(M=0.0) == status(B=0.0) == status(R_over_L=0.0) == status(m=-1e-9) == -3


# ------------------------------------------------------------------------------------------------ arms


@pytest.mark.parametrize("backend", ["c", "casadi"])
def test_an_arm_with_a_massless_link_is_valid_while_M_is_positive_definite(backend):
    """Link 1 massless: link 2 (mass off joint 1, inertia) still gives M(q) positive definite."""
    f = arm2_elastic.load(backend)
    p = {"m_1": 0.0, "I_1": 0.0}
    x = X_ARM + np.array([0.3, -0.5, 0.2, -0.4, 0.0, 0.0, 0.0, 0.0])
    assert np.all(np.linalg.eigvalsh(f.mass_matrix(x, p=p)) > 0)
    assert np.all(np.isfinite(f.dynamics(x, [0.0, 0.0], p=p)))
    f.fbl(x, [0.0, 0.0], p=p)


@pytest.mark.parametrize("backend", ["c", "casadi"])
def test_a_singular_mass_matrix_names_the_parameters(backend):
    """Link 2 with neither mass nor inertia: joint 2 moves nothing, M(q) is singular everywhere; once "the mass
    matrix M(q) is not positive definite ... at x = (...)"."""
    f = arm2_elastic.load(backend)
    p = {"m_2": 0.0, "I_2": 0.0}
    for call in (lambda: f.dynamics(X_ARM, [0.0, 0.0], p=p), lambda: f.fbl(X_ARM, [0.0, 0.0], p=p),
                 lambda: f.rk4(X_ARM, [0.0, 0.0], [1e-3, 1], p=p)):
        with pytest.raises(ModelInputError, match=r"singular at every configuration \(zero: m_2 = 0, I_2 = 0\): a "
                                                  r"motion of joint\(s\) 2 moves no mass") as err:
            call()
        _no_state(str(err.value))
    # a point mass on a massless link: singular only where the two links are aligned; the parameters are named
    p = {"m_1": 0.0, "I_1": 0.0, "I_2": 0.0}
    with pytest.raises(ModelInputError, match=r"singular at q = \(q_1=0, q_2=0\) \(zero: m_1 = 0, I_1 = 0, I_2 = 0\)"):
        f.dynamics(X_ARM, [0.0, 0.0], p=p)
    bent = X_ARM.copy()
    bent[1] = 0.7
    assert np.all(np.isfinite(f.dynamics(bent, [0.0, 0.0], p=p)))
    assert arm2_elastic.PARAM_BOUNDS["m_1"] == arm2_elastic.PARAM_BOUNDS["I_1"] == ">="
    assert arm2_elastic.PARAM_BOUNDS["B_1"] == ">"


GOOD = {"m": 1.0, "l": 0.5, "d": 0.25, "I": 0.02}


@pytest.mark.parametrize("link", [{**GOOD, "m": 0.0, "I": 0.0}, {**GOOD, "I": 0.0, "d": 0.0}, {**GOOD, "l": 0.0}])
def test_arms_with_zero_link_fields_build_where_M_stays_positive_definite(link):
    """Once refused per link ("mass must be > 0", "no inertia about its joint", "length must be > 0")."""
    a = arm("ok", links=[GOOD, link, GOOD], joints=[models.saft_elastic()] * 3)
    assert len(a.params) > 12


@pytest.mark.parametrize("last, zero", [({**GOOD, "I": 0.0, "d": 0.0}, "d_3 = 0, I_3 = 0"),
                                        ({**GOOD, "m": 0.0, "I": 0.0}, "m_3 = 0, I_3 = 0")])
def test_an_arm_whose_M_is_singular_at_nominal_is_refused_naming_the_links(last, zero):
    with pytest.raises(ModelDefinitionError, match=rf"arm 'bad': the mass matrix M\(q\) is singular .* joint\(s\) "
                                                   rf"\[3\] moves no mass \(zero: {zero}\)"):
        arm("bad", links=[GOOD, GOOD, last], joints=[models.saft_elastic()] * 3)


# ------------------------------------------------------------------------------------------ user models


def _lowered(model):
    return [lower(s) for s in derivation_and_functions(model)[1]]


def test_a_user_models_divisors_are_found_in_its_expressions():
    """A spring K phi / r (r a length, divided by: > 0) with a gear ratio n that the inverse divides by (no
    unit, no sign: != 0); the damping and mass bounds come from their units."""
    K, r, n = sp.symbols("K r n")
    model = models.saft("user_spring", tau_e=K * PHI / r, inverse=TAU * r / K, gravity=n * sp.sin(sp.Symbol("q")),
                        params=[Parameter("M", 0.01, "kg m^2"), Parameter("B", 0.05, "kg m^2"),
                                Parameter("D_q", 0.0, "N m s/rad"), Parameter("D_theta", 0.0, "N m s/rad"),
                                Parameter("K", 0.1, "N m/rad"), Parameter("r", 0.5, "m"), Parameter("n", 0.2, "1")])
    low = _lowered(model)
    b = bounds(model, low)
    assert b == {"M": ">", "B": ">", "D_q": ">=", "D_theta": ">=", "K": ">", "r": ">"}
    # nominal values are checked against the derived bounds at generation
    bad = dataclasses.replace(model, params=tuple(dataclasses.replace(p, value=0.0) if p.name == "r" else p
                                                  for p in model.params))
    with pytest.raises(ModelDefinitionError, match=r"model 'user_spring': parameter 'r' \[m\] = 0.0 must be > 0"):
        bounds(bad, low)


def test_a_unitless_divisor_must_be_nonzero():
    c = sp.Symbol("c")
    model = models.saft("user_ratio", tau_e=sp.Symbol("K") * PHI / c,
                        params={**{p.name: p for p in models.saft_elastic().params}, "c": Parameter("c", 2.0, "1")})
    assert bounds(model, _lowered(model))["c"] == "!="
