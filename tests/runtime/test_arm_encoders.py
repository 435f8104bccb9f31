"""The Panda's Cartesian contact detected from encoders (issue 15): sampled at 1 kHz, quantized link and motor
encoders, velocities by the alpha-beta filter, the discrete momentum residual (8.9-8.10) and the reaction."""

import math

import numpy as np
import pytest

import generated
from runtime.collision import MomentumResidual, SampledReaction
from runtime.scenarios import arms, panda
from runtime.simulate import simulate


@pytest.fixture(scope="module")
def f():
    return generated.load("panda_saft")


@pytest.fixture(scope="module")
def passive():
    return panda.panda_contact(react=False)


@pytest.fixture(scope="module")
def reacting():
    return panda.panda_contact(react=True)


def test_encoder_residual_stays_below_the_threshold_before_contact(passive):
    i = passive.info
    assert i["encoders"] == {name: 2**18 for name in generated.load("panda_saft").module.STATE[:14]}
    assert passive.info["mode"] == "sampled" and i["velocity_estimator"] == "alpha-beta"
    r = np.abs(passive.signals["residual"])
    before = passive.time < i["t_contact"]
    assert 0 < r[before].max() == i["residual_noise_floor"]  # quantization and velocity estimation: never 0
    assert i["threshold_implied"] == pytest.approx(3 * i["residual_noise_floor"])
    assert i["threshold_implied"] < i["threshold"]
    assert i["t_detect"] is not None and i["t_detect"] >= i["t_contact"]  # no false alarm; detection only


T = 1e-3  # panda_contact's sampling period: t_contact and t_detect are samples of it


def _samples(t0, t1):
    """Samples from t0 to t1, both on the sampling grid: an integer, not a float difference such as
    0.734 - 0.714 = 0.020000000000000018 (above 0.02)."""
    return round((t1 - t0) / T)


def _delay_bound(f, passive):
    """Samples within which the encoder residual must see the contact. The contact torque rises from 0 at the
    rate a = k v (1 + c v) max_i |J_z,i| (Hunt-Crossley at pen = 0, the hand coming down at v); the residual,
    r' = K_I (tau_ext - r) (8.10), of a ramp a t is a (t - (1 - exp(-K_I t)) / K_I) >= a (t - 1 / K_I), above the
    threshold by t = threshold / a + 1 / K_I (19.0 ms: 3.5 N m, a = 0.39 N m/ms; the ramp bends by 12 %
    over it, which the exact residual's 18 ms shows inside). Then 5 samples for the encoders (at most 5 ms later
    than the true state's residual, asserted below)."""
    i = passive.info
    x = passive.states[_samples(0.0, i["t_contact"])]
    J = f.jacobian_panda_hand_tcp(x)
    v = -(J @ x[14:21])[2]  # the hand's speed down onto the table
    rate = panda.TABLE_K * v * (1 + panda.TABLE_C * v) * np.abs(J[2]).max()
    return math.ceil((i["threshold"] / rate + 1 / i["K_I"]) / T) + 5


def _reacted(run, passive):
    """Detected within _delay_bound; the reaction took the hand off the table: less penetration than without it,
    the contact over early."""
    i = run.info
    bound = _delay_bound(generated.load("panda_saft"), passive)
    assert 0 < _samples(i["t_contact"], i["t_detect"]) <= bound, (i["t_contact"], i["t_detect"], bound)
    assert i["max_penetration"] < 0.9 * passive.info["max_penetration"], (i["max_penetration"],
                                                                          passive.info["max_penetration"])
    assert i["t_last_contact"] < i["t_detect"] + 0.3, i["t_last_contact"]


def test_encoder_residual_detects_the_panda_contact_and_the_reaction_lifts_the_hand(reacting, passive):
    _reacted(reacting, passive)
    # the passive arm stays on the table to the end
    assert passive.info["t_last_contact"] == pytest.approx(passive.time[-1])
    # at the same threshold, detection from the encoders is at most 5 ms later than from the true state (continuous
    # residual; measured 2 ms): the delay is the contact force's rise to the threshold
    exact = panda.panda_contact(react=True, counts=None)
    assert _samples(exact.info["t_detect"], reacting.info["t_detect"]) <= 5


def test_a_reaction_of_the_wrong_sign_fails_the_check(passive):
    wrong = panda.panda_contact(react=True, lift=-0.05)  # pushes the hand into the table
    with pytest.raises(AssertionError):
        _reacted(wrong, passive)


