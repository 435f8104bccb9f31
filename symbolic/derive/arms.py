"""Function specs of N-link arms (multi-dof ch. 6-8), by nested evaluation: M(q)^-1 is never expanded.

The link equation M(q) ddq = r0(q, dq, motors) (3.5, 3.12) is differentiated along the dynamics:
    M dddq  = r1 = d/dt r0 - dM/dt ddq
    M q^[4] = r2 = d/dt r1 - dM/dt dddq = r2_0 + Gamma u
with ddq and dddq kept as symbols that the emitted code obtains from linear solves with M (Cholesky), so
the op count grows polynomially with N. Each joint's inputs enter only its own row of Gamma (and of the
stiffness rows sigma_i'' = s_0 + Lambda u for VSA joints), so feedback linearization and gravity
cancellation end in one 1x1 or 2x2 solve per joint (decoupled position and stiffness, 6.9).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import sympy as sp

from ..models.arms import Arm
from ..models.base import derivative, jacobian
from .control import explicit_solve
from .gravity import NEWTON_ITERATIONS
from .lie import Derivation, DerivationError, singularity_margin
from .spec import Arg, Check, FunctionSpec, Solve

SOLVE_MESSAGE = "the mass matrix M(q) is not positive definite (numerically): a link has no inertia"


def time_derivative(e: sp.Expr, rates: dict[sp.Symbol, sp.Expr]) -> sp.Expr:
    """d/dt e by the chain rule, rates[s] = ds/dt."""
    return sp.Add(*[derivative(e, s) * r for s, r in rates.items() if r != 0 and e.has(s)])


def _matrix_derivative(M: sp.Matrix, rates) -> sp.Matrix:
    return M.applyfunc(lambda e: time_derivative(e, rates))


def _min(exprs):
    exprs = list(exprs)
    return exprs[0] if len(exprs) == 1 else sp.Min(*exprs)


def needed_solves(solves: tuple[Solve, ...], exprs, program=None) -> tuple[Solve, ...]:
    """The solves whose unknowns the expressions use, directly or through later solves (and through the
    definitions of `program` they use, where there is one)."""
    def uses(es) -> set:
        es = [sp.sympify(e) for e in es]
        out = set().union(*[e.free_symbols for e in es])
        if program is not None:
            out |= set().union(*[e.free_symbols for _, e in program.needed(es)])
        return out

    used = uses(exprs)
    keep = []
    for s in reversed(solves):
        if used & set(s.unknowns):
            keep.append(s)
            used |= uses((*s.matrix, *s.rhs))
    return tuple(reversed(keep))


@dataclass
class ArmDerivation:
    arm: Arm
    dddq: tuple[sp.Symbol, ...]
    rates: dict  # d/dt of every state symbol and of ddq (-> dddq); motor rates -> accelerations with u
    r0: sp.Matrix  # M ddq = r0 (tau_ext = 0)
    r1: sp.Matrix  # M dddq = r1
    r2: sp.Matrix  # M q^[4] = r2, affine in u
    r2_twin: sp.Matrix  # the same with g = 0 (gravity-free twin)
    sigma: tuple[sp.Expr, ...]  # stiffness outputs of the VSA joints, in output order
    dsigma: tuple[sp.Expr, ...]
    ddsigma: tuple[sp.Expr, ...]  # affine in u
    solves: tuple[Solve, Solve]  # ddq, dddq
    vsa_joints: tuple[int, ...]  # 0-based joints with a stiffness output

    @property
    def coordinates(self) -> tuple[tuple[str, sp.Expr], ...]:
        a = self.arm
        out = []
        for i in range(a.links):
            out += [(f"q_{i + 1}", a.q[i]), (f"dq_{i + 1}", a.dq[i]), (f"ddq_{i + 1}", a.ddq[i]),
                    (f"dddq_{i + 1}", self.dddq[i])]
        for j, i in enumerate(self.vsa_joints):
            out += [(f"sigma_{i + 1}", self.sigma[j]), (f"dsigma_{i + 1}", self.dsigma[j])]
        return tuple(out)


def derive_arm(arm: Arm, program=None) -> ArmDerivation:
    """program: where M(q) and the link terms are symbols of a straight-line program (symbolic.spatial), the
    time derivatives go through it in forward mode (Program.rate), so nothing expands M(q)."""
    n = arm.links
    dddq = tuple(sp.Symbol(f"dddq_{i}") for i in range(1, n + 1))
    pos = [s for p in arm.motor_positions for s in p]
    vel = [s for v in arm.motor_rates for s in v]
    rates = {**dict(zip(arm.q, arm.dq)), **dict(zip(arm.dq, arm.ddq)), **dict(zip(arm.ddq, dddq)),
             **dict(zip(pos, vel)), **dict(zip(vel, arm.motor_accel))}
    M = arm.mass_matrix
    q_rates = {k: rates[k] for k in arm.q}
    if program is None:
        Mdot = _matrix_derivative(M, q_rates)

        def d_dt(v: sp.Matrix, tag: str) -> sp.Matrix:
            return v.applyfunc(lambda e: time_derivative(e, rates))
    else:
        Mdot = sp.Matrix(n, n, program.rate(list(M), q_rates, "Md"))
        motor = {*pos, *vel, *arm.inputs}

        def d_dt(v: sp.Matrix, tag: str) -> sp.Matrix:
            out = sp.Matrix(program.rate(list(v), rates, tag))
            # the inputs must stay outside the program's definitions: Gamma and the blocks are read off the top
            inside = {s for _, e in program.needed(out) for s in e.free_symbols} & motor
            if inside:
                raise DerivationError(f"arm {arm.name!r}: the link terms' program depends on the motor variables "
                                      f"{sorted(s.name for s in inside)}; the joints must enter the link rows only "
                                      f"through tau_e")
            return out
    no_ext = {s: 0 for s in (*arm.tau_ext_vector, *getattr(arm, "wrench", ()))}

    def chain(with_gravity):
        r0 = arm.link_rhs(with_gravity).xreplace(no_ext)
        r1 = d_dt(r0, "r1") - Mdot * sp.Matrix(arm.ddq)
        r2 = d_dt(r1, "r2") - Mdot * sp.Matrix(dddq)
        return r0, r1, r2

    r0, r1, r2 = chain(True)
    r2_twin = chain(False)[2]
    vsa = tuple(i for i, outs in enumerate(arm.joint_outputs) if len(outs) > 1)
    sigma = tuple(arm.joint_outputs[i][1][1] for i in vsa)
    dsigma = tuple(time_derivative(s, rates) for s in sigma)
    ddsigma = tuple(time_derivative(s, rates) for s in dsigma)
    solves = (Solve(arm.ddq, M, r0, SOLVE_MESSAGE), Solve(dddq, M, r1, SOLVE_MESSAGE))
    return ArmDerivation(arm, dddq, rates, r0, r1, r2, r2_twin, sigma, dsigma, ddsigma, solves, vsa)


def _joint_rows(d: ArmDerivation, i: int, r2: sp.Matrix, ddsigma) -> list[sp.Expr]:
    rows = [r2[i]]
    if i in d.vsa_joints:
        rows.append(ddsigma[d.vsa_joints.index(i)])
    return rows


def joint_blocks(d: ArmDerivation, r2=None, ddsigma=None, inputs=None):
    """Per joint: (A_i, c_i) with rows (M q^[4])_i [, sigma_i''] = c_i + A_i u_i; checks that no other joint's
    inputs appear (the decoupling the law relies on)."""
    arm = d.arm
    r2 = d.r2 if r2 is None else r2
    ddsigma = d.ddsigma if ddsigma is None else ddsigma
    inputs = arm.joint_inputs if inputs is None else inputs
    flat = [u for us in inputs for u in us]
    zero = {u: 0 for u in flat}
    blocks = []
    for i in range(arm.links):
        rows = _joint_rows(d, i, r2, ddsigma)
        others = [u for u in flat if u not in inputs[i]]
        if any(derivative(r, u) != 0 for r in rows for u in others):
            raise DerivationError(f"arm {arm.name!r}: joint {i + 1}'s rows depend on other joints' inputs")
        A = sp.Matrix([[derivative(r, u) for u in inputs[i]] for r in rows])
        c = sp.Matrix([r.xreplace(zero) for r in rows])
        if A.shape[0] != A.shape[1]:
            raise DerivationError(f"arm {arm.name!r}: joint {i + 1} has {A.shape[0]} outputs for {A.shape[1]} inputs")
        blocks.append((A, c))
    return blocks


def _check_regular_at_nominal(arm: Arm, blocks) -> None:
    """Each joint's decoupling block must be regular at the nominal state (6.3, 6.9, 6.12 per joint)."""
    subs = {s: sp.Float(v) for s, v in zip(arm.state, arm.nominal_state)}
    subs.update({s: sp.Float(v) for s, v in arm.nominal.items()})
    for i, (A, _) in enumerate(blocks, 1):
        A_nom = A.xreplace(subs).evalf()
        if A_nom.free_symbols:
            continue
        if not float(singularity_margin(A_nom)) > 0:
            raise DerivationError(
                f"arm {arm.name!r}: the decoupling block of joint {i} ({arm.joint_kinds[i - 1]}) is singular at the "
                f"nominal state with nominal parameters: {A_nom.tolist()}. Feedback linearization and gravity "
                f"cancellation need it invertible; an antagonistic joint needs nonlinear transmissions and a "
                f"pre-load, a serial joint a stiffness that depends on theta_c."
            )


