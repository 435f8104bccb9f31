"""A generated Python module that builds named casadi.Function objects from plain SX operations.
The text is in templates/casadi_functions.py.jinja; this module builds its context."""

from __future__ import annotations

import hashlib
import re

from ..derive.common import MAX_SUBSTEPS
from ..derive.gravity import NEWTON_ITERATIONS, NEWTON_TOL
from ..models.base import Model
from .lowering import CASADI_HELPERS, CasadiPrinter, Lowered, array_name, bindings
from .render import render

# The argument names of the template functions, in spec order (p last): rk4 runs RK4 unrolled MAX_SUBSTEPS
# times, substep s applying only where s < substeps (as the C loop); newton runs NEWTON_ITERATIONS iterations,
# those after convergence keeping the converged value (the C loop stops there), checks in the C order
# (Jacobian, convergence, rates); cancellation chains gravity_free_state and the law; jacobian is casadi's own AD
# of the dynamics (the C backend loops the symbolic forward mode, dynamics_tangent: two independent routes).
TEMPLATE_ARGS = {"rk4": ("x", "u", "step", "ext", "p"), "jacobian": ("x", "u", "ext", "p"),
                 "newton": ("x", "guess", "p"), "cancellation": ("x", "u0", "guess", "p")}


CASADI_NAME = re.compile(r"[A-Za-z](_?[A-Za-z0-9])*_?")  # casadi's Function::check_name
CASADI_RESERVED = ("null", "jac", "hess")


def casadi_name(name: str) -> str:
    """A valid casadi Function name for `name` (a letter first, then letters, digits and single underscores;
    not null, jac, hess): the name itself where it is valid, else its letters, digits and single underscores
    with a hash of the whole name (deterministic, distinct names stay distinct). Only the Function's own name:
    build() keys it, and the model's methods call it, by the spec name (pose_arm__link stays pose_arm__link)."""
    if CASADI_NAME.fullmatch(name) and name not in CASADI_RESERVED:
        return name
    stem = re.sub(r"_+", "_", re.sub(r"[^A-Za-z0-9]", "_", name)).strip("_")
    stem = stem if stem[:1].isalpha() else "f_" + stem if stem else "f"
    return f"{stem}_{hashlib.sha256(name.encode()).hexdigest()[:8]}"


def _expression(model: Model, low: Lowered, pr: CasadiPrinter) -> dict:
    s = low.spec
    binds = bindings(model, low)
    steps, pivots = [], []
    for kind, item in low.steps():
        if kind == "let":
            steps.append({"kind": "let", "name": item[0].name, "expr": pr(item[1])})
            continue
        k, n, m = low.solves.index(item) + 1, item.n, item.k
        rows = ", ".join("[" + ", ".join(pr(item.matrix[i * (i + 1) // 2 + j]) for j in range(i + 1)) + "]"
                         for i in range(n))
        rhs = ", ".join("[" + ", ".join(pr(item.rhs[i * m + j]) for j in range(m)) + "]" for i in range(n))
        steps.append({"kind": "solve", "k": k, "matrix": f"[{rows}]", "rhs": f"[{rhs}]",
                      "unknowns": [{"name": u.name, "row": i // m, "col": i % m} for i, u in enumerate(item.unknowns)]})
        pivots.append(f"pivot{k}")
    outs = [pr(e) for e in low.outputs]
    if len(s.shape) == 2:
        r, c = s.shape
        out = "ca.vertcat(" + ", ".join("ca.horzcat(" + ", ".join(outs[i * c:(i + 1) * c]) + ")"
                                         for i in range(r)) + ")"
    else:
        out = f"ca.vertcat({', '.join(outs)})"
    checks = [pr(c) for c in low.checks] + pivots
    result = f"{out}, ca.vertcat({', '.join(checks)})" if checks else f"({out},)"
    return {"bindings": binds, "steps": steps, "result": result}


def _function(model: Model, low: Lowered, pr: CasadiPrinter) -> dict:
    s = low.spec
    argnames = [array_name(a) for a in s.args] + ["p"]
    f = {
        "name": s.name, "casadi_name": casadi_name(f"{model.name}_{s.name}"), "doc": s.doc, "template": s.template,
        "argnames": argnames,
        "syms": ", ".join(f'ca.SX.sym("{a.name}", {len(a.symbols)})' for a in s.args),
        "ins": repr([a.name for a in s.args] + ["p"]), "outs": repr([s.out_name] + (["checks"] if s.messages else [])),
    }
    if s.template is None:
        f.update(_expression(model, low, pr))
    else:
        f["named"] = dict(zip(TEMPLATE_ARGS[s.template], argnames))
        if s.template == "newton":
            f["m"] = len(s.args[1].symbols)
    return f


def emit_casadi_module(model: Model, lowered: list[Lowered], banner: str) -> str:
    pr = CasadiPrinter()
    return render(
        "casadi_functions.py.jinja", banner=banner, name=model.name, np=len(model.params), nx=len(model.state),
        helpers=CASADI_HELPERS, has_solves=any(low.solves for low in lowered), max_substeps=MAX_SUBSTEPS,
        newton_iterations=NEWTON_ITERATIONS, newton_tol=repr(NEWTON_TOL),
        functions=[_function(model, low, pr) for low in lowered],
    )
