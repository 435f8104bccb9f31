"""Forward-mode differentiation of a FunctionSpec: exact Jacobians of the dynamics and the outputs.

A spec is a straight-line program, nested linear solves X = A^-1 R and outputs (spec.py). Its tangent in a
direction (seeds: ds/de for the argument symbols) is one more program of the same shape:
    each definition  t = e(s_1, ..., s_k)   gets   t' = sum_j de/ds_j s_j'   (only where some s_j' != 0),
    each solve       X = A^-1 R             gets   X' = A^-1 (R' - A' X)    (the same A, one level deeper),
    the outputs      y = g(s)               give   y' = sum_j dg/ds_j s_j'.
Definitions that do not depend on the seeded symbols have tangent zero and emit nothing, so a direction in a
motor variable only touches the spring and motor terms. Nothing is expanded: the tangent of an arm's
recursions stays a recursion (linear in the size of the program), as Program.rate does for d/dt.

linearization_specs adds, to every model: dynamics_tangent (one direction, symbolic seeds dx, du),
dynamics_jacobian ([df/dx | df/du], a template looping dynamics_tangent over the unit directions in C;
CasADi's own AD in the casadi backend) and outputs_jacobian (dy/dx, all unit directions emitted).
"""

from __future__ import annotations

import sympy as sp

from ..models.base import derivative
from .spec import Arg, Check, FunctionSpec, Solve


def _sorted(symbols) -> list:
    return sorted(symbols, key=lambda s: s.name)


class _Forward:
    """Tangents of the symbols of one spec for one seed direction, memoized; new definitions and solves."""

    def __init__(self, spec: FunctionSpec, seeds: dict, tag: str, taken: set[str]):
        self.defs = dict(spec.program)
        self.solve_of = {u: sv for sv in spec.solves for u in sv.unknowns}
        self.dot: dict[sp.Symbol, sp.Expr] = {s: sp.sympify(v) for s, v in seeds.items()}
        self.tag, self.taken = tag, taken
        self.new_defs: list[tuple[sp.Symbol, sp.Expr]] = []
        self.new_solves: list[Solve] = []

    def _symbol(self, s: sp.Symbol) -> sp.Symbol:
        name = f"{s.name}_{self.tag}"
        if name in self.taken:
            raise ValueError(f"tangent symbol {name} is taken: choose another tag than {self.tag!r}")
        self.taken.add(name)
        return sp.Symbol(name)

    def _deps(self, s: sp.Symbol) -> set:
        if s in self.defs:
            return self.defs[s].free_symbols
        sv = self.solve_of.get(s)
        return set().union(*[e.free_symbols for e in (*sv.matrix, *sv.rhs)]) if sv is not None else set()

    def of(self, e) -> sp.Expr:
        """The tangent of an expression of the spec's symbols."""
        e = sp.sympify(e)
        self._ensure(e.free_symbols)
        return self._combine(e)

    def _ensure(self, roots) -> None:
        """dot[s] for the roots and everything they depend on (iterative post-order: programs are deep)."""
        stack = [(s, False) for s in _sorted(roots) if s not in self.dot]  # sorted: the same code on every run
        while stack:
            s, ready = stack.pop()
            if s in self.dot:
                continue
            if not ready:
                stack.append((s, True))
                stack += [(t, False) for t in _sorted(self._deps(s)) if t not in self.dot]
                continue
            if s in self.defs:
                d = self._combine(self.defs[s])
                if d.is_Atom:
                    self.dot[s] = d
                else:
                    self.dot[s] = self._symbol(s)
                    self.new_defs.append((self.dot[s], d))
            elif s in self.solve_of:
                self._solve(self.solve_of[s])
            else:  # an argument without a seed, a parameter
                self.dot[s] = sp.S.Zero

    def _combine(self, e: sp.Expr) -> sp.Expr:
        return sp.Add(*[derivative(e, t) * self.dot[t] for t in _sorted(e.free_symbols) if self.dot[t] != 0])

    def _solve(self, sv: Solve) -> None:
        """X' = A^-1 (R' - A' X): a solve with the same matrix, its unknowns the tangents of X."""
        n, k = sv.rhs.shape
        dA = sv.matrix.applyfunc(self._combine)
        dR = sv.rhs.applyfunc(self._combine)
        if dA.is_zero_matrix and dR.is_zero_matrix:
            self.dot.update({u: sp.S.Zero for u in sv.unknowns})
            return
        X = sp.Matrix(n, k, list(sv.unknowns))
        rhs = dR - dA * X
        unknowns = tuple(self._symbol(u) for u in sv.unknowns)
        self.dot.update(dict(zip(sv.unknowns, unknowns)))
        self.new_solves.append(Solve(unknowns, sv.matrix, rhs, sv.message))


