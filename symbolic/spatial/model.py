"""Arms from a chain of bodies (chain_arm, every arm), and from a URDF with a per-joint actuation description
(urdf_arm; thesis 3.5, 3.12, 3.15 in 3D).

The link side comes from the chain: a URDF's (symbolic.spatial.urdf), with each moving body's lumped inertia as
model parameters (m_i, c{x,y,z}_i, I{xx,..}_i: a payload is a parameter change, not a regeneration), or the
planar arms' (symbolic.spatial.planar.planar_chain, with m_i, l_i, d_i, I_i). The actuator side comes from 1-dof
catalog models per joint, renamed with the joint index (symbolic.models.arms.joint_parts). M(q), C(q, dq) dq
and g(q) are symbols of a straight-line program built by the recursions (symbolic.spatial.recursion), never
expanded.
"""

from __future__ import annotations

import dataclasses
import re
import tomllib
from pathlib import Path
from typing import Mapping

import numpy as np
import sympy as sp

from ..models import ACTUATORS
from ..models.arms import Arm, check_mass_matrix, joint_parts, rigid_joint
from ..models.base import Model, ModelDefinitionError, Parameter, derivative
from .program import Program
from .recursion import Inertia, Recursions
from .urdf import Chain, load_chain

INERTIA_KEYS = (("xx", 0, 0), ("xy", 0, 1), ("xz", 0, 2), ("yy", 1, 1), ("yz", 1, 2), ("zz", 2, 2))


def frame_ident(frame: str) -> str:
    """The name a frame gives its functions (pose_<ident>, jacobian_<ident>): its ASCII letters, digits and
    underscores, any other character written '_' (a C identifier and a Python one after the prefix; casadi's
    stricter names are made by its backend, symbolic.backends.casadi_py.casadi_name)."""
    return re.sub(r"[^A-Za-z0-9_]", "_", frame)


def check_frames(arm: str, frames) -> tuple[str, ...]:
    """The frames, each once, whose functions get distinct names and C symbols (pose_<ident>_batch is the batch
    form of pose_<ident>): two frames that would clash are refused, naming both and the fix."""
    frames = tuple(dict.fromkeys(frames))
    ident: dict[str, str] = {}
    for f in frames:
        i = frame_ident(f)
        if i in ident:
            _frame_clash(arm, ident[i], f, "the same names")
        ident[i] = f
    for i in ident:
        if i + "_batch" in ident:
            _frame_clash(arm, ident[i], ident[i + "_batch"],
                         f"the names of the C batch forms of the functions of {ident[i]!r}")
    return frames


def _frame_clash(arm: str, a: str, b: str, why: str) -> None:
    raise ModelDefinitionError(
        f"arm {arm!r}: the frames {a!r} and {b!r} would give their functions {why} (pose_{frame_ident(b)}, "
        f"jacobian_{frame_ident(b)}: a frame's letters, digits and underscores, any other character as '_'); "
        f"generate only one of them (frames=...), or a link fixed beside it")


def _catalog_joint(arm: str, joint: str, entry) -> Model:
    """A 1-dof actuator model from an actuation entry: a Model, or {'model': catalog name, 'params': {...}}."""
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
    one_dof = dict(ACTUATORS)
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


def urdf_arm(name: str, urdf, base: str, tip: str, actuation, *, locked: Mapping[str, float] | None = None,
             frames: tuple[str, ...] | None = None, contact_frame: str | None = None, g0: float = 9.81,
             description: str = "", q_range: tuple[float, float] = (-1.5, 1.5), fbl: bool = True) -> Arm:
    """A spatial elastic-joint / VSA arm: the chain base -> tip of a URDF with one actuator model per joint.

    Every body the chain carries counts (symbolic.spatial.urdf): locked holds movable joints off the chain
    (a gripper's fingers) at a value, rad or m (default 0). frames: links carried by the chain whose pose and
    Jacobian are generated (default: the tip; a fingertip off the path too); contact_frame: where
    the dynamics' external wrench acts (default: the tip); q_range: the sampling box of each joint (tests);
    fbl: generate feedback linearization (linearizing_coordinates, decoupling_matrix, drift, fbl, fbl_tracking)
    when every joint is compliant; about 40k operations for 7 joints, so False where it is not needed.
    """
    chain = load_chain(urdf, base, tip, robot=name, locked=locked)
    n = len(chain.bodies)
    frames = tuple(frames or (tip,))
    contact_frame = contact_frame or tip
    for f in (*frames, contact_frame):
        if f not in chain.frames:
            raise ModelDefinitionError(f"arm {name!r}: frame {f!r} is not a link on the chain {base} -> {tip} nor "
                                       f"carried by it; the frames are {', '.join(chain.frames)}")
    joints = actuation_models(name, chain, actuation)
    params: list[Parameter] = []
    inertia = []
    for i, b in enumerate(chain.bodies, 1):
        what = f"link {b.link!r} (URDF, with the links it carries)"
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
    return chain_arm(name, chain, inertia, params, joints, frames=frames, contact_frame=contact_frame, fbl=fbl,
                     description=description or f"{n}-dof spatial arm {name} ({chain.name} URDF, {chain.base} -> "
                     f"{chain.tip})", q_range=q_range)


