"""PNG plots of a tracking run: position and stiffness (reference vs actual), motor and flexibility torques;
of the arm scenarios: joint positions against references or twin, errors, torques, residuals per joint."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _plot_torques(result, folder: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for u in result.input_names:
        ax.plot(result.time, result[u], label=u)
    ax.set(xlabel="time [s]", ylabel="motor torque [N m]")
    ax.legend()
    return _save(fig, folder / "torques.png")


def plot_tracking(result, flex: np.ndarray, flex_names, folder: Path, title: str = "") -> list[Path]:
    t, paths = result.time, []
    fig, ax = plt.subplots(figsize=(7, 3.5))
    if result.references is not None:
        ax.plot(t, result["q_d"], "k--", label="reference q_d")
    ax.plot(t, result["q"], label="actual q")
    ax.set(xlabel="time [s]", ylabel="position [rad]", title=title[:90])
    ax.legend()
    paths.append(_save(fig, folder / "position.png"))
    if "sigma" in result.output_names:
        fig, ax = plt.subplots(figsize=(7, 3.5))
        if result.references is not None:
            ax.plot(t, result["sigma_d"], "k--", label="reference sigma_d")
        ax.plot(t, result["y_sigma"], label="actual sigma")
        ax.set(xlabel="time [s]", ylabel="stiffness [N m/rad]")
        ax.legend()
        paths.append(_save(fig, folder / "stiffness.png"))
    paths.append(_plot_torques(result, folder))
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for i, n in enumerate(flex_names):
        ax.plot(t, flex[:, i], label=n)
    ax.set(xlabel="time [s]", ylabel="flexibility torque [N m]")
    ax.legend()
    paths.append(_save(fig, folder / "flexibility.png"))
    return paths


def plot_runs(runs: dict, folder: Path, title: str = "") -> list[Path]:
    """Several runs of one model on common axes: link and motor positions, torques, stiffness, V."""
    first = next(iter(runs.values()))
    styles = {"gravity_free": "k--", "cancellation": "-", "g_only": ":", "pd": "-"}
    panels = [("position.png", "link position q [rad]", lambda r: r["q"]),
              ("motor.png", f"motor position {first.state_names[1]} [rad]", lambda r: r.states[:, 1]),
              ("torques.png", "motor torques [N m]", None)]
    if "sigma" in first.output_names:
        panels.append(("stiffness.png", "stiffness [N m/rad]", lambda r: r["y_sigma"]))
    paths = []
    for fname, label, get in panels:
        fig, ax = plt.subplots(figsize=(7, 3.5))
        for name, r in runs.items():
            if get is None:
                for j, u in enumerate(r.input_names):
                    ax.plot(r.time, r.inputs[:, j], styles.get(name, "-"), label=f"{u} ({name})")
            else:
                ax.plot(r.time, get(r), styles.get(name, "-"), label=name)
        if fname == "position.png" and "q_d" in first.info:
            ax.axhline(first.info["q_d"], color="grey", lw=0.8, label="q_d")
        ax.set(xlabel="time [s]", ylabel=label, title=title[:90] if fname == "position.png" else "")
        ax.legend(fontsize=8)
        paths.append(_save(fig, folder / fname))
    if "tau_ext" in first.info and "controller_log" in first.info:
        fig, ax = plt.subplots(figsize=(7, 3.5))
        ax.plot(first.time, first.info["tau_ext"], "k--", label="tau_ext")
        log = first.info["controller_log"]
        ax.plot(log["t"], log["r"], label="residual r")
        ax.set(xlabel="time [s]", ylabel="torque [N m]")
        ax.legend(fontsize=8)
        paths.append(_save(fig, folder / "residual.png"))
    if "lyapunov" in first.info:
        fig, ax = plt.subplots(figsize=(7, 3.5))
        ax.plot(first.time, first.info["lyapunov"])
        ax.set(xlabel="time [s]", ylabel="Lyapunov function V [J]")
        paths.append(_save(fig, folder / "lyapunov.png"))
    return paths


def plot_estimation(run, folder: Path, title: str = "") -> list[Path]:
    """Chapter 9: deflections, stiffness per mode against the actual one, flexibility torque (actual,
    residual, sensor, RLS fit) and the motor velocity (Figs. 9.2-9.8)."""
    rec, t, paths = run.record, run.record.time, []
    nq = rec.states.shape[1] // 2
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for i in range(1, 1 + rec.flexibility.shape[1]):
        ax.plot(t, rec.states[:, 0] - rec.states[:, i], label=f"phi{i}")
    ax.set(xlabel="time [s]", ylabel="deflection [rad]", title=title[:90])
    ax.legend()
    paths.append(_save(fig, folder / "deflection.png"))
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(t, rec.stiffness, "k--", label="actual")
    for m, e in run.estimates.items():
        ax.plot(t, e, label=m.upper())
    lo, hi = rec.stiffness.min(), rec.stiffness.max()
    pad = max(hi - lo, 0.05 * hi)
    ax.set(xlabel="time [s]", ylabel="stiffness [N m/rad]", ylim=(lo - pad, hi + pad))
    ax.legend()
    paths.append(_save(fig, folder / "stiffness.png"))
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(t, rec.sensed[:, 0], color="0.7", lw=0.5, label="torque sensor")
    ax.plot(t, run.residual[:, 0], lw=0.5, label="residual r_e")
    ax.plot(t, run.fits.get("residual", next(iter(run.fits.values())))[:, 0], label="residual + RLS")
    ax.plot(t, rec.flexibility[:, 0], "k--", label="actual")
    ax.set(xlabel="time [s]", ylabel="flexibility torque 1 [N m]")
    ax.legend()
    paths.append(_save(fig, folder / "flexibility.png"))
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(t, rec.states[:, nq + 1], "k--", label="actual")
    ax.plot(t, run.velocity[:, 1], label="MKKF")
    ax.set(xlabel="time [s]", ylabel="motor velocity [rad/s]")
    ax.legend()
    paths.append(_save(fig, folder / "velocity.png"))
    return paths


def plot_closed_loop(run, folder: Path, title: str = "") -> list[Path]:
    """Sect. 9.9: link position and its error, stiffness (reference, actual, estimated) and its error."""
    r, t, paths = run.result, run.result.time, []
    fig, (a, b) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    a.plot(t, run.q_d, "k--", label="desired")
    a.plot(t, r["q"], label="actual")
    a.set(ylabel="link position [rad]", title=title[:90])
    a.legend()
    b.plot(t, np.where(run.fbl_on, r["q"] - run.q_d, np.nan))
    b.set(xlabel="time [s]", ylabel="position error [rad]")
    paths.append(_save(fig, folder / "position.png"))
    fig, (a, b) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    a.plot(t, run.sigma_d, "k--", label="desired")
    a.plot(t, r["y_sigma"], label="actual")
    a.plot(t, run.sigma_hat, label="estimated")
    a.set(ylabel="stiffness [N m/rad]", ylim=(0, 1.5 * run.sigma_d.max()))
    a.legend()
    b.plot(t, np.where(run.fbl_on, run.sigma_hat - r["y_sigma"], np.nan), label="estimated - actual")
    b.plot(t, np.where(run.fbl_on, r["y_sigma"] - run.sigma_d, np.nan), label="actual - desired")
    b.set(xlabel="time [s]", ylabel="stiffness error [N m/rad]")
    b.legend()
    paths.append(_save(fig, folder / "stiffness.png"))
    paths.append(_plot_torques(r, folder))
    return paths


def plot_sweep(run, folder: Path, title: str = "") -> list[Path]:
    """MSREP against the swept setting per mode (Figs. 9.11-9.12) and the RESIDUAL stiffness traces (9.10)."""
    paths = []
    labels = [str(k) for k in run.rows]
    modes = list(next(iter(run.rows.values())))
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for m in modes:
        ax.semilogy(labels, [run.rows[k][m] for k in run.rows], "o-", label=m.upper())
    ax.set(xlabel="setting", ylabel="MSREP [%]", title=title[:90])
    ax.legend()
    paths.append(_save(fig, folder / "msrep.png"))
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(run.time, run.actual, "k--", label="actual")
    for k, trace in run.traces.items():
        ax.plot(run.time, trace, lw=0.8, label=str(k))
    lo, hi = run.actual.min(), run.actual.max()
    pad = max(hi - lo, 0.05 * hi)
    ax.set(xlabel="time [s]", ylabel="stiffness, RESIDUAL [N m/rad]", ylim=(lo - pad, hi + pad))
    ax.legend(fontsize=7)
    paths.append(_save(fig, folder / "stiffness.png"))
    return paths


def plot_arm(runs: dict, folder: Path, title: str = "") -> list[Path]:
    """Arm runs (runtime.arm_scenarios): joint positions (against q_d, or the gravity-free twin), their errors,
    motor torques, joint stiffness for VSA joints, V of the PD regulator, and residual vs tau_ext per joint."""
    first = next(iter(runs.values()))
    n = sum(1 for s in first.state_names if s.startswith("q_"))
    paths = []
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for name, r in runs.items():
        style = "k--" if name == "gravity_free" else "-"
        for i in range(n):
            ax.plot(r.time, r.states[:, i], style, lw=1, label=f"q_{i + 1} ({name})")
        for i in range(n):
            if f"q_d_{i + 1}" in r.reference_names:
                ax.plot(r.time, r[f"q_d_{i + 1}"], "k:", lw=1, label=f"q_d_{i + 1}")
    ax.set(xlabel="time [s]", ylabel="joint position [rad]", title=title[:90])
    ax.legend(fontsize=7)
    paths.append(_save(fig, folder / "position.png"))
    twin = runs.get("gravity_free")
    errors = {k: r.signals["error"] for k, r in runs.items() if "error" in r.signals}
    if twin is not None:
        errors = {k: r.states[:, :n] - twin.states[:, :n] for k, r in runs.items() if k != "gravity_free"}
    if errors:
        fig, ax = plt.subplots(figsize=(7, 3.5))
        for name, e in errors.items():
            for i in range(n):
                ax.plot(next(iter(runs.values())).time, e[:, i], lw=1, label=f"joint {i + 1} ({name})")
        ax.set(xlabel="time [s]", ylabel="q - q_d [rad]" if twin is None else "q - q (gravity-free twin) [rad]")
        ax.legend(fontsize=7)
        paths.append(_save(fig, folder / "error.png"))
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for name, r in runs.items():
        for j, u in enumerate(r.input_names):
            ax.plot(r.time, r.inputs[:, j], "--" if name == "gravity_free" else "-", lw=1, label=f"{u} ({name})")
    ax.set(xlabel="time [s]", ylabel="motor torque [N m]")
    ax.legend(fontsize=7, ncol=2)
    paths.append(_save(fig, folder / "torques.png"))
    if len(first.output_names) > n:
        fig, ax = plt.subplots(figsize=(7, 3.5))
        for name, r in runs.items():
            for j in range(n, len(r.output_names)):
                ax.plot(r.time, r.outputs[:, j], "--" if name == "gravity_free" else "-", label=f"{r.output_names[j]} "
                        f"({name})")
        ax.set(xlabel="time [s]", ylabel="joint stiffness [N m/rad]")
        ax.legend(fontsize=7)
        paths.append(_save(fig, folder / "stiffness.png"))
    if "V" in first.signals:
        fig, ax = plt.subplots(figsize=(7, 3.5))
        for name, r in runs.items():
            ax.semilogy(r.time, r.signals["V"], label=name)
        ax.set(xlabel="time [s]", ylabel="Lyapunov function V [J]")
        ax.legend(fontsize=8)
        paths.append(_save(fig, folder / "lyapunov.png"))
    if "residual" in first.signals:
        fig, axes = plt.subplots(n, 1, figsize=(7, 2.2 * n + 1), sharex=True)
        for i, ax in enumerate(np.atleast_1d(axes)):
            ax.plot(first.time, first.signals["tau_ext"][:, i], "k--", label="tau_ext")
            ax.plot(first.time, first.signals["residual"][:, i], label="residual r")
            if "threshold" in first.info:
                for s in (1, -1):
                    ax.axhline(s * first.info["threshold"], color="grey", lw=0.6)
            ax.set(ylabel=f"joint {i + 1} [N m]")
            ax.legend(fontsize=7)
        ax.set(xlabel="time [s]")
        paths.append(_save(fig, folder / "residual.png"))
    return paths
