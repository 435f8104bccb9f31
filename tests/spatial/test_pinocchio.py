"""Acceptance of issue 15: the generated spatial arms against Pinocchio at 200 random states, both backends. The
reference is Pinocchio's model of the whole URDF reduced to the chain (issue 23: the Panda's fingers count).

M, nonlinear effects, g, inverse dynamics, frame placements and Jacobians to 1e-12 (relative to the largest
reference entry of each quantity); the elastic-joint link accelerations equal Pinocchio's ABA with tau_e and the
wrench mapped through the Jacobian to 1e-11. A deliberately wrong model (one mass off by 1e-9, one joint
placement off by 1 nm) fails the same comparison.
"""

from __future__ import annotations

import numpy as np
import pytest

import generated

from spatial_ref import ROBOTS, reference, rel, states

pin = pytest.importorskip("pinocchio")
N_STATES = 200
TOL = 1e-12


@pytest.fixture(scope="module", params=sorted(ROBOTS))
def robot(request):
    name = request.param
    f = generated.load(name)
    return name, f, reference(name), states(f, N_STATES, seed=15)


def _ours(fn, x, ddq, frames):
    out = {"M": fn.mass_matrix(x), "h": fn.nonlinear_effects(x), "g": fn.gravity_torque(x),
           "tau": fn.inverse_dynamics(x, ddq)}
    for fr in frames:
        out[f"pose {fr}"] = getattr(fn, f"pose_{fr}")(x)
        out[f"J {fr}"] = getattr(fn, f"jacobian_{fr}")(x)
    return out


def _worst(name, fn, model, xs, p=None):
    frames = ROBOTS[name][3]
    N = model.n
    half = xs.shape[1] // 2
    rng = np.random.default_rng(3)
    worst = {}
    for x in xs:
        ddq = rng.uniform(-5, 5, N)
        ref = model.quantities(x[:N], x[half:half + N], ddq, frames)
        mine = _ours(fn, x, ddq, frames) if p is None else {k: v for k, v in _ours_p(fn, x, ddq, frames, p).items()}
        for k in ref:
            worst[k] = max(worst.get(k, 0.0), rel(mine[k], ref[k]))
    return worst


def _ours_p(fn, x, ddq, frames, p):
    out = {"M": fn.mass_matrix(x, p=p), "h": fn.nonlinear_effects(x, p=p), "g": fn.gravity_torque(x, p=p),
           "tau": fn.inverse_dynamics(x, ddq, p=p)}
    for fr in frames:
        out[f"pose {fr}"] = getattr(fn, f"pose_{fr}")(x, p=p)
        out[f"J {fr}"] = getattr(fn, f"jacobian_{fr}")(x, p=p)
    return out


@pytest.mark.parametrize("backend", ["c", "casadi"])
def test_rigid_body_terms_and_kinematics_equal_pinocchio(robot, backend):
    name, f, model, xs = robot
    fn = f if backend == "c" else f.module.load("casadi")
    worst = _worst(name, fn, model, xs)
    assert len(worst) == 4 + 2 * len(ROBOTS[name][3])
    assert max(worst.values()) < TOL, worst


def test_a_wrong_model_fails_the_comparison(robot):
    """The comparison can fail: a mass 1e-9 off (our side), a joint placement 1 nm off (Pinocchio's side)."""
    name, f, model, xs = robot
    p = dict(f.module.PARAMS)
    p["m_3"] *= 1 + 1e-9
    worst = _worst(name, f, model, xs[:20], p=p)
    assert worst["M"] > 10 * TOL and worst["g"] > 10 * TOL, worst
    assert worst[f"pose {ROBOTS[name][2]}"] < TOL  # a mass changes no kinematics
    shifted = reference(name)
    shifted.model.jointPlacements[3].translation[0] += 1e-9
    shifted.data = shifted.model.createData()
    worst = _worst(name, f, shifted, xs[:20])
    assert worst[f"pose {ROBOTS[name][2]}"] > 10 * TOL, worst


def test_elastic_link_accelerations_equal_aba_with_tau_e(robot):
    """ddq of the generated dynamics = ABA(q, dq, -tau_e - D_q dq + J^T F + tau_ext) to 1e-11."""
    name, f, model, xs = robot
    N = model.n
    half = xs.shape[1] // 2
    rng = np.random.default_rng(4)
    tip = ROBOTS[name][2]
    D_q = np.array([f.module.PARAMS[f"D_q_{i}"] for i in range(1, N + 1)])
    worst = 0.0
    for x in xs:
        u = rng.uniform(-20, 20, len(f.module.INPUT))
        ext = np.concatenate([rng.uniform(-50, 50, 6), rng.uniform(-5, 5, N)])
        ddq = f.dynamics(x, u, tau_ext=ext)[half:half + N]
        q, dq = x[:N], x[half:half + N]
        J = model.jacobian(q, tip)
        tau = -f.flexibility_torque(x) - D_q * dq + J.T @ ext[:6] + ext[6:]
        ref = model.aba(q, dq, tau)
        worst = max(worst, rel(ddq, ref))
    assert worst < 1e-11, worst
