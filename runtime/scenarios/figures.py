"""The figure layer of the scenarios, the studies and the notebooks: one style for all.

Stacked panels sharing the time axis (the position and its reference, the tracking error on a log scale, the
stiffness and its reference, the motor torques, the residual with its threshold and the contact and detection
instants, with a zoom inset where they overlap), LaTeX labels ($q_d$, $\\sigma$, $\\tau_1$, $\\dot\\theta$ by
matplotlib's mathtext, no TeX install), line styles that stay distinguishable in grey print. Made for a journal's
submission system: one-column (3.5 in) or two-column (7.16 in, IEEE) width (set_size, `--size one|two`), the page
exactly that wide; TrueType fonts embedded in PDF and PS (fonttype 42, no Type 3); SVG text as paths; a short
title in the figure and the long description with the list of panels in the caption file <figure>.txt beside
it. PNG at 200 dpi plus PDF and SVG on request (set_formats, `python -m runtime run --format png,pdf,svg`).
Every plot_* function returns the paths it wrote: one per figure and format, and each figure's caption.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib import patches, ticker  # noqa: E402
import numpy as np  # noqa: E402
from cycler import cycler  # noqa: E402

from ..simulate import signal_unit  # noqa: E402
from . import FORMATS  # noqa: E402

# fontTools, subsetting the TrueType fonts (fonttype 42), warns of the 1970 dates in the Computer Modern fonts
logging.getLogger("fontTools.ttLib.tables._h_e_a_d").setLevel(logging.ERROR)

DPI = 200
_chosen = ["png"]
# Figure widths [in]: IEEE's column (3.5 in) and text width (7.16 in), the widths most robotics journals ask for.
SIZES = {"one": 3.5, "two": 7.16}
_size = ["two"]  # the default: the stacked panels with their legends stay legible at the text width
# Fonts per width [pt]: 8 pt at the printed size (one column), 9 pt over two columns; legends a step smaller.
FONTS = {"one": {"font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8, "legend.fontsize": 6.5,
                 "xtick.labelsize": 7, "ytick.labelsize": 7, "lines.linewidth": 1.0},
         "two": {"font.size": 9, "axes.titlesize": 9, "axes.labelsize": 9, "legend.fontsize": 7.5,
                 "xtick.labelsize": 8, "ytick.labelsize": 8, "lines.linewidth": 1.2}}
TITLE_CHARS = {"one": 62, "two": 95}  # a short title fits one line at its width
PANEL_HEIGHT = {"one": 0.8, "two": 1.0}  # the scale of the panel heights at each width

# Colour-blind safe colours (Okabe-Ito), each with its own dash pattern: curves stay apart in grey print.
LINES = (cycler(color=["#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9"])
         + cycler(linestyle=["-", "--", "-.", ":", (0, (5, 1, 1, 1)), (0, (3, 1, 1, 1, 1, 1))]))
STYLE = {
    "figure.figsize": (SIZES["two"], 4.0), **FONTS["two"], "axes.grid": True, "grid.alpha": 0.3,
    "axes.prop_cycle": LINES, "legend.framealpha": 0.8, "mathtext.fontset": "cm",
    # the page is the chosen width exactly (no tight box that trims it); the layout is tight_layout's
    "savefig.bbox": "standard",
    # TrueType (Type 42) fonts embedded in PDF and PS/EPS: Type 3 (matplotlib's default) is refused by IEEE PDF
    # eXpress and most submission systems
    "pdf.fonttype": 42, "ps.fonttype": 42,
    # SVG text as paths: the figure looks the same where DejaVu Sans and the Computer Modern fonts of the mathtext
    # labels are not installed (a publisher's converter, a reviewer's browser); the PDF keeps selectable text
    "svg.fonttype": "path", "svg.hashsalt": "compliant-codegen",  # and its element ids the same from run to run
}
REFERENCE = {"color": "k", "linestyle": (0, (4, 2)), "linewidth": 1.0}  # references and true values: black dashes
MARKER = {"color": "0.4", "linewidth": 0.8}  # thresholds and event instants


def use_style() -> None:
    """Apply the figure style to matplotlib's defaults (the notebooks call this once)."""
    plt.rcParams.update(STYLE)
    plt.rcParams.update(FONTS[_size[0]])


