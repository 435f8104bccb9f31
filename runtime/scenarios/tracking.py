"""The feedback-linearization scenarios of Sect. 6.6: VSA-II, AwAS and the cubic SAFT."""

from __future__ import annotations

import math

import generated

from ..controllers import matched_state, thesis_tracking
from ..simulate import SimulationResult, simulate

DEG = math.pi / 180.0


def vsa2_fbl_matched() -> SimulationResult:
    """VSA-II, feedback linearization, initial state matched to the reference (thesis Fig. 6.2)."""
    f = generated.load("vsa2")
    c = thesis_tracking(f)
    return simulate(f, 5.0, matched_state(c), c, mode="continuous")


def vsa2_fbl_unmatched() -> SimulationResult:
    """VSA-II, +10 deg and +0.05 N m/rad initial errors, poles (-1,-1,-10,-10) and (-10,-10) (Fig. 6.3)."""
    f = generated.load("vsa2")
    c = thesis_tracking(f)
    x0 = matched_state(c, offset=[10 * DEG, 0, 0, 0, 0.05, 0])
    return simulate(f, 5.0, x0, c, mode="continuous")


def vsa2_fbl_sampled() -> SimulationResult:
    """VSA-II, matched start, controller sampled at 1 kHz (zero-order hold, RK4 plant)."""
    f = generated.load("vsa2")
    c = thesis_tracking(f)
    return simulate(f, 5.0, matched_state(c), c, mode="sampled", period=1e-3, substeps=4)


def awas_fbl_unmatched() -> SimulationResult:
    """AwAS, gains of Sect. 6.6, +10 deg and +3.2 N m/rad initial errors (Fig. 6.4)."""
    f = generated.load("awas")
    c = thesis_tracking(f)
    x0 = matched_state(c, offset=[10 * DEG, 0, 0, 0, 3.2, 0])
    return simulate(f, 5.0, x0, c, mode="continuous")


def saft_cubic_tracking() -> SimulationResult:
    """Cubic SAFT, 90 deg rest-to-rest with poles (-1,-1,-10,-10), +5 deg initial error (6.3)."""
    f = generated.load("saft_cubic")
    c = thesis_tracking(f)
    x0 = matched_state(c, offset=[5 * DEG, 0, 0, 0])
    return simulate(f, 5.0, x0, c, mode="continuous")
