"""The symbolic model object shared by the three typologies (thesis ch. 3).

A model is x' = f(x) + G(x) u + e tau_ext with plain sympy Symbols for the state, the inputs and the
parameters. Builders in saft.py, antagonistic.py and serial.py fill it from a flexibility torque or a
potential energy; everything downstream (symbolic.derive, the backends) only sees this object.
"""

from __future__ import annotations

import functools
import keyword
import re
from dataclasses import dataclass, field
from typing import Mapping

import sympy as sp
from sympy.core.basic import Basic
from sympy.core.function import AppliedUndef, ArgumentIndexError, Function

#: Symbols users write their transmissions in: the deflection phi = q - theta and, for a serial VSA,
#: the set-point variable theta_c; TAU is the torque in an inverse law phi = tau_e^-1(TAU).
PHI = sp.Symbol("phi")
THETA_C = sp.Symbol("theta_c")
TAU_EXT = sp.Symbol("tau_ext")
TAU = sp.Symbol("tau_star")

TAGS = {"T": "thesis value", "D": "derived", "A": "assumed", "U": "user"}


class ModelDefinitionError(ValueError):
    """A model description that cannot be turned into a valid model."""


#: Names the generated package defines itself (symbolic.pipeline.package_files: its index binds MODELS and
#: load; _support.py and the _build cache sit beside the model directories).
PACKAGE_NAMES = frozenset({"MODELS", "load"})


def check_model_name(name) -> None:
    """A model name becomes a directory, a Python module (`import pkg.<name>`) and a C prefix: it must be an
    ASCII identifier, not a Python keyword, not private, and not a name the generated package defines."""
    rule = None
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
        ascii_only = isinstance(name, str) and name.isidentifier()
        rule = ("must be ASCII: letters, digits and underscores, for the C backend" if ascii_only else
                "is not an identifier: use letters, digits and underscores, not starting with a digit")
    elif keyword.iskeyword(name) or keyword.issoftkeyword(name):
        rule = "is a Python keyword: the package could not import it"
    elif name.startswith("_"):
        rule = "starts with an underscore: names of that form are the generated package's own (_support, _build)"
    elif name in PACKAGE_NAMES:
        rule = f"would shadow the generated package's own {name!r} ({', '.join(sorted(PACKAGE_NAMES))})"
    if rule:
        raise ModelDefinitionError(f"model {name!r}: the name {rule}; e.g. 'my_saft'")


#: Names that mean something in the body of a generated function, C or Python, besides its bound variables: the
#: argument arrays every model's functions take, the helpers and libm functions the printers call, math.h macros,
#: the casadi module, C and Python keywords. A parameter of such a name would not compile, or would be another
#: variable there. (An array name of one function only, as an arm's `a`, is refused where it is bound:
#: symbolic.backends.lowering.bindings.)
GENERATED_NAMES = frozenset({
    "x", "u", "v", "w", "p", "out", "x0", "u0", "ref", "gains", "guess", "obs", "pd", "step", "ca",
    "sgn", "hvs", "sin", "cos", "tan", "asin", "acos", "atan", "atan2", "exp", "log", "sinh", "cosh",
    "tanh", "sqrt", "pow", "fabs", "fmax", "fmin", "isfinite", "isnan", "isinf", "NAN", "INFINITY", "HUGE_VAL",
    "M_E", "M_PI", "M_PI_2", "M_PI_4", "M_1_PI", "M_2_PI", "M_2_SQRTPI", "M_SQRT2", "M_SQRT1_2", "M_LN2", "M_LN10",
    "M_LOG2E", "M_LOG10E",
    "auto", "break", "case", "char", "const", "continue", "default", "do", "double", "else", "enum", "extern",
    "float", "for", "goto", "if", "inline", "int", "long", "register", "restrict", "return", "short", "signed",
    "sizeof", "static", "struct", "switch", "typedef", "union", "unsigned", "void", "volatile", "while",
    *keyword.kwlist,
})
#: ... and the families it numbers: CSE temporaries w_k, integer powers p2.. (C) and _p2.. (casadi), an arm's
#: solve functions spd_factor_N and spd_substitute_NxK (C); a leading underscore is the generated module's own.
#: (An arm's solve blocks S_k R_k X_k pivot_k: lowering.bindings.)
GENERATED_PATTERN = re.compile(r"w_\d+|p\d+|spd_(factor|substitute)_\w+|_.*")


