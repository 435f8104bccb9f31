"""The compiled closed loops of collision (runtime/c/collision_loop.c, runtime.collision.collision_runs) and
estimation (runtime/c/estimation_loop.c, runtime.c_estimator.plant_run and estimation_runs) against the Python
loops of the same scenarios (simulate(mode="sampled") with Sensors and a CollisionReaction; motion, measure and
CStiffnessEstimator.run): equal to 1e-10 with the same encoders, seeds and noise draws, row by row with per-row
parameters; arrays of the wrong dtype, shape or layout refused with the model, the quantity, the form and the fix."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import generated
from generated._support import ModelInputError
from runtime.c_estimator import CStiffnessEstimator, estimation_runs, plant_run
from runtime.estimation import EstimatorError
from runtime.collision import CollisionReaction, CompliantObstacle, c_array, collision_runs
from runtime.controllers import FeedbackLinearization, matched_state
from runtime.references import Logistic, StiffWhenSlow
from runtime.scenarios import estimation as es
from runtime.sensors import Sensors
from runtime.simulate import simulate

TOL = 1e-10
SETTINGS = {"K_I": 30.0, "k_R": 50.0, "reflex_poles": [-22.0, -17.4, -4.6], "drop_time": 0.2}


def _tracking(model: str):
    f = generated.load(model)
    q_d = Logistic(0.0, np.pi / 2, 10.0, 4.0)
    vsa = len(f.module.RELATIVE_DEGREES) > 1
    return FeedbackLinearization(f, q_d, StiffWhenSlow(q_d, 3.5, 0.5) if vsa else None)


def _python_run(tracking, duration, p, counts, obstacle, threshold, react, stiffness_low, period=1e-3, substeps=10):
    """The Python loop of kernels._collision_run."""
    f = tracking.fns
    ctl = CollisionReaction(tracking, threshold=threshold, period=period, react=react, stiffness_low=stiffness_low,
                            **SETTINGS)
    nq = len(f.module.STATE) // 2
    enc = Sensors(counts_per_rev=dict.fromkeys(f.module.STATE[:nq], int(counts)), velocity_bandwidth=100.0,
                  period=period)
    r = simulate(f, duration, matched_state(tracking), ctl, mode="sampled", period=period, substeps=substeps,
                 tau_ext=obstacle, sensors=enc, p=p)
    return r, ctl


@pytest.mark.parametrize("model, low", [("vsa2", 2.0), ("saft_elastic", None)])
def test_collision_rows_equal_the_python_loop(model, low):
    tr = _tracking(model)
    f = tr.fns
    duration, contact = 1.2, float(tr.references[0](0.5))
    P = np.tile(f.param_vector(), (3, 1))
    P[1, list(f.module.PARAMS).index("M")] *= 1.1  # a heavier link in row 1: per-row plant parameters
    counts = [4096, 1024, 65536]
    obstacles = [(contact, 100.0, 10.0), (contact, 30.0, 3.0), (contact, 1000.0, 100.0)]
    thresholds = [0.05, 0.1, 1e300]  # the last never detects
    for react in (True, False):
        runs = collision_runs(tr, duration, thresholds=thresholds, period=1e-3, substeps=10, p=P,
                              counts=np.repeat(np.array(counts)[:, None], len(f.module.STATE) // 2, axis=1),
                              velocity_bandwidth=100.0, obstacles=obstacles, react=react, stiffness_low=low,
                              **SETTINGS)
        assert runs.errors == ["", "", ""]
        for i in range(3):
            r, ctl = _python_run(tr, duration, P[i], counts[i], CompliantObstacle(*obstacles[i]), thresholds[i],
                                 react, low)
            np.testing.assert_allclose(runs.states[i], r.states, rtol=0, atol=TOL)
            np.testing.assert_allclose(runs.inputs[i], r.inputs, rtol=0, atol=TOL)
            np.testing.assert_allclose(runs.residual[i], np.asarray(ctl.log["r"]), rtol=0, atol=TOL)
            if ctl.detected_at is None:
                assert np.isnan(runs.detected_at[i])
            else:
                assert runs.detected_at[i] == pytest.approx(ctl.detected_at, abs=1e-12)
        assert not np.isnan(runs.detected_at[0])  # the test covers a detection (and, with react, the reflex)
        assert np.isnan(runs.detected_at[2])


def test_collision_without_obstacle_or_encoders_equals_simulate():
    """The calibration run of the studies: no obstacle (rk4 in blocks of substeps), here without encoders."""
    tr = _tracking("vsa2")
    f = tr.fns
    runs = collision_runs(tr, 0.5, thresholds=[1e300], substeps=10, react=False, stiffness_low=2.0, **SETTINGS)
    ctl = CollisionReaction(tr, threshold=1e300, period=1e-3, react=False, stiffness_low=2.0, **SETTINGS)
    r = simulate(f, 0.5, matched_state(tr), ctl, mode="sampled", period=1e-3, substeps=10)
    np.testing.assert_allclose(runs.states[0], r.states, rtol=0, atol=TOL)
    np.testing.assert_allclose(runs.residual[0], np.asarray(ctl.log["r"]), rtol=0, atol=TOL)


def test_a_failing_collision_row_stops_alone():
    tr = _tracking("vsa2")
    contact = float(tr.references[0](0.2))
    runs = collision_runs(tr, 0.4, thresholds=[0.1, 0.1], substeps=2, obstacles=[(contact, 100.0, np.nan),
                                                                                 (contact, 100.0, 10.0)],
                          stiffness_low=2.0, **SETTINGS)
    assert "contact torque tau_ext failed" in runs.errors[0] and "vsa2: simulation stopped at t = " in runs.errors[0]
    assert runs.errors[1] == ""
    ctl = CollisionReaction(tr, threshold=0.1, period=1e-3, stiffness_low=2.0, **SETTINGS)
    r = simulate(tr.fns, 0.4, matched_state(tr), ctl, mode="sampled", substeps=2,
                 tau_ext=CompliantObstacle(contact, 100.0, 10.0))
    np.testing.assert_allclose(runs.states[1], r.states, rtol=0, atol=TOL)


def test_arrays_for_c_are_checked():
    a = np.zeros((3, 2))
    assert c_array("vsa2", "x0", a, (3, 2)) is a
    for bad, got in ((a.astype(np.float32), "float32"), (np.zeros((2, 3)).T, "not C-contiguous"),
                     (np.zeros((3, 3)), "(3, 3)"), ([[0.0] * 2] * 3, "list")):
        with pytest.raises(ModelInputError, match=rf"vsa2: x0 must be a C-contiguous float64 array of shape \(3, 2\), "
                                                  rf"got .*{got}.*; pass np.ascontiguousarray"):
            c_array("vsa2", "x0", bad, (3, 2))
    tr = _tracking("vsa2")
    with pytest.raises(ModelInputError, match=r"vsa2: p \(one parameter row per run\) must be a C-contiguous float64 "
                                              r"array of shape \(2, 9\), got float64 \(2, 8\); give p as \(rows, 9\)"):
        collision_runs(tr, 0.1, thresholds=[1.0, 1.0], p=np.zeros((2, 8)), stiffness_low=2.0, **SETTINGS)
    with pytest.raises(ModelInputError, match=r"vsa2: counts must be \(rows, 3\)"):
        collision_runs(tr, 0.1, thresholds=[1.0], counts=[[4096, 4096]], stiffness_low=2.0, **SETTINGS)
    with pytest.raises(ModelInputError, match="thresholds must be one detection threshold > 0 per row"):
        collision_runs(tr, 0.1, thresholds=[0.0], stiffness_low=2.0, **SETTINGS)


def _short_case(model: str, duration: float = 2.0):
    case = es.CASES[model]()
    return replace(case, duration=duration, window=0.5)


@pytest.mark.parametrize("model", ["vsa2", "awas"])
def test_estimation_rows_equal_the_python_loop(model):
    case = _short_case(model)
    f = generated.load(model)
    true = es.motion(case)
    times = true[0]
    from runtime.controllers import holding_torques

    p = case.p or None
    bias = holding_torques(f, np.asarray(case.x0, dtype=float), p=p) if case.hold else 0.0
    U = bias + np.array(case.amplitudes) * np.sin(np.array(case.frequencies)[None, :] * times[:, None])
    np.testing.assert_allclose(U, true[2], rtol=0, atol=1e-15)
    X = plant_run(f, case.x0, U, case.settings.period, case.substeps, p=p)
    np.testing.assert_allclose(X, true[1], rtol=0, atol=TOL)
    meas = [replace(case.measurement, seed=s, encoder_offset=o, torque_noise=tn,
                    counts_per_rev={k: c if k != "theta_c" else v for k, v in case.measurement.counts_per_rev.items()})
            for s, o, tn, c in ((1, 0.0, 1e-4, 4096), (2, 0.5, 1e-2, 1024), (3, 0.0, 1e-3, 65536))]
    settings = [case.settings, replace(case.settings, K_I=100.0), replace(case.settings, c=1e-3)]
    nq = len(f.module.STATE) // 2
    tau_noise, sensor_noise, shift = [], [], []
    for m in meas:  # measure()'s draws
        rng = np.random.default_rng(m.seed)
        tau_noise.append(rng.normal(0.0, m.torque_noise, true[2].shape))
        sensor_noise.append(rng.normal(0.0, m.sensor_noise, true[4].shape))
        shift.append([m.encoder_offset * 2 * np.pi / m.counts_per_rev[s] for s in f.module.STATE[:nq]])
    out = estimation_runs(f, true, [m.counts_per_rev for m in meas], settings, np.array(tau_noise),
                          np.array(sensor_noise), shift=np.array(shift))
    assert out["errors"] == ["", "", ""]
    for i, m in enumerate(meas):
        rec = es.measure(model, true, m)
        for mode in ("residual", "sensor"):
            est = CStiffnessEstimator(f, m.counts_per_rev, settings[i], mode=mode).run(
                rec.encoders, rec.torques, rec.sensed if mode == "sensor" else None)
            np.testing.assert_allclose(out[mode][i], est["stiffness"], rtol=0, atol=TOL)
        assert not np.allclose(out["residual"][i], out["sensor"][i])  # two estimates, not one twice


def test_estimation_arrays_and_failures():
    case = _short_case("vsa2", 0.2)
    f = generated.load("vsa2")
    true = es.motion(case)
    N = len(true[0])
    enc = case.measurement.counts_per_rev
    with pytest.raises(ModelInputError, match=r"vsa2: tau_noise must be a C-contiguous float64 array of shape "
                                              r"\(1, 201, 2\), got float64 \(1, 201, 3\); give tau_noise as"):
        estimation_runs(f, true, [enc], [case.settings], np.zeros((1, N, 3)), np.zeros((1, N, 2)))
    with pytest.raises(EstimatorError, match=r"vsa2: counts row 0: counts per revolution must be integers >= 1, got "
                                             r"\{'q': 0\}"):
        estimation_runs(f, true, [{**enc, "q": 0}], [case.settings], np.zeros((1, N, 2)), np.zeros((1, N, 2)))
    noise = np.zeros((2, N, 2))
    noise[0, 50, 0] = np.inf  # a non-finite commanded torque: that row fails alone, at its sample
    out = estimation_runs(f, true, [enc, enc], [case.settings] * 2, noise, np.zeros((2, N, 2)))
    assert "run sample 50" in out["errors"][0] and "non-finite motor torque" in out["errors"][0]
    assert out["errors"][1] == "" and np.all(np.isfinite(out["residual"][1]))
    with pytest.raises(ModelInputError, match=r"vsa2: inputs row 3 \(t = 0.003 s\) is not finite"):
        U = np.zeros((10, 2))
        U[3, 1] = np.nan
        plant_run(f, case.x0, U, 1e-3, 10)
