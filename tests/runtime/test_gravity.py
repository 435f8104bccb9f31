"""Dynamic gravity cancellation (ch. 7): the loaded joint reproduces its gravity-free twin; closed form and
Newton agree; the PD regulator with exact gravity cancellation converges with a non-increasing V."""

from __future__ import annotations

import math

import numpy as np
import pytest

import generated
from generated._support import CheckError
from runtime.scenarios import gravity as gs


@pytest.mark.parametrize("name", ["saft_elastic", "saft_cubic"])
@pytest.mark.parametrize("backend", ["c", "casadi"])
def test_closed_form_and_newton_agree(name, backend):
    f = generated.load(name, backend)
    X = f.module.sample_states(100, seed=5)
    worst = 0.0
    for x in X:
        closed = f._gravity_free_state(x, x[1:2])
        newton = f._gravity_free_state_newton(x, x[1:2])
        assert closed[-2] == 0 and 1 <= newton[-2] <= 20  # iterations: 0 for the closed form
        worst = max(worst, np.abs(closed[:4] - newton[:4]).max() / max(1.0, np.abs(closed[:4]).max()))
    assert worst <= 1e-10


@pytest.mark.parametrize("scenario", ["gravity_saft_elastic", "gravity_saft_cubic", "gravity_avsa_cubic",
                                      "gravity_vsa2", "gravity_awas"])
def test_cancellation_reproduces_the_gravity_free_twin(scenario):
    runs = getattr(gs, scenario)()
    free, gc = runs["gravity_free"], runs["cancellation"]
    assert np.abs(gc["q"] - free["q"]).max() <= 1e-6
    if "sigma" in free.output_names:
        assert (np.abs(gc["y_sigma"] - free["y_sigma"]) / free["y_sigma"]).max() <= 1e-6
    assert np.abs(gc.states[:, 1] - free.states[:, 1]).max() > 1e-3  # the motors do differ
    assert np.ptp(free["q"]) > 0.25  # and the link really moved (0.30 rad for the VSA-II)
    if "g_only" in runs:  # static compensation alone is visibly wrong (Fig. 7.2)
        assert np.abs(runs["g_only"]["q"] - free["q"]).max() > 1e-2


@pytest.mark.parametrize("K", [0.1, 0.5])
def test_pd_regulator_converges_and_lyapunov_decreases(K):
    r = gs._pd(K)["pd"]
    assert abs(r["q"][-1] - math.pi / 2) < 1e-3
    V = r.info["lyapunov"]
    assert V[0] > 0.1 and V[-1] < 1e-6 * V[0]
    assert np.diff(V).max() <= 1e-12 * V[0]  # non-increasing with D = 0, up to integration error


def test_lyapunov_is_zero_only_at_the_desired_state():
    f = generated.load("saft_elastic")
    P = f.module.PARAMS
    q_d = math.pi / 2
    theta_d = q_d + P["m"] * P["g0"] * P["d"] * math.sin(q_d) / P["K"]  # (7.64)
    pd = np.array([q_d, 0.1, 0.08])
    assert abs(f.lyapunov(np.array([q_d, theta_d, 0.0, 0.0]), pd)) < 1e-15
    assert f.lyapunov(np.array([q_d, theta_d + 0.01, 0.0, 0.0]), pd) > 0
    # and positive everywhere else: many states around the equilibrium and across the domain, with V
    # quadratic near it (V(x_d + e d) / e^2 settles at d^T H d / 2 > 0 along every sampled direction d)
    rng = np.random.default_rng(11)
    x_d = np.array([q_d, theta_d, 0.0, 0.0])
    for scale in (1e-3, 0.1, 1.0):
        for dx in scale * rng.normal(size=(200, 4)):
            assert f.lyapunov(x_d + dx, pd) > 0, dx
    for d in rng.normal(size=(20, 4)):
        ratios = [f.lyapunov(x_d + e * d, pd) / e**2 for e in (1e-3, 1e-4)]
        assert ratios[1] > 0 and ratios[0] == pytest.approx(ratios[1], rel=0.02)


def test_warm_start_from_the_previous_solution():
    f = generated.load("vsa2")
    x = np.array(f.module.NOMINAL_STATE)
    x[:3] += 0.3
    _, info = f.gravity_free_state(x)
    assert info["iterations"] >= 2
    _, info = f.gravity_free_state(x)  # warm: already converged
    assert info["iterations"] == 1
    x0, info = f.gravity_free_state(x, guess=x[1:3])  # explicit cold start
    assert info["iterations"] >= 2 and info["step"] < 1e-12
    u, x0b, info = f.gravity_cancellation(x, np.zeros(2))
    assert np.allclose(x0, x0b, atol=1e-14) and u.shape == (2,)


def test_no_gravity_free_state_is_a_clear_error():
    awas = generated.load("awas")
    x = np.array(awas.module.NOMINAL_STATE)  # lever at r = r_0: the twin would need a longer lever
    x[0] = x[1] = 0.5
    with pytest.raises(CheckError, match=r"no gravity-free state inside the mechanical range: .*lever r <= r_0"):
        awas.gravity_free_state(x)
    vsa2 = generated.load("vsa2")
    x = np.array(vsa2.module.NOMINAL_STATE)
    x[:3] += 1.2
    with pytest.raises(CheckError, match=r"vsa2.gravity_free_state: .*(did not converge|singular: Newton cannot "
                                         r"continue|phi_max|not finite)"):
        vsa2.gravity_free_state(x, p={"m": 5.0})  # 25x the gravity torque: beyond the four-bar stops
    avsa = generated.load("avsa_cubic")
    x = np.array([2.65, 2.15, 2.87, 0.0, 0.0, 0.0])
    with pytest.raises(CheckError, match=r"did not converge in 20 iterations: there may be no gravity-free state.*"
                                         r"\(result x0 = "):
        avsa.gravity_free_state(x)


