"""Feedback-linearizing tracking (6.9, 6.15): exact tracking from a matched state, designed linear error
dynamics from an unmatched one, sampled and compiled runs, backend agreement."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

import generated
from runtime import matched_state, poles_to_gains, simulate
from runtime.controllers import thesis_tracking

DEG = math.pi / 180


def controller(name, backend="c"):
    f = generated.load(name, backend)
    return f, thesis_tracking(f)


def test_poles_to_gains():
    assert np.allclose(poles_to_gains((-1, -1, -10, -10)), (100, 220, 141, 22))  # parameters.md [D]
    assert np.allclose(poles_to_gains((-10, -10)), (100, 20))
    assert np.allclose(poles_to_gains((-1 + 2j, -1 - 2j)), (5, 2))
    with pytest.raises(ValueError, match="Hurwitz"):
        poles_to_gains((-1, 0.5))
    with pytest.raises(ValueError, match="conjugate"):
        poles_to_gains((-1 + 2j, -3))


@pytest.mark.parametrize("name", ["vsa2", "awas", "saft_cubic"])
def test_matched_state_tracks_exactly(name):
    f, c = controller(name)
    x0 = matched_state(c)
    assert np.allclose(f.linearizing_coordinates(x0)[:2], c.reference(0.0)[:2], rtol=0, atol=1e-12)
    r = simulate(f, 5.0, x0, c, mode="continuous")
    assert r.time[-1] == pytest.approx(5.0)
    assert np.abs(r["q"] - r["q_d"]).max() <= 1e-8
    if name != "saft_cubic":
        assert (np.abs(r["y_sigma"] - r["sigma_d"]) / r["sigma_d"]).max() <= 1e-8
        th1, th2 = (r["theta1"], r["theta2"]) if name == "vsa2" else (None, None)
        if th1 is not None:
            assert np.all(np.abs(th1 - th2) > 0.5)  # the pre-load keeps theta1 != theta2 (A regular)
    assert abs(r["q"][-1] - math.pi / 2) < 1e-3  # the rest-to-rest motion of 90 deg happened


def _linear_error(gains, e0, t):
    """Solution of e^[r] + k_{r-1} e^[r-1] + ... + k_0 e = 0 from e0 = (e, e', ..., e^[r-1])."""
    r = len(gains)
    A = np.zeros((r, r))
    A[:-1, 1:] = np.eye(r - 1)
    A[-1] = -np.asarray(gains)
    return np.array([(expm(A * ti) @ e0)[0] for ti in t])


@pytest.mark.parametrize("name", ["vsa2", "awas"])
def test_unmatched_error_follows_the_designed_linear_dynamics(name):
    f, c = controller(name)
    offset = [10 * DEG, 0, 0, 0, 0.05 if name == "vsa2" else 3.2, 0]
    x0 = matched_state(c, offset=offset)
    r = simulate(f, 5.0, x0, c, mode="continuous")
    z = f.batch("linearizing_coordinates", r.states)
    ref = r.references
    e_q = z[:, 0] - ref[:, 0]
    e_s = z[:, 4] - ref[:, 5]
    kq, ks = c.gains[:4], c.gains[4:]
    e0 = z[0] - ref[0][[0, 1, 2, 3, 5, 6]]
    assert np.allclose(e0, offset, atol=1e-10)
    t = r.time[::50]
    assert np.abs(e_q[::50] - _linear_error(kq, e0[:4], t)).max() <= 1e-6
    assert np.abs(e_s[::50] - _linear_error(ks, e0[4:], t)).max() <= 1e-6 * max(1.0, abs(offset[4]))


def test_sampled_1khz_is_bounded_and_reports_larger_errors():
    f, c = controller("vsa2")
    x0 = matched_state(c)
    r = simulate(f, 5.0, x0, c, mode="sampled", period=1e-3)
    eq = np.abs(r["q"] - r["q_d"])
    assert len(r.time) == 5001 and r.info["control_period_s"] == 1e-3
    assert 4e-4 < eq.max() < 2.5e-3  # measured 9.65e-4 rad: the zero-order hold, 1e5 x the continuous mode's 1e-8
    assert eq[-1] < 1.2e-3  # measured 4.6e-4 rad
    dets = np.abs(np.linalg.det(f.batch("decoupling_matrix", r.states)))
    assert dets.min() > 1e3  # never near singular


def test_compiled_rollout_equals_python_loop():
    f, c = controller("vsa2")
    x0 = matched_state(c, offset=[5 * DEG, 0, 0, 0, 0.02, 0])
    for kw in ({}, {"torque_limit": 0.3}, {"substeps": 3}):
        a = simulate(f, 5.0, x0, c, mode="sampled", **kw)
        b = simulate(f, 5.0, x0, c, mode="compiled", **kw)
        assert np.abs(a.states - b.states).max() <= 1e-9
        assert np.abs(a.inputs - b.inputs).max() <= 1e-9
        if "torque_limit" in kw:
            assert a.info["saturation"] == b.info["saturation"]
            assert a.info["saturation"]["samples"] > 0
            assert np.nanmax(np.abs(a.inputs)) <= 0.3 + 1e-15


def test_c_and_casadi_give_the_same_trajectories():
    f, c = controller("vsa2")
    k, ck = controller("vsa2", "casadi")
    x0 = matched_state(c, offset=[10 * DEG, 0, 0, 0, 0.05, 0])
    a = simulate(f, 1.0, x0, c, mode="sampled")
    b = simulate(k, 1.0, x0, ck, mode="sampled")
    assert b.info["backend"] == "casadi"
    assert np.abs(a.states - b.states).max() <= 1e-9
    a = simulate(f, 0.5, x0, c, mode="continuous")
    b = simulate(k, 0.5, x0, ck, mode="continuous")
    assert np.abs(a.states - b.states).max() <= 1e-9


def test_saft_elastic_open_loop_and_tau_ext():
    """No controller: the joint falls under gravity; a constant tau_ext shifts the link acceleration."""
    f = generated.load("saft_elastic")
    x0 = np.array([0.5, 0.5, 0.0, 0.0])
    a = simulate(f, 0.2, x0, None, mode="sampled", substeps=2)
    b = simulate(f, 0.2, x0, None, mode="sampled", substeps=2, tau_ext=0.01)
    assert a["q"][-1] < 0.5 and b["q"][-1] > a["q"][-1]
    c = simulate(f, 0.2, x0, None, mode="continuous", tau_ext=lambda t, x: 0.01)
    assert abs(c["q"][-1] - b["q"][-1]) < 1e-8


@pytest.mark.parametrize("name", ["saft_cubic", "vsa2", "awas", "arm2_vsa2"])
def test_holding_torques_keep_every_motor_at_rest(name):
    """One helper for every model (1-dof or arm): at a state at rest the motors do not accelerate; for a 1-dof
    device the torques are -tau_e per antagonistic motor and (-tau_e, psi_e) for a serial VSA (3.8), (3.13)."""
    from runtime.controllers import holding_torques

    f = generated.load(name)
    x = np.array(f.module.NOMINAL_STATE, dtype=float)
    u = holding_torques(f, x)
    n, npos = f.module.LINKS, len(x) // 2
    assert u.shape == (len(f.module.INPUT),)
    np.testing.assert_allclose(f.dynamics(x, u)[npos + n:], 0.0, atol=1e-12)
    if n == 1:
        flex = f.flexibility_torque(x)
        expected = [-flex[0], flex[1]] if f.module.TYPOLOGY == "serial" else -flex[:len(u)]
        np.testing.assert_allclose(u, expected, rtol=1e-12)


def test_sensors_velocity_estimator_is_a_choice_alpha_beta_or_the_kalman_filter():
    """Sensors(velocity=...): "kalman" runs the MKKF (9.6)-(9.8) on the quantized encoders (the same numbers as
    KinematicKalmanFilter fed those readings), "alpha-beta" the alpha-beta filter; both are far closer to the true
    velocity than the backward difference of the encoder. A name that is neither is refused."""
    from runtime import Sensors
    from runtime.estimation import KinematicKalmanFilter

    state = ("q", "theta", "dq", "dtheta")
    counts = {"q": 4096, "theta": 4096}
    t = np.arange(2000) * 1e-3
    X = np.column_stack([np.sin(t), 0.5 * np.sin(2 * t), np.cos(t), np.cos(2 * t)])
    kalman = Sensors(counts_per_rev=counts, velocity="kalman").bind("saft_cubic", state)
    ab = Sensors(counts_per_rev=counts, velocity="alpha-beta", velocity_bandwidth=50.0).bind("saft_cubic", state)
    Yk, Ya = np.array([kalman(x) for x in X]), np.array([ab(x) for x in X])
    res = 2 * math.pi / 4096
    Z = np.floor(X[:, :2] / res) * res
    np.testing.assert_array_equal(Yk[:, :2], Z)
    kkf = KinematicKalmanFilter(1e-3, [4096, 4096])
    kkf.reset(Z[0], X[0, 2:])
    np.testing.assert_allclose(Yk[1:, 2:], [kkf.update(z)[1] for z in Z[1:]], rtol=1e-12, atol=1e-12)
    numerical = np.diff(Z, axis=0) / 1e-3
    true = X[1:, 2:]
    rms = {k: np.sqrt(np.mean((v - true) ** 2)) for k, v in (("num", numerical), ("kf", Yk[1:, 2:]),
                                                           ("ab", Ya[1:, 2:]))}
    assert rms["kf"] < 0.2 * rms["num"] and rms["ab"] < 0.2 * rms["num"], rms
    with pytest.raises(ValueError, match="velocity estimator must be one of alpha-beta, kalman"):
        Sensors(counts_per_rev=counts, velocity="luenberger").bind("saft_cubic", state)
    with pytest.raises(ValueError, match="velocity_bandwidth must be > 0"):
        Sensors(counts_per_rev=counts, velocity="alpha-beta").bind("saft_cubic", state)
