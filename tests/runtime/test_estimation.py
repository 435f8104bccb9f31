"""Chapter 9: the estimator's building blocks against closed forms, and the scenarios' acceptance."""

from __future__ import annotations

import math
import re
from dataclasses import replace

import numpy as np
import pytest

import generated
from runtime.scenarios import estimation as es
from runtime.collision import first_order_filter
from runtime.estimation import (
    EstimatorError, FlexibilityResidual, KinematicKalmanFilter, OddPolynomial, RLS, SecondOrderResidual, Separable,
    mse_msrep,
)
from runtime.controllers import FeedbackLinearization
from runtime.estimated_fbl import EstimatedFBL
from runtime.references import Constant, Logistic
from runtime.stiffness_estimation import EstimatorSettings, StiffnessEstimator


# ------------------------------------------------------------------------------------ closed forms


def test_odd_polynomial_matches_9_35_to_9_38():
    rng = np.random.default_rng(1)
    n = 5
    alpha, phi = rng.normal(size=n), 0.37
    h = np.arange(1, n + 1)
    expected = [  # (9.35)-(9.38) with the coefficient polynomials of equations.md
        np.sum(alpha * phi ** (2 * h - 1)),
        np.sum(alpha * (2 * h - 1) * phi ** (2 * h - 2)),
        np.sum((alpha * (4 * h**2 - 6 * h + 2) * phi ** (2 * h - 3))[1:]),
        np.sum((alpha * (8 * h**3 - 24 * h**2 + 22 * h - 6) * phi ** (2 * h - 4))[1:]),
    ]
    np.testing.assert_allclose(OddPolynomial(n).derivatives(alpha, phi), expected, rtol=1e-13)


def test_separable_basis_is_l_times_h_and_its_phi_derivatives():
    rng = np.random.default_rng(2)
    n, m = 3, 3
    a, b = rng.normal(size=n), rng.normal(size=m)
    eta = np.outer(b, a).reshape(-1)  # eta_{i,j} = alpha_i beta_j (9.21), ordered as (9.23)
    basis = Separable(n, m)
    tc, phi, d = 1.3, 0.21, 1e-5
    lc = b @ tc ** np.arange(m)

    def h(x):
        return a @ x ** (2 * np.arange(n) + 1.0)

    assert basis.regressor(tc, phi) @ eta == pytest.approx(lc * h(phi), rel=1e-13)
    tau, sigma, dsigma, _ = basis.derivatives(eta, tc, phi)
    assert tau == pytest.approx(lc * h(phi), rel=1e-13)
    assert sigma == pytest.approx(lc * (h(phi + d) - h(phi - d)) / (2 * d), rel=1e-8)
    assert dsigma == pytest.approx(lc * (h(phi + d) - 2 * h(phi) + h(phi - d)) / d**2, rel=1e-5)


def test_rls_recovers_exact_parameters_and_the_stability_factor_meets_9_27():
    rng = np.random.default_rng(3)
    basis, truth = OddPolynomial(3), np.array([2.0, -0.5, 0.3])
    plain, enhanced = RLS(3, 1e6), RLS(3, 1e6, c=1e-2)
    phis = rng.uniform(-1, 1, 400)
    for phi in phis:
        F = basis.regressor(phi)
        rho = F @ enhanced.P @ F
        plain.update(F, F @ truth)
        enhanced.update(F, F @ truth)
        a = enhanced.a
        assert a / (1 + rho - a * rho) == pytest.approx(1e-2, rel=1e-12)  # (9.27), met with equality by (9.28)
    assert plain.a == 1.0
    # plain RLS is the regularized batch least squares (P(0)^-1 + sum F F^T)^-1 sum F y
    Fs = np.array([basis.regressor(phi) for phi in phis])
    batch = np.linalg.solve(np.eye(3) / 1e6 + Fs.T @ Fs, Fs.T @ (Fs @ truth))
    np.testing.assert_allclose(plain.alpha, batch, rtol=1e-8)
    np.testing.assert_allclose(plain.alpha, truth, rtol=1e-4)
    np.testing.assert_allclose(enhanced.alpha, truth, rtol=2e-3)  # slower, as Sect. 9.7 says
    assert np.allclose(enhanced.P, enhanced.P.T) and np.linalg.eigvalsh(enhanced.P).min() > 0


