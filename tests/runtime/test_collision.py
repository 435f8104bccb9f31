"""Collision detection from encoders (ch. 8): the momentum residual is a first-order filter of tau_ext for
every typology and control law, detects with quantized encoders, and the reaction shortens the contact."""

from __future__ import annotations


import numpy as np
import pytest

import generated
from runtime import Sensors, matched_state, simulate
from runtime.controllers import thesis_tracking
from runtime.collision import (
    CollisionReaction, CompliantObstacle, MomentumResidual, calibrate_threshold, continuous_residual,
    first_order_filter,
)
from runtime.collision_scenarios import (
    awas_collision, awas_collision_reaction, saft_elastic_collision, saft_elastic_collision_reaction, vsa2_collision,
    vsa2_collision_reaction,
)
from runtime.gravity_scenarios import holding_torques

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
