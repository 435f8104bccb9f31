"""Function specs of every arm (planar or from a URDF): rigid-body terms, kinematics, the elastic-joint dynamics
(with a Cartesian wrench where the arm has a contact frame), the residual (8.9), gravity cancellation (7.60 in
closed form, Newton per joint for any joint) and the PD regulator (7.65-7.67).

Every spec carries the arm's straight-line program; the lowering emits only the definitions it needs.
Derivatives along the motion (dg/dt, d^2g/dt^2, dM/dt) are programs too (Program.rate), so nothing here
expands M(q) or g(q); so do the link rows' derivatives of feedback linearization (q^[4] through M^-1:
symbolic.derive.arms.fbl_specs), generated where every joint is compliant.
"""

from __future__ import annotations

from dataclasses import replace

import sympy as sp

from ..derive.arms import SOLVE_MESSAGE, _observer_specs, derive_arm, fbl_specs, twin_symbols
from ..derive.common import common_specs
from ..derive.control import explicit_solve
from ..derive.gravity import NEWTON_ITERATIONS
from ..derive.lie import Derivation
from ..models.arms import Arm, christoffel
from ..models.base import TAU, derivative, jacobian, max_of, min_of, real_abs
from .model import frame_ident
from ..derive.spec import Arg, Check, FunctionSpec, Solve


_ident = frame_ident  # pose_<ident>, jacobian_<ident>


def arm_functions(arm: Arm) -> tuple[Derivation, list[FunctionSpec]]:
    """The derivation and the function specs of the arm, derived once (the derivation extends its program)."""
    if arm.derived is None:
        arm.derived = _derive_functions(arm)
    if arm.derived == "rigid body":
        raise ValueError(f"arm {arm.name!r}: rigid_body_functions derived it; build it again for arm_functions")
    d, specs = arm.derived
    return d, list(specs)


def rigid_body_functions(arm: Arm) -> list[FunctionSpec]:
    """Only the rigid-body terms (M, C dq + g, C dq, g, inverse dynamics) and the frames' poses and Jacobians, the
    specs arm_functions derives for them, in a fraction of its time (the robot zoo compares these with
    Pinocchio). Once per arm, instead of arm_functions: its program then lacks what the others add."""
    if arm.derived is not None:
        raise ValueError(f"arm {arm.name!r} is derived already; build it again for rigid_body_functions")
    arm.derived = "rigid body"
    spec, X, _, _ = _spec_kit(arm)
    specs = _rigid_body_specs(arm, spec, X) + _frame_specs(arm, spec, X)
    program = tuple(arm.program.defs.items())
    return [replace(s, program=program + s.program) for s in specs]


def _spec_kit(arm: Arm):
    """spec(...) -> FunctionSpec, and the arguments x, u, tau_ext of the arm's functions."""
    X = Arg("x", arm.state, f"state ({', '.join(arm.state_names())})")
    U = Arg("u", arm.inputs, f"motor torques ({', '.join(s.name for s in arm.inputs)}) [N m]")
    T = Arg("tau_ext", (*arm.wrench, *arm.tau_ext_vector),
            f"external wrench (force [N], moment [N m], base axes) at frame {arm.contact_frame!r}, then link-side "
            f"torque per joint [N m]" if arm.wrench else "link-side external torque per joint [N m]")

    def spec(name, doc, args, out_name, out, shape, out_doc, checks=(), solves=(), **kw):
        return FunctionSpec(name, doc, args, out_name, sp.Matrix(out), shape, out_doc, tuple(checks),
                            solves=tuple(solves), **kw)

    return spec, X, U, T


