"""Standalone C99 source and header per model: libm only, no allocation, documented argument order.
The text is in templates/model.c.jinja and model.h.jinja; this module builds their context."""

from __future__ import annotations

import json
import math
import re

from ..derive.common import MAX_SUBSTEPS
from ..derive.gravity import NEWTON_ITERATIONS, NEWTON_TOL
from ..models.base import TAGS, Model, free_symbols
from .blocks import Blocked, Lowering, Plan
from .lowering import C_HELPERS, CPrinter, Lowered, array_name, bindings, by_name
from .render import render
from .solves import solves_c

ABI_VERSION = 4  # 2: status -2 (non-finite input) and -3 (parameter out of range); 3: rollout pc, rollouts;
# 4: rollouts_summary
ROLLOUT_ARGS = ("long n", "const double *x0", "const double *ref", "const double *gains", "const double *step",
                "const double *umax", "const double *p", "const double *pc", "double *X", "double *U",
                "int *saturated", "long *fail")
ROLLOUTS_ARGS = ("long rows", "long n", "const double *x0", "const double *ref", "const double *gains",
                 "const double *step", "const double *umax", "const double *p", "const double *pc", "double *X",
                 "double *U", "int *saturated", "long *fail", "int *status")
SUMMARY_ARGS = ("long rows", "long n", "long every", "const double *x0", "const double *ref", "const double *gains",
                "const double *step", "const double *umax", "const double *p", "const double *pc", "double *Q",
                "double *Y", "double *D", "long *I", "int *status")
SUMMARY_LONGS = 6  # I per row: fail[2], clipped periods, first failed outputs, first out of range, failed margin
ANGLE, RATE, TORQUE = "rad", "rad/s", "N m"  # every joint and motor is revolute


def state_units(model: Model) -> list[str]:
    """Positions (links and motors, per joint for arms) in rad, then their rates in rad/s."""
    half = len(model.state) // 2
    return [ANGLE] * half + [RATE] * (len(model.state) - half)


def _args(low: Lowered) -> list[dict]:
    return [{"array": array_name(a), "size": len(a.symbols), "doc": a.doc} for a in low.spec.args]


