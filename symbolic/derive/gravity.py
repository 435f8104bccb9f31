"""Dynamic gravity cancellation (thesis ch. 7), one construction for every typology.

The gravity-loaded model must reproduce the linearizing outputs of its gravity-free twin (f0 = f + e g):
with x0 the twin's state having the same linearizing coordinates, z0(x0) = z(x), the law is
    u = A(x)^-1 (A0(x0) u0 + b0(x0) - b(x))                       (7.12, 7.19, 7.32, 7.45)
x0 keeps q and dq. Its motor positions w solve the position-level equations (ddq and sigma equal,
7.21, 7.33, 7.46), by Newton's method or in closed form (7.10-7.11, Cardano for the cubic SAFT); its
motor rates solve the velocity-level equations (dddq and dsigma equal), which are linear (7.23). For the
antagonistic joint with two identical cubic springs the position equations (7.34)-(7.35) reduce to (7.36),
solved here in closed form and emitted beside Newton (gravity_free_state_closed_form).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import sympy as sp

from ..models.base import PHI, TAU, Model, antiderivative, derivative, jacobian, max_of, real_abs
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
    """w - J^-1 F(w), the step size max |J^-1 F| (real_abs: no exp(re(...))), and the regularity margin of J."""
    J = jacobian(g.F, g.w)
    delta, margin = explicit_solve(J, g.F)
    step = max_of([real_abs(e) for e in delta])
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


def cubic_antagonistic_positions(g: GravityFree) -> tuple[sp.Matrix, tuple[Check, ...]] | None:
    """Antagonistic joint with two identical cubic springs tau_e = K phi + K_c phi^3 (7.22): the gravity-free
    motor positions of (7.33) in closed form, with the checks where none exists; None for other models.

    (7.34)-(7.35): tau_e(phi10) + tau_e(phi20) = a1 = tau_e(phi1) + tau_e(phi2) + g(q) and sigma(phi10) +
    sigma(phi20) = sigma_t put phi10 = R cos(alpha), phi20 = R sin(alpha) on the circle R^2 = (sigma_t - 2K)/(3K_c).
    With s = cos(alpha) + sin(alpha), cos^3 + sin^3 = s (3 - s^2)/2, so (7.36) is the cubic
    u^3 - (sigma_t/K_c) u + 2 a1/K_c = 0 in u = R s = phi10 + phi20. Its middle root (trigonometric form) is the
    branch through a1 = 0, the only one for sigma_t < 4K (the left side of (7.36) is monotone there); then
    phi10 - phi20 = +-sqrt(2 R^2 - u^2), the sign of phi1 - phi2 picking one of the two mirror solutions."""
    model = g.model
    if model.typology != "antagonistic":
        return None
    q, t1, t2 = model.state[:3]
    te = dict(model.flexibility)
    laws = [sp.expand(te["tau_e1"].xreplace({t1: q - PHI})), sp.expand(te["tau_e2"].xreplace({t2: q - PHI}))]
    K, K_c = laws[0].coeff(PHI, 1), laws[0].coeff(PHI, 3)
    cubic = K * PHI + K_c * PHI**3
    if q in K.free_symbols | K_c.free_symbols or K_c == 0 or any(sp.expand(law - cubic) != 0 for law in laws):
        return None
    phi1, phi2 = q - t1, q - t2
    a1 = te["tau_e1"] + te["tau_e2"] + model.gravity  # the twin's springs carry the loaded ones and g(q) (7.33)
    sigma_t = model.stiffness
    arg = -3 * a1 / sigma_t * sp.sqrt(3 * K_c / sigma_t)
    u = 2 * sp.sqrt(sigma_t / (3 * K_c)) * sp.cos(sp.acos(arg) / 3 - 2 * sp.pi / 3)
    spread = 2 * (sigma_t - 2 * K) / (3 * K_c) - u**2  # (phi10 - phi20)^2 = 2 R^2 - u^2
    d = sp.sign(phi1 - phi2) * sp.sqrt(spread)
    checks = (
        Check(sigma_t - 2 * K, "the stiffness is at its minimum 2K: the circle (7.35) has radius 0 and (7.36) no "
              "solution with theta10 != theta20"),
        Check(1 - arg**2, "(7.36) has no root on the branch through a1 = 0: the springs cannot carry tau_e + g(q) "
              "at this stiffness"),
        Check(spread, "the root of (7.36) lies off the circle (7.35): no gravity-free state at this stiffness"),
        Check(real_abs(phi1 - phi2), "theta1 = theta2: the two mirror solutions of (7.36) meet and A(x) is singular"),
    )
    return sp.Matrix([q - (u + d) / 2, q - (u - d) / 2]), checks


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
    cubic = cubic_antagonistic_positions(g)
    if cubic is not None:  # (7.36) in closed form, beside Newton
        w_closed, cubic_checks = cubic
        sub = dict(zip(g.w, w_closed))
        specs.append(FunctionSpec(
            "gravity_free_state_closed_form", "gravity-free state x0 with z0(x0) = z(x), (7.33)-(7.36) in closed form",
            (X, guess), "x0", sp.Matrix([*x0.xreplace(sub), 0, 0]), (n + 2,), x0_doc,
            (*cubic_checks, *[Check(c.expr.xreplace(sub), c.message) for c in (rate_check, *range_checks)]),
            parts=newton.parts))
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
