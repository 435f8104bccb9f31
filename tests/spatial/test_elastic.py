"""The elastic-joint Panda: invariants, gravity cancellation (7.60), the residual (8.9), the PD regulator (7.65-7.67).

Each test integrates the generated C functions (scipy's DOP853 at tight tolerances, or the generated RK4) and
checks a property the physics fixes, not a value the generator computed.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import generated

from spatial_ref import rel, states


@pytest.fixture(scope="module")
def panda():
    return generated.load("panda_saft")


def _sizes(f):
    n = f.module.LINKS
    return n, len(f.module.STATE), len(f.module.STATE) // 2


def _rest(f, q):
    """At rest with the springs holding gravity: theta = q + K^-1 g(q), so the twin starts at rest too."""
    n, N2, _ = _sizes(f)
    x = np.zeros(N2)
    x[:n] = q
    K = np.array([f.module.PARAMS[f"K_{i}"] for i in range(1, n + 1)])
    x[n:2 * n] = x[:n] + f.gravity_torque(x) / K
    return x


Q_START = np.array([0.3, -0.5, 0.2, -1.8, 0.1, 1.2, 0.4])


def test_mass_matrix_is_symmetric_positive_definite(panda):
    for x in states(panda, 200, seed=1):
        M = panda.mass_matrix(x)
        assert np.array_equal(M, M.T)
        assert np.linalg.eigvalsh(M)[0] > 0


def test_energy_is_conserved_without_damping(panda):
    """u = 0, no friction: kinetic + elastic + gravity energy constant along 0.3 s of motion (it does move)."""
    n, N2, half = _sizes(panda)
    p = {k: 0.0 for k in panda.module.PARAMS if k.startswith(("D_q_", "D_theta_"))}
    x0 = _rest(panda, Q_START)
    x0[n:2 * n] += 0.01  # wind the springs up
    x0[half:half + n] = 0.5
    sol = solve_ivp(lambda t, x: panda.dynamics(x, np.zeros(n), p=p), (0, 0.3), x0, method="DOP853", rtol=1e-12,
                    atol=1e-12, t_eval=np.linspace(0, 0.3, 31))
    E = np.array([panda.energy(x, p=p).sum() for x in sol.y.T])
    assert np.abs(sol.y[:n, -1] - x0[:n]).max() > 0.05
    assert np.abs(E - E[0]).max() < 1e-9 * np.abs(panda.energy(x0, p=p)).max(), E - E[0]
    # with damping it decreases: the check sees energy changes
    sol = solve_ivp(lambda t, x: panda.dynamics(x, np.zeros(n)), (0, 0.3), x0, method="DOP853", rtol=1e-10,
                    atol=1e-10)
    assert panda.energy(sol.y[:, -1]).sum() < E[0] - 1e-3


def test_panda_follows_its_gravity_free_twin_within_1e9_rad_over_2s(panda):
    """The loaded arm under gravity_cancellation(x, u0(t)) against the same arm with g0 = 0 under u0(t) (7.60)."""
    n, N2, _ = _sizes(panda)
    twin_p = {"g0": 0.0}
    amp = np.array([5.0, 5, 5, 5, 0.5, 0.5, 0.5])

    def u0(t):
        return amp * np.sin(3 * t * np.arange(1, n + 1) / n)

    def rhs(t, z, law):
        x, x0 = z[:N2], z[N2:]
        return np.concatenate([panda.dynamics(x, law(x, t)), panda.dynamics(x0, u0(t), p=twin_p)])

    x = _rest(panda, Q_START)
    _, x0, info = panda.gravity_cancellation(x, u0(0.0))
    assert info["iterations"] == 0  # closed form (7.60)
    t = np.linspace(0, 2.0, 41)
    sol = solve_ivp(rhs, (0, 2.0), np.concatenate([x, x0]), method="DOP853", rtol=1e-11, atol=1e-11, t_eval=t,
                    args=(lambda x, t: panda.gravity_cancellation(x, u0(t))[0],))
    err = np.abs(sol.y[:n] - sol.y[N2:N2 + n]).max()
    assert sol.status == 0 and err < 1e-9, err
    assert np.abs(sol.y[N2:N2 + n] - sol.y[N2:N2 + n, :1]).max() > 0.5  # the twin did move
    # static compensation u = u0 + g(q) instead: the arm leaves its twin, so the comparison can fail
    sol = solve_ivp(rhs, (0, 0.5), np.concatenate([x, x0]), method="DOP853", rtol=1e-9, atol=1e-9,
                    args=(lambda x, t: u0(t) + panda.gravity_torque(x),))
    assert np.abs(sol.y[:n, -1] - sol.y[N2:N2 + n, -1]).max() > 1e-6  # 1000 times the tolerance


def test_momentum_rate_is_the_known_part_plus_the_external_torque(panda):
    """(8.9): d/dt (M dq + B dtheta) = beta(x, u) + J^T F + tau_ext, with dM/dt from central differences."""
    n, N2, half = _sizes(panda)
    rng = np.random.default_rng(5)
    B = np.array([panda.module.PARAMS[f"B_{i}"] for i in range(1, n + 1)])
    worst = 0.0
    for x in states(panda, 30, seed=2):
        u = rng.uniform(-20, 20, n)
        ext = np.concatenate([rng.uniform(-30, 30, 6), rng.uniform(-3, 3, n)])
        dx = panda.dynamics(x, u, tau_ext=ext)
        q, dq = x[:n], x[half:half + n]
        h = 1e-6
        xp, xm = x.copy(), x.copy()
        xp[:n], xm[:n] = q + h * dq, q - h * dq
        Mdot = (panda.mass_matrix(xp) - panda.mass_matrix(xm)) / (2 * h)
        dp = Mdot @ dq + panda.mass_matrix(x) @ dx[half:half + n] + B * dx[half + n:]
        J = panda.jacobian_panda_hand_tcp(x)
        worst = max(worst, rel(panda.momentum_rate(x, u) + J.T @ ext[:6] + ext[6:], dp))
    assert worst < 1e-7, worst


def test_residual_of_the_true_state_detects_a_cartesian_contact(panda):
    """Held by the PD regulator, the arm is pushed at the hand from t = 0.1 s: r -> J^T F (8.9-8.10), r ~ 0 before.
    The true state, no sensors (from encoders: tests/runtime/test_arm_encoders.py)."""
    n, N2, half = _sizes(panda)
    x = _rest(panda, Q_START)
    pd = np.concatenate([Q_START, [200.0] * n, [30.0] * n])
    T, K_I = 1e-3, 300.0
    F = np.array([0.0, 0.0, -20.0, 0.0, 0.0, 0.0])
    rho = panda.momentum(x)
    r_hist = []
    for k in range(300):
        ext = np.concatenate([F if k * T >= 0.1 else np.zeros(6), np.zeros(n)])
        u = panda.pd_regulator(x, pd)
        r, rho = np.split(panda.residual_update(x, u, np.concatenate([rho, [K_I, T]])), 2)
        r_hist.append(r)
        x = panda.rk4(x, u, [T / 10, 10], tau_ext=ext)
    J = panda.jacobian_panda_hand_tcp(x)
    assert np.abs(np.array(r_hist[:100])).max() < 0.5  # discretization only: no contact
    assert rel(r_hist[-1], J.T @ F) < 0.02, (r_hist[-1], J.T @ F)


def test_pd_regulator_lyapunov_function_decreases_and_the_arm_reaches_the_pose(panda):
    """(7.65)-(7.67): with exact gravity cancellation, V never increases and q -> q_d."""
    n, N2, _ = _sizes(panda)
    q_d = Q_START + np.array([0.3, 0.2, -0.2, 0.3, 0.2, -0.2, 0.3])
    pd = np.concatenate([q_d, [300.0] * n, [40.0] * n])
    x = _rest(panda, Q_START)
    t = np.linspace(0, 3.0, 61)
    sol = solve_ivp(lambda t, x: panda.dynamics(x, panda.pd_regulator(x, pd)), (0, 3.0), x, method="DOP853",
                    rtol=1e-10, atol=1e-10, t_eval=t)
    V = np.array([panda.lyapunov(x, pd) for x in sol.y.T])
    assert np.all(np.diff(V) <= 1e-9 * V[0]), np.diff(V).max()
    err = np.abs(sol.y[:n] - q_d[:, None]).max(axis=0)
    assert err[-1] < 1e-2 * err[0], err[[0, -1]]


def test_panda_fbl_tracks_the_cartesian_looking_reference_exactly(panda):
    """The built-in Panda ships feedback linearization (Newton-Euler rates, symbolic.derive.arms): matched tracking
    of the joint motion that moves the hand along a 3D curve stays at round-off over 2 s, with every joint moving,
    and the hand stays near the curve (first-order kinematics: within 25 % of its travel)."""
    from runtime.scenarios import panda as scenes

    run = scenes.panda_fbl_tracking()
    assert run.info["max_error"] < 1e-8, run.info["max_error"]
    from runtime.scenarios import arms

    assert np.ptp(arms.joint_references(run), axis=0).min() > 0.1  # every joint moves
    assert run.info["tcp_travel_max_m"] > 0.05
    assert run.info["tcp_path_deviation_max_m"] < 0.25 * run.info["tcp_travel_max_m"], run.info


def test_panda_fbl_gives_the_commanded_fourth_derivative(panda):
    """fbl(x, v) makes q^[4] = v: dddq of the linearizing coordinates differentiated along the closed-loop dynamics
    (central differences) at states of a slow motion, against v (the Newton-Euler second rates and the solves)."""
    n = 7
    rng = np.random.default_rng(21)
    dddq = [panda.module.COORDINATES.index(f"dddq_{i}") for i in range(1, n + 1)]
    for _ in range(4):
        x = _rest(panda, Q_START + rng.uniform(-0.2, 0.2, n))
        x[14:21] = rng.uniform(-0.3, 0.3, n)
        x[21:] = x[14:21]
        v = rng.uniform(-3, 3, n)
        dx = panda.dynamics(x, panda.fbl(x, v))
        h = 1e-6 / max(1.0, np.abs(dx).max())
        q4 = (panda.linearizing_coordinates(x + h * dx) - panda.linearizing_coordinates(x - h * dx))[dddq] / (2 * h)
        assert np.allclose(q4, v, rtol=1e-4, atol=1e-3), (q4, v)