def _law(d: ArmDerivation, targets: list[sp.Matrix], blocks) -> tuple[sp.Matrix, sp.Expr]:
    """u_i = A_i^-1 (target_i - c_i) per joint; the smallest regularity margin."""
    u, margins = [], []
    for (A, c), t in zip(blocks, targets):
        sol, margin = explicit_solve(A, t - c)
        u += list(sol)
        margins.append(margin)
    return sp.Matrix(u), _min(margins)


def _targets(d: ArmDerivation, Mq4: sp.Matrix, vsigma) -> list[sp.Matrix]:
    out = []
    for i in range(d.arm.links):
        rows = [Mq4[i]]
        if i in d.vsa_joints:
            rows.append(vsigma[d.vsa_joints.index(i)])
        out.append(sp.Matrix(rows))
    return out


def solve_spec(solves: tuple[Solve, ...], program=None):
    """A FunctionSpec maker that attaches the solves (of `solves` and extra_solves) its expressions need."""
    def spec(name, doc, args, out_name, out, shape, out_doc, checks=(), extra_solves=(), **kw):
        out = sp.Matrix(out)
        exprs = [*out, *[c.expr for c in checks]]
        replaced = {u for s in extra_solves for u in s.unknowns}  # e.g. ddq with tau_ext in the dynamics
        base = tuple(s for s in solves if not set(s.unknowns) & replaced)
        candidates = base + tuple(extra_solves)
        return FunctionSpec(name, doc, args, out_name, out, shape, out_doc, tuple(checks),
                            solves=needed_solves(candidates, exprs, program), **kw)
    return spec


