"""The C stiffness estimator (runtime/c/estimator.c via runtime/c_estimator.py) against the Python reference
(runtime/estimation.py, runtime/stiffness_estimation.py): every building block at seeded random inputs, the
composite estimator on recorded vsa2 and awas streams, run() == repeated update(), non-finite inputs leave
the state as it was, bad settings are refused, the library cache and its build errors."""

from __future__ import annotations

import dataclasses
import math
from functools import lru_cache

import numpy as np
import pytest
from scipy import signal

import generated
from generated import _support as support
from generated._support import BuildError, _sha256
from runtime import c_estimator as ce
from runtime.estimation import (
    RLS, EstimatorError, FlexibilityResidual, KinematicKalmanFilter, OddPolynomial, SecondOrderResidual, Separable,
)
from runtime.stiffness_estimation import EstimatorSettings, StiffnessEstimator

RTOL = 1e-12


def close(a, b, scale=None, rtol=RTOL) -> float:
    """max |a - b| / scale (default: max |b|, at least 1e-300), asserted <= rtol; returned for messages."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    s = float(np.max(np.abs(b))) if scale is None else scale
    err = float(np.max(np.abs(a - b))) / max(s, 1e-300)
    assert err <= rtol, f"relative difference {err:.3e} > {rtol:.0e}"
    return err


# ------------------------------------------------------------------------------------- building blocks


def test_kalman_filter_matches_python():
    rng = np.random.default_rng(1)
    counts = [4096, 1024, 2**16, 500]
    kw = dict(V_a=10.0, V_max=1e-5, V_min=1e-7, alpha=6.0)
    py, c = KinematicKalmanFilter(1e-3, counts, **kw), ce.CKalmanFilter(1e-3, counts, **kw)
    start = rng.normal(size=4)
    py.reset(start)
    c.reset(start)
    speeds = np.array([0.0, 0.5, 3.0, -20.0])
    for k in range(400):  # slow and fast channels: R sweeps from V_max to V_min
        z = start + speeds * k * 1e-3 + 1e-3 * rng.normal(size=4)
        x_py, v_py = py.update(z)
        x_c, v_c = c.update(z)
        close(x_c, x_py)
        close(v_c, v_py, scale=max(1.0, np.abs(v_py).max()))
    close(c.covariance, np.stack([py.p11, py.p12, py.p22], axis=1), scale=None)
    s = np.array([0.0, 1e-3, 1.0, -1e3])
    close(c.variance(s), py.variance(s))



@pytest.mark.parametrize("V_max, V_min", [(1e-5, 1e-7), (1.0, 2.0**-20), (3e-7, 3e-7), (1e300, 1e-300)])
def test_kalman_variance_bit_for_bit_across_its_saturation(V_max, V_min):
    """The C filter skips exp where (9.8) rounds to V_min (s_sat): the same bits as the full formula on both
    sides of the threshold (dense speeds around it), for equal, wide and tiny V ranges."""
    counts, alpha = [4096.0, 2.0**16], 6.0
    kw = dict(V_a=10.0, V_max=V_max, V_min=V_min, alpha=alpha)
    py, c = KinematicKalmanFilter(1e-3, counts, **kw), ce.CKalmanFilter(1e-3, counts, **kw)
    w_s = 2 * math.pi / np.array(counts) / 1e-3
    s_sat = min(math.log(4 * (V_max - V_min) / math.ulp(V_min)) + 1, 800.0) if V_max > V_min else 0.0
    ratios = np.concatenate([np.linspace(0, 2 + s_sat / alpha * 1.2, 4001), [1e3, 1e300, np.inf]])
    for r in ratios:
        for sign in (1, -1):
            a, b = c.variance(sign * r * w_s), py.variance(sign * r * w_s)
            assert a.tobytes() == b.tobytes(), (r, a, b)

@pytest.mark.parametrize("hold", [False, True])
def test_flexibility_residual_matches_python(hold):
    rng = np.random.default_rng(2)
    py, c = FlexibilityResidual(0.0073, 0.02, 300.0, 1e-3, hold=hold), ce.CFlexibilityResidual(
        0.0073, 0.02, 300.0, 1e-3, hold=hold)
    out_py, out_c = [], []
    for _ in range(500):
        tau, theta, dtheta = rng.normal(size=3) * (0.1, 1.0, 5.0)
        out_py.append(py.update(tau, theta, dtheta))
        out_c.append(c.update(tau, theta, dtheta))
    close(out_c, out_py)
    c.reset()
    py.reset()
    assert c.update(0.1, 0.2, 0.3) == py.update(0.1, 0.2, 0.3) == 0.0  # restarts at r_e = 0


def test_second_order_residual_matches_python():
    rng = np.random.default_rng(3)
    args = (0.0085, 0.001, 400.0, 40.0, 1e-3)
    py, c = SecondOrderResidual(*args), ce.CSecondOrderResidual(*args)
    theta = np.cumsum(1e-3 * rng.normal(size=600))
    tau = 0.05 * rng.normal(size=600)
    close([c.update(a, b) for a, b in zip(tau, theta)], [py.update(a, b) for a, b in zip(tau, theta)])


@pytest.mark.parametrize("n, P0, c, factor", [
    (1, 1e6, 1.0, None), (4, 1e6, 1e-5, None), (4, 1e3, 0.3, None), (12, 10.0, 1e-5, None), (6, 1e4, 1.0, 0.98),
    (5, "matrix", 1e-3, None),
])
def test_rls_matches_python(n, P0, c, factor):
    rng = np.random.default_rng(4 + n)
    if P0 == "matrix":
        A = rng.normal(size=(n, n))
        P0 = A @ A.T + n * np.eye(n)
    py, cr = RLS(n, P0, c=c, factor=factor), ce.CRLS(n, P0, c=c, factor=factor)
    truth = rng.normal(size=n)
    for _ in range(300):
        F = rng.normal(size=n)
        y = float(F @ truth) + 1e-3 * rng.normal()
        a_py, a_c = py.update(F, y), cr.update(F, y)
        close(a_c, a_py, scale=max(1.0, np.abs(a_py).max()))
    close(cr.P, py.P)
    assert cr.a == pytest.approx(py.a, rel=1e-13)
    if np.ndim(P0) == 0 and P0 >= 1e3:  # rho >> 1: a(k) ~ 1, and it did identify the parameters
        assert np.abs(cr.alpha - truth).max() < 1e-2
    cr.reset()
    assert np.all(cr.alpha == 0) and np.array_equal(cr.P, py.P0)


@pytest.mark.parametrize("n", [1, 2, 4, 6, 9])
def test_odd_polynomial_matches_python(n):
    rng = np.random.default_rng(10 + n)
    b = OddPolynomial(n)
    for phi in [0.0, -0.0, 1e-3, -0.4, 0.05, *rng.uniform(-1.5, 1.5, size=20)]:
        alpha = rng.normal(size=n) * 10.0 ** rng.uniform(-3, 3, size=n)
        close(ce.odd_regressor(n, phi), b.regressor(phi))
        scale = float(np.abs(b.derivatives(np.abs(alpha), abs(phi))).max())  # the sum of |terms|
        close(ce.odd_derivatives(n, alpha, phi), b.derivatives(alpha, phi), scale=scale)


@pytest.mark.parametrize("n, m", [(1, 1), (4, 3), (6, 3), (3, 5)])
def test_separable_matches_python(n, m):
    rng = np.random.default_rng(20 + n * m)
    b = Separable(n, m)
    for theta_c, phi in [(0.0, 0.0), (94.2, 0.01), (-3.0, -0.2), *rng.uniform(-2, 2, size=(15, 2))]:
        eta = rng.normal(size=n * m)
        close(ce.separable_regressor(n, m, theta_c, phi), b.regressor(theta_c, phi))
        scale = float(np.abs(b.derivatives(np.abs(eta), abs(theta_c), abs(phi))).max())
        close(ce.separable_derivatives(n, m, eta, theta_c, phi), b.derivatives(eta, theta_c, phi), scale=scale)


# ------------------------------------------------------------------------------- recorded streams


@lru_cache(maxsize=None)
def recording(name: str):
    """(fns, counts, settings, p, Z, TAU, TAU_E, X): quantized encoders, noisy torques, noisy sensor readings."""
    fns = generated.load(name)
    rng = np.random.default_rng(7)
    if name == "vsa2":
        counts, settings, p = {"q": 4096, "theta1": 4096, "theta2": 4096}, EstimatorSettings(), None
        x, N = np.zeros(6), 3000

        def u_of(t):
            return np.array([0.01 * math.sin(0.1 * math.pi * t), 0.01 * math.sin(0.2 * math.pi * t)])
        noise = (1e-4, 1e-4)
    else:  # awas: serial VSA, theta_c = 0.03 / b (r = 3 cm), no gravity
        b = fns.module.PARAMS["b"]
        counts, settings, p = {"q": 4096, "theta": 4096, "theta_c": 1024}, EstimatorSettings(n=6, m=3), {"g0": 0.0}
        x, N = np.array([0.0, 0.0, 0.03 / b, 0.0, 0.0, 0.0]), 3000

        def u_of(t):
            return np.array([0.3 * math.sin(0.2 * math.pi * t), 8e-3 * math.sin(0.2 * math.pi * t)])
        noise = (3e-3, 8e-5)
    pv = fns.param_vector(p)
    step = np.array([1e-4, 10.0])
    X, U = np.empty((N, 6)), np.empty((N, 2))
    for k in range(N):
        X[k], U[k] = x, u_of(k * 1e-3)
        x = fns.rk4(x, U[k], step, p=pv)
    res = 2 * np.pi / np.array([counts[s] for s in fns.module.STATE[:3]])
    Z = np.floor(X[:, :3] / res) * res
    TAU = U + rng.normal(size=U.shape) * noise
    ntr = len(fns.module.DEFLECTIONS)
    TAU_E = fns.batch("flexibility_torque", X, p=pv)[:, :ntr]
    TAU_E = TAU_E + 1e-2 * np.abs(TAU_E).max() * rng.normal(size=TAU_E.shape)
    return fns, counts, settings, p, Z, TAU, TAU_E, X


def python_reference(name: str, mode: str):
    fns, counts, settings, p, Z, TAU, TAU_E, _ = recording(name)
    est = StiffnessEstimator(fns, counts, settings, mode=mode, p=p)
    sigma, trans, states, resid = [], [], [], []
    for k in range(len(Z)):
        sigma.append(est.update(Z[k], TAU[k], TAU_E[k] if mode == "sensor" else None))
        trans.append(est.transmissions())
        states.append(est.state.copy())
        resid.append(est.residual)
    alpha = [r.alpha.copy() for r in est.rls]
    return np.array(sigma), np.array(trans), np.array(states), np.array(resid), alpha


_PY: dict = {}


def reference(name: str, mode: str):
    if (name, mode) not in _PY:
        _PY[name, mode] = python_reference(name, mode)
    return _PY[name, mode]


@pytest.mark.parametrize("name", ["vsa2", "awas"])
@pytest.mark.parametrize("mode", ["residual", "sensor"])
def test_estimator_matches_python_on_a_recording(name, mode):
    fns, counts, settings, p, Z, TAU, TAU_E, X = recording(name)
    sigma, trans, states, resid, alpha = reference(name, mode)
    est = ce.CStiffnessEstimator(fns, counts, settings, mode=mode, p=p)
    got = {"stiffness": [], "transmissions": [], "state": [], "residual": []}
    for k in range(len(Z)):
        s = est.update(Z[k], TAU[k], TAU_E[k] if mode == "sensor" else None)
        assert isinstance(s, float) and s == est.stiffness
        got["stiffness"].append(s)
        got["transmissions"].append(est.transmissions())
        got["state"].append(est.state)
        got["residual"].append(est.residual)
    scale = float(np.abs(sigma).max())
    close(got["stiffness"], sigma, scale)
    for j in range(4):  # tau_e, sigma, dsigma, d2sigma: each relative to its own range
        close(np.array(got["transmissions"])[..., j], trans[..., j])
    close(got["state"], states, scale=float(np.abs(states).max()))
    close(got["residual"], resid)
    for a_c, a_py in zip(est.alpha, alpha):
        close(a_c, a_py)
    # and the estimate means something: the true stiffness over the last second, median relative error,
    # measured 4.39 % (vsa2, residual), 3.73 % (vsa2, sensor), 10.7 % and 10.9 % (awas, whose theta_c barely
    # moves in 3 s, so l(theta_c) is ill-excited); the bounds are 1.2 x those
    true = fns.batch("stiffness", X[-1000:], p=fns.param_vector(p))
    limit = {("vsa2", "residual"): 0.053, ("vsa2", "sensor"): 0.045, ("awas", "residual"): 0.13,
             ("awas", "sensor"): 0.13}[name, mode]
    assert float(np.median(np.abs(sigma[-1000:] - true) / true)) < limit


@pytest.mark.parametrize("name, mode", [("vsa2", "residual"), ("awas", "sensor")])
def test_run_equals_repeated_update(name, mode):
    fns, counts, settings, p, Z, TAU, TAU_E, _ = recording(name)
    a = ce.CStiffnessEstimator(fns, counts, settings, mode=mode, p=p)
    b = ce.CStiffnessEstimator(fns, counts, settings, mode=mode, p=p)
    sens = mode == "sensor"
    res = a.run(Z[:1200], TAU[:1200], TAU_E[:1200] if sens else None)
    rest = a.run(Z[1200:], TAU[1200:], TAU_E[1200:] if sens else None)  # continues from the state
    one = {k: np.concatenate([res[k], rest[k]]) for k in res}
    rows = {"stiffness": [], "transmissions": [], "state": [], "residual": []}
    for k in range(len(Z)):
        rows["stiffness"].append(b.update(Z[k], TAU[k], TAU_E[k] if sens else None))
        rows["transmissions"].append(b.transmissions())
        rows["state"].append(b.state)
        rows["residual"].append(b.residual)
    for key, v in rows.items():
        assert np.array_equal(one[key], np.array(v)), key  # the same C code: bit for bit
    assert a.stiffness == b.stiffness and np.array_equal(a.transmissions(), b.transmissions())
    assert all(np.array_equal(x, y) for x, y in zip(a.alpha, b.alpha))
    close(one["stiffness"], reference(name, mode)[0])


@pytest.mark.parametrize("where", ["z0", "z2", "tau0", "tau1", "sensor0"])
def test_non_finite_input_leaves_the_state_as_it_was(where):
    fns, counts, settings, p, Z, TAU, TAU_E, _ = recording("vsa2")
    mode = "sensor" if where.startswith("sensor") else "residual"
    sens = mode == "sensor"
    clean = ce.CStiffnessEstimator(fns, counts, settings, mode=mode)
    est = ce.CStiffnessEstimator(fns, counts, settings, mode=mode)
    expected = clean.run(Z[:400], TAU[:400], TAU_E[:400] if sens else None)
    bad_k = 150
    for k in range(400):
        z, tau, te = Z[k].copy(), TAU[k].copy(), TAU_E[k].copy()
        if k == bad_k:
            {"z": z, "tau": tau, "sensor": te}[where[:-1]][int(where[-1])] = np.nan
            before = (est.state, est.transmissions(), [a.copy() for a in est.alpha])
            with pytest.raises(EstimatorError, match=r"vsa2: non-finite .*left as it was") as exc:
                est.update(z, tau, te if sens else None)
            word = {"z": "encoder reading", "tau": "motor torque", "sensor": "torque-sensor reading"}[where[:-1]]
            assert word in str(exc.value) and "nan" in str(exc.value)
            assert np.array_equal(est.state, before[0]) and np.array_equal(est.transmissions(), before[1])
            assert all(np.array_equal(x, y) for x, y in zip(est.alpha, before[2]))
        s = est.update(Z[k], TAU[k], TAU_E[k] if sens else None)  # then the valid sample itself
        assert s == expected["stiffness"][k]
    # run() stops at the bad sample with its index and the rows before it; the state is as before it
    Zb, Tb, Eb = Z[:400].copy(), TAU[:400].copy(), TAU_E[:400].copy()
    {"z": Zb, "tau": Tb, "sensor": Eb}[where[:-1]][bad_k, int(where[-1])] = np.inf
    r = ce.CStiffnessEstimator(fns, counts, settings, mode=mode)
    with pytest.raises(EstimatorError, match=f"sample {bad_k}") as exc:
        r.run(Zb, Tb, Eb if sens else None)
    assert exc.value.step == bad_k and np.array_equal(exc.value.result["stiffness"], expected["stiffness"][:bad_k])
    rest = r.run(Z[bad_k:400], TAU[bad_k:400], TAU_E[bad_k:400] if sens else None)
    assert np.array_equal(rest["stiffness"], expected["stiffness"][bad_k:])


def test_non_finite_first_sample_and_reset():
    fns, counts, settings, p, Z, TAU, *_ = recording("vsa2")
    est, ref = ce.CStiffnessEstimator(fns, counts), ce.CStiffnessEstimator(fns, counts)
    with pytest.raises(EstimatorError, match="encoder reading"):
        est.update([np.nan, 0.0, 0.0], TAU[0])  # the filter does not start from a NaN
    a = est.run(Z[:300], TAU[:300])["stiffness"]
    assert np.array_equal(a, ref.run(Z[:300], TAU[:300])["stiffness"])
    est.reset()  # residual and RLS restart, the filter at the next reading: as a fresh estimator from there
    fresh = ce.CStiffnessEstimator(fns, counts)
    assert est.stiffness == 0.0 and np.all(est.transmissions() == 0)
    after = est.run(Z[300:600], TAU[300:600])["stiffness"]
    assert np.array_equal(after, fresh.run(Z[300:600], TAU[300:600])["stiffness"])
    py = StiffnessEstimator(fns, counts)
    for k in range(300):
        py.update(Z[k], TAU[k])
    py.reset()
    close(after, [py.update(Z[k], TAU[k]) for k in range(300, 600)])


def test_unused_torque_is_checked_too():
    """awas: tau_c drives no transmission, but a NaN there is refused, as by the Python estimator."""
    fns, counts, settings, p, Z, TAU, *_ = recording("awas")
    est, py = ce.CStiffnessEstimator(fns, counts, settings, p=p), StiffnessEstimator(fns, counts, settings, p=p)
    for k in range(50):
        est.update(Z[k], TAU[k])
        py.update(Z[k], TAU[k])
    before = est.state
    for e in (est, py):
        with pytest.raises(EstimatorError, match="non-finite motor torque"):
            e.update(Z[50], [TAU[50, 0], np.nan])
    assert np.array_equal(est.state, before)
    close(est.update(Z[50], TAU[50]), py.update(Z[50], TAU[50]))
    assert est.update(Z[51], TAU[51, :1]) == pytest.approx(py.update(Z[51], TAU[51, :1]), rel=RTOL)  # one torque


@pytest.mark.parametrize("change", [{"hold": True}, {"factor": 0.995}, {"c": 1.0}, {"n": 2, "K_I": 50.0}])
def test_settings_variants_match_python(change):
    fns, counts, settings, p, Z, TAU, *_ = recording("vsa2")
    s = dataclasses.replace(settings, **change)
    est, py = ce.CStiffnessEstimator(fns, counts, s), StiffnessEstimator(fns, counts, s)
    close(est.run(Z[:1000], TAU[:1000])["stiffness"], [py.update(Z[k], TAU[k]) for k in range(1000)])
    for a_c, rls in zip(est.alpha, py.rls):
        close(a_c, rls.alpha)


def test_input_shapes_and_modes():
    fns, counts, settings, p, Z, TAU, TAU_E, _ = recording("vsa2")
    est = ce.CStiffnessEstimator(fns, counts, mode="sensor")
    with pytest.raises(EstimatorError, match="SENSOR mode needs tau_e_sensor"):
        est.update(Z[0], TAU[0])
    with pytest.raises(EstimatorError, match="SENSOR mode needs TAU_E"):
        est.run(Z[:5], TAU[:5])
    with pytest.raises(EstimatorError, match=r"z must hold one encoder position per channel \(q, theta1, theta2\)"):
        est.update(Z[0][:2], TAU[0], TAU_E[0])
    with pytest.raises(EstimatorError, match=r"Z must have shape \(N, 3\)"):
        est.run(Z[:5, :2], TAU[:5], TAU_E[:5])
    with pytest.raises(EstimatorError, match=r"TAU must have shape"):
        est.run(Z[:5], TAU[:4], TAU_E[:5])
    with pytest.raises(EstimatorError, match="tau must hold the motor torques"):
        est.update(Z[0], [0.1], TAU_E[0])
    assert est.run(Z[:0], TAU[:0], TAU_E[:0])["stiffness"].shape == (0,)
    r, ref = ce.CStiffnessEstimator(fns, counts), ce.CStiffnessEstimator(fns, counts)
    with pytest.raises(EstimatorError, match="non-finite motor torque"):  # 3 torques: the third is checked too
        r.update(Z[0], [TAU[0, 0], TAU[0, 1], np.nan])
    assert r.update(Z[0], [*TAU[0], 0.0]) == ref.update(Z[0], TAU[0])  # and nothing stale is left behind
    assert r.update(Z[1], TAU[1]) == ref.update(Z[1], TAU[1])
    for call, message in [(lambda: ce.odd_regressor(0, 0.1), "order n must be >= 1"),
                          (lambda: ce.separable_derivatives(4, 0, [], 1.0, 0.1), "order m must be >= 1"),
                          (lambda: ce.separable_regressor(11, 3, 1.0, 0.1), "too many RLS parameters"),
                          (lambda: ce.odd_derivatives(3, [1.0, 2.0], 0.1), "must have 3 entries")]:
        with pytest.raises(EstimatorError, match=message):
            call()


# ------------------------------------------------------------------------------------- configuration


@pytest.mark.parametrize("name, change, message", [
    ("vsa2", {"K_I": 0.0}, "K_I must be > 0"),
    ("vsa2", {"c": 0.0}, r"c must be in \(0, 1\]"),
    ("vsa2", {"c": 1.5}, r"c must be in \(0, 1\]"),
    ("vsa2", {"P0": -1.0}, "P\\(0\\) must be positive definite"),
    ("vsa2", {"n": 0}, "order n must be >= 1"),
    ("vsa2", {"n": 2.0}, "order n must be an integer"),
    ("awas", {"m": 0}, "order m must be >= 1"),
    ("vsa2", {"factor": 1.5}, r"stability factor must be in \(0, 1\]"),
    ("vsa2", {"V_min": 1e-4}, "V_min must not exceed V_max"),
    ("vsa2", {"period": 0.0}, "period must be a finite number > 0"),
    ("vsa2", {"V_a": math.nan}, "V_a must be a finite number > 0"),
    ("vsa2", {"alpha": -1.0}, "alpha must be a finite number > 0"),
    ("vsa2", {"n": 33}, "too many RLS parameters"),
    ("awas", {"n": 11}, "too many RLS parameters"),  # 11 * 3 > 32
])
def test_bad_settings_are_refused(name, change, message):
    fns, counts, settings, p, *_ = recording(name)
    bad = dataclasses.replace(settings, **change)
    with pytest.raises(EstimatorError, match=message) as exc:
        ce.CStiffnessEstimator(fns, counts, bad, p=p)
    assert str(exc.value).startswith(name)
    if "too many" not in message:  # the Python reference refuses it too (it has no size limit)
        with pytest.raises(EstimatorError):
            StiffnessEstimator(fns, counts, bad, p=p)


def test_bad_model_setup_is_refused():
    fns, counts, *_ = recording("vsa2")
    with pytest.raises(EstimatorError, match="missing theta2"):
        ce.CStiffnessEstimator(fns, {"q": 4096, "theta1": 4096})
    with pytest.raises(EstimatorError, match="counts per revolution must be finite and >= 1"):
        ce.CStiffnessEstimator(fns, {**counts, "theta1": 0})
    with pytest.raises(EstimatorError, match="motor inertia B must be a finite number > 0"):
        ce.CStiffnessEstimator(fns, counts, p={"B": -1.0})
    with pytest.raises(EstimatorError, match="unknown parameter"):
        ce.CStiffnessEstimator(fns, counts, p={"nope": 1.0})
    with pytest.raises(EstimatorError, match="use the Python runtime.stiffness_estimation.StiffnessEstimator"):
        ce.CStiffnessEstimator(fns, counts, mode="model")
    with pytest.raises(EstimatorError, match="estimation mode must be one of"):
        ce.CStiffnessEstimator(fns, counts, mode="kalman")


def test_bad_building_block_settings_are_refused():
    with pytest.raises(EstimatorError, match="counts per revolution"):
        ce.CKalmanFilter(1e-3, [4096, 0.5])
    with pytest.raises(EstimatorError, match="K_I must be > 0"):
        ce.CFlexibilityResidual(0.01, 0.0, -1.0, 1e-3)
    with pytest.raises(EstimatorError, match="motor damping D must be finite and >= 0"):
        ce.CFlexibilityResidual(0.01, -0.1, 300.0, 1e-3)
    with pytest.raises(EstimatorError, match="K_2 must be a finite number > 0"):
        ce.CSecondOrderResidual(0.01, 0.0, 100.0, 0.0, 1e-3)
    with pytest.raises(EstimatorError, match="P\\(0\\) must be positive definite"):
        ce.CRLS(2, [[1.0, 2.0], [2.0, 1.0]])  # symmetric, indefinite
    with pytest.raises(EstimatorError, match="P\\(0\\) must be positive definite"):
        ce.CRLS(2, [[1.0, 0.5], [0.0, 1.0]])  # not symmetric
    with pytest.raises(EstimatorError, match="order n must be >= 1"):
        ce.CRLS(0, 1.0)
    r = ce.CRLS(2, 1.0)
    with pytest.raises(EstimatorError, match="non-finite"):
        r.update([1.0, np.nan], 0.0)
    assert np.all(r.alpha == 0) and np.array_equal(r.P, np.eye(2))


# ------------------------------------------------------------------------------------- library cache


def test_library_cache_and_build_errors(tmp_path, monkeypatch):
    monkeypatch.setenv("COMPLIANT_BUILD_DIR", str(tmp_path))
    monkeypatch.setattr(support, "_LOADED", {})
    lib = ce.library_path()
    assert lib.parent == tmp_path and lib.name.startswith("estimator-") and len(lib.stem) == len("estimator-") + 20
    ce.load_library()
    sidecar = lib.with_name(lib.name + ".sha256")
    assert sidecar.read_text().strip() == _sha256(lib)
    data = lib.read_bytes()
    lib.unlink()  # a new file, not the one mapped by this process
    lib.write_bytes(data + b"corrupt")  # fails the checksum: rebuilt on the next load
    monkeypatch.setattr(support, "_LOADED", {})
    ce.load_library()
    assert sidecar.read_text().strip() == _sha256(lib)
    monkeypatch.setattr(support, "_LOADED", {})
    monkeypatch.setenv("CC", "false")  # an intact library needs no compiler ...
    ce.load_library()
    monkeypatch.setattr(support, "_LOADED", {})
    with pytest.raises(BuildError, match="compiling .*estimator.c failed"):  # ... a rebuild does
        ce.load_library(rebuild=True)
    monkeypatch.setenv("CC", "no-such-compiler-xyz")
    with pytest.raises(BuildError, match="not found on PATH.*StiffnessEstimator"):
        ce.load_library(rebuild=True)


# ----------------------------------------------------------------- closed forms, the C and Python blocks alike
# The comparisons above would pass a misreading shared by both implementations; these check each against the
# law itself: (9.8), the Kalman filter on an exact ramp, the Tustin step responses of (9.3) and (9.4)-(9.5)
# (scipy.signal.bilinear for the second order), and RLS against batch least squares and (9.27).

BLOCKS = {"python": (KinematicKalmanFilter, FlexibilityResidual, SecondOrderResidual, RLS),
          "c": (ce.CKalmanFilter, ce.CFlexibilityResidual, ce.CSecondOrderResidual, ce.CRLS)}


@pytest.mark.parametrize("impl", list(BLOCKS))
def test_measurement_variance_follows_9_8(impl):
    """R = (V_max - V_min) / (1 + exp((|v|/w_s - 1) alpha)) + V_min, w_s = (2 pi/N)/T: about V_max at rest,
    the midpoint at one count per sample, V_min well above it, falling in between, even in |v|."""
    T, counts, V_max, V_min, alpha = 1e-3, np.array([4096.0, 1000.0]), 1e-5, 1e-7, 6.0
    kf = BLOCKS[impl][0](T, counts, V_max=V_max, V_min=V_min, alpha=alpha)
    w_s = 2 * math.pi / counts / T
    assert np.all(kf.variance(0 * w_s) > V_max - 3e-3 * (V_max - V_min))  # 1/(1 + e^-6) = 0.9975
    np.testing.assert_allclose(kf.variance(w_s), (V_max + V_min) / 2, rtol=1e-12)
    np.testing.assert_allclose(kf.variance(-w_s), (V_max + V_min) / 2, rtol=1e-12)
    assert np.all(kf.variance(3 * w_s) < V_min * (1 + 1e-3)) and np.all(kf.variance(1e6 * w_s) >= V_min)
    for ratio in (0.5, 1.2, 2.0):  # the formula itself, at a few speeds
        np.testing.assert_allclose(kf.variance(-ratio * w_s),
                                   (V_max - V_min) / (1 + math.exp((ratio - 1) * alpha)) + V_min, rtol=1e-12)
    R = np.array([kf.variance(s * w_s)[0] for s in np.linspace(0, 4, 41)])
    assert np.all(np.diff(R) < 0)


@pytest.mark.parametrize("impl", list(BLOCKS))
def test_kalman_filter_locks_onto_a_constant_velocity(impl):
    """Readings of an exact ramp z = x0 + v t: the constant-velocity model of (9.6)-(9.7) has no steady-state
    error on it, so the filter, started at rest, ends with x = z and dx = v (for speeds below and above w_s)."""
    T, counts = 1e-3, [4096, 4096, 2**16]
    v = np.array([0.3, -4.0, 25.0])  # w_s = 1.53 rad/s for 4096 counts, 0.096 rad/s for 2^16
    x0 = np.array([0.2, -1.0, 3.0])
    kf = BLOCKS[impl][0](T, counts, V_a=100.0)
    kf.reset(x0)
    for k in range(1, 3001):
        x, dx = kf.update(x0 + v * k * T)
    np.testing.assert_allclose(dx, v, rtol=1e-9)
    np.testing.assert_allclose(x, x0 + v * 3000 * T, rtol=0, atol=1e-12)


@pytest.mark.parametrize("impl", list(BLOCKS))
@pytest.mark.parametrize("hold", [False, True])
def test_flexibility_residual_step_response_is_the_tustin_filter(impl, hold):
    """A motor turning at constant speed w under a constant torque tau: B theta'' + D theta' - tau_e = tau gives
    tau_e = D w - tau. The residual (9.3) then follows the Tustin step response of K_I/(s + K_I) exactly,
    r_e(k) = tau_e (1 - a^k), a = (2 - T K_I)/(2 + T K_I), from r_e(0) = 0 at any starting position."""
    B, D, K_I, T, w, tau, theta0 = 0.0073, 0.02, 300.0, 1e-3, 2.0, 0.05, 0.7
    res = BLOCKS[impl][1](B, D, K_I, T, hold=hold)
    k = np.arange(400)
    r = np.array([res.update(tau, theta0 + w * i * T, w) for i in k])
    a = (2 - T * K_I) / (2 + T * K_I)
    np.testing.assert_allclose(r, (D * w - tau) * (1 - a**k), rtol=0, atol=1e-12 * abs(D * w - tau))


@pytest.mark.parametrize("impl", list(BLOCKS))
def test_second_order_residual_is_the_bilinear_discretization_of_9_5(impl):
    """r = K_1/(s^2 + K_2 s + K_1) [(B s^2 + D s) theta - tau] (9.4)-(9.5) with Tustin: the output equals
    scipy's bilinear transform of both transfer functions, run from rest at the first position (past
    theta = theta_0, past tau = the first torque, past r = 0), on a torque step and a speed ramp; it settles
    at D w - tau."""
    B, D, K1, K2, T = 0.0085, 0.01, 400.0, 40.0, 1e-3
    res = BLOCKS[impl][2](B, D, K1, K2, T)
    n, theta0, tau, w = 2000, 0.4, 0.03, 1.5
    theta = theta0 + w * np.minimum(np.arange(n), 100) ** 2 * T / 200  # accelerates for 0.1 s, then w
    theta[100:] = theta[100] + w * (np.arange(n - 100)) * T
    taus = np.full(n, tau)
    r = np.array([res.update(taus[k], theta[k]) for k in range(n)])
    assert res.value == r[-1]
    bt, at = signal.bilinear([K1 * B, K1 * D, 0.0], [1.0, K2, K1], fs=1 / T)
    bu, au = signal.bilinear([-K1], [1.0, K2, K1], fs=1 / T)
    y = (signal.lfilter(bt, at, theta, zi=signal.lfiltic(bt, at, [0.0, 0.0], [theta0, theta0]))[0]
         + signal.lfilter(bu, au, taus, zi=signal.lfiltic(bu, au, [0.0, 0.0], [tau, tau]))[0])
    np.testing.assert_allclose(r, y, rtol=0, atol=1e-9 * np.abs(y).max())
    assert r[-1] == pytest.approx(D * w - tau, rel=1e-6)


@pytest.mark.parametrize("impl", list(BLOCKS))
def test_rls_is_batch_least_squares_and_its_factor_meets_9_27(impl):
    """Plain RLS (c = 1) from alpha(0) = 0, P(0) = p0 I is the regularized batch least squares
    alpha = (I/p0 + sum F F^T)^-1 sum F y, P = (I/p0 + sum F F^T)^-1; with c < 1 each step's factor
    a = (c + c rho)/(1 + c rho), rho = F^T P F, meets (9.27) a / (1 + rho - a rho) = c with equality."""
    rng = np.random.default_rng(30)
    n, p0 = 4, 1e3
    truth = np.array([1.5, -0.7, 0.2, 3.0])
    Fs = rng.normal(size=(200, n))
    ys = Fs @ truth + 0.1 * rng.normal(size=200)
    plain, enhanced = BLOCKS[impl][3](n, p0), BLOCKS[impl][3](n, p0, c=0.05)
    for F, y in zip(Fs, ys):
        rho = float(F @ enhanced.P @ F)
        plain.update(F, y)
        enhanced.update(F, y)
        assert enhanced.a / (1 + rho - enhanced.a * rho) == pytest.approx(0.05, rel=1e-12)
    info = np.eye(n) / p0 + Fs.T @ Fs
    np.testing.assert_allclose(plain.alpha, np.linalg.solve(info, Fs.T @ ys), rtol=1e-10)
    np.testing.assert_allclose(plain.P, np.linalg.inv(info), rtol=1e-9)
    assert plain.a == 1.0


def _run_pair(res, sen, Z, TAU, TAU_E):
    """est_run_pair(res, sen, ...) -> (stiffness (2, N), status (2,), done (2,))."""
    N = len(Z)
    Z, TAU, TAU_E = (np.ascontiguousarray(a, dtype=float) for a in (Z, TAU, TAU_E))
    out = np.full((2, N), np.nan)
    status = np.zeros(2, dtype=np.dtype(ce.c_int))
    done = np.zeros(2, dtype=np.dtype(ce.c_long))
    rc = res.lib.est_run_pair(res._ptr, sen._ptr, N, Z.ctypes.data, TAU.ctypes.data, TAU_E.ctypes.data,
                              out[0].ctypes.data, out[1].ctypes.data, status.ctypes.data, done.ctypes.data)
    assert rc == (status[0] or status[1])
    for e in (res, sen):  # the wrappers' getters read est_outputs, as after their own run()
        e.lib.est_outputs(e._ptr, e._out.ctypes.data)
    return out, status, done


@pytest.mark.parametrize("name, n", [("vsa2", 4), ("vsa2", 6), ("awas", 6)])  # the n = 4 instance, the general one
@pytest.mark.parametrize("case", ["clean", "bad reading", "bad sensor", "one ahead", "diverged"])
def test_run_pair_equals_two_runs(name, n, case):
    """est_run_pair (RESIDUAL and SENSOR over one record, filters, residuals and RLS gains shared) gives bit for bit
    the stiffness, statuses, sample counts and final states of two est_run calls, also where one or both fail
    part way and where the two states differ at the start (then it runs them one after the other)."""
    fns, counts, settings, p, Z, TAU, TAU_E, _ = recording(name)
    settings = dataclasses.replace(settings, n=n)
    ntr = TAU_E.shape[1]
    Z, TAU, TAU_E = Z[:1500].copy(), np.ascontiguousarray(TAU[:1500, :ntr]), TAU_E[:1500].copy()
    if case == "bad reading":
        Z[700, 0] = np.nan  # both fail at 700
    elif case == "bad sensor":
        TAU_E[900, 0] = np.inf  # only the sensor run fails; the residual run goes on alone to the end
    est = [ce.CStiffnessEstimator(fns, counts, settings, mode=m, p=p) for m in ("residual", "sensor") * 2]
    if case == "one ahead":  # the sensor estimator has seen one sample more
        for e in (est[1], est[3]):
            e.update(Z[0], TAU[0], TAU_E[0])
    elif case == "diverged":  # both have seen one sample, not the same one
        for i, e in enumerate(est):
            e.update(Z[0] + (i % 2) * 1e-3, TAU[0], TAU_E[0] if i % 2 else None)
    got, status, done = _run_pair(est[0], est[1], Z, TAU, TAU_E)
    for i, te in ((0, None), (1, TAU_E)):
        ref = est[2 + i]
        try:
            want = ref.run(Z, TAU, te)["stiffness"]
            want_done, failed = len(Z), False
        except ce.EstimatorError as exc:
            want, want_done, failed = exc.result["stiffness"], exc.step, True
        assert bool(status[i]) == failed and done[i] == want_done
        assert np.array_equal(got[i][:want_done], want[:want_done]) and np.all(np.isnan(got[i][want_done:]))
        assert est[i].stiffness == ref.stiffness and np.array_equal(est[i].transmissions(), ref.transmissions())
        assert np.array_equal(est[i].state, ref.state) and np.array_equal(est[i].residual, ref.residual)
        assert all(np.array_equal(a, b) for a, b in zip(est[i].alpha, ref.alpha))
    assert (status.tolist(), done.tolist()) == {
        "clean": ([0, 0], [1500, 1500]), "one ahead": ([0, 0], [1500, 1500]), "diverged": ([0, 0], [1500, 1500]),
        "bad reading": ([1, 1], [700, 700]), "bad sensor": ([0, 3], [1500, 900])}[case]  # EST_ERR_Z, EST_ERR_SENSOR


@pytest.mark.parametrize("name, n", [("vsa2", 4), ("vsa2", 6), ("awas", 6)])
@pytest.mark.parametrize("case", ["clean", "bad torque", "bad sensor", "bad reading", "a row apart", "many rows"])
def test_run_group_equals_pair_calls(name, n, case):
    """est_run_group (rows of one encoder record with their own torque and sensor noise: filters, regressors and
    RLS gains shared across the rows) gives bit for bit the stiffness, statuses, sample counts and final states
    of one est_run_pair per row: where one row fails part way (the others go on), where every row fails at a bad
    reading, where a row's settings differ (no sharing), and past EST_MAX_GROUP rows (further passes)."""
    fns, counts, settings, p, Z, TAU, TAU_E, _ = recording(name)
    settings = dataclasses.replace(settings, n=n)
    ntr = TAU_E.shape[1]
    (m, N), at = ((67, 60), slice(1500, 1560)) if case == "many rows" else ((4, 1200), slice(0, 1200))  # in motion
    rng = np.random.default_rng(5)
    Z = Z[at].copy()
    T = np.ascontiguousarray(TAU[None, at, :ntr] + 1e-3 * rng.normal(size=(m, N, ntr)))
    TE = np.ascontiguousarray(TAU_E[None, at] + 1e-3 * rng.normal(size=(m, N, ntr)))
    if case == "bad torque":
        T[2, 500, 0] = np.nan  # row 2 fails at 500 in both modes; rows 0, 1 and 3 go on to the end
    elif case == "bad sensor":
        TE[1, 300, -1] = np.inf  # row 1's sensor run fails at 300
    elif case == "bad reading":
        Z[400, 1] = np.inf  # every row fails at 400
    row_settings = [dataclasses.replace(settings, c=1e-3) if case == "a row apart" and r == 1 else settings
                    for r in range(m)]
    est = [[ce.CStiffnessEstimator(fns, counts, row_settings[r], mode=mode, p=p) for mode in ("residual", "sensor")]
           for r in range(m)]
    ref = [[ce.CStiffnessEstimator(fns, counts, row_settings[r], mode=mode, p=p) for mode in ("residual", "sensor")]
           for r in range(m)]
    ptr = ce.c_void_p * m
    out = np.full((m, 2, N), np.nan)
    status = np.zeros((m, 2), dtype=np.dtype(ce.c_int))
    done = np.zeros((m, 2), dtype=np.dtype(ce.c_long))
    lib = est[0][0].lib
    rc = lib.est_run_group(ptr(*[e[0]._ptr for e in est]), ptr(*[e[1]._ptr for e in est]), m, N, Z.ctypes.data,
                           T.ctypes.data, TE.ctypes.data, out.ctypes.data, status.ctypes.data, done.ctypes.data)
    assert rc == next((int(s) for s in status.ravel() if s), 0)
    for r in range(m):
        want, want_status, want_done = _run_pair(ref[r][0], ref[r][1], Z, T[r], TE[r])
        assert status[r].tolist() == want_status.tolist() and done[r].tolist() == want_done.tolist()
        assert out[r].tobytes() == want.tobytes()
        for e, w in zip(est[r], ref[r]):
            e.lib.est_outputs(e._ptr, e._out.ctypes.data)
            assert e.stiffness == w.stiffness and np.array_equal(e.transmissions(), w.transmissions())
            assert np.array_equal(e.state, w.state) and np.array_equal(e.residual, w.residual)
            assert all(np.array_equal(a, b) for a, b in zip(e.alpha, w.alpha))
    failed = {"bad torque": [2], "bad sensor": [1], "bad reading": list(range(m))}.get(case, [])
    assert [r for r in range(m) if status[r].any()] == failed
    assert np.all(done[[r for r in range(m) if r not in failed]] == N)


