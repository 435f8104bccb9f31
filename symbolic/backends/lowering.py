"""CSE once per function, shared by every backend, and an explicit expression printer.

The printer walks the sympy tree with an explicit op table per backend and raises on any node it does
not know, so that an unsupported function never reaches generated code silently.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp
from sympy.printing.c import C99CodePrinter
from sympy.printing.precedence import PRECEDENCE

from ..derive.spec import FunctionSpec
from ..models.base import FUNCTIONS, free_symbols, used_definitions
from .solves import solve_ops

TEMP_PREFIX = "w_"
# Names that generated code uses itself or that C/Python would misread.
RESERVED = {
    "x", "u", "v", "p", "out", "status", "n", "i", "ca", "np", "tau_ext_", "math",
    "auto", "break", "case", "char", "const", "continue", "default", "do", "double", "else", "enum", "extern",
    "float", "for", "goto", "if", "inline", "int", "long", "register", "restrict", "return", "short",
    "signed", "sizeof", "static", "struct", "switch", "typedef", "union", "unsigned", "void", "volatile",
    "while", "and", "as", "assert", "class", "def", "del", "elif", "except", "finally", "from", "global",
    "import", "in", "is", "lambda", "nonlocal", "not", "or", "pass", "raise", "try", "with", "yield",
    "None", "True", "False",
}


class UnsupportedExpression(ValueError):
    pass


def array_name(arg) -> str:
    """Name of the array parameter carrying `arg` (tau_ext's array cannot share its element's name)."""
    return arg.name + "_in" if any(s.name == arg.name for s in arg.symbols) else arg.name


def bindings(model, low: "Lowered", extra: frozenset = frozenset()) -> list[dict]:
    """The variables a generated function binds from its arrays ({name, array, index}, arguments first: x0
    shares q and dq with x, the first binding wins; then the parameters it uses). A name bound twice (a
    parameter named like one of the function's argument symbols) or under the name of an array (an argument,
    p, out, a solve block) is refused: it would not compile in C, and would be the other variable in Python."""
    used = low.used_symbols() | extra  # extra: what the blocks it calls read (symbolic.backends.blocks)
    out, seen = [], set()
    for a in low.spec.args:
        for i, sym in enumerate(a.symbols):
            if sym in used and sym not in seen:
                seen.add(sym)
                out.append({"name": sym.name, "array": array_name(a), "index": i})
    names = {sym.name for sym in used}
    out += [{"name": p.name, "array": "p", "index": i} for i, p in enumerate(model.params) if p.name in names]
    arrays = {array_name(a) for a in low.spec.args} | {"p", "out"}  # and the solve blocks (C S_k R_k, casadi X_k)
    arrays |= {f"{c}{k}" for k in range(1, len(low.solves) + 1) for c in ("S", "R", "X", "pivot")}
    bound = {}
    for b in out + [{"name": u.name, "array": "a solve"} for s in low.solves for u in s.unknowns]:
        other = bound.get(b["name"]) or ("the array" if b["name"] in arrays else None)
        if other:
            from ..models.base import ModelDefinitionError

            what = "a parameter" if b["array"] == "p" else f"an entry of {b['array']!r}"
            raise ModelDefinitionError(
                f"model {model.name!r}: function {low.spec.name}: {b['name']!r} is {what} and also "
                f"{other if other == 'the array' else 'an entry of ' + repr(other)} of that name; rename the "
                f"parameter (the argument names are the generator's)")
        bound[b["name"]] = b["array"]
    return out


@dataclass(frozen=True)
class LoweredSolve:
    """A Solve after CSE: emitted once the first `after` assignments are; matrix = lower triangle, row-major."""

    after: int
    unknowns: tuple[sp.Symbol, ...]
    n: int
    k: int
    matrix: tuple[sp.Expr, ...]  # A[i, j] for j <= i
    rhs: tuple[sp.Expr, ...]  # R row-major


@dataclass(frozen=True)
class Lowered:
    spec: FunctionSpec
    assignments: tuple[tuple[sp.Symbol, sp.Expr], ...]
    outputs: tuple[sp.Expr, ...]  # row-major flattening of spec.out
    checks: tuple[sp.Expr, ...]
    ops: int  # sympy count_ops after CSE (plus the flops of the solves)
    solves: tuple[LoweredSolve, ...] = ()

    def used_symbols(self) -> set[sp.Symbol]:
        used: set[sp.Symbol] = set()
        for e in (*[a[1] for a in self.assignments], *self.outputs, *self.checks,
                  *[x for s in self.solves for x in (*s.matrix, *s.rhs)]):
            used |= free_symbols(e)
        return used

    def steps(self):
        """The assignments in order, with ("solve", LoweredSolve) where each solve goes."""
        pending = list(self.solves)
        for i, a in enumerate(self.assignments):
            while pending and pending[0].after == i:
                yield "solve", pending.pop(0)
            yield "let", a
        for s in pending:
            yield "solve", s


def by_name(lowered: list[Lowered], name: str) -> Lowered:
    return next(low for low in lowered if low.spec.name == name)


def check_names(spec: FunctionSpec) -> None:
    """Refuse argument symbols that generated code uses itself, and an output named like an input."""
    for arg in spec.args:
        for s in arg.symbols:
            if s.name in RESERVED or s.name.startswith(TEMP_PREFIX):
                raise UnsupportedExpression(f"function {spec.name}: symbol name {s.name!r} is reserved; rename it")
    if spec.out_name in [a.name for a in spec.args] + ["p"]:
        raise UnsupportedExpression(f"function {spec.name}: output name {spec.out_name!r} repeats an input name")


def lower(spec: FunctionSpec) -> Lowered:
    check_names(spec)
    if spec.template is not None:  # emitted by each backend's template, not from expressions
        return Lowered(spec, (), (), (), 0)
    outs = list(spec.out)  # Matrix iteration is row-major
    exprs = outs + [c.expr for c in spec.checks]
    nout = len(exprs)
    for sv in spec.solves:
        n = sv.matrix.shape[0]
        exprs += [sv.matrix[i, j] for i in range(n) for j in range(i + 1)] + list(sv.rhs)
    defs = needed_definitions(spec.program, exprs)
    repl, red = sp.cse([e for _, e in defs] + exprs, symbols=sp.numbered_symbols(TEMP_PREFIX), optimizations=None,
                       order="canonical")
    if defs:  # the program's definitions become assignments, after what they use
        repl, red = straight_line(list(repl) + [(s, e) for (s, _), e in zip(defs, red)]), red[len(defs):]
    ops = sum(sp.count_ops(e) for _, e in repl) + sum(sp.count_ops(e) for e in red)
    if not spec.solves:
        return Lowered(spec, tuple(repl), tuple(red[: len(outs)]), tuple(red[len(outs):]), int(ops))
    repl, solves = _schedule(spec, repl, red[nout:])
    ops += sum(solve_ops(s.n, s.k) for s in solves)
    return Lowered(spec, repl, tuple(red[: len(outs)]), tuple(red[len(outs):nout]), int(ops), solves)


def needed_definitions(program, exprs) -> list[tuple[sp.Symbol, sp.Expr]]:
    """The definitions of a straight-line program that the expressions use, directly or not, in program order."""
    if not program:
        return []
    seen = used_definitions(dict(program), exprs)
    return [(s, e) for s, e in program if s in seen]


def topological(roots, deps) -> list:
    """The nodes reachable from roots, each after those deps(node) lists (depth first, in the given orders)."""
    done: set = set()
    out = []
    for root in roots:
        stack = [(root, False)]
        while stack:
            n, ready = stack.pop()
            if n in done:
                continue
            if ready:
                done.add(n)
                out.append(n)
                continue
            stack.append((n, True))
            stack += [(d, False) for d in reversed(deps(n)) if d not in done]
    return out


def straight_line(assignments) -> tuple[tuple[sp.Symbol, sp.Expr], ...]:
    """The assignments ordered so that each follows those it uses (depth first, in the given order)."""
    defs = dict(assignments)
    order = topological([s for s, _ in assignments],
                        lambda s: [t for t in sorted(free_symbols(defs[s]), key=lambda x: x.name) if t in defs])
    return tuple((s, defs[s]) for s in order)


def _schedule(spec: FunctionSpec, repl, solve_exprs):
    """Order the CSE assignments by the last solve they need: level k = needs the unknowns of solve k."""
    level: dict[sp.Symbol, int] = {}
    for k, sv in enumerate(spec.solves, 1):
        level.update({u: k for u in sv.unknowns})

    def lev(e):
        return max([level.get(s, 0) for s in free_symbols(e)], default=0)

    for sym, e in repl:
        level[sym] = lev(e)
    ordered = sorted(repl, key=lambda a: level[a[0]])  # stable: dependencies keep their order
    solves = [LoweredSolve(sum(1 for a in ordered if level[a[0]] < k), unknowns, n, m, mat, rhs)
              for k, unknowns, n, m, mat, rhs in split_solves(spec, solve_exprs, lev)]
    return tuple(ordered), tuple(solves)


def split_solves(spec: FunctionSpec, solve_exprs, lev) -> list[tuple]:
    """(k, unknowns, n, m, lower triangle, rhs) of each solve of spec from its CSE'd expressions, in order;
    lev(e): the last solve an expression needs (a solve may need only earlier ones)."""
    out, pos = [], 0
    for k, sv in enumerate(spec.solves, 1):
        n, m = sv.matrix.shape[0], sv.rhs.shape[1]
        size = n * (n + 1) // 2
        mat, rhs = tuple(solve_exprs[pos: pos + size]), tuple(solve_exprs[pos + size: pos + size + n * m])
        pos += size + n * m
        if any(lev(e) >= k for e in (*mat, *rhs)):
            raise UnsupportedExpression(f"function {spec.name}: solve {k} depends on its own or later unknowns")
        out.append((k, tuple(sv.unknowns), n, m, mat, rhs))
    return out


class Printer:
    """Prints a sympy expression for one backend. `functions` maps sympy function classes to names."""

    functions: dict[type, str] = {}
    power: str = "pow({b}, {e})"
    sqrt: str = "sqrt({b})"
    # the unit step, 1/2 at 0: d Max(x, y)/dx = Heaviside(x - y) (symbolic.models.base.derivative)
    heaviside: str = "hvs({x})"

    def number(self, value: sp.Number) -> str:
        if isinstance(value, sp.Integer):
            return f"{int(value)}.0"
        if isinstance(value, sp.Rational):
            return f"({int(value.p)}.0/{int(value.q)}.0)"
        if isinstance(value, sp.Float):
            return repr(float(value))
        if value is sp.pi:
            return repr(float(sp.pi))
        raise UnsupportedExpression(f"unsupported number {value!r}")

    def __call__(self, e: sp.Expr) -> str:
        return self.print(e)

    def print(self, e: sp.Expr) -> str:
        if isinstance(e, sp.Symbol):
            return e.name
        if e.is_Number or e is sp.pi:
            s = self.number(e)
            return f"({s})" if s.startswith("-") else s
        if isinstance(e, sp.Add):
            parts = []
            for i, t in enumerate(e.args):
                c, _ = t.as_coeff_Mul()
                if c.is_Number and c < 0:
                    parts.append((" - " if i else "-") + self.print(-t))
                else:
                    parts.append((" + " if i else "") + self.print(t))
            return "".join(parts)
        if isinstance(e, sp.Mul):
            return self.mul(e)
        if isinstance(e, sp.Pow):
            return self.pow(e)
        if isinstance(e, sp.Heaviside):
            if len(e.args) > 1 and e.args[1] != sp.S.Half:
                raise UnsupportedExpression(f"{e}: only Heaviside(x) with the value 1/2 at 0 has a translation")
            return self.heaviside.format(x=self.print(e.args[0]))
        if isinstance(e, sp.Piecewise):
            return self.piecewise(e)
        if isinstance(e, LOGIC):
            return self.logic(e)
        fn = self.functions.get(type(e))
        if fn is not None and isinstance(e, (sp.Max, sp.Min)) and len(e.args) > 2:  # binary fmax / fmin, nested
            text = self.print(e.args[0])
            for a in e.args[1:]:
                text = f"{fn}({text}, {self.print(a)})"
            return text
        if fn is not None:
            return f"{fn}({', '.join(self.print(a) for a in e.args)})"
        raise UnsupportedExpression(
            f"expression node {type(e).__name__} ({e}) has no translation for this backend; supported: "
            f"+, *, powers, Heaviside, {', '.join(sorted(f.__name__ for f in self.functions))}"
        )

    #: Piecewise: comparisons and connectives (And, Or: binary, nested; Not: unary) by function name, the
    #: if-else and the value where no case holds
    comparisons: dict[type, str] = {}
    connectives: dict[type, str] = {}
    if_else: str = "if_else({c}, {a}, {b})"
    nan: str = "nan"

    def piecewise(self, e: sp.Piecewise) -> str:
        """Nested if_else, the last case (cond True) innermost; NaN where no case holds."""
        text = self.nan
        for expr, cond in reversed(e.args):
            text = self.print(expr) if cond == sp.true else self.if_else.format(
                c=self.print(cond), a=self.print(expr), b=text)
        return text

    def logic(self, e) -> str:
        if isinstance(e, sp.logic.boolalg.BooleanAtom):
            return "1.0" if e == sp.true else "0.0"
        if type(e) in self.comparisons:
            return f"{self.comparisons[type(e)]}({self.print(e.lhs)}, {self.print(e.rhs)})"
        fn = self.connectives[type(e)]
        text = self.print(e.args[0])
        if isinstance(e, sp.Not):
            return f"{fn}({text})"
        for a in e.args[1:]:
            text = f"{fn}({text}, {self.print(a)})"
        return text

    def factor(self, e: sp.Expr) -> str:
        s = self.print(e)
        return f"({s})" if isinstance(e, sp.Add) else s

    def mul(self, e: sp.Mul) -> str:
        c, rest = e.as_coeff_Mul()
        sign = ""
        if c.is_Number and c < 0:
            sign, c = "-", -c
        num, den = [], []
        if c != 1:
            num.append(self.number(c))
        for f in sp.Mul.make_args(rest):
            if isinstance(f, sp.Pow) and f.exp.is_Number and f.exp < 0:
                den.append(sp.Pow(f.base, -f.exp))
            else:
                num.append(self.factor(f))
        top = "*".join(num) if num else "1.0"
        if not den:
            return sign + top
        bottom = self.factor(den[0]) if len(den) == 1 else "(" + "*".join(self.factor(d) for d in den) + ")"
        return f"{sign}{top}/{bottom}"

    def pow(self, e: sp.Pow) -> str:
        b, x = e.base, e.exp
        if x == sp.Rational(1, 2):
            return self.sqrt.format(b=self.print(b))
        if x.is_Integer and x < 0:
            return f"1.0/({self.print(sp.Pow(b, -x))})"
        if x.is_Integer and 2 <= x <= 4 and isinstance(b, sp.Symbol):
            return "(" + "*".join([b.name] * int(x)) + ")"
        if x == sp.Rational(-1, 2):
            return f"1.0/{self.sqrt.format(b=self.print(b))}"
        return self.power.format(b=self.print(b), e=self.print(x))


MAX_INT_POWER = 8


def lowered_power(x) -> tuple[int, int, bool] | None:
    """(whole, half, negative) with |x| = whole + half/2 where x^k is emitted as multiplications and one sqrt
    instead of pow(): rational x with 2x integer, |x| <= MAX_INT_POWER, other than 0, +-1 and 1/2."""
    k = 2 * x
    if not (x.is_Rational and k.is_Integer and abs(x) <= MAX_INT_POWER and x not in (0, 1, -1, sp.S.Half)):
        return None
    whole, half = divmod(int(abs(k)), 2)
    return whole, half, bool(x < 0)


#: The nodes of a Piecewise condition: comparisons, And, Or, Not, True and False.
LOGIC = (sp.core.relational.Relational, sp.And, sp.Or, sp.Not, sp.logic.boolalg.BooleanAtom)


class CPrinter(C99CodePrinter):
    """sympy's C99 printer with three differences: integer powers up to MAX_INT_POWER and half-integer
    powers use multiplications and sqrt (helpers in C_HELPERS) instead of pow() (exact for integers, within
    an ulp or two for halves); sign and Heaviside call the NaN-preserving helpers sgn and hvs; numbers print
    as double literals (pi too: M_PI is not C99), and any node without a translation raises."""

    def __init__(self, names: dict | None = None):
        super().__init__({"strict": True})
        self.math_macros = {}  # M_PI, M_PI_4, M_SQRT2 ... are POSIX, not C99: print the numbers
        self.names = names or {}  # symbol -> C text (a workspace field, a parameter's p[i])

    def _print_Symbol(self, e) -> str:
        return self.names.get(e) or super()._print_Symbol(e)

    def __call__(self, e: sp.Expr) -> str:
        return self.doprint(e)

    def _print_Pow(self, e: sp.Pow) -> str:
        low = lowered_power(e.exp)
        if low is None:
            return super()._print_Pow(e)
        (whole, half, neg), b = low, e.base
        parts = []
        if whole:
            parts.append("*".join([self._print(b)] * whole) if isinstance(b, sp.Symbol) and whole <= 4
                         else f"p{whole}({self._print(b)})" if whole > 1 else self.parenthesize(b, PRECEDENCE["Mul"]))
        if half:
            parts.append(f"sqrt({self._print(b)})")
        text = parts[0] if len(parts) == 1 and "*" not in parts[0] else "(" + "*".join(parts) + ")"
        return f"1.0/{text}" if neg else text

    def _print_Integer(self, e) -> str:
        return f"{int(e)}.0"

    def _print_Rational(self, e) -> str:
        return f"{int(e.p)}.0/{int(e.q)}.0"

    def _print_Float(self, e) -> str:
        return repr(float(e))

    def _print_Pi(self, e) -> str:
        return repr(float(sp.pi))

    def _print_sign(self, e) -> str:
        return f"sgn({self._print(e.args[0])})"

    def _print_Heaviside(self, e) -> str:
        # the unit step, 1/2 at 0: d Max(x, y)/dx = Heaviside(x - y) (symbolic.models.base.derivative)
        if len(e.args) > 1 and e.args[1] != sp.S.Half:
            raise UnsupportedExpression(f"{e}: only Heaviside(x) with the value 1/2 at 0 has a translation")
        return f"hvs({self._print(e.args[0])})"

    def _print_Piecewise(self, e) -> str:
        """(c1 ? e1 : (c2 ? e2 : e3)) on one line; NAN where no case holds."""
        text = "NAN"
        for expr, cond in reversed(e.args):
            text = self._print(expr) if cond == sp.true else \
                f"({self._print(cond)} ? {self._print(expr)} : {text})"
        return text

    def _print_BooleanTrue(self, e) -> str:
        return "1"

    def _print_BooleanFalse(self, e) -> str:
        return "0"

    def _print_not_supported(self, e):
        raise UnsupportedExpression(
            f"expression node {type(e).__name__} ({e}) has no translation for the C backend; supported: "
            f"+, *, powers, {', '.join(sorted(f.__name__ for f in C_FUNCTIONS))}"
        )

    def _print(self, e, **kwargs) -> str:
        # a whitelist: sympy's C99 printer knows more functions (floor, gamma, ...) than the other backends
        if not (isinstance(e, (sp.Symbol, sp.Number, sp.Add, sp.Mul, sp.Pow, *LOGIC)) or e is sp.pi
                or type(e) in C_FUNCTIONS):
            self._print_not_supported(e)
        return super()._print(e, **kwargs)


# the functions the C backend translates: those a model may use (sympy's C99 names; Abs, Max, Min print as
# fabs, fmax, fmin; sign and Heaviside as the helpers below)
C_FUNCTIONS = FUNCTIONS


C_HELPERS = "\n".join(
    [f"static inline double p{n}(double x) {{ return {'*'.join(['x'] * n)}; }}"
     for n in range(2, MAX_INT_POWER + 1)]
    # sign and unit step; both return a NaN argument unchanged, so that it reaches the finiteness check
    + ["static inline double sgn(double x) { return x > 0.0 ? 1.0 : (x < 0.0 ? -1.0 : x); }",
       "static inline double hvs(double x) { return x > 0.0 ? 1.0 : (x < 0.0 ? 0.0 : (x == 0.0 ? 0.5 : x)); }"]
)


class CasadiPrinter(Printer):
    functions = {
        sp.sin: "ca.sin", sp.cos: "ca.cos", sp.tan: "ca.tan", sp.asin: "ca.asin", sp.acos: "ca.acos",
        sp.atan: "ca.atan", sp.atan2: "ca.atan2", sp.exp: "ca.exp", sp.log: "ca.log", sp.sinh: "ca.sinh",
        sp.cosh: "ca.cosh", sp.tanh: "ca.tanh", sp.Abs: "ca.fabs", sp.Max: "ca.fmax", sp.Min: "ca.fmin",
        sp.sign: "ca.sign",
    }
    power = "({b})**({e})"
    sqrt = "ca.sqrt({b})"
    heaviside = "ca.heaviside({x})"
    comparisons = {sp.StrictLessThan: "ca.lt", sp.LessThan: "ca.le", sp.StrictGreaterThan: "ca.gt",
                   sp.GreaterThan: "ca.ge", sp.Equality: "ca.eq", sp.Unequality: "ca.ne"}
    connectives = {sp.And: "ca.logic_and", sp.Or: "ca.logic_or", sp.Not: "ca.logic_not"}
    if_else = "ca.if_else({c}, {a}, {b})"  # casadi evaluates both cases; the one not taken counts as 0
    nan = "float('nan')"

    def pow(self, e: sp.Pow) -> str:
        """The C lowering (lowered_power): multiplications and ca.sqrt, so that CasADi's own code generator
        emits no pow() for them either (x**k on SX is a CONSTPOW node, printed as pow())."""
        low = lowered_power(e.exp)
        if low is None:
            return super().pow(e)
        (whole, half, neg), b = low, e.base
        parts = []
        if whole:
            parts.append("*".join([b.name] * whole) if isinstance(b, sp.Symbol) and whole <= 4
                         else f"_p{whole}({self.print(b)})" if whole > 1 else self.factor(b))
        if half:
            parts.append(self.sqrt.format(b=self.print(b)))
        text = parts[0] if len(parts) == 1 and "*" not in parts[0] else "(" + "*".join(parts) + ")"
        return f"1.0/{text}" if neg else text


# x**n as multiplications of one node, the casadi counterparts of C_HELPERS
CASADI_HELPERS = "\n\n\n".join(
    f"def _p{n}(x):\n    return {'*'.join(['x'] * n)}" for n in range(2, MAX_INT_POWER + 1)
)