use_style()


def set_formats(formats) -> tuple[str, ...]:
    """Choose the formats every later figure is written in (png, pdf, svg); returns them."""
    chosen = tuple(formats)
    bad = [f for f in chosen if f not in FORMATS]
    if bad or not chosen:
        raise ValueError(f"figure formats must be some of {', '.join(FORMATS)}, got {', '.join(map(str, chosen))}")
    _chosen[:] = chosen
    return chosen


def set_size(size: str) -> float:
    """Choose the width of every later figure: 'one' (one column, 3.5 in) or 'two' (two columns, 7.16 in), with
    its fonts; returns the width in inches."""
    if size not in SIZES:
        raise ValueError(f"figure size must be one of {', '.join(SIZES)} (one column {SIZES['one']} in, two columns "
                         f"{SIZES['two']} in), got {size!r}")
    _size[0] = size
    plt.rcParams.update(FONTS[size])
    return SIZES[size]


def width() -> float:
    """The width of the figures [in] (set_size)."""
    return SIZES[_size[0]]


def _cut(text: str, sep: str, room: int) -> str:
    """text cut at its last `sep` outside parentheses and brackets that leaves at most `room` characters."""
    depth, best = 0, None
    for k, ch in enumerate(text):
        depth += (ch in "([") - (ch in ")]")
        if depth == 0 and text.startswith(sep, k) and k <= room:
            best = k
    return text[:best] if best else text


def short_title(text: str, limit: int | None = None) -> str:
    """The head of a long description as a one-line title: its first sentence (up to ';' too), without the
    [A] tags, shortened at a comma (else a word) outside parentheses to `limit` characters (the chosen width's),
    the thesis figures it cites (Fig./Figs./Table/Sect. in parentheses) moved to the end."""
    limit = limit or TITLE_CHARS[_size[0]]
    text = " ".join(text.split())
    cite = r"\((?:thesis )?((?:Figs?|Tables?|Sect)\.[^()]*)\)"
    refs = re.findall(cite, text)
    body = re.sub(r"\s*" + cite, "", text)
    body = re.sub(r"\s*\[A(?::[^\]]*)?\]", "", body)  # what is assumed is the caption's to say
    body = re.split(r"(?<!Sect)(?<!Figs)(?<!Fig)(?<!e\.g)\.(?:\s|$)|;\s", body, maxsplit=1)[0].strip()
    head, _, rest = body.partition(": ")
    if len(head) < 25 and rest:  # "VSA-II: det A of ..." says more than "VSA-II"
        head = f"{head}: {rest}"
    tail = f" ({'; '.join(refs)})" if refs else ""
    room = max(limit - len(tail), 20)
    if len(head) > room:
        head = _cut(head, ", ", room)
    if len(head) > room:
        head = _cut(head, " ", room - 4) + " ..."
    return head.rstrip(" ,") + tail


def titled(fig, title: str):
    """Give the figure the short title of `title` and keep `title` whole for its caption file (save)."""
    fig._caption = " ".join(title.split())
    if title:
        fig.suptitle(short_title(title), fontsize=plt.rcParams["axes.titlesize"])
    return fig


def caption_note(fig, note: str) -> None:
    """A sentence added to the figure's caption file (an inset, a colour scale)."""
    fig._caption_notes = [*getattr(fig, "_caption_notes", []), note]


def caption(fig) -> str:
    """The caption of a figure: its long description, its panels by their axis labels, the notes."""
    panels = [a for a in fig.axes if a.get_label() != "<colorbar>" and a.get_visible()]
    labels = []
    for a in panels:
        name = a.get_ylabel() or a.get_title()
        if a.get_title() and a.get_title() != name:
            name = f"{a.get_title()}: {name}"
        labels.append(" ".join(name.split()) or "(unlabelled)")
    rows = {round(a.get_position().y0, 3) for a in panels}
    order = "top to bottom" if len(rows) == len(panels) else "left to right, top to bottom"
    text = getattr(fig, "_caption", "") or ""
    parts = [text] if text else []
    if labels:
        parts.append(f"Panels ({order}): " + "; ".join(f"({chr(97 + i)}) {n}" for i, n in enumerate(labels)) + ".")
    parts += getattr(fig, "_caption_notes", [])
    return "\n\n".join(parts) + "\n"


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


