"""Arms: serial chains of links, each joint driven by a compliant actuator or rigid (3.5, 3.12, 3.15).

One class and one derivation for every arm: the planar N-link arms (symbolic.spatial.planar.arm) and the spatial
arms read from a URDF (symbolic.spatial.model.urdf_arm) are both a chain of bodies (symbolic.spatial.urdf.Chain)
whose M(q), C(q, dq) dq and g(q) the recursions compute as symbols of a straight-line program
(symbolic.spatial.recursion), never expanded. Reduced model (Spong's assumption): the rotors' kinetic energy is
only their own spinning, so the motors add B_j to their own equations and nothing to M(q):

    M(q) q'' + C(q, dq) dq + g(q) + D_q dq + tau_e = J^T F + tau_ext         (3.5, 3.12, 3.15)
    motor equations of each joint's actuator, unchanged (3.6, 3.8, 3.13)

Each joint is a 1-dof model (saft, antagonistic, serial, or rigid_joint()): its transmission, motors, motor
parameters and link friction D_q are used, renamed with the joint index (theta -> theta_1, K -> K_1); its own
link parameters (M, m, d, g0) are not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
import sympy as sp

from .base import Model, ModelDefinitionError, Parameter, derivative

JOINT_LINK_PARAMS = ("M", "m", "d", "g0")  # the 1-dof model's own link: replaced by the arm's


@dataclass
class Arm(Model):
    """A Model whose link accelerations are implicit: M(q) ddq = link_rhs() (never inverted symbolically).

    `f` holds the symbols ddq_i in the link-acceleration rows; the generated code obtains them from a linear
    solve with M. mass_matrix, coriolis_dq, gravity_vector and gravity_potential are symbols of `program`
    (explicit() substitutes them). The Model fields outputs, stiffness (the joint stiffnesses), flexibility
    (link torque per joint) follow the 1-dof conventions per joint.
    """

    links: int = 1
    joint_kinds: tuple[str, ...] = ()  # typology of each joint's actuator ("rigid" for a rigid joint)
    q: tuple[sp.Symbol, ...] = ()
    dq: tuple[sp.Symbol, ...] = ()
    ddq: tuple[sp.Symbol, ...] = ()
    motor_positions: tuple[tuple[sp.Symbol, ...], ...] = ()  # per joint
    motor_rates: tuple[tuple[sp.Symbol, ...], ...] = ()
    joint_inputs: tuple[tuple[sp.Symbol, ...], ...] = ()
    mass_matrix: Any = None  # M(q), n x n
    coriolis_dq: Any = None  # C(q, dq) dq, n x 1
    gravity_vector: Any = None  # g(q), n x 1
    nonlinear: Any = None  # C(q, dq) dq + g(q) by one Newton-Euler pass, n x 1
    link_friction: Any = None  # diagonal D_q
    link_torque: Any = None  # tau_e per joint, on the link
    motor_accel: Any = None  # motor rows of x', with u
    motor_inertia: tuple[tuple[sp.Expr, ...], ...] = ()  # B of each motor, per joint
    coupled_motors: tuple[tuple[bool, ...], ...] = ()  # motors the transmission couples to the link (8.9)
    joint_stiffness: tuple[sp.Expr, ...] = ()
    joint_outputs: tuple[tuple[tuple[str, sp.Expr], ...], ...] = ()
    joint_inverse: tuple[sp.Expr | None, ...] = ()  # SAFT: phi = tau_e^-1(TAU), renamed per joint
    tau_ext_vector: tuple[sp.Symbol, ...] = ()
    link_input: Any = None  # torques the inputs put on the links directly (rigid joints: u_i)
    motor_kinetic: sp.Expr = sp.S.Zero
    elastic_potential: sp.Expr | None = None
    gravity_potential: sp.Expr = sp.S.Zero
    chain: Any = None  # symbolic.spatial.urdf.Chain
    program: Any = None  # symbolic.spatial.program.Program: the definitions of the link terms, in order
    recursions: Any = None  # symbolic.spatial.recursion.Recursions over chain and program
    frame_names: tuple[str, ...] = ()  # frames with generated pose and Jacobian
    contact_frame: str | None = None  # where the dynamics' wrench acts (tau_ext = J^T F); None: no wrench
    wrench: tuple[sp.Symbol, ...] = ()  # (F_x, F_y, F_z, M_x, M_y, M_z) at contact_frame, base axes
    fbl: bool = True  # generate feedback linearization (where every joint is compliant)
    # (Derivation, specs) once derived: the derivation extends `program`, so it runs once per arm
    derived: Any = field(default=None, init=False, repr=False, compare=False)

    def dynamics(self) -> sp.Matrix:
        """x' with the link accelerations left as the symbols ddq_i: they solve M(q) ddq = link_rhs()."""
        return self.f + self.G * sp.Matrix(self.inputs)

    def link_rhs(self) -> sp.Matrix:
        """J^T F + tau_ext - C dq - g - D_q dq - tau_e (+ the rigid joints' inputs): M(q) ddq = ... (3.5, 3.12)."""
        rhs = sp.Matrix(self.tau_ext_vector) - self.nonlinear - self.link_friction * sp.Matrix(self.dq) \
            - self.link_torque + self.link_input
        if self.wrench:
            R = self.recursions
            pos, _ = R.frame_pose(self.contact_frame)
            rhs += R.frame_jacobian(self.contact_frame, pos).T * sp.Matrix(self.wrench)
        return rhs

    def explicit(self, e):
        """e (an expression or a matrix) with the program's definitions substituted: closed forms of M(q), g(q),
        ... to read or simplify, for small arms (notebooks, tests); the generated code never expands them."""
        if isinstance(e, sp.MatrixBase):
            return sp.Matrix(e.shape[0], e.shape[1], self.program.inline(list(e)))
        return self.program.inline([e])[0]