def check_name(model: str, what: str, name: str) -> None:
    """A parameter, state or input name becomes a variable of the generated C and Python: an ASCII identifier
    (letters, digits, underscores, a letter first) that the generated code does not use itself."""
    rule = None
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", name):
        rule = ("must be an ASCII identifier (letters, digits and underscores, a letter first) for the C and "
                "casadi backends")
    elif name in GENERATED_NAMES or GENERATED_PATTERN.fullmatch(name):
        rule = ("is a keyword of C or Python, or a name the generated code uses itself (its arrays and locals, "
                "a libm or helper function)")
    if rule:
        raise ModelDefinitionError(f"model {model!r}: the {what} name {name!r} {rule}; rename it (e.g. "
                                   f"{(re.sub(r'[^A-Za-z0-9_]', '_', str(name)).strip('_') or 'c') + '_1'!r})")


def check_names(model: "Model") -> None:
    """Every parameter, state and input name valid in the generated code (check_name), and distinct."""
    seen: dict[str, str] = {}
    for what, names in (("state", model.state_names()), ("input", [s.name for s in model.inputs]),
                        ("parameter", [p.name for p in model.params])):
        for name in names:
            check_name(model.name, what, name)
            if name in seen:
                raise ModelDefinitionError(f"model {model.name!r}: the {what} name {name!r} is also the name of "
                                           f"{'another' if seen[name] == what else 'a'} {seen[name]}; each names "
                                           f"one variable of the generated code: rename it")
            seen[name] = what


@dataclass(frozen=True)
class Parameter:
    """A named physical parameter, SI units, with provenance (parameters.md tags T, D, A; U = user)."""

    name: str
    value: float
    unit: str = ""
    tag: str = "U"
    note: str = ""

    def __post_init__(self) -> None:
        if self.tag not in TAGS:
            raise ModelDefinitionError(
                f"parameter {self.name!r}: provenance tag {self.tag!r} is not one of {sorted(TAGS)}"
            )


@dataclass
class Model:
    """A 1-dof compliant joint, fully symbolic. Conventions (fixed, public): phi_i = q - theta_i."""

    name: str
    typology: str  # "saft" | "antagonistic" | "serial"
    description: str
    state: tuple[sp.Symbol, ...]
    inputs: tuple[sp.Symbol, ...]
    params: tuple[Parameter, ...]
    f: sp.Matrix  # drift, u = 0 and tau_ext = 0, shape (n, 1)
    G: sp.Matrix  # input matrix, shape (n, m)
    e_ext: sp.Matrix  # direction of the link-side external torque, shape (n, 1)
    outputs: tuple[tuple[str, sp.Expr], ...]  # (q,) or (q, sigma)
    stiffness: sp.Expr  # device stiffness sigma(x) (3.4), (3.10), (3.14)
    flexibility: tuple[tuple[str, sp.Expr], ...]  # tau_e per transmission; psi_e for serial
    kinetic: sp.Expr
    potential: sp.Expr | None  # elastic + gravity; None if the elastic potential is unknown
    nominal_state: tuple[float, ...]  # a regular state: A(x) must be invertible there
    domain: Mapping[str, tuple[float, float]]  # sampling box over q, deflections, theta_c, velocities
    # deflection name -> motor state (1-dof, link q) or (motor state, link state) (arms)
    deflections: Mapping[str, str | tuple[str, str]] = field(default_factory=dict)
    # motor state -> (inertia, damping) parameter names: what the motor-side residuals need (8.2, 9.1)
    motors: Mapping[str, tuple[str, str]] = field(default_factory=dict)
    # Mechanical range: (description, margin(x)) with margin > 0 inside, e.g. a VSA-II four-bar stop.
    limits: tuple[tuple[str, sp.Expr], ...] = ()
    gravity: sp.Expr = sp.S.Zero  # g(q); the gravity-free twin has f0 = f + e_ext g(q) (ch. 7)
    # SAFT only: phi = tau_e^-1(TAU) in closed form, for the gravity-free state (7.11, 7.21-7.22)
    inverse_deflection: sp.Expr | None = None

    def __post_init__(self) -> None:
        check_model_name(self.name)
        check_names(self)

    @property
    def param_symbols(self) -> tuple[sp.Symbol, ...]:
        return tuple(sp.Symbol(p.name) for p in self.params)

    @property
    def nominal(self) -> dict[sp.Symbol, float]:
        return {sp.Symbol(p.name): p.value for p in self.params}

    def dynamics(self) -> sp.Matrix:
        """x' = f(x) + G(x) u + e tau_ext."""
        return self.f + self.G * sp.Matrix(self.inputs) + self.e_ext * TAU_EXT

    def state_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.state)


