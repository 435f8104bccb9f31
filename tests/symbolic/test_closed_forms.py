"""The derived A(x), b(x) and stiffness equal the closed forms of equations.md (chapters 4 and 6)."""

from __future__ import annotations

import numpy as np
import sympy as sp

from symbolic import catalog, models
from symbolic.derive.control import fbl_law
from symbolic.derive.lie import derive
from symbolic.models.base import sample_states

q, th, t1, t2, tc, dq, dth, dt1, dt2 = sp.symbols("q theta theta1 theta2 theta_c dq dtheta dtheta1 dtheta2")
M, B, B_c, K, K_c = sp.symbols("M B B_c K K_c")


def _numeric_equal(model, expr, closed, n=100, tol=1e-11):
    """expr == closed at n seeded random states with nominal parameters."""
    f = sp.lambdify(list(model.state) + list(model.param_symbols), expr - closed, "math")
    g = sp.lambdify(list(model.state) + list(model.param_symbols), closed, "math")
    p = [pp.value for pp in model.params]
    for x in sample_states(model, np.random.default_rng(3), n):
        assert abs(f(*x, *p)) <= tol * max(1.0, abs(g(*x, *p)))


def test_saft_elastic_decoupling_is_K_over_MB():
    d = derive(models.saft_elastic())
    assert d.relative_degrees == (4,)
    assert sp.simplify(d.A[0, 0] - K / (M * B)) == 0


def test_saft_cubic_decoupling_and_drift_match_6_2():
    m = models.saft_cubic()
    d = derive(m)
    phi = q - th
    sigma, dsigma = K + 3 * K_c * phi**2, 6 * K_c * phi
    tau_e = K * phi + K_c * phi**3
    D_q, D_t, mm, dd, g0 = sp.symbols("D_q D_theta m d g0")
    g = mm * g0 * dd * sp.sin(q)
    ddq = -(tau_e + D_q * dq + g) / M
    dphi = dq - dth
    y3 = -(sigma * dphi + D_q * ddq + sp.diff(g, q) * dq) / M
    ddg = sp.diff(g, q) * ddq + sp.diff(g, q, 2) * dq**2
    b = -(dsigma * dphi**2 + sigma * ddq + D_q * y3 + ddg - sigma / B * (tau_e - D_t * dth)) / M  # (6.2)
    assert sp.simplify(d.A[0, 0] - sigma / (M * B)) == 0
    assert sp.simplify(sp.expand(d.b[0] - b)) == 0
    assert sp.simplify(d.coordinates[3] - y3) == 0


def test_antagonistic_decoupling_matches_6_9():
    for m in (models.avsa_cubic(), models.vsa2()):
        d = derive(m)
        assert d.relative_degrees == (4, 2)
        s = [sp.diff(tau, q) for _, tau in m.flexibility]  # sigma_i = d tau_ei / d phi_i
        ds = [sp.diff(s[0], t1), sp.diff(s[1], t2)]  # d sigma_i / d theta_i
        A = sp.Matrix([[s[0] / (M * B), s[1] / (M * B)], [ds[0] / B, ds[1] / B]])  # Gamma [...] (6.9)
        for i in range(2):
            for j in range(2):
                _numeric_equal(m, d.A[i, j], A[i, j])


def test_antagonistic_det_vanishes_exactly_at_theta1_equal_theta2():
    for m in (models.avsa_cubic(), models.vsa2()):
        d = derive(m)
        det = d.A[0, 0] * d.A[1, 1] - d.A[0, 1] * d.A[1, 0]
        assert sp.simplify(det.subs(t2, t1)) == 0
        f = sp.lambdify(list(m.state) + list(m.param_symbols), det, "math")
        p = [pp.value for pp in m.params]
        dets = [f(*x, *p) for x in sample_states(m, np.random.default_rng(5), 100)]  # pre-loaded states
        assert min(abs(v) for v in dets) > 0


def test_avsa_cubic_determinant_factors():
    """det A = 6 K_c (theta1 - theta2)(3 K_c phi1 phi2 - K) / (M B^2): theta1 = theta2 is one singular set."""
    d = derive(models.avsa_cubic())
    phi1, phi2 = q - t1, q - t2
    closed = 6 * K_c * (t1 - t2) * (3 * K_c * phi1 * phi2 - K) / (M * B**2)
    assert sp.simplify(d.A.det() - closed) == 0


def test_awas_determinant_closed_form():
    k_s, b, r_0 = sp.symbols("k_s b r_0")
    d = derive(models.awas())
    closed = -8 * b * k_s**2 * (r_0 - b * tc) ** 3 / (M * B * B_c)  # (6.14)
    assert sp.simplify(d.A.det() - closed) == 0


