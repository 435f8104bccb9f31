"""Feedback linearization and the residual of every arm (multi-dof ch. 6-8), by nested evaluation: M(q)^-1 is
never expanded (the rest of an arm's specs: symbolic.spatial.functions).

The link equation M(q) ddq = r0(q, dq, motors) (3.5, 3.12) is differentiated along the dynamics:
    M dddq  = r1 = d/dt r0 - dM/dt ddq
    M q^[4] = r2 = d/dt r1 - dM/dt dddq = r2_0 + Gamma u
with ddq and dddq kept as symbols that the emitted code obtains from linear solves with M (Cholesky), so
the op count grows polynomially with N. Each joint's inputs enter only its own row of Gamma (and of the
stiffness rows sigma_i'' = s_0 + Lambda u for VSA joints), so feedback linearization and gravity
cancellation end in one 1x1 or 2x2 solve per joint (decoupled position and stiffness, 6.9).
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from ..models.arms import Arm
from ..models.base import derivative, free_symbols, jacobian, min_of
from .control import explicit_solve
from .lie import Derivation, DerivationError, check_regular_at_nominal
from .spec import Arg, Check, FunctionSpec, Solve

SOLVE_MESSAGE = "the mass matrix M(q) is not positive definite (numerically): a link has no inertia"


def time_derivative(e: sp.Expr, rates: dict[sp.Symbol, sp.Expr]) -> sp.Expr:
    """d/dt e by the chain rule, rates[s] = ds/dt."""
    return sp.Add(*[derivative(e, s) * r for s, r in rates.items() if r != 0 and e.has(s)])


def needed_solves(solves: tuple[Solve, ...], exprs, program) -> tuple[Solve, ...]:
    """The solves whose unknowns the expressions use, directly or through later solves and through the
    definitions of `program` they use."""
    def uses(es) -> set:
        es = [sp.sympify(e) for e in es]
        return set().union(*[free_symbols(e) for e in es], *[free_symbols(e) for _, e in program.needed(es)])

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
    sigma: tuple[sp.Expr, ...]  # stiffness outputs of the VSA joints, in output order
    dsigma: tuple[sp.Expr, ...]
    ddsigma: tuple[sp.Expr, ...]  # affine in u
    solves: tuple[Solve, Solve]  # ddq, dddq
    vsa_joints: tuple[int, ...]  # 0-based joints with a stiffness output
    program: object  # the arm's Program, which the derivatives above extend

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


def derive_arm(arm: Arm, program) -> ArmDerivation:
    """M(q) and the link terms are symbols of the straight-line program `program` (symbolic.spatial): the time
    derivatives go through it in forward mode (Program.rate), so nothing expands M(q).

    The derivatives are those of the recursive Newton-Euler program ID(q, dq, ddq) = M ddq + C dq + g (Buondonno
    and De Luca, IROS 2015): the link equation is ID = s with s = -D_q dq - tau_e (+ a rigid joint's input), and
        d/dt ID = J + M dddq,     J = ID's rate with ddq held,
        d2/dt2 ID = R + M q^[4],  R = (J + M dddq)'s rate with dddq held,
    so M dddq = s' - J and M q^[4] = s'' - R: first and second rates of an O(N) recursion, no dM/dt (whose
    second rate through the composite-rigid-body program costs O(N^2) more)."""
    n = arm.links
    dddq = tuple(sp.Symbol(f"dddq_{i}") for i in range(1, n + 1))
    pos = [s for p in arm.motor_positions for s in p]
    vel = [s for v in arm.motor_rates for s in v]
    rates = {**dict(zip(arm.q, arm.dq)), **dict(zip(arm.dq, arm.ddq)), **dict(zip(arm.ddq, dddq)),
             **dict(zip(pos, vel)), **dict(zip(vel, arm.motor_accel))}
    M = arm.mass_matrix
    motor = {*pos, *vel, *arm.inputs}

    def d_dt(v, held, tag: str, parts=()) -> sp.Matrix:
        out = sp.Matrix(program.rate(list(v), {k: r for k, r in rates.items() if k not in held}, tag, parts))
        # the inputs must stay outside the program's definitions: Gamma and the blocks are read off the top
        inside = {s for _, e in program.needed(out) for s in free_symbols(e)} & motor
        if inside:
            raise DerivationError(f"arm {arm.name!r}: the link terms' program depends on the motor variables "
                                  f"{sorted(s.name for s in inside)}; the joints must enter the link rows only "
                                  f"through tau_e")
        return out

    no_ext = {s: 0 for s in (*arm.tau_ext_vector, *arm.wrench)}
    r0 = arm.link_rhs().xreplace(no_ext)
    ident = sp.Matrix(arm.recursions.rnea(arm.dq, arm.ddq, True, "i"))  # M ddq + C dq + g
    s0 = r0 + arm.nonlinear  # the link rows without the rigid-body terms
    J = d_dt(ident, set(arm.ddq), "j")
    K = d_dt(ident, set(arm.q) | set(arm.dq), "k")  # M dddq, the rate along ddq alone
    r1 = sp.Matrix([time_derivative(e, rates) for e in s0]) - J
    r2 = sp.Matrix([time_derivative(e, rates) for e in sp.Matrix([time_derivative(e, rates) for e in s0])]) \
        - d_dt(J + K, set(dddq), "h", ("j", "k"))  # ID's own definitions: their j and k rates added
    vsa = tuple(i for i, outs in enumerate(arm.joint_outputs) if len(outs) > 1)
    sigma = tuple(arm.joint_outputs[i][1][1] for i in vsa)
    dsigma = tuple(time_derivative(s, rates) for s in sigma)
    ddsigma = tuple(time_derivative(s, rates) for s in dsigma)
    solves = (Solve(arm.ddq, M, r0, SOLVE_MESSAGE), Solve(dddq, M, r1, SOLVE_MESSAGE))
    return ArmDerivation(arm, dddq, rates, r0, r1, r2, sigma, dsigma, ddsigma, solves, vsa, program)


def joint_blocks(d: ArmDerivation):
    """Per joint: (A_i, c_i) with rows (M q^[4])_i [, sigma_i''] = c_i + A_i u_i; checks that no other joint's
    inputs appear (the decoupling the law relies on)."""
    arm = d.arm
    inputs = arm.joint_inputs
    flat = [u for us in inputs for u in us]
    zero = {u: 0 for u in flat}
    blocks = []
    for i in range(arm.links):
        rows = [d.r2[i]] + ([d.ddsigma[d.vsa_joints.index(i)]] if i in d.vsa_joints else [])
        others = [u for u in flat if u not in inputs[i]]
        if any(derivative(r, u) != 0 for r in rows for u in others):
            raise DerivationError(f"arm {arm.name!r}: joint {i + 1}'s rows depend on other joints' inputs")
        A = sp.Matrix([[derivative(r, u) for u in inputs[i]] for r in rows])
        c = sp.Matrix([r.xreplace(zero) for r in rows])
        if A.shape[0] != A.shape[1]:
            raise DerivationError(f"arm {arm.name!r}: joint {i + 1} has {A.shape[0]} outputs for {A.shape[1]} inputs")
        blocks.append((A, c))
    return blocks


def _law(targets: list[sp.Matrix], blocks) -> tuple[sp.Matrix, sp.Expr]:
    """u_i = A_i^-1 (target_i - c_i) per joint; the smallest regularity margin."""
    u, margins = [], []
    for (A, c), t in zip(blocks, targets):
        sol, margin = explicit_solve(A, t - c)
        u += list(sol)
        margins.append(margin)
    return sp.Matrix(u), min_of(margins)


def _targets(d: ArmDerivation, Mq4: sp.Matrix, vsigma) -> list[sp.Matrix]:
    out = []
    for i in range(d.arm.links):
        rows = [Mq4[i]]
        if i in d.vsa_joints:
            rows.append(vsigma[d.vsa_joints.index(i)])
        out.append(sp.Matrix(rows))
    return out


def solve_spec(solves: tuple[Solve, ...], program):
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


def fbl_specs(d: ArmDerivation, X: Arg) -> tuple[list[FunctionSpec], Derivation]:
    """Feedback linearization per joint (6.3, 6.9 per joint) with q^[4] through M^-1 by solves: the
    linearizing coordinates, A(x), b(x), fbl and the tracking law (6.15); and the Derivation (d from
    derive_arm: the link rows' derivatives through the arm's program)."""
    arm = d.arm
    spec = solve_spec(d.solves, d.program)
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
    check_regular_at_nominal(arm, [(f"the decoupling block of joint {i} ({arm.joint_kinds[i - 1]})", A)
                                   for i, (A, _) in enumerate(blocks, 1)])
    u_fbl, margin = _law(_targets(d, Mv, v[n:]), blocks)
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
    return specs, deriv


def twin_symbols(arm):
    """The gravity-free twin's motor positions and rates, per joint and all, and its state x0 (the links' q, dq)."""
    w_joint = [tuple(sp.Symbol(f"{s.name}_0") for s in p) for p in arm.motor_positions]
    v_joint = [tuple(sp.Symbol(f"{s.name}_0") for s in r) for r in arm.motor_rates]
    w = tuple(s for p in w_joint for s in p)
    vv = tuple(s for r in v_joint for s in r)
    return w_joint, v_joint, w, vv, (*arm.q, *w, *arm.dq, *vv)


def _observer_specs(arm: Arm, X: Arg, U: Arg, spec, ctdq: sp.Matrix) -> list[FunctionSpec]:
    """(8.8)-(8.10) with link friction: p = M dq + sum B dtheta over the coupled motors; its rate without
    tau_ext is beta = C^T dq - g - D_q dq + sum (tau_j - D_j dtheta_j), free of the transmissions.
    ctdq: C^T dq, without forming C (dM/dt dq - C dq)."""
    n = arm.links
    dq = sp.Matrix(arm.dq)
    Mdq = arm.mass_matrix * dq
    beta0 = ctdq - arm.gravity_vector - arm.link_friction * dq - arm.link_torque + arm.link_input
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
