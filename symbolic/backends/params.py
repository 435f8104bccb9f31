"""Physical ranges of the parameters: what the C prologue and the Python binding refuse before evaluating.

The sign comes from the unit: a mass, length, principal inertia, damping or stiffness is >= 0 (a negative one
gives finite but meaningless results); a coordinate, a product of inertia, g0 or a ratio has either sign.
Strictness comes from the generated expressions, not from the unit: a parameter that makes a divisor of any
generated function zero when it is zero (M and B in the dynamics, K where the gravity-free closed form inverts
the spring), or that makes a validity check (expr > 0, e.g. A(x) regular) zero everywhere, must be nonzero: '>'
where it has a sign, '!=' where it has none. So a balanced link (m = 0) is valid and M = 0 is refused by name,
for user models as for the built-in ones. An arm's M(q) is solved numerically (Cholesky), never divided by: its
link masses and inertias are >= 0 here, and M(q) as a whole is checked positive definite at the nominal
parameters (check_mass_matrix, when the arm is built and again at generation) and diagnosed by the runtime where
a solve fails (generated/_support.py).
"""

from __future__ import annotations

import sympy as sp

from ..models.base import ModelDefinitionError, Parameter

NONNEGATIVE_UNITS = ("kg", "m", "kg m^2", "N m s/rad", "N/m")  # masses, lengths, inertias, damping, springs
RULES = {">": "the model divides by it or needs it nonzero", ">=": "a physical magnitude",
         "!=": "the model divides by it"}


def magnitude(unit: str) -> bool:
    """True where a parameter of this unit is a magnitude (>= 0): also every 'N m/rad...' stiffness."""
    return unit in NONNEGATIVE_UNITS or unit.startswith("N m/rad")


def zero_makers(e, params: frozenset, defs: dict, memo: dict) -> frozenset:
    """The parameters whose being zero makes e zero through its product structure: a factor, a power or an |.|
    of one, every term of a sum; through the CSE temporaries `defs` (exact, never numeric)."""
    if e in memo:
        return memo[e]
    if e in params:
        out = frozenset([e])
    elif e in defs:
        out = zero_makers(defs[e], params, defs, memo)
    elif isinstance(e, sp.Mul):
        out = frozenset().union(*(zero_makers(a, params, defs, memo) for a in e.args))
    elif isinstance(e, sp.Pow) and e.exp.is_number and e.exp > 0 or isinstance(e, sp.Abs):
        out = zero_makers(e.args[0], params, defs, memo)
    elif isinstance(e, sp.Add):
        out = frozenset.intersection(*(zero_makers(a, params, defs, memo) for a in e.args))
    else:
        out = frozenset()
    memo[e] = out
    return out


def needed_nonzero(params: tuple[Parameter, ...], lowered) -> set[str]:
    """Names of the parameters some generated function divides by, or whose validity check fails everywhere
    when they are zero (lowering.Lowered: the expressions as emitted, after CSE)."""
    syms = frozenset(sp.Symbol(p.name) for p in params)
    out: set[sp.Symbol] = set()
    for low in lowered:
        defs, memo = dict(low.assignments), {}
        exprs = [e for _, e in low.assignments] + [*low.outputs, *low.checks]
        exprs += [x for s in low.solves for x in (*s.matrix, *s.rhs)]
        seen, stack = set(), exprs
        while stack:
            e = stack.pop()
            if e in seen:
                continue
            seen.add(e)
            stack.extend(e.args)
            if isinstance(e, sp.Pow) and e.exp.is_number and e.exp < 0:
                out |= zero_makers(e.base, syms, defs, memo)
        for c in low.checks:  # c > 0 must hold: c = 0 for every state fails everywhere
            out |= zero_makers(c, syms, defs, memo)
    return {s.name for s in out}


def bounds(model, lowered=()) -> dict[str, str]:
    """name -> '>', '>=' or '!=' (than 0) for the bounded parameters of the model, in parameter order; the
    nominal values must obey them."""
    nonzero = needed_nonzero(model.params, lowered)
    out = {}
    for p in model.params:
        if p.name in nonzero:
            out[p.name] = ">" if magnitude(p.unit) else "!="
        elif magnitude(p.unit):
            out[p.name] = ">="
    for p in model.params:
        if p.name in out and not holds(out[p.name], p.value):
            raise ModelDefinitionError(
                f"model {model.name!r}: parameter {p.name!r} [{p.unit}] = {p.value!r} must be {out[p.name]} 0 "
                f"({RULES[out[p.name]]}); fix its nominal value"
            )
    return out


def holds(op: str, v: float) -> bool:
    return v > 0.0 if op == ">" else v >= 0.0 if op == ">=" else v != 0.0
