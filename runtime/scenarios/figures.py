"""The figure layer of the scenarios and the notebooks: one style for both.

Stacked panels sharing the time axis (the position and its reference, the tracking error on a log scale, the
stiffness and its reference, the motor torques, the residual with its threshold and the contact and detection
instants), LaTeX labels ($q_d$, $\\sigma$, $\\tau_1$, $\\dot\\theta$ by matplotlib's mathtext, no TeX install),
line styles that stay distinguishable in grey print, titles wrapped to fit, PNG at 200 dpi plus PDF and SVG on
request (set_formats, `python -m runtime run --format png,pdf,svg`). Every plot_* function returns the paths it
wrote, one per figure and format.
"""

from __future__ import annotations

import re
import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from cycler import cycler  # noqa: E402

from ..simulate import signal_unit  # noqa: E402
from . import FORMATS  # noqa: E402

DPI = 200
_chosen = ["png"]

# Colour-blind safe colours (Okabe-Ito), each with its own dash pattern: curves stay apart in grey print.
LINES = (cycler(color=["#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9"])
         + cycler(linestyle=["-", "--", "-.", ":", (0, (5, 1, 1, 1)), (0, (3, 1, 1, 1, 1, 1))]))
STYLE = {
    "figure.figsize": (6.4, 4.0), "font.size": 9, "axes.titlesize": 9, "axes.labelsize": 9, "legend.fontsize": 7.5,
    "xtick.labelsize": 8, "ytick.labelsize": 8, "lines.linewidth": 1.2, "axes.grid": True, "grid.alpha": 0.3,
    "axes.prop_cycle": LINES, "legend.framealpha": 0.8, "savefig.bbox": "tight", "mathtext.fontset": "cm",
    "svg.fonttype": "none",
}
REFERENCE = {"color": "k", "linestyle": (0, (4, 2)), "linewidth": 1.0}  # references and true values: black dashes
MARKER = {"color": "0.4", "linewidth": 0.8}  # thresholds and event instants


def use_style() -> None:
    """Apply the figure style to matplotlib's defaults (the notebooks call this once)."""
    plt.rcParams.update(STYLE)


use_style()


def set_formats(formats) -> tuple[str, ...]:
    """Choose the formats every later figure is written in (png, pdf, svg); returns them."""
    chosen = tuple(formats)
    bad = [f for f in chosen if f not in FORMATS]
    if bad or not chosen:
        raise ValueError(f"figure formats must be some of {', '.join(FORMATS)}, got {', '.join(map(str, chosen))}")
    _chosen[:] = chosen
    return chosen


_GREEK = {"sigma": r"\sigma", "tau": r"\tau", "theta": r"\theta", "phi": r"\phi", "alpha": r"\alpha",
          "psi": r"\psi", "eta": r"\eta", "rho": r"\rho"}


def latex(name: str) -> str:
    """A code name as a mathtext label: q_d -> $q_d$, sigma -> $\\sigma$, tau1 -> $\\tau_1$, dtheta1 ->
    $\\dot\\theta_1$, tau_e1 -> $\\tau_{e,1}$, theta_c -> $\\theta_c$, q_1 -> $q_1$, y_sigma -> $\\sigma$."""
    n = name.removeprefix("y_")
    dot = ""
    m = re.fullmatch(r"(d)?(q|theta|phi)(.*)", n)
    if m and m.group(1):
        dot, n = r"\dot", n[1:]
    m = re.fullmatch(r"([A-Za-z]+?)(\d*)((?:_[A-Za-z0-9]+)*)", n)
    if not m:
        return name
    base, digits, rest = m.groups()
    subs = []
    for part in (s for s in rest.split("_") if s):  # e1 -> e, 1
        split = re.fullmatch(r"([A-Za-z]+)(\d+)", part)
        subs += list(split.groups()) if split else [part]
    if base not in _GREEK and base not in ("q", "r", "u", "V", "a", "t") and len(base) > 1:
        return name  # not a symbol of the thesis: keep the code name
    sym = _GREEK.get(base, base)
    head = sym if not dot else rf"{dot}{{{sym}}}"
    parts = subs + ([digits] if digits else [])
    if not parts:
        return f"${head}$"
    sub = ",".join(r"\mathrm{ext}" if p == "ext" else p for p in parts)
    return f"${head}_{{{sub}}}$"


