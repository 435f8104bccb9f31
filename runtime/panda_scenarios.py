"""Franka Panda scenarios (issue 15): the URDF arm with elastic joints (generated panda_saft) in 3D.

- panda_gravity_twin: dynamic gravity cancellation (7.60) against the gravity-free twin driven by the same u0;
- panda_pd_pose: PD regulator with exact gravity cancellation (7.65-7.67) to a pose, V along the run;
- panda_contact: the PD-held arm moves its hand down onto a compliant table; the momentum residual (8.9-8.10)
  detects the Cartesian contact and the reaction lifts the set-point.

Built like runtime.arm_scenarios (whose reports, CSV and plots they reuse), registered in runtime.scenarios.
"""

from __future__ import annotations

import time as _time

import numpy as np
from scipy.integrate import solve_ivp

import generated

from . import arm_scenarios as arms

Q_START = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8])  # [A] a pose of the Panda's usual workspace
TWIN_AMPLITUDE = np.array([5.0, 5, 5, 5, 0.5, 0.5, 0.5])  # [A] N m, open-loop u0 of the twin


def panda_gravity_twin() -> dict:
    """Panda, elastic joints (K = 1e4 / 5e3 N m/rad [A]), from rest at q = Q_START under gravity cancellation with
    u0_i = a_i sin(3 i t / 7) [A: a = 5 N m on joints 1-4, 0.5 on 5-7], against its gravity-free twin, 2 s."""
    f = generated.load("panda_saft")
    x0 = arms.static_equilibrium(f, Q_START)
    w = 3.0 * np.arange(1, 8) / 7
    return arms.gravity_twin(f, x0, lambda t: TWIN_AMPLITUDE * np.sin(w * t), t_final=2.0, n_out=201)


def panda_pd_pose() -> dict:
    """Panda to the pose of q_d = Q_START + (0.4, 0.3, -0.3, 0.4, 0.3, -0.3, 0.4) with the PD regulator and exact
    gravity cancellation, K_P = 300 N m/rad, K_D = 40 N m s/rad per joint [A], from rest at three poses, 3 s."""
    f = generated.load("panda_saft")
    q_d = Q_START + np.array([0.4, 0.3, -0.3, 0.4, 0.3, -0.3, 0.4])
    target = f.pose_panda_hand_tcp(np.concatenate([q_d, np.zeros(21)]))
    runs = {}
    for k, dq0 in enumerate((np.zeros(7), np.array([0.3, -0.2, 0.2, 0.3, -0.2, 0.2, -0.3]),
                             np.array([-0.3, 0.2, -0.2, -0.3, 0.2, -0.2, 0.3]))):
        run = arms.pd_regulation(f, arms.static_equilibrium(f, Q_START + dq0), q_d, 300.0, 40.0, 3.0, n_out=301)
        poses = f.batch("pose_panda_hand_tcp", run.states)
        run.signals["tcp_position_error"] = np.linalg.norm(poses[:, :, 3] - target[:, 3], axis=1)
        run.info["tcp_position_error_final_m"] = float(run.signals["tcp_position_error"][-1])
        runs[f"start{k}"] = run
    return runs


def panda_contact(react: bool = True, K_I: float = 100.0, threshold: float = 2.0, t_final: float = 1.5):
    """The PD-held Panda (K_P = 300, K_D = 40 [A]) lowers its hand 8 cm towards a compliant table 5 cm below the
    TCP: F_z = max(0, k pen (1 + c v)) (Hunt-Crossley [A: k = 5000 N/m, c = 1 s/m]), tau_ext = J^T F. The
    residual (K_I = 100 /s) detects max |r| > 2 N m (checked every millisecond); the reaction sets q_d 5 cm above
    the contact point (J^+ of the hand's linear Jacobian)."""
    f = generated.load("panda_saft")
    n, nx = 7, len(f.module.STATE)
    x0 = arms.static_equilibrium(f, Q_START)
    tcp0 = f.pose_panda_hand_tcp(x0)[:, 3]
    table, k_c, c_c = tcp0[2] - 0.05, 5000.0, 1.0

    def joint_step(x, dz):  # joint motion that moves the TCP by dz along z (least squares)
        J = f.jacobian_panda_hand_tcp(x)[:3]
        return np.linalg.pinv(J) @ np.array([0.0, 0.0, dz])

    state = {"q_d": Q_START + joint_step(x0, -0.08), "t_detect": None}
    gains = np.concatenate([[300.0] * n, [40.0] * n])

    def contact(x):  # the wrench at the TCP, then no joint torques
        z = f.pose_panda_hand_tcp(x)[2, 3]
        pen = table - z
        F = np.zeros(6 + n)
        if pen > 0:
            vz = (f.jacobian_panda_hand_tcp(x) @ x[nx // 2: nx // 2 + n])[2]
            F[2] = max(0.0, k_c * pen * (1.0 - c_c * vz))  # pushes up only
        return F

    def control(x):
        return f.pd_regulator(x, np.concatenate([state["q_d"], gains]))

    def rhs(t, yy):
        x, rho = yy[:nx], yy[nx:]
        u = control(x)
        return np.concatenate([f.dynamics(x, u, tau_ext=contact(x)),
                               f.momentum_rate(x, u) + K_I * (f.momentum(x) - rho)])

    t0 = _time.perf_counter()
    dt = 1e-3
    y, t = np.concatenate([x0, f.momentum(x0)]), 0.0
    T, X, R, E, U, Z = [0.0], [x0], [np.zeros(n)], [np.zeros(n)], [control(x0)], [tcp0[2]]
    while t < t_final - 1e-12:
        sol = solve_ivp(rhs, (t, t + dt), y, method="DOP853", rtol=1e-9, atol=1e-9)
        if sol.status < 0:
            raise RuntimeError(f"panda_saft: contact run failed at t = {t:.6g} s: {sol.message}")
        y, t = sol.y[:, -1], t + dt
        x = y[:nx]
        r = K_I * (f.momentum(x) - y[nx:])
        F = contact(x)
        T.append(t)
        X.append(x)
        R.append(r)
        E.append(f.jacobian_panda_hand_tcp(x).T @ F[:6])  # the joint torques of the contact, what r estimates
        U.append(control(x))
        Z.append(f.pose_panda_hand_tcp(x)[2, 3])
        if react and state["t_detect"] is None and np.abs(r).max() > threshold:
            state["t_detect"] = t
            state["q_d"] = x[:n] + joint_step(x, 0.05)
    run = arms._record(f, T, X, U, signals={"residual": np.array(R), "tau_ext": np.array(E), "tcp_z": np.array(Z)},
                       info={"wall_time_s": _time.perf_counter() - t0})
    touching = run.time[np.abs(run.signals["tau_ext"]).max(axis=1) > 0]
    run.info.update(t_contact=float(touching[0]) if touching.size else None, t_detect=state["t_detect"],
                    t_last_contact=float(touching[-1]) if touching.size else None, final_q=X[-1][:n].tolist(),
                    max_penetration=float(max(0.0, table - min(Z))), threshold=threshold, K_I=K_I)
    return run


REPORTS = tuple(arms._report(kind, fn) for kind, fn in (
    ("twin", panda_gravity_twin), ("pd", panda_pd_pose), ("collision", panda_contact)))
