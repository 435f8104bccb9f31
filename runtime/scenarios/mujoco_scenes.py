"""MuJoCo as an independent plant (issue 24, runtime.mujoco; extra `mujoco`): the generated Panda controllers
read MuJoCo's state and drive it.

- mujoco_panda_agreement: gravity cancellation (7.60) and the PD regulator with exact gravity cancellation
  (7.65-7.67) on MuJoCo's Panda (links, fused bodies and RK4 MuJoCo's) against our simulate(mode="sampled") of
  the generated model, both RK4 at the 1 ms control period, 2 s;
- mujoco_panda_contact: the PD-held hand lowered onto a table of the MuJoCo scene (MuJoCo's soft contact); the
  discrete momentum residual (8.9-8.10) of MuJoCo's state against MuJoCo's contact torques (qfrc_constraint and
  J^T f).

Each returns a MujocoReport (write(): <run>.csv, plots, metrics, scene.xml for MuJoCo's viewer).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import generated

from ..collision import first_order_filter, smooth_drop
from ..controllers import GravityCancellation
from ..simulate import SimulationResult, simulate
from . import arms, panda

PERIOD = 1e-3  # [A] s, the control period and both RK4 steps
TIP_RADIUS = 0.01  # [A] m, the sphere at the TCP that touches the table
DROP, ABOVE = 0.08, 0.05  # [A] m, how far the set-point goes down, and the table's top below the sphere's bottom
K_I = 100.0  # [A] 1/s, the residual gain (panda_contact's)
THRESHOLD = 0.5  # [A] N m, detection (MuJoCo's state: the residual's floor before contact is ~3e-3 N m)


@dataclass
class MujocoReport:
    kind: str  # "agreement" | "contact"
    runs: dict[str, SimulationResult]
    info: dict = field(default_factory=dict)
    scene: str = ""  # the MJCF of the scene

    def metrics(self) -> dict:
        out = {"model": next(iter(self.runs.values())).model, **self.info}
        out["wall_time_s"] = {k: r.info.get("wall_time_s", 0.0) for k, r in self.runs.items()}
        return out

    def write(self, folder: Path, plots: bool = True, title: str = "") -> tuple[dict, list[Path]]:
        folder = Path(folder)
        for name, r in self.runs.items():
            r.to_csv(folder / f"{name}.csv")
        (folder / "scene.xml").write_text(self.scene)
        paths = []
        if plots:
            paths = (_plot_agreement if self.kind == "agreement" else _plot_contact)(self, folder, title)
        return self.metrics(), paths


def _start(f):
    return arms.static_equilibrium(f, panda.Q_START)


def panda_controllers(f):
    """(name, controller) of the agreement runs: gravity cancellation with panda_gravity_twin's u0, and the PD
    regulator to panda_pd_pose's q_d."""
    n = f.module.LINKS
    pd = np.concatenate([panda.Q_START + panda.POSE_STEP, [panda.K_P] * n, [panda.K_D] * n])
    u0 = lambda t: panda.TWIN_AMPLITUDE * np.sin(panda.TWIN_RATES * t)  # noqa: E731
    return (("gravity_cancellation", GravityCancellation(f, u0)),
            ("pd", lambda t, x: f.pd_regulator(x, pd)))