def chain_arm(name: str, chain: Chain, inertia: list[Inertia], params: list[Parameter], joints: list[Model], *,
              frames: tuple[str, ...], contact_frame: str | None, description: str,
              q_range: tuple[float, float] = (-1.5, 1.5), fbl: bool = True) -> Arm:
    """The arm of a chain, one 1-dof model per moving body: params holds the link parameters and g0, the joints'
    are appended. contact_frame None: tau_ext is one torque per joint, without a wrench."""
    n = len(chain.bodies)
    frames = check_frames(name, frames)
    J = joint_parts(name, joints, params)
    q = tuple(sp.Symbol(f"q_{i}") for i in range(1, n + 1))
    dq = tuple(sp.Symbol(f"dq_{i}") for i in range(1, n + 1))
    ddq = tuple(sp.Symbol(f"ddq_{i}") for i in range(1, n + 1))
    g0 = sp.Symbol("g0")
    prog = Program()
    R = Recursions(chain, q, dq, inertia, g0, prog)
    M = R.crba()
    cdq = sp.Matrix(R.rnea(dq, [0] * n, False, "c"))  # C(q, dq) dq
    g = sp.Matrix(R.rnea([0] * n, [0] * n, True, "g"))
    nle = sp.Matrix(R.rnea(dq, [0] * n, True, "n"))  # C dq + g in one pass, for the link equation
    # U_g = g0 (height of the centres of mass - that height at q = 0): zero at q = 0, as for the 1-dof models
    at_zero = Recursions(chain, [0] * n, [0] * n, inertia, g0, Program("z_"))
    Ug = prog.let("Ug", g0 * (R.com_height() - at_zero.P.inline([at_zero.com_height()])[0]))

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
    nominal = [0.0] * n  # links at rest at q = 0, each joint's own nominal motor positions (pre-loads)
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
    wrench = () if contact_frame is None else tuple(sp.Symbol(s) for s in ("F_x", "F_y", "F_z", "M_x", "M_y", "M_z"))
    out = Arm(
        name=name, typology="arm", description=description, state=state, inputs=inputs, params=tuple(params), f=f,
        G=G_full, e_ext=sp.zeros(len(state), 1), outputs=outputs, stiffness=sp.Matrix(J.sig), flexibility=tuple(J.flex),
        kinetic=kinetic, potential=None if J.U_e is None else J.U_e + Ug, nominal_state=tuple(nominal), domain=domain,
        deflections=J.deflections, motors=J.motors, limits=tuple(J.limits), gravity=sp.S.Zero, links=n,
        joint_kinds=tuple(J.kinds), q=q, dq=dq, ddq=ddq, motor_positions=tuple(J.pos), motor_rates=tuple(J.vel),
        joint_inputs=tuple(J.ins), mass_matrix=M, coriolis_dq=cdq, gravity_vector=g, nonlinear=nle, link_friction=J.D_q,
        link_torque=J.tau_e, motor_accel=sp.Matrix(J.accel), motor_inertia=tuple(J.B), coupled_motors=tuple(J.coupled),
        joint_stiffness=tuple(J.sig), joint_outputs=tuple(J.outs), joint_inverse=tuple(J.inv),
        tau_ext_vector=tuple(sp.Symbol(f"tau_ext_{i}") for i in range(1, n + 1)), link_input=J.link_in,
        motor_kinetic=J.motor_T, elastic_potential=J.U_e, gravity_potential=Ug, chain=chain, program=prog,
        recursions=R, frame_names=frames, contact_frame=contact_frame, wrench=wrench, fbl=bool(fbl),
    )
    check_mass_matrix(out)  # a body may be massless (a virtual link): M(q) as a whole must be positive definite
    return out


def _data(a) -> list:
    """A chain matrix as JSON data: numbers, or sympy entries as srepr text (a planar arm's -l_i)."""
    if isinstance(a, sp.MatrixBase):
        return [[sp.srepr(e) for e in row] for row in a.tolist()]
    return np.asarray(a).tolist()


def chain_data(arm: Arm) -> dict:
    """What the chain contributes, as plain data (the model fingerprint)."""
    ch = arm.chain
    return {"base": ch.base, "tip": ch.tip,
            "frames": {k: [i, _data(T)] for k, (i, T) in ch.frames.items()},
            "bodies": [[b.joint, b.link, b.kind, _data(b.origin), _data(b.axis), list(b.limits or ())]
                       for b in ch.bodies],
            "frame_names": list(arm.frame_names), "contact_frame": arm.contact_frame, "fbl": arm.fbl}