def axis_label(what: str, name: str | None = None, unit: str | None = None) -> str:
    """'what [unit]' with the unit of `name` by the naming conventions (runtime.simulate.signal_unit)."""
    unit = signal_unit(name) if unit is None and name is not None else unit
    return f"{what} [{unit}]" if unit else what


def stacked(n: int, title: str = "", height: float = 1.55) -> tuple:
    """A figure of n panels stacked over one shared time axis, the title wrapped to the figure's width."""
    fig, axes = plt.subplots(n, 1, figsize=(6.4, height * n + 0.9), sharex=True, squeeze=False)
    axes = list(axes[:, 0])
    if title:
        fig.suptitle("\n".join(textwrap.wrap(title, 95)), fontsize=8.5)
    axes[-1].set_xlabel("time $t$ [s]")
    return fig, axes


def save(fig, folder: Path, stem: str) -> list[Path]:
    """Write the figure as stem.<format> for each chosen format (PNG at 200 dpi) and close it."""
    fig.align_ylabels()
    fig.tight_layout()
    paths = []
    for fmt in _chosen:
        path = Path(folder) / f"{stem}.{fmt}"
        fig.savefig(path, dpi=DPI if fmt == "png" else None)
        paths.append(path)
    plt.close(fig)
    return paths


def log_error(ax, t, e, label: str | None = None, **kw) -> None:
    """|e| on a log scale; exact zeros (a matched start) are drawn at the floor of the axis, not dropped."""
    a = np.abs(np.asarray(e, dtype=float))
    positive = a[a > 0]
    floor = positive.min() if positive.size else 1e-16
    ax.semilogy(t, np.maximum(a, floor), label=label, **kw)


def mark_events(ax, events: dict) -> None:
    """Vertical lines at named instants (contact, detection), labelled in the legend."""
    for (label, t), ls in zip(events.items(), ("--", ":", "-.")):
        if t is not None:
            ax.axvline(t, color="0.35", linestyle=ls, linewidth=0.9, label=label)


def _legend(ax, **kw) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**kw)


# ------------------------------------------------------------------------------------- runs (ch. 6-8)


def plot_tracking(result, flex: np.ndarray, flex_names, folder: Path, title: str = "") -> list[Path]:
    """One run: q and q_d, |q - q_d| on a log scale, sigma and sigma_d (VSAs), the motor torques (tracking.*);
    the flexibility torques (flexibility.*)."""
    t, refs = result.time, result.references is not None
    vsa = "sigma" in result.output_names
    fig, axes = stacked(2 + refs + vsa, title)
    ax = iter(axes)
    a = next(ax)
    a.plot(t, result["q"], label="$q$")
    if refs:
        a.plot(t, result["q_d"], label="$q_d$", **REFERENCE)
    a.set_ylabel(axis_label("position", "q"))
    _legend(a)
    if refs:
        a = next(ax)
        log_error(a, t, result["q"] - result["q_d"], label="$|q - q_d|$")
        a.set_ylabel(axis_label("error", "q"))
        _legend(a)
    if vsa:
        a = next(ax)
        a.plot(t, result["y_sigma"], label=r"$\sigma$")
        if refs:
            a.plot(t, result["sigma_d"], label=r"$\sigma_d$", **REFERENCE)
        a.set_ylabel(axis_label("stiffness", "sigma"))
        _legend(a)
    a = next(ax)
    for j, u in enumerate(result.input_names):
        a.plot(t, result.inputs[:, j], label=latex(u))
    a.set_ylabel(axis_label("torque", "tau"))
    _legend(a, ncol=2)
    paths = save(fig, folder, "tracking")
    fig, (a,) = stacked(1, title, height=2.2)
    for i, n in enumerate(flex_names):
        a.plot(t, flex[:, i], label=latex(n))
    a.set_ylabel(axis_label("flexibility torque", "tau_e"))
    _legend(a)
    return paths + save(fig, folder, "flexibility")


