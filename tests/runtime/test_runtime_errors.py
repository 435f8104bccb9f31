"""Bad input to the runtime: clear errors that name the time, the state and the cause; partial results kept."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import generated
from conftest import ROOT
from runtime import (
    Constant, FeedbackLinearization, Logistic, ReferenceInputError, Sensors, SimulationError, StiffWhenSlow,
    UserReference, matched_state, simulate,
)


@pytest.fixture(scope="module")
def vsa2():
    return generated.load("vsa2")


def test_leaving_the_mechanical_range_stops_the_run(vsa2):
    x0 = np.array(generated.vsa2.NOMINAL_STATE)
    push = lambda t, x: np.array([-1.0, 1.0])  # noqa: E731 - drives both four-bars into their stops
    for mode in ("sampled", "continuous"):
        with pytest.raises(SimulationError, match=r"vsa2: simulation (stopped|left the mechanical range) at t = "
                                                  r"[0-9.]+ s, state \(q=.*phi_max") as info:
            simulate(vsa2, 5.0, x0, push, mode=mode)
        err = info.value
        assert 0 < err.time < 5.0
        assert len(err.result.time) >= 2 and np.all(np.isfinite(err.result.states))
        assert err.result.time[-1] <= err.time + 1e-3


def test_nan_in_the_state_is_reported(vsa2):
    with pytest.raises(ValueError, match="x0 is not finite"):
        simulate(vsa2, 1.0, [0, np.nan, 0, 0, 0, 0], None)
    bad = lambda t, x: np.array([np.nan, 0.0]) if t > 0.1 else np.zeros(2)  # noqa: E731
    with pytest.raises(SimulationError, match=r"t = 0.10[0-9]* s.*input is not finite: u\[0\]") as info:
        simulate(vsa2, 1.0, generated.vsa2.NOMINAL_STATE, bad, mode="sampled")
    assert len(info.value.result.time) > 100


def _dropping_stiffness(vsa2, end):
    """sigma_d from 3.5 N m/rad down to `end`, smoothly (a logistic centred at t = 1 s)."""
    return FeedbackLinearization(vsa2, Constant(0.0), Logistic(3.5, end - 3.5, a=6.0, b=6.0))


def test_stiffness_below_the_minimum_is_rejected_before_the_run(vsa2):
    c = _dropping_stiffness(vsa2, 0.2)
    x0 = matched_state(c)
    with pytest.raises(ReferenceInputError, match=r"sigma_d\(.* s\) = 0.2.* outside the stiffness the device can "
                                             r"reach, \(0.28125"):
        simulate(vsa2, 3.0, x0, c, mode="sampled")


def test_singular_decoupling_matrix_during_the_run(vsa2):
    c = _dropping_stiffness(vsa2, 0.2)
    x0 = matched_state(c)
    with pytest.raises(SimulationError, match=r"t = 1\.[0-9]+ s.*(singular|not finite)") as info:
        simulate(vsa2, 3.0, x0, c, mode="sampled", validate=False)
    r = info.value.result
    assert r.time[-1] > 1.0 and np.all(np.isfinite(r.states))


def test_reference_not_smooth_enough_is_rejected(vsa2):
    # a cosine blend is only C^1: its second derivative jumps at the end of the blend
    T = 2.0
    blend = UserReference([lambda t: np.where(t < T, 2.5 + (1 + np.cos(np.pi * t / T)) / 2, 2.5),
                           lambda t: np.where(t < T, -np.pi / (2 * T) * np.sin(np.pi * t / T), 0.0),
                           lambda t: np.where(t < T, -(np.pi / T) ** 2 / 2 * np.cos(np.pi * t / T), 0.0)])
    c = FeedbackLinearization(vsa2, Constant(0.0), blend)
    with pytest.raises(ReferenceInputError, match=r"sigma_d: derivative 2 .* near t = (1.99|2)"):
        c.validate(np.linspace(0, 3, 3001))
    q_d = Logistic()
    with pytest.raises(ReferenceInputError, match=r"derivatives up to order 2.*needs them up to order 4"):
        FeedbackLinearization(vsa2, UserReference([np.sin, np.cos, lambda t: -np.sin(t)]), StiffWhenSlow(q_d, 3.5))
    # C^2 only: q_d = (t - 1)^3 for t > 1 (third derivative jumps at t = 1)
    kink = UserReference([
        lambda t: np.where(t > 1, (t - 1) ** 3, 0.0), lambda t: np.where(t > 1, 3 * (t - 1) ** 2, 0.0),
        lambda t: np.where(t > 1, 6 * (t - 1), 0.0), lambda t: np.where(t > 1, 6.0, 0.0), lambda t: 0.0 * t,
    ])
    c = FeedbackLinearization(vsa2, kink, StiffWhenSlow(q_d, 3.5))
    with pytest.raises(ReferenceInputError, match=r"derivative 3 .* near t = 1"):
        simulate(vsa2, 2.0, matched_state(c), c)
    with pytest.raises(ReferenceInputError, match="drop the stiffness reference"):
        FeedbackLinearization(generated.load("saft_elastic"), q_d, StiffWhenSlow(q_d, 3.5))
    with pytest.raises(ReferenceInputError, match="give a stiffness reference"):
        FeedbackLinearization(vsa2, q_d)


def test_sensors_and_saturation(vsa2):
    q_d = Logistic()
    c = FeedbackLinearization(vsa2, q_d, StiffWhenSlow(q_d, 3.5, 0.5))
    x0 = matched_state(c)
    enc = Sensors(counts_per_rev={"q": 4096, "theta1": 4096, "theta2": 4096}, noise_std={"dq": 1e-4}, seed=1)
    r = simulate(vsa2, 5.0, x0, c, mode="sampled", sensors=enc)
    ideal = simulate(vsa2, 5.0, x0, c, mode="sampled")
    e, e0 = np.abs(r["q"] - r["q_d"]).max(), np.abs(ideal["q"] - ideal["q_d"]).max()
    assert e0 < e < 0.05  # quantization costs accuracy but the loop stays stable
    lim = simulate(vsa2, 5.0, x0, c, mode="sampled", torque_limit=[0.35, 0.45])
    sat = lim.info["saturation"]
    assert sat["samples"] > 0 and sat["first_time"] >= 0 and set(sat["per_input"]) == {"tau1", "tau2"}
    assert np.nanmax(np.abs(lim["tau1"])) <= 0.35 and np.nanmax(np.abs(lim["tau2"])) <= 0.45
    with pytest.raises(ValueError, match="sensor on unknown state 'phi'"):
        simulate(vsa2, 1.0, x0, c, mode="sampled", sensors=Sensors(counts_per_rev={"phi": 10}))
    with pytest.raises(ValueError, match="sensors apply to sampled runs"):
        simulate(vsa2, 1.0, x0, c, sensors=enc)
    with pytest.raises(ValueError, match="torque limits must be > 0"):
        simulate(vsa2, 1.0, x0, c, mode="sampled", torque_limit=0.0)
    with pytest.raises(ValueError, match=r"x0 must have shape \(6,\) in the order \(q, theta1"):
        simulate(vsa2, 1.0, x0[:4], c)


def test_runtime_runs_without_sympy():
    code = textwrap.dedent("""
        import sys
        sys.modules["sympy"] = None
        import math, runtime, generated
        f = generated.load("vsa2")
        q = runtime.Logistic(); c = runtime.FeedbackLinearization(f, q, runtime.StiffWhenSlow(q, 3.5))
        r = runtime.simulate(f, 0.5, runtime.matched_state(c), c, mode="compiled")
        print(len(r.time))
    """)
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                          env={**os.environ, "MPLBACKEND": "Agg"})
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "501"