def make_params(model: str, params: Mapping[str, Parameter | float] | tuple | list) -> tuple[Parameter, ...]:
    """Accept a sequence of Parameter or a mapping name -> Parameter | float (floats become user params).
    Every builder calls this first, so the model name is checked before anything else."""
    check_model_name(model)
    if isinstance(params, Mapping):
        items = [
            v if isinstance(v, Parameter) else Parameter(k, float(v), tag="U") for k, v in params.items()
        ]
    else:
        items = list(params)
    out: dict[str, Parameter] = {}
    for p in items:
        if not isinstance(p, Parameter):
            raise ModelDefinitionError(f"model {model!r}: parameters must be Parameter objects, got {p!r}")
        if p.name in out:
            raise ModelDefinitionError(f"model {model!r}: parameter {p.name!r} given twice")
        check_name(model, "parameter", p.name)
        out[p.name] = p
    return tuple(out.values())


def require_params(model: str, params: tuple[Parameter, ...], names: tuple[str, ...], typology: str) -> None:
    have = {p.name for p in params}
    missing = [n for n in names if n not in have]
    if missing:
        raise ModelDefinitionError(
            f"model {model!r}: a {typology} model needs the parameters {', '.join(names)}; missing "
            f"{', '.join(missing)}. Add them to params (SI units), e.g. params={{'{missing[0]}': 0.1, ...}}."
        )


#: The functions a model expression may use: those both backends print (symbolic.backends.lowering),
#: Heaviside included (it appears in the derivatives of Max and Min), and Piecewise (its conditions built of
#: comparisons, And, Or and Not).
FUNCTIONS = (sp.sin, sp.cos, sp.tan, sp.asin, sp.acos, sp.atan, sp.atan2, sp.exp, sp.log, sp.sinh, sp.cosh,
             sp.tanh, sp.Abs, sp.Max, sp.Min, sp.sign, sp.Heaviside, sp.Piecewise)


def check_functions(model: str, what: str, expr: sp.Expr) -> None:
    """Refuse, up front, a function the backends cannot translate (or sympy cannot differentiate)."""
    bad = sorted({type(f).__name__ for f in expr.atoms(sp.Function) if not isinstance(f, FUNCTIONS)}
                 | {type(e).__name__ for e in expr.atoms(sp.Derivative, sp.Integral)})
    if bad:
        raise ModelDefinitionError(
            f"model {model!r}: {what} uses {', '.join(bad)}, which the generated code cannot evaluate; use +, *, "
            f"powers and {', '.join(f.__name__ for f in FUNCTIONS)}. Write asinh(x) as log(x + sqrt(x**2 + 1)) "
            f"(acosh, atanh likewise with log)"
        )
    for pw in expr.atoms(sp.Piecewise):
        if pw.args[-1].cond != sp.true:
            raise ModelDefinitionError(
                f"model {model!r}: {what} has a Piecewise without a last (expression, True) case, so it is "
                f"undefined where no condition holds: {pw}; end it with (expression, True)"
            )