def mujoco_panda_agreement() -> MujocoReport:
    """Panda on MuJoCo (its URDF importer, fused bodies, RK4 at 1 ms) under our gravity cancellation (u0 of
    panda_gravity_twin) and PD with exact gravity cancellation (K_P = 300, K_D = 40 [A]) against our own
    simulate(mode="sampled", substeps=1) of the generated model, 2 s: the joint trajectories agree to rounding."""
    from ..mujoco import MujocoPlant, simulate_mujoco

    f = generated.load("panda_saft")
    n, x0, runs, info = f.module.LINKS, _start(f), {}, {}
    with MujocoPlant(f, period=PERIOD) as plant:
        for name, c in panda_controllers(f):
            runs[f"{name}_mujoco"] = simulate_mujoco(plant, 2.0, x0, c)
            runs[f"{name}_simulate"] = simulate(f, 2.0, x0, c, mode="sampled", period=PERIOD, substeps=1)
            diff = runs[f"{name}_mujoco"].states - runs[f"{name}_simulate"].states
            runs[f"{name}_mujoco"].signals["difference"] = diff[:, :n]
            info[f"{name}_q_error_max_rad"] = float(np.abs(diff[:, :n]).max())
            info[f"{name}_theta_error_max_rad"] = float(np.abs(diff[:, n:2 * n]).max())
            info[f"{name}_q_range_rad"] = float(np.ptp(runs[f"{name}_simulate"].states[:, :n], axis=0).max())
        scene = plant.xml()
    return MujocoReport("agreement", runs, info, scene)


def contact_run(f, t_final: float = 2.0, spring: str = "callback"):
    """The PD-held Panda (K_P = 300, K_D = 40 [A]) from rest at Q_START lowers its TCP 8 cm along a 1 s quintic
    [A] onto a table whose top is 5 cm below the sphere (radius 1 cm [A]) at the TCP; MuJoCo's contact (default
    soft contact, friction 1), the residual at 1 ms with K_I = 100 /s from MuJoCo's state. (run, plant info)."""
    from ..mujoco import MujocoPlant, simulate_mujoco

    n, x0 = f.module.LINKS, _start(f)
    tcp = f.pose_panda_hand_tcp(x0)[:, 3]
    J = f.jacobian_panda_hand_tcp(x0)[:3]
    q_low = panda.Q_START + np.linalg.pinv(J) @ np.array([0.0, 0.0, -DROP])
    table = tcp[2] - ABOVE - TIP_RADIUS

    def law(t, x):
        q_set = panda.Q_START + smooth_drop(t, 0.0, 0.0, 1.0, 1.0)[0] * (q_low - panda.Q_START)
        return f.pd_regulator(x, np.concatenate([q_set, [panda.K_P] * n, [panda.K_D] * n]))

    with MujocoPlant(f, period=PERIOD, table=table, tip_radius=TIP_RADIUS, table_xy=tcp[:2], spring=spring) as plant:
        run = simulate_mujoco(plant, t_final, x0, law, residual=K_I, contact=True)
        scene = plant.xml()
    return run, {"table_z_m": float(table)}, scene


def contact_agreement(run: SimulationResult, threshold: float = THRESHOLD) -> dict:
    """How the residual r matches MuJoCo's contact torques tau_c (qfrc_constraint): r follows the first-order
    filter of tau_c (r' = K_I (tau_c - r)) in the transient and tau_c itself at rest."""
    r, tc, tj = run.signals["residual"], run.signals["tau_contact"], run.signals["tau_contact_jtf"]
    t = run.time
    touching = np.flatnonzero(np.abs(tc).max(axis=1) > 0)
    k0 = int(touching[0])
    filt = np.column_stack([first_order_filter(t, tc[:, i], K_I) for i in range(tc.shape[1])])
    hit = np.flatnonzero(np.abs(r).max(axis=1) > threshold)
    rest = t >= t[-1] - 0.3  # the last 0.3 s: the hand rests on the table
    return {"t_contact_s": float(t[k0]), "t_detect_s": float(t[hit[0]]) if hit.size else None,
            "detection_delay_s": float(t[hit[0]] - t[k0]) if hit.size else None,
            "residual_floor_before_contact_Nm": float(np.abs(r[:k0]).max()),
            "contact_torque_peak_Nm": float(np.abs(tc).max()),
            "qfrc_constraint_vs_jtf_max_Nm": float(np.abs(tc - tj).max()),
            "residual_vs_filtered_max_Nm": float(np.abs(r - filt).max()),
            "residual_vs_contact_at_rest_max_Nm": float(np.abs(r[rest] - tc[rest]).max()),
            "contact_at_rest_max_Nm": float(np.abs(tc[rest]).max()),
            "threshold_Nm": threshold, "K_I": K_I}