def mass_matrix_at(arm: "Arm", values: Mapping[sp.Symbol, float]) -> np.ndarray:
    """M(q) as numbers: the program's definitions evaluated in order at the state and parameter values, in
    floating point (a sympy Float evaluation took a second for the Panda's four states, at every construction)."""
    num = {s: float(v) for s, v in values.items()}
    for s, e in arm.program.needed(list(arm.mass_matrix)):
        num[s] = _float(e, num)
    return np.array([[_float(e, num) for e in arm.mass_matrix.row(i)] for i in range(arm.mass_matrix.shape[0])])


_FLOAT_FUNCTIONS = {sp.sin: math.sin, sp.cos: math.cos}


def _float(e: sp.Expr, num: Mapping[sp.Symbol, float]) -> float:
    """e at the values num (its free symbols), in floats: the sums, products, powers, sines and cosines of the
    recursions; any other function through sympy."""
    if e.is_Symbol:
        return num[e]
    if e.is_Number:
        return float(e)
    if e.is_Add:
        return math.fsum(_float(a, num) for a in e.args)
    if e.is_Mul:
        return math.prod(_float(a, num) for a in e.args)
    if e.is_Pow:
        return _float(e.base, num) ** _float(e.exp, num)
    if e.func in _FLOAT_FUNCTIONS:
        return _FLOAT_FUNCTIONS[e.func](_float(e.args[0], num))
    return float(e.xreplace({s: sp.Float(num[s]) for s in e.free_symbols}))


def check_mass_matrix(arm: "Arm", states: int = 4, rtol: float = 1e-10) -> None:
    """M(q) positive definite with the nominal parameters, at the nominal state and states sampled from the
    domain; else refused naming the joints that move no mass and the link masses and inertias that are zero.
    Per-link masses and inertias may be zero as long as M(q) as a whole stays positive definite."""
    from .base import sample_states

    nominal = {sp.Symbol(p.name): p.value for p in arm.params}
    points = [tuple(arm.nominal_state)] + sample_states(arm, np.random.default_rng(0), states - 1)
    for xs in points:
        M = mass_matrix_at(arm, {**nominal, **dict(zip(arm.state, xs))})
        w, V = np.linalg.eigh(M)
        if w[0] > rtol * max(abs(w[-1]), 1e-300):
            continue
        v = np.abs(V[:, 0])
        joints = [int(j) + 1 for j in np.flatnonzero(v > 1e-6 * v.max())]
        used = set().union(*(e.free_symbols for _, e in arm.program.needed(list(arm.mass_matrix))))
        first = min(joints) if _urdf_bodies(arm) else 1  # a URDF arm: the parameters of the bodies moved
        zero = [f"{p.name} = 0" for p in arm.params if sp.Symbol(p.name) in used and p.value == 0 and
                p.unit in ("kg", "kg m^2", "m") and _index(p.name) >= first]
        q = ", ".join(f"{s.name}={v:g}" for s, v in zip(arm.q, xs))
        raise ModelDefinitionError(
            f"arm {arm.name!r}: the mass matrix M(q) is singular (not positive definite) with the nominal link "
            f"parameters, e.g. at q = ({q}): a motion of {_moved(arm, joints)} moves no mass"
            f"{' (zero: ' + ', '.join(zero) + ')' if zero else ''}; {_fix(arm)}"
        )