def check_free_symbols(model: str, what: str, expr: sp.Expr, allowed: set[sp.Symbol]) -> None:
    """The symbols of a user expression are parameters or allowed variables, its functions printable."""
    check_functions(model, what, expr)
    names = {s.name for s in allowed}
    assumed = sorted(s.name for s in expr.free_symbols if s not in allowed and s.name in names)
    if assumed:  # sp.Symbol("K", positive=True) is another symbol than the parameter K
        raise ModelDefinitionError(
            f"model {model!r}: {what} uses {', '.join(assumed)} declared with assumptions (e.g. positive=True), "
            f"which makes them other symbols than the parameters of that name; declare them plainly, as "
            f"sp.Symbol({assumed[0]!r}) (the parameters' ranges come from their units)"
        )
    unknown = sorted((s.name for s in expr.free_symbols if s not in allowed))
    if unknown:
        raise ModelDefinitionError(
            f"model {model!r}: {what} uses symbols {', '.join(unknown)} that are neither parameters nor "
            f"allowed variables ({', '.join(sorted(s.name for s in allowed))}); declare them in params "
            f"or write the expression in phi = q - theta (symbolic.models.PHI)"
        )


#: Functions that are differentiable only almost everywhere (README: allowed in user expressions).
NONSMOOTH = (sp.Abs, sp.sign, sp.Max, sp.Min, sp.Heaviside, sp.Piecewise)


def _real_symbols(expr, *extra: sp.Symbol) -> dict[sp.Symbol, sp.Dummy]:
    """A real Dummy for each free symbol of expr (and each of extra); xreplace back with the inverse."""
    return {s: sp.Dummy(s.name, real=True) for s in sorted(expr.free_symbols | set(extra), key=lambda s: s.name)}


#: What sympy writes for functions of symbols without assumptions that are complex (Abs(exp(z)) = exp(re(z))).
COMPLEX_PARTS = (sp.re, sp.im, sp.arg, sp.conjugate)


def real_form(expr):
    """expr written for real symbols, where sympy wrote complex parts (COMPLEX_PARTS) of plain symbols.

    Every quantity of a model is real, but its Symbols carry no assumptions, so sympy evaluates some
    functions of them as complex ones: Abs(x exp(y)) = Abs(x) exp(re(y)). Rebuilt with real symbols,
    re(y) = y, im(y) = 0, conjugate(y) = y; then written back in the plain symbols. An expression without
    complex parts is returned unchanged (valid for the reals as it is)."""
    if not expr.has(*COMPLEX_PARTS):
        return expr
    real = _real_symbols(expr)
    return expr.xreplace(real).xreplace({v: k for k, v in real.items()})


def min_of(exprs):
    """The min of the expressions, unevaluated: sympy's pairwise comparison of large arguments (a VSA arm's
    margins) takes seconds and proves nothing (the arguments are sorted all the same)."""
    return _unevaluated(sp.Min, list(exprs))


def max_of(exprs):
    """The max of the expressions, unevaluated (min_of)."""
    return _unevaluated(sp.Max, list(exprs))


def _unevaluated(f, exprs: list):
    return exprs[0] if len(exprs) == 1 else f(*exprs, evaluate=False)


def real_abs(expr):
    """|expr| of a real expression, unevaluated: sympy's evaluation of Abs asks the sign of every factor, seconds
    for a VSA arm's margins, and writes |exp(z)| as exp(re(z)) for plain symbols (real_form undoes that)."""
    return real_form(sp.Abs(expr, evaluate=False))


def _almost_everywhere(expr):
    """sign(x)**k -> 1 (k even) or sign(x) (k odd), Heaviside(x)**k -> Heaviside(x): equal except at x = 0,
    where the replacement is the continuous extension of a smooth function of |x| (the stiffness of
    K (exp(a |phi|) - 1 - a |phi|) is K a^2 exp(a |phi|), K a^2 at phi = 0, not K a^2 sign(phi)^2 = 0)."""
    def fold(e):
        base, k = e.args
        if isinstance(base, sp.Heaviside):
            return base
        return sp.S.One if k % 2 == 0 else base

    return expr.replace(lambda e: e.is_Pow and isinstance(e.args[0], (sp.sign, sp.Heaviside)) and e.args[1].is_Integer
                        and e.args[1] > 0, fold)


