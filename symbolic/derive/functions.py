"""The list of functions generated for every model, as backend-independent FunctionSpecs."""

from __future__ import annotations

import sympy as sp

from ..models.arms import Arm
from ..models.base import TAU_EXT, Model, derivative
from .common import common_specs
from .control import fbl_law
from .gravity import gravity_functions
from .lie import Derivation, derive
from .observers import observer_functions
from .spec import Arg, Check, FunctionSpec
from .tangent import linearization_specs


def derivation_and_functions(model: Model) -> tuple[Derivation, list[FunctionSpec]]:
    """The derivation (relative degrees, coordinates) and the function specs of any model: an arm (planar or
    from a URDF) through the chain recursions, a 1-dof model through its Lie derivatives (lie.py)."""
    if isinstance(model, Arm):
        from ..spatial.functions import arm_functions

        d, specs = arm_functions(model)
        if not any(s.name == "dynamics_tangent" for s in specs):  # derived once, kept with the arm's specs
            specs += linearization_specs(specs)
            model.derived = (d, specs)
        return d, list(specs)
    d = derive(model)
    return d, model_functions(model, d)


def model_functions(model: Model, d: Derivation | None = None) -> list[FunctionSpec]:
    if isinstance(model, Arm):
        return derivation_and_functions(model)[1]
    d = derive(model) if d is None else d
    n, m = len(model.state), len(model.inputs)
    npos = n // 2
    state_doc = f"state ({', '.join(model.state_names())})"
    X = Arg("x", model.state, state_doc)
    U = Arg("u", model.inputs, f"motor torques ({', '.join(s.name for s in model.inputs)}) [N m]")
    v = tuple(sp.Symbol(f"v{i + 1}") for i in range(m))
    V = Arg("v", v, f"new inputs ({', '.join(f'{o}^[{r}]' for (o, _), r in zip(model.outputs, d.relative_degrees))})")
    T = Arg("tau_ext", (TAU_EXT,), "link-side external torque [N m]")
    outs = ", ".join(o for o, _ in model.outputs)
    u_fbl, margin = fbl_law(d, v)
    pos = model.state[:npos]
    sigma = model.stiffness
    grad = sp.Matrix([[derivative(sigma, s) for s in pos]])
    hess = sp.Matrix([[derivative(sigma, a, b) for b in pos] for a in pos])
    flex_names = ", ".join(k for k, _ in model.flexibility)

    # Tracking (6.15): ref = (q_d, ..., q_d^[4][, sigma_d, dsigma_d, ddsigma_d]), gains k_i on (ref_i - z_i)
    # in z order (k_q0, k_q1, k_q2, k_q3[, k_s0, k_s1]); v_j = y_dj^[r_j] + sum_i k_i (ref_i - z_i).
    ref_names, gain_names, v_track, i = [], [], [], 0
    ref = []
    for (o, _), r in zip(model.outputs, d.relative_degrees):
        rs = [sp.Symbol(f"{'d' * k}{o}_d") for k in range(r + 1)]
        ks = [sp.Symbol(f"k_{o}{k}") for k in range(r)]
        ref += rs
        ref_names += [s.name for s in rs]
        gain_names += [s.name for s in ks]
        v_track.append(rs[r] + sum(k * (rs[j] - d.coordinates[i + j]) for j, k in enumerate(ks)))
        i += r
    gains = tuple(sp.Symbol(g) for g in gain_names)
    u_track, _ = fbl_law(d, tuple(v_track))
    R = Arg("ref", tuple(ref), f"reference and derivatives ({', '.join(ref_names)})")
    Kg = Arg("gains", gains, f"gains ({', '.join(gain_names)}) on (ref_i - z_i)")

    specs = [
        FunctionSpec("dynamics", "x' = f(x) + G(x) u + e tau_ext (thesis ch. 3 model)", (X, U, T), "dx",
                     model.dynamics(), (n,), "state derivative"),
        FunctionSpec("outputs", "linearizing outputs y = h(x) (ch. 6)", (X,), "y",
                     sp.Matrix([h for _, h in model.outputs]), (m,), f"outputs ({outs})"),
        FunctionSpec("linearizing_coordinates", "z(x) = (q, dq, ddq, dddq[, sigma, dsigma]) (6.1)", (X,), "z",
                     sp.Matrix(d.coordinates), (n,), f"coordinates ({', '.join(d.coordinate_names)})"),
        FunctionSpec("decoupling_matrix", "A(x) in y^[r] = b(x) + A(x) u (6.2, 6.9, 6.14)", (X,), "A",
                     d.A, (m, m), "decoupling matrix, row-major"),
        FunctionSpec("drift", "b(x) in y^[r] = b(x) + A(x) u (6.2, 6.9, 6.14)", (X,), "b",
                     d.b, (m,), "drift terms"),
        FunctionSpec("fbl", "feedback linearization u = A(x)^-1 (v - b(x)) (6.3, 6.9, 6.12)", (X, V), "u",
                     u_fbl, (m,), f"motor torques ({', '.join(s.name for s in model.inputs)}) [N m]",
                     (Check(margin, "decoupling matrix A(x) is singular (or numerically so) at this state"),)),
        FunctionSpec("fbl_tracking", "tracking controller: fbl (6.9) with v from the linear law (6.15)", (X, R, Kg),
                     "u", u_track, (m,), f"motor torques ({', '.join(s.name for s in model.inputs)}) [N m]",
                     (Check(margin, "decoupling matrix A(x) is singular (or numerically so) at this state"),)),
        FunctionSpec("stiffness", "device stiffness sigma(x) (3.4, 3.10, 3.14)", (X,), "sigma",
                     sp.Matrix([sigma]), (), "device stiffness [N m/rad]"),
        FunctionSpec("stiffness_gradient", "partial derivatives of sigma w.r.t. the positions", (X,), "dsigma",
                     grad, (npos,), f"d sigma / d ({', '.join(s.name for s in pos)})"),
        FunctionSpec("stiffness_hessian", "second partial derivatives of sigma w.r.t. the positions", (X,),
                     "d2sigma", hess, (npos, npos), "Hessian, row-major"),
        FunctionSpec("flexibility_torque", "flexibility torques of the transmissions (3.1, 3.9, 3.13)", (X,),
                     "tau_e", sp.Matrix([e for _, e in model.flexibility]), (len(model.flexibility),),
                     f"({flex_names}) [N m]"),
    ]
    specs += common_specs(model, X, U, T)
    U0 = Arg("u0", tuple(sp.Symbol(f"{s.name}_0") for s in model.inputs), "inputs of the gravity-free model [N m]")
    specs += gravity_functions(model, d, X, U0)
    specs += observer_functions(model, X, U)
    specs += linearization_specs(specs)
    return specs