def test_pd_regulator_rejects_bad_gains_and_models():
    from runtime import PDGravityCancellation

    with pytest.raises(ValueError, match="K_P > 0"):
        PDGravityCancellation(generated.load("saft_elastic"), 1.0, 0.0, 0.1)
    with pytest.raises(ValueError, match="closed-form gravity-free state"):
        PDGravityCancellation(generated.load("vsa2"), 1.0, 0.1, 0.1)


@pytest.mark.parametrize("backend", ["c", "casadi"])
def test_cubic_antagonistic_closed_form_7_36_agrees_with_newton(backend):
    """(7.36) in closed form beside Newton: where one finds a gravity-free state so does the other and they agree;
    the closed-form deflections satisfy (7.34)-(7.35) and the trigonometric equation (7.36) itself."""
    f = generated.load("avsa_cubic", backend)
    P = f.module.PARAMS
    K, K_c = P["K"], P["K_c"]
    agreed = 0
    for x in f.module.sample_states(120, seed=11):
        try:
            newton = f._gravity_free_state(x, x[1:3])
        except CheckError:
            with pytest.raises(CheckError):
                f._gravity_free_state_closed_form(x, x[1:3])
            continue
        closed = f._gravity_free_state_closed_form(x, x[1:3])
        assert closed[-2] == 0 and np.abs(closed[:6] - newton[:6]).max() <= 1e-10, (x, closed, newton)
        phi10, phi20 = x[0] - closed[1], x[0] - closed[2]
        tau_e, sigma_t = f.flexibility_torque(x), f.stiffness(x)
        a1 = tau_e.sum() + P["m"] * P["g0"] * P["d"] * math.sin(x[0])
        assert K * (phi10 + phi20) + K_c * (phi10**3 + phi20**3) == pytest.approx(a1, abs=1e-12)  # (7.34)
        assert 2 * K + 3 * K_c * (phi10**2 + phi20**2) == pytest.approx(sigma_t, rel=1e-12)  # (7.35)
        R, alpha = math.hypot(phi10, phi20), math.atan2(phi20, phi10)
        c, s = math.cos(alpha), math.sin(alpha)
        lhs = c + s + (sigma_t - 2 * K) / (3 * K) * (c**3 + s**3)
        assert lhs == pytest.approx(a1 / (K * R), rel=1e-9, abs=1e-12)  # (7.36)
        agreed += 1
    assert agreed >= 60
    x = np.array(f.module.NOMINAL_STATE)
    x[1] = x[2] = 0.3  # theta1 = theta2: the mirror solutions meet
    with pytest.raises(CheckError, match="theta1 = theta2"):
        f.gravity_free_state_closed_form(x)


@pytest.mark.parametrize("K", [0.1, 0.5])
def test_pd_regulator_reproduces_the_same_pd_on_the_gravity_free_robot(K, tmp_path):
    """Figs. 7.9-7.10: the PD with exact gravity cancellation and the same PD on the motor of the twin (g0 = 0)
    give the same link motion, to the integration error (5.8e-12 rad at rtol = atol = 1e-12); the motors differ by
    the charge of the spring, theta - theta0 -> m g0 d sin(q_d) / K (7.64), and the twin's torque vanishes at rest
    while the loaded one holds m g0 d sin(q_d). The figure has the velocity panels."""
    comparison = gs._pd(K)
    pd, free = comparison["pd"], comparison["gravity_free"]
    assert np.abs(pd["q"] - free["q"]).max() <= 1e-9 and np.abs(pd["dq"] - free["dq"]).max() <= 1e-9
    assert np.ptp(free["q"]) > 1.5  # the link really moved (overshoot above q_d = pi/2)
    P = generated.load("saft_elastic").module.PARAMS
    charge = P["m"] * P["g0"] * P["d"] * math.sin(math.pi / 2)
    assert pd["theta"][-1] - free["theta"][-1] == pytest.approx(charge / K, rel=1e-3)
    assert free.inputs[-1, 0] == pytest.approx(0.0, abs=1e-4) and pd.inputs[-1, 0] == pytest.approx(charge, rel=1e-3)
    m, paths = comparison.write(tmp_path, plots=K == 0.1, title="")
    assert m["twin_q_difference_max_rad"] <= 1e-9 and m["twin_dq_difference_max_rad_s"] <= 1e-9
    assert (tmp_path / "pd.csv").exists() and (tmp_path / "gravity_free.csv").exists()
    assert K != 0.1 or (tmp_path / "runs.png") in paths


def test_vsa2_gravity_cancellation_uses_the_open_loop_input_of_fig_7_5c(monkeypatch):
    """Fig. 7.7: "the same open-loop torque input of Fig. 7.5(c)": apart from the torques that hold each
    device's pre-load, gravity_vsa2 applies the bang-bang torques of gravity_avsa_cubic."""
    seen = {}
    monkeypatch.setattr(gs, "_compare", lambda name, x0, u0, **kw: seen.setdefault(name, (np.array(x0), u0)))
    gs.gravity_vsa2()
    gs.gravity_avsa_cubic()
    t = np.linspace(0.0, 10.0, 1001)
    bang = {}
    for name, (x0, u0) in seen.items():
        hold = gs.holding_torques(generated.load(name), x0)
        bang[name] = np.array([u0(s) - hold for s in t])
    assert np.abs(bang["avsa_cubic"]).max() > 0.05  # the input is not zero
    np.testing.assert_allclose(bang["vsa2"], bang["avsa_cubic"], rtol=0, atol=1e-15)  # (hold + u) - hold
