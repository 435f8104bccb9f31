"""PNG plots of a tracking run: position and stiffness (reference vs actual), motor and flexibility torques."""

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
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for u in result.input_names:
        ax.plot(t, result[u], label=u)
    ax.set(xlabel="time [s]", ylabel="motor torque [N m]")
    ax.legend()
    paths.append(_save(fig, folder / "torques.png"))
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
