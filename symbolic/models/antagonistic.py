"""Antagonistic VSA: two motors, each through its own nonlinear transmission, on one link (3.7)-(3.11)."""

from __future__ import annotations

from typing import Mapping

import sympy as sp

from .base import (
    GRAVITY_PARAMS,
    LINK_PARAMS,
    PHI,
    Model,
    Parameter,
    check_free_symbols,
    derivative,
    gravity_torque,
    make_params,
    require_params,
    transmission_from,
)


def _pair(x):
    return tuple(x) if isinstance(x, (tuple, list)) else (x, x)


def antagonistic(
    name: str,
    *,
    params: Mapping[str, Parameter | float] | list[Parameter],
    tau_e: sp.Expr | tuple[sp.Expr, sp.Expr] | None = None,
    potential: sp.Expr | tuple[sp.Expr, sp.Expr] | None = None,
    motors: tuple[tuple[str, str], tuple[str, str]] = (("B", "D_theta"), ("B", "D_theta")),
    gravity: sp.Expr | None = None,
    preload: float = 0.5,
    limits: tuple[tuple[str, sp.Expr], ...] = (),
    description: str = "",
    domain: Mapping[str, tuple[float, float]] | None = None,
) -> Model:
    """An antagonistic VSA from one transmission law (both identical) or a pair, in phi.

    M q'' + D_q q' + tau_e1(phi1) + tau_e2(phi2) + g(q) = tau_ext,
    B_i theta_i'' + D_i theta_i' - tau_ei(phi_i) = tau_i, phi_i = q - theta_i           (3.7)-(3.8)
    State (q, theta1, theta2, dq, dtheta1, dtheta2), inputs (tau1, tau2), outputs (q, sigma) with the
    device stiffness sigma = d tau_e1/d phi1 + d tau_e2/d phi2 (3.10). `motors` names the inertia and
    damping parameters of each motor (shared by default). `preload` sets the nominal state
    phi1 = -phi2 = preload, away from theta1 = theta2 where A(x) is singular (6.9). `limits` are
    (description, margin(phi)) pairs, margin > 0 inside the mechanical range of each transmission.
    """
    P = make_params(name, params)
    motor_names = tuple(n for pair in motors for n in pair)
    require_params(name, P, LINK_PARAMS + motor_names + (GRAVITY_PARAMS if gravity is None else ()), "antagonistic VSA")
    q, t1, t2, dq, dt1, dt2, u1, u2 = sp.symbols("q theta1 theta2 dq dtheta1 dtheta2 tau1 tau2")
    M, D_q = sp.symbols("M D_q")
    (B1, D1), (B2, D2) = [(sp.Symbol(b), sp.Symbol(d)) for b, d in motors]
    syms = {sp.Symbol(p.name) for p in P}
    taus, pots = _pair(tau_e), _pair(potential)
    laws = [transmission_from(name, tau_e=t, potential=u, variables=(PHI,)) for t, u in zip(taus, pots)]
    for i, (tau_phi, _) in enumerate(laws, 1):
        check_free_symbols(name, f"the flexibility torque of transmission {i}", tau_phi, syms | {PHI})
    g, Ug = gravity_torque(gravity, q)
    check_free_symbols(name, "the gravity torque", g, syms | {q})

    phis = (q - t1, q - t2)
    te = [law[0].subs(PHI, ph) for law, ph in zip(laws, phis)]
    f = sp.Matrix([dq, dt1, dt2, (-D_q * dq - te[0] - te[1] - g) / M, (te[0] - D1 * dt1) / B1, (te[1] - D2 * dt2) / B2])
    G = sp.zeros(6, 2)
    G[4, 0], G[5, 1] = 1 / B1, 1 / B2
    sigma = sum(derivative(law[0], PHI).subs(PHI, ph) for law, ph in zip(laws, phis))
    U = None
    if all(law[1] is not None for law in laws) and Ug is not None:
        U = laws[0][1].subs(PHI, phis[0]) + laws[1][1].subs(PHI, phis[1]) + Ug
    return Model(
        name=name,
        typology="antagonistic",
        description=description or f"antagonistic VSA {name}",
        state=(q, t1, t2, dq, dt1, dt2),
        inputs=(u1, u2),
        params=P,
        f=f,
        G=G,
        e_ext=sp.Matrix([0, 0, 0, 1 / M, 0, 0]),
        outputs=(("q", q), ("sigma", sigma)),
        stiffness=sigma,
        flexibility=(("tau_e1", te[0]), ("tau_e2", te[1])),
        kinetic=(M * dq**2 + B1 * dt1**2 + B2 * dt2**2) / 2,
        potential=U,
        nominal_state=(0.0, -preload, preload, 0.0, 0.0, 0.0),
        domain=dict(
            domain
            or {"q": (-3.0, 3.0), "phi1": (0.2, 0.8), "phi2": (-0.8, -0.2), "dq": (-2.0, 2.0),
                "dtheta1": (-2.0, 2.0), "dtheta2": (-2.0, 2.0)}
        ),
        deflections={"phi1": "theta1", "phi2": "theta2"},
        motors={"theta1": tuple(motors[0]), "theta2": tuple(motors[1])},
        gravity=g,
        limits=tuple((f"{text} (phi{i})", expr.subs(PHI, ph)) for text, expr in limits for i, ph in enumerate(phis, 1)),
    )


