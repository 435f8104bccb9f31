"""Collision detection from encoders (ch. 8): the momentum residual is a first-order filter of tau_ext for
every typology and control law, detects with quantized encoders, and the reaction shortens the contact."""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp
import pytest

import generated
from runtime import Sensors, matched_state, simulate
from runtime.controllers import thesis_tracking
from runtime.collision import (
    CollisionReaction, CompliantObstacle, MomentumResidual, calibrate_threshold, continuous_residual,
    first_order_filter,
)
from runtime.scenarios.collision import (
    REFLEX_POLES, VSA2_MOTOR_LIMIT, awas_collision, awas_collision_reaction, saft_elastic_collision,
    saft_elastic_collision_reaction, vsa2_collision, vsa2_collision_bounces, vsa2_collision_reaction,
)
from runtime.controllers import holding_torques

K_I = 1e3


def _tracking(name):
    f = generated.load(name)
    return f, thesis_tracking(f)


CASES = {  # obstacle stiffness [N m/rad], open-loop push [N m] for the second control law
    "saft_elastic": (1.0, 0.05),
    "vsa2": (10.0, 0.05),
    "awas": (20.0, 0.5),
}


@pytest.mark.parametrize("name", list(CASES))
@pytest.mark.parametrize("law", ["tracking", "open_loop"])
def test_residual_is_a_first_order_filter_of_tau_ext(name, law):
    f, c = _tracking(name)
    K_env, push = CASES[name]
    t = np.linspace(0.0, 2.8, 28001)
    if law == "tracking":  # feedback linearization into an obstacle where the link is at t = 2.6 s
        x0 = matched_state(c)
        obstacle = CompliantObstacle(float(c.references[0](2.6)), K_env, 0.1 * K_env)
        r = simulate(f, 2.8, x0, c, timepts=t, tau_ext=obstacle, max_step=1e-3)
    else:  # open loop: holding torques plus a push of the (principal) motor towards an obstacle at 0.05 rad
        x0 = np.array(f.module.NOMINAL_STATE)
        u = holding_torques(f, x0)
        u[0] += push
        if f.module.TYPOLOGY == "antagonistic":
            u[1] += push
        obstacle = CompliantObstacle(0.05, K_env, 0.1 * K_env)
        r = simulate(f, 2.8, x0, lambda t, x: u, timepts=t, tau_ext=obstacle, max_step=1e-3)
    tau = obstacle.torque(r["q"], r.states[:, len(x0) // 2])
    assert np.abs(tau).max() > 0.01, "no contact happened"
    res = continuous_residual(f, r, K_I)
    filt = first_order_filter(r.time, tau, K_I)
    assert np.abs(res - filt).max() <= 1e-3 * np.abs(tau).max()


def test_discrete_residual_starts_at_zero_from_a_moving_state():
    f, c = _tracking("vsa2")
    x = matched_state(c, t=2.0)  # moving: dq about 0.8 rad/s, so p(x0) is far from 0
    assert abs(x[3]) > 0.5 and abs(K_I * f.momentum(x)) > 10  # what rho_0 = 0 would give as a false alarm
    res = MomentumResidual(f, K_I, 1e-3)
    res.reset(x)
    assert res.value(x) == 0.0
    r = simulate(f, 0.3, x, lambda t, y: c(2.0 + t, y), mode="sampled")
    rs = [res.update(xk, uk) for xk, uk in zip(r.states[:-1], r.inputs[:-1])]
    # without contact only the O(T) discretization error of the update remains (T |d beta/dt| / 2)
    assert np.abs(rs).max() < 1e-3


def test_bad_gains_are_rejected():
    f, c = _tracking("vsa2")
    with pytest.raises(ValueError, match="K_I must be > 0"):
        MomentumResidual(f, 0.0, 1e-3)
    with pytest.raises(ValueError, match="Hurwitz"):
        CollisionReaction(c, K_I, 0.05, reflex_poles=(-110, 87, -23), stiffness_low=2.0)
    with pytest.raises(ValueError, match="3 poles"):
        CollisionReaction(c, K_I, 0.05, reflex_poles=(-110, -87), stiffness_low=2.0)
    with pytest.raises(ValueError, match="threshold must be > 0"):
        CollisionReaction(c, K_I, 0.0, stiffness_low=2.0)
    with pytest.raises(ValueError, match="mode='sampled'"):
        simulate(f, 1.0, matched_state(c), CollisionReaction(c, K_I, 0.05, stiffness_low=2.0))


@pytest.mark.parametrize("stiffness, delay_max", [(10.0, 0.1), (1000.0, 0.020)])
def test_detection_with_quantized_encoders_and_estimated_velocities(stiffness, delay_max):
    """4096-count encoders, velocities from an alpha-beta filter (100 rad/s), K_I = 30: the calibrated
    threshold raises no false alarm on another noise realization, and the collision is detected. A contact
    is seen once it has moved the link by about one count, 2 pi/4096 rad; against the compliant obstacle
    (10 N m/rad) that takes about 40 ms and the detection about 66 ms; against a stiff surface (1000 N m/rad)
    it is within 20 ms."""
    f, c = _tracking("vsa2")
    x0 = matched_state(c)
    k_i = 30.0
    sensors = Sensors(counts_per_rev={"q": 4096, "theta1": 4096, "theta2": 4096}, velocity_bandwidth=100.0, seed=3)
    quiet = CollisionReaction(c, k_i, threshold=1e9, react=False, stiffness_low=2.0)  # only records r
    simulate(f, 5.0, x0, quiet, mode="sampled", substeps=10, sensors=sensors)
    threshold = calibrate_threshold(quiet.log["r"])
    assert 0 < threshold < 1.0
    sensors.seed = 4  # another noise realization for the check runs
    free = CollisionReaction(c, k_i, threshold=threshold, react=False, stiffness_low=2.0)
    simulate(f, 5.0, x0, free, mode="sampled", substeps=10, sensors=sensors)
    assert free.detected_at is None  # no false alarm on the collision-free motion
    obstacle = CompliantObstacle(float(c.references[0](2.6)), stiffness, 1.0)
    hit = CollisionReaction(c, k_i, threshold=threshold, react=False, stiffness_low=2.0)
    r = simulate(f, 5.0, x0, hit, mode="sampled", substeps=10, sensors=sensors, tau_ext=obstacle)
    contact = r.time[np.flatnonzero(obstacle.torque(r["q"], r["dq"]))[0]]
    assert hit.detected_at is not None and 0 <= hit.detected_at - contact <= delay_max


def test_noise_free_detection_is_within_20_ms():
    for scenario in (vsa2_collision, saft_elastic_collision, awas_collision):
        contact = scenario()["collision"].info["contact"]
        assert contact["detected_at_s"] is not None and 0 <= contact["detection_delay_s"] <= 0.020


@pytest.mark.parametrize("without, with_", [(vsa2_collision, vsa2_collision_reaction),
                                            (saft_elastic_collision, saft_elastic_collision_reaction),
                                            (awas_collision, awas_collision_reaction)])
def test_reaction_shortens_and_softens_the_contact(without, with_):
    a = without()["collision"].info["contact"]
    b = with_()["collision"].info["contact"]
    for key in ("contact_torque_peak_Nm", "contact_torque_integral_Nms", "contact_time_s"):
        assert b[key] < a[key], (key, a[key], b[key])
    assert 0 <= b["detection_delay_s"] <= 0.02
    if without is not awas_collision:  # the saturated AwAS without reaction loses the track and swings away
        assert b["retreat_angle_rad"] > a["retreat_angle_rad"]


def _quintic(t, t0, start, end, duration=0.2):
    """C^2 rest-to-rest quintic and its two derivatives, written out here (not runtime.collision.smooth_drop)."""
    u = min(max((t - t0) / duration, 0.0), 1.0)
    d = end - start
    return [start + d * (10 * u**3 - 15 * u**4 + 6 * u**5), d * (30 * u**2 - 60 * u**3 + 30 * u**4) / duration,
            d * (60 * u - 180 * u**2 + 120 * u**3) / duration**2]


@pytest.mark.parametrize("name, scenario, stiffness_low", [("vsa2", vsa2_collision_reaction, 2.0),
                                                           ("saft_elastic", saft_elastic_collision_reaction, None)])
def test_reaction_applies_the_reflex_law_8_7_and_the_link_follows_its_poles(name, scenario, stiffness_low):
    """After detection, each logged sample's torque is the feedback linearization of the reflex law (8.7),
    v1 = -k_q3 dddq - k_q2 ddq - k_q1 dq + k_R r with k_R = 50 and the gains of prod (s - p) over the reflex
    poles (np.poly here), and the VSA stiffness reference is the quintic drop to the low value in 0.2 s. Once
    the contact is over, q'''' = v1 makes the link velocity w solve w''' + k_q3 w'' + k_q2 w' + k_q1 w = k_R r:
    integrated here from the linearizing coordinates, it matches the simulated dq to 1e-3 of its range
    (measured 1.2e-4 rad/s for vsa2 and 2.8e-4 rad/s for saft_elastic: the zero-order hold at 1 kHz)."""
    f = generated.load(name)
    r = scenario()["collision"]
    log, td = r.info["controller_log"], r.info["contact"]["detected_at_s"]
    assert np.array_equal(log["t"], r.time)
    c = np.poly(REFLEX_POLES).real  # s^3 + c1 s^2 + c2 s + c3: k_q3 = c1, k_q2 = c2, k_q1 = c3
    tracking = thesis_tracking(f)
    gains = np.concatenate([[0.0, c[3], c[2], c[1]], tracking.gains[4:]])
    k0 = int(np.searchsorted(r.time, td - 1e-9))
    span = np.abs(r.inputs[k0:]).max()
    for k in range(k0, len(r.time), 7):
        ref = np.zeros(len(f.module.REFERENCE))
        ref[4] = 50.0 * log["r"][k]
        if stiffness_low is not None:
            ref[5:8] = _quintic(r.time[k], td, float(tracking.reference(td)[5]), stiffness_low)
        np.testing.assert_allclose(r.inputs[k], f.fbl_tracking(r.states[k], ref, gains), rtol=0, atol=1e-9 * span)
    # the reflex dynamics once the obstacle no longer pushes: 1 s from 5 ms after the contact ends
    k1 = np.flatnonzero(r.info["tau_ext"])[-1] + 5
    t, res = r.time[k1:k1 + 1001], log["r"][k1:k1 + 1001]

    def reflex(s, w):  # r held over each control period, like the torque
        j = min(int(np.floor((s - t[0]) / 1e-3 + 1e-9)), len(t) - 1)
        return [w[1], w[2], 50.0 * res[j] - c[3] * w[0] - c[2] * w[1] - c[1] * w[2]]
    z = f.linearizing_coordinates(r.states[k1])
    w = solve_ivp(reflex, (t[0], t[-1]), z[1:4], t_eval=t, max_step=1e-4, rtol=1e-10, atol=1e-12).y[0]
    dq = r.states[k1:k1 + 1001, len(r.state_names) // 2]
    assert np.abs(dq).max() > 0.1  # the link does move in that second (0.25 rad/s after the damped VSA-II contact)
    assert np.abs(w - dq).max() < 1e-3 * np.abs(dq).max()


def test_filters_are_exact_for_signals_linear_between_samples():
    """y' = K_I (w - y) with w = A + B t from y(0) = y0: y = A + B t - B/K_I + (y0 - A + B/K_I) e^(-K_I t).
    first_order_filter takes w directly; continuous_residual takes a momentum p and its known rate beta
    with w = p' - beta (8.2, 8.5), here p linear and beta linear, on a coarse grid (K_I h up to 1.3)."""
    K, A, B, y0 = 100.0, 0.7, -3.0, 0.25
    t = np.cumsum(np.r_[0.0, np.full(40, 0.01), np.full(20, 0.013)])
    exact = A + B * t - B / K + (y0 - A + B / K) * np.exp(-K * t)
    np.testing.assert_allclose(first_order_filter(t, A + B * t, K, y0=y0), exact, rtol=0, atol=1e-13)
    p1, beta0 = 1.1, 0.4  # p = 0.2 + p1 t, beta = beta0 - B t: w = p1 - beta0 + B t, with A = p1 - beta0

    class Fns:
        @staticmethod
        def batch(name, states, inputs=None):
            return {"momentum": 0.2 + p1 * t, "momentum_rate": beta0 - B * t}[name]
    result = type("Result", (), {"time": t, "states": np.zeros((len(t), 4)), "inputs": np.zeros((len(t), 1))})
    A = p1 - beta0
    exact = A + B * t - B / K + (0.0 - A + B / K) * np.exp(-K * t)
    np.testing.assert_allclose(continuous_residual(Fns, result, K), exact, rtol=0, atol=1e-12)


def test_obstacle_torque_is_the_unilateral_hunt_crossley_law():
    """tau_ext = -side max(0, delta (K + D side dq)), delta = side (q - position), worked out by hand."""
    wall = CompliantObstacle(0.3, 10.0, 2.0)  # stops motion towards larger q
    assert wall.torque(0.35, 0.5) == pytest.approx(-0.05 * (10.0 + 2.0 * 0.5))  # pushing in: -0.55
    assert wall.torque(0.35, -0.5) == pytest.approx(-0.05 * (10.0 - 2.0 * 0.5))  # leaving: less
    assert wall.torque(0.35, -10.0) == 0.0  # leaving fast: the damping may not pull
    assert wall.torque(0.25, 0.5) == 0.0 and wall(0.0, [0.25, 0.0, 0.5, 0.0]) == 0.0  # no contact
    floor = CompliantObstacle(-0.3, 10.0, 2.0, side=-1)  # stops motion towards smaller q
    assert floor.torque(-0.35, -0.5) == pytest.approx(0.05 * (10.0 + 2.0 * 0.5))
    assert floor(0.0, [-0.35, 0.0, -0.5, 0.0]) == pytest.approx(0.55)
    assert floor.torque(-0.25, -0.5) == 0.0


def test_vsa2_without_reaction_bounces_and_stays_in_contact_with_reaction_retreats_about_8_degrees():
    """Sect. 8.6: without reaction the link bounces off the obstacle and ends pressed on it; with reaction it
    moves back about 8 degrees (the [A] obstacle: 10 N m/rad, 25 N m s/rad)."""
    r = vsa2_collision()["collision"]
    touching = r.info["tau_ext"] != 0
    assert np.count_nonzero(np.diff(touching.astype(int)) == 1) >= 2 and touching[-1]
    retreat = math.degrees(vsa2_collision_reaction()["collision"].info["contact"]["retreat_angle_rad"])
    assert 6.0 < retreat < 10.0, retreat


def test_vsa2_collision_draws_sigma_d_and_its_stiffness_excursion_is_the_disturbed_stiffness_loop():
    """Fig. 8.1(b): the run carries the references it tracked (sigma_d drawn and in the CSV). The stiffness leaves
    sigma_d only in contact: tau_ext, unknown to the controller, enters sigma'' through d sigma/d q q'' (the thesis'
    footnote to Sect. 8.6), so e = sigma_d - sigma obeys e'' + 20 e' + 100 e = -(d sigma/d q) tau_ext / M (the
    scenario's check: 0.75 % of max |e|). At rest pressed on the obstacle that gives e = -(d sigma/d q) tau_ext /
    (100 M), checked here with d sigma/d q by central differences of the stiffness (about -18 N m/rad^2 at
    deflections 0.88 and -1.02 rad: nonzero because they are not symmetric). With reaction sigma_d is the drop."""
    f = generated.load("vsa2")
    r = vsa2_collision()["collision"]
    np.testing.assert_array_equal(r["sigma_d"], thesis_tracking(f).reference(r.time)[:, 5])
    c = r.info["contact"]
    assert c["sigma_rel_error_before_contact_max"] < 0.005  # the 1 kHz sampled loop alone
    assert 0.15 < c["sigma_rel_error_after_impact_max"] < 0.3 and 0.03 < c["sigma_rel_error_pressed_max"] < 0.06
    assert c["sigma_error_vs_disturbed_loop_rel"] < 0.02
    x, tau = r.states[-1].copy(), r.info["tau_ext"][-1]
    assert tau < -0.05 and abs(x[3]) < 1e-6  # pressed, at rest
    h = 1e-6
    xp, xm = x.copy(), x.copy()
    xp[0] += h
    xm[0] -= h
    dsigma_dq = (f.stiffness(xp) - f.stiffness(xm)) / (2 * h)
    assert abs(dsigma_dq) > 10
    e = r["sigma_d"][-1] - r["y_sigma"][-1]
    assert e == pytest.approx(-dsigma_dq * tau / (100.0 * f.module.PARAMS["M"]), rel=1e-4)
    react = vsa2_collision_reaction()["collision"]
    td = react.info["contact"]["detected_at_s"]
    k = int(np.searchsorted(react.time, td - 1e-9))
    assert react["sigma_d"][k - 1] == r["sigma_d"][k - 1] and react["sigma_d"][-1] == 2.0  # the drop (Fig. 8.3)
    assert react.info["contact"]["sigma_rel_error_final"] < 1e-5


def test_vsa2_collision_bounces_several_times_and_exceeds_the_motor_limit():
    """Sect. 8.6 without reaction: against the stiffer, lightly damped obstacle [A] the link hits it five times
    (counted here from tau_ext) and ends pressed on it; its commanded torques exceed the motor limit [A] that the
    collision-free motion at the same sampling respects."""
    r = vsa2_collision_bounces()["collision"]
    touching = r.info["tau_ext"] != 0
    starts = np.flatnonzero(touching[1:] & ~touching[:-1])
    assert len(starts) == r.info["contact"]["impacts"] >= 4 and touching[-1] and not touching[0]
    assert np.all(np.diff(r.time[starts]) > 0.05)  # separate impacts, not chatter of one contact
    assert r.info["contact"]["motor_torque_peak_over_limit"] > 1.05
    assert np.abs(r.inputs).max() == pytest.approx(VSA2_MOTOR_LIMIT * r.info["contact"]["motor_torque_peak_over_limit"])
    f, c = _tracking("vsa2")
    free = simulate(f, 5.0, matched_state(c), c, mode="sampled", period=1e-3, substeps=10)
    assert 0.9 * VSA2_MOTOR_LIMIT < np.abs(free.inputs).max() < VSA2_MOTOR_LIMIT
