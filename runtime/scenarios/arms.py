"""Multi-dof arm scenarios (ch. 6-8 on N-link arms), run by runtime.simulate (continuous mode: DOP853 with the
controller at every stage) and registered in runtime.scenarios (`python -m runtime list | run NAME`).

- arm2_elastic_tracking, arm2_vsa2_tracking: feedback linearization per joint (q^[4] = v, 6.9 per joint)
  tracking smooth joint trajectories (and joint stiffnesses) from matched initial states;
- arm3_gravity_twin, arm2_vsa2_gravity_twin: dynamic gravity cancellation against the gravity-free twin driven
  by the same open-loop u0;
- arm2_pd_regulation: PD regulator with exact gravity cancellation (7.65-7.67) with joint stiffness K = 0.1 N m/rad
  below the gravity gradient, no damping (D = 0), from several initial states (Theorem 1 of 7.7);
- arm2_collision, arm2_collision_cartesian: the PD-regulated 2-link arm meets a compliant obstacle; the momentum
  residual (8.9-8.10) detects it and the reaction moves the set-point away.

Each builder returns a SimulationResult (or named ones); ArmReport writes them like the other scenarios.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import generated

from ..controllers import holding_torques, poles_to_gains, state_from_coordinates
from ..collision import ResidualObserver, SampledReaction, calibrate_threshold, smooth_drop
from ..sensors import Sensors
from ..simulate import SimulationResult, simulate


def _times(t_final: float, n_out: int) -> np.ndarray:
    return np.linspace(0.0, t_final, n_out)


def joint_references(run: SimulationResult) -> np.ndarray:
    """(N, links): q_d_1, ..., q_d_n of a tracking run."""
    return np.column_stack([run[name] for name in run.reference_names if name.startswith("q_d_")])


def _with_references(run: SimulationResult, table: np.ndarray, names) -> SimulationResult:
    """The tracking controllers below are plain callables; attach the reference rows they used."""
    run.references, run.reference_names = table, tuple(names)
    return run


# ------------------------------------------------------------------------------- references and states


@dataclass(frozen=True)
class SineReference:
    """q_d,i(t) = c_i + a_i (1 - cos(w_i t)): smooth, with every derivative in closed form; at rest at t = 0."""

    c: tuple[float, ...]
    a: tuple[float, ...]
    w: tuple[float, ...]

    def derivatives(self, t: float, order: int = 4) -> np.ndarray:
        """(len(c), order + 1): q_d and its derivatives up to `order`, per joint."""
        out = np.empty((len(self.c), order + 1))
        for i, (c, a, w) in enumerate(zip(self.c, self.a, self.w)):
            out[i, 0] = c + a * (1.0 - math.cos(w * t))
            for k in range(1, order + 1):
                # d^k/dt^k of -a cos(w t) = -a w^k cos(w t + k pi / 2)
                out[i, k] = -a * w**k * math.cos(w * t + k * math.pi / 2)
        return out


def matched_joint_state(f, z_target, guess=None) -> np.ndarray:
    """The state whose linearizing coordinates equal z_target (COORDINATES order), by
    runtime.controllers.state_from_coordinates from a guess with q and dq taken from z_target (motors at the
    links' positions plus the nominal deflections unless `guess` gives them)."""
    mod = f.module
    n, npos = mod.LINKS, len(mod.STATE) // 2
    z_target = np.asarray(z_target, dtype=float)
    names = mod.COORDINATES
    x = np.array(mod.NOMINAL_STATE if guess is None else guess, dtype=float)
    for i in range(n):
        q, dq = z_target[names.index(f"q_{i + 1}")], z_target[names.index(f"dq_{i + 1}")]
        x[i], x[npos + i] = q, dq
        if guess is None:
            for motor, link in mod.DEFLECTIONS.values():
                if link == f"q_{i + 1}":
                    x[mod.STATE.index(motor)] += q
    return state_from_coordinates(f, z_target, guess=x)


def static_equilibrium(f, q, p=None) -> np.ndarray:
    """Elastic arm at rest at q: the transmissions carry gravity, theta = q + K^-1 g(q)."""
    mod = f.module
    n = mod.LINKS
    x = np.zeros(len(mod.STATE))
    x[:n] = q
    pv = f.parameters.vector(p)
    K = np.array([pv[list(mod.PARAMS).index(f"K_{i}")] for i in range(1, n + 1)])
    x[n: 2 * n] = np.asarray(q) + f.gravity_torque(x, p=p) / K
    return x


# ------------------------------------------------------------------------------------------- scenarios


def fbl_tracking(f, reference: SineReference, poles=(-5.0, -5.0, -5.0, -5.0), t_final: float = 4.0,
                 x0=None, n_out: int = 401) -> SimulationResult:
    """fbl_tracking per joint (q^[4] = v, 6.15) against reference; x0 default: matched to the reference at 0."""
    mod = f.module
    n = mod.LINKS
    gains = np.tile(poles_to_gains(poles), n)

    def ref_row(t):
        return reference.derivatives(t, 4).reshape(-1)  # (q_d_1, dq_d_1, ..., ddddq_d_1, q_d_2, ...)

    if x0 is None:
        x0 = matched_joint_state(f, reference.derivatives(0.0, 3).reshape(-1))
    times = _times(t_final, n_out)
    run = simulate(f, x0=x0, controller=lambda t, x: f.fbl_tracking(x, ref_row(t), gains), timepts=times)
    _with_references(run, np.array([ref_row(t) for t in run.time]), mod.REFERENCE)
    run.signals["error"] = run.states[:, :n] - joint_references(run)
    run.info["max_error"] = float(np.abs(run.signals["error"]).max())
    return run


def arm2_elastic_tracking() -> SimulationResult:
    """2-link elastic arm, matched initial state, q_d,i = c_i + a_i (1 - cos w_i t), poles (-5, -5, -5, -5)."""
    f = generated.load("arm2_elastic")
    return fbl_tracking(f, SineReference((0.3, -0.2), (0.4, 0.3), (1.5, 2.0)))


def vsa_tracking(f, reference: SineReference, sigma_d, position_poles=(-5.0,) * 4, stiffness_poles=(-10.0,) * 2,
                 t_final: float = 3.0, n_out: int = 301) -> SimulationResult:
    """fbl_tracking of a VSA arm: joint positions follow reference, joint stiffnesses sigma_d (constant), from the
    matched initial state (Newton on the linearizing coordinates from the nominal pre-load)."""
    mod = f.module
    n = mod.LINKS
    sigma_d = np.broadcast_to(np.asarray(sigma_d, dtype=float), (n,))
    gains = np.concatenate([np.tile(poles_to_gains(position_poles), n), np.tile(poles_to_gains(stiffness_poles), n)])
    sig_ref = np.concatenate([[s, 0.0, 0.0] for s in sigma_d])

    def ref_row(t):
        return np.concatenate([reference.derivatives(t, 4).reshape(-1), sig_ref])

    z0 = np.concatenate([reference.derivatives(0.0, 3).reshape(-1), np.ravel([[s, 0.0] for s in sigma_d])])
    x0 = matched_joint_state(f, z0, guess=np.array(mod.NOMINAL_STATE))
    run = simulate(f, x0=x0, controller=lambda t, x: f.fbl_tracking(x, ref_row(t), gains),
                   timepts=_times(t_final, n_out))
    _with_references(run, np.array([ref_row(t) for t in run.time]), mod.REFERENCE)
    run.signals.update(error=run.states[:, :n] - joint_references(run), stiffness=f.batch("stiffness", run.states))
    run.info["max_error"] = float(np.abs(run.signals["error"]).max())
    run.info["max_stiffness_error"] = float(np.abs(run.signals["stiffness"] - sigma_d).max())
    return run


def arm2_vsa2_tracking() -> SimulationResult:
    """2-link VSA-II arm: joint positions q_d,i = a_i (1 - cos w_i t) and constant joint stiffness 1.35 N m/rad
    (the nominal pre-load), decoupled (6.9 per joint), matched start, poles (-5)^4 and (-10)^2."""
    f = generated.load("arm2_vsa2")
    sigma = f.stiffness(np.array(f.module.NOMINAL_STATE))
    return vsa_tracking(f, SineReference((0.0, 0.0), (0.2, 0.1), (1.0, 1.5)), sigma)


def arm2_vsa2_gravity_twin() -> dict[str, SimulationResult]:
    """2-link VSA-II arm at q = (0.3, -0.2), motors pre-loaded: gravity cancellation with Newton per joint vs the
    twin driven by its holding torques plus 1e-3 sin(k t) N m on motor k [A], 2 s."""
    f = generated.load("arm2_vsa2")
    x = np.array(f.module.NOMINAL_STATE)
    x[:2] = (0.3, -0.2)
    hold = holding_torques(f, f.gravity_free_state(x)[0], p={"g0": 0.0})
    return gravity_twin(f, x, lambda t: hold + 1e-3 * np.sin(np.arange(1, 5) * t), t_final=2.0, n_out=201)


def gravity_twin(f, x0, u0, t_final: float = 5.0, n_out: int = 501) -> dict[str, SimulationResult]:
    """The loaded arm under gravity_cancellation(x, u0(t)) and its twin (g0 = 0) from x0's gravity-free state
    driven by u0(t): q(t) must equal q0(t)."""
    x0 = np.asarray(x0, dtype=float)
    twin0, _ = f.gravity_free_state(x0)
    times = _times(t_final, n_out)
    loaded = simulate(f, x0=x0, controller=lambda t, x: f.gravity_cancellation(x, u0(t))[0], timepts=times)
    twin = simulate(f, x0=twin0, controller=lambda t, x: u0(t), p={"g0": 0.0}, timepts=times)
    n = f.module.LINKS
    loaded.info["max_joint_error"] = float(np.abs(loaded.states[:, :n] - twin.states[:, :n]).max())
    return {"cancellation": loaded, "gravity_free": twin}


def arm3_gravity_twin() -> dict[str, SimulationResult]:
    """3-link elastic arm from rest at a static equilibrium q = (0.3, -0.2, 0.1) under gravity cancellation with
    u0_i = 5e-3 sin(pi i t / 2) N m [A], against the gravity-free twin."""
    f = generated.load("arm3_elastic")
    x0 = static_equilibrium(f, [0.3, -0.2, 0.1])
    return gravity_twin(f, x0, lambda t: 5e-3 * np.sin(np.pi * np.arange(1, 4) * t / 2))


def pd_regulation(f, x0, q_d, K_P, K_D, t_final: float, p=None, n_out: int = 1001) -> SimulationResult:
    """pd_regulator (7.65-7.67) per joint; records V (Sect. 7.7) along the run."""
    n = f.module.LINKS
    pd = np.concatenate([np.broadcast_to(q_d, (n,)), np.broadcast_to(K_P, (n,)), np.broadcast_to(K_D, (n,))])
    pv = f.param_vector(p)
    run = simulate(f, x0=x0, controller=lambda t, x: f.pd_regulator(x, pd, p=pv), p=pv,
                   timepts=_times(t_final, n_out), rtol=1e-11, atol=1e-11)
    run.signals["V"] = f.batch("lyapunov", run.states, np.tile(pd, (len(run.time), 1)), p=pv)
    run.info["q_d"] = pd[:n].tolist()
    run.info["final_error"] = float(np.abs(run.states[-1, :n] - pd[:n]).max())
    return run


NO_DAMPING = {"D_q_1": 0.0, "D_q_2": 0.0, "D_theta_1": 0.0, "D_theta_2": 0.0}


def arm2_pd_regulation() -> dict[str, SimulationResult]:
    """2-link elastic arm, K = 0.1 N m/rad per joint, below the largest gravity gradient (about 0.98 N m/rad at
    rest), D = 0, q_d = (pi/2, -pi/4), K_P = 0.5, K_D = 0.5 [A], from three initial states, 120 s."""
    f = generated.load("arm2_elastic")
    runs = {}
    for k, q in enumerate(([0.0, 0.0], [1.0, 0.5], [-0.5, 1.0])):
        x0 = static_equilibrium(f, q, p=NO_DAMPING)
        runs[f"start{k}"] = pd_regulation(f, x0, [math.pi / 2, -math.pi / 4], 0.5, 0.5, 120.0, p=NO_DAMPING)
    return runs


# The residual runs below integrate rho (8.9) beside the arm as an observer of simulate() (ResidualObserver).


def residual_run(f, x0, control, tau_ext, K_I: float, t_final: float, n_out: int = 1001) -> SimulationResult:
    """Continuous momentum residual (8.9-8.10) alongside the arm: rho' = beta(x, u) + r, r = K_I (p(x) - rho),
    r(0) = 0; also the first-order filter y' = K_I (tau_ext - y) that r must reproduce."""
    run = simulate(f, t_final, x0, control, timepts=_times(t_final, n_out), tau_ext=tau_ext, rtol=1e-11, atol=1e-11,
                   max_step=0.01, observer=ResidualObserver(f, K_I, filter=True))
    run.signals["tau_ext"] = np.array([tau_ext(t, x) for t, x in zip(run.time, run.states)])
    return run


STIFF_JOINTS = {"K_1": 2.0, "K_2": 2.0}


class _Reaction(ResidualObserver):
    """The residual, checked at each output time (every millisecond): the first max |r| > threshold sets
    q_d <- reaction(q, r) (the controller changed: simulate restarts the integration there)."""

    def __init__(self, f, K_I, p, q_d, reaction, threshold: float) -> None:
        super().__init__(f, K_I, p=p)
        self.q_d, self.reaction, self.threshold, self.t_detect = np.array(q_d, dtype=float), reaction, threshold, None

    def sample(self, t, x, z) -> bool:
        r = self.residual(x, z)
        if self.reaction is None or self.t_detect is not None or not np.abs(r).max() > self.threshold:
            return False
        self.t_detect, self.q_d = t, np.asarray(self.reaction(x[:self.n], r), dtype=float)
        return True


def encoders(f, counts: int, velocity: str, bandwidth: float | None = None, period: float = 1e-3,
             **kalman) -> Sensors:
    """Link and motor encoders of `counts` per turn on every position of an arm (q_i and each motor), the
    velocities estimated from them by `velocity` (Sensors: "kalman", the MKKF 9.6-9.8, or "alpha-beta" of
    `bandwidth` rad/s)."""
    positions = f.module.STATE[:len(f.module.STATE) // 2]
    return Sensors(counts_per_rev={name: int(counts) for name in positions}, velocity=velocity,
                   velocity_bandwidth=bandwidth, period=period, kalman=kalman)


def _collision_run(f, pv, contact, q_d, reaction, K_I: float, threshold: float, t_final: float, K_P: float = 2.0,
                   K_D: float = 1.0, q0=None, sensors: Sensors | None = None, substeps: int = 10,
                   approach: float = 0.0) -> SimulationResult:
    """The PD-regulated arm (7.65) from rest at q0 (default 0) with tau_ext = contact(x); once max |r| > threshold,
    q_d <- reaction(q, r). approach > 0: the set-point moves from q0 to q_d along a C^2 quintic over that many
    seconds (smooth_drop) instead of a step (a reaction's new q_d is a step).

    With sensors: sampled at 1 kHz (SampledReaction): the PD law and the discrete residual (8.9-8.10) from the
    encoder readings, the reaction from the next sample on; the plant by RK4 with `substeps` per period. Without:
    the continuous residual beside the arm (ResidualObserver, true state), checked every millisecond (reference).
    info: residual_noise_floor (max |r| before the contact) and the threshold it implies (3x, calibrate_threshold)."""
    n = f.module.LINKS
    x0 = static_equilibrium(f, np.zeros(n) if q0 is None else np.asarray(q0, dtype=float), p=pv)
    dt = 1e-3
    ext = lambda t, x: contact(x)  # noqa: E731
    start, target = x0[:n].copy(), np.array(q_d, dtype=float)

    def law(t, x, q_set):
        if approach > 0 and np.array_equal(q_set, target):  # until a reaction replaces q_d
            q_set = start + smooth_drop(t, 0.0, 0.0, 1.0, approach)[0] * (target - start)
        return f.pd_regulator(x, np.concatenate([q_set, [K_P] * n, [K_D] * n]), p=pv)

    if sensors is not None:
        watch = SampledReaction(f, law, q_d, K_I, threshold, dt, reaction, p=pv)
        run = simulate(f, t_final, x0, watch, mode="sampled", period=dt, substeps=substeps, sensors=sensors, p=pv,
                       tau_ext=ext)
        run.signals["residual"] = np.array(run.info["controller_log"]["r"])
    else:
        watch = _Reaction(f, K_I, pv, q_d, reaction, threshold)
        times = np.arange(round(t_final / dt) + 1) * dt
        run = simulate(f, x0=x0, controller=lambda t, x: law(t, x, watch.q_d), timepts=times, p=pv, tau_ext=ext,
                       rtol=1e-10, atol=1e-10, observer=watch)
    t_detect = watch.detected_at if sensors is not None else watch.t_detect
    run.signals["tau_ext"] = np.array([contact(x) for x in run.states])
    touching = run.time[np.abs(run.signals["tau_ext"]).max(axis=1) > 0]
    before = run.signals["residual"][run.time < touching[0]] if touching.size else run.signals["residual"]
    floor = float(np.abs(before).max()) if before.size else 0.0
    run.info.update(t_contact=float(touching[0]) if touching.size else None, t_detect=t_detect,
                    t_last_contact=float(touching[-1]) if touching.size else None,
                    final_q=run.states[-1, :n].tolist(), threshold=threshold, K_I=K_I, residual_noise_floor=floor,
                    threshold_implied=calibrate_threshold(before) if before.size else 0.0,
                    encoders=None if sensors is None else dict(sensors.counts_per_rev),
                    velocity_estimator=None if sensors is None else sensors.velocity)
    return run


def arm2_collision(react: bool = True, K_I: float = 50.0, threshold: float = 0.02,
                   t_final: float = 8.0) -> SimulationResult:
    """PD-regulated 2-link arm with stiffer joints (K = 2 N m/rad [A]) moving to q_d = (0.6, 0.9) hits a compliant
    obstacle at q_2 = 0.5 rad with link 2: contact torque -max(0, k (q_2 - 0.5) + c dq_2) on joint 2 while
    q_2 > 0.5 [A: k = 2 N m/rad, c = 0.2 N m s/rad]. The residual (K_I = 50 /s) detects |r_2| > 0.02 N m; the reaction
    retracts joint 2's set-point to 0.2 rad, away from the obstacle."""
    f = generated.load("arm2_elastic")
    pv = f.param_vector(STIFF_JOINTS)
    wall, k_c, c_c = 0.5, 2.0, 0.2
    nx = len(f.module.STATE)

    def contact(x):
        pen = x[1] - wall
        return np.array([0.0, -max(0.0, k_c * pen + c_c * x[nx // 2 + 1]) if pen > 0 else 0.0])  # pushes only

    run = _collision_run(f, pv, contact, [0.6, 0.9], (lambda q, r: np.array([0.6, 0.2])) if react else None,
                         K_I, threshold, t_final)
    run.info["max_penetration"] = float(max(0.0, (run.states[:, 1] - wall).max()))
    return run


def tip_in_plane(f, x, p=None):
    """Position (x, z) of the tip of the last link in the arm's vertical plane and its Jacobian in q, from the
    generated pose_tip and jacobian_tip (the planar arms move in the x-z plane of the base)."""
    return f.pose_tip(x, p=p)[[0, 2], 3], f.jacobian_tip(x, p=p)[[0, 2], :]


def arm2_collision_cartesian(react: bool = True, K_I: float = 50.0, threshold: float = 0.02,
                             t_final: float = 4.0) -> SimulationResult:
    """The same arm (K = 2 N m/rad [A]) moving to q_d = (0.6, 0.9); the tip of link 2 meets a compliant vertical
    wall at x = 0.6 m: F = (-max(0, k pen (1 + c v_x)), 0) (Hunt-Crossley) [A: k = 20 N/m, c = 2 s/m],
    tau_ext = J^T F on both joints.
    Detection at max |r| > 0.02 N m; the reaction moves the set-point 0.3 rad along r (the direction the
    contact pushes the joints), away from the wall."""
    f = generated.load("arm2_elastic")
    pv = f.param_vector(STIFF_JOINTS)
    wall, k_c, c_c = 0.6, 20.0, 2.0

    def contact(x):
        pos, J = tip_in_plane(f, x, p=pv)
        pen = pos[0] - wall
        if pen <= 0:
            return np.zeros(2)
        v = J @ x[4:6]
        return J.T @ np.array([-max(0.0, k_c * pen * (1.0 + c_c * v[0])), 0.0])  # Hunt-Crossley, pushes only

    def reaction(q, r):
        return q + 0.3 * r / np.linalg.norm(r)

    run = _collision_run(f, pv, contact, [0.6, 0.9], reaction if react else None, K_I, threshold, t_final)
    tips = np.array([tip_in_plane(f, x, p=pv)[0][0] for x in run.states])
    run.signals["tip_x"] = tips
    run.info["max_penetration"] = float(max(0.0, (tips - wall).max()))
    return run




# -------------------------------------------------------------------------- reports for runtime.scenarios


@dataclass
class ArmReport:
    """An arm scenario's runs for runtime.scenarios.run: write() puts <run>.csv (states, inputs, outputs,
    references, signals, flexibility torques), the plots and returns the metrics of its kind (tracking, twin,
    pd, collision)."""

    kind: str
    runs: dict[str, SimulationResult]

    def metrics(self) -> dict:
        first = next(iter(self.runs.values()))
        n = generated.load(first.model).module.LINKS
        out: dict = {"model": first.model, "mode": first.info["mode"], "duration_s": float(first.time[-1])}
        if self.kind == "tracking":
            e = np.abs(first.signals["error"])
            out.update(joint_error_max_rad=float(e.max()), joint_error_final_rad=float(e[-1].max()),
                       q_d_range_rad=float(np.ptp(joint_references(first), axis=0).min()))
            if "max_stiffness_error" in first.info:
                out["stiffness_error_max"] = first.info["max_stiffness_error"]
        elif self.kind == "twin":
            loaded, free = self.runs["cancellation"], self.runs["gravity_free"]
            out.update(twin_joint_error_max_rad=float(np.abs(loaded.states[:, :n] - free.states[:, :n]).max()),
                       gravity_free_q_range_rad=float(np.ptp(free.states[:, :n], axis=0).max()))
            if len(loaded.output_names) > n:  # VSA joints: the twin's stiffness too
                out["twin_stiffness_error_max"] = float(np.abs(loaded.outputs[:, n:] - free.outputs[:, n:]).max())
        elif self.kind == "pd":
            V = {k: r.signals["V"] for k, r in self.runs.items()}
            out.update(q_error_final_rad=max(r.info["final_error"] for r in self.runs.values()),
                       lyapunov_max_increase_rel=max(float(np.diff(v).max() / v[0]) for v in V.values()),
                       lyapunov_final_rel=max(float(v[-1] / v[0]) for v in V.values()),
                       starts=len(self.runs))
        elif self.kind == "collision":
            i = first.info
            ext = first.signals["tau_ext"]
            out.update(contact_torque_peak_Nm=float(np.abs(ext).max()), t_contact_s=i["t_contact"],
                       t_detect_s=i["t_detect"],
                       detection_delay_s=None if i["t_detect"] is None else i["t_detect"] - i["t_contact"],
                       contact_duration_s=None if i["t_contact"] is None else i["t_last_contact"] - i["t_contact"],
                       max_penetration=i["max_penetration"], final_q_rad=i["final_q"], threshold_Nm=i["threshold"],
                       residual_noise_floor_Nm=i["residual_noise_floor"], threshold_implied_Nm=i["threshold_implied"],
                       encoders_counts_per_rev=i["encoders"], velocity_estimator=i["velocity_estimator"])
        else:
            raise ValueError(f"unknown arm report kind {self.kind!r}")
        out["torque_max_Nm"] = {u: float(max(np.nanmax(np.abs(r[u])) for r in self.runs.values()))
                                for u in first.input_names}
        out["wall_time_s"] = float(sum(r.info.get("wall_time_s", 0.0) for r in self.runs.values()))
        return out

    def write(self, folder: Path, plots: bool = True, title: str = "") -> tuple[dict, list[Path]]:
        folder = Path(folder)
        for name, r in self.runs.items():
            f = generated.load(r.model)
            flex = f.batch("flexibility_torque", r.states)
            r.to_csv(folder / f"{name}.csv", {nm: flex[:, j] for j, nm in enumerate(f.module.FLEXIBILITY)})
        paths = []
        if plots:
            from .figures import plot_arm

            paths = plot_arm(self.runs, folder, title)
        return self.metrics(), paths


def _report(kind: str, build):
    def report() -> ArmReport:
        built = build()
        return ArmReport(kind, built if isinstance(built, dict) else {"trajectory": built})

    report.__name__, report.__doc__ = build.__name__, build.__doc__
    return report


REPORTS = tuple(_report(kind, fn) for kind, fn in (
    ("tracking", arm2_elastic_tracking), ("tracking", arm2_vsa2_tracking), ("twin", arm3_gravity_twin),
    ("twin", arm2_vsa2_gravity_twin), ("pd", arm2_pd_regulation), ("collision", arm2_collision),
    ("collision", arm2_collision_cartesian)))
