"""Helpers shared by the notebooks: LaTeX display of derived expressions (dots and Greek letters, long ones in
pieces), visible checks, backend agreement, and plots in the figure style of the scenarios."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import sympy as sp
from IPython.display import Markdown, Math, display

from runtime.scenarios.figures import REFERENCE, latex, log_error, stacked, use_style

use_style()  # one figure style for the scenarios and the notebooks


def symbol_names(expr) -> dict:
    """sympy's symbol_names for the project's names: dq -> \\dot{q}, dtheta1 -> \\dot{\\theta}_{1},
    theta_c -> \\theta_{c}, tau_e1 -> \\tau_{e,1}, sigma -> \\sigma (the labels of the figure layer)."""
    out = {}
    for s in getattr(expr, "free_symbols", set()):
        label = latex(s.name)
        if label.startswith("$") and label.endswith("$"):
            out[s] = label[1:-1]
    return out


def tex(expr) -> str:
    return sp.latex(expr, symbol_names=symbol_names(expr))


def show(label: str, expr, max_chars: int = 10000) -> None:
    """Display `label = expr` as LaTeX, with dotted and Greek symbols; an expression too long to read shows
    its size instead (show_pieces splits it)."""
    t = tex(expr)
    if len(t) <= max_chars:
        display(Math(f"{label} = {t}"))
    else:
        display(Math(rf"{label}:\ \text{{{sp.count_ops(expr)} operations before CSE, too long to display}}"))


def show_pieces(label: str, expr, max_pieces: int = 12) -> None:
    """A long expression in readable pieces: the common subexpressions w_1, w_2, ... (sympy's cse) one per line,
    then `label` in terms of them; if that is still too long, its additive terms one per line."""
    names = sp.numbered_symbols("w_")
    pieces, (reduced,) = sp.cse(expr, symbols=names, order="none")
    shown = pieces[:max_pieces]
    for w, e in shown:
        display(Math(f"{tex(w)} = {tex(e)}"))
    if len(pieces) > max_pieces:
        display(Markdown(f"... and {len(pieces) - max_pieces} more pieces"))
    terms = sp.Add.make_args(reduced[0]) if getattr(reduced, "shape", None) == (1, 1) else None
    if terms is not None and len(tex(reduced)) > 1500:
        display(Math(f"{label} = " + r" \\ ".join(tex(t) for t in terms[:max_pieces])))
    else:
        display(Math(f"{label} = {tex(reduced)}"))


def check(label: str, ok: bool, detail: str = "") -> None:
    """A visible check: prints what was checked and its result, and fails the notebook when it does not hold."""
    print(f"{'OK  ' if ok else 'FAIL'} {label}{': ' + detail if detail else ''}")
    assert ok, label


def det2(A: sp.Matrix) -> sp.Expr:
    """a11 a22 - a12 a21: sympy's general det (Bareiss) is slow on the large entries of the VSA-II."""
    return A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]


def agreement(mod, model, exprs: dict, n: int = 50, seed: int = 0) -> dict[str, tuple[float, float]]:
    """Max relative difference, over n sampled states, of the C and casadi backends to each other and of
    the C backend to the sympy expression (lambdify), for functions of x alone: {name: (c-casadi, c-sympy)}."""
    c, cas = mod.load("c"), mod.load("casadi")
    syms = list(model.state) + list(model.param_symbols)
    pv = list(c.param_vector())
    out = {}
    for name, expr in exprs.items():
        fn = sp.lambdify(syms, expr, "numpy")
        worst = [0.0, 0.0]
        for x in mod.sample_states(n, seed):
            a, b = np.ravel(getattr(c, name)(x)), np.ravel(getattr(cas, name)(x))
            s = np.ravel(np.array(fn(*x, *pv), dtype=float))
            scale = max(float(np.abs(s).max()), 1e-300)
            worst = [max(worst[0], float(np.abs(a - b).max()) / scale),
                     max(worst[1], float(np.abs(a - s).max()) / scale)]
        out[name] = tuple(worst)
    print(f"{'function':26} {'C vs casadi':>12} {'C vs sympy':>12}   (max relative difference)")
    for name, (d1, d2) in out.items():
        print(f"{name:26} {d1:12.2e} {d2:12.2e}")
    return out


def plot_tracking(r, title: str) -> None:
    """q and q_d, |q - q_d| on a log scale, sigma and sigma_d for a VSA, the motor torques: stacked panels over
    one time axis, the figure layer of the scenarios."""
    vsa = "sigma_d" in r.reference_names
    fig, axes = stacked(3 + vsa, title)
    axes[0].plot(r.time, r["y_q"], label="$q$")
    axes[0].plot(r.time, r["q_d"], label="$q_d$", **REFERENCE)
    axes[0].set_ylabel("position [rad]")
    log_error(axes[1], r.time, r["y_q"] - r["q_d"], label="$|q - q_d|$")
    axes[1].set_ylabel("error [rad]")
    if vsa:
        axes[2].plot(r.time, r["y_sigma"], label=r"$\sigma$")
        axes[2].plot(r.time, r["sigma_d"], label=r"$\sigma_d$", **REFERENCE)
        axes[2].set_ylabel("stiffness [N m/rad]")
    for j, name in enumerate(r.input_names):
        axes[-1].plot(r.time, r.inputs[:, j], label=latex(name))
    axes[-1].set_ylabel("torque [N m]")
    for ax in axes:
        ax.legend()
    fig.tight_layout()
    plt.show()


def plot_arm(r, title: str) -> None:
    """An arm run: joint positions (and references), torques, and for a collision the residual per joint."""
    n = sum(1 for s in r.state_names if s.startswith("q_"))
    panels = 3 if "residual" in r.signals else 2
    fig, axes = plt.subplots(1, panels, figsize=(4.5 * panels, 3.2))
    for i in range(n):
        axes[0].plot(r.time, r.states[:, i], label=f"q_{i + 1}")
        if f"q_d_{i + 1}" in r.reference_names:
            axes[0].plot(r.time, r[f"q_d_{i + 1}"], "--", label=f"q_d_{i + 1}")
    axes[0].set(xlabel="t [s]", ylabel="[rad]")
    for j, name in enumerate(r.input_names):
        axes[1].plot(r.time, r.inputs[:, j], label=name)
    axes[1].set(xlabel="t [s]", ylabel="[N m]")
    if panels == 3:
        for i in range(n):
            axes[2].plot(r.time, r.signals["tau_ext"][:, i], "--", label=f"tau_ext_{i + 1}")
            axes[2].plot(r.time, r.signals["residual"][:, i], label=f"r_{i + 1}")
        axes[2].set(xlabel="t [s]", ylabel="[N m]")
    for ax in axes:
        ax.legend(fontsize=8)
        ax.grid(True)
    fig.suptitle(title)
    fig.tight_layout()
    plt.show()