def fbl_specs(d: ArmDerivation, X: Arg, spec) -> tuple[list[FunctionSpec], list, Derivation]:
    """Feedback linearization per joint (6.3, 6.9 per joint) with q^[4] through M^-1 by solves: the
    linearizing coordinates, A(x), b(x), fbl and the tracking law (6.15); also the per-joint blocks and the
    Derivation. Shared by the planar and the spatial arms (d from derive_arm, with or without a program)."""
    arm = d.arm
    n, m = arm.links, len(arm.inputs)
    M = arm.mass_matrix
    outs = [o for o, _ in arm.outputs]
    nq = len(outs)
    v = tuple(sp.Symbol(f"v{i + 1}") for i in range(nq))
    orders = [f"{o}^[{4 if o.startswith('q_') else 2}]" for o in outs]
    V = Arg("v", v, f"new inputs ({', '.join(orders)})")
    coords = d.coordinates
    Mv = M * sp.Matrix(v[:n])
    blocks = joint_blocks(d)
    _check_regular_at_nominal(arm, blocks)
    u_fbl, margin = _law(d, _targets(d, Mv, v[n:]), blocks)
    lin = Check(margin, "a joint's decoupling block is singular (or numerically so) at this state")
    # decoupling matrix and drift in y^[r] = b + A u, rows in output order: q^[4] = M^-1 (r2_0 + Gamma u)
    zero_u = {u: 0 for u in arm.inputs}
    Gamma = jacobian(d.r2, arm.inputs)
    Aq = tuple(sp.Symbol(f"Aq_{i}_{j}") for i in range(n) for j in range(m))
    bq = tuple(sp.Symbol(f"bq_{i}") for i in range(n))
    A_solve = Solve(Aq, M, Gamma, SOLVE_MESSAGE)
    b_solve = Solve(bq, M, d.r2.xreplace(zero_u), SOLVE_MESSAGE)
    A_rows = [list(Aq[i * m:(i + 1) * m]) for i in range(n)]
    A_rows += [[derivative(s, u) for u in arm.inputs] for s in d.ddsigma]
    b_rows = list(bq) + [s.xreplace(zero_u) for s in d.ddsigma]

    # tracking (6.15) per output: v = y_d^[r] + sum_k k_k (y_d^[k] - y^[k])
    ref, gains, v_track = [], [], []
    coord = dict(coords)
    for o in outs:
        r = 4 if o.startswith("q_") else 2
        base, idx = o.rsplit("_", 1)
        rs = [sp.Symbol(f"{'d' * k}{base}_d_{idx}") for k in range(r + 1)]
        ks = [sp.Symbol(f"k_{base}{k}_{idx}") for k in range(r)]
        zs = [coord[f"{'d' * k}{base}_{idx}"] for k in range(r)]
        ref += rs
        gains += ks
        v_track.append(rs[r] + sp.Add(*[k * (rs[j] - zs[j]) for j, k in enumerate(ks)]))
    u_track = u_fbl.xreplace(dict(zip(v, v_track)))
    R = Arg("ref", tuple(ref), f"reference and derivatives ({', '.join(s.name for s in ref)})")
    Kg = Arg("gains", tuple(gains), f"gains ({', '.join(s.name for s in gains)}) on (ref_i - z_i)")

    specs = [
        spec("linearizing_coordinates", "z(x): per output its derivatives up to the relative degree (6.1); "
             "ddq, dddq by linear solves with M(q)", (X,), "z", [e for _, e in coords], (len(coords),),
             f"coordinates ({', '.join(k for k, _ in coords)})"),
        spec("decoupling_matrix", "A(x) in y^[r] = b(x) + A(x) u, q rows M^-1 Gamma by a solve", (X,), "A",
             A_rows, (nq, m), "decoupling matrix, row-major", extra_solves=(A_solve,)),
        spec("drift", "b(x) in y^[r] = b(x) + A(x) u, q rows M^-1 r2_0 by a solve", (X,), "b", b_rows, (nq,),
             "drift terms", extra_solves=(b_solve,)),
        spec("fbl", "feedback linearization y^[r] = v, one small solve per joint (6.3, 6.9 per joint)", (X, V), "u",
             u_fbl, (m,), f"motor torques ({', '.join(s.name for s in arm.inputs)}) [N m]", (lin,)),
        spec("fbl_tracking", "tracking controller: fbl with v from the linear law (6.15) per output", (X, R, Kg),
             "u", u_track, (m,), f"motor torques ({', '.join(s.name for s in arm.inputs)}) [N m]", (lin,)),
    ]
    degrees = tuple(4 if o.startswith("q_") else 2 for o in outs)
    deriv = Derivation(arm, degrees, tuple(e for _, e in coords), tuple(k for k, _ in coords), sp.Matrix(A_rows),
                       sp.Matrix(b_rows))
    return specs, blocks, deriv