def _index(name: str) -> int:
    """The body index of a link parameter (m_3 -> 3; 0 for a name without one)."""
    tail = name.rsplit("_", 1)[-1]
    return int(tail) if tail.isdigit() else 0


def _urdf_bodies(arm: "Arm"):
    """The chain's bodies where they name the links they carry (a URDF arm), else ()."""
    bodies = arm.chain.bodies if arm.chain is not None else ()
    return bodies if any(b.carried for b in bodies) else ()


def _moved(arm: "Arm", joints: list[int]) -> str:
    """'joint(s) [i, ...]'; for a URDF arm with the joint names and the links they move (bodies and carried)."""
    bodies = _urdf_bodies(arm)
    if not bodies:
        return f"joint(s) {joints}"
    names = ", ".join(f"{i} {bodies[i - 1].joint!r}" for i in joints)
    links = [ln for b in bodies[min(joints) - 1:] for ln in b.carried]
    shown = ", ".join(map(repr, links[:8])) + (f" and {len(links) - 8} more" if len(links) > 8 else "")
    many = len(joints) > 1
    return f"joint{'s' if many else ''} {names} (which move{'' if many else 's'} the links {shown})"


def _fix(arm: "Arm") -> str:
    if not _urdf_bodies(arm):
        return "give the links beyond those joints a mass off the joint axes or an inertia about them"
    return ("give a link those joints move a mass off their axes or an inertia about them in the URDF (an "
            "<inertial>), or choose a tip above a joint that moves nothing")


def christoffel(M: sp.Matrix, q, dq, partials: Sequence[sp.Matrix] | None = None) -> sp.Matrix:
    """C[i, j] = sum_k 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) dq_k: dM/dt - 2C is skew-symmetric.
    partials: dM/dq_k where M is not an explicit expression (an arm's program symbols)."""
    n = M.shape[0]
    dM = [derivative(M, qk) for qk in q] if partials is None else list(partials)
    C = sp.zeros(n, n)
    for i in range(n):
        for j in range(n):
            C[i, j] = sp.Add(*[(dM[k][i, j] + dM[j][i, k] - dM[i][j, k]) * dq[k] for k in range(n)]) / 2
    return C


