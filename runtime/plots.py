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