def arm_functions(arm: Arm) -> tuple[Derivation, list[FunctionSpec]]:
    d = derive_arm(arm)
    n = arm.links
    M = arm.mass_matrix
    X = Arg("x", arm.state, f"state ({', '.join(arm.state_names())})")
    U = Arg("u", arm.inputs, f"motor torques ({', '.join(s.name for s in arm.inputs)}) [N m]")
    T = Arg("tau_ext", arm.tau_ext_vector, "link-side external torque per joint [N m]")
    outs = [o for o, _ in arm.outputs]
    spec = solve_spec(d.solves)
    dyn_solve = Solve(arm.ddq, M, arm.link_rhs(), SOLVE_MESSAGE)
    dx = sp.Matrix([*arm.dq, *[s for v_ in arm.motor_rates for s in v_], *arm.ddq, *arm.motor_accel])
    fbl, blocks, deriv = fbl_specs(d, X, spec)

    specs = [
        spec("dynamics", "x' of the arm: M(q) ddq = tau_ext - C dq - g - D_q dq - tau_e, motor equations "
             "(3.5-3.6, 3.12, 3.15)", (X, U, T), "dx", dx, (len(arm.state),), "state derivative",
             extra_solves=(dyn_solve,)),
        spec("mass_matrix", "link inertia matrix M(q) (Lagrange)", (X,), "M", M, (n, n), "M(q), row-major"),
        spec("coriolis_matrix", "Coriolis and centrifugal factor C(q, dq) (Christoffel symbols)", (X,), "C",
             arm.coriolis, (n, n), "C(q, dq), row-major; dM/dt - 2C is skew-symmetric"),
        spec("outputs", "linearizing outputs y = h(x) (ch. 6)", (X,), "y", [h for _, h in arm.outputs], (len(outs),),
             f"outputs ({', '.join(outs)})"),
        *fbl,
        spec("stiffness", "joint stiffness sigma_i(x) per joint (3.4, 3.10, 3.14)", (X,), "sigma",
             list(arm.joint_stiffness), (n,), "stiffness per joint [N m/rad]"),
        spec("flexibility_torque", "transmission torque on each link tau_e,i (3.1, 3.9, 3.13)", (X,), "tau_e",
             list(arm.link_torque), (n,), "tau_e per joint [N m]"),
        spec("gravity_torque", "gravity torque vector g(q) = dU_g/dq", (X,), "g", list(arm.gravity_vector), (n,),
             "g(q) [N m]"),
    ]
    specs += range_and_rk4_specs(arm, X, U, T, spec)
    specs += _gravity_specs(d, X, spec, blocks)
    specs += _observer_specs(arm, X, U, spec)
    if arm.potential is not None:
        specs.append(spec("energy", "kinetic and potential (elastic + gravity) energy", (X,), "energy",
                          [arm.kinetic, arm.potential], (2,), "(kinetic, potential) [J]"))
    return deriv, specs


