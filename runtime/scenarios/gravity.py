"""Chapter 7 scenarios: dynamic gravity cancellation against the gravity-free twin, and the PD regulator.

A comparison scenario returns named runs: "gravity_free" (the same model with g0 = 0 driven by u0),
"cancellation" (with gravity, u from the cancellation law) and, for the elastic SAFT, "g_only" (with
gravity, u = u0 + g(q): static compensation only). All start at rest at the downward equilibrium.
Open-loop inputs of VSAs include the motor torques that hold the initial pre-load (parameters.md).
"""

from __future__ import annotations

import math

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


def gravity_avsa_cubic() -> dict[str, SimulationResult]:
    """Antagonistic cubic VSA, pre-load phi = +-0.8, bang-bang torques 0.03 (common) and 0.08 N m
    (differential) [A]: the link moves about 0.55 rad, the stiffness varies 1.3-3.5 N m/rad (Figs. 7.5-7.6)."""
    x0 = [0.0, -0.8, 0.8, 0.0, 0.0, 0.0]
    return _compare("avsa_cubic", x0, _vsa_inputs("avsa_cubic", x0, 0.03, 0.08))


def gravity_vsa2() -> dict[str, SimulationResult]:
    """VSA-II at its nominal pre-load, bang-bang 0.05 and 0.02 N m [A]: about 0.48 rad of link motion, stiffness
    0.8-2.5 N m/rad (Figs. 7.7-7.8)."""
    x0 = list(generated.load("vsa2").module.NOMINAL_STATE)
    return _compare("vsa2", x0, _vsa_inputs("vsa2", x0, 0.05, 0.02))


def gravity_awas() -> dict[str, SimulationResult]:
    """AwAS with lever r = 70 mm, bang-bang tau = 0.15 and tau_c = 0.08 N m [A]."""
    x0 = [0.0, 0.0, 0.03 / generated.load("awas").module.PARAMS["b"], 0.0, 0.0, 0.0]
    return _compare("awas", x0, _vsa_inputs("awas", x0, 0.15, 0.08))


def _pd(K: float) -> dict[str, SimulationResult]:
    f = generated.load("saft_elastic")
    p = {"K": K, "D_q": 0.0, "D_theta": 0.0}  # no damping: the worst case for stability (Sect. 7.7)
    c = PDGravityCancellation(f, math.pi / 2, 0.1, 0.08, p=p)
    r = simulate(f, 60.0, np.zeros(4), c, p=p, timepts=np.linspace(0.0, 60.0, 6001))
    r.info["lyapunov"] = c.lyapunov(r.states)
    r.info["q_d"] = math.pi / 2
    return {"pd": r}


def pd_regulator_K01() -> dict[str, SimulationResult]:
    """PD regulator with exact gravity cancellation (7.65-7.67) to q_d = pi/2, K = 0.1 < m g0 d, k_P = 0.1,
    k_D = 0.08, no damping (Fig. 7.9)."""
    return _pd(0.1)


def pd_regulator_K05() -> dict[str, SimulationResult]:
    """The same with the stiffer joint, K = 0.5 N m/rad (Fig. 7.10)."""
    return _pd(0.5)
