"""SAFT: one motor driving the link through a (possibly nonlinear) flexible transmission, (3.2)-(3.4)."""

from __future__ import annotations

from typing import Mapping

import sympy as sp

from .base import (
    GRAVITY_PARAMS,
    LINK_PARAMS,
    PHI,
    TAU,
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


def saft(
    name: str,
    *,
    params: Mapping[str, Parameter | float] | list[Parameter],
    tau_e: sp.Expr | None = None,
    potential: sp.Expr | None = None,
    gravity: sp.Expr | None = None,
    inverse: sp.Expr | None = None,
    description: str = "",
    domain: Mapping[str, tuple[float, float]] | None = None,
) -> Model:
    """A SAFT joint from a flexibility torque tau_e(phi) or an elastic potential U_e(phi), phi = q - theta.

    M q'' + D_q q' + tau_e(phi) + g(q) = tau_ext,  B theta'' + D_theta theta' - tau_e(phi) = tau  (3.2)-(3.3)
    State (q, theta, dq, dtheta), input (tau,), output (q,). Needs params M, D_q, B, D_theta and, with the
    default gravity g(q) = m g0 d sin q, also m, d, g0. `inverse`: optional closed form of the deflection
    phi = tau_e^-1(TAU) (symbolic.models.TAU); it is checked numerically and gives the gravity-free state
    in closed form (7.11, 7.21); without it, that state comes from Newton's method.
    """
    P = make_params(name, params)
    require_params(name, P, LINK_PARAMS + ("B", "D_theta") + (GRAVITY_PARAMS if gravity is None else ()), "SAFT")
    q, theta, dq, dtheta, tau = sp.symbols("q theta dq dtheta tau")
    M, B, D_q, D_theta = sp.symbols("M B D_q D_theta")
    syms = {sp.Symbol(p.name) for p in P}
    tau_phi, U_phi = transmission_from(name, tau_e=tau_e, potential=potential, variables=(PHI,))
    check_free_symbols(name, "the flexibility torque", tau_phi, syms | {PHI})
    g, Ug = gravity_torque(gravity, q)
    check_free_symbols(name, "the gravity torque", g, syms | {q})

    if inverse is not None:
        inverse = sp.sympify(inverse)
        check_free_symbols(name, "the inverse deflection law", inverse, syms | {TAU})
        _check_inverse(name, P, tau_phi, inverse)
    phi = q - theta
    te = tau_phi.subs(PHI, phi)
    f = sp.Matrix([dq, dtheta, (-D_q * dq - te - g) / M, (te - D_theta * dtheta) / B])
    potential_x = None if U_phi is None or Ug is None else U_phi.subs(PHI, phi) + Ug
    return Model(
        name=name,
        typology="saft",
        description=description or f"SAFT joint {name}",
        state=(q, theta, dq, dtheta),
        inputs=(tau,),
        params=P,
        f=f,
        G=sp.Matrix([0, 0, 0, 1 / B]),
        e_ext=sp.Matrix([0, 0, 1 / M, 0]),
        outputs=(("q", q),),
        stiffness=derivative(tau_phi, PHI).subs(PHI, phi),
        flexibility=(("tau_e", te),),
        kinetic=(M * dq**2 + B * dtheta**2) / 2,
        potential=potential_x,
        nominal_state=(0.0, 0.0, 0.0, 0.0),
        domain=dict(domain or {"q": (-3.0, 3.0), "phi": (-0.5, 0.5), "dq": (-2.0, 2.0), "dtheta": (-2.0, 2.0)}),
        deflections={"phi": "theta"},
        motors={"theta": ("B", "D_theta")},
        gravity=g,
        inverse_deflection=inverse,
    )


def _check_inverse(name: str, params, tau_phi: sp.Expr, inverse: sp.Expr) -> None:
    """tau_e(inverse(tau)) == tau at a few torques with nominal parameters."""
    nominal = {sp.Symbol(p.name): p.value for p in params}
    for phi in (-0.7, -0.1, 0.0, 0.05, 0.4, 1.1):
        tau = float(tau_phi.subs(PHI, phi).subs(nominal))
        back = float(inverse.subs(TAU, tau).subs(nominal))
        if not abs(back - phi) <= 1e-9 * max(1.0, abs(phi)):
            raise ModelDefinitionError(
                f"model {name!r}: the inverse deflection law is wrong: tau_e({phi}) = {tau:.6g} but the inverse "
                f"gives phi = {back:.6g}; it must satisfy tau_e(inverse(tau)) = tau"
            )


def _saft_params(extra: list[Parameter]) -> list[Parameter]:
    """Nominal SAFT data of thesis 7.5 (parameters.md, saft_elastic and saft_cubic)."""
    return [
        Parameter("M", 8.333e-3, "kg m^2", "T", "8.333 N mm s^2, uniform rod of 0.5 m"),
        Parameter("B", 0.05, "kg m^2", "T", "50 N mm s^2"),
        Parameter("D_q", 1e-4, "N m s/rad", "T", "0.1 N mm s/rad"),
        Parameter("D_theta", 1e-3, "N m s/rad", "T", "1 N mm s/rad"),
        Parameter("K", 0.1, "N m/rad", "T", "100 N mm/rad (0.5 for the stiffer PD case)"),
        *extra,
        Parameter("m", 0.1, "kg", "T", "link mass"),
        Parameter("d", 0.25, "m", "T", "distance of the link centre of mass from the axis"),
        Parameter("g0", 9.81, "m/s^2", "T", "gravity acceleration; set 0 for a gravity-free twin"),
    ]


def saft_elastic() -> Model:
    """Elastic joint, tau_e = K phi (thesis 7.2, 7.5)."""
    K = sp.Symbol("K")
    return saft(
        "saft_elastic",
        params=_saft_params([]),
        potential=K * PHI**2 / 2,
        inverse=TAU / K,  # (7.10)
        description="SAFT with a linear spring, tau_e = K phi (thesis 7.2)",
    )


def saft_cubic() -> Model:
    """Nonlinear SAFT, tau_e = K phi + K_c phi^3 (thesis 7.2, 7.5)."""
    K, K_c = sp.symbols("K K_c")
    # Cardano for K phi + K_c phi^3 = tau (one real root): phi = sign(tau) (t - p / (3 t)) with p = K/K_c,
    # t = cbrt(|tau| / (2 K_c) + sqrt(tau^2 / (4 K_c^2) + p^3 / 27)); written odd in tau, the form has no
    # cancellation for either sign of tau (equations.md, Cardano).
    t = (sp.Abs(TAU) / (2 * K_c) + sp.sqrt(TAU**2 / (4 * K_c**2) + (K / K_c) ** 3 / 27)) ** sp.Rational(1, 3)
    return saft(
        "saft_cubic",
        inverse=sp.sign(TAU) * (t - K / (3 * K_c * t)),
        params=_saft_params([Parameter("K_c", 0.5, "N m/rad^3", "T", "500 N mm/rad^3")]),
        potential=K * PHI**2 / 2 + K_c * PHI**4 / 4,
        description="SAFT with a cubic spring, tau_e = K phi + K_c phi^3 (thesis 7.2)",
    )