def figure(nrows: int = 1, ncols: int = 1, height: float = 2.9, title: str = "", **kw) -> tuple:
    """plt.subplots at the chosen width, `height` [in] as at two columns (scaled with the width's panel scale),
    with the short title of `title` (its whole text for the caption)."""
    fig, axes = plt.subplots(nrows, ncols, figsize=(width(), height * PANEL_HEIGHT[_size[0]] + 0.3), **kw)
    return titled(fig, title), axes


def stacked(n: int, title: str = "", height: float = 1.55) -> tuple:
    """A figure of n panels stacked over one shared time axis, the short title of `title` on one line."""
    fig, axes = plt.subplots(n, 1, figsize=(width(), height * PANEL_HEIGHT[_size[0]] * n + 0.7), sharex=True,
                             squeeze=False)
    axes = list(axes[:, 0])
    titled(fig, title)
    axes[-1].set_xlabel("time $t$ [s]")
    return fig, axes


def save(fig, folder: Path, stem: str) -> list[Path]:
    """Write the figure as stem.<format> for each chosen format (PNG at 200 dpi; no dates in PDF and SVG, so
    the files are reproducible) and its caption as stem.txt, and close it; the figure paths, then the caption's."""
    fig.align_ylabels()
    if fig.get_layout_engine() is None:  # a figure made with layout="constrained" keeps its own
        fig.tight_layout()
    paths = []
    for fmt in _chosen:
        path = Path(folder) / f"{stem}.{fmt}"
        meta = {"pdf": {"CreationDate": None}, "svg": {"Date": None}}.get(fmt)
        fig.savefig(path, dpi=DPI if fmt == "png" else None, metadata=meta)
        paths.append(path)
    text = Path(folder) / f"{stem}.txt"
    text.write_text(caption(fig))
    plt.close(fig)
    return paths + [text]


def log_error(ax, t, e, label: str | None = None, **kw) -> None:
    """|e| on a log scale; exact zeros (a matched start) are drawn at the floor of the axis, not dropped."""
    a = np.abs(np.asarray(e, dtype=float))
    positive = a[a > 0]
    floor = positive.min() if positive.size else 1e-16
    ax.semilogy(t, np.maximum(a, floor), label=label, **kw)


def mark_events(ax, events: dict, legend: bool = True) -> None:
    """Vertical lines at named instants (contact, detection), labelled in the legend (unless another panel's
    legend names them already)."""
    for (label, t), ls in zip(events.items(), ("--", ":", "-.")):
        if t is not None:
            ax.axvline(t, color="0.35", linestyle=ls, linewidth=0.9, label=label if legend else None)


ZOOM_BELOW = 0.02  # events closer than this fraction of the time axis overlap in print: they get a zoom inset


