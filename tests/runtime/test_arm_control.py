"""Multi-dof arms: gravity cancellation vs the twin, Theorem 1 of 7.7, the residual (8.9-8.10), FBL tracking."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp

import generated
from planar_lagrange import lagrange
from runtime.scenarios import arms as sc
from runtime.controllers import poles_to_gains
from runtime.simulate import simulate
from symbolic import catalog


@pytest.fixture(scope="module")
def arm2():
    return generated.load("arm2_elastic")


def test_gravity_cancelled_3link_arm_tracks_its_gravity_free_twin():
    runs = sc.arm3_gravity_twin()
    loaded, twin = runs["cancellation"], runs["gravity_free"]
    err = np.abs(loaded.states[:, :3] - twin.states[:, :3]).max(axis=0)
    assert np.all(err < 1e-6), err
    assert np.abs(twin.states[:, :3] - twin.states[0, :3]).max() > 1e-2  # the twin did move
    # without the law (u = u0 + g(q) only) the loaded arm leaves the twin: the test can fail
    f = generated.load("arm3_elastic")
    x0 = loaded.states[0]
    static = simulate(f, x0=x0, controller=lambda t, x: 5e-3 * np.sin(np.pi * np.arange(1, 4) * t / 2)
                      + f.gravity_torque(x), timepts=np.linspace(0.0, 5.0, 51))
    assert np.abs(static.states[:, :3] - twin.states[::10, :3]).max() > 1e-2


def _tau_g_760(a, x, p):
    """(7.60) for elastic joints, independently of the generated law: tau_g = g + D_theta K^-1 g' + B K^-1 g''
    with g'' = dg/dq M^-1 (K (theta - q) - c - g - D_q dq) + sum_i d/dq_i (dg/dq) dq dq_i."""
    n = a.links
    subs = {sp.Symbol(k): v for k, v in p.items()}
    sym = [*a.q]
    M, c, g, _ = lagrange(a)  # the closed-form Lagrangian link terms, independent of the generator's recursions
    Jg = sp.lambdify(sym, g.jacobian(a.q).xreplace(subs))
    H = [sp.lambdify(sym, g.jacobian(a.q).diff(qi).xreplace(subs)) for qi in a.q]
    Mf = sp.lambdify(sym, M.xreplace(subs))
    cf = sp.lambdify([*a.q, *a.dq], c.xreplace(subs))
    gf = sp.lambdify(sym, g.xreplace(subs))
    q, th, dq = x[:n], x[n:2 * n], x[2 * n:3 * n]
    K = np.array([p[f"K_{i}"] for i in range(1, n + 1)])
    B = np.array([p[f"B_{i}"] for i in range(1, n + 1)])
    Dth = np.array([p[f"D_theta_{i}"] for i in range(1, n + 1)])
    Dq = np.array([p[f"D_q_{i}"] for i in range(1, n + 1)])
    g = np.ravel(gf(*q))
    ddq = np.linalg.solve(np.array(Mf(*q), float), K * (th - q) - np.ravel(cf(*q, *dq)) - g - Dq * dq)
    J = np.array(Jg(*q), float)
    gdd = J @ ddq + sum(np.array(H[i](*q), float) @ dq * dq[i] for i in range(n))
    return g + Dth / K * (J @ dq) + B / K * gdd


@pytest.mark.parametrize("name", ["arm2_elastic", "arm3_elastic"])
def test_cancellation_law_equals_760_for_elastic_arms(name):
    f = generated.load(name)
    a = catalog.get(name)
    rng = np.random.default_rng(2)
    for x in f.module.sample_states(5, seed=8):
        u0 = rng.uniform(-0.1, 0.1, a.links)
        u, _, info = f.gravity_cancellation(x, u0)
        assert info["iterations"] == 0  # closed form theta0 = theta - K^-1 g(q)
        ref = u0 + _tau_g_760(a, x, f.module.PARAMS)
        assert np.allclose(u, ref, rtol=1e-10, atol=1e-12), (u, ref)


def test_theorem_1_pd_converges_with_stiffness_below_gravity_gradient(arm2):
    """K = 0.1 N m/rad per joint, D = 0: from three initial states, V never increases and q -> q_d."""
    q_d = np.array([math.pi / 2, -math.pi / 4])
    K = arm2.module.PARAMS["K_1"]
    # the largest gravity gradient at the set-point and at rest exceeds K (central differences of g(q))
    for q, factor in ((q_d, 3), (np.zeros(2), 5)):
        x = np.zeros(8)
        x[:2] = q
        grad = np.empty((2, 2))
        for j in range(2):
            h = np.zeros(8)
            h[j] = 1e-6
            grad[:, j] = (arm2.gravity_torque(x + h) - arm2.gravity_torque(x - h)) / 2e-6
        assert np.linalg.eigvalsh((grad + grad.T) / 2).max() > factor * K
    runs = sc.arm2_pd_regulation()
    assert len(runs) == 3
    for name, r in runs.items():
        V = r.signals["V"]
        assert np.diff(V).max() <= 1e-12 * V[0], name  # V non-increasing (D = 0)
        assert V[-1] < 1e-6 * V[0], name
        assert np.abs(r.states[-1, :2] - q_d).max() < 1e-3, name
        assert np.abs(r.states[0, :2] - q_d).max() > 0.5, name  # it had somewhere to go


def test_residual_recovers_tau_ext_on_the_hit_joint(arm2):
    """tau_ext on joint 2 only (a smooth pulse); r_2 equals the first-order filter of it, r_1 stays ~0."""
    pd = np.array([0.5, 0.3, 0.5, 0.5, 0.5, 0.5])
    x0 = sc.static_equilibrium(arm2, [0.0, 0.0])

    def pulse(t, x):
        return np.array([0.0, 0.2 * math.sin(math.pi * (t - 1.0)) ** 2 if 1.0 <= t <= 2.0 else 0.0])

    run = sc.residual_run(arm2, x0, lambda t, x: arm2.pd_regulator(x, pd), pulse, K_I=50.0, t_final=3.0)
    r, y = run.signals["residual"], run.signals["filtered"]
    assert np.abs(run.signals["tau_ext"][:, 1]).max() == pytest.approx(0.2, rel=1e-3)
    assert np.abs(r[:, 1] - y[:, 1]).max() < 1e-6
    assert np.abs(r[:, 0]).max() < 1e-6
    assert np.abs(r[:, 1]).max() > 0.15  # the filter reached most of the pulse


def test_momentum_rate_is_dp_dt_minus_tau_ext(arm2):
    rng = np.random.default_rng(5)
    for x in arm2.module.sample_states(5, seed=4):
        u, ext = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
        dx = arm2.dynamics(x, u, tau_ext=ext)
        h = 1e-5
        dp = (arm2.momentum(x + h * dx) - arm2.momentum(x - h * dx)) / (2 * h)
        assert np.allclose(dp, arm2.momentum_rate(x, u) + ext, rtol=1e-6, atol=1e-8)


def test_fbl_2link_matched_tracks_to_1e8(arm2):
    run = sc.arm2_elastic_tracking()
    assert run.info["max_error"] < 1e-8
    assert np.ptp(sc.joint_references(run), axis=0).min() > 0.5  # a real motion on both joints
    # unmatched start: the error decays with the poles of (s + 5)^4
    x0 = run.states[0].copy()
    x0[0] += 0.05
    off = sc.fbl_tracking(arm2, sc.SineReference((0.3, -0.2), (0.4, 0.3), (1.5, 2.0)), x0=x0)
    e = np.abs(off.signals["error"][:, 0])
    assert e[0] == pytest.approx(0.05) and e[-1] < 1e-4


def test_vsa_arm_fbl_decouples_position_and_stiffness():
    """arm2_vsa2: fbl(x, v) gives y^[r] = v, checked against the generated decoupling matrix and drift."""
    f = generated.load("arm2_vsa2")
    rng = np.random.default_rng(3)
    for x in f.module.sample_states(10, seed=6):
        v = rng.uniform(-1, 1, 4)
        u = f.fbl(x, v)
        b, A = f.drift(x), f.decoupling_matrix(x)
        scale = np.abs(b) + np.abs(A) @ np.abs(u)  # the terms cancel down to v: compare at their size
        assert np.all(np.abs(b + A @ u - v) <= 1e-12 * scale + 1e-12)
        # stiffness rows: own joint's motors only (inputs tau1_1, tau2_1, tau1_2, tau2_2)
        assert np.all(A[2, 2:] == 0) and np.all(A[3, :2] == 0) and np.all(A[2, :2] != 0)


def test_collision_on_link_2_detected_and_reacted():
    react = sc.arm2_collision(react=True, t_final=2.0)
    passive = sc.arm2_collision(react=False, t_final=2.0)
    assert react.info["t_contact"] is not None
    assert react.info["t_detect"] - react.info["t_contact"] < 0.01
    assert react.info["t_last_contact"] < 1.0  # contact lost after the reaction
    assert passive.info["t_last_contact"] >= 2.0 - 1e-9  # without reaction the link stays pressed
    assert react.info["max_penetration"] < 0.25 * passive.info["max_penetration"]
    r, e = passive.signals["residual"], passive.signals["tau_ext"]
    assert np.abs(r[:, 0]).max() < 1e-6  # the unhit joint
    assert abs(r[-1, 1] - e[-1, 1]) < 1e-3  # steady contact: r = tau_ext


def test_vsa_arm_gravity_cancellation_newton_per_joint_tracks_twin():
    runs = sc.arm2_vsa2_gravity_twin()
    loaded, twin = runs["cancellation"], runs["gravity_free"]
    assert np.abs(loaded.states[:, :2] - twin.states[:, :2]).max() < 1e-6
    assert np.abs(twin.states[:, :2] - twin.states[0, :2]).max() > 1e-3  # the twin moved
    f = generated.load("arm2_vsa2")
    s_loaded = np.array([f.stiffness(x) for x in loaded.states])
    s_twin = np.array([f.stiffness(x) for x in twin.states])
    assert np.abs(s_loaded - s_twin).max() < 1e-6  # and has the twin's joint stiffness


def test_vsa_arm_tracks_position_and_stiffness_decoupled():
    run = sc.arm2_vsa2_tracking()
    assert run.info["max_error"] < 1e-8
    assert run.info["max_stiffness_error"] < 1e-8
    assert np.ptp(sc.joint_references(run), axis=0).min() > 0.15


@pytest.mark.parametrize("backend", ["c", "casadi"])
def test_singular_mass_matrix_raises_instead_of_nan(backend):
    """A link without inertia (p override I_2 = d_2 = 0) makes M(q) singular: the solve fails, in both backends,
    with a ModelInputError naming the parameters that cause it (issue 23 section 4), instead of returning NaN."""
    from generated._support import ModelInputError

    f = generated.load("arm2_elastic", backend)
    x = f.module.sample_states(1, seed=1)[0]
    p = {"I_2": 0.0, "d_2": 0.0}
    for call in (lambda: f.dynamics(x, np.zeros(2), p=p), lambda: f.fbl(x, np.zeros(2), p=p),
                 lambda: f.gravity_cancellation(x, np.zeros(2), p=p)):
        with pytest.raises(ModelInputError, match=r"mass matrix M\(q\) singular at every configuration "
                                                  r"\(zero: d_2 = 0, I_2 = 0\)"):
            call()


def test_arm_scenarios_run_through_python_m_runtime(tmp_path, capsys):
    """The arm scenarios are in runtime.scenarios: listed and run by `python -m runtime`, with CSV, metrics, plots."""
    import json

    from runtime.__main__ import main

    assert main(["list"]) == 0
    listed = capsys.readouterr().out
    for fn in sc.REPORTS:
        assert fn.__name__ in listed
    assert main(["run", "arm2_elastic_tracking", "--out", str(tmp_path)]) == 0
    folder = tmp_path / "arm2_elastic_tracking"
    header = (folder / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert {"q_1 [rad]", "q_2 [rad]", "tau_1 [N m]", "q_d_1 [rad]", "error_1", "tau_e_2 [N m]"} <= set(header)
    m = json.loads((folder / "metrics.json").read_text())
    assert m["joint_error_max_rad"] < 1e-8
    assert {"arm.png"} <= {p.name for p in folder.iterdir()}
    assert main(["run", "nope"]) == 1


def test_cartesian_contact_on_link_2_residual_sees_both_joints():
    """The tip of link 2 meets a wall: tau_ext = J^T F loads both joints; r recovers it on both, and the reaction
    along r ends the contact."""
    passive = sc.arm2_collision_cartesian(react=False, t_final=2.0)
    r, e = passive.signals["residual"], passive.signals["tau_ext"]
    assert np.abs(e[-1]).min() > 0.05  # still pressed, both joints loaded
    assert np.abs(r[-1] - e[-1]).max() < 0.02 * np.abs(e[-1]).max()
    react = sc.arm2_collision_cartesian(react=True, t_final=2.0)
    assert react.info["t_detect"] - react.info["t_contact"] < 0.01
    assert react.info["t_last_contact"] < 1.0
    assert react.signals["tip_x"][-1] < 0.6 - 0.1  # retreated from the wall at x = 0.6 m


def test_discrete_residual_update_converges_to_the_continuous_residual(arm2):
    """residual_update at period T along a run (8.9, Euler on rho) follows the continuous residual with an error
    proportional to T (first order): halving T halves the error."""
    pd = np.array([0.5, 0.3, 0.5, 0.5, 0.5, 0.5])
    x0 = sc.static_equilibrium(arm2, [0.0, 0.0])

    def pulse(t, x):
        return np.array([0.0, 0.2 * math.sin(math.pi * (t - 0.5)) ** 2 if 0.5 <= t <= 1.5 else 0.0])

    K_I = 50.0
    run = sc.residual_run(arm2, x0, lambda t, x: arm2.pd_regulator(x, pd), pulse, K_I=K_I, t_final=2.0,
                          n_out=20001)

    def worst(step):
        T, rho, err = 1e-4 * step, arm2.momentum(x0), 0.0
        for k in range(0, len(run.time), step):
            out = arm2.residual_update(run.states[k], run.inputs[k], np.concatenate([rho, [K_I, T]]))
            r, rho = out[:2], out[2:]
            err = max(err, np.abs(r - run.signals["residual"][k]).max())
        return err

    e1, e2 = worst(1), worst(2)
    assert e1 < 0.03  # at T = 0.1 ms, against a pulse of 0.2 N m and torques of up to 15 N m
    assert 0.45 < e1 / e2 < 0.55, (e1, e2)


def test_compiled_rollout_of_an_arm_equals_the_python_loop(arm2):
    """The C rollout (fbl_tracking held per period, rk4 substeps, tau_ext = 0 on every joint) equals the same loop
    of single calls; and it tracks the reference at 1 kHz."""
    ref = sc.SineReference((0.3, -0.2), (0.4, 0.3), (1.5, 2.0))
    k = poles_to_gains([-5.0] * 4)
    gains = np.tile(k, 2)
    x0 = sc.matched_joint_state(arm2, ref.derivatives(0.0, 3).reshape(-1))
    n, step = 2000, np.array([2.5e-4, 4.0])  # 1 kHz control period, 4 RK4 substeps
    R = np.array([ref.derivatives(i * 1e-3, 4).reshape(-1) for i in range(n)])
    out = arm2.rollout(x0, R, gains, step)
    x = x0.copy()
    for i in range(50):
        u = arm2.fbl_tracking(x, R[i], gains)
        assert np.allclose(out.inputs[i], u, rtol=1e-13, atol=1e-13)
        x = arm2.rk4(x, u, step)
        assert np.allclose(out.states[i + 1], x, rtol=1e-13, atol=1e-13)
    err = np.abs(out.states[:-1, :2] - R[:, [0, 5]]).max()
    assert err < 1e-3, err


def test_sampled_simulate_of_an_arm_equals_the_compiled_rollout(arm2):
    """simulate(mode='sampled') with a plain callable controller on an arm: the same held inputs and RK4 substeps
    as the C rollout, to rounding."""
    ref = sc.SineReference((0.3, -0.2), (0.4, 0.3), (1.5, 2.0))
    gains = np.tile(poles_to_gains([-5.0] * 4), 2)
    x0 = sc.matched_joint_state(arm2, ref.derivatives(0.0, 3).reshape(-1))
    n = 500
    R = np.array([ref.derivatives(i * 1e-3, 4).reshape(-1) for i in range(n + 1)])
    run = simulate(arm2, n * 1e-3, x0, lambda t, x: arm2.fbl_tracking(x, R[int(round(t / 1e-3))], gains),
                   mode="sampled", period=1e-3, substeps=4)
    out = arm2.rollout(x0, R[:-1], gains, np.array([2.5e-4, 4.0]))
    assert run.states.shape == out.states.shape == (n + 1, 8)
    assert np.allclose(run.states, out.states, rtol=1e-12, atol=1e-12)
    assert np.allclose(run.inputs[:-1], out.inputs, rtol=1e-12, atol=1e-12)


def test_simulate_takes_tau_ext_per_joint_for_arms(arm2):
    """tau_ext of an arm: a constant per joint, or a callable returning one; the sampled run holds it over each
    RK4 substep like the generated rk4; a wrong shape is refused naming the joints."""
    x0 = sc.static_equilibrium(arm2, [0.0, 0.0])
    times = np.linspace(0.0, 1.0, 11)
    const = simulate(arm2, x0=x0, tau_ext=[0.0, 0.1], timepts=times)
    call = simulate(arm2, x0=x0, tau_ext=lambda t, x: np.array([0.0, 0.1]), timepts=times)
    free = simulate(arm2, x0=x0, timepts=times)
    assert np.array_equal(const.states, call.states)
    assert np.abs(free.states[:, :2]).max() < 1e-9  # at rest without it
    assert const.states[-1, 1] > 1e-2  # pushed joint 2 forward
    assert abs(const.states[-1, 0]) > 1e-4  # and, through the coupling in M(q), joint 1
    sampled = simulate(arm2, 0.01, x0, tau_ext=lambda t, x: np.array([0.0, 0.1 * t]), mode="sampled",
                       period=1e-3, substeps=2)
    x = x0.copy()
    for k in range(10):
        for s in range(2):
            t = k * 1e-3 + s * 5e-4
            x = arm2.rk4(x, np.zeros(2), np.array([5e-4, 1.0]), tau_ext=np.array([0.0, 0.1 * t]))
        assert np.allclose(sampled.states[k + 1], x, rtol=1e-13, atol=1e-15)
    with pytest.raises(ValueError, match=r"arm2_elastic: tau_ext must give one torque per joint, shape \(2,\)"):
        simulate(arm2, x0=x0, tau_ext=0.1, timepts=times)
    with pytest.raises(ValueError, match="one torque per joint"):
        simulate(arm2, x0=x0, tau_ext=lambda t, x: np.zeros(3), timepts=times)


def test_result_signals_go_to_the_csv_and_clashing_names_are_refused(arm2, tmp_path):
    run = sc.arm2_collision(react=True, t_final=0.05)
    path = run.to_csv(tmp_path / "run.csv")
    header = path.read_text().splitlines()[0].split(",")
    assert header[-4:] == ["residual_1 [N m]", "residual_2 [N m]", "tau_ext_1 [N m]", "tau_ext_2 [N m]"]
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    assert np.array_equal(data[:, -2:], run.signals["tau_ext"])
    assert np.array_equal(run.head(3).signals["residual"], run.signals["residual"][:3])
    run.signals["q_1"] = run.states[:, 0]
    with pytest.raises(ValueError, match="CSV columns q_1 appear twice"):
        run.to_csv(tmp_path / "bad.csv")


def test_generated_tip_kinematics_equal_the_planar_formula(arm2):
    """pose_tip and jacobian_tip of the planar chain (x-z plane of the base) against the tip of link 2 written out:
    (l1 sin a1 + l2 sin a2, -l1 cos a1 - l2 cos a2), a2 = q1 + q2; the rotation about -y by a2."""
    from runtime.scenarios.arms import tip_in_plane

    l1, l2 = arm2.module.PARAMS["l_1"], arm2.module.PARAMS["l_2"]
    for x in arm2.module.sample_states(20, seed=5):
        a1, a2 = x[0], x[0] + x[1]
        pos = np.array([l1 * math.sin(a1) + l2 * math.sin(a2), -l1 * math.cos(a1) - l2 * math.cos(a2)])
        J = np.array([[l1 * math.cos(a1) + l2 * math.cos(a2), l2 * math.cos(a2)],
                      [l1 * math.sin(a1) + l2 * math.sin(a2), l2 * math.sin(a2)]])
        T = arm2.pose_tip(x)
        c, s = math.cos(a2), math.sin(a2)
        assert np.allclose(T[:, :3], [[c, 0, -s], [0, 1, 0], [s, 0, c]], rtol=0, atol=1e-15)
        assert np.allclose(T[[0, 2], 3], pos, rtol=0, atol=1e-15) and abs(T[1, 3]) < 1e-300
        Jg = arm2.jacobian_tip(x)
        assert np.allclose(Jg[[0, 2]], J, rtol=0, atol=1e-15) and np.allclose(Jg[[1, 3, 5]], 0, atol=0)
        assert np.allclose(Jg[4], [-1, -1], rtol=0, atol=0)  # both joints about -y
        got = tip_in_plane(arm2, x)
        assert np.array_equal(got[0], T[[0, 2], 3]) and np.array_equal(got[1], Jg[[0, 2]])


def test_state_from_coordinates_needs_a_guess_for_an_arm(arm2):
    from runtime.controllers import state_from_coordinates

    z = arm2.linearizing_coordinates(arm2.module.sample_states(1, seed=2)[0])
    with pytest.raises(ValueError, match="arm2_elastic: give a guess"):
        state_from_coordinates(arm2, z)
    x = sc.matched_joint_state(arm2, z)
    assert np.allclose(arm2.linearizing_coordinates(x), z, rtol=1e-10, atol=1e-12)
    loose = state_from_coordinates(arm2, z, guess=x + 0.01, tol=1e-6)
    assert np.abs(arm2.linearizing_coordinates(loose) - z).max() <= 1e-6 * max(1.0, np.abs(z).max())
    for bad in (0.0, -1e-10, float("nan")):
        with pytest.raises(ValueError, match=r"arm2_elastic: state_from_coordinates tol must be a finite number > 0"):
            state_from_coordinates(arm2, z, guess=x, tol=bad)


def test_one_dof_tau_ext_must_be_a_number_or_a_callable():
    f = generated.load("saft_elastic")
    x0 = np.zeros(4)
    with pytest.raises(ValueError, match="saft_elastic: tau_ext must be a number or a callable"):
        simulate(f, 0.01, x0, tau_ext=[0.1, 0.2])
    a = simulate(f, 0.01, x0, tau_ext=np.float64(0.1))
    b = simulate(f, 0.01, x0, tau_ext=lambda t, x: 0.1)
    assert np.array_equal(a.states, b.states) and a.states[-1, 0] > 0


def test_observer_hook_integrates_the_residual_with_the_plant_and_restarts_on_a_reaction(arm2):
    """simulate(observer=...): the momentum residual (8.9-8.10) integrated beside the arm equals the first-order
    filter of tau_ext; an observer that changes the controller at a sample restarts the integration there, and
    the recorded inputs are those of the law in effect at each sample (not the final law for all)."""
    from runtime.collision import ResidualObserver

    x0 = np.array(arm2.module.NOMINAL_STATE, dtype=float)
    times = np.linspace(0.0, 0.5, 501)
    push = np.array([0.0, 0.05])
    run = simulate(arm2, x0=x0, timepts=times, tau_ext=lambda t, x: push * (t > 0.1), rtol=1e-11, atol=1e-11,
                   max_step=1e-3, observer=ResidualObserver(arm2, 50.0, filter=True))
    r, y = run.signals["residual"], run.signals["filtered"]
    assert np.abs(r[:, 1]).max() > 0.02 and np.abs(r - y).max() <= 1e-4 * np.abs(y).max()
    gain = {"k": 0.0}

    class Switch(ResidualObserver):
        def sample(self, t, x, z):
            if gain["k"] == 0.0 and np.abs(self.residual(x, z)).max() > 0.02:
                gain["k"], gain["t"] = 1.0, t
                return True
            return False

    def law(t, x):
        return -gain["k"] * x[arm2.module.LINKS * 3:]  # motor damping once switched on

    run = simulate(arm2, x0=x0, controller=law, timepts=times, tau_ext=lambda t, x: push * (t > 0.1),
                   observer=Switch(arm2, 50.0))
    before = run.time < gain["t"]
    assert np.all(run.inputs[before] == 0.0) and np.abs(run.inputs[~before]).max() > 0
    with pytest.raises(ValueError, match="observer is integrated with the plant in continuous runs"):
        simulate(arm2, 0.01, x0, observer=ResidualObserver(arm2, 50.0), mode="sampled")