def _collision(runs: dict, folder: Path, title: str) -> list[Path]:
    """Ch. 8: q (contact position marked), the residual r with +-threshold against tau_ext and the contact
    and detection instants, the stiffness (VSAs), the motor torques (collision.*)."""
    r = runs["collision"]
    t, info = r.time, r.info
    contact = info.get("contact", {})
    events = {"contact": contact.get("contact_start_s"), "detection": contact.get("detected_at_s")}
    vsa = "sigma" in r.output_names
    fig, axes = stacked(3 + vsa, title)
    a = axes[0]
    a.plot(t, r["q"], label="$q$")
    if r.references is not None:
        a.plot(t, r["q_d"], label="$q_d$", **REFERENCE)
    if "obstacle_at" in info:
        a.axhline(info["obstacle_at"], label="obstacle surface", **MARKER)
    mark_events(a, events)
    a.set_ylabel(axis_label("position", "q"))
    _legend(a, ncol=2)
    a = axes[1]
    a.plot(t, info["tau_ext"], label=r"$\tau_{\mathrm{ext}}$", **REFERENCE)
    log = info.get("controller_log", {})
    if "r" in log:
        a.plot(log["t"], log["r"], label="residual $r$")
    if "threshold" in info:
        for s in (1, -1):
            a.axhline(s * info["threshold"], **MARKER, label="threshold" if s == 1 else None)
    mark_events(a, events)
    a.set_ylabel(axis_label("torque", "tau"))
    _legend(a, ncol=2)
    k = 2
    if vsa:
        axes[k].plot(t, r["y_sigma"], label=r"$\sigma$")
        if r.references is not None:
            axes[k].plot(t, r["sigma_d"], label=r"$\sigma_d$", **REFERENCE)
        axes[k].set_ylabel(axis_label("stiffness", "sigma"))
        _legend(axes[k])
        k += 1
    for j, u in enumerate(r.input_names):
        axes[k].plot(t, r.inputs[:, j], label=latex(u))
    axes[k].set_ylabel(axis_label("motor torque", "tau"))
    _legend(axes[k], ncol=2)
    return save(fig, folder, "collision")