def test_first_order_residual_filters_the_flexibility_torque_noise_free():
    """(9.2)-(9.3): r_e' = K_I (tau_e - r_e), here from true motor velocities, started away from rest."""
    f = generated.load("vsa2")
    T, K_I, n = 1e-3, 300.0, 3000
    x = np.array([0.1, -0.5, 0.6, 0.3, -0.2, 0.4])  # not at rest: the residual must still start at 0
    res = FlexibilityResidual(f.module.PARAMS["B"], 0.02, K_I, T, hold=True)
    step = np.array([T / 10, 10.0])
    p = {"D_theta": 0.02}
    r, te, u = np.empty(n), np.empty(n), np.zeros(2)
    for k in range(n):
        te[k] = f.flexibility_torque(x, p=p)[0]
        r[k] = res.update(u[0], x[1], x[4])  # hold: the torque applied since the last sample
        u = np.array([0.05 * math.sin(3 * k * T), -0.04 * math.cos(2 * k * T)])
        x = f.rk4(x, u, step, p=p)
    # the Tustin filter K_I/(s + K_I) of the sampled tau_e, and the continuous one after the first samples
    g = T * K_I / (2 + T * K_I)
    tustin = np.zeros(n)
    for k in range(1, n):
        tustin[k] = (1 - 2 * g) * tustin[k - 1] + g * (te[k] + te[k - 1])
    peak = np.abs(te).max()
    assert np.abs(r - tustin).max() < 1e-4 * peak
    cont = first_order_filter(np.arange(n) * T, te, K_I)
    assert np.abs(r - cont)[20:].max() < 1e-3 * peak
    assert np.abs(r - te)[500:].max() < 0.05 * np.abs(te).max()  # and it follows tau_e


def test_second_order_residual_has_the_dynamics_of_9_5():
    """r'' = K_1 (tau_e - r) - K_2 r' from positions only: a motor at rest with tau = 0 sees a torque step
    through the Tustin-discretized second-order filter; compare with the exact step response."""
    B, D, K1, K2, T = 1e-2, 1e-3, 400.0, 20.0, 1e-4
    res = SecondOrderResidual(B, D, K1, K2, T)
    # Motor driven by a flexibility torque step tau_e = 0.1 with tau = 0: B theta'' + D theta' = 0.1.
    t = np.arange(10000) * T
    a = 0.1 / D
    theta = a * (t - B / D * (1 - np.exp(-D / B * t)))
    r = np.array([res.update(0.0, th) for th in theta])
    wn, zeta = math.sqrt(K1), K2 / (2 * math.sqrt(K1))
    wd = wn * math.sqrt(1 - zeta**2)
    exact = 0.1 * (1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t)))
    assert np.abs(r - exact).max() < 2e-3 * 0.1
    assert r[-1] == pytest.approx(0.1, rel=1e-3)


def test_kalman_filter_beats_finite_differences_at_low_speed():
    """At a speed below one count per sample, the MKKF's velocity error is smaller than the finite
    differences of the same quantized encoder signal."""
    T, counts = 1e-3, 4096
    res = 2 * math.pi / counts
    t = np.arange(5000) * T
    x, v = 0.2 * np.sin(2 * t), 0.4 * np.cos(2 * t)  # |v| <= 0.4 rad/s < w_s = 1.53 rad/s
    z = np.floor(x / res) * res
    kf = KinematicKalmanFilter(T, counts, V_a=10.0)
    kf.reset(z[0], v[0])
    vk = np.array([kf.update(zk)[1][0] for zk in z])
    fd = np.concatenate([[v[0]], np.diff(z) / T])
    e_kf, e_fd = np.sqrt(np.mean((vk - v)[500:] ** 2)), np.sqrt(np.mean((fd - v)[500:] ** 2))
    assert e_kf < 0.1 * e_fd, (e_kf, e_fd)


def test_mse_msrep_closed_form():
    mse, msrep = mse_msrep([2.0, 4.0], [1.0, 5.0])
    assert mse == 1.0 and msrep == pytest.approx(100 * (0.25 + 0.0625) / 2)


# ------------------------------------------------------------------------------------ bad input


