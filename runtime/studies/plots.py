"""Summary plots of a study table: the distribution of the tracking error (and its dependence on each perturbed
parameter), heat maps of detection delay and peak contact torque, heat maps of MSREP per estimation mode."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _col(table, name: str) -> np.ndarray:
    return table.column(name).to_numpy(zero_copy_only=False)


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def heat(ax, table, x: str, y: str, metric: str, where=None, log=False):
    """Median of `metric` over the samples of each (x, y) cell (NaN where every sample failed or none ran)."""
    X, Y, M = _col(table, x), _col(table, y), _col(table, metric).astype(float)
    keep = np.ones(len(X), bool) if where is None else where
    xs, ys = np.unique(X), np.unique(Y)
    grid = np.full((len(ys), len(xs)), np.nan)
    for a, xv in enumerate(xs):
        for b, yv in enumerate(ys):
            v = M[keep & (X == xv) & (Y == yv)]
            v = v[np.isfinite(v)]
            grid[b, a] = np.median(v) if v.size else np.nan
    shown = np.log10(grid) if log else grid
    im = ax.imshow(shown, origin="lower", aspect="auto", cmap="viridis")
    ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs], rotation=45)
    ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys])
    ax.set(xlabel=x, ylabel=y)
    for b in range(len(ys)):
        for a in range(len(xs)):
            ax.text(a, b, "-" if np.isnan(grid[b, a]) else f"{grid[b, a]:.3g}", ha="center", va="center",
                    color="w", fontsize=7)
    return im


def _tracking(result) -> list[Path]:
    t, folder, spec = result.table, result.folder, result.spec
    ok = _col(t, "status") == "ok"
    err = _col(t, "q_error_max")[ok]
    axes = [a.name for a in spec.axes]
    fig, ax = plt.subplots(1, 1 + len(axes), figsize=(3.2 * (1 + len(axes)), 3.2))
    ax = np.atleast_1d(ax)
    ax[0].hist(err * 1e3, bins=50)
    ax[0].set(xlabel="max |q - q_d| [mrad]", ylabel="samples",
              title=f"{spec.name}: {ok.sum()} ok, {(~ok).sum()} failed")
    for a, name in zip(ax[1:], axes):
        v = _col(t, name)[ok]
        rel = next(x for x in spec.axes if x.name == name).relative
        a.plot(v * 100 if rel else v, err * 1e3, ".", ms=1.5, alpha=0.5)
        a.set(xlabel=f"{name} [% of nominal]" if rel else name, ylabel="max |q - q_d| [mrad]")
    return [_save(fig, folder / "tracking_error.png")]


def _panels(result, x: str, y: str, panel: str, metrics: list[tuple[str, str, bool]], name: str) -> list[Path]:
    t = result.table
    P = _col(t, panel)
    values = np.unique(P)
    fig, ax = plt.subplots(len(metrics), len(values), figsize=(3.6 * len(values), 3.2 * len(metrics)), squeeze=False)
    for r, (metric, label, log) in enumerate(metrics):
        for c, v in enumerate(values):
            im = heat(ax[r, c], t, x, y, metric, P == v, log)
            ax[r, c].set_title(f"{label}\n{panel} = {v:g}", fontsize=9)
            fig.colorbar(im, ax=ax[r, c], label=f"log10 {label}" if log else label)
    return [_save(fig, result.folder / name)]


def plot_study(result) -> list[Path]:
    """The summary plots of a finished study into its folder."""
    kind = result.spec.kind
    axes = [a.name for a in result.spec.axes]
    if kind == "tracking" and "q_error_max" in result.table.column_names:
        return _tracking(result)
    if kind == "collision" and {"obstacle_stiffness", "encoder_counts", "threshold_factor"} <= set(axes):
        return _panels(result, "obstacle_stiffness", "encoder_counts", "threshold_factor",
                       [("detection_delay_s", "detection delay [s]", False),
                        ("contact_torque_peak_Nm", "peak contact torque [N m]", False)], "collision_map.png")
    if kind == "estimation" and {"encoder_counts", "torque_noise", "excitation"} <= set(axes):
        return _panels(result, "torque_noise", "encoder_counts", "excitation",
                       [("residual_msrep_percent", "RESIDUAL MSREP [%]", True),
                        ("sensor_msrep_percent", "SENSOR MSREP [%]", True)], "estimation_msrep.png")
    return []