def _rigid_body_specs(arm: Arm, spec, X: Arg) -> list[FunctionSpec]:
    n = arm.links
    A = Arg("a", arm.ddq, "link accelerations ddq [rad/s^2 or m/s^2]")
    tau_id = arm.recursions.rnea(arm.dq, arm.ddq, True, "i")
    return [
        spec("mass_matrix", "link inertia matrix M(q) (composite rigid bodies)", (X,), "M", arm.mass_matrix, (n, n),
             "M(q), row-major"),
        spec("nonlinear_effects", "C(q, dq) dq + g(q) (Newton-Euler)", (X,), "h", arm.nonlinear, (n,), "[N m]"),
        spec("coriolis_dq", "C(q, dq) dq (Newton-Euler without gravity)", (X,), "c", arm.coriolis_dq, (n,),
             "[N m]"),
        spec("gravity_torque", "gravity torque vector g(q) = dU_g/dq (Newton-Euler)", (X,), "g", arm.gravity_vector,
             (n,), "g(q) [N m]"),
        spec("inverse_dynamics", "link torques M(q) ddq + C(q, dq) dq + g(q) (recursive Newton-Euler)", (X, A),
             "tau", tau_id, (n,), "[N m]"),
    ]


def _frame_specs(arm: Arm, spec, X: Arg) -> list[FunctionSpec]:
    out = []
    for f in arm.frame_names:
        pos, rot = arm.recursions.frame_pose(f)
        J = arm.recursions.frame_jacobian(f, pos)
        out.append(spec(f"pose_{_ident(f)}", f"pose of frame {f!r} in the base frame: [R | p]", (X,), "T",
                        rot.row_join(pos), (3, 4), "rotation (3x3) then position [m], row-major 3x4"))
        out.append(spec(f"jacobian_{_ident(f)}", f"geometric Jacobian of frame {f!r}: linear velocity of its origin, "
                        f"then angular velocity, base axes", (X,), "J", J, (6, arm.links), "6 x N, row-major"))
    return out


def _derive_functions(arm: Arm) -> tuple[Derivation, list[FunctionSpec]]:
    P = arm.program
    n = arm.links
    M, cdq = arm.mass_matrix, arm.coriolis_dq
    dq = sp.Matrix(arm.dq)
    spec, X, U, T = _spec_kit(arm)

    motor_rates = [s for v in arm.motor_rates for s in v]
    dx = sp.Matrix([*arm.dq, *motor_rates, *arm.ddq, *arm.motor_accel])
    dyn_solve = Solve(arm.ddq, M, arm.link_rhs(), SOLVE_MESSAGE)
    specs = [spec("dynamics", "x' of the arm: M(q) ddq = J^T F + tau_ext - C dq - g - D_q dq - tau_e, motor "
                  "equations (3.5-3.6, 3.12, 3.15)", (X, U, T), "dx", dx, (len(arm.state),), "state derivative",
                  solves=(dyn_solve,))]
    specs += _rigid_body_specs(arm, spec, X)
    # C(q, dq) by the Christoffel symbols of dM/dq_k, each dM/dq_k a forward-mode program of the CRBA (O(N^3))
    partials = [sp.Matrix(n, n, P.rate(list(M), {qk: sp.S.One}, f"pq{k + 1}")) for k, qk in enumerate(arm.q)]
    specs.append(spec("coriolis_matrix", "Coriolis and centrifugal factor C(q, dq) (Christoffel symbols of dM/dq)",
                      (X,), "C", christoffel(M, arm.q, arm.dq, partials), (n, n),
                      "C(q, dq), row-major; dM/dt - 2C is skew-symmetric and C dq = coriolis_dq"))
    specs += _frame_specs(arm, spec, X)
    specs += [
        spec("outputs", "outputs y = h(x): joint positions, then the stiffness of each VSA joint", (X,), "y",
             [h for _, h in arm.outputs], (len(arm.outputs),), f"outputs ({', '.join(o for o, _ in arm.outputs)})"),
    ]
    compliant = [i for i, k in enumerate(arm.joint_kinds) if k != "rigid"]  # a rigid joint has no spring
    if compliant:
        which = "per joint" if len(compliant) == n else \
            f"of the compliant joints {', '.join(str(i + 1) for i in compliant)} (the others are rigid)"
        specs += [
            spec("stiffness", f"joint stiffness sigma_i(x) {which} (3.4, 3.10, 3.14)", (X,), "sigma",
                 [arm.joint_stiffness[i] for i in compliant], (len(compliant),), f"stiffness {which} [N m/rad]"),
            spec("flexibility_torque", f"transmission torque on the link tau_e,i {which} (3.1, 3.9, 3.13)", (X,),
                 "tau_e", [arm.link_torque[i] for i in compliant], (len(compliant),), f"tau_e {which} [N m]"),
        ]
    specs += common_specs(arm, X, U, T)
    # C^T dq = dM/dt dq - C dq for the momentum rate (8.9)
    Mdot = sp.Matrix(n, n, P.rate(list(M), dict(zip(arm.q, arm.dq)), "Md"))
    ctdq = sp.Matrix(P.vec("CTdq", Mdot * dq - cdq))
    specs += _observer_specs(arm, X, U, spec, ctdq)
    if compliant:  # (7.60) in closed form where it exists, and Newton per joint (beside it, for checking)
        closed = all(k == "saft" for k in arm.joint_kinds) and all(inv is not None for inv in arm.joint_inverse)
        if closed:
            specs += _cancellation_specs(arm, X, spec)
        specs += _newton_cancellation_specs(arm, X, spec, law=not closed)
    outs = [o for o, _ in arm.outputs]
    degrees = tuple(2 if not o.startswith("q_") or arm.joint_kinds[int(o[2:]) - 1] == "rigid" else 4 for o in outs)
    deriv = Derivation(arm, degrees, (), (), sp.zeros(0, 0), sp.zeros(0, 1))
    if arm.fbl and len(compliant) == n:  # FBL: q^[4] through M^-1, the derivatives of the link rows through the program
        fbl, deriv = fbl_specs(derive_arm(arm, P), X)
        specs += fbl
    program = tuple(P.defs.items())
    specs = [replace(s, program=program + s.program) if s.template is None else s for s in specs]
    return deriv, specs


