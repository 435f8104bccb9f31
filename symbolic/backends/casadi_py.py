"""A generated Python module that builds named casadi.Function objects from plain SX operations."""

from __future__ import annotations

from ..derive.functions import MAX_SUBSTEPS
from ..derive.gravity import NEWTON_ITERATIONS, NEWTON_TOL
from ..models.base import Model
from .lowering import CasadiPrinter, Lowered, array_name


def _rk4(argnames: list[str]) -> list[str]:
    """RK4 unrolled MAX_SUBSTEPS times; substep s applies only where s < substeps (same as the C loop)."""
    x, u, step, ext, p = argnames
    return [
        f"    h, ns = {step}[0], {step}[1]",
        f"    xc = {x}",
        f"    for s in range({MAX_SUBSTEPS}):",
        f"        k1 = _dynamics(xc, {u}, {ext}, {p})[0]",
        f"        k2 = _dynamics(xc + h / 2 * k1, {u}, {ext}, {p})[0]",
        f"        k3 = _dynamics(xc + h / 2 * k2, {u}, {ext}, {p})[0]",
        f"        k4 = _dynamics(xc + h * k3, {u}, {ext}, {p})[0]",
        "        xc = ca.if_else(ns > s, xc + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), xc)",
        f"    ok = ca.logic_and(ca.logic_and(h > 0, ns >= 1), ca.logic_and(ns <= {MAX_SUBSTEPS}, ns == ca.floor(ns)))",
        "    return xc, ca.if_else(ok, 1.0, -1.0)",
    ]


def _newton(argnames: list[str], m: int, n: int, fname: str) -> list[str]:
    """Newton unrolled NEWTON_ITERATIONS times; iterations after convergence keep the converged value,
    exactly as the C loop stops there. Checks in the C order: Jacobian, convergence, rates."""
    x, guess, p = argnames
    return [
        f"    w, done, it, last, jac = {guess}, ca.SX(0), ca.SX(0), ca.SX(0), ca.SX(1)",
        f"    for i in range({NEWTON_ITERATIONS}):",
        f"        nw, chk = _gravity_free_newton({x}, w, {p})",
        f"        scale = ca.fmax(1, ca.mmax(ca.fabs(nw[:{m}])))",
        "        jac = ca.if_else(done, jac, chk[0])",
        f"        w = ca.if_else(done, w, nw[:{m}])",
        f"        last = ca.if_else(done, last, nw[{m}])",
        "        it = ca.if_else(done, it, i + 1)",
        f"        done = ca.logic_or(done, nw[{m}] <= {NEWTON_TOL!r} * scale)",
        f"    x0, rates = _gravity_free_rates({x}, w, {p})",
        "    return ca.vertcat(x0, it, last), ca.vertcat(jac, ca.if_else(done, 1, -1), rates)",
    ]


def _cancellation(argnames: list[str], n: int) -> list[str]:
    x, u0, guess, p = argnames
    return [
        f"    g, c1 = _gravity_free_state({x}, {guess}, {p})",
        f"    u, c2 = _gravity_cancellation_law({x}, g[:{n}], {u0}, {p})",
        "    return ca.vertcat(u, g), ca.vertcat(c1, c2)",
    ]


SPD_SOLVE = '''def _spd_solve(A, B):
    """X = A^-1 B for A symmetric positive definite (lower triangle given as rows), the same Cholesky and
    substitution order as spd_solve in the C source; also the smallest pivot (> 0 where A is regular)."""
    n, k = len(A), len(B[0])
    L = [[None] * n for _ in range(n)]
    pivot = None
    for j in range(n):
        s = A[j][j]
        for c in range(j):
            s = s - L[j][c] * L[j][c]
        pivot = s if pivot is None else ca.fmin(pivot, s)
        d = ca.sqrt(s)
        L[j][j] = d
        for i in range(j + 1, n):
            t = A[i][j]
            for c in range(j):
                t = t - L[i][c] * L[j][c]
            L[i][j] = t / d
    X = [list(row) for row in B]
    for r in range(k):
        for i in range(n):
            t = X[i][r]
            for c in range(i):
                t = t - L[i][c] * X[c][r]
            X[i][r] = t / L[i][i]
        for i in range(n - 1, -1, -1):
            t = X[i][r]
            for c in range(i + 1, n):
                t = t - L[c][i] * X[c][r]
            X[i][r] = t / L[i][i]
    return X, pivot'''