@pytest.mark.parametrize("make, match", [
    (lambda: FlexibilityResidual(1e-2, 0.0, 0.0, 1e-3), "K_I must be"),
    (lambda: FlexibilityResidual(1e-2, 0.0, -5.0, 1e-3),
     r"FlexibilityResidual: K_I must be a finite number > 0, got -5.0 \(the residual is the filter K_I/\(s \+ K_I\)"),
    (lambda: FlexibilityResidual(0.0, 0.0, 300.0, 1e-3), r"FlexibilityResidual: B \(motor inertia\) must be"),
    (lambda: FlexibilityResidual(1e-2, 0.0, 300.0, 0.0), "FlexibilityResidual: period must be"),
    (lambda: FlexibilityResidual(1e-2, -0.1, 300.0, 1e-3),
     r"FlexibilityResidual: D \(motor damping\) must be finite and >= 0, got -0.1"),
    (lambda: SecondOrderResidual(0.0, 0.0, 400.0, 40.0, 1e-3), r"SecondOrderResidual: B \(motor inertia\) must be"),
    (lambda: SecondOrderResidual(1e-2, 0.0, 400.0, 40.0, -1e-3), "SecondOrderResidual: period must be"),
    (lambda: SecondOrderResidual(1e-2, 0.0, 0.0, 40.0, 1e-3), "SecondOrderResidual: K_1 must be"),
    (lambda: SecondOrderResidual(1e-2, -0.1, 400.0, 40.0, 1e-3),
     r"SecondOrderResidual: D \(motor damping\) must be finite and >= 0, got -0.1"),
    (lambda: RLS(3, 1e6, c=0.0), r"c must be in \(0, 1\]"),
    (lambda: RLS(3, 1e6, c=1.5), r"c must be in \(0, 1\]"),
    (lambda: RLS(2, np.array([[1.0, 2.0], [2.0, 1.0]])), "positive definite"),
    (lambda: RLS(2, -1.0), "positive definite"),
    (lambda: OddPolynomial(0), "order n must be an integer >= 1"),
    (lambda: Separable(2, 0), "order m must be an integer >= 1"),
    (lambda: KinematicKalmanFilter(1e-3, 4096, V_min=1e-3, V_max=1e-5), "V_min"),
    (lambda: SecondOrderResidual(1e-2, 0.0, 10.0, 0.0, 1e-3), "SecondOrderResidual: K_2 must be"),
])
def test_bad_parameters_are_rejected(make, match):
    with pytest.raises(EstimatorError, match=match):
        make()


def test_zero_damping_is_accepted_and_the_default_is_the_thesis_trapezoid():
    """D = 0 is a valid motor damping for both residuals; FlexibilityResidual's default integrates the
    torque with the trapezoid of (9.3), (tau(k) + tau(k-1))/2, not the zero-order hold."""
    SecondOrderResidual(1e-2, 0.0, 400.0, 40.0, 1e-3)
    FlexibilityResidual(1e-2, 0.0, 300.0, 1e-3)
    taus = np.sin(np.arange(50) * 0.3)
    out = {}
    for key, kw in (("default", {}), ("trapezoid", {"hold": False}), ("hold", {"hold": True})):
        r = FlexibilityResidual(1e-2, 0.02, 300.0, 1e-3, **kw)
        out[key] = [r.update(t, 0.1, 0.0) for t in taus]
        assert r.value == out[key][-1]
    assert out["default"] == out["trapezoid"] and np.abs(np.subtract(out["hold"], out["trapezoid"])).max() > 1e-3


def test_nan_stops_with_a_clear_error_and_leaves_the_state_untouched():
    f = generated.load("vsa2")
    counts = dict.fromkeys(("q", "theta1", "theta2"), 4096)
    est, twin = (StiffnessEstimator(f, counts) for _ in range(2))
    rng = np.random.default_rng(4)
    samples = [(rng.normal(0, 0.05, 3), rng.normal(0, 0.01, 2)) for _ in range(50)]
    for z, tau in samples[:25]:
        est.update(z, tau)
        twin.update(z, tau)
    with pytest.raises(EstimatorError, match="non-finite"):
        est.update(samples[25][0], np.array([np.nan, 0.0]))
    with pytest.raises(EstimatorError, match="non-finite"):
        est.update(np.array([0.0, np.nan, 0.0]), samples[25][1])
    for z, tau in samples[25:]:
        a, b = est.update(z, tau), twin.update(z, tau)
    assert a == b and np.array_equal(est.rls[0].P, twin.rls[0].P)


