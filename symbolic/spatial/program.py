"""Straight-line programs: named intermediate symbols with their definitions, in order.

The recursions bind every per-body quantity (rotation, velocity, force, composite inertia) to a symbol, so no
expression ever holds M(q) or tau(q, dq, ddq) expanded; the lowering emits the definitions a function needs,
then CSE runs over them together (symbolic.backends.lowering). Time derivatives of a program are programs
too (forward mode, one new symbol per definition), which is how ddg/dt^2 of (7.60) stays polynomial in N.
"""

from __future__ import annotations

import sympy as sp

from ..models.base import derivative, free_symbols, used_definitions


class Program:
    def __init__(self, prefix: str = "t_"):
        self.prefix = prefix
        self.defs: dict[sp.Symbol, sp.Expr] = {}
        self._bound: dict[sp.Expr, sp.Symbol] = {}  # expression -> the symbol bound to it
        self._rates: dict[tuple[str, sp.Symbol], sp.Expr] = {}

    def let(self, name: str, expr) -> sp.Expr:
        """A symbol bound to expr (atoms are returned as they are: nothing to share). An expression already bound
        returns its symbol: each value is defined once, however many recursions or rates ask for it (two rate
        tags of the same definition often agree: d sin(q)/dt is cos(q) dq under both)."""
        expr = sp.sympify(expr)
        if expr.is_Atom:
            return expr
        if expr in self._bound:
            return self._bound[expr]
        s = sp.Symbol(self.prefix + name)
        if s in self.defs:
            raise ValueError(f"intermediate symbol {s.name} is defined twice")
        self.defs[s] = expr
        self._bound[expr] = s
        return s

    def vec(self, name: str, exprs) -> list[sp.Expr]:
        return [self.let(f"{name}{i}", e) for i, e in enumerate(exprs)]

    def mat(self, name: str, M: sp.Matrix) -> sp.Matrix:
        return sp.Matrix(M.shape[0], M.shape[1], [self.let(f"{name}{i}{j}", M[i, j]) for i in range(M.shape[0])
                                                  for j in range(M.shape[1])])

    def needed(self, exprs) -> list[tuple[sp.Symbol, sp.Expr]]:
        """The definitions the expressions use, directly or through others, in program order."""
        seen = used_definitions(self.defs, exprs)
        return [(s, e) for s, e in self.defs.items() if s in seen]

    def inline(self, exprs) -> list[sp.Expr]:
        """The expressions with every definition they use substituted: closed forms to read or simplify (small
        arms; notebooks, tests). Exponential in the depth for large arms, so never used to generate code."""
        value: dict[sp.Symbol, sp.Expr] = {}
        for s, e in self.needed(exprs):
            value[s] = e.xreplace(value)
        return [sp.sympify(e).xreplace(value) for e in exprs]

    def rate(self, exprs, rates: dict[sp.Symbol, sp.Expr], tag: str, parts: tuple[str, ...] = ()) -> list[sp.Expr]:
        """d/dt of the expressions by the chain rule through the program; rates[s] = ds/dt of the inputs.
        One derivative symbol per definition and tag ('<name>_<tag>'); definitions that do not depend on
        the rates' symbols have rate zero. parts: tags of earlier calls whose rate maps split `rates` into
        disjoint pieces; a definition with a rate under every part gets their sum (the chain rule is linear in
        the rates), so a second rate through a first one re-derives nothing."""
        for s, e in self.needed(exprs):
            if (tag, s) not in self._rates:
                split = [self._rates.get((p, s)) for p in parts]
                value = sp.Add(*split) if parts and all(r is not None for r in split) else self._rate(e, rates, tag)
                self._rates[(tag, s)] = self.let(f"{s.name[len(self.prefix):]}_{tag}", value)
        return [self._rate(sp.sympify(e), rates, tag) for e in exprs]

    def _rate(self, e: sp.Expr, rates, tag: str) -> sp.Expr:
        terms = []
        for x in sorted(free_symbols(e), key=lambda s: s.name):
            r = self._rates.get((tag, x), sp.S.Zero) if x in self.defs else rates.get(x, sp.S.Zero)
            if r != 0:
                terms.append(derivative(e, x) * r)
        return sp.Add(*terms)

    def __len__(self) -> int:
        return len(self.defs)