def range_and_rk4_specs(arm, X: Arg, U: Arg, T: Arg, spec) -> list[FunctionSpec]:
    """range_margin (where the arm has mechanical limits) and the RK4 step of its dynamics, planar or spatial."""
    out = []
    if arm.limits:
        out.append(spec("range_margin", "margins to the mechanical range: all > 0 inside", (X,), "margin",
                        [e for _, e in arm.limits], (len(arm.limits),), "; ".join(t for t, _ in arm.limits)))
    step = Arg("step", (sp.Symbol("h"), sp.Symbol("substeps")), "(h [s], substeps in 1..16)")
    out.append(FunctionSpec(
        "rk4", "fixed-step RK4 of the dynamics over substeps steps of size h, u and tau_ext held", (X, U, step, T),
        "x_next", sp.Matrix(arm.state), (len(arm.state),), "state after substeps * h seconds",
        (Check(sp.S.One, "step must be (h > 0, integer substeps in 1..16)"),), template="rk4"))
    return out


def twin_symbols(arm):
    """The gravity-free twin's motor positions and rates, per joint and all, and its state x0 (the links' q, dq)."""
    w_joint = [tuple(sp.Symbol(f"{s.name}_0") for s in p) for p in arm.motor_positions]
    v_joint = [tuple(sp.Symbol(f"{s.name}_0") for s in r) for r in arm.motor_rates]
    w = tuple(s for p in w_joint for s in p)
    vv = tuple(s for r in v_joint for s in r)
    return w_joint, v_joint, w, vv, (*arm.q, *w, *arm.dq, *vv)