def test_estimator_names_missing_encoders_and_modes():
    f = generated.load("awas")
    with pytest.raises(EstimatorError, match="awas: counts_per_rev needs every position encoder.*theta_c"):
        StiffnessEstimator(f, {"q": 4096, "theta": 4096})
    with pytest.raises(EstimatorError, match="mode must be one of"):
        StiffnessEstimator(f, {"q": 1, "theta": 1, "theta_c": 1}, mode="oracle")


# ------------------------------------------------------------------------------------ scenarios


@pytest.fixture(scope="module")
def vsa2_run():
    return es.vsa2_estimation()


@pytest.fixture(scope="module")
def awas_run():
    return es.awas_estimation()


@pytest.mark.slow
@pytest.mark.parametrize("which", ["vsa2_run", "awas_run"])
def test_residual_msrep_below_1_percent_and_model_sensor_below_residual(which, request):
    run = request.getfixturevalue(which)
    s = {m: v[1] for m, v in run.scores().items()}
    # MSREP (9.33) of the residual mode, measured 0.027 % (vsa2) and 0.10 % (awas); the thesis asks < 1 %
    assert s["residual"] < {"vsa2_run": 0.1, "awas_run": 0.3}[which], s
    assert s["model"] < s["residual"] and s["sensor"] < s["residual"] * 1.05, s
    assert run.record.stiffness.min() > 0


@pytest.mark.slow
@pytest.mark.parametrize("which", ["vsa2_run", "awas_run"])
def test_estimation_is_excited_and_beats_the_best_constant_tenfold(which, request):
    """Issue 16: the true stiffness moves >= 30 % over the scoring window, and the RESIDUAL MSREP is >= 10x below
    that of the best constant estimate, the window mean of the true stiffness (computed here from the record)."""
    run = request.getfixturevalue(which)
    rec, w = run.record, run.record.time >= run.case.window
    sigma = rec.stiffness[w]
    assert sigma.max() - sigma.min() >= 0.3 * sigma.min(), (sigma.min(), sigma.max())
    constant = 100 * np.mean(((sigma - sigma.mean()) / sigma) ** 2)
    residual = 100 * np.mean(((sigma - run.estimates["residual"][w]) / sigma) ** 2)
    assert residual * 10 <= constant, (residual, constant)
    m = run.metrics()  # what metrics.json carries: both numbers, over the window and from k = 0 (9.32)-(9.33)
    assert m["constant_msrep_percent"] == pytest.approx(constant)
    assert m["residual_msrep_percent"] == pytest.approx(residual)
    assert m["constant_over_residual_msrep"] >= 10 and m["stiffness_variation_percent"] >= 30, m
    full = 100 * np.mean(((rec.stiffness - run.estimates["residual"]) / rec.stiffness) ** 2)
    assert m["residual_msrep_percent_from_0"] == pytest.approx(full) and full > residual  # learning phase included
    for mode in ("model", "sensor", "residual", "constant"):
        assert {f"{mode}_mse", f"{mode}_mse_from_0", f"{mode}_msrep_percent_from_0"} <= set(m), m


@pytest.mark.slow
def test_mkkf_deflections_and_velocity_beat_the_numerical_derivative(vsa2_run, tmp_path):
    """Figs. 9.2 and 9.6, their data: the MKKF deflections follow the true ones within a few encoder counts, and
    the MKKF velocity is far closer to the true one than the backward difference of the encoder it replaces."""
    run, rec = vsa2_run, vsa2_run.record
    phi, phi_hat = run.deflections()
    np.testing.assert_array_equal(phi, rec.states[:, :1] - rec.states[:, 1:3])
    count = 2 * math.pi / 4096
    assert np.abs(phi_hat - phi)[rec.time >= 0.1].max() < 4 * count
    T = run.case.settings.period
    numerical = run.numerical_velocity()
    np.testing.assert_allclose(numerical[1:], (rec.encoders[1:] - rec.encoders[:-1]) / T, rtol=1e-12)
    true = rec.states[:, 3:]

    def rms(e):
        return float(np.sqrt(np.mean(e**2)))

    assert rms(numerical - true) > 20 * rms(run.velocity - true)
    run.write(tmp_path, False, "")
    header = (tmp_path / "estimation.csv").read_text().splitlines()[0].split(",")
    assert {"phi1 [rad]", "phi1_mkkf [rad]", "dtheta1_numerical [rad/s]", "dtheta1_mkkf [rad/s]",
            "sigma_residual [N m/rad]"} <= set(header)


