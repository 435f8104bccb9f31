"""Franka Panda scenarios (issue 15): the URDF arm with elastic joints (generated panda_saft) in 3D.

- panda_fbl_tracking: feedback linearization per joint (q^[4] = v, 6.9 per joint) tracking the joint motion that
  moves the hand along a smooth 3D curve (first-order inverse kinematics), from a matched state at rest;
- panda_gravity_twin: dynamic gravity cancellation (7.60) against the gravity-free twin driven by the same u0;
- panda_pd_pose: PD regulator with exact gravity cancellation (7.65-7.67) to a pose, V along the run;
- panda_contact: the PD-held arm moves its hand down onto a compliant table; sampled at 1 kHz from link and motor
  encoders, the discrete momentum residual (8.9-8.10) detects the Cartesian contact and the reaction lifts the
  set-point.

Built like runtime.scenarios.arms (whose runs, reports, CSV and figures they reuse).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

import generated

from ..controllers import state_from_coordinates
from ..simulate import SimulationResult
from . import arms

Q_START = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8])  # [A] a pose of the Panda's usual workspace
TWIN_AMPLITUDE = np.array([5.0, 5, 5, 5, 0.5, 0.5, 0.5])  # [A] N m, open-loop u0 of the twin
TWIN_RATES = 3.0 * np.arange(1, 8) / 7  # [A] rad/s, u0_i = a_i sin(3 i t / 7)
POSE_STEP = np.array([0.4, 0.3, -0.3, 0.4, 0.3, -0.3, 0.4])  # [A] rad, panda_pd_pose's q_d - Q_START
K_P, K_D = 300.0, 40.0  # [A] N m/rad, N m s/rad: the PD gains of every joint (panda_pd_pose, panda_contact)
COUNTS = 2**18  # [A] counts per turn of every link and motor encoder of panda_contact
VELOCITY, BANDWIDTH = "alpha-beta", 500.0  # [A] velocities from the encoders (Sensors), bandwidth in rad/s
APPROACH = 1.0  # [A] s, the set-point's quintic way down in panda_contact
TABLE_K, TABLE_C = 5000.0, 1.0  # [A] N/m and s/m, the table of panda_contact (Hunt-Crossley)
# [A] N m, panda_contact's detection threshold: a margin over 3x the residual's noise floor before contact
# (calibrate_threshold; docs/guide/urdf-arms.md). 2^18 counts, 500 rad/s: floor 1.01 N m (0.84 before the fingers'
# 30 g), 3x: 3.02.
THRESHOLD = 3.5
# [A] panda_fbl_tracking's hand motion: m along base x, y, z, then rad about base x, y, z (a turn of the hand)
TCP_AMPLITUDE = np.array([0.04, 0.05, 0.03, 0.2, 0.2, 0.3])
TCP_RATES = np.array([1.5, 3.0, 2.0, 1.0, 1.0, 2.5])  # [A] rad/s: dp_k(t) = a_k (1 - cos(w_k t))


@dataclass(frozen=True)
class TaskSineReference:
    """q_d(t) = q0 + J^+(q0) dp(t), dp_k(t) = a_k (1 - cos(w_k t)) along base axis k (3 translations, 3 rotations):
    the joint motion that moves the hand along a smooth 3D curve to first order (a Cartesian-looking joint
    reference), at rest at t = 0, every derivative in closed form."""

    q0: np.ndarray
    J_pinv: np.ndarray  # (links, 6): the pseudo-inverse of the hand's geometric Jacobian at q0
    a: np.ndarray
    w: np.ndarray

    def hand_offset(self, t: float, order: int = 4) -> np.ndarray:
        """(6, order + 1): dp and its derivatives."""
        d = np.empty((6, order + 1))
        d[:, 0] = self.a * (1.0 - np.cos(self.w * t))
        for k in range(1, order + 1):
            d[:, k] = -self.a * self.w**k * np.cos(self.w * t + k * math.pi / 2)
        return d

    def derivatives(self, t: float, order: int = 4) -> np.ndarray:
        """(links, order + 1): q_d and its derivatives up to `order`, per joint."""
        out = self.J_pinv @ self.hand_offset(t, order)
        out[:, 0] += self.q0
        return out


def panda_fbl_tracking(t_final: float = 2.0) -> SimulationResult:
    """Panda, elastic joints: fbl_tracking per joint (q^[4] = v, 6.15; poles (-5)^4 [A]) of the joint motion
    q0 + J^+ dp(t) that moves the hand from q0 = Q_START by dp_k = a_k (1 - cos w_k t): 4, 5, 3 cm along the base
    axes (w = 1.5, 3, 2 rad/s) and a turn of 0.4, 0.4, 0.6 rad about them (w = 1, 1, 2.5 rad/s) [A], from the state
    matched to the reference at rest, 2 s. Reports the joint tracking error (exact feedback linearization:
    round-off) and how far the hand strays from p0 + dp(t) (the first-order kinematics)."""
    f = generated.load("panda_saft")
    n, nx = 7, len(f.module.STATE)
    rest = np.concatenate([Q_START, np.zeros(nx - n)])
    ref = TaskSineReference(Q_START, np.linalg.pinv(f.jacobian_panda_hand_tcp(rest)), TCP_AMPLITUDE, TCP_RATES)
    # the matched state to 1e-9 relative: ddq and dddq carry the stiff springs' scale (K = 1e4 N m/rad)
    z0 = ref.derivatives(0.0, 3).reshape(-1)
    x0 = state_from_coordinates(f, z0, guess=np.concatenate([Q_START, arms.static_equilibrium(f, Q_START)[n:2 * n],
                                                            np.zeros(nx - 2 * n)]), tol=1e-9)
    run = arms.fbl_tracking(f, ref, t_final=t_final, x0=x0, n_out=201)
    p0 = f.pose_panda_hand_tcp(rest)[:, 3]
    hand = f.batch("pose_panda_hand_tcp", run.states)[:, :, 3]
    run.signals["tcp_path_deviation"] = np.linalg.norm(
        hand - p0 - np.array([ref.hand_offset(t, 0)[:3, 0] for t in run.time]), axis=1)
    run.info["tcp_path_deviation_max_m"] = float(run.signals["tcp_path_deviation"].max())
    run.info["tcp_travel_max_m"] = float(max(np.linalg.norm(ref.hand_offset(t, 0)[:3, 0]) for t in run.time))
    return run


def panda_gravity_twin() -> dict:
    """Panda, elastic joints (K = 1e4 / 5e3 N m/rad [A]), from rest at q = Q_START under gravity cancellation with
    u0_i = a_i sin(3 i t / 7) [A: a = 5 N m on joints 1-4, 0.5 on 5-7], against its gravity-free twin, 2 s."""
    f = generated.load("panda_saft")
    x0 = arms.static_equilibrium(f, Q_START)
    return arms.gravity_twin(f, x0, lambda t: TWIN_AMPLITUDE * np.sin(TWIN_RATES * t), t_final=2.0, n_out=201)


def panda_pd_pose() -> dict:
    """Panda to the pose of q_d = Q_START + (0.4, 0.3, -0.3, 0.4, 0.3, -0.3, 0.4) with the PD regulator and exact
    gravity cancellation, K_P = 300 N m/rad, K_D = 40 N m s/rad per joint [A], from rest at three poses, 3 s."""
    f = generated.load("panda_saft")
    q_d = Q_START + POSE_STEP
    target = f.pose_panda_hand_tcp(np.concatenate([q_d, np.zeros(21)]))
    runs = {}
    for k, dq0 in enumerate((np.zeros(7), np.array([0.3, -0.2, 0.2, 0.3, -0.2, 0.2, -0.3]),
                             np.array([-0.3, 0.2, -0.2, -0.3, 0.2, -0.2, 0.3]))):
        run = arms.pd_regulation(f, arms.static_equilibrium(f, Q_START + dq0), q_d, K_P, K_D, 3.0, n_out=301)
        poses = f.batch("pose_panda_hand_tcp", run.states)
        run.signals["tcp_position_error"] = np.linalg.norm(poses[:, :, 3] - target[:, 3], axis=1)
        run.info["tcp_position_error_final_m"] = float(run.signals["tcp_position_error"][-1])
        runs[f"start{k}"] = run
    return runs


def panda_contact(react: bool = True, K_I: float = 100.0, threshold: float = THRESHOLD, t_final: float = 1.5,
                  counts: int | None = COUNTS, velocity: str = VELOCITY, bandwidth: float | None = BANDWIDTH,
                  approach: float = APPROACH, lift: float = 0.05):
    """The PD-held Panda (K_P = 300, K_D = 40 [A]) lowers its hand 8 cm (set-point along a quintic over 1 s [A])
    towards a compliant table 5 cm below the TCP: F_z = max(0, k pen (1 + c v)) (Hunt-Crossley [A: k = 5000 N/m,
    c = 1 s/m]), tau_ext = J^T F. Sampled at 1 kHz from 2^18-count encoders on every link and motor [A], velocities
    by an alpha-beta filter of 500 rad/s [A]: the PD law and the discrete residual (8.9-8.10, K_I = 100 /s) from
    the readings; detection at max |r| > 3.5 N m; from the next sample the set-point is `lift` (5 cm) above the hand
    (J^+ of the hand's linear Jacobian). counts=None: the continuous residual of the true state instead."""
    f = generated.load("panda_saft")
    n, nx = 7, len(f.module.STATE)
    x0 = arms.static_equilibrium(f, Q_START)
    table, k_c, c_c = f.pose_panda_hand_tcp(x0)[2, 3] - 0.05, TABLE_K, TABLE_C

    def joint_step(x, dz):  # joint motion that moves the TCP by dz along z (least squares)
        J = f.jacobian_panda_hand_tcp(x)[:3]
        return np.linalg.pinv(J) @ np.array([0.0, 0.0, dz])

    def contact(x):  # the wrench (F, M) at the TCP in base axes, then no joint torques (tau_ext = J^T F)
        pen = table - f.pose_panda_hand_tcp(x)[2, 3]
        F = np.zeros(6 + n)
        if pen > 0:
            vz = (f.jacobian_panda_hand_tcp(x) @ x[nx // 2: nx // 2 + n])[2]
            F[2] = max(0.0, k_c * pen * (1.0 - c_c * vz))  # pushes up only
        return F

    def reaction(q, r):  # the set-point 5 cm above the hand where the contact was detected
        x = np.concatenate([q, np.zeros(nx - n)])
        return q + joint_step(x, lift)

    sensors = None if counts is None else arms.encoders(f, counts, velocity, bandwidth)
    run = arms._collision_run(f, None, contact, Q_START + joint_step(x0, -0.08), reaction if react else None, K_I,
                              threshold, t_final, K_P=K_P, K_D=K_D, q0=Q_START, sensors=sensors,
                              approach=approach)
    # the joint torques of the contact, what r estimates, and the height of the hand
    run.signals["tau_ext"] = np.array([f.jacobian_panda_hand_tcp(x).T @ contact(x)[:6] for x in run.states])
    run.signals["tcp_z"] = f.batch("pose_panda_hand_tcp", run.states)[:, 2, 3]
    run.info["max_penetration"] = float(max(0.0, table - run.signals["tcp_z"].min()))
    return run


REPORTS = tuple(arms._report(kind, fn) for kind, fn in (
    ("tracking", panda_fbl_tracking), ("twin", panda_gravity_twin), ("pd", panda_pd_pose),
    ("collision", panda_contact)))
