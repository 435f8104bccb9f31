"""The generic gravity-cancellation construction against the closed forms of chapter 7."""

from __future__ import annotations

import sympy as sp

from symbolic import models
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
        g = gravity.build(models.get(name))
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
