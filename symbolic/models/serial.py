"""Serial VSA: a principal motor through a transmission whose characteristic a secondary motor shapes (3.13)."""

from __future__ import annotations

from typing import Mapping

import sympy as sp

from .base import (
    GRAVITY_PARAMS,
    LINK_PARAMS,
    PHI,
    THETA_C,
    Model,
    ModelDefinitionError,
    Parameter,
    check_free_symbols,
    derivative,
    gravity_torque,
    make_params,
    require_params,
    transmission_from,
)


def serial(
    name: str,
    *,
    params: Mapping[str, Parameter | float] | list[Parameter],
    tau_e: sp.Expr | None = None,
    potential: sp.Expr | None = None,
    psi_e: sp.Expr | None = None,
    gravity: sp.Expr | None = None,
    limits: tuple[tuple[str, sp.Expr], ...] = (),
    description: str = "",
    domain: Mapping[str, tuple[float, float]] | None = None,
) -> Model:
    """A serial VSA from a potential U(theta_c, phi), or tau_e(theta_c, phi) (and optionally psi_e).

    M q'' + D_q q' + tau_e + g(q) = tau_ext,  B theta'' + D_theta theta' - tau_e = tau,
    B_c theta_c'' + D_theta_c theta_c' + psi_e = tau_c                                        (3.13)
    with tau_e = dU/dphi and psi_e = dU/dtheta_c. Given tau_e alone, U = int_0^phi tau_e dphi is
    integrated to get psi_e; pass psi_e= where sympy cannot. State (q, theta, theta_c, dq, dtheta,
    dtheta_c), inputs (tau, tau_c), outputs (q, sigma) with sigma = d tau_e / d phi (3.14).
    `limits`: (description, margin(theta_c, phi)) pairs, margin > 0 inside the mechanical range.
    """
    P = make_params(name, params)
    require_params(
        name, P, LINK_PARAMS + ("B", "D_theta", "B_c", "D_theta_c") + (GRAVITY_PARAMS if gravity is None else ()),
        "serial VSA",
    )
    q, th, tc, dq, dth, dtc, u, uc = sp.symbols("q theta theta_c dq dtheta dtheta_c tau tau_c")
    M, D_q, B, D_theta, B_c, D_c = sp.symbols("M D_q B D_theta B_c D_theta_c")
    syms = {sp.Symbol(p.name) for p in P}
    tau_phi, U_phi = transmission_from(name, tau_e=tau_e, potential=potential, variables=(THETA_C, PHI))
    check_free_symbols(name, "the flexibility torque", tau_phi, syms | {PHI, THETA_C})
    if psi_e is not None:
        psi_phi = sp.sympify(psi_e)
    elif U_phi is not None:
        psi_phi = derivative(U_phi, THETA_C)
    else:
        raise ModelDefinitionError(
            f"model {name!r}: sympy cannot integrate tau_e over phi to find the coupled torque psi_e = "
            f"dU/dtheta_c; pass potential= (U(theta_c, phi)) or psi_e= explicitly"
        )
    check_free_symbols(name, "the coupled flexibility torque psi_e", psi_phi, syms | {PHI, THETA_C})
    g, Ug = gravity_torque(gravity, q)
    check_free_symbols(name, "the gravity torque", g, syms | {q})

    sub = {PHI: q - th, THETA_C: tc}
    te, pe = tau_phi.subs(sub), psi_phi.subs(sub)
    f = sp.Matrix([dq, dth, dtc, (-D_q * dq - te - g) / M, (te - D_theta * dth) / B, (-pe - D_c * dtc) / B_c])
    G = sp.zeros(6, 2)
    G[4, 0], G[5, 1] = 1 / B, 1 / B_c
    U = None if U_phi is None or Ug is None or psi_e is not None else U_phi.subs(sub) + Ug
    return Model(
        name=name,
        typology="serial",
        description=description or f"serial VSA {name}",
        state=(q, th, tc, dq, dth, dtc),
        inputs=(u, uc),
        params=P,
        f=f,
        G=G,
        e_ext=sp.Matrix([0, 0, 0, 1 / M, 0, 0]),
        outputs=(("q", q), ("sigma", derivative(tau_phi, PHI).subs(sub))),
        stiffness=derivative(tau_phi, PHI).subs(sub),
        flexibility=(("tau_e", te), ("psi_e", pe)),
        kinetic=(M * dq**2 + B * dth**2 + B_c * dtc**2) / 2,
        potential=U,
        nominal_state=(0.0,) * 6,
        domain=dict(
            domain
            or {"q": (-3.0, 3.0), "phi": (-0.3, 0.3), "theta_c": (-1.0, 1.0), "dq": (-2.0, 2.0),
                "dtheta": (-2.0, 2.0), "dtheta_c": (-2.0, 2.0)}
        ),
        deflections={"phi": "theta"},
        motors={"theta": ("B", "D_theta"), "theta_c": ("B_c", "D_theta_c")},
        gravity=g,
        limits=tuple((text, sp.sympify(expr).subs(sub)) for text, expr in limits),
    )