@pytest.mark.slow
def test_stability_factor_a_k_of_9_28_stays_in_c_1_and_dips_at_small_deflections(awas_run):
    """Fig. 9.9, its data: a(k) = (c + c rho)/(1 + c rho) lies in [c, 1) (9.27)-(9.28), and its low values come
    where the AwAS deflection is near zero (a poorly exciting regressor), as Sect. 9.7 says. The Python estimator
    reports a(k); its stiffness is the C one's."""
    case, rec = awas_run.case, awas_run.record
    res = StiffnessEstimator(generated.load("awas"), case.measurement.counts_per_rev, case.settings, mode="residual",
                             p=case.p).run(rec.encoders, rec.torques)
    a, c = res["factor"][:, 0], case.settings.c
    np.testing.assert_allclose(res["stiffness"], awas_run.estimates["residual"], rtol=1e-9, atol=1e-9)
    assert np.all(a >= c * (1 - 1e-12)) and np.all(a < 1)
    phi = np.abs(awas_run.deflections()[0][:, 0])
    assert np.median(a[phi < 0.2 * phi.max()]) < 0.2 * np.median(a[phi > 0.5 * phi.max()])


@pytest.mark.slow
def test_awas_rls_fit_error_is_the_stiffness_times_the_encoder_limited_deflection_error(awas_run):
    """Issue 16 item 3 (Fig. 9.7): the AwAS RLS fit f(phi_hat, eta) is ~9x worse in rms than the raw residual
    because it is evaluated at the MKKF deflection: phi ~ 1e-3 rad is about one 4096-count step, and sigma
    (115-166 N m/rad) times the deflection error accounts for the whole fit error; a 16x finer encoder on q and
    theta shrinks the fit error accordingly. The stiffness estimate is not affected (MSREP 0.1 %)."""
    m = awas_run.metrics()
    assert m["fit_error_rms_Nm"] > 5 * m["residual_error_rms_Nm"]
    assert m["fit_error_from_deflection_rms_Nm"] == pytest.approx(m["fit_error_rms_Nm"], rel=0.2)
    assert m["deflection_error_rms_rad"] < 2 * math.pi / 4096
    base = awas_run.case
    enc = {**base.measurement.counts_per_rev, "q": 65536, "theta": 65536}
    fine = es.estimate(replace(base, measurement=replace(base.measurement, counts_per_rev=enc)), modes=("residual",))
    assert fine.metrics()["fit_error_rms_Nm"] < 0.3 * m["fit_error_rms_Nm"]


@pytest.mark.slow
def test_awas_is_poorly_excited(awas_run):
    phi = awas_run.record.states[:, 0] - awas_run.record.states[:, 1]
    assert 3e-4 < np.abs(phi).max() < 5e-3  # deflection of order 1e-3 rad


@pytest.mark.slow
def test_enhanced_rls_stays_bounded_where_plain_rls_drifts():
    """Poor excitation (AwAS), the same large P(0) = 1e8: plain RLS (c = 1) against the enhanced one."""
    base = es.CASES["awas"]()
    rec = es.record(base)
    err = {}
    for c in (1.0, 1e-5):
        case = replace(base, settings=replace(base.settings, P0=1e8, c=c))
        est = es.estimate(case, rec, ("residual",)).estimates["residual"]
        err[c] = np.abs(est / rec.stiffness - 1)[rec.time >= 1.0].max()
    assert err[1e-5] < 0.1 and err[1.0] > 5 * err[1e-5], err


def test_settings_reach_the_estimator():
    f = generated.load("awas")
    est = StiffnessEstimator(f, {"q": 4096, "theta": 4096, "theta_c": 1024}, EstimatorSettings(n=6, m=3))
    assert est.rls[0].n == 18 and est.serial and len(est.residuals) == 1
    assert est.residuals[0].B == f.module.PARAMS["B"]


