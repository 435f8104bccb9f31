"""Spatial arms from a URDF chain and a per-joint actuation description (thesis 3.5, 3.12, 3.15 in 3D).

The link side comes from the URDF (symbolic.spatial.urdf), with each moving body's lumped inertia as model
parameters (m_i, c{x,y,z}_i, I{xx,..}_i: a payload is a parameter change, not a regeneration); the actuator
side from 1-dof catalog models per joint, renamed with the joint index as for the planar arms
(symbolic.models.arms.joint_parts). M(q), C(q, dq) dq and g(q) are symbols of a straight-line program built by
the recursions (symbolic.spatial.recursion), never expanded.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np
import sympy as sp

from ..models.arms import Arm, joint_parts, rigid_joint
from ..models.base import Model, ModelDefinitionError, Parameter, derivative
from .program import Program
from .recursion import Inertia, Recursions
from .urdf import Chain, load_chain

INERTIA_KEYS = (("xx", 0, 0), ("xy", 0, 1), ("xz", 0, 2), ("yy", 1, 1), ("yz", 1, 2), ("zz", 2, 2))


@dataclass
class SpatialArm(Arm):
    """An Arm whose M, C dq and g are symbols of `program` (definitions in order), from a URDF chain."""

    chain: Chain | None = None
    program: Program = field(default_factory=Program)
    recursions: Recursions | None = None
    frame_names: tuple[str, ...] = ()  # frames with generated pose and Jacobian
    contact_frame: str = ""  # where the dynamics' wrench acts (tau_ext = J^T F)
    coriolis_dq: sp.Matrix = field(default_factory=lambda: sp.zeros(1, 1))  # C(q, dq) dq
    wrench: tuple[sp.Symbol, ...] = ()  # (F_x, F_y, F_z, M_x, M_y, M_z) at contact_frame, base axes
    fbl: bool = True  # generate feedback linearization (where every joint is compliant)

    def link_rhs(self, with_gravity: bool = True) -> sp.Matrix:
        """J^T F + tau_ext - C dq - g - D_q dq - tau_e (3.5, 3.12) with the wrench F at the contact frame."""
        g = self.gravity_vector if with_gravity else sp.zeros(self.links, 1)
        dq = sp.Matrix(self.dq)
        return self.contact_torque() + sp.Matrix(self.tau_ext_vector) - self.coriolis_dq - g \
            - self.link_friction * dq - self.link_torque + self.link_drive

    def contact_torque(self) -> sp.Matrix:
        R = self.recursions
        pos, _ = R.frame_pose(self.contact_frame)
        return R.frame_jacobian(self.contact_frame, pos).T * sp.Matrix(self.wrench)


def _catalog_joint(arm: str, joint: str, entry) -> Model:
    """A 1-dof actuator model from an actuation entry: a Model, or {'model': catalog name, 'params': {...}}."""
    from .. import models as catalog

    if isinstance(entry, Model):
        return entry
    if isinstance(entry, str):
        entry = {"model": entry}
    if not isinstance(entry, Mapping) or "model" not in entry:
        raise ModelDefinitionError(f"arm {arm!r}: actuation of joint {joint!r} must name a 1-dof model, e.g. "
                                   f"{{model = 'saft_elastic', params = {{K = 5000.0}}}}; got {entry!r}")
    unknown = sorted(set(entry) - {"model", "params"})
    if unknown:
        raise ModelDefinitionError(f"arm {arm!r}: actuation of joint {joint!r} has unknown keys {unknown}; the keys "
                                   f"are 'model' and 'params'")
    kind = entry["model"]
    one_dof = {k: f for k, f in catalog.BUILTIN.items() if not k.startswith("arm")}
    one_dof["rigid"] = rigid_joint  # no motor, no spring: the input is the link torque
    if kind not in one_dof:
        raise ModelDefinitionError(f"arm {arm!r}: joint {joint!r} names the actuator {kind!r}; the 1-dof models "
                                   f"are {', '.join(one_dof)}")
    model = one_dof[kind]()
    params = dict(entry.get("params", {}))
    have = {p.name: p for p in model.params}
    bad = sorted(set(params) - set(have))
    if bad:
        raise ModelDefinitionError(f"arm {arm!r}: joint {joint!r}: {kind} has no parameters {bad}; its parameters "
                                   f"are {', '.join(have)}")
    new = []
    for p in model.params:
        if p.name in params:
            v = params[p.name]
            p = v if isinstance(v, Parameter) else Parameter(p.name, float(v), p.unit, "A", p.note)
        new.append(p)
    return dataclasses.replace(model, params=tuple(new))


def actuation_models(arm: str, chain: Chain, actuation) -> list[Model]:
    """One 1-dof model per moving joint from a mapping (joint name or '*' -> entry) or a TOML file of the same
    form ([joints.<name>] tables and an optional [default] table)."""
    if isinstance(actuation, (str, Path)):
        path = Path(actuation)
        try:
            data = tomllib.loads(path.read_text())
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise ModelDefinitionError(f"arm {arm!r}: actuation file {str(path)!r} cannot be read: {exc}") from exc
        actuation = dict(data.get("joints", {}))
        if "default" in data:
            actuation["*"] = data["default"]
    if not isinstance(actuation, Mapping):
        raise ModelDefinitionError(f"arm {arm!r}: actuation must be a mapping joint name -> model or a TOML file, "
                                   f"got {actuation!r}")
    names = [b.joint for b in chain.bodies]
    fixed = [j for j in chain.frames if j not in {b.link for b in chain.bodies}]
    stray = sorted(k for k in actuation if k != "*" and k not in names)
    if stray:
        raise ModelDefinitionError(f"arm {arm!r}: the actuation names {stray}, which are not moving joints of the "
                                   f"chain {chain.base} -> {chain.tip} ({', '.join(names)}); fixed-joint links: "
                                   f"{', '.join(fixed) or 'none'}")
    out = []
    for j in names:
        if j not in actuation and "*" not in actuation:
            raise ModelDefinitionError(f"arm {arm!r}: joint {j!r} has no actuation; give it an entry or a default "
                                       f"('*' in Python, [default] in TOML)")
        out.append(_catalog_joint(arm, j, actuation.get(j, actuation.get("*"))))
    return out


def urdf_arm(name: str, urdf, base: str, tip: str, actuation, *, frames: tuple[str, ...] | None = None,
             contact_frame: str | None = None, g0: float = 9.81, description: str = "",
             q_range: tuple[float, float] = (-1.5, 1.5), fbl: bool = True) -> SpatialArm:
    """A spatial elastic-joint / VSA arm: the chain base -> tip of a URDF with one actuator model per joint.

    frames: links on the chain whose pose and Jacobian are generated (default: the tip); contact_frame: where
    the dynamics' external wrench acts (default: the tip); q_range: the sampling box of each joint (tests);
    fbl: generate feedback linearization (linearizing_coordinates, decoupling_matrix, drift, fbl, fbl_tracking)
    when every joint is compliant; about 40k operations for 7 joints, so False where it is not needed.
    """
    chain = load_chain(urdf, base, tip, robot=name)
    n = len(chain.bodies)
    frames = tuple(frames or (tip,))
    contact_frame = contact_frame or tip
    for f in (*frames, contact_frame):
        if f not in chain.frames:
            raise ModelDefinitionError(f"arm {name!r}: frame {f!r} is not a link on the chain {base} -> {tip}; the "
                                       f"frames are {', '.join(chain.frames)}")
    joints = actuation_models(name, chain, actuation)
    params: list[Parameter] = []
    inertia = []
    for i, b in enumerate(chain.bodies, 1):
        what = f"link {b.link!r} (URDF, with the links fixed to it)"
        params.append(Parameter(f"m_{i}", b.mass, "kg", "U", f"mass of {what}"))
        c = []
        for k, axis in enumerate("xyz"):
            params.append(Parameter(f"c{axis}_{i}", float(b.com[k]), "m (coordinate)", "U",
                                    f"centre of mass of {what}, body frame"))
            c.append(sp.Symbol(f"c{axis}_{i}"))
        S = {}
        for key, r, col in INERTIA_KEYS:
            unit = "kg m^2" if r == col else "kg m^2 (product)"  # products of inertia have either sign
            params.append(Parameter(f"I{key}_{i}", float(b.inertia[r, col]), unit, "U",
                                    f"inertia of {what} about its centre of mass, body axes"))
            S[(r, col)] = S[(col, r)] = sp.Symbol(f"I{key}_{i}")
        Ic = sp.Matrix(3, 3, [S[(r, col)] for r in range(3) for col in range(3)])
        inertia.append(Inertia(sp.Symbol(f"m_{i}"), sp.Matrix(c), Ic))
    params.append(Parameter("g0", float(g0), "m/s^2", "U", "gravity acceleration along -z of the base; 0: twin"))
    J = joint_parts(name, joints, params)

    q = tuple(sp.Symbol(f"q_{i}") for i in range(1, n + 1))
    dq = tuple(sp.Symbol(f"dq_{i}") for i in range(1, n + 1))
    ddq = tuple(sp.Symbol(f"ddq_{i}") for i in range(1, n + 1))
    prog = Program()
    R = Recursions(chain, q, dq, inertia, sp.Symbol("g0"), prog)
    M = R.crba()
    cdq = sp.Matrix(R.rnea(dq, [0] * n, False, "c"))  # C(q, dq) dq
    g = sp.Matrix(R.rnea([0] * n, [0] * n, True, "g"))
    Ug = prog.let("Ug", sp.Symbol("g0") * R.com_height())  # U_g, zero where the centres of mass are at z = 0

    domain = dict(J.domain)
    for i in range(1, n + 1):
        lim = chain.bodies[i - 1].limits
        domain[f"q_{i}"] = q_range if lim is None else (max(lim[0], q_range[0]), min(lim[1], q_range[1]))
        domain[f"dq_{i}"] = (-1.0, 1.0)
    flat_pos = tuple(s for p in J.pos for s in p)
    flat_vel = tuple(s for v in J.vel for s in v)
    state = (*q, *flat_pos, *dq, *flat_vel)
    inputs = tuple(s for u in J.ins for s in u)
    Gm = sp.Matrix(len(J.accel), len(inputs), [derivative(a, u) for a in J.accel for u in inputs])  # motor rows
    f = sp.Matrix([*dq, *flat_vel, *ddq, *sp.Matrix(J.accel).xreplace({u: 0 for u in inputs})])
    G_full = sp.zeros(len(state), len(inputs))
    G_full[len(state) - len(flat_vel):, :] = Gm
    kinetic = (sp.Matrix([dq]) * M * sp.Matrix(dq))[0, 0] / 2 + J.motor_T
    nominal = [0.0] * n
    vel0 = []
    for j in joints:
        k = len(j.state) // 2
        nominal += list(j.nominal_state[1:k])
        vel0 += list(j.nominal_state[k + 1:])
    nominal += [0.0] * n + vel0
    names = {s.name for s in (*state, *inputs)} | {p.name for p in params}
    clash = sorted(nm for nm in names if nm.startswith(prog.prefix))
    if clash:
        raise ModelDefinitionError(f"arm {name!r}: the names {clash} start with {prog.prefix!r}, the prefix of the "
                                   f"derivation's intermediate symbols; rename them")
    outputs = tuple(o for jo in J.outs for o in jo if o[0].startswith("q_")) + \
        tuple(o for jo in J.outs for o in jo if not o[0].startswith("q_"))
    arm = SpatialArm(
        name=name, typology="arm", description=description or f"{n}-dof spatial arm {name} ({chain.name} URDF, "
        f"{chain.base} -> {chain.tip})", state=state, inputs=inputs, params=tuple(params), f=f, G=G_full,
        e_ext=sp.zeros(len(state), 1), outputs=outputs, stiffness=sp.Matrix(J.sig), flexibility=tuple(J.flex),
        kinetic=kinetic, potential=None if J.U_e is None else J.U_e + Ug, nominal_state=tuple(nominal), domain=domain,
        deflections=J.deflections, motors=J.motors, limits=tuple(J.limits), gravity=sp.S.Zero, links=n,
        joint_kinds=tuple(J.kinds), q=q, dq=dq, ddq=ddq, motor_positions=tuple(J.pos), motor_rates=tuple(J.vel),
        joint_inputs=tuple(J.ins), mass_matrix=M, coriolis=sp.zeros(n, n), gravity_vector=g, link_friction=J.D_q,
        link_torque=J.tau_e, motor_accel=sp.Matrix(J.accel), motor_inertia=tuple(J.B), coupled_motors=tuple(J.coupled),
        joint_stiffness=tuple(J.sig), joint_outputs=tuple(J.outs), joint_inverse=tuple(J.inv),
        tau_ext_vector=tuple(sp.Symbol(f"tau_ext_{i}") for i in range(1, n + 1)), link_input=J.link_in,
        motor_kinetic=J.motor_T,
        elastic_potential=J.U_e, gravity_potential=Ug,
        chain=chain, program=prog, recursions=R, frame_names=frames, contact_frame=contact_frame, coriolis_dq=cdq,
        wrench=tuple(sp.Symbol(s) for s in ("F_x", "F_y", "F_z", "M_x", "M_y", "M_z")), fbl=bool(fbl),
    )
    return arm


def chain_data(arm: SpatialArm) -> dict:
    """What the URDF contributes, as plain data (the model fingerprint)."""
    ch = arm.chain
    return {"base": ch.base, "tip": ch.tip,
            "frames": {k: [i, np.asarray(T).tolist()] for k, (i, T) in ch.frames.items()},
            "bodies": [[b.joint, b.link, b.kind, np.asarray(b.origin).tolist(), np.asarray(b.axis).tolist(),
                        list(b.limits or ())] for b in ch.bodies],
            "frame_names": list(arm.frame_names), "contact_frame": arm.contact_frame, "fbl": arm.fbl}