def _gravity_specs(d: ArmDerivation, X: Arg, spec, blocks) -> list[FunctionSpec]:
    """Gravity-free twin state x0 with z0(x0) = z(x), joint by joint, and u = the law of (7.60) generalized:
    per joint, (M q^[4])_i and sigma_i'' of the loaded arm equal those of the twin driven by u0."""
    arm = d.arm
    n = arm.links
    g = arm.gravity_vector
    w_joint, v_joint, w, vv, x0 = twin_symbols(arm)
    to0 = dict(zip(arm.state, x0))
    rates0 = {**dict(zip(arm.q, arm.dq)), **dict(zip(w, vv))}
    rates = {**dict(zip(arm.q, arm.dq)), **{s: d.rates[s] for p in arm.motor_positions for s in p}}
    rate_sol, rate_margins, newton, jac_margins = [], [], [], []
    for i in range(n):
        eqs = [arm.link_torque[i].xreplace(to0) - arm.link_torque[i] - g[i]]  # tau_e(x0) = tau_e(x) + g (7.21)
        if i in d.vsa_joints:
            s = d.sigma[d.vsa_joints.index(i)]
            eqs.append(s.xreplace(to0) - s)  # same stiffness (7.33)
        Fi = sp.Matrix(eqs)
        Ei = Fi.applyfunc(lambda e: time_derivative(e, {**rates0, **rates}))  # velocity level (7.23)
        Jv = jacobian(Ei, v_joint[i])
        sol, mg = explicit_solve(Jv, -Ei.xreplace({s: 0 for s in v_joint[i]}))
        rate_sol += list(sol)
        rate_margins.append(mg)
        J = jacobian(Fi, w_joint[i])
        delta, jm = explicit_solve(J, Fi)
        newton.append((sp.Matrix(w_joint[i]) - delta, delta))
        jac_margins.append(jm)
    W = Arg("w", w, f"motor positions of the gravity-free state ({', '.join(s.name for s in w)})")
    guess = Arg("guess", tuple(sp.Symbol(f"guess_{s.name}") for s in w), "Newton start for those positions")
    X0 = Arg("x0", x0, "gravity-free state")
    U0 = Arg("u0", tuple(sp.Symbol(f"{s.name}_0") for s in arm.inputs), "inputs of the gravity-free arm [N m]")
    x0_rates = sp.Matrix([*arm.q, *w, *arm.dq, *rate_sol])
    to_x0 = dict(zip(arm.state, x0_rates))
    range_checks = tuple(Check(e.xreplace(to_x0), f"no gravity-free state inside the mechanical range: it would "
                               f"violate {t}") for t, e in arm.limits)
    rate_check = Check(_min(rate_margins), "the gravity-free state's rate equations are singular (7.23)")
    w_next = [e for nx, _ in newton for e in nx]
    step = sp.Max(*[sp.Abs(e) for _, dl in newton for e in dl]) if len(w) > 1 else sp.Abs(newton[0][1][0])
    newton_checks = (
        Check(_min(jac_margins), "the Jacobian of the gravity-free position equations (7.21, 7.33) of a joint is "
              "singular: Newton cannot continue, and there may be no gravity-free state here"),
        Check(sp.S.One, f"Newton's method did not converge in {NEWTON_ITERATIONS} iterations: there may be no "
              "gravity-free state with the same linearizing coordinates"),
    )
    N2 = len(arm.state)
    x0_doc = f"gravity-free state ({', '.join(s.name for s in x0)}), then (iterations, last Newton step)"
    parts = (("x0", N2), ("iterations", 1), ("step", 1))
    specs = [
        spec("gravity_free_newton", "one Newton step on the position equations of the gravity-free state, per joint",
             (X, W), "w_next", [*w_next, step], (len(w) + 1,), "next positions, then the step size",
             newton_checks[:1]),
        spec("gravity_free_rates", "gravity-free state from its motor positions: rates from (7.23) per joint",
             (X, W), "x0", x0_rates, (N2,), "gravity-free state", (rate_check, *range_checks)),
    ]
    newton_spec = FunctionSpec(
        "gravity_free_state", "gravity-free state x0 with z0(x0) = z(x), by Newton's method per joint (7.21, 7.33)",
        (X, guess), "x0", sp.zeros(N2 + 2, 1), (N2 + 2,), x0_doc, (*newton_checks, rate_check, *range_checks),
        template="newton", parts=parts)
    closed = None
    if all(inv is not None for inv in arm.joint_inverse):
        from ..models.base import TAU

        closed = {w_joint[i][0]: arm.q[i] - arm.joint_inverse[i].subs(TAU, arm.link_torque[i] + g[i])
                  for i in range(n)}  # theta0 = q - tau_e^-1(tau_e + g)  (7.10-7.11, 7.60)
    if closed is None:
        specs.append(newton_spec)
        free_messages = newton_spec.messages
    else:
        x0_closed = x0_rates.xreplace(closed)
        free_checks = (Check(rate_check.expr.xreplace(closed), rate_check.message),
                       *[Check(c.expr.xreplace(closed), c.message) for c in range_checks])
        specs.append(spec("gravity_free_state", "gravity-free state x0 with z0(x0) = z(x), in closed form "
                          "(7.10-7.11, 7.60)", (X, guess), "x0", [*x0_closed, 0, 0], (N2 + 2,), x0_doc,
                          free_checks, parts=parts))
        specs.append(replace(newton_spec, name="gravity_free_state_newton"))
        free_messages = specs[-2].messages

    # the law: per joint, rows of the loaded arm with u equal the twin's at x0 with u0 (same ddq, dddq)
    sub0 = {**to0, **dict(zip(arm.inputs, U0.symbols))}
    twin_rows = [sp.Matrix(_joint_rows(d, i, d.r2_twin, d.ddsigma)).xreplace(sub0) for i in range(n)]
    u_law, law_margin = _law(d, twin_rows, blocks)
    law_check = Check(law_margin, "a joint's decoupling block is singular (or numerically so) at this state")
    law = spec("gravity_cancellation_law", "u per joint from (M q^[4])_i and sigma_i'' of the loaded arm equal to "
               "the twin's at x0 under u0 (7.60 for elastic joints)", (X, X0, U0), "u", u_law, (len(arm.inputs),),
               "motor torques", (law_check,))
    specs.append(law)
    nu = len(arm.inputs)
    specs.append(FunctionSpec(
        "gravity_cancellation", "dynamic gravity cancellation: the loaded arm reproduces the gravity-free one",
        (X, U0, guess), "u", sp.zeros(nu + N2 + 2, 1), (nu + N2 + 2,), "motor torques, then x0, iterations, step",
        tuple(Check(sp.S.One, msg) for msg in (*free_messages, *law.messages)), template="cancellation",
        parts=(("u", nu), ("x0", N2), ("iterations", 1), ("step", 1))))
    if closed is not None and all(k == "saft" for k in arm.joint_kinds):
        specs += _pd_specs(d, X, spec, law, x0, x0_closed, U0)
    return specs


