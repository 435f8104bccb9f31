"""Issue 15, the rest: a rigid joint in a mixed rigid/elastic chain, the matrix C(q, dq), and feedback linearization
of a spatial elastic-joint arm, on the Panda cut after joint 3 (the URDF of the package data; joints 4-7, hand and fingers locked at 0 and carried
by link 3), against Pinocchio of the whole URDF.

- mixed3: joints 1 and 3 SAFT, joint 2 rigid (no motor: its input is the link torque). The link accelerations equal
  Pinocchio's ABA with (-tau_e,1 - D_q dq_1, u_2 - D_q dq_2, -tau_e,3 - D_q dq_3); the motor rows are the SAFT ones.
- C(q, dq): C dq equals the Newton-Euler coriolis_dq, and C + C^T equals Pinocchio's C + C^T (both are dM/dt), so
  dM/dt - 2C is skew-symmetric (checked on the generated Panda and UR5 too).
- saft3 (K = 300 N m/rad, B = 0.05 kg m^2 [A]: soft enough that the matched state is found to 1e-10): fbl_tracking
  from the matched state follows q_d(t) to 1e-9 over 2 s.
"""

from __future__ import annotations

import importlib
import sys

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import generated
from runtime.scenarios import arms as sc
from symbolic import pipeline
from symbolic.spatial.catalog import _saft
from symbolic.spatial.model import urdf_arm

from spatial_ref import ROBOTS, URDF, Reference, reference, rel, states

pin = pytest.importorskip("pinocchio")
TIP = "panda_link3"
MIXED = {"panda_joint1": _saft(1e4, 0.5), "panda_joint2": {"model": "rigid", "params": {"D_q": 0.1}},
         "panda_joint3": _saft(5e3, 0.2)}


@pytest.fixture(scope="module")
def pkg(tmp_path_factory):
    """The two arms generated into a temporary package (about 8 s)."""
    out = tmp_path_factory.mktemp("pkgs") / "spatial_rest_pkg"
    arms = [urdf_arm("mixed3", URDF / "panda.urdf", "panda_link0", TIP, MIXED),
            urdf_arm("saft3", URDF / "panda.urdf", "panda_link0", TIP, {"*": _saft(300.0, 0.05)}),
            urdf_arm("rigid3", URDF / "panda.urdf", "panda_link0", TIP, {"*": "rigid"})]
    pipeline.generate(arms, out_dir=out, progress=lambda s: None)
    sys.path.insert(0, str(out.parent))
    return {a.name: importlib.import_module(f"spatial_rest_pkg.{a.name}").load("c") for a in arms}


@pytest.fixture(scope="module")
def model3():
    """The whole Panda reduced to joints 1-3 (joints 4-7 and the fingers locked at 0: carried by link 3)."""
    return Reference(URDF / "panda.urdf", "panda_link0", TIP)


def test_a_rigid_joint_has_no_motor_and_its_input_drives_the_link(pkg, model3):
    f = pkg["mixed3"]
    mod = f.module
    assert mod.STATE == ("q_1", "q_2", "q_3", "theta_1", "theta_3", "dq_1", "dq_2", "dq_3", "dtheta_1", "dtheta_3")
    assert mod.INPUT == ("tau_1", "tau_2", "tau_3") and mod.RELATIVE_DEGREES == (4, 2, 4)
    assert not hasattr(f, "fbl")  # mixed relative degrees: not generated
    P = mod.PARAMS
    rng = np.random.default_rng(7)
    worst_link = worst_motor = 0.0
    for x in states(f, 200, seed=11):
        q, th, dq, dth = x[:3], x[3:5], x[5:8], x[8:10]
        u, ext = rng.uniform(-20, 20, 3), rng.uniform(-5, 5, 9)
        dx = f.dynamics(x, u, tau_ext=ext)
        tau_e = np.array([P["K_1"] * (q[0] - th[0]), 0.0, P["K_3"] * (q[2] - th[1])])
        D_q = np.array([P["D_q_1"], P["D_q_2"], P["D_q_3"]])
        J = model3.jacobian(q, TIP)
        tau = -tau_e - D_q * dq + np.array([0.0, u[1], 0.0]) + J.T @ ext[:6] + ext[6:]
        worst_link = max(worst_link, rel(dx[5:8], model3.aba(q, dq, tau)))
        motor = [(u[0] + tau_e[0] - P["D_theta_1"] * dth[0]) / P["B_1"],
                 (u[2] + tau_e[2] - P["D_theta_3"] * dth[1]) / P["B_3"]]
        worst_motor = max(worst_motor, rel(dx[8:], motor))
        assert np.allclose(dx[:5], [*dq, *dth], rtol=0, atol=0)
    assert worst_link < 1e-11 and worst_motor < 1e-13, (worst_link, worst_motor)


def test_an_all_rigid_arm_is_the_rigid_body_dynamics(pkg, model3):
    """No motor at all (this crashed building the input matrix): x' = (dq, ABA(q, dq, u + J^T F + tau_ext))."""
    f = pkg["rigid3"]
    assert f.module.STATE == ("q_1", "q_2", "q_3", "dq_1", "dq_2", "dq_3")
    assert not hasattr(f, "stiffness") and not hasattr(f, "gravity_cancellation")
    rng = np.random.default_rng(6)
    for x in states(f, 50, seed=10):
        u, ext = rng.uniform(-20, 20, 3), rng.uniform(-5, 5, 9)
        q, dq = x[:3], x[3:]
        J = model3.jacobian(q, TIP)
        ref = model3.aba(q, dq, u + J.T @ ext[:6] + ext[6:])  # D_q = 0 by default
        assert rel(f.dynamics(x, u, tau_ext=ext)[3:], ref) < 1e-11


