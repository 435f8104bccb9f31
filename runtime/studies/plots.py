"""Summary plots of a study table: the distribution of the tracking error (and its dependence on each perturbed
parameter), heat maps of detection delay and peak contact torque, heat maps of MSREP per estimation mode. In
the figure layer's style, width, formats and caption files (runtime.scenarios.figures: set_size, set_formats);
the panels of one metric share one colour scale (one colour bar per metric), every axis names its unit."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402
from matplotlib.colors import LogNorm, Normalize  # noqa: E402

from ..scenarios import figures  # noqa: E402

# The units of the plain axes of the built-in kinds (runtime.studies.kernels.PLAIN_AXES) and of the spec fields;
# "-" for a pure number (a factor of a nominal value, a count of seeds)
AXIS_UNITS = {"period": "s", "duration": "s", "obstacle_stiffness": "N m/rad", "encoder_counts": "counts/rev",
              "threshold_factor": "-", "torque_noise": "N m", "excitation": "-", "replicate": "-",
              "sensor_noise": "N m", "settings.K_I": "1/s", "settings.P0": "-", "settings.c": "-",
              "settings.alpha": "-"}


def axis_label(name: str) -> str:
    """'name [unit]' for a study axis: by AXIS_UNITS, '[SI]' for a model parameter (plant.k: the model's
    parameters are in SI units, parameters.md), or by the naming conventions (runtime.simulate.signal_unit);
    the bare name for an axis of none of these (no unit is guessed)."""
    from ..simulate import signal_unit

    unit = AXIS_UNITS.get(name) or ("SI" if name.startswith("plant.") else signal_unit(name))
    return f"{name} [{unit}]" if unit else name


def _col(table, name: str) -> np.ndarray:
    return table.column(name).to_numpy(zero_copy_only=False)


def grid(table, x: str, y: str, metric: str, where=None):
    """The median of `metric` over the samples of each (x, y) cell (NaN where every sample failed or none ran):
    the x values, the y values and the grid[y, x]."""
    X, Y, M = _col(table, x), _col(table, y), _col(table, metric).astype(float)
    keep = np.ones(len(X), bool) if where is None else where
    xs, ys = np.unique(X), np.unique(Y)
    grid = np.full((len(ys), len(xs)), np.nan)
    for a, xv in enumerate(xs):
        for b, yv in enumerate(ys):
            v = M[keep & (X == xv) & (Y == yv)]
            v = v[np.isfinite(v)]
            grid[b, a] = np.median(v) if v.size else np.nan
    return xs, ys, grid


def shared_norm(grids, log: bool):
    """One colour scale over all the grids (the panels of one metric): their finite range, log if asked (over
    the positive values)."""
    v = np.concatenate([np.ravel(g) for g in grids])
    v = v[np.isfinite(v) & ((v > 0) if log else True)]
    if not v.size:
        return LogNorm(1e-3, 1.0) if log else Normalize(0.0, 1.0)
    lo, hi = float(v.min()), float(v.max())
    if hi <= lo:
        lo, hi = (lo / 2, lo * 2) if log else (lo - 0.5, hi + 0.5)
    return LogNorm(lo, hi) if log else Normalize(lo, hi)


def heat(ax, table, x: str, y: str, metric: str, where=None, log=False, norm=None):
    """The grid of `metric` (median per cell) as an image on `ax` in the colour scale `norm` (its own when
    None), each cell's value written in it (2 digits where the cells are narrow); both axes labelled with their
    units. Returns the image."""
    xs, ys, values = grid(table, x, y, metric, where)
    cell = ax.get_position().width * ax.figure.get_figwidth() / len(xs)  # [in], before the layout: a bound
    digits, size = (".2g", 5) if cell < 0.45 else (".3g", max(figures.plt.rcParams["font.size"] - 2, 5))
    norm = norm or shared_norm([values], log)
    im = ax.imshow(values, origin="lower", aspect="auto", cmap="viridis", norm=norm)
    ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs], rotation=45)
    ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys])
    ax.set(xlabel=axis_label(x), ylabel=axis_label(y))
    ax.grid(False)
    for b in range(len(ys)):
        for a in range(len(xs)):
            v = values[b, a]
            dark = np.isfinite(v) and norm(v) > 0.6  # black on viridis' yellow end, white below
            ax.text(a, b, "-" if np.isnan(v) else f"{v:{digits}}", ha="center", va="center",
                    color="k" if dark else "w", fontsize=size)
    return im


def _tracking(result) -> list[Path]:
    t, folder, spec = result.table, result.folder, result.spec
    ok = _col(t, "status") == "ok"
    err = _col(t, "q_error_max")[ok]
    axes = [a.name for a in spec.axes]
    n = 1 + len(axes)
    cols = min(n, 2 if figures.width() < 5 else 3)
    rows = -(-n // cols)
    fig, ax = figures.figure(rows, cols, 2.4 * rows, f"{spec.name}: the max tracking error over {ok.sum()} "
                             f"samples ({(~ok).sum()} failed), its histogram and its dependence on each axis",
                             squeeze=False)
    ax = ax.ravel()
    ax[0].hist(err * 1e3, bins=50)
    ax[0].set(xlabel=r"max $|q - q_d|$ [mrad]", ylabel="samples [-]", title=f"{ok.sum()} ok, {(~ok).sum()} failed")
    for a, name in zip(ax[1:], axes):
        v = _col(t, name)[ok]
        rel = next(x for x in spec.axes if x.name == name).relative
        a.plot(v * 100 if rel else v, err * 1e3, ".", ms=1.5, alpha=0.5)
        a.set(xlabel=f"{name} [% of nominal]" if rel else axis_label(name), ylabel=r"max $|q - q_d|$ [mrad]")
    for a in ax[n:]:
        a.set_visible(False)
    return figures.save(fig, folder, "tracking_error")


def _panels(result, x: str, y: str, panel: str, metrics: list[tuple[str, str, bool]], name: str) -> list[Path]:
    """One row of heat maps per metric, one column per value of `panel`; the panels of a row share one colour
    scale and one colour bar (log where asked: a log colour scale, labelled in the metric's own unit), and rows
    of metrics in the same unit (the MSREP of two modes) share one scale too, so that they compare by colour."""
    t = result.table
    P = _col(t, panel) if panel else np.zeros(t.num_rows)  # no panel axis: one column
    values = np.unique(P)
    title = (f"{result.spec.name}: the median of {', '.join(label for _, label, _ in metrics)} per cell over "
             f"{x} x {y}" + (f", one column per {panel} ({', '.join(f'{v:g}' for v in values)})" if panel else ""))
    fig, ax = figures.figure(len(metrics), len(values), 2.6 * len(metrics), title, squeeze=False,
                             sharex=True, sharey=True, layout="constrained")  # room for the row colour bars
    unit = {m: (label.rpartition("[")[2], log) for m, label, log in metrics}  # rows of one unit: one scale
    grids = {m: [grid(t, x, y, m, P == v)[2] for v in values] for m, _, _ in metrics}
    norms = {u: shared_norm([g for m in grids if unit[m] == u for g in grids[m]], u[1]) for u in unit.values()}
    for r, (metric, label, log) in enumerate(metrics):
        norm = norms[unit[metric]]
        shared = [lab for m, lab, _ in metrics if unit[m] == unit[metric]]
        for c, v in enumerate(values):
            im = heat(ax[r, c], t, x, y, metric, P == v, log, norm)
            if panel:
                ax[r, c].set_title(f"{panel} = {v:g}" if c == 0 or figures.width() > 5 else f"{v:g}",
                                   fontsize=figures.plt.rcParams["axes.titlesize"] - (figures.width() < 5))
            ax[r, c].set_xlabel("")  # the shared axes: x once below the panels, y on the first column
            if c:
                ax[r, c].set_ylabel("")
        fig.colorbar(im, ax=list(ax[r, :]), label=label + (" (log scale)" if log else ""), fraction=0.05)
        over = f"its {len(values)} panels" if len(shared) == 1 else f"the panels of {' and '.join(shared)}"
        figures.caption_note(fig, f"Row {r + 1}: {label}, one colour scale over {over}, "
                                  f"{norm.vmin:.3g} to {norm.vmax:.3g}{' (log)' if log else ''}.")
    fig.supxlabel(axis_label(x), fontsize=figures.plt.rcParams["axes.labelsize"])
    return figures.save(fig, result.folder, name)


def plot_study(result) -> list[Path]:
    """The summary plots of a finished study into its folder."""
    kind = result.spec.kind
    axes = [a.name for a in result.spec.axes]
    if kind == "tracking" and "q_error_max" in result.table.column_names:
        return _tracking(result)
    if kind == "collision" and {"obstacle_stiffness", "encoder_counts", "threshold_factor"} <= set(axes):
        return _panels(result, "obstacle_stiffness", "encoder_counts", "threshold_factor",
                       [("detection_delay_s", "detection delay [s]", False),
                        ("contact_torque_peak_Nm", "peak contact torque [N m]", False)], "collision_map")
    if kind == "estimation" and {"encoder_counts", "torque_noise", "excitation"} <= set(axes):
        return _panels(result, "torque_noise", "encoder_counts", "excitation",
                       [("residual_msrep_percent", "RESIDUAL MSREP [%]", True),
                        ("sensor_msrep_percent", "SENSOR MSREP [%]", True)], "estimation_msrep")
    if kind == "estimation" and len(axes) in (2, 3):  # the Sect. 9.7 guideline sweeps: (y, x[, panel])
        y, x, panel = (axes + [None])[:3] if len(axes) == 3 else (axes[1], axes[0], None)
        return _panels(result, x, y, panel,
                       [("residual_msrep_percent", "RESIDUAL MSREP [%]", True),
                        ("sensor_msrep_percent", "SENSOR MSREP [%]", True)], "estimation_msrep")
    return []
