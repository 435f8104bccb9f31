"""Generalized-momentum residual for collision detection from encoders (thesis ch. 8).

p = dT/d(dq) + sum_i dT/d(dtheta_i) over the motors that the transmissions couple to the link (SAFT:
theta; antagonistic: theta1, theta2; serial: theta, not theta_c). Its rate along the dynamics is
p' = beta(x, u) + tau_ext with beta free of the flexibility torques: (8.2), (8.5) give
    r = K_I (p - rho),  rho' = beta(x, u) + r,  so  r' = K_I (tau_ext - r),
independent of the stiffness and of the control law. At the control period T the discrete update is
rho_{k+1} = rho_k + T (beta(x_k, u_k) + r_k) with r_k = K_I (p(x_k) - rho_k).
"""

from __future__ import annotations

import sympy as sp

from ..models.base import Model, derivative
from .lie import DerivationError
from .spec import Arg, FunctionSpec


class ObserverDerivationError(DerivationError):
    """The momentum observer of the model cannot be derived (ch. 8-9)."""


def momentum(model: Model) -> tuple[sp.Expr, sp.Expr]:
    """(p, beta): the coupled momentum and its rate without tau_ext."""
    n = len(model.state)
    vel = dict(zip(model.state[: n // 2], model.state[n // 2:]))
    coupled = [model.state[0]] + [s for s in model.state[1: n // 2] if s.name in model.deflections.values()]
    p = sp.Add(*[derivative(model.kinetic, vel[s]) for s in coupled])
    rate = model.f + model.G * sp.Matrix(model.inputs)
    # distribute the inertia one level (B (tau + tau_e - D dtheta) / B -> tau + tau_e - D dtheta) so that the
    # flexibility torques of link and motors cancel term by term, structurally
    beta = sp.Add(*[sp.expand(derivative(p, s) * rate[i], deep=False)
                    for i, s in enumerate(model.state) if derivative(p, s) != 0])
    positions = set(model.state[1: n // 2])
    if beta.free_symbols & positions:
        raise ObserverDerivationError(
            f"model {model.name!r}: the momentum rate depends on the motor positions "
            f"{sorted(s.name for s in beta.free_symbols & positions)}: the residual (8.2, 8.5) would depend on "
            f"the transmission; the link must be driven only through the flexibility torques"
        )
    return p, beta


def observer_functions(model: Model, X: Arg, U: Arg) -> list[FunctionSpec]:
    p, beta = momentum(model)
    rho, K_I, T = sp.symbols("rho K_I T_s")
    obs = Arg("obs", (rho, K_I, T), "residual state rho [N m s], gain K_I [1/s], control period T [s]")
    r = K_I * (p - rho)
    return [
        FunctionSpec("momentum", "coupled generalized momentum p_sum (8.2, 8.5)", (X,), "p_sum", sp.Matrix([p]), (),
                     "p_sum [N m s]"),
        FunctionSpec("momentum_rate", "known part of dp_sum/dt: tau - damping - g(q) (8.2, 8.5)", (X, U), "beta",
                     sp.Matrix([beta]), (), "beta [N m]"),
        FunctionSpec("residual_update", "discrete momentum residual at the control period (8.2, 8.5)", (X, U, obs),
                     "r", sp.Matrix([r, rho + T * (beta + r)]), (2,), "(r_k [N m], rho_{k+1})"),
    ]