def zoom_events(ax, events: dict, pad: float = 2e-3, size=(0.3, 0.55)):
    """A zoom inset on `ax` around named instants that overlap at print size (contact and detection 1-3 ms
    apart on a 5-10 s axis): the lines of `ax` redrawn over [first - pad', last + pad'], pad' = max(pad, the
    separation), in the corner where the panel's curves leave most room; the zoomed box marked on `ax`. Call it
    after the curves and before the legend (which then avoids the inset). Returns the inset, or None where the
    instants are apart (or fewer than two)."""
    ts = sorted(t for t in events.values() if t is not None)
    lo, hi = ax.get_xlim()
    if len(ts) < 2 or ts[-1] - ts[0] > ZOOM_BELOW * (hi - lo):
        return None
    margin = max(pad, ts[-1] - ts[0])
    x0, x1 = ts[0] - margin, ts[-1] + margin
    lines = list(ax.get_lines())
    # the corner with the fewest data points under it (axes fractions), away from the events
    xy = np.vstack([ax.transAxes.inverted().transform(ax.transData.transform(np.column_stack(ln.get_data())))
                    for ln in lines if ln.get_transform() == ax.transData] or [np.zeros((0, 2))])
    w, h = size
    corners = [(x, y) for x in (0.03, 0.88 - w) for y in (0.1, 0.94 - h)]
    ev = (np.mean(ts) - lo) / (hi - lo)

    def crowd(c):
        inside = ((xy[:, 0] > c[0]) & (xy[:, 0] < c[0] + w) & (xy[:, 1] > c[1]) & (xy[:, 1] < c[1] + h)).mean()
        return inside + (c[0] - 0.05 < ev < c[0] + w + 0.05)  # never over the instants themselves

    cx, cy = min(corners, key=crowd) if len(xy) else corners[-1]
    inset = ax.inset_axes([cx, cy, w, h])
    if cx < 0.5:
        inset.yaxis.tick_right()  # its labels inside the panel, not over the panel's own
    ys = []
    for ln in lines:
        style = dict(color=ln.get_color(), linestyle=ln.get_linestyle(), linewidth=ln.get_linewidth(),
                     marker=ln.get_marker(), markersize=ln.get_markersize())
        x, y = (np.asarray(v, dtype=float) for v in ln.get_data())
        if ln.get_transform() == ax.get_xaxis_transform():  # axvline: an instant
            inset.axvline(x[0], **style)
        elif ln.get_transform() == ax.get_yaxis_transform():  # axhline: a level (threshold, surface)
            inset.axhline(y[0], **style)
            ys.append(y[0])
        else:
            keep = (x >= x0) & (x <= x1)
            keep |= np.roll(keep, 1) | np.roll(keep, -1)  # the samples either side, so a step stays drawn
            inset.plot(x[keep], y[keep], **style)
            ys += list(y[keep & (x >= x0) & (x <= x1)])
    ys = np.asarray([v for v in ys if np.isfinite(v)])
    inset.set_yscale(ax.get_yscale())
    inset.set_xlim(x0, x1)
    if ys.size and ax.get_yscale() == "linear":
        span = max(np.ptp(ys), 1e-12)
        inset.set_ylim(ys.min() - 0.08 * span, ys.max() + 0.08 * span)
    inset.tick_params(labelsize=plt.rcParams["xtick.labelsize"] - 1.5, pad=1)
    inset.xaxis.set_major_locator(ticker.MaxNLocator(2))
    inset.yaxis.set_major_locator(ticker.MaxNLocator(3, prune="lower"))  # clear of the x labels
    inset.xaxis.set_major_formatter(ticker.FuncFormatter(lambda v, _: f"{v:.3f}"))
    inset.patch.set_alpha(0.95)
    ax.indicate_inset_zoom(inset, edgecolor="0.3")
    # an invisible patch over the inset and its tick labels (right of it, or left; below it), so that a legend
    # placed "best" afterwards avoids them
    lx = 0.12 * SIZES["one"] / width()  # the labels' width as a fraction of the panel, about 0.4 in
    ly = 0.15
    ax.add_patch(patches.Rectangle((cx - (0 if cx < 0.5 else lx), cy - ly), w + lx, h + ly, transform=ax.transAxes,
                                   fill=False, visible=False))
    names = " and ".join(k for k, t in events.items() if t is not None)
    caption_note(ax.figure, f"Inset: zoom on t = {x0:.4f}-{x1:.4f} s, where the {names} instants "
                            f"({(ts[-1] - ts[0]) * 1e3:.1f} ms apart) overlap at print size.")
    return inset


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
    mark_events(a, events, legend=False)  # named in the panel above
    zoom_events(a, events)
    a.set_ylabel(axis_label("torque", "tau"))
    _legend(a, ncol=3 if width() > 5 else 1)  # one column: a narrow legend finds room beside the inset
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
    gravity-free twin (q, |q - q_0| on a log scale, the first motor, sigma, torques: runs.*). The PD regulator
    comparison draws itself (gravity.PDComparison.plot)."""
    if "collision" in runs:
        return _collision(runs, folder, title)
    first = next(iter(runs.values()))
    free = runs.get("gravity_free")
    runs = {k: v for k, v in runs.items() if k != "gravity_free"} | ({"gravity_free": free} if free else {})
    vsa = "sigma" in first.output_names  # the twin is drawn last, its dashes on top of the runs that match it
    n = 3 + (free is not None) + vsa
    fig, axes = stacked(n, title)
    ax = iter(axes)
    styles = {"gravity_free": REFERENCE}
    names = {"gravity_free": "gravity-free twin", "cancellation": "gravity cancellation", "g_only": "$g(q)$ only"}
    a = next(ax)
    for name, r in runs.items():
        a.plot(r.time, r["q"], label=names.get(name, name), **styles.get(name, {}))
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
    axes[1].set(ylabel=r"$|\hat\sigma - \sigma| / \sigma$ [-]", ylim=(1e-6, 2.0))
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
    a.set_ylabel("stability factor $a(k)$ [-]")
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
    axes[3].set_ylabel("relative error [-]")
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
    counts = all(isinstance(k, (int, np.integer)) for k in run.rows)  # Figs. 9.11-9.12; else Fig. 9.10's factors
    a.set(xlabel="encoder resolution [counts/rev]" if counts else "stability factor $a$ [-]",
          ylabel="MSREP (9.33) [%]")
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
    one = _size[0] == "one"  # one column: the map over its side view
    fig, (a, b) = figure(2 if one else 1, 1 if one else 2, 5.4 if one else 2.9, title)
    lim = np.abs(det).max()
    norm = matplotlib.colors.SymLogNorm(linthresh=1e-3 * lim, vmin=-lim, vmax=lim)  # the map spans decades
    im = a.pcolormesh(d1, d2, det.T, cmap="RdBu_r", norm=norm, shading="auto")
    a.plot(d1, d1, color="k", linestyle=":", linewidth=0.8, label=r"$\theta_1 = \theta_2$")
    a.set(xlabel=r"$\theta_1 - q$ [rad]", ylabel=r"$\theta_2 - q$ [rad]", aspect="equal")
    a.legend(loc="lower right")
    fig.colorbar(im, ax=a, label=r"$\det A$ [SI]")
    for i in np.linspace(0, len(d1) - 1, 5).astype(int)[1:-1]:
        b.plot(d2, det[i], label=rf"$\theta_1 - q = {d1[i]:.2f}$")
    b.set_yscale("symlog", linthresh=1e-3 * lim)
    b.set(xlabel=r"$\theta_2 - q$ [rad]", ylabel=r"$\det A$ [SI] (side view)")
    b.legend()
    return save(fig, folder, "det_A")


def plot_trig_equation(report, folder: Path, title: str = "") -> list[Path]:
    """Fig. 7.1: the left-hand side of (7.36) over alpha, the level a1/(K R), and the roots of the closed form."""
    fig, (a,) = stacked(1, title, height=2.6)
    a.plot(report.alpha, report.lhs, label=r"$\cos\alpha + \sin\alpha + \frac{\sigma_t - 2K}{3K}"
           r"(\cos^3\alpha + \sin^3\alpha)$")
    a.axhline(report.level, label=r"$a_1 / (K R)$", **REFERENCE)
    a.plot(report.roots, np.full(len(report.roots), report.level), "o", color="k", label="closed-form roots")
    a.set(xlabel=r"$\alpha$ [rad]", ylabel="(7.36) [-]")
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
        hit = int(np.abs(first.signals["tau_ext"]).max(axis=0).argmax())  # the joint the contact loads most
        for i, a in enumerate(axes):
            a.plot(first.time, first.signals["tau_ext"][:, i], label=r"$\tau_{\mathrm{ext}}$", **REFERENCE)
            a.plot(first.time, first.signals["residual"][:, i], label="residual $r$")
            if "threshold" in first.info:
                for s in (1, -1):
                    a.axhline(s * first.info["threshold"], **MARKER, label="threshold" if s == 1 else None)
            events = {"contact": first.info.get("t_contact"), "detection": first.info.get("t_detect")}
            mark_events(a, events, legend=i == 0)  # the curves and instants named once, in the first panel
            if i == hit:
                zoom_events(a, events)
            a.set_ylabel(axis_label(f"joint {i + 1}", "tau"))
            if i == 0:
                _legend(a, ncol=2 if width() > 5 or i != hit else 1)
        paths += save(fig, folder, "residual")
    return paths
