"""runtime.control_systems: the models as control.NonlinearIOSystem, linearize() from the exact Jacobians, the
equilibrium input, and LQR on the VSA-II closed around the nonlinear plant (examples/lqr_vsa2.py)."""

from __future__ import annotations

import sys

import control
import numpy as np
import pytest

from conftest import ROOT
from generated import arm2_elastic, panda_saft, saft_elastic, vsa2
from generated._support import ModelInputError
from runtime.control_systems import equilibrium_input, linearize, nonlinear_system
from runtime.controllers import holding_torques

sys.path.insert(0, str(ROOT / "examples"))
import lqr_vsa2  # noqa: E402

X0 = np.array(vsa2.NOMINAL_STATE)


def test_nonlinear_system_is_the_generated_model_with_its_names_and_params():
    f = vsa2.load()
    sys_ = nonlinear_system(vsa2, p={"k": 0.9 * vsa2.PARAMS["k"]})
    assert sys_.state_labels == list(vsa2.STATE) and sys_.input_labels == list(vsa2.INPUT)
    assert sys_.output_labels == list(vsa2.OUTPUT) and sys_.name == "vsa2"
    assert sys_.params["k"] == 0.9 * vsa2.PARAMS["k"] and set(sys_.params) == set(vsa2.PARAMS)
    x, u = vsa2.sample_states(1, 3)[0], np.array([0.3, -0.2])
    p = {"k": 0.9 * vsa2.PARAMS["k"]}
    assert np.array_equal(sys_.dynamics(0.0, x, u), f.dynamics(x, u, p=p))
    assert np.array_equal(sys_.output(0.0, x, u), f.outputs(x, p=p))
    # python-control's params= override per call reach the model
    assert np.array_equal(sys_.dynamics(0.0, x, u, params={"D_q": 0.5}), f.dynamics(x, u, p={**p, "D_q": 0.5}))
    # an arm: one external torque per joint, held
    arm = nonlinear_system(arm2_elastic, tau_ext=[0.1, -0.2])
    xa = arm2_elastic.sample_states(1, 0)[0]
    assert np.array_equal(arm.dynamics(0.0, xa, [0.0, 0.0]),
                          arm2_elastic.load().dynamics(xa, [0.0, 0.0], tau_ext=[0.1, -0.2]))


def test_bad_parameters_are_refused_when_the_system_is_built():
    with pytest.raises(ModelInputError, match="unknown parameter|no parameter|'nope'"):
        nonlinear_system(vsa2, p={"nope": 1.0})


@pytest.mark.parametrize("mod", [vsa2, saft_elastic, arm2_elastic, panda_saft], ids=lambda m: m.MODEL)
def test_linearize_equals_finite_differences_loosely_and_casadi_ad_tightly(mod):
    x0 = mod.sample_states(1, 5)[0]
    u0 = np.random.default_rng(5).uniform(-0.5, 0.5, len(mod.INPUT))
    lin = linearize(mod, x0, u0)
    assert lin.state_labels == list(mod.STATE) and lin.output_labels == list(mod.OUTPUT)
    fd = control.linearize(nonlinear_system(mod), x0, u0, eps=1e-6)  # python-control: forward differences
    for a, b in ((lin.A, fd.A), (lin.B, fd.B), (lin.C, fd.C), (lin.D, fd.D)):
        assert np.abs(a - b).max() <= 1e-4 * max(1.0, np.abs(b).max())
    ad = linearize(mod, x0, u0, backend="casadi")  # casadi's AD against our forward mode in C
    for a, b in ((lin.A, ad.A), (lin.B, ad.B), (lin.C, ad.C)):
        assert np.abs(a - b).max() <= 1e-12 * max(1.0, np.abs(b).max())
    assert np.all(lin.D == 0)


def test_equilibrium_input_holds_the_pre_load_and_refuses_a_moving_state():
    f = vsa2.load()
    u0 = equilibrium_input("vsa2", X0)
    assert np.allclose(u0, holding_torques(f, X0), rtol=1e-12, atol=1e-14)
    assert np.abs(f.dynamics(X0, u0)).max() <= 1e-12
    moving = X0 + np.array([0, 0, 0, 0.5, 0, 0])
    with pytest.raises(ModelInputError, match=r"vsa2: x is not an equilibrium .*dq/dt|vsa2: x is not an equilibrium"):
        equilibrium_input("vsa2", moving)
    tilted = X0 + np.array([0.4, 0, 0, 0, 0, 0])  # the springs hold the link only where tau_e balances gravity
    with pytest.raises(ModelInputError, match="not an equilibrium"):
        equilibrium_input(vsa2, tilted, p={"m": 1.0})


def test_lqr_at_the_pre_load_stabilizes_the_nonlinear_plant():
    out = lqr_vsa2.run(t_final=4.0)
    lin, K, x0 = out["linearization"], out["K"], out["x0"]
    closed = np.linalg.eigvals(lin.A - lin.B @ K)
    assert closed.real.max() < -1.0  # the linear closed loop: stable with margin
    assert np.allclose(np.sort_complex(closed), np.sort_complex(out["eigenvalues"]), atol=1e-8)
    assert np.linalg.eigvals(lin.A).real.max() > -1e-6  # open loop: not asymptotically stable (no motor damping)
    res = out["result"]
    err = np.abs(res.states - x0)
    assert err[0].max() >= 0.29  # it started away from x0 ...
    assert err[-1].max() < 1e-3  # ... and the nonlinear plant came back to the equilibrium
    assert np.all(np.isfinite(res.states)) and res.time[-1] == pytest.approx(4.0)


def test_the_example_prints_the_convergence(capsys):
    lqr_vsa2.main()
    text = capsys.readouterr().out
    assert "closed-loop eigenvalues" in text and "t = 4.0 s" in text


def test_without_python_control_the_error_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "control", None)
    with pytest.raises(ImportError, match="'control' extra"):
        linearize(vsa2, X0, np.zeros(2))