def _rename(joint: Model, i: int) -> dict[sp.Symbol, sp.Symbol]:
    sub = {}
    q, dq = joint.state[0], joint.state[len(joint.state) // 2]
    sub[q], sub[dq] = sp.Symbol(f"q_{i}"), sp.Symbol(f"dq_{i}")
    for s in (*joint.state, *joint.inputs):
        if s not in sub:
            sub[s] = sp.Symbol(f"{s.name}_{i}")
    for p in joint.params:
        if p.name not in JOINT_LINK_PARAMS:
            sub[sp.Symbol(p.name)] = sp.Symbol(f"{p.name}_{i}")
    return sub


@dataclass
class JointParts:
    """The actuator side of an arm, joint by joint: each 1-dof model renamed with its joint index."""

    pos: list
    vel: list
    ins: list
    kinds: list
    B: list
    coupled: list
    sig: list
    outs: list
    inv: list
    accel: list
    flex: list
    D_q: sp.Matrix
    tau_e: sp.Matrix
    motor_T: sp.Expr
    U_e: sp.Expr | None
    domain: dict
    deflections: dict
    motors: dict
    limits: list
    link_in: sp.Matrix  # inputs acting on the links directly (rigid joints)


def rigid_joint() -> Model:
    """A joint without motor dynamics or elasticity: the input is the link torque, M q'' + D_q q' + g(q) = tau.
    State (q, dq); in an arm it adds only tau_i to its link row (3.5 with tau_e,i = 0 and no motor equation)."""
    q, dq, tau = sp.symbols("q dq tau")
    M, m, d, g0, D_q = sp.symbols("M m d g0 D_q")
    P = (Parameter("M", 8.333e-3, "kg m^2", "A", "link inertia about the joint (1-dof use only)"),
         Parameter("m", 0.1, "kg", "A", "link mass (1-dof use only)"),
         Parameter("d", 0.25, "m", "A", "centre-of-mass distance (1-dof use only)"),
         Parameter("g0", 9.81, "m/s^2", "T", "gravity acceleration (1-dof use only)"),
         Parameter("D_q", 0.0, "N m s/rad", "A", "link friction"))
    g = m * g0 * d * sp.sin(q)
    return Model(name="rigid", typology="rigid", description="rigid joint: the input torque drives the link",
                 state=(q, dq), inputs=(tau,), params=P, f=sp.Matrix([dq, (-D_q * dq - g) / M]),
                 G=sp.Matrix([0, 1 / M]), e_ext=sp.Matrix([0, 1 / M]), outputs=(("q", q),), stiffness=sp.S.Zero,
                 flexibility=(), kinetic=M * dq**2 / 2, potential=m * g0 * d * (1 - sp.cos(q)),
                 nominal_state=(0.0, 0.0), domain={"q": (-3.0, 3.0), "dq": (-2.0, 2.0)}, gravity=g)


def joint_parts(name: str, joints: Sequence[Model], params: list[Parameter]) -> JointParts:
    """Rename each joint's model (theta -> theta_i, K -> K_i), collect its rows; appends its parameters."""
    n = len(joints)
    pos, vel, ins, kinds, B, coupled, sig, outs, inv, accel, flex = [], [], [], [], [], [], [], [], [], [], []
    D_q = sp.zeros(n, n)
    tau_e = sp.zeros(n, 1)
    link_in = sp.zeros(n, 1)
    motor_T, U_e, domain, deflections, motors, limits = sp.S.Zero, sp.S.Zero, {}, {}, {}, []
    for i, joint in enumerate(joints, 1):
        if not isinstance(joint, Model) or isinstance(joint, Arm):
            raise ModelDefinitionError(f"arm {name!r}: joint {i} must be a 1-dof model (saft(...), "
                                       f"antagonistic(...), serial(...)), got {joint!r}")
        sub = _rename(joint, i)
        k = len(joint.state) // 2
        jpos = tuple(sub[s] for s in joint.state[1:k])
        jvel = tuple(sub[s] for s in joint.state[k + 1:])
        pos.append(jpos)
        vel.append(jvel)
        ins.append(tuple(sub[s] for s in joint.inputs))
        kinds.append(joint.typology)
        for p in joint.params:
            if p.name not in JOINT_LINK_PARAMS:
                params.append(Parameter(f"{p.name}_{i}", p.value, p.unit, p.tag, f"joint {i}: {p.note}"))
        D_q[i - 1, i - 1] = sub[sp.Symbol("D_q")]
        link_tau = sp.Add(*[e for nm, e in joint.flexibility if nm.startswith("tau_e")])
        tau_e[i - 1] = link_tau.xreplace(sub)
        flex.append((f"tau_e_{i}", tau_e[i - 1]))
        rows = joint.f + joint.G * sp.Matrix(joint.inputs)
        # inputs in the joint's own link row (rigid joints): M times that row's input part acts on link i
        link_in[i - 1] = sp.expand(sp.Symbol("M") * (joint.G[k, :] * sp.Matrix(joint.inputs))[0]).xreplace(sub)
        accel += [rows[j].xreplace(sub) for j in range(k + 1, 2 * k)]
        B.append(tuple(1 / joint.G[j, c].xreplace(sub) for j in range(k + 1, 2 * k)
                       for c in range(joint.G.shape[1]) if joint.G[j, c] != 0))
        coupled.append(tuple(s.name in joint.deflections.values() for s in joint.state[1:k]))
        sig.append(joint.stiffness.xreplace(sub))
        outs.append(tuple((f"{o}_{i}", h.xreplace(sub)) for o, h in joint.outputs))
        inv.append(None if joint.inverse_deflection is None else joint.inverse_deflection.xreplace(sub))
        Mlink = sp.Symbol("M")
        motor_T += (joint.kinetic - Mlink * joint.state[k] ** 2 / 2).expand().xreplace(sub)
        if U_e is not None and joint.potential is not None:
            U_e += joint.potential.xreplace({sp.Symbol("m"): 0}).xreplace(sub)
        else:
            U_e = None
        for key, rng in joint.domain.items():
            if key in ("q", "dq"):
                continue
            domain[f"{key}_{i}"] = rng
        for phi, motor in joint.deflections.items():
            deflections[f"{phi}_{i}"] = (f"{motor}_{i}", f"q_{i}")
        for motor, names in joint.motors.items():
            motors[f"{motor}_{i}"] = tuple(f"{nm}_{i}" for nm in names)
        limits += [(f"joint {i}: {text}", e.xreplace(sub)) for text, e in joint.limits]
    return JointParts(pos, vel, ins, kinds, B, coupled, sig, outs, inv, accel, flex, D_q, tau_e, motor_T, U_e,
                      domain, deflections, motors, limits, link_in)