def _pd_specs(d: ArmDerivation, X: Arg, spec, law: FunctionSpec, x0, x0_closed, U0) -> list[FunctionSpec]:
    """(7.65)-(7.67) per joint: tau = tau_g + tau_0, tau_0 = K_P (q_d - theta0) - K_D dtheta0 on the gravity-free
    motor variables; V = twin energy + 1/2 sum K_P (q_d - theta0)^2 (Sect. 7.7)."""
    arm = d.arm
    n = arm.links
    q_d = [sp.Symbol(f"q_d_{i}") for i in range(1, n + 1)]
    K_P = [sp.Symbol(f"K_P_{i}") for i in range(1, n + 1)]
    K_D = [sp.Symbol(f"K_D_{i}") for i in range(1, n + 1)]
    PD = Arg("pd", (*q_d, *K_P, *K_D), "set-points [rad], then K_P [N m/rad], then K_D [N m s/rad], per joint")
    theta0 = x0_closed[n: 2 * n]
    dtheta0 = x0_closed[3 * n: 4 * n]
    tau0 = [K_P[i] * (q_d[i] - theta0[i]) - K_D[i] * dtheta0[i] for i in range(n)]
    sub = {**dict(zip(x0, x0_closed)), **dict(zip(U0.symbols, tau0))}
    tau = law.out.xreplace(sub)
    checks = tuple(Check(c.expr.xreplace(sub), c.message) for c in law.checks)
    to0 = dict(zip(arm.state, x0_closed))
    twin_energy = arm.kinetic.xreplace(to0) + (arm.elastic_potential.xreplace(to0) if arm.elastic_potential is not None
                                               else sp.S.Zero)
    V = twin_energy + sp.Add(*[K_P[i] * (q_d[i] - theta0[i]) ** 2 for i in range(n)]) / 2
    out = [spec("pd_regulator", "PD regulator with exact gravity cancellation per joint (7.65-7.67)", (X, PD), "tau",
                tau, (n,), "motor torques [N m]", checks)]
    if arm.elastic_potential is not None:
        out.append(spec("lyapunov", "Lyapunov function of the PD regulator (Sect. 7.7)", (X, PD), "V", [V], (),
                        "V [J]"))
    return out