def mujoco_panda_contact() -> MujocoReport:
    """The PD-held Panda (K_P = 300, K_D = 40 [A]) lowers its hand 8 cm along a 1 s quintic onto a table of the
    MuJoCo scene 5 cm below (MuJoCo's soft contact on a 1 cm sphere at the TCP [A]), 2 s; the momentum residual
    (K_I = 100 /s) of MuJoCo's state at 1 ms against MuJoCo's contact torques qfrc_constraint and J^T f."""
    f = generated.load("panda_saft")
    run, info, scene = contact_run(f)
    info.update(contact_agreement(run))
    info["tip_z_final_m"] = float(run.signals["tip"][-1, 2])
    return MujocoReport("contact", {"contact": run}, info, scene)


# ------------------------------------------------------------------------------------------------ figures


def _plot_agreement(report: MujocoReport, folder: Path, title: str) -> list[Path]:
    from . import figures as fg

    paths = []
    for name in ("gravity_cancellation", "pd"):
        mj, ours = report.runs[f"{name}_mujoco"], report.runs[f"{name}_simulate"]
        n = mj.signals["difference"].shape[1]
        fig, (a, b) = fg.stacked(2, f"{title} ({name})", height=2.0)
        for i in range(n):
            a.plot(mj.time, mj.states[:, i], label=f"$q_{i + 1}$ MuJoCo")
        for i in range(n):
            a.plot(ours.time, ours.states[:, i], **fg.REFERENCE, label="simulate" if i == 0 else None)
        a.set_ylabel(fg.axis_label("joint", "q"))
        a.legend(ncol=4, fontsize=6)
        for i in range(n):
            fg.log_error(b, mj.time, mj.signals["difference"][:, i], label=f"$q_{i + 1}$")
        b.set_ylabel(fg.axis_label("|MuJoCo - simulate|", "q"))
        b.legend(ncol=4, fontsize=6)
        paths += fg.save(fig, folder, f"{name}_agreement")
    return paths


def _plot_contact(report: MujocoReport, folder: Path, title: str) -> list[Path]:
    from . import figures as fg

    run = report.runs["contact"]
    r, tc = run.signals["residual"], run.signals["tau_contact"]
    filt = np.column_stack([first_order_filter(run.time, tc[:, i], K_I) for i in range(tc.shape[1])])
    big = np.argsort(-np.abs(tc).max(axis=0))[:3]  # the joints that carry the contact
    fig, (a, b, c) = fg.stacked(3, title, height=1.9)
    for i in big:
        a.plot(run.time, r[:, i], label=f"$r_{{{i + 1}}}$")
        a.plot(run.time, tc[:, i], **fg.REFERENCE, label="MuJoCo $J^T f$" if i == big[0] else None)
    fg.mark_events(a, {"contact": report.info["t_contact_s"], "detection": report.info["t_detect_s"]})
    a.set_ylabel(fg.axis_label("residual, contact", "tau"))
    a.legend(ncol=3, fontsize=6)
    for i in big:
        fg.log_error(b, run.time, r[:, i] - filt[:, i], label=f"joint {i + 1}")
    b.set_ylabel(fg.axis_label("|r - filtered $J^T f$|", "tau"))
    b.legend(ncol=3, fontsize=6)
    c.plot(run.time, run.signals["tip"][:, 2], label="TCP sphere centre")
    c.axhline(report.info["table_z_m"] + TIP_RADIUS, **fg.MARKER, label="resting height")
    c.set_ylabel("height [m]")
    c.legend(fontsize=6)
    return fg.save(fig, folder, "contact")


SCENES = (mujoco_panda_agreement, mujoco_panda_contact)