def emit_casadi_module(model: Model, lowered: list[Lowered], banner: str) -> str:
    pr = CasadiPrinter()
    name = model.name
    lines = [
        banner,
        f'"""CasADi functions of model {name}: build() returns {{name: casadi.Function}} with named inputs',
        "and outputs. Functions with validity checks have a second output `checks`: each entry must be > 0.",
        '"""',
        "",
        "import casadi as ca",
        "",
        f"NP = {len(model.params)}",
        "",
    ]
    if any(low.solves for low in lowered):
        lines += SPD_SOLVE.splitlines() + ["", ""]
    for low in lowered:
        s = low.spec
        used = low.used_symbols()
        argnames = [array_name(a) for a in s.args] + ["p"]
        lines.append(f"def _{s.name}({', '.join(argnames)}):")
        lines.append(f'    """{s.doc}."""')
        if s.template is not None:
            n = len(model.state)
            if s.template == "rk4":
                lines += _rk4(argnames)
            elif s.template == "newton":
                lines += _newton(argnames, len(s.args[1].symbols), n, s.name)
            else:
                lines += _cancellation(argnames, n)
            lines += ["", ""]
            continue
        seen = set()
        for a in s.args:
            for i, sym in enumerate(a.symbols):
                if sym in used and sym not in seen:  # x0 shares q and dq with x: the first binding wins
                    seen.add(sym)
                    lines.append(f"    {sym.name} = {array_name(a)}[{i}]")
        for i, p in enumerate(model.params):
            if any(sym.name == p.name for sym in used):
                lines.append(f"    {p.name} = p[{i}]")
        pivots = []
        for kind, item in low.steps():
            if kind == "let":
                lines.append(f"    {item[0].name} = {pr(item[1])}")
                continue
            k = low.solves.index(item) + 1
            n, m = item.n, item.k
            rows = ", ".join("[" + ", ".join(pr(item.matrix[i * (i + 1) // 2 + j]) for j in range(i + 1)) + "]"
                             for i in range(n))
            rhs = ", ".join("[" + ", ".join(pr(item.rhs[i * m + j]) for j in range(m)) + "]" for i in range(n))
            lines.append(f"    X{k}, pivot{k} = _spd_solve([{rows}], [{rhs}])")
            pivots.append(f"pivot{k}")
            for i, u in enumerate(item.unknowns):
                lines.append(f"    {u.name} = X{k}[{i // m}][{i % m}]")
        outs = [pr(e) for e in low.outputs]
        if len(s.shape) == 2:
            r, c = s.shape
            rows = ", ".join("ca.horzcat(" + ", ".join(outs[i * c:(i + 1) * c]) + ")" for i in range(r))
            out = f"ca.vertcat({rows})"
        else:
            out = f"ca.vertcat({', '.join(outs)})"
        if low.checks or pivots:
            lines.append(f"    return {out}, ca.vertcat({', '.join([pr(c) for c in low.checks] + pivots)})")
        else:
            lines.append(f"    return ({out},)")
        lines.append("")
        lines.append("")
    lines.append("def build():")
    lines.append('    """All functions of this model as casadi.Function, by name."""')
    lines.append(f'    p = ca.SX.sym("p", {len(model.params)})')
    lines.append("    fns = {}")
    for low in lowered:
        s = low.spec
        syms = ", ".join(f'ca.SX.sym("{a.name}", {len(a.symbols)})' for a in s.args)
        ins = [a.name for a in s.args] + ["p"]
        outs = [s.out_name] + (["checks"] if s.messages else [])
        lines.append(f"    args = [{syms}, p]")
        lines.append(
            f'    fns["{s.name}"] = ca.Function("{name}_{s.name}", args, list(_{s.name}(*args)), '
            f"{ins!r}, {outs!r})"
        )
    lines.append("    return fns")
    lines.append("")
    return "\n".join(lines)