def _observer_specs(arm: Arm, X: Arg, U: Arg, spec, coriolis_t_dq: sp.Matrix | None = None) -> list[FunctionSpec]:
    """(8.8)-(8.10) with link friction: p = M dq + sum B dtheta over the coupled motors; its rate without
    tau_ext is beta = C^T dq - g - D_q dq + sum (tau_j - D_j dtheta_j), free of the transmissions.
    coriolis_t_dq: C^T dq where C itself is not formed (spatial arms: dM/dt dq - C dq)."""
    n = arm.links
    dq = sp.Matrix(arm.dq)
    Mdq = arm.mass_matrix * dq
    ctdq = arm.coriolis.T * dq if coriolis_t_dq is None else coriolis_t_dq
    beta0 = ctdq - arm.gravity_vector - arm.link_friction * dq - arm.link_torque + arm.link_drive
    p, beta = [], []
    k = 0
    for i in range(n):
        pi, bi = Mdq[i], beta0[i]
        for s, coupled, B in zip(arm.motor_rates[i], arm.coupled_motors[i], arm.motor_inertia[i]):
            if coupled:
                pi += B * s
                bi += sp.expand(B * arm.motor_accel[k], deep=False)
            k += 1
        p.append(pi)
        beta.append(bi)
    positions = {s for ps in arm.motor_positions for s in ps}
    for i, b in enumerate(beta):
        if b.free_symbols & positions:
            raise DerivationError(
                f"arm {arm.name!r}: the momentum rate of joint {i + 1} depends on the motor positions "
                f"{sorted(s.name for s in b.free_symbols & positions)}: (8.9) needs the link driven "
                f"only through the flexibility torques")
    rho = [sp.Symbol(f"rho_{i}") for i in range(1, n + 1)]
    K_I, T = sp.symbols("K_I T_s")
    obs = Arg("obs", (*rho, K_I, T), "residual states rho [N m s] per joint, gain K_I [1/s], control period T [s]")
    r = [K_I * (p[i] - rho[i]) for i in range(n)]
    return [
        spec("momentum", "coupled generalized momentum p_sum = M(q) dq + B dtheta (8.8)", (X,), "p_sum", p, (n,),
             "p_sum per joint [N m s]"),
        spec("momentum_rate", "known part of dp_sum/dt: C^T dq - g - D_q dq + tau - D dtheta (8.9; a rigid joint's "
             "tau on its link)", (X, U), "beta",
             beta, (n,), "beta per joint [N m]"),
        spec("residual_update", "discrete momentum residual at the control period (8.9-8.10)", (X, U, obs), "r",
             [*r, *[rho[i] + T * (beta[i] + r[i]) for i in range(n)]], (2 * n,), "(r_k [N m], rho_{k+1})"),
    ]
