"""Chapter 7 scenarios: dynamic gravity cancellation against the gravity-free twin, and the PD regulator.

A comparison scenario returns named runs: "gravity_free" (the same model with g0 = 0 driven by u0),
"cancellation" (with gravity, u from the cancellation law) and, for the elastic SAFT, "g_only" (with
gravity, u = u0 + g(q): static compensation only). All start at rest at the downward equilibrium. The PD
regulator scenarios return a PDComparison (its runs "pd" and "gravity_free", metrics and figure).
Open-loop inputs of VSAs include the motor torques that hold the initial pre-load (parameters.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import generated

from ..controllers import GravityCancellation, PDGravityCancellation, holding_torques
from ..simulate import SimulationResult, simulate


def bang_bang(t: float, common: float, differential: float) -> tuple[float, float]:
    """+-common on [0.5, 2.5) s (moves the link), then +-differential on [4, 6) s (changes the stiffness)."""
    c = common if 0.5 <= t < 1.5 else (-common if 1.5 <= t < 2.5 else 0.0)
    d = differential if 4.0 <= t < 5.0 else (-differential if 5.0 <= t < 6.0 else 0.0)
    return c, d


def _compare(name: str, x0, u0, t_final: float = 10.0, g_only: bool = False) -> dict[str, SimulationResult]:
    f = generated.load(name)
    x0 = np.asarray(x0, dtype=float)
    runs = {
        "gravity_free": simulate(f, t_final, x0, lambda t, x: u0(t), p={"g0": 0.0}, max_step=0.05),
        "cancellation": simulate(f, t_final, x0, GravityCancellation(f, u0), max_step=0.05),
    }
    if g_only:
        runs["g_only"] = simulate(f, t_final, x0, lambda t, x: u0(t) + f.gravity_torque(x), max_step=0.05)
    return runs


def gravity_saft_elastic() -> dict[str, SimulationResult]:
    """Elastic SAFT, open loop u0 = 1e-3 sin(0.1 pi t) N m for 10 s: gravity-free, g(q) only, cancellation
    (thesis Figs. 7.2-7.3)."""
    return _compare("saft_elastic", np.zeros(4), lambda t: np.array([1e-3 * math.sin(0.1 * math.pi * t)]),
                    g_only=True)


def gravity_saft_cubic() -> dict[str, SimulationResult]:
    """Cubic SAFT, the same open-loop input, cancellation through Cardano (7.19-7.23, Fig. 7.4)."""
    return _compare("saft_cubic", np.zeros(4), lambda t: np.array([1e-3 * math.sin(0.1 * math.pi * t)]),
                    g_only=True)


def _vsa_inputs(name: str, x0, common: float, differential: float):
    f = generated.load(name)
    hold = holding_torques(f, np.asarray(x0, dtype=float))
    antagonistic = f.module.TYPOLOGY == "antagonistic"

    def u0(t):
        c, d = bang_bang(t, common, differential)
        return hold + (np.array([c + d, c - d]) if antagonistic else np.array([c, d]))

    return u0


FIG_7_5C = (0.03, 0.08)  # [A] (lost) common and differential bang-bang amplitudes of Fig. 7.5(c) [N m]


def gravity_avsa_cubic() -> dict[str, SimulationResult]:
    """Antagonistic cubic VSA, pre-load phi = +-0.8, bang-bang torques 0.03 (common) and 0.08 N m
    (differential) [A]: the link moves about 0.55 rad, the stiffness varies 1.3-3.5 N m/rad (Figs. 7.5-7.6)."""
    x0 = [0.0, -0.8, 0.8, 0.0, 0.0, 0.0]
    return _compare("avsa_cubic", x0, _vsa_inputs("avsa_cubic", x0, *FIG_7_5C))


def gravity_vsa2() -> dict[str, SimulationResult]:
    """VSA-II at its nominal pre-load, "the same open-loop torque input of Fig. 7.5(c)": the bang-bang 0.03 and
    0.08 N m of gravity_avsa_cubic [A] on top of the holding torques: about 0.30 rad of link motion, stiffness
    0.48-5.6 N m/rad, deflections up to 1.07 of the 1.2165 rad stops (Figs. 7.7-7.8)."""
    x0 = list(generated.load("vsa2").module.NOMINAL_STATE)
    return _compare("vsa2", x0, _vsa_inputs("vsa2", x0, *FIG_7_5C))


def gravity_awas() -> dict[str, SimulationResult]:
    """AwAS with lever r = 70 mm, bang-bang tau = 0.15 and tau_c = 0.08 N m [A]."""
    x0 = [0.0, 0.0, 0.03 / generated.load("awas").module.PARAMS["b"], 0.0, 0.0, 0.0]
    return _compare("awas", x0, _vsa_inputs("awas", x0, 0.15, 0.08))


@dataclass
class PDComparison:
    """Figs. 7.9-7.10: the PD regulator with exact gravity cancellation ("pd") beside the same PD on the motor of
    the gravity-free twin, g0 = 0 ("gravity_free"). The thesis: the link motion is exactly the same. Under
    (7.65-7.67) the loaded closed loop's twin state x0(x) obeys the twin's closed-loop ODE, so q = q0 exactly;
    what remains is the integration error of the two runs (each at rtol = atol = 1e-12)."""

    runs: dict[str, SimulationResult]

    def __getitem__(self, name: str) -> SimulationResult:
        return self.runs[name]

    def metrics(self) -> dict:
        pd, free = self.runs["pd"], self.runs["gravity_free"]
        e = np.abs(pd["q"] - pd.info["q_d"])
        V = pd.info["lyapunov"]
        late = np.flatnonzero(e > math.radians(1.0))
        settle = float(pd.time[late[-1] + 1]) if late.size and late[-1] + 1 < len(pd.time) else 0.0
        return {"model": pd.model, "q_error_final_rad": float(e[-1]), "settle_1deg_s": settle,
                "twin_q_difference_max_rad": float(np.abs(pd["q"] - free["q"]).max()),
                "twin_dq_difference_max_rad_s": float(np.abs(pd["dq"] - free["dq"]).max()),
                "twin_motor_difference_max_rad": float(np.abs(pd["theta"] - free["theta"]).max()),
                "twin_q_range_rad": float(np.ptp(free["q"])),
                "lyapunov_max_increase": float(np.diff(V).max()), "lyapunov_initial": float(V[0]),
                "lyapunov_final": float(V[-1]), "torque_max_Nm": float(np.abs(pd.inputs).max()),
                "torque_final_Nm": float(pd.inputs[-1, 0]), "twin_torque_final_Nm": float(free.inputs[-1, 0]),
                "wall_time_s": pd.info["wall_time_s"] + free.info["wall_time_s"]}

    def write(self, folder: Path, plots: bool, title: str) -> tuple[dict, list[Path]]:
        for name, r in self.runs.items():
            r.to_csv(folder / f"{name}.csv")
        return self.metrics(), (self.plot(folder, title) if plots else [])

    def plot(self, folder: Path, title: str) -> list[Path]:
        """Link position and velocity (a), motor position and velocity (b), torque (c) as in Figs. 7.9-7.10, with
        |q - q0| on a log scale and V."""
        from .figures import REFERENCE, MARKER, _legend, axis_label, log_error, save, stacked

        pd, free = self.runs["pd"], self.runs["gravity_free"]
        fig, axes = stacked(7, title, height=1.2)
        labels = (("pd", pd, {}, "PD with gravity cancellation"), ("gravity_free", free, REFERENCE,
                                                                   "PD without gravity ($g_0 = 0$)"))
        for a, col, what in zip(axes[:5], ("q", "dq", None, "theta", "dtheta"),
                                ("link $q$", r"link $\dot q$", None, r"motor $\theta$", r"motor $\dot\theta$")):
            if col is None:
                continue
            for _, r, kw, label in labels:
                a.plot(r.time, r[col], label=label, **kw)
            a.set_ylabel(axis_label(what, col))
        axes[0].axhline(pd.info["q_d"], label="$q_d$", **MARKER)
        _legend(axes[0], fontsize=6.5)
        log_error(axes[2], pd.time, pd["q"] - free["q"], label="$|q - q_0|$")
        axes[2].set_ylabel(axis_label("$|q - q_0|$", "q"))
        for _, r, kw, label in labels:
            axes[5].plot(r.time, r.inputs[:, 0], label=label, **kw)
        axes[5].set_ylabel(axis_label(r"$\tau$", "tau"))
        axes[6].semilogy(pd.time, pd.info["lyapunov"], label="$V$")
        axes[6].set_ylabel(axis_label("$V$", unit="J"))
        return save(fig, folder, "runs")


def _pd(K: float) -> PDComparison:
    f = generated.load("saft_elastic")
    p = {"K": K, "D_q": 0.0, "D_theta": 0.0}  # no damping: the worst case for stability (Sect. 7.7)
    q_d, k_P, k_D = math.pi / 2, 0.1, 0.08
    times = np.linspace(0.0, 60.0, 6001)
    c = PDGravityCancellation(f, q_d, k_P, k_D, p=p)
    r = simulate(f, 60.0, np.zeros(4), c, p=p, timepts=times)
    r.info["lyapunov"] = c.lyapunov(r.states)
    r.info["q_d"] = q_d
    # the same PD on the motor of the gravity-free robot (7.67 with theta0 = theta, since g0 = 0): tau0
    free = simulate(f, 60.0, np.zeros(4), lambda t, x: np.array([k_P * (q_d - x[1]) - k_D * x[3]]),
                    p={**p, "g0": 0.0}, timepts=times)
    return PDComparison({"pd": r, "gravity_free": free})


def pd_regulator_K01() -> PDComparison:
    """PD regulator with exact gravity cancellation (7.65-7.67) to q_d = pi/2, K = 0.1 < m g0 d, k_P = 0.1,
    k_D = 0.08, no damping, beside the same PD on the gravity-free robot (g0 = 0): q = q0 (Fig. 7.9)."""
    return _pd(0.1)


def pd_regulator_K05() -> PDComparison:
    """The same with the stiffer joint, K = 0.5 N m/rad (Fig. 7.10)."""
    return _pd(0.5)