def plot_runs(runs: dict, folder: Path, title: str = "") -> list[Path]:
    """Several runs of one model on shared axes: a collision (see _collision); or loaded runs against their
    gravity-free twin (q, |q - q_0| on a log scale, the first motor, sigma, torques: runs.*); or a PD regulation
    (q and q_d, the torque, V on a log scale)."""
    if "collision" in runs:
        return _collision(runs, folder, title)
    first = next(iter(runs.values()))
    free = runs.get("gravity_free")
    runs = {k: v for k, v in runs.items() if k != "gravity_free"} | ({"gravity_free": free} if free else {})
    vsa = "sigma" in first.output_names  # the twin is drawn last, its dashes on top of the runs that match it
    lyap = "lyapunov" in first.info
    n = 3 + (free is not None) + vsa + lyap
    fig, axes = stacked(n, title)
    ax = iter(axes)
    styles = {"gravity_free": REFERENCE}
    names = {"gravity_free": "gravity-free twin", "cancellation": "gravity cancellation", "g_only": "$g(q)$ only",
             "pd": "PD with gravity cancellation"}
    a = next(ax)
    for name, r in runs.items():
        a.plot(r.time, r["q"], label=names.get(name, name), **styles.get(name, {}))
    if "q_d" in first.info:
        a.axhline(first.info["q_d"], label="$q_d$", **MARKER)
    a.set_ylabel(axis_label("position $q$", "q"))
    _legend(a)
    if free is not None:
        a = next(ax)
        for name, r in runs.items():
            if name != "gravity_free":
                log_error(a, r.time, r["q"] - free["q"], label=f"{names.get(name, name)}")
        a.set_ylabel(axis_label("$|q - q_0|$", "q"))
        _legend(a)
    a = next(ax)
    motor = first.state_names[1]
    for name, r in runs.items():
        a.plot(r.time, r.states[:, 1], label=names.get(name, name), **styles.get(name, {}))
    a.set_ylabel(axis_label(f"motor {latex(motor)}", motor))
    if vsa:
        a = next(ax)
        for name, r in runs.items():
            a.plot(r.time, r["y_sigma"], label=names.get(name, name), **styles.get(name, {}))
        a.set_ylabel(axis_label(r"stiffness $\sigma$", "sigma"))
    a = next(ax)
    for name, r in runs.items():
        for j, u in enumerate(r.input_names):
            kw = {k: v for k, v in styles.get(name, {}).items() if k != "color" or len(r.input_names) == 1}
            a.plot(r.time, r.inputs[:, j], label=f"{latex(u)} ({names.get(name, name)})", **kw)
    a.set_ylabel(axis_label("motor torque", "tau"))
    _legend(a, ncol=2)
    if lyap:
        a = next(ax)
        a.semilogy(first.time, first.info["lyapunov"], label="$V$")
        a.set_ylabel(axis_label("Lyapunov $V$", unit="J"))
    return save(fig, folder, "runs")


# ------------------------------------------------------------------------------------- chapter 9


def plot_estimation(run, folder: Path, title: str = "") -> list[Path]:
    """Chapter 9: the MKKF deflections against the true ones (Fig. 9.2), the stiffness per mode against the
    true one and the best constant, with the relative errors on a log scale (Figs. 9.3, 9.8), the flexibility
    torque (actual, sensor, residual, RLS fit; Fig. 9.7), the motor velocity: true, numerical derivative of the
    encoder and MKKF (Fig. 9.6)."""
    rec, t = run.record, run.record.time
    ntr = rec.flexibility.shape[1]
    phi, phi_hat = run.deflections()
    fig, axes = stacked(2, title)
    for i in range(ntr):
        name = f"phi{i + 1}" if ntr > 1 else "phi"
        axes[0].plot(t, phi_hat[:, i], label=f"MKKF {latex(name)}")
        axes[0].plot(t, phi[:, i], label=f"true {latex(name)}", **REFERENCE)
        log_error(axes[1], t, phi_hat[:, i] - phi[:, i], label=f"{latex(name)} error")
    axes[0].set_ylabel(axis_label("deflection", "phi"))
    axes[1].set_ylabel(axis_label("MKKF error", "phi"))
    _legend(axes[0], ncol=2)
    _legend(axes[1])
    paths = save(fig, folder, "deflection")
    fig, axes = stacked(2, title)
    w = t >= run.case.window
    constant = rec.stiffness[w].mean()
    for m, e in run.estimates.items():
        axes[0].plot(t, e, label=m.upper())
        log_error(axes[1], t, (e - rec.stiffness) / rec.stiffness, label=m.upper())
    axes[0].plot(t, rec.stiffness, label=r"true $\sigma$", **REFERENCE)  # on top of the estimates it matches
    axes[0].axhline(constant, label="best constant", **MARKER)
    log_error(axes[1], t, (constant - rec.stiffness) / rec.stiffness, label="best constant", **MARKER)
    axes[1].axvline(run.case.window, color="0.5", linewidth=0.6)
    lo, hi = rec.stiffness.min(), rec.stiffness.max()
    pad = max(hi - lo, 0.05 * hi) * 0.3
    axes[0].set(ylim=(lo - pad, hi + pad), ylabel=axis_label("stiffness", "sigma"))
    axes[1].set(ylabel=r"$|\hat\sigma - \sigma| / \sigma$", ylim=(1e-6, 2.0))
    _legend(axes[0], ncol=3)
    _legend(axes[1], ncol=2)
    paths += save(fig, folder, "stiffness")
    fig, (a,) = stacked(1, title, height=2.4)
    a.plot(t, rec.sensed[:, 0], color="0.75", linewidth=0.5, label="torque sensor")
    a.plot(t, run.residual[:, 0], linewidth=0.8, label="residual $r_e$")
    a.plot(t, run.fits.get("residual", next(iter(run.fits.values())))[:, 0], label="RLS fit $f(\\phi, \\hat\\alpha)$")
    a.plot(t, rec.flexibility[:, 0], label=r"true $\tau_e$", **REFERENCE)
    a.set_ylabel(axis_label("flexibility torque", "tau_e"))
    _legend(a, ncol=2)
    paths += save(fig, folder, "flexibility")
    j = 1  # the (first) motor
    nq = rec.states.shape[1] // 2
    fig, (a,) = stacked(1, title, height=2.4)
    a.plot(t, run.numerical_velocity()[:, j], color="0.7", linewidth=0.5, label="numerical derivative")
    a.plot(t, run.velocity[:, j], label="MKKF")
    a.plot(t, rec.states[:, nq + j], label="true", **REFERENCE)
    a.set_ylabel(axis_label(f"motor velocity {latex('d' + run.positions_names[j])}", "dtheta"))
    _legend(a, ncol=3)
    return paths + save(fig, folder, "velocity")