def test_antagonistic_terms_from_transmissions_equal_the_generated_drift_and_decoupling():
    """(6.5)-(6.9) written on (tau_ei, sigma_i, sigma_i', sigma_i'') alone, fed the model's own
    transmission quantities, reproduce the generated z(x), b(x) and A(x) of the VSA-II."""
    from runtime.estimated_fbl import antagonistic_terms

    f = generated.load("vsa2")
    P = f.module.PARAMS
    rng = np.random.default_rng(5)
    for _ in range(5):
        q, phi1, phi2 = rng.uniform(-1, 1), rng.uniform(0.3, 1.0), -rng.uniform(0.3, 1.0)
        x = np.array([q, q - phi1, q - phi2, *rng.normal(0, 1, 3)])
        A, te = f.decoupling_matrix(x), f.flexibility_torque(x)
        grad, hess = f.stiffness_gradient(x), f.stiffness_hessian(x)
        sig = A[0] * P["M"] * P["B"]  # row 1 of (6.9) is (sigma_1, sigma_2)/(M B)
        trans = [[te[i], sig[i], -grad[1 + i], hess[1 + i, 1 + i]] for i in range(2)]  # d/d theta_i = -d/d phi_i
        z, b, Ah = antagonistic_terms(x, trans, P)
        np.testing.assert_allclose(z, f.linearizing_coordinates(x), rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(b, f.drift(x), rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(Ah, A, rtol=1e-10)


@pytest.mark.slow
def test_closed_loop_on_the_estimates_tracks_with_bounded_error_and_a_regular_A():
    """Sect. 9.9: feedback linearization fed only the estimated transmissions (no transmission model)."""
    run = es.vsa2_estimated_fbl()
    m = run.metrics()
    assert m["q_error_max_rad"] < 0.1 and m["q_error_final_rad"] < 0.02, m
    assert m["sigma_rel_error_final"] < 0.05 and m["estimate_rel_error_final"] < 0.05, m
    f = generated.load("vsa2")
    det = np.linalg.det(f.batch("decoupling_matrix", run.result.states[run.fbl_on]))
    nominal = abs(np.linalg.det(f.decoupling_matrix(np.array(f.module.NOMINAL_STATE))))
    assert np.abs(det).min() > 0.1 * nominal and m["det_A_min_abs"] > 0.1 * nominal


@pytest.mark.slow
def test_coarser_encoders_degrade_the_residual_estimate_and_constant_small_factors_learn_slowly():
    """Figs. 9.10-9.12 in miniature: the AwAS RESIDUAL MSREP grows from 4096 to 256 counts/rev, and a
    constant stability factor of 1e-5 learns far slower than the time-varying one (9.28)."""
    base = es.CASES["awas"]()
    msrep = {}
    for c in (256, 4096):
        enc = {**base.measurement.counts_per_rev, "q": c, "theta": c}
        case = replace(base, measurement=replace(base.measurement, counts_per_rev=enc))
        msrep[c] = es.estimate(case, modes=("residual",)).scores()["residual"][1]
    assert msrep[256] > 5 * msrep[4096], msrep
    slow = es.estimate(replace(base, settings=replace(base.settings, factor=1e-5)), modes=("residual",))
    assert slow.scores()["residual"][1] > 10 * msrep[4096]


def test_an_arm_is_refused_with_the_decentralized_recipe():
    from runtime.c_estimator import CStiffnessEstimator

    f = generated.load("arm2_elastic")
    for cls in (StiffnessEstimator, CStiffnessEstimator):
        with pytest.raises(EstimatorError, match="per joint"):
            cls(f, {})


@pytest.mark.parametrize("block, args, what", [
    (lambda: FlexibilityResidual(0.01, 0.02, 300.0, 1e-3), (0.1, 0.2, 0.3), "input (tau, theta, dtheta)"),
    (lambda: SecondOrderResidual(0.01, 0.02, 400.0, 40.0, 1e-3), (0.1, 0.2), "input (tau, theta)"),
    (lambda: RLS(2, 1e3), (np.array([0.5, -0.4]), 0.3), "regressor or measurement"),
    (lambda: KinematicKalmanFilter(1e-3, [4096, 1024]), (np.array([0.1, 0.2]),), "encoder reading"),
])
def test_each_block_refuses_a_non_finite_value_in_every_input(block, args, what):
    """Every argument of every block's update() is checked (the message names the block and the input),
    and the refused sample changes nothing: the next valid sample gives what a fresh twin gives."""
    for i in range(len(args)):
        for arg_bad in (np.nan, np.inf):
            b, twin = block(), block()
            bad = list(args)
            bad[i] = np.where(np.arange(np.size(args[i])) == 0, arg_bad, args[i]) if np.ndim(args[i]) else arg_bad
            with pytest.raises(EstimatorError, match=rf"{type(b).__name__}: non-finite {re.escape(what)}"):
                b.update(*bad)
            np.testing.assert_array_equal(b.update(*args), twin.update(*args))


# ------------------------------------------------------------------ issue 26: the thesis as printed, beside ours


def test_printed_precharge_loads_the_nominal_preload_and_the_loop_reports_where_it_diverges():
    """Sect. 9.9 as printed: -+1.2 N m held for 0.1 s loads phi_i to +-0.807 rad, but leaves the motors at
    15.8 rad/s and the estimator (100 samples of mostly motor-inertia torque) with sigma_hat < 0; the run stops
    and the variant reports it instead of a traceback."""
    run = es.vsa2_estimated_fbl_printed()
    m = run.metrics()
    pre = ~run.fbl_on
    np.testing.assert_array_equal(run.result.inputs[pre], np.tile([-1.2, 1.2], (pre.sum(), 1)))  # held, not swept
    assert m["fbl_start_s"] == pytest.approx(0.1)
    np.testing.assert_allclose(m["precharge_end_deflection_rad"], [0.807, -0.807], atol=5e-3)
    np.testing.assert_allclose(np.abs(m["precharge_end_motor_velocity_rad_s"]), 15.75, atol=0.1)
    assert m["precharge_end_sigma_hat"] < 0 < m["precharge_end_sigma"]
    assert m["completed"] is False and 0.1 < m["stopped_at_s"] < 0.2, m
    f = generated.load("vsa2")
    with pytest.raises(EstimatorError, match="profile must be 'sweep'.*'step'"):
        tracking = FeedbackLinearization(f, Logistic(0.0, 1.0, 10.0, 2.0), Constant(3.5))
        EstimatedFBL(tracking, dict.fromkeys(("q", "theta1", "theta2"), 4096), profile="ramp")


@pytest.mark.slow
def test_printed_vsa2_excitation_hardly_moves_sigma_and_a_constant_beats_the_estimators():
    """Table 9.1 as printed (from rest, 10 N mm, 4059 counts): sigma moves about 1 %, every mode is far below the
    thesis' 1 %, and the best constant is lower still; 4059 against 4096 counts changes RESIDUAL by < 5 %."""
    runs = {k: es.estimate(make(), modes=("residual",)) for k, make in es.PRINTED["vsa2"].items() if "rest, 10" in k}
    (printed, at_4096) = runs.values()
    assert printed.case.measurement.counts_per_rev["q"] == 4059 and not printed.case.hold
    m = printed.metrics()
    assert m["stiffness_variation_percent"] < 2 and m["residual_msrep_percent"] < 0.05, m
    assert m["constant_msrep_percent"] < m["residual_msrep_percent"], m
    assert at_4096.scores()["residual"][1] == pytest.approx(m["residual_msrep_percent"], rel=0.05)


@pytest.mark.slow
def test_at_256_counts_sensor_and_residual_are_bounded_by_the_deflection_quantization(vsa2_run):
    """Fig. 9.11, deviation 4: at 256 counts SENSOR is not better than RESIDUAL because both fit against the MKKF
    deflection, 1/3 count (8.6e-3 rad) rms off; an exact torque (noise-free sensor) does no better, and MODEL,
    whose torque is evaluated at that same deflection, is 5x better than both."""
    rec = vsa2_run.record
    base = vsa2_run.case
    case = replace(base, measurement=replace(base.measurement, counts_per_rev=dict.fromkeys(("q", "theta1", "theta2"),
                                                                                          256)))
    coarse = es.measure("vsa2", (rec.time, rec.states, rec.inputs, rec.stiffness, rec.flexibility), case.measurement)
    run = es.estimate(case, coarse)
    s = {m: v[1] for m, v in run.scores().items()}
    exact = es.estimate(case, replace(coarse, sensed=rec.flexibility), ("sensor",)).scores()["sensor"][1]
    assert s["model"] * 5 < min(s["sensor"], s["residual"]), s
    assert exact == pytest.approx(s["sensor"], rel=0.05), (exact, s)  # not the sensor noise
    assert run.metrics()["deflection_error_rms_rad"] > 0.25 * 2 * math.pi / 256


@pytest.mark.slow
@pytest.mark.parametrize("which, ratio", [("vsa2_run", 40), ("awas_run", 12)])
def test_fig_9_3_total_flexibility_and_fig_9_6_ratio(which, ratio, request, tmp_path):
    """Fig. 9.3: the total flexibility torque is the sum over the transmissions, in the CSV for the VSA-II; Fig. 9.6:
    the backward difference's rms error on the motor velocity is 52x (VSA-II) and 17x (AwAS) the MKKF's."""
    run = request.getfixturevalue(which)
    tot, rec = run.total_flexibility(), run.record
    np.testing.assert_allclose(tot["true"], rec.flexibility.sum(1))
    np.testing.assert_allclose(tot["residual"], run.residual.sum(1))
    m = run.metrics()
    true = rec.states[:, rec.states.shape[1] // 2 + 1]
    numerical = np.sqrt(np.mean((run.numerical_velocity()[:, 1] - true) ** 2))
    assert m["motor_numerical_velocity_error_rms"] == pytest.approx(numerical)
    assert m["numerical_over_mkkf_velocity_error"] > ratio, m
    if which == "vsa2_run":
        run.write(tmp_path, False, "")
        header = (tmp_path / "estimation.csv").read_text().splitlines()[0].split(",")
        assert {"tau_e_total [N m]", "tau_e_total_fit [N m]", "tau_e_total_residual [N m]"} <= set(header)


def test_encoder_offset_moves_where_the_floor_steps_fall():
    """Measurement.encoder_offset (vsa2_encoder_offsets): the reading is floor((x + o) / d) d - o with o the offset
    times one count d, per encoder; offset 0 is the plain floor."""
    d = 2 * math.pi / 256
    X = np.zeros((5, 6))
    X[:, :3] = np.array([0.0, 0.3, 0.6, 0.9, 1.2])[:, None] * d * np.array([1.0, -2.0, 3.0])
    true_motion = (np.arange(5) * 1e-3, X, np.zeros((5, 2)), np.zeros(5), np.zeros((5, 2)))
    meas = es.Measurement(dict.fromkeys(("q", "theta1", "theta2"), 256), 0.0, 0.0)
    plain = es.measure("vsa2", true_motion, meas).encoders
    np.testing.assert_allclose(plain, np.floor(X[:, :3] / d) * d, atol=1e-12)
    moved = es.measure("vsa2", true_motion, replace(meas, encoder_offset=0.5)).encoders
    np.testing.assert_allclose(moved, np.floor(X[:, :3] / d + 0.5) * d - 0.5 * d, atol=1e-12)
    assert not np.allclose(moved, plain)


@pytest.mark.parametrize("make", [es._vsa2, es._awas])
def test_model_mode_in_c_equals_the_python_model_mode(make):
    """estimate() runs MODEL as the C SENSOR mode fed the generated flexibility torque at the MKKF state; on 2 s of
    the scenario record it equals the Python StiffnessEstimator's MODEL mode (9.31) to 1e-10."""
    case = replace(make(), duration=2.0)
    rec = es.record(case)
    fast = es.estimate(case, rec, ("model", "residual"))
    assert list(fast.estimates) == ["model", "residual"]
    ref = StiffnessEstimator(generated.load(case.model), case.measurement.counts_per_rev, case.settings,
                             mode="model", p=case.p or None).run(rec.encoders, rec.torques)
    scale = np.abs(ref["stiffness"]).max()
    np.testing.assert_allclose(fast.estimates["model"], ref["stiffness"], rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(fast.fits["model"], ref["transmissions"][:, :, 0], rtol=0, atol=1e-10 * scale)
    assert not np.allclose(fast.estimates["model"], fast.estimates["residual"])
