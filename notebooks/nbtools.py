"""Helpers shared by the notebooks: LaTeX display of derived expressions, backend agreement, plots."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import sympy as sp
from IPython.display import Math, display


def show(label: str, expr, max_chars: int = 10000) -> None:
    """Display `label = expr` as LaTeX; an expression too long to read shows its size instead."""
    tex = sp.latex(expr)
    if len(tex) <= max_chars:
        display(Math(f"{label} = {tex}"))
    else:
        display(Math(rf"{label}:\ \text{{{sp.count_ops(expr)} operations before CSE, too long to display}}"))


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
    """Position (and stiffness, for a VSA) against the reference, and the motor torques."""
    vsa = "sigma_d" in r.reference_names
    fig, axes = plt.subplots(1, 3 if vsa else 2, figsize=(13 if vsa else 9, 3.2))
    axes[0].plot(r.time, r["y_q"], label="q")
    axes[0].plot(r.time, r["q_d"], "--", label="q_d")
    axes[0].set(xlabel="t [s]", ylabel="[rad]")
    if vsa:
        axes[1].plot(r.time, r["y_sigma"], label="sigma")
        axes[1].plot(r.time, r["sigma_d"], "--", label="sigma_d")
        axes[1].set(xlabel="t [s]", ylabel="[N m/rad]")
    for j, name in enumerate(r.input_names):
        axes[-1].plot(r.time, r.inputs[:, j], label=name)
    axes[-1].set(xlabel="t [s]", ylabel="[N m]")
    for ax in axes:
        ax.legend()
        ax.grid(True)
    fig.suptitle(title)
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