def plot_factor(t, factor, folder: Path, title: str = "") -> list[Path]:
    """Fig. 9.9: the stability factor a(k) of (9.28) over time, semilogarithmic."""
    fig, (a,) = stacked(1, title, height=2.4)
    for i in range(factor.shape[1]):
        a.semilogy(t, factor[:, i], label="$a(k)$" if factor.shape[1] == 1 else f"$a_{i + 1}(k)$")
    a.set_ylabel("stability factor $a(k)$")
    _legend(a)
    return save(fig, folder, "factor")


def plot_closed_loop(run, folder: Path, title: str = "") -> list[Path]:
    """Sect. 9.9: q and q_d, |q - q_d| (log), sigma_d / sigma / estimate, the estimation error (log), torques."""
    r, t, on = run.result, run.result.time, run.fbl_on
    fig, axes = stacked(5, title)
    axes[0].plot(t, r["q"], label="$q$")
    axes[0].plot(t, run.q_d, label="$q_d$", **REFERENCE)
    axes[0].set_ylabel(axis_label("position", "q"))
    log_error(axes[1], t[on], (r["q"] - run.q_d)[on], label="$|q - q_d|$")
    axes[1].set_ylabel(axis_label("error", "q"))
    axes[2].plot(t, r["y_sigma"], label=r"$\sigma$")
    axes[2].plot(t, run.sigma_hat, label=r"$\hat\sigma$")
    axes[2].plot(t, run.sigma_d, label=r"$\sigma_d$", **REFERENCE)
    axes[2].set(ylabel=axis_label("stiffness", "sigma"), ylim=(0, 1.5 * run.sigma_d.max()))
    sigma = r["y_sigma"]
    log_error(axes[3], t[on], ((run.sigma_hat - sigma) / sigma)[on], label=r"$|\hat\sigma-\sigma|/\sigma$")
    log_error(axes[3], t[on], ((sigma - run.sigma_d) / run.sigma_d)[on], label=r"$|\sigma-\sigma_d|/\sigma_d$")
    axes[3].set_ylabel("relative error")
    for j, u in enumerate(r.input_names):
        axes[4].plot(t, r.inputs[:, j], label=latex(u))
    axes[4].set_ylabel(axis_label("torque", "tau"))
    for a in axes:
        _legend(a, ncol=3)
    return save(fig, folder, "closed_loop")


