"""examples/optimal_control.py: the generated casadi functions in a multiple-shooting NLP (ipopt)."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from conftest import ROOT

sys.path.insert(0, str(ROOT / "examples"))
import optimal_control as oc  # noqa: E402


@pytest.fixture(scope="module")
def result():
    return oc.run(N=20)


def test_solver_succeeds_and_meets_the_boundary_conditions(result):
    sol = result["solution"]
    assert result["success"], result["status"]
    assert result["baseline"].success, result["baseline"].status
    prob = sol.problem
    # start: rest at q = 0 with the device pre-loaded to sigma_d(0), computed independently of the NLP
    f = oc.generated.load("vsa2")
    assert abs(sol.states[0, 0]) < 1e-9 and np.abs(sol.states[0, 3:]).max() < 1e-9
    assert abs(f.stiffness(sol.states[0]) - prob.sigma_d(0.0)) < 1e-8
    # end: rest at q_final
    assert abs(sol.states[-1, 0] - prob.q_final) < 1e-9
    assert np.abs(sol.states[-1, 3:]).max() < 1e-9
    # torque bound and the four-bar stops at the nodes, checked with the C backend
    assert np.abs(sol.inputs).max() <= prob.u_max + 1e-9
    assert f.batch("range_margin", sol.states).min() >= prob.margin - 1e-9


def test_nodes_obey_the_c_rk4(result):
    """The optimizer used the casadi rk4; the C rk4 in a loop, same steps, gives the same nodes: the NLP is
    feasible to ipopt's tolerance (1e-10), and the two backends agree (the error grows mildly along N)."""
    X = oc.rk4_replay(result["solution"], refine=1)
    assert np.abs(X - result["solution"].states).max() < 1e-9


def test_replay_in_the_simulator_matches_the_optimizer(result):
    """runtime.simulate (DOP853, rtol 1e-10) with the optimal torques held: it differs from the optimizer's
    nodes by the RK4 discretization error. For a 4th-order method that error is 16/15 of the step-doubling
    difference |X_h - X_h/2|; allow 1.5 times that plus the integrator's tolerance."""
    dbl = result["rk4_step_doubling"]
    assert 0 < dbl < 1e-3  # the optimizer's trajectory is resolved: well below the scale of the motion
    assert result["replay_max_state_error"] <= 1.5 * dbl + 1e-7
    assert result["replay_final_error"] <= 1.5 * dbl + 1e-7


def test_stiffness_term_beats_the_naive_moves(result):
    """The stiffness deviation is smaller than for the torque-only optimum and the constant pre-load guess."""
    dev = result["stiffness_rms"]
    assert dev < 0.5 * result["baseline_stiffness_rms"]
    assert dev < 0.5 * result["guess_stiffness_rms"]
    # and the torque-only optimum really uses less torque (the trade-off is real)
    sol, base = result["solution"], result["baseline"]
    assert np.sum(base.inputs**2) < np.sum(sol.inputs**2)


def test_plot_is_written(result, tmp_path):
    path = oc.plot(result, tmp_path / "ocp.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_problem_sizes_are_rejected():
    with pytest.raises(ValueError, match="N must be an integer >= 2"):
        oc.Problem(N=1)
    with pytest.raises(ValueError, match="substeps must be in 1..16"):
        oc.Problem(substeps=17)
    with pytest.raises(ValueError, match="outside the reachable range"):
        oc.rest_state(oc.generated.load("vsa2"), 0.0, 0.1)  # below k (R/L - 1)^2


def test_example_needs_no_sympy():
    """Like generated/ and runtime/, the example runs on numpy, scipy and casadi alone."""
    import subprocess

    code = "import sys; sys.modules['sympy'] = None; sys.path.insert(0, 'examples'); import optimal_control"
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