@functools.lru_cache(maxsize=1 << 16)
def free_symbols(expr: sp.Basic) -> frozenset:
    """expr.free_symbols, remembered: sympy walks the whole tree at every call, and the program, lowering and
    block code ask it of the same definitions many times."""
    return frozenset(expr.free_symbols)


def used_definitions(defs: Mapping, exprs) -> set:
    """The symbols of the definitions defs (symbol -> expression) that the expressions use, directly or through
    other definitions: the closure both a straight-line program (spatial.program) and the lowering need."""
    seen: set = set()
    stack = [t for e in exprs for t in free_symbols(sp.sympify(e)) if t in defs]
    while stack:
        t = stack.pop()
        if t not in seen:
            seen.add(t)
            stack += [u for u in free_symbols(defs[t]) if u in defs and u not in seen]
    return seen


_FUNCTION_CHAIN_RULE = Function._eval_derivative  # the default rules _diff applies itself
_BASIC_N_TIMES = Basic._eval_derivative_n_times


def _diff(expr: sp.Expr, wrt: tuple) -> sp.Expr:
    """sp.diff(expr, *wrt), the same expression, faster for one variable: sympy's own rules for Add, Mul (Leibniz),
    Pow with a constant exponent and the functions that use Function's chain rule, applied node by node (each
    once) without sp.diff's per-node bookkeeping (free symbols, an is_zero query and a walk for unevaluated
    Derivatives at every level: half of its time). Any other node goes to sp.diff itself."""
    if len(wrt) != 1:
        return sp.diff(expr, *wrt)
    s = wrt[0]
    memo: dict = {}

    def d(e):
        r = memo.get(e)
        if r is not None:
            return r
        if e.is_Symbol:
            r = sp.S.One if e == s else sp.S.Zero
        elif e.is_Number:
            r = sp.S.Zero
        elif e.is_Add:
            r = sp.Add(*[d(a) for a in e.args])
        elif e.is_Mul:
            args = e.args
            terms = []
            for i, a in enumerate(args):
                da = d(a)
                if da != 0:
                    terms.append(sp.Mul(*args[:i], da, *args[i + 1:]))
            r = sp.Add(*terms)
        elif e.is_Pow and d(e.exp) == 0:  # Pow._eval_derivative with dexp = 0: self * (dbase * exp / base)
            db = d(e.base)
            r = sp.S.Zero if db == 0 else e * (db * e.exp / e.base)
        elif e.is_Function and type(e)._eval_derivative is _FUNCTION_CHAIN_RULE \
                and type(e)._eval_derivative_n_times is _BASIC_N_TIMES and not isinstance(e, AppliedUndef):
            terms = []
            for i, a in enumerate(e.args, 1):
                da = d(a)
                if da.is_zero:
                    continue
                try:
                    df = e.fdiff(i)
                except ArgumentIndexError:
                    df = sp.Function.fdiff(e, i)
                terms.append(df * da)
            r = sp.Add(*terms)
        else:
            r = e.diff(s)
        memo[e] = r
        return r

    return d(expr)


def derivative(expr, *wrt: sp.Symbol):
    """d expr / d wrt (repeated symbols: higher derivatives) for real expressions of real variables.

    The model symbols carry no assumptions, so sympy differentiates Abs and sign as complex functions
    (re, im, unevaluated Derivatives). Where they occur, the variables are made real for the
    differentiation: d|x|/dx = sign(x), d Max(x, y)/dx = Heaviside(x - y), a Piecewise case by case, the
    DiracDelta of d sign(x)/dx and d Heaviside(x)/dx is dropped (zero almost everywhere) and powers of sign
    and Heaviside are folded (_almost_everywhere).
    """
    expr = sp.sympify(expr)
    if not expr.has(*NONSMOOTH):
        return _diff(expr, wrt)
    real = _real_symbols(expr, *wrt)
    d = _diff(expr.xreplace(real), tuple(real[w] for w in wrt))
    d = d.replace(lambda e: isinstance(e, sp.DiracDelta), lambda e: sp.S.Zero)
    return _almost_everywhere(d).xreplace({v: k for k, v in real.items()})