def test_mixed_arm_momentum_rate_counts_the_rigid_input(pkg, model3):
    """dp/dt = dM/dt dq + M ddq + B ddtheta along the dynamics (dM/dt from Pinocchio) equals beta (8.9): the rigid
    joint's tau enters its link row."""
    f = pkg["mixed3"]
    P = f.module.PARAMS
    rng = np.random.default_rng(8)
    for x in states(f, 20, seed=12):
        u = rng.uniform(-5, 5, 3)
        dx = f.dynamics(x, u)
        q, dq = x[:3], x[5:8]
        C = model3.coriolis_matrix(q, dq)
        dp = (C + C.T) @ dq + f.mass_matrix(x) @ dx[5:8] + np.array([P["B_1"] * dx[8], 0.0, P["B_3"] * dx[9]])
        assert rel(f.momentum_rate(x, u), dp) < 1e-9, (f.momentum_rate(x, u), dp)  # terms of 1e4 N m cancel


def test_mixed_arm_follows_its_gravity_free_twin(pkg):
    """Newton per compliant joint and u_2 = u0_2 + g_2(q) on the rigid one: the loaded arm under
    gravity_cancellation reproduces its twin (g0 = 0) within 1e-9 rad over 0.5 s."""
    f = pkg["mixed3"]
    N2 = len(f.module.STATE)
    x = np.zeros(N2)
    x[:3] = (0.3, -0.5, 0.4)
    x[3:5] = x[[0, 2]] + f.gravity_torque(x)[[0, 2]] / np.array([f.module.PARAMS["K_1"], f.module.PARAMS["K_3"]])

    def u0(t):
        return np.array([0.5, 1.0, -0.5]) * np.sin(np.array([3.0, 2.0, 4.0]) * t)

    def rhs(t, z):
        xl, xt = z[:N2], z[N2:]
        return np.concatenate([f.dynamics(xl, f.gravity_cancellation(xl, u0(t))[0]),
                               f.dynamics(xt, u0(t), p={"g0": 0.0})])

    x0 = f.gravity_free_state(x)[0]
    sol = solve_ivp(rhs, (0, 0.5), np.concatenate([x, x0]), method="DOP853", rtol=1e-12, atol=1e-12,
                    t_eval=np.linspace(0, 0.5, 11))
    assert sol.status == 0
    assert np.abs(sol.y[:3] - sol.y[N2:N2 + 3]).max() < 1e-9
    assert np.abs(sol.y[N2:N2 + 3] - sol.y[N2:N2 + 3, :1]).max() > 1e-2  # the twin did move


def _coriolis_worst(f, model, xs):
    N = model.n
    half = xs.shape[1] // 2
    w = {"C dq": 0.0, "C + C^T": 0.0, "skew": 0.0}
    for x in xs:
        q, dq = x[:N], x[half:half + N]
        C = f.coriolis_matrix(x)
        Mdot = model.coriolis_matrix(q, dq)
        Mdot = Mdot + Mdot.T  # Pinocchio's C satisfies dM/dt = C + C^T
        w["C dq"] = max(w["C dq"], rel(C @ dq, f.coriolis_dq(x)))
        w["C + C^T"] = max(w["C + C^T"], rel(C + C.T, Mdot))
        S = Mdot - 2 * C
        w["skew"] = max(w["skew"], float(np.abs(S + S.T).max() / np.abs(Mdot).max()))
    return w


def test_coriolis_matrix_of_the_mixed_arm(pkg, model3):
    w = _coriolis_worst(pkg["mixed3"], model3, states(pkg["mixed3"], 200, seed=13))
    assert max(w.values()) < 1e-12, w


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_coriolis_matrix_of_the_builtin_arms(name):
    f = generated.load(name)
    w = _coriolis_worst(f, reference(name), states(f, 200, seed=14))
    assert max(w.values()) < 1e-12, w
    # the comparison can fail: a mass 1e-9 off changes C
    xs = states(f, 20, seed=14)
    p = dict(f.module.PARAMS)
    p["m_3"] *= 1 + 1e-9
    assert max(rel(f.coriolis_matrix(x, p=p), f.coriolis_matrix(x)) for x in xs) > 1e-11


def test_spatial_elastic_arm_fbl_tracking_matched(pkg):
    """q^[4] = v through M^-1 by solves on the program's derivatives: matched tracking to 1e-9 over 2 s."""
    f = pkg["saft3"]
    assert f.module.RELATIVE_DEGREES == (4, 4, 4)
    run = sc.fbl_tracking(f, sc.SineReference((0.3, -0.2, 0.4), (0.4, 0.3, -0.3), (1.5, 2.0, 1.2)), t_final=2.0,
                          n_out=201)
    assert run.info["max_error"] < 1e-9, run.info["max_error"]
    assert np.ptp(sc.joint_references(run), axis=0).min() > 0.5  # a real motion on every joint
    # fbl gives q^[4] = v: d/dt of the coordinates' dddq along the dynamics (central differences), at random states
    rng = np.random.default_rng(9)
    dddq = [f.module.COORDINATES.index(f"dddq_{i}") for i in (1, 2, 3)]
    for x in run.states[::40]:  # states of the motion (random ones have accelerations of 1e5 rad/s^2)
        v = rng.uniform(-3, 3, 3)
        dx = f.dynamics(x, f.fbl(x, v))
        h = 1e-6 / max(1.0, np.abs(dx).max())
        q4 = (f.linearizing_coordinates(x + h * dx) - f.linearizing_coordinates(x - h * dx))[dddq] / (2 * h)
        assert np.allclose(q4, v, rtol=1e-5, atol=1e-4), (q4, v)