def avsa_cubic() -> Model:
    """Two identical cubic transmissions in antagonistic arrangement, the SAFT data duplicated (7.5)."""
    K, K_c = sp.symbols("K K_c")
    return antagonistic(
        "avsa_cubic",
        params=[
            Parameter("M", 8.333e-3, "kg m^2", "T", "8.333 N mm s^2, as the SAFT link"),
            Parameter("D_q", 1e-4, "N m s/rad", "T", "0.1 N mm s/rad"),
            Parameter("B", 0.05, "kg m^2", "T", "each motor, 50 N mm s^2"),
            Parameter("D_theta", 1e-3, "N m s/rad", "T", "each motor, 1 N mm s/rad"),
            Parameter("K", 0.1, "N m/rad", "T", "each transmission, 100 N mm/rad"),
            Parameter("K_c", 0.5, "N m/rad^3", "T", "each transmission, 500 N mm/rad^3"),
            Parameter("m", 0.1, "kg", "T", "link mass"),
            Parameter("d", 0.25, "m", "T", "distance of the link centre of mass from the axis"),
            Parameter("g0", 9.81, "m/s^2", "T", "gravity acceleration; set 0 for a gravity-free twin"),
        ],
        potential=K * PHI**2 / 2 + K_c * PHI**4 / 4,
        description="antagonistic VSA with two identical cubic springs, tau_ei = K phi_i + K_c phi_i^3 (7.5)",
    )


def vsa2() -> Model:
    """VSA-II (thesis 4.1): per motor two four-bar pairs, beta(phi) = asin(R/L sin(phi/2)) - phi/2.

    Each four-bar stores k beta^2 / 2, so motor i's transmission has U_i = k beta(phi_i)^2, its torque
    tau_ei = 2 k beta beta' (4.2), (4.4) and stiffness 2 sigma(phi_i) (4.3), (4.5).
    """
    R_over_L, k = sp.symbols("R_over_L k")
    beta = sp.asin(R_over_L * sp.sin(PHI / 2)) - PHI / 2  # (4.1)
    return antagonistic(
        "vsa2",
        params=[
            Parameter("R_over_L", 1.75, "1", "T", "14/8"),
            Parameter("k", 0.5, "N m/rad", "T", "500 N mm/rad, torsional spring of each four-bar"),
            Parameter("M", 0.1, "kg m^2", "T", "0.1 printed without unit; read as kg m^2 [A]"),
            Parameter("B", 7.3e-3, "kg m^2", "T", "7.3 kg m mm, each motor"),
            Parameter("D_theta", 0.0, "N m s/rad", "T", "motor damping"),
            Parameter("D_q", 0.1, "N m s/rad", "T", "100 N mm s/rad"),
            Parameter("m", 0.2, "kg", "A", "link mass (lost in the PDF extraction)"),
            Parameter("d", 0.1, "m", "A", "centre of mass distance (lost in the PDF extraction)"),
            Parameter("g0", 9.81, "m/s^2", "T", "gravity acceleration; set 0 for a gravity-free twin"),
        ],
        potential=k * beta**2,
        preload=0.8,
        limits=(("|phi| < phi_max = 2 asin(L/R), the four-bar stop (4.1)",
                 2 * sp.asin(1 / R_over_L) - sp.Abs(PHI)),),
        description="VSA-II, antagonistic four-bar VSA (thesis 4.1-4.6)",
        # Mechanical stop |phi_i| < phi_max = 2 asin(L/R) = 1.2165 rad; sample pre-loaded states inside.
        domain={"q": (-3.0, 3.0), "phi1": (0.3, 1.1), "phi2": (-1.1, -0.3), "dq": (-2.0, 2.0),
                "dtheta1": (-2.0, 2.0), "dtheta2": (-2.0, 2.0)},
    )
