"""The list of functions generated for every model, as backend-independent FunctionSpecs."""

from __future__ import annotations

import sympy as sp

from ..models.base import TAU_EXT, Model
from .control import fbl_law
from .lie import Derivation, derive
from .spec import Arg, Check, FunctionSpec


def model_functions(model: Model, d: Derivation | None = None) -> list[FunctionSpec]:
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
    grad = sp.Matrix([[sp.diff(sigma, s) for s in pos]])
    hess = sp.Matrix([[sp.diff(sigma, a, b) for b in pos] for a in pos])
    flex_names = ", ".join(k for k, _ in model.flexibility)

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
    if model.potential is not None:
        specs.append(FunctionSpec("energy", "kinetic and potential (elastic + gravity) energy", (X,), "energy",
                                  sp.Matrix([model.kinetic, model.potential]), (2,), "(kinetic, potential) [J]"))
    return specs