def _push(f, sensors, K_I=100.0, t_final=1.0):
    """The PD-held Panda pushed at the hand by F from t = 0.1 s; (r at the end, J^T F there)."""
    x0 = arms.static_equilibrium(f, panda.Q_START)
    gains = np.array([300.0] * 7 + [40.0] * 7)
    F = np.array([10.0, -5.0, -20.0, 0.0, 0.0, 0.0])
    ctl = SampledReaction(f, lambda t, y, q_d: f.pd_regulator(y, np.concatenate([q_d, gains])), panda.Q_START, K_I,
                          np.inf, 1e-3)
    run = simulate(f, t_final, x0, ctl, mode="sampled", substeps=10, sensors=sensors,
                   tau_ext=lambda t, x: np.concatenate([F if t >= 0.1 else np.zeros(6), np.zeros(7)]))
    return ctl.log["r"][-1], f.jacobian_panda_hand_tcp(run.states[-1]).T @ F


def test_encoder_residual_tends_to_J_transpose_F_as_the_counts_grow(f):
    """Relative error of r against J^T F in the steady push, 2^10 to 2^22 counts, alpha-beta at 500 rad/s as in
    panda_contact (with 200 rad/s in the PD's feedback the pushed arm keeps a 0.16 rad/s oscillation of its elastic
    joints, which biases r by 0.6 % whatever the counts)."""
    errors = []
    for counts in (2**10, 2**14, 2**18, 2**22):
        r, JF = _push(f, arms.encoders(f, counts, "alpha-beta", 500.0))
        errors.append(np.abs(r - JF).max() / np.abs(JF).max())
    assert all(b < a for a, b in zip(errors, errors[1:])), errors  # each 16x finer encoder does better
    assert errors[-1] < 5e-3 and errors[0] > 100 * errors[-1], errors  # measured 2.9, 0.53, 0.023, 0.0018
    r, JF = _push(f, None)  # true state, sampled: the limit
    assert np.abs(r - JF).max() < 1e-4 * np.abs(JF).max()


def test_momentum_residual_per_joint_is_the_generated_residual_update(f):
    """MomentumResidual on an arm: r per joint, rho from residual_update (no second implementation)."""
    x = arms.static_equilibrium(f, panda.Q_START)
    x[14:] = np.linspace(-0.3, 0.3, 14)
    u = np.linspace(1.0, 7.0, 7)
    res = MomentumResidual(f, 100.0, 1e-3)
    res.reset(x)
    assert np.array_equal(res.value(x), np.zeros(7))
    r0 = res.update(x, u)
    out = f.residual_update(x, u, np.concatenate([f.momentum(x), [100.0, 1e-3]]))
    assert r0.shape == (7,) and np.array_equal(r0, out[:7]) and np.array_equal(res.obs[:7], out[7:])


def test_a_threshold_that_is_not_a_positive_number_is_refused(f):
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="panda_saft: the detection threshold must be a number > 0"):
            SampledReaction(f, lambda t, y, q_d: np.zeros(7), panda.Q_START, 100.0, bad)


def test_the_reaction_acts_from_the_sample_after_the_detection(f):
    seen = []
    gains = np.array([300.0] * 7 + [40.0] * 7)

    def law(t, y, q_d):
        seen.append((t, q_d.copy()))
        return f.pd_regulator(y, np.concatenate([q_d, gains]))

    moved = panda.Q_START + 0.01
    ctl = SampledReaction(f, law, panda.Q_START, 100.0, 1.0, 1e-3, reaction=lambda q, r: moved)
    F = np.array([0.0, 0.0, -30.0, 0.0, 0.0, 0.0])
    simulate(f, 0.05, arms.static_equilibrium(f, panda.Q_START), ctl, mode="sampled", substeps=10,
             sensors=arms.encoders(f, 2**18, "alpha-beta", 500.0),
             tau_ext=lambda t, x: np.concatenate([F if t >= 0.01 else np.zeros(6), np.zeros(7)]))
    k = int(np.argmax(np.abs(np.array(ctl.log["r"])).max(axis=1) > 1.0))  # the detection sample
    assert 0.01 < ctl.detected_at == seen[k][0] < 0.05
    assert np.array_equal(seen[k][1], panda.Q_START) and np.array_equal(seen[k + 1][1], moved)