def _cancellation_specs(arm: Arm, X: Arg, spec) -> list[FunctionSpec]:
    """(7.60) for SAFT joints with an invertible spring: the gravity-free state in closed form,
    theta0 = q - tau_e^-1(tau_e(x) + g(q)), and the law that keeps the loaded arm on its twin: the motors follow
    theta(t) = q - tau_e^-1(tau_e(x0) - g(q)) (7.21), so u makes theta'' equal the second derivative of that
    along the twin (q'' of the loaded arm, theta0'' of the twin under u0). The PD regulator (7.65-7.67) uses
    it with u0 = K_P (q_d - theta0) - K_D dtheta0; V is the twin's energy plus 1/2 K_P (q_d - theta0)^2."""
    P = arm.program
    n = arm.links
    g = arm.gravity_vector
    th = [p[0] for p in arm.motor_positions]
    dth = [r[0] for r in arm.motor_rates]
    th0 = [sp.Symbol(f"{s.name}_0") for s in th]
    dth0 = [sp.Symbol(f"{s.name}_0") for s in dth]
    x0 = (*arm.q, *th0, *arm.dq, *dth0)
    to0 = dict(zip(arm.state, x0))
    U0 = Arg("u0", tuple(sp.Symbol(f"{s.name}_0") for s in arm.inputs), "inputs of the gravity-free arm [N m]")
    X0 = Arg("x0", x0, "gravity-free state")
    inv = [arm.joint_inverse[i] for i in range(n)]

    # gravity-free state from x (7.10-7.11, 7.60) and its rates (7.23), through the program
    theta0 = [P.let(f"th0_{i + 1}", arm.q[i] - inv[i].subs(TAU, arm.link_torque[i] + g[i])) for i in range(n)]
    rates = {**dict(zip(arm.q, arm.dq)), **dict(zip(th, dth))}
    dtheta0 = P.rate(theta0, rates, "r")
    x0_of_x = [*arm.q, *theta0, *arm.dq, *dtheta0]
    N2 = len(arm.state)
    parts = (("x0", N2), ("iterations", 1), ("step", 1))
    guess = Arg("guess", tuple(sp.Symbol(f"guess_{s.name}") for s in th0), "unused: the closed form needs no start")
    free = spec("gravity_free_state", "gravity-free state x0 with the same link motion, in closed form (7.10-7.11, "
                "7.60)", (X, guess), "x0", [*x0_of_x, 0, 0], (N2 + 2,),
                f"gravity-free state ({', '.join(s.name for s in x0)}), then (iterations, last Newton step)",
                (Check(min_of(arm.joint_stiffness),
                       "a joint stiffness is <= 0 at this state: its spring cannot be inverted (7.10)"),),
                parts=parts)

    # the law at (x, x0, u0)
    Theta = [P.let(f"Th_{i + 1}", arm.q[i] - inv[i].subs(TAU, arm.link_torque[i].xreplace(to0) - g[i]))
             for i in range(n)]
    ddth0 = [a.xreplace({**to0, **dict(zip(arm.inputs, U0.symbols))}) for a in arm.motor_accel]
    r1 = {**dict(zip(arm.q, arm.dq)), **dict(zip(th0, dth0))}
    dTheta = P.vec("dTh", P.rate(Theta, r1, "t1"))
    r2 = {**r1, **dict(zip(arm.dq, arm.ddq)), **dict(zip(dth0, ddth0))}
    ddTheta = P.rate(dTheta, r2, "t2")
    no_ext = {s: 0 for s in (*arm.wrench, *arm.tau_ext_vector)}
    solve = Solve(arm.ddq, arm.mass_matrix, arm.link_rhs().xreplace(no_ext), SOLVE_MESSAGE)
    u, margins = [], []
    zero = {s: 0 for s in arm.inputs}
    for i, a in enumerate(arm.motor_accel):
        b = derivative(a, arm.inputs[i])  # 1/B: theta'' = a0 + b u (the motor equation)
        u.append((ddTheta[i] - a.xreplace(zero)) / b)
        margins.append(real_abs(b))
    law_check = Check(min_of(margins), "a motor inertia is zero: the law has no solution")
    law = spec("gravity_cancellation_law", "u making the loaded arm's motors follow theta(t) = q - tau_e^-1(tau_e(x0) "
               "- g(q)) of the twin at x0 under u0 (7.21, 7.60)", (X, X0, U0), "u", u, (n,), "motor torques [N m]",
               (law_check,), solves=(solve,))
    nu = len(arm.inputs)
    cancel = FunctionSpec(
        "gravity_cancellation", "dynamic gravity cancellation: the loaded arm reproduces the gravity-free one",
        (X, U0, guess), "u", sp.zeros(nu + N2 + 2, 1), (nu + N2 + 2,), "motor torques, then x0, iterations, step",
        tuple(Check(sp.S.One, msg) for msg in (*free.messages, *law.messages)), template="cancellation",
        parts=(("u", nu), ("x0", N2), ("iterations", 1), ("step", 1)))

    # PD regulator with exact gravity cancellation (7.65-7.67) and its Lyapunov function (Sect. 7.7)
    q_d = [sp.Symbol(f"q_d_{i}") for i in range(1, n + 1)]
    K_P = [sp.Symbol(f"K_P_{i}") for i in range(1, n + 1)]
    K_D = [sp.Symbol(f"K_D_{i}") for i in range(1, n + 1)]
    PD = Arg("pd", (*q_d, *K_P, *K_D), "set-points [rad], then K_P [N m/rad], then K_D [N m s/rad], per joint")
    # x0 and u0 bound to their values at x: the law's program is in terms of the twin's state symbols
    bind = tuple(zip((*th0, *dth0), (*theta0, *dtheta0))) + tuple(
        (u0, K_P[i] * (q_d[i] - theta0[i]) - K_D[i] * dtheta0[i]) for i, u0 in enumerate(U0.symbols))
    pd = spec("pd_regulator", "PD regulator with exact gravity cancellation per joint (7.65-7.67)", (X, PD), "tau",
              u, (n,), "motor torques [N m]", (law_check,), solves=(solve,), program=bind)
    out = [free, law, cancel, pd]
    if arm.elastic_potential is not None:
        V = arm.kinetic.xreplace(to0) + arm.elastic_potential.xreplace(to0) + \
            sp.Add(*[K_P[i] * (q_d[i] - th0[i]) ** 2 for i in range(n)]) / 2
        out.append(spec("lyapunov", "Lyapunov function of the PD regulator (Sect. 7.7)", (X, PD), "V", [V], (),
                        "V [J]", program=bind[:2 * n]))
    return out


