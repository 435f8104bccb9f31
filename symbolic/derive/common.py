"""Function specs every model has, 1-dof or arm: range_margin, the RK4 step and the energy."""

from __future__ import annotations

import sympy as sp

from ..models.base import Model
from .spec import Arg, Check, FunctionSpec

MAX_SUBSTEPS = 16  # RK4 substeps per rk4() call; casadi unrolls this many


def common_specs(model: Model, X: Arg, U: Arg, T: Arg) -> list[FunctionSpec]:
    """range_margin (where the model has mechanical limits), rk4 of its dynamics, and (kinetic, potential)
    where it has a potential. Their expressions need no solves (an arm adds its program to them)."""
    out = []
    if model.limits:
        out.append(FunctionSpec("range_margin", "margins to the mechanical range: all > 0 inside", (X,), "margin",
                                sp.Matrix([e for _, e in model.limits]), (len(model.limits),),
                                "; ".join(t for t, _ in model.limits)))
    step = Arg("step", (sp.Symbol("h"), sp.Symbol("substeps")), f"(h [s], substeps in 1..{MAX_SUBSTEPS})")
    out.append(FunctionSpec(
        "rk4", "fixed-step RK4 of the dynamics over substeps steps of size h, u and tau_ext held", (X, U, step, T),
        "x_next", sp.Matrix(model.state), (len(model.state),), "state after substeps * h seconds",
        (Check(sp.S.One, f"step must be (h > 0, integer substeps in 1..{MAX_SUBSTEPS})"),), template="rk4"))
    if model.potential is not None:
        out.append(FunctionSpec("energy", "kinetic and potential (elastic + gravity) energy", (X,), "energy",
                                sp.Matrix([model.kinetic, model.potential]), (2,), "(kinetic, potential) [J]"))
    return out