def plot_sweep(run, folder: Path, title: str = "") -> list[Path]:
    """MSREP against the swept setting per mode, with the best constant (Figs. 9.11-9.12), and the RESIDUAL
    stiffness traces against the true one (Fig. 9.10)."""
    labels = [str(k) for k in run.rows]
    modes = list(next(iter(run.rows.values())))
    fig, (a,) = stacked(1, title, height=2.6)
    for m in modes:
        kw = MARKER if m == "constant" else {}
        a.semilogy(labels, [run.rows[k][m] for k in run.rows], marker="o", label=m.upper() if m != "constant"
                   else "best constant", **kw)
    a.set(xlabel="setting", ylabel="MSREP (9.33) [%]")
    _legend(a)
    paths = save(fig, folder, "msrep")
    fig, (a,) = stacked(1, title, height=2.6)
    a.plot(run.time, run.actual, label=r"true $\sigma$", **REFERENCE)
    for k, trace in run.traces.items():
        a.plot(run.time, trace, linewidth=0.9, label=str(k))
    lo, hi = run.actual.min(), run.actual.max()
    pad = max(hi - lo, 0.05 * hi)
    a.set(ylabel=axis_label(r"RESIDUAL $\hat\sigma$", "sigma"), ylim=(lo - pad, hi + pad))
    _legend(a, ncol=3)
    paths += save(fig, folder, "stiffness")
    if getattr(run, "factor", None) is not None:
        paths += plot_factor(run.time, run.factor, folder, title)
    return paths


# ------------------------------------------------------------------------------ thesis figures (6.1, 7.1)


def plot_det_A(report, folder: Path, title: str = "") -> list[Path]:
    """Fig. 6.1: det A over the deflections (theta1 - q, theta2 - q): a map, and cuts along theta2 - q for
    a few theta1 - q (the side view); zero on the diagonal theta1 = theta2."""
    d1, d2, det = report.d1, report.d2, report.det
    fig, (a, b) = plt.subplots(1, 2, figsize=(6.4, 2.9))
    if title:
        fig.suptitle("\n".join(textwrap.wrap(title, 95)), fontsize=8.5)
    lim = np.abs(det).max()
    norm = matplotlib.colors.SymLogNorm(linthresh=1e-3 * lim, vmin=-lim, vmax=lim)  # the map spans decades
    im = a.pcolormesh(d1, d2, det.T, cmap="RdBu_r", norm=norm, shading="auto")
    a.plot(d1, d1, color="k", linestyle=":", linewidth=0.8, label=r"$\theta_1 = \theta_2$")
    a.set(xlabel=r"$\theta_1 - q$ [rad]", ylabel=r"$\theta_2 - q$ [rad]", aspect="equal")
    a.legend(loc="lower right")
    fig.colorbar(im, ax=a, label=r"$\det A$")
    for i in np.linspace(0, len(d1) - 1, 5).astype(int)[1:-1]:
        b.plot(d2, det[i], label=rf"$\theta_1 - q = {d1[i]:.2f}$")
    b.set_yscale("symlog", linthresh=1e-3 * lim)
    b.set(xlabel=r"$\theta_2 - q$ [rad]", ylabel=r"$\det A$ (side view)")
    b.legend()
    return save(fig, folder, "det_A")


def plot_trig_equation(report, folder: Path, title: str = "") -> list[Path]:
    """Fig. 7.1: the left-hand side of (7.36) over alpha, the level a1/(K R), and the roots of the closed form."""
    fig, (a,) = stacked(1, title, height=2.6)
    a.plot(report.alpha, report.lhs, label=r"$\cos\alpha + \sin\alpha + \frac{\sigma_t - 2K}{3K}"
           r"(\cos^3\alpha + \sin^3\alpha)$")
    a.axhline(report.level, label=r"$a_1 / (K R)$", **REFERENCE)
    a.plot(report.roots, np.full(len(report.roots), report.level), "o", color="k", label="closed-form roots")
    a.set(xlabel=r"$\alpha$ [rad]", ylabel="(7.36)")
    _legend(a)
    return save(fig, folder, "trig_equation")