def test_run_group_refuses_what_it_cannot_share():
    """Two rows naming the same estimator, or a row whose residual and sensor estimators differ, are not run in
    one shared pass (each row then goes on by est_run_pair, which runs a state given twice in turn); m < 0 is
    EST_ERR_GROUP."""
    fns, counts, settings, p, Z, TAU, TAU_E, _ = recording("vsa2")
    ntr, N, at = TAU_E.shape[1], 200, slice(1500, 1700)  # in motion
    Z, T = Z[at].copy(), np.ascontiguousarray(np.stack([TAU[at, :ntr]] * 2))
    TE = np.ascontiguousarray(np.stack([TAU_E[at]] * 2))
    modes = ("residual", "sensor", "sensor")
    a, b, c = (ce.CStiffnessEstimator(fns, counts, settings, mode=mode, p=p) for mode in modes)
    ra, rb, rc_ = (ce.CStiffnessEstimator(fns, counts, settings, mode=mode, p=p) for mode in modes)
    ptr = ce.c_void_p * 2
    out = np.full((2, 2, N), np.nan)
    status = np.zeros((2, 2), dtype=np.dtype(ce.c_int))
    done = np.zeros((2, 2), dtype=np.dtype(ce.c_long))
    rc = a.lib.est_run_group(ptr(a._ptr, a._ptr), ptr(b._ptr, c._ptr), 2, N, Z.ctypes.data, T.ctypes.data,
                             TE.ctypes.data, out.ctypes.data, status.ctypes.data, done.ctypes.data)
    assert rc == 0 and np.all(done == N)
    want0, _, _ = _run_pair(ra, rb, Z, T[0], TE[0])  # what it must equal: the rows in turn, the shared state twice
    want1, _, _ = _run_pair(ra, rc_, Z, T[1], TE[1])
    assert out[0].tobytes() == want0.tobytes() and out[1].tobytes() == want1.tobytes()
    assert np.count_nonzero(want0) > N and not np.array_equal(want0, want1)  # a test that can fail
    assert a.lib.est_run_group(ptr(a._ptr, a._ptr), ptr(b._ptr, c._ptr), -1, N, Z.ctypes.data, T.ctypes.data,
                               TE.ctypes.data, out.ctypes.data, status.ctypes.data, done.ctypes.data) == 35
    assert ce.strerror(35) == "the number of rows m of est_run_group must be >= 0"  # EST_ERR_GROUP
