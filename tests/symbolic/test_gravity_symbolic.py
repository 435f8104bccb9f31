"""The generic gravity-cancellation construction against the closed forms of chapter 7."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp
from scipy import optimize

from symbolic import catalog, models
from symbolic.derive import gravity


def test_generic_construction_equals_7_47_for_the_elastic_saft():
    m = models.saft_elastic()
    g = gravity.build(m)
    q, th, dq, dth = m.state
    M, B, K, D_q, D_t, mm, d, g0 = sp.symbols("M B K D_q D_theta m d g0")
    closed = gravity.closed_form_positions(g)
    assert sp.simplify(closed[0] - (th - mm * g0 * d * sp.sin(q) / K)) == 0  # (7.10)
    x0 = gravity.state_from_positions(g).xreplace(dict(zip(g.w, closed)))
    assert sp.simplify(x0[3] - (dth - mm * g0 * d * sp.cos(q) * dq / K)) == 0  # (7.11)
    tau0 = sp.Symbol("tau0")
    u, _ = gravity.cancellation_law(g, x0, sp.Matrix([tau0]))
    mdg = mm * d * g0
    tau_g = mdg * ((1 - B / K * dq**2) * sp.sin(q) - B * mdg / (M * K) * sp.sin(q) * sp.cos(q)
                   + (M * D_t - B * D_q) / (K * M) * dq * sp.cos(q) + B / M * (th - q) * sp.cos(q))  # (7.47)
    assert sp.simplify(sp.expand(u[0] - (tau_g + tau0))) == 0


def test_position_and_velocity_equations_split_as_in_chapter_7():
    for name in ("avsa_cubic", "vsa2", "awas"):
        g = gravity.build(catalog.get(name))
        assert len(g.w) == len(g.v) == 2
        assert not (g.F.free_symbols & set(g.v))  # (7.33), (7.46): positions only
        assert g.rates.shape == (2, 1)


def test_cardano_matches_the_cubic_and_the_newton_equation():
    m = models.saft_cubic()
    g = gravity.build(m)
    closed = gravity.closed_form_positions(g)
    nominal = m.nominal
    for x in ((0.3, 0.1, 0.0, 0.0), (2.5, 3.1, 0.2, -0.1), (-1.2, -0.7, 0.0, 0.4)):
        sub = {**dict(zip(m.state, x)), **nominal}
        theta0 = float(closed[0].xreplace(sub))
        residual = float(g.F[0].xreplace({**sub, g.w[0]: theta0}))
        assert abs(residual) < 1e-12  # tau_e(phi0) = tau_e(phi) + g(q) (7.21)


# ------------------------------------------------------------- (7.12, 7.32) where A(x) is not constant
# Hand-derived y^[r] for a link M q'' + D_q q' + sum tau_ei(phi_i) + g(q) = 0 driven through cubic
# transmissions tau_ei = K phi_i + K_c phi_i^3 by motors B theta_i'' + D_theta theta_i' - tau_ei = tau_i:
# q'''' and (antagonistic) sigma'' by the chain rule, written out here independently of symbolic/derive.


def _cubic(m):
    v = {s.name: float(val) for s, val in m.nominal.items()}
    K, Kc = v["K"], v["K_c"]
    laws = (lambda p: K * p + Kc * p**3, lambda p: K + 3 * Kc * p**2, lambda p: 6 * Kc * p, lambda p: 6 * Kc)
    return v, laws


def _output_derivatives(v, laws, x, u, gravity=True):
    """(q'''' [, sigma'']) of the SAFT (one motor) or antagonistic (two motors) cubic model at (x, u)."""
    te, s, ds, dds = laws
    n = len(x) // 2
    q, th, dq, dth = x[0], np.array(x[1:n]), x[n], np.array(x[n + 1:])
    M, Dq, B, Dt = v["M"], v["D_q"], v["B"], v["D_theta"]
    mgd = v["m"] * v["g0"] * v["d"] if gravity else 0.0
    g, g1, g2 = mgd * np.sin(q), mgd * np.cos(q), -mgd * np.sin(q)
    phi, dphi = q - th, dq - dth
    ddth = (te(phi) - Dt * dth + np.asarray(u)) / B
    ddq = (-Dq * dq - te(phi).sum() - g) / M
    dddq = (-Dq * ddq - (s(phi) * dphi).sum() - g1 * dq) / M
    ddphi = ddq - ddth
    d4q = (-Dq * dddq - (ds(phi) * dphi**2 + s(phi) * ddphi).sum() - g2 * dq**2 - g1 * ddq) / M
    dd_sigma = (dds(phi) * dphi**2 + ds(phi) * ddphi).sum()
    return np.array([d4q, dd_sigma][:n - 1])


def _gravity_free_state(v, laws, x):
    """x0 with the same q, dq, ddq, dddq (and sigma, dsigma): positions by fsolve, rates by a linear solve."""
    te, s, ds, _ = laws
    n = len(x) // 2
    q, th, dq, dth = x[0], np.array(x[1:n]), x[n], np.array(x[n + 1:])
    mgd = v["m"] * v["g0"] * v["d"]
    phi, dphi = q - th, dq - dth
    if n == 2:
        eqs = lambda w: [te(q - w[0]) - te(phi[0]) - mgd * np.sin(q)]  # noqa: E731
    else:
        eqs = lambda w: [te(q - w).sum() - te(phi).sum() - mgd * np.sin(q), s(q - w).sum() - s(phi).sum()]  # noqa
    w = optimize.fsolve(eqs, th, xtol=1e-12)
    phi0 = q - w
    rows = [s(phi0), ds(phi0)][:n - 1]
    rhs = [(s(phi) * dphi).sum() + mgd * np.cos(q) * dq, (ds(phi) * dphi).sum()][:n - 1]
    dphi0 = np.linalg.solve(np.array(rows), np.array(rhs))
    return np.array([q, *w, dq, *(dq - dphi0)])


@pytest.mark.parametrize("name, states", [
    ("saft_cubic", [(0.9, 0.5, 0.7, -0.4), (-1.3, -1.6, -0.3, 0.8)]),
    ("avsa_cubic", [(0.8, 0.2, 1.3, 0.5, -0.3, 0.9), (-0.6, -1.1, -0.1, -0.7, 0.4, -0.5)]),
])
def test_cancellation_law_matches_the_hand_derived_form_where_A_varies(name, states):
    """u = A(x)^-1 (A0(x0) u0 + b0(x0) - b(x)) (7.12, 7.32): with the gravity-loaded (b, A) at x and the
    gravity-free twin's (b0, A0) at x0, both hand-derived, the generated law must make the loaded model's
    y^[r] equal the twin's. For cubic springs A depends on the deflections, so A(x) != A0(x0) here."""
    m = catalog.get(name)
    g = gravity.build(m)
    v, laws = _cubic(m)
    u0 = np.array([0.03, -0.02][:len(m.inputs)])
    for x in states:
        x = np.array(x, dtype=float)
        x0 = _gravity_free_state(v, laws, x)
        sub = {**m.nominal, **dict(zip(m.state, x))}
        # the derivation's own gravity-free state agrees with the hand-solved one
        assert np.abs([float(e.xreplace({**sub, **dict(zip(g.w, x0[1:len(x) // 2]))})) for e in g.F]).max() < 1e-10
        rates = [float(e.xreplace({**sub, **dict(zip(g.w, x0[1:len(x) // 2]))})) for e in g.rates]
        np.testing.assert_allclose(rates, x0[len(x) // 2 + 1:], rtol=1e-9, atol=1e-12)
        law, _ = gravity.cancellation_law(g, sp.Matrix(x0), sp.Matrix(u0))
        u = np.array([float(e.xreplace(sub)) for e in law])
        loaded = _output_derivatives(v, laws, x, u)
        twin = _output_derivatives(v, laws, x0, u0, gravity=False)
        np.testing.assert_allclose(loaded, twin, rtol=1e-9, atol=1e-9 * np.abs(twin).max())
        # and u is not the gravity-loaded inputs' own A(x) u0 form: A(x) differs from A0(x0) at these states
        naive_b = _output_derivatives(v, laws, x, 0 * u0)
        naive_A = np.array([_output_derivatives(v, laws, x, e) - naive_b for e in np.eye(len(u0))]).T
        assert np.abs(naive_A @ u0 - (twin - _output_derivatives(v, laws, x0, 0 * u0, gravity=False))).max() \
            > 1e-3 * np.abs(naive_A @ u0).max()


def test_cubic_antagonistic_closed_form_only_for_identical_cubic_springs_and_it_zeroes_7_33():
    """(7.36) in closed form is derived for avsa_cubic only, and its positions make the position equations F of
    (7.33) vanish at seeded states (sympy evaluation, independent of the emitted code)."""
    assert gravity.cubic_antagonistic_positions(gravity.build(catalog.get("vsa2"))) is None
    m = catalog.get("avsa_cubic")
    g = gravity.build(m)
    w, checks = gravity.cubic_antagonistic_positions(g)
    assert len(checks) == 4
    values = {sp.Symbol(p.name): p.value for p in m.params}
    rng = np.random.default_rng(2)
    for _ in range(5):
        phi1, phi2 = rng.uniform(0.3, 0.8), -rng.uniform(0.3, 0.8)
        q = rng.uniform(-0.5, 0.5)
        x = dict(zip(m.state, (q, q - phi1, q - phi2, 0.0, 0.0, 0.0)))
        sub = {**values, **x}
        w_num = [float(e.xreplace(sub)) for e in w]
        F = g.F.xreplace({**sub, **dict(zip(g.w, w_num))})
        assert max(abs(float(e)) for e in F) < 1e-12