def test_serial_decoupling_matches_6_14():
    m = models.awas()
    d = derive(m)
    tau_e = dict(m.flexibility)["tau_e"]
    sigma = m.stiffness
    A = sp.Matrix([[sigma / (M * B), -sp.diff(tau_e, tc) / (M * B_c)],
                   [sp.diff(sigma, th) / B, sp.diff(sigma, tc) / B_c]])
    for i in range(2):
        for j in range(2):
            _numeric_equal(m, d.A[i, j], A[i, j])


def test_vsa2_minimum_stiffness_and_preloads():
    m = models.vsa2()
    k, R = sp.symbols("k R_over_L")
    at_zero = m.stiffness.subs({t1: q, t2: q})
    assert sp.simplify(at_zero - k * (R - 1) ** 2) == 0
    assert abs(float(at_zero.subs({k: 0.5, R: 1.75})) - 0.28125) < 1e-15
    nominal = {sp.Symbol(p.name): p.value for p in m.params}
    for pre, expected in ((0.8, 1.350), (0.9, 2.217), (1.0, 4.321)):  # parameters.md [D]
        val = float(m.stiffness.subs({q: 0, t1: -pre, t2: pre}).subs(nominal))
        assert abs(val - expected) < 5e-4


def test_awas_stiffness_and_coupled_torque():
    m = models.awas()
    k_s, b, r_0 = sp.symbols("k_s b r_0")
    r, phi = r_0 - b * tc, q - th
    assert sp.simplify(m.stiffness - 2 * k_s * r**2 * sp.cos(2 * phi)) == 0  # (4.9)
    flex = dict(m.flexibility)
    assert sp.simplify(flex["tau_e"] - k_s * r**2 * sp.sin(2 * phi)) == 0  # (4.8)
    assert sp.simplify(flex["psi_e"] + 2 * k_s * b * r * sp.sin(phi) ** 2) == 0  # (4.10), sign re-derived


def _lie(model, e, field):
    """L_field e = (d e/d x) field, written out here: one entry per column of field (f: one, G: one per input)."""
    return list(sp.Matrix([e]).jacobian(sp.Matrix(model.state)) * field)


def test_linearizing_coordinates_are_output_derivatives():
    """z = (q, dq, ddq, dddq, sigma, dsigma): each is the Lie derivative of the previous along f."""
    for name in catalog.BUILTIN:
        if catalog.get(name).typology == "arm":  # nested evaluation: tests/symbolic/test_arm_model.py
            continue
        m = catalog.get(name)
        d = derive(m)
        assert d.coordinates[0] == q and d.coordinates[1] == dq
        assert d.coordinate_names[:4] == ("q", "dq", "ddq", "dddq")
        _numeric_equal(m, d.coordinates[2], m.f[len(m.state) // 2])  # ddq is the link equation
        ddq = m.f[len(m.state) // 2]
        _numeric_equal(m, d.coordinates[3], _lie(m, ddq, m.f)[0])  # dddq = L_f ddq
        for j, e in enumerate(_lie(m, ddq, m.G)):  # L_G ddq = 0: the input does not reach dddq ...
            _numeric_equal(m, e, sp.S.Zero, n=20)
            _numeric_equal(m, d.A[0, j], _lie(m, d.coordinates[3], m.G)[j], n=20)  # ... but q'''': row 1 of A
        if len(d.relative_degrees) == 2:
            assert d.coordinate_names[4:] == ("sigma", "dsigma")
            assert d.coordinates[4] == m.stiffness
            _numeric_equal(m, d.coordinates[5], _lie(m, m.stiffness, m.f)[0])  # dsigma = L_f sigma
            for j, e in enumerate(_lie(m, m.stiffness, m.G)):  # and sigma'' only: row 2 of A
                _numeric_equal(m, e, sp.S.Zero, n=20)
                _numeric_equal(m, d.A[1, j], _lie(m, d.coordinates[5], m.G)[j], n=20)


def test_fbl_law_makes_b_plus_A_u_equal_v():
    """u = A^-1 (v - b) (6.3, 6.9, 6.12) for a one-input and a two-input model."""
    for name in ("saft_cubic", "avsa_cubic"):
        m = catalog.get(name)
        d = derive(m)
        v = sp.symbols(f"v0:{len(m.inputs)}")
        u, _ = fbl_law(d, v)
        for i, e in enumerate(d.b + d.A * u):
            _numeric_equal(m, e.subs(dict(zip(v, (0.3, -0.2)))), sp.Float((0.3, -0.2)[i]), n=20, tol=1e-9)