def plot_arm(runs: dict, folder: Path, title: str = "") -> list[Path]:
    """Arm runs (runtime.scenarios.arms): joint positions (against q_d, or the gravity-free twin), their errors
    on a log scale, motor torques, joint stiffness for VSA joints, V of the PD regulator (arm.*); the residual
    against tau_ext per joint with the threshold (residual.*)."""
    first = next(iter(runs.values()))
    n = sum(1 for s in first.state_names if s.startswith("q_"))
    twin = runs.get("gravity_free")
    errors = {k: r.signals["error"] for k, r in runs.items() if "error" in r.signals}
    if twin is not None:
        errors = {k: r.states[:, :n] - twin.states[:, :n] for k, r in runs.items() if k != "gravity_free"}
    vsa = len(first.output_names) > n
    lyap = "V" in first.signals
    fig, axes = stacked(2 + bool(errors) + vsa + lyap, title)
    ax = iter(axes)
    a = next(ax)
    for name, r in runs.items():
        kw = REFERENCE if name == "gravity_free" else {}
        for i in range(n):
            a.plot(r.time, r.states[:, i], label=f"$q_{i + 1}$ ({name})", **kw)
        for i in range(n):
            if f"q_d_{i + 1}" in r.reference_names:
                a.plot(r.time, r[f"q_d_{i + 1}"], label=f"$q_{{d,{i + 1}}}$", color="k", linestyle=":")
    a.set_ylabel(axis_label("joint position", "q"))
    _legend(a, ncol=2)
    if errors:
        a = next(ax)
        for name, e in errors.items():
            for i in range(n):
                log_error(a, first.time, e[:, i], label=f"joint {i + 1} ({name})")
        a.set_ylabel(axis_label("$|q - q_d|$" if twin is None else "$|q - q_0|$", "q"))
        _legend(a, ncol=2)
    a = next(ax)
    for name, r in runs.items():
        for j, u in enumerate(r.input_names):
            a.plot(r.time, r.inputs[:, j], linewidth=0.9, label=f"{latex(u)} ({name})")
    a.set_ylabel(axis_label("motor torque", "tau"))
    _legend(a, ncol=3, fontsize=6)
    if vsa:
        a = next(ax)
        for name, r in runs.items():
            for j in range(n, len(r.output_names)):
                a.plot(r.time, r.outputs[:, j], label=f"{latex(r.output_names[j])} ({name})")
        a.set_ylabel(axis_label("joint stiffness", "sigma"))
        _legend(a, ncol=2)
    if lyap:
        a = next(ax)
        for name, r in runs.items():
            a.semilogy(r.time, r.signals["V"], label=name)
        a.set_ylabel(axis_label("Lyapunov $V$", unit="J"))
        _legend(a)
    paths = save(fig, folder, "arm")
    if "residual" in first.signals:
        fig, axes = stacked(n, title)
        for i, a in enumerate(axes):
            a.plot(first.time, first.signals["tau_ext"][:, i], label=r"$\tau_{\mathrm{ext}}$", **REFERENCE)
            a.plot(first.time, first.signals["residual"][:, i], label="residual $r$")
            if "threshold" in first.info:
                for s in (1, -1):
                    a.axhline(s * first.info["threshold"], **MARKER, label="threshold" if s == 1 else None)
            mark_events(a, {"contact": first.info.get("t_contact"), "detection": first.info.get("t_detect")})
            a.set_ylabel(axis_label(f"joint {i + 1}", "tau"))
            _legend(a, ncol=2)
        paths += save(fig, folder, "residual")
    return paths
