"""Dynamic gravity cancellation (thesis ch. 7), one construction for every typology.

The gravity-loaded model must reproduce the linearizing outputs of its gravity-free twin (f0 = f + e g):
with x0 the twin's state having the same linearizing coordinates, z0(x0) = z(x), the law is
    u = A(x)^-1 (A0(x0) u0 + b0(x0) - b(x))                       (7.12, 7.19, 7.32, 7.45)
x0 keeps q and dq. Its motor positions w solve the position-level equations (ddq and sigma equal,
7.21, 7.33, 7.46), by Newton's method or in closed form (7.10-7.11, Cardano for the cubic SAFT); its
motor rates solve the velocity-level equations (dddq and dsigma equal), which are linear (7.23).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import sympy as sp

from ..models.base import TAU, Model, antiderivative, derivative, jacobian
from .control import explicit_solve
from .lie import Derivation, DerivationError, derive
from .spec import Arg, Check, FunctionSpec


class GravityDerivationError(DerivationError):
    """The gravity-free twin or the cancellation law cannot be derived (ch. 7)."""


def gravity_free(model: Model) -> Model:
    """The same model with g(q) = 0."""
    f0 = model.f + model.e_ext * model.gravity
    return replace(model, name=model.name + "_gravity_free", f=f0, gravity=sp.S.Zero)


@dataclass
class GravityFree:
    """Symbolic pieces of the gravity-free state x0 and of the cancellation law."""

    model: Model
    d: Derivation  # of the gravity-loaded model
    d0: Derivation  # of the gravity-free twin
    x0: tuple[sp.Symbol, ...]  # symbols of the twin's state (q, dq shared with x)
    w: tuple[sp.Symbol, ...]  # unknown motor positions of x0
    v: tuple[sp.Symbol, ...]  # unknown motor rates of x0
    F: sp.Matrix  # position-level equations F(x, w) = 0
    rates: sp.Matrix  # v as explicit functions of (x, w)
    rates_margin: sp.Expr  # > 0 where the rate equations are regular


def _motor_symbols(model: Model):
    n = len(model.state)
    pos, vel = model.state[1: n // 2], model.state[n // 2 + 1:]
    return pos, vel


def build(model: Model, d: Derivation | None = None) -> GravityFree:
    d = derive(model) if d is None else d
    twin = gravity_free(model)
    d0 = derive(twin)
    pos, vel = _motor_symbols(model)
    w = tuple(sp.Symbol(s.name + "_0") for s in pos)
    v = tuple(sp.Symbol(s.name + "_0") for s in vel)
    n = len(model.state)
    q, dq = model.state[0], model.state[n // 2]
    x0 = (q, *w, dq, *v)
    to0 = dict(zip(model.state, x0))
    position_eqs, velocity_eqs = [], []
    for z, z0 in zip(d.coordinates, d0.coordinates):
        if z in (q, dq):
            continue
        e = z0.xreplace(to0) - z
        (velocity_eqs if e.free_symbols & set(v) else position_eqs).append(e)
    m = len(w)
    if len(position_eqs) != m or len(velocity_eqs) != m:
        raise GravityDerivationError(
            f"model {model.name!r}: expected {m} position-level and {m} velocity-level equations for the "
            f"gravity-free state, found {len(position_eqs)} and {len(velocity_eqs)}"
        )
    E = sp.Matrix(velocity_eqs)
    Jv = jacobian(E, v)
    if any(derivative(Jv[i, j], s) != 0 for i in range(m) for j in range(m) for s in v):
        raise GravityDerivationError(f"model {model.name!r}: the velocity-level equations are not linear in the rates")
    c = -E.xreplace({s: 0 for s in v})
    rates, margin = explicit_solve(Jv, c)
    return GravityFree(model, d, d0, x0, w, v, sp.Matrix(position_eqs), rates, margin)


def newton_step(g: GravityFree) -> tuple[sp.Matrix, sp.Expr, sp.Expr]:
    """w - J^-1 F(w), the step size max |J^-1 F|, and the regularity margin of J."""
    J = jacobian(g.F, g.w)
    delta, margin = explicit_solve(J, g.F)
    step = sp.Abs(delta[0]) if len(g.w) == 1 else sp.Max(*[sp.Abs(e) for e in delta])
    return sp.Matrix(g.w) - delta, step, margin


def state_from_positions(g: GravityFree) -> sp.Matrix:
    """x0 as a function of (x, w): q, w, dq, rates(x, w)."""
    n = len(g.model.state)
    return sp.Matrix([g.x0[0], *g.w, g.x0[n // 2], *g.rates])


def closed_form_positions(g: GravityFree) -> sp.Matrix | None:
    """SAFT with a closed-form inverse deflection: theta0 = q - tau_e^-1(tau_e(phi) + g(q)) (7.11, 7.21)."""
    model = g.model
    if model.inverse_deflection is None:
        return None
    q = model.state[0]
    tau_e = dict(model.flexibility)["tau_e"]
    return sp.Matrix([q - model.inverse_deflection.subs(TAU, tau_e + model.gravity)])


def cancellation_law(g: GravityFree, x0: sp.Matrix, u0: sp.Matrix) -> tuple[sp.Matrix, sp.Expr]:
    """u = A(x)^-1 (A0(x0) u0 + b0(x0) - b(x)) with x0 given as expressions (or symbols)."""
    sub = dict(zip(g.model.state, x0))
    A0, b0 = g.d0.A.xreplace(sub), g.d0.b.xreplace(sub)
    return explicit_solve(g.d.A, A0 * u0 + b0 - g.d.b)


NEWTON_ITERATIONS = 20  # at most; the casadi backend unrolls this many
# Converged when the Newton step is below NEWTON_TOL * max(1, |w|): with quadratic convergence the error
# left after that step is of order NEWTON_TOL^2, far below double precision.
NEWTON_TOL = 1e-10


def gravity_functions(model: Model, d: Derivation, X: Arg, U0: Arg) -> list[FunctionSpec]:
    """Specs of the gravity-free state and the cancellation law (and, for SAFTs with a closed-form
    inverse deflection, the PD regulator with exact gravity cancellation 7.65-7.67 and its V)."""
    g = build(model, d)
    n, m = len(model.state), len(g.w)
    W = Arg("w", g.w, f"motor positions of the gravity-free state ({', '.join(s.name for s in g.w)})")
    guess = Arg("guess", tuple(sp.Symbol(f"guess_{s.name}") for s in g.w), "Newton start for those positions")
    X0 = Arg("x0", g.x0, "gravity-free state")
    x0_doc = f"gravity-free state ({', '.join(s.name for s in g.x0)}), then (iterations, last Newton step)"
    x0 = state_from_positions(g)
    to_x0 = dict(zip(model.state, x0))
    range_checks = tuple(
        Check(expr.xreplace(to_x0), f"no gravity-free state inside the mechanical range: it would violate {text}")
        for text, expr in model.limits
    )
    rate_check = Check(g.rates_margin, "the gravity-free state's rate equations are singular (7.23)")
    w_next, step, jac_margin = newton_step(g)
    newton_checks = (
        Check(jac_margin, "the Jacobian of the gravity-free position equations (7.21, 7.33, 7.46) is singular: "
              "Newton cannot continue, and there may be no gravity-free state here"),
        Check(sp.S.One, f"Newton's method did not converge in {NEWTON_ITERATIONS} iterations: there may be no "
              "gravity-free state with the same linearizing coordinates (the transmissions cannot carry "
              "tau_e + g(q) at this stiffness)"),
    )
    specs = [
        FunctionSpec("gravity_torque", "link gravity torque g(q)", (X,), "g", sp.Matrix([model.gravity]), (),
                     "g(q) [N m]"),
        FunctionSpec("gravity_free_newton", "one Newton step on the position equations of the gravity-free state",
                     (X, W), "w_next", sp.Matrix([*w_next, step]), (m + 1,), "next positions, then the step size",
                     newton_checks[:1]),
        FunctionSpec("gravity_free_rates", "gravity-free state from its motor positions: rates from (7.23)",
                     (X, W), "x0", x0, (n,), "gravity-free state", (rate_check, *range_checks)),
    ]
    newton = FunctionSpec(
        "gravity_free_state", "gravity-free state x0 with z0(x0) = z(x), by Newton's method (7.21, 7.33, 7.46)",
        (X, guess), "x0", sp.Matrix([*x0, 0, 0]), (n + 2,), x0_doc, (*newton_checks, rate_check, *range_checks),
        template="newton", parts=(("x0", n), ("iterations", 1), ("step", 1)))
    closed = closed_form_positions(g)
    if closed is None:
        specs.append(newton)
        free_checks = newton.checks
    else:
        sub = dict(zip(g.w, closed))
        x0_closed = x0.xreplace(sub)
        free_checks = (Check(rate_check.expr.xreplace(sub), rate_check.message),
                       *[Check(c.expr.xreplace(sub), c.message) for c in range_checks])
        specs.append(FunctionSpec(
            "gravity_free_state", "gravity-free state x0 with z0(x0) = z(x), in closed form (7.10-7.11, 7.21-7.23)",
            (X, guess), "x0", sp.Matrix([*x0_closed, 0, 0]), (n + 2,), x0_doc, free_checks,
            parts=newton.parts))
        specs.append(replace(newton, name="gravity_free_state_newton"))
    u_law, law_margin = cancellation_law(g, sp.Matrix(g.x0), sp.Matrix(U0.symbols))
    law_check = Check(law_margin, "decoupling matrix A(x) is singular (or numerically so) at this state")
    specs.append(FunctionSpec(
        "gravity_cancellation_law", "u = A(x)^-1 (A0(x0) u0 + b0(x0) - b(x)) (7.12, 7.19, 7.32, 7.45)",
        (X, X0, U0), "u", u_law, (m,), "motor torques", (law_check,)))
    specs.append(FunctionSpec(
        "gravity_cancellation", "dynamic gravity cancellation: the loaded model reproduces the gravity-free one",
        (X, U0, guess), "u", sp.zeros(m + n + 2, 1), (m + n + 2,), "motor torques, then x0, iterations, step",
        (*free_checks, law_check), template="cancellation",
        parts=(("u", m), ("x0", n), ("iterations", 1), ("step", 1))))
    if closed is not None:
        specs += _pd_regulator(g, X, x0_closed, law_check)
    return specs


def _pd_regulator(g: GravityFree, X: Arg, x0: sp.Matrix, law_check: Check) -> list[FunctionSpec]:
    """(7.65)-(7.67): tau = tau_g + tau_0 with tau_0 = K_P (q_d - theta0) - K_D dtheta0 on the gravity-free
    motor variables theta0 = theta - K^-1 g(q), dtheta0 = dtheta - K^-1 g'(q) dq; and the Lyapunov function
    of Sect. 7.7, V = 1/2 M dq^2 + 1/2 B dtheta0^2 + U_e(q - theta0) + 1/2 K_P (q_d - theta0)^2."""
    model = g.model
    q_d, K_P, K_D = sp.symbols("q_d K_P K_D")
    PD = Arg("pd", (q_d, K_P, K_D), "set-point and gains (q_d [rad], K_P [N m/rad], K_D [N m s/rad])")
    q, theta0, dq, dtheta0 = x0
    tau0 = K_P * (q_d - theta0) - K_D * dtheta0
    tau, _ = cancellation_law(g, x0, sp.Matrix([tau0]))
    U_g = antiderivative(model.gravity, model.state[0])
    specs = [FunctionSpec("pd_regulator", "PD regulator with exact gravity cancellation (7.65-7.67)", (X, PD),
                          "tau", tau, (1,), "motor torque [N m]", (law_check,))]
    if model.potential is not None and U_g is not None:
        twin_energy = (model.kinetic + model.potential - U_g).xreplace(dict(zip(model.state, x0)))
        V = twin_energy + K_P * (q_d - theta0) ** 2 / 2
        specs.append(FunctionSpec("lyapunov", "Lyapunov function of the PD regulator (Sect. 7.7)", (X, PD), "V",
                                  sp.Matrix([V]), (), "V [J]"))
    return specs