def _expression(model: Model, low: Lowered, pr: CPrinter, blocked: Blocked | None = None,
                plan: Plan | None = None) -> dict:
    """The data of a function computed from its CSE'd expressions (lowering.Lowered), or against the model's
    shared blocks (blocked: its own assignments, the calls and the solves; symbolic.backends.blocks)."""
    provided = frozenset(t for b in blocked.calls for t in plan.blocks[b].provided) if blocked else frozenset()
    if blocked:
        low = blocked.lowered
        pr = CPrinter({s: f"ws.{s.name}" for b in blocked.calls for s in plan.blocks[b].defines})
    used = low.used_symbols() | provided
    used_names = {s.name for s in used}
    unused = [array_name(a) for a in low.spec.args if not any(s in used for s in a.symbols)]
    if not any(p.name in used_names for p in model.params):
        unused.append("p")
    binds = bindings(model, low, provided)
    steps, written, factored = [], set(), {}
    for kind, item in (blocked.steps() if blocked else low.steps()):
        if kind == "let":
            steps.append({"kind": "let", "name": item[0].name, "expr": pr(item[1])})
            continue
        if kind == "call":
            b = plan.blocks[item]
            writes = [f"ws.{t.name} = {t.name};" for t in b.provided if t not in written]
            written |= set(b.provided)
            steps.append({"kind": "call", "writes": _pack(writes), "call": f"{model.name}_{b.name}(p, &ws);"})
            continue
        k, n = low.solves.index(item) + 1, item.n
        matrix = [pr(item.matrix[i * (i + 1) // 2 + j]) if j <= i else "0.0" for i in range(n) for j in range(n)]
        steps.append({
            "kind": "solve", "k": k, "n": n, "m": item.k, "status": len(low.checks) + k, "matrix": matrix,
            # the same matrix as an earlier solve (M(q) for ddq and dddq): its Cholesky factor is reused
            "reuse": factored.get(tuple(matrix)),
            "rhs": [pr(e) for e in item.rhs],
            # only the unknowns used later (a spatial arm's law may not need every ddq_i: no unused variables)
            "unknowns": [{"name": u.name, "index": i} for i, u in enumerate(item.unknowns) if u in used],
        })
        factored.setdefault(tuple(matrix), k)
    return {"unused": unused, "bindings": binds, "steps": steps, "checks": [pr(c) for c in low.checks],
            "outputs": [pr(e) for e in low.outputs], "workspace": bool(blocked and blocked.calls)}


# libm functions with vector variants in glibc's libmvec (all since glibc 2.35), called by the lanes under the
# names the template declares (cm_v<name>, `omp declare simd`, asm label <name>: the scalar code keeps GCC's
# sin/cos -> sincos fusion)
LANE_CALLS = {"sin": 1, "cos": 1, "tan": 1, "asin": 1, "acos": 1, "atan": 1, "atan2": 2, "exp": 1, "log": 1,
              "sinh": 1, "cosh": 1, "tanh": 1, "pow": 2}
_LANE_CALL = re.compile(r"\b(" + "|".join(LANE_CALLS) + r")\(")
LANE_ROWS = 8  # rows per vectorized step: two AVX2 vectors of 4 doubles, one of 8 int statuses (GCC's vector
# mode for the mixed loop; 4 would leave it too few iterations to vectorize)
LANE_MAX_VALUES = 96  # inputs + outputs per row held in the lanes' SoA block (32 rows): at most 24 kB of stack


def _lane_text(text: str) -> str:
    return _LANE_CALL.sub(r"cm_v\1(", text)


def _lanes(f: dict) -> dict | None:
    """The lanes' version of an expression function (model.c.jinja, {name}_lane): the same statements on one row's
    scalars, its vector libm calls renamed; None where the function has blocks, solves or too many values."""
    steps = f["steps"]  # of an expression function (no template)
    if f["workspace"] or any(st["kind"] != "let" for st in steps):
        return None
    size = {a["array"]: a["size"] for a in f["args"]}
    inputs = [{**b, "size": size[b["array"]]} for b in f["bindings"] if b["array"] != "p"]
    if not inputs or not f["outputs"] or len(inputs) + len(f["outputs"]) > LANE_MAX_VALUES:
        return None
    return {"inputs": inputs, "params": [b for b in f["bindings"] if b["array"] == "p"],
            "params_c": [f"double {b['name']}" for b in inputs] + ["const double *restrict p", "long ps",
                                                                    "double *restrict out"],
            "call": [f"in[{j}][l]" for j in range(len(inputs))] + ["p", "1", "&o[0][l]"],
            "steps": [{"name": st["name"], "expr": _lane_text(st["expr"])} for st in steps],
            "checks": [_lane_text(c) for c in f["checks"]], "outputs": [_lane_text(e) for e in f["outputs"]]}


def _summary_lanes(functions: list[dict], block: str) -> dict | None:
    """The lane calls of rollouts_summary in lanes (model.c.jinja, summary_lanes), each argument list on SoA
    blocks of rows (a row per column l; block: the number of columns): the controller, the plant's dynamics at
    the four RK4 stages, the outputs and the range margins; None unless each of them has lanes."""
    fns = {f["name"]: f for f in functions}

    def args(name: str, sources: tuple, p: str, dest: str) -> list[str] | None:
        f = fns.get(name)
        if f is None or f["lanes"] is None:
            return None
        src = {a["array"]: s for a, s in zip(f["args"], sources)}  # by position: x, then ref / u, gains / ext
        return [f"{src[b['array']]}[{b['index']}][l]" if src[b["array"]] else "0.0" for b in f["lanes"]["inputs"]] \
            + [f"&{p}[0][l]", block, f"&{dest}[0][l]"]

    calls = {"fbl_tracking": args("fbl_tracking", ("X", "RK", "G"), "PC", "UO"),
             "dynamics": [args("dynamics", (x, "U", None), "P", k)
                          for x, k in (("XC", "K1"), ("XS", "K2"), ("XS", "K3"), ("XS", "K4"))],
             "outputs": args("outputs", ("X",), "P", "O"),
             "range_margin": args("range_margin", ("X",), "P", "RM")}
    needed = [calls["fbl_tracking"], calls["dynamics"][0], calls["outputs"]]
    if any(c is None for c in needed) or ("range_margin" in fns and calls["range_margin"] is None):
        return None
    return calls


def _pack(statements: list[str], width: int = 116) -> list[str]:
    """Short statements joined on lines of at most width characters."""
    lines: list[str] = []
    for st in statements:
        if lines and len(lines[-1]) + 1 + len(st) <= width:
            lines[-1] += " " + st
        else:
            lines.append(st)
    return lines


INLINE_BUDGET = 4000  # assignments the compiler may copy into callers (block size x callers), cheapest first
FLATTEN_BUDGET = 550  # a function computing at most this many assignments, its blocks' included, has every block
# inlined into it (GCC's flatten): the short ones paid for the calls. bench_compact, the Panda against the last C
# without blocks (223152c): at 250, gravity_torque 1.09 -> 0.98 and gravity_free_newton 1.12 -> 0.99; at 550,
# lyapunov (541) 1.10 -> 1.01 too, the compile unchanged (9.7-10.5 s on B); dynamics (560) and the longer functions
# keep their calls


def _blocks(model: Model, plan: Plan, blocked: dict[str, Blocked]) -> list[dict]:
    """Every block's C; the small ones always inlined into their callers (registers instead of the workspace
    for what they compute, CSE across them), within INLINE_BUDGET so that the compile stays short."""
    users = {b.index: [n for n, bl in blocked.items() if b.index in bl.calls] for b in plan.blocks}
    cost = {b.index: len(b.assignments) * len(users[b.index]) for b in plan.blocks}
    inline, spent = set(), 0
    for k in sorted(cost, key=lambda k: (cost[k], k)):
        if spent + cost[k] <= INLINE_BUDGET:
            inline.add(k)
            spent += cost[k]
    return [{**_block(model, plan, b, users[b.index]), "inline": b.index in inline} for b in plan.blocks]


def _flat(plan: Plan, blocked: dict[str, Blocked]) -> set[str]:
    """The functions whose blocks are all inlined into them (FLATTEN_BUDGET)."""
    size = {b.index: len(b.assignments) for b in plan.blocks}
    return {name for name, bl in blocked.items()
            if bl.calls and len(bl.lowered.assignments) + sum(size[k] for k in set(bl.calls)) <= FLATTEN_BUDGET}


def _block(model: Model, plan: Plan, b, users: list[str]) -> dict:
    """A shared block's static C function: its definitions, read and written through the workspace."""
    index = {p.name: i for i, p in enumerate(model.params)}
    names = {s: f"ws->{s.name}" for s in plan.owner if plan.owner[s] != b.index or s in b.exports}
    names.update({s: f"ws->{s.name}" for s in b.provided})
    free = {t for _, e in b.assignments for t in free_symbols(e)}
    names.update({t: f"p[{index[t.name]}]" for t in free if t.name in index})
    pr = CPrinter(names)
    uses_p = any(t.name in index for t in free)
    steps = [{"lhs": names[s] if s in b.exports else f"const double {s.name}", "expr": pr(e)}
             for s, e in b.assignments]
    return {"fname": f"{model.name}_{b.name}", "uses_p": uses_p, "steps": steps,
            "doc": f"{b.name}: {len(b.defines)} definitions of the arm's program, shared by {', '.join(users)}"}


def _function(model: Model, lowered: list[Lowered], low: Lowered, pr: CPrinter, plan: Plan | None = None,
              blocked: Blocked | None = None) -> dict:
    s, name = low.spec, model.name
    args = _args(low)
    arrays = [a["array"] for a in args]
    f = {
        "name": s.name, "doc": s.doc, "args": args, "out_name": s.out_name, "out_doc": s.out_doc,
        "size": _size(s.shape), "ops": low.ops, "messages": list(s.messages),
        "shape_text": str(list(s.shape)) if s.shape else "(scalar)", "template": s.template,
        "signature_head": f"int {name}_{s.name}(",
        "signature_args": [f"const double *{a}" for a in arrays] + ["const double *p", "double *out"],
        "batch_head": f"int {name}_{s.name}_batch(",
        "batch_args": ["long n"] + [f"const double *{a}" for a in arrays]
        + ["const double *p", "double *out", "int *status"],
        "impl_args": [f"const double *restrict {a}" for a in arrays] + ["const double *restrict p",
                                                                          "double *restrict out"],
        "call": arrays + ["p", "out"],
        "rows": [f"{a['array']} + {a['size']} * i" for a in args] + ["p", f"out + {_size(s.shape)} * i"],
        "lanes": None,
    }
    n_out = {"rk4": len(model.state), "cancellation": len(model.inputs)}.get(s.template, len(low.outputs))
    f["finite_out"] = [f"isfinite(out[{i}])" for i in range(n_out)]
    if s.template is None:
        f.update(_expression(model, low, pr, blocked, plan))
        f["lanes"] = _lanes(f)
    elif s.template == "rk4":
        f["ext"] = array_name(s.args[3])
    elif s.template == "jacobian":  # dynamics_tangent over the unit directions; its tangent solves' codes mapped
        f["ext"] = array_name(s.args[2])
        f["ns"] = len(by_name(lowered, "dynamics").spec.solves)  # tangent solve i repeats solve i's matrix
        f["k"] = len(s.messages)
    elif s.template == "newton":
        f["m"] = len(by_name(lowered, "gravity_free_newton").spec.args[1].symbols)
    elif s.template == "cancellation":
        f["k"] = len(by_name(lowered, "gravity_free_state").spec.checks)
    return f


def _size(shape) -> int:
    size = 1
    for k in shape:
        size *= k
    return size


def context(model: Model, lowering: Lowering, banner: str, input_hash: str, b: dict[str, str]) -> dict:
    """Everything model.c.jinja and model.h.jinja render; b: the parameter bounds (params.bounds)."""
    pr = CPrinter()
    index = {p.name: i for i, p in enumerate(model.params)}
    lowered, plan, blocked = lowering.lowered, lowering.plan, lowering.blocked  # an arm's shared program: once
    ctx = {
        "banner": banner.replace("#", "//"), "name": model.name, "NAME": model.name.upper(),
        "typology": model.typology, "description": model.description, "input_hash": input_hash,
        "abi_version": ABI_VERSION, "helpers": C_HELPERS, "max_substeps": MAX_SUBSTEPS,
        "lane_calls": LANE_CALLS, "lane_rows": LANE_ROWS,
        "newton_iterations": NEWTON_ITERATIONS, "newton_tol": repr(NEWTON_TOL),
        "state": [{"index": i, "name": n, "unit": u}
                  for i, (n, u) in enumerate(zip(model.state_names(), state_units(model)))],
        "inputs": [{"index": i, "name": s.name, "unit": TORQUE} for i, s in enumerate(model.inputs)],
        "params": [{"index": i, "name": p.name, "unit": p.unit, "tag": p.tag, "note": p.note}
                   for i, p in enumerate(model.params)],
        "tags": ", ".join(f"{k} {v}" for k, v in TAGS.items()),
        "bounds": ", ".join(f"{n} {op} 0" for n, op in b.items()) or "none",
        "param_conds": [f"p[{index[n]}] {op} 0.0" for n, op in b.items()],
        "has_solves": any(low.solves for low in lowered),
        "functions": [_function(model, lowered, low, pr, plan, blocked.get(low.spec.name)) for low in lowered],
        "flat": _flat(plan, blocked) if plan else set(),
        "blocks": _blocks(model, plan, blocked) if plan else [],
        "workspace": [s.name for s in plan.fields()] if plan else [],
        "tracking": None,
        "rollout_head": f"int {model.name}_rollout(",
        "rollout_args": ROLLOUT_ARGS,
        "rollouts_head": f"long {model.name}_rollouts(",
        "rollouts_args": ROLLOUTS_ARGS,
        "summary_head": f"long {model.name}_rollouts_summary(",
        "summary_args": SUMMARY_ARGS,
        "summary_longs": SUMMARY_LONGS,
    }
    ctx["solves"] = solves_c([s for f in ctx["functions"] for s in f.get("steps", ()) if s["kind"] == "solve"],
                             f"{ctx['NAME']}_INLINE")
    ctx["tables"] = tables(model)
    if has_tracking(lowered):
        tracking = by_name(lowered, "fbl_tracking")
        ctx["tracking"] = {"nref": len(tracking.spec.args[1].symbols), "ngain": len(tracking.spec.args[2].symbols),
                           "next": len(by_name(lowered, "rk4").spec.args[3].symbols),
                           "links": getattr(model, "links", 1),  # LINKS: the link positions recorded per instant
                           "ny": len(by_name(lowered, "outputs").outputs),
                           "nrange": next((len(low.outputs) for low in lowered if low.spec.name == "range_margin"), 0),
                           "lanes": _summary_lanes(ctx["functions"], "LB")}
    return ctx


def c_double(value) -> str:
    """A C literal of the double nearest to value: Python's shortest round-trip repr, which a C compiler reads
    back to the same double (correctly rounded decimal conversion)."""
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{value!r} is not finite: no C literal")
    text = repr(v)
    return text if any(c in text for c in ".e") else text + ".0"


def tables(model: Model) -> list[dict]:
    """The header's read-only tables (model.h.jinja declares them): nominal parameters and state, names."""
    NAME = model.name.upper()

    def table(kind: str, what: str, size: str, items: list[str]) -> dict:
        return {"head": f"const {kind} {model.name}_{what}[{NAME}_{size}] = {{", "values_": items}

    def strings(names) -> list[str]:
        return [json.dumps(n) for n in names]  # ASCII identifiers: a JSON string is a C string literal

    return [
        table("double", "nominal_params", "NP", [c_double(p.value) for p in model.params]),
        table("double", "nominal_state", "NX", [c_double(v) for v in model.nominal_state]),
        table("char *const", "param_names", "NP", strings(p.name for p in model.params)),
        table("char *const", "state_names", "NX", strings(model.state_names())),
        table("char *const", "input_names", "NU", strings(s.name for s in model.inputs)),
    ]


def emit_c(model: Model, lowering: Lowering, banner: str, input_hash: str, b: dict[str, str]) -> tuple[str, str]:
    """(source, header): one context, printed once, for both."""
    ctx = context(model, lowering, banner, input_hash, b)
    return render("model.c.jinja", **ctx), render("model.h.jinja", **ctx)


def has_tracking(lowered: list[Lowered]) -> bool:
    return any(low.spec.name == "fbl_tracking" for low in lowered)