def _newton_cancellation_specs(arm: Arm, X: Arg, spec, law: bool = True) -> list[FunctionSpec]:
    """Gravity cancellation for any joints (VSA included), Newton per joint: the twin's motor positions w_i solve
    F_i = (tau_e,i(x0) - tau_e,i(x) - g_i(q) [, sigma_i(x0) - sigma_i(x)]) = 0 (7.21, 7.33), their rates
    dF_i/dt = 0 (7.23); the law keeps F_i = 0 along the motion: d^2F_i/dt^2 = c_i + (dF_i/dtheta_i) theta_i'' = 0
    gives the loaded motors' accelerations, the motor equations of joint i its inputs (one small solve each).
    law=False (a closed form exists): only the Newton state, as gravity_free_state_newton."""
    P = arm.program
    n = arm.links
    g = arm.gravity_vector
    w_joint, v_joint, w, vv, x0 = twin_symbols(arm)
    to0 = dict(zip(arm.state, x0))
    U0 = Arg("u0", tuple(sp.Symbol(f"{s.name}_0") for s in arm.inputs), "inputs of the gravity-free arm [N m]")
    pos = [s for p in arm.motor_positions for s in p]
    vel = [s for r in arm.motor_rates for s in r]
    rates = {**dict(zip(arm.q, arm.dq)), **dict(zip(pos, vel)), **dict(zip(w, vv))}
    F, newton, jac_margins, rate_sol, rate_margins = [], [], [], [], []
    for i in range(n):
        if not w_joint[i]:  # a rigid joint: no motor, the twin's link row differs by g_i only (u_i = u0_i + g_i)
            F.append(None)
            continue
        rows = [arm.link_torque[i].xreplace(to0) - arm.link_torque[i] - g[i]]
        if len(arm.joint_outputs[i]) > 1:  # a VSA joint: the same stiffness (7.33)
            sigma = arm.joint_outputs[i][1][1]
            rows.append(sigma.xreplace(to0) - sigma)
        F.append(sp.Matrix(rows))
        delta, jm = explicit_solve(jacobian(F[i], w_joint[i]), F[i])
        newton.append((sp.Matrix(w_joint[i]) - delta, delta))
        jac_margins.append(jm)
        dF = sp.Matrix(P.rate(list(F[i]), rates, "gf"))  # affine in the twin's motor rates v_i (7.23)
        sol, mg = explicit_solve(jacobian(dF, v_joint[i]), -dF.xreplace({s: 0 for s in v_joint[i]}))
        rate_sol += list(sol)
        rate_margins.append(mg)
    W = Arg("w", w, f"motor positions of the gravity-free state ({', '.join(s.name for s in w)})")
    guess = Arg("guess", tuple(sp.Symbol(f"guess_{s.name}") for s in w), "Newton start for those positions")
    x0_rates = [*arm.q, *w, *arm.dq, *rate_sol]
    to_x0 = dict(zip(arm.state, x0_rates))
    range_checks = tuple(Check(e.xreplace(to_x0), f"no gravity-free state inside the mechanical range: it would "
                               f"violate {t}") for t, e in arm.limits)
    rate_check = Check(min_of(rate_margins), "the gravity-free state's rate equations are singular (7.23)")
    newton_checks = (
        Check(min_of(jac_margins), "the Jacobian of the gravity-free position equations (7.21, 7.33) of a joint is "
              "singular: Newton cannot continue, and there may be no gravity-free state here"),
        Check(sp.S.One, f"Newton's method did not converge in {NEWTON_ITERATIONS} iterations: there may be no "
              "gravity-free state with the same link motion"),
    )
    steps = [real_abs(e) for _, dl in newton for e in dl]
    N2 = len(arm.state)
    parts = (("x0", N2), ("iterations", 1), ("step", 1))
    specs = [
        spec("gravity_free_newton", "one Newton step on the position equations of the gravity-free state, per joint",
             (X, W), "w_next", [*[e for nx, _ in newton for e in nx], max_of(steps)], (len(w) + 1,),
             "next positions, then the step size", newton_checks[:1]),
        spec("gravity_free_rates", "gravity-free state from its motor positions: rates from (7.23) per joint",
             (X, W), "x0", x0_rates, (N2,), "gravity-free state", (rate_check, *range_checks)),
    ]
    free = FunctionSpec(
        "gravity_free_state" if law else "gravity_free_state_newton",
        "gravity-free state x0 with the same link motion, by Newton's method per joint (7.21, "
        "7.33)", (X, guess), "x0", sp.zeros(N2 + 2, 1), (N2 + 2,),
        f"gravity-free state ({', '.join(s.name for s in x0)}), then (iterations, last Newton step)",
        (*newton_checks, rate_check, *range_checks), template="newton", parts=parts)
    specs.append(free)
    if not law:
        return specs

    # the law at (x, x0, u0): d^2 F_i / dt^2 = 0 along the loaded arm (q'' by a solve) and the twin (u0)
    ddw = [a.xreplace({**to0, **dict(zip(arm.inputs, U0.symbols))}) for a in arm.motor_accel]
    r2 = {**rates, **dict(zip(arm.dq, arm.ddq)), **dict(zip(vv, ddw))}  # the loaded motors' rates: unknown
    no_ext = {s: 0 for s in (*arm.wrench, *arm.tau_ext_vector)}
    u0_of = dict(zip(arm.inputs, U0.symbols))
    rigid_u = {arm.joint_inputs[i][0]: u0_of[arm.joint_inputs[i][0]] + g[i] for i in range(n) if F[i] is None}
    solve = Solve(arm.ddq, arm.mass_matrix, arm.link_rhs().xreplace({**no_ext, **rigid_u}), SOLVE_MESSAGE)
    u, margins, k = [], [], 0
    zero_u = {s: 0 for s in arm.inputs}
    for i in range(n):
        if F[i] is None:
            u.append(rigid_u[arm.joint_inputs[i][0]])
            continue
        dF = P.vec(f"dF{i + 1}_", P.rate(list(F[i]), rates, "gf"))
        c = sp.Matrix(P.rate(dF, r2, "gl"))
        theta_dd, m1 = explicit_solve(jacobian(F[i], arm.motor_positions[i]), -c)  # theta_i'' of the loaded motors
        nm = len(arm.motor_positions[i])
        rows = [arm.motor_accel[k + j] for j in range(nm)]
        Bm = jacobian(rows, arm.joint_inputs[i])
        ui, m2 = explicit_solve(Bm, theta_dd - sp.Matrix(rows).xreplace(zero_u))
        u += list(ui)
        margins += [m1, m2]
        k += nm
    law = spec("gravity_cancellation_law", "u keeping each joint's gravity-free relations (7.21, 7.33) along the "
               "motion of the loaded arm and of the twin at x0 under u0: d^2F_i/dt^2 = 0", (X, Arg("x0", x0,
               "gravity-free state"), U0), "u", u, (len(arm.inputs),), "motor torques [N m]",
               (Check(min_of(margins), "a joint's decoupling block is singular (or numerically so) at this state"),),
               solves=(solve,))
    specs.append(law)
    nu = len(arm.inputs)
    specs.append(FunctionSpec(
        "gravity_cancellation", "dynamic gravity cancellation: the loaded arm reproduces the gravity-free one",
        (X, U0, guess), "u", sp.zeros(nu + N2 + 2, 1), (nu + N2 + 2,), "motor torques, then x0, iterations, step",
        tuple(Check(sp.S.One, msg) for msg in (*free.messages, *law.messages)), template="cancellation",
        parts=(("u", nu), ("x0", N2), ("iterations", 1), ("step", 1))))
    return specs