def awas() -> Model:
    """AwAS (thesis 4.2): lever arm r = r_0 - b theta_c (4.7), U = k_s r^2 sin^2 phi.

    tau_e = k_s r^2 sin 2phi (4.8), sigma = 2 k_s r^2 cos 2phi (4.9), psi_e = dU/dtheta_c =
    -2 k_s b r sin^2 phi (4.10, sign re-derived in parameters.md).
    """
    k_s, r_0, b = sp.symbols("k_s r_0 b")
    r = r_0 - b * THETA_C
    lead = 2e-3 / (2 * 3.141592653589793)
    return serial(
        "awas",
        params=[
            Parameter("M", 0.1, "kg m^2", "T", "link inertia"),
            Parameter("D_q", 0.15, "N m s/rad", "T", "link damping"),
            Parameter("B", 8.5e-3, "kg m^2", "A", "rotor 3.4e-6 x gear 50^2"),
            Parameter("D_theta", 1e-3, "N m s/rad", "T", "principal motor damping"),
            Parameter("B_c", 5.3e-4, "kg m^2", "A", "rotor 1e-6 x gear 23^2"),
            Parameter("D_theta_c", 1e-3, "N m s/rad", "A", "secondary motor damping"),
            Parameter("k_s", 1.7e4, "N/m", "A", "gives about 166 N m/rad at r = 70 mm"),
            Parameter("r_0", 0.1, "m", "T", "initial lever arm"),
            Parameter("b", lead, "m/rad", "A", "2 mm ball-screw lead / (2 pi)"),
            Parameter("m", 1.5, "kg", "A", "link mass"),
            Parameter("d", 0.2, "m", "A", "centre of mass distance"),
            Parameter("g0", 9.81, "m/s^2", "T", "gravity acceleration; set 0 for a gravity-free twin"),
        ],
        potential=k_s * r**2 * sp.sin(PHI) ** 2,
        # The lever runs in (0, r_0] (4.7); r = r_0 itself (theta_c = 0) is allowed within 1e-12 r_0.
        limits=(("lever r = r_0 - b theta_c > 0 (4.7)", r),
                ("lever r <= r_0, i.e. theta_c >= 0 (4.7)", b * THETA_C + 1e-12 * r_0),
                ("|phi| < pi/4, where sigma > 0 (4.9)", sp.pi / 4 - sp.Abs(PHI))),
        description="AwAS, serial VSA with a lever of adjustable length (thesis 4.2, 4.7-4.11)",
        # Lever r in (30 mm, 100 mm): theta_c in (0, 0.07 / b); |phi| < pi/4 keeps sigma > 0.
        domain={"q": (-3.0, 3.0), "phi": (-0.3, 0.3), "theta_c": (0.0, 0.07 / lead), "dq": (-2.0, 2.0),
                "dtheta": (-2.0, 2.0), "dtheta_c": (-50.0, 50.0)},
    )