def jacobian(rows, wrt) -> sp.Matrix:
    """Matrix of derivative(row_i, wrt_j)."""
    return sp.Matrix([[derivative(e, s) for s in wrt] for e in rows])


@functools.lru_cache(maxsize=256)  # an antagonistic pair of one law integrates it once (a failed try: seconds)
def antiderivative(expr: sp.Expr, var: sp.Symbol) -> sp.Expr | None:
    """int_0^var expr in closed form over the reals, or None where there is none the backends can print.

    The integral is taken with every symbol real and for generic parameters (conds="none": no Piecewise
    on a != 0 for exp(a phi)); the result may keep a Piecewise only where its conditions involve var (the
    cases of a Piecewise, Max, Min or Abs in phi), not a case split on parameters alone."""
    real = _real_symbols(expr, var)
    s = sp.Dummy("s", real=True)
    integrand = expr.xreplace(real).xreplace({real[var]: s})
    try:
        U = sp.integrate(integrand, (s, 0, real[var]), conds="none")
    except (NotImplementedError, ValueError, TypeError):  # sympy gives up in some branches of its algorithms
        return None
    if U.has(sp.Integral) or not all(isinstance(f, FUNCTIONS) for f in U.atoms(sp.Function)):
        return None  # left unintegrated, or written with functions the backends do not print (polylog, erf, re)
    for pw in U.atoms(sp.Piecewise):
        if any(real[var] not in c.free_symbols for _, c in pw.args if c != sp.true):
            return None
    return U.xreplace({v: k for k, v in real.items()})


def transmission_from(
    model: str, *, tau_e: sp.Expr | None, potential: sp.Expr | None, variables: tuple[sp.Symbol, ...]
) -> tuple[sp.Expr, sp.Expr | None]:
    """Return (tau_e, U_e) of a transmission from exactly one of a torque or a potential energy.

    tau_e = dU_e/dphi (thesis ch. 3). From a torque alone, U_e = int_0^phi tau_e is attempted so that
    the energy function exists; it is None when sympy cannot integrate.
    """
    if (tau_e is None) == (potential is None):
        raise ModelDefinitionError(
            f"model {model!r}: give exactly one of tau_e= (flexibility torque) or potential= "
            f"(elastic potential energy), as a sympy expression of phi"
        )
    phi = variables[-1]
    if potential is not None:
        potential = real_form(sp.sympify(potential))
        return derivative(potential, phi), potential
    tau_e = real_form(sp.sympify(tau_e))
    return tau_e, antiderivative(tau_e, phi)


def gravity_torque(gravity: sp.Expr | None, q: sp.Symbol) -> tuple[sp.Expr, sp.Expr]:
    """g(q) and its potential U_g = int_0^q g. Default: g(q) = m g0 d sin q, q = 0 hanging down."""
    m, g0, d = sp.symbols("m g0 d")
    g = m * g0 * d * sp.sin(q) if gravity is None else real_form(sp.sympify(gravity))
    return g, antiderivative(g, q)


LINK_PARAMS = ("M", "D_q")
GRAVITY_PARAMS = ("m", "d", "g0")


def sample_states(model: Model, rng, n: int) -> list[tuple[float, ...]]:
    """n states drawn uniformly from model.domain (deflections mapped to motor angles theta = q - phi)."""
    motor_of = dict(model.deflections)
    out = []
    for _ in range(n):
        draw = {k: rng.uniform(lo, hi) for k, (lo, hi) in model.domain.items()}
        for phi_name, motor in motor_of.items():
            motor, link = (motor, "q") if isinstance(motor, str) else motor  # arms: (motor, link) per joint
            draw[motor] = draw[link] - draw.pop(phi_name)
        out.append(tuple(float(draw[s.name]) for s in model.state))
    return out