def _taken(spec: FunctionSpec) -> set[str]:
    names = {s.name for a in spec.args for s in a.symbols}
    names |= {s.name for s, _ in spec.program} | {u.name for sv in spec.solves for u in sv.unknowns}
    for e in (*spec.out, *[c.expr for c in spec.checks]):
        names |= {s.name for s in sp.sympify(e).free_symbols}
    return names


def tangent_spec(spec: FunctionSpec, columns: list[dict], tags: list[str], name: str, doc: str, args, out_name: str,
                 shape, out_doc: str) -> FunctionSpec:
    """The spec whose output holds, column c, the tangent of spec.out (flattened) in direction columns[c]
    (seeds {symbol: its tangent}); rows: the outputs of spec. Keeps spec's checks and solves (the tangent fails
    where the function does), adds the tangent definitions and solves."""
    taken = _taken(spec)
    outs = list(spec.out)
    cols, defs, solves = [], [], []
    for seeds, tag in zip(columns, tags):
        fw = _Forward(spec, seeds, tag, taken)
        cols.append([fw.of(e) for e in outs])
        defs += fw.new_defs
        solves += fw.new_solves
    out = sp.Matrix(len(outs), len(cols), lambda i, j: cols[j][i])
    return FunctionSpec(name, doc, tuple(args), out_name, out, shape, out_doc, spec.checks,
                        solves=spec.solves + tuple(solves), program=spec.program + tuple(defs))


def linearization_specs(specs: list[FunctionSpec]) -> list[FunctionSpec]:
    """dynamics_tangent, dynamics_jacobian and outputs_jacobian from the model's dynamics and outputs specs."""
    by_name = {s.name: s for s in specs}
    dyn, outs = by_name["dynamics"], by_name["outputs"]
    X, U, T = dyn.args
    nx, nu, ny = len(X.symbols), len(U.symbols), len(outs.out)
    DX = Arg("dx", tuple(sp.Symbol(f"dx_{s.name}") for s in X.symbols), f"direction in the state ({X.doc})")
    DU = Arg("du", tuple(sp.Symbol(f"du_{s.name}") for s in U.symbols), "direction in the motor torques")
    seeds = {**dict(zip(X.symbols, DX.symbols)), **dict(zip(U.symbols, DU.symbols))}
    jvp = tangent_spec(dyn, [seeds], ["jv"], "dynamics_tangent",
                       "directional derivative of the dynamics, (df/dx) dx + (df/du) du (forward mode)",
                       (X, U, T, DX, DU), "df", (nx,), "(df/dx) dx + (df/du) du")
    jac = FunctionSpec(
        "dynamics_jacobian", "exact Jacobian [df/dx | df/du] of the dynamics at (x, u, tau_ext) (forward mode "
        "in C, casadi's AD in casadi)", (X, U, T), "J", sp.zeros(nx, nx + nu), (nx, nx + nu),
        f"[df/dx | df/du], row i: d x'_i / d (x, u), ({nx}, {nx + nu}) row-major",
        tuple(Check(sp.S.One, m) for m in dyn.messages), template="jacobian")
    ojac = tangent_spec(outs, [{s: sp.S.One} for s in X.symbols], [f"y{j}" for j in range(nx)], "outputs_jacobian",
                        "exact Jacobian dy/dx of the outputs (forward mode)", outs.args, "C", (ny, nx),
                        f"dy/dx, ({ny}, {nx}) row-major")
    return [jvp, jac, ojac]
