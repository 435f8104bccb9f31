"""Standalone C99 source and header per model: libm only, no allocation, documented argument order."""

from __future__ import annotations

from ..derive.functions import MAX_SUBSTEPS
from ..derive.gravity import NEWTON_ITERATIONS, NEWTON_TOL
from ..models.base import Model
from .lowering import C_HELPERS, CPrinter, Lowered, array_name, by_name
from .params import bounds

ABI_VERSION = 2  # 2: status -2 (non-finite input) and -3 (parameter out of range)


def _signature(model: str, low: Lowered) -> str:
    args = [f"const double *{array_name(a)}" for a in low.spec.args] + ["const double *p", "double *out"]
    return f"int {model}_{low.spec.name}({', '.join(args)})"


def _batch_signature(model: str, low: Lowered) -> str:
    args = ["long n"] + [f"const double *{array_name(a)}" for a in low.spec.args]
    args += ["const double *p", "double *out", "int *status"]
    return f"int {model}_{low.spec.name}_batch({', '.join(args)})"


def emit_header(model: Model, lowered: list[Lowered], banner: str, input_hash: str) -> str:
    name = model.name
    guard = f"{name.upper()}_GENERATED_H"
    params = ", ".join(f"{i}:{p.name}" for i, p in enumerate(model.params))
    lines = [
        banner.replace("#", "//"),
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        f"/* Model {name} ({model.typology}): {model.description}.",
        f" * State x[{len(model.state)}]: {', '.join(model.state_names())}.",
        f" * Parameters p[{len(model.params)}] (SI): {params}.",
        f" * Parameter ranges (else status -3): {_bounds_text(model)}.",
        " * Every function returns 0 on success, -1 if an output is not finite (NaN or inf), -2 if an input",
        " * or a parameter is not finite, -3 if a parameter is outside its range, and k > 0 if its k-th",
        " * validity check failed (listed per function); `out` is then not meaningful.",
        " * The *_batch variants evaluate n states in one loop: inputs are n contiguous rows, p is shared,",
        " * status[i] receives the code of row i, and the return value counts the failed rows.",
        " * No function allocates memory or keeps state; all are reentrant and thread-safe. */",
        "",
        f"#define {name.upper()}_NX {len(model.state)}",
        f"#define {name.upper()}_NU {len(model.inputs)}",
        f"#define {name.upper()}_NP {len(model.params)}",
        f"#define {name.upper()}_ABI_VERSION {ABI_VERSION}",
        "",
        "/* Hash of the generator inputs this source was produced from. */",
        f"const char *{name}_input_hash(void);",
        f"int {name}_abi_version(void);",
        "",
    ]
    for low in lowered:
        s = low.spec
        size = 1
        for k in s.shape:
            size *= k
        lines.append(f"/* {s.name}: {s.doc}.")
        for a in s.args:
            lines.append(f" *   {array_name(a)}[{len(a.symbols)}]: {a.doc}")
        lines.append(f" *   p[{len(model.params)}]: parameters, order above")
        lines.append(f" *   out[{size}]: {s.out_name} {list(s.shape) if s.shape else '(scalar)'}, {s.out_doc}")
        for k, message in enumerate(s.messages, 1):
            lines.append(f" *   returns {k} if: {message}")
        lines.append(f" *   {low.ops} operations after CSE. */")
        lines.append(_signature(name, low) + ";")
        lines.append(_batch_signature(name, low) + ";")
        lines.append("")
    if not has_tracking(lowered):
        return "\n".join(lines + [f"#endif /* {guard} */", ""])
    tracking = by_name(lowered, "fbl_tracking")
    nref, ngain = (len(a.symbols) for a in tracking.spec.args[1:])
    n, m = len(model.state), len(model.inputs)
    lines += [
        "/* rollout: n control periods of the tracking controller on the model, all in C. Period k holds",
        f" * u_k = fbl_tracking(X[k], ref + {nref} k, gains), clipped to +-umax[j] where umax[j] > 0 (bit j of",
        " * saturated[k] set), and integrates rk4(X[k], u_k, step) with tau_ext = 0 into X[k + 1].",
        f" *   x0[{n}], ref[n * {nref}], gains[{ngain}], step[2] = (h, substeps), umax[{m}], p[{len(model.params)}]",
        f" *   X[(n + 1) * {n}], U[n * {m}], saturated[n]; fail[2] = (period, 0 controller | 1 plant) on error.",
        " *   returns 0, -2 / -3 for a non-finite input / parameter out of range (fail[0] = the period of a",
        " *   non-finite ref row), or the status of the failing fbl_tracking (fail[1] = 0) or rk4 (fail[1] = 1). */",
        rollout_signature(model) + ";",
        "",
        f"#endif /* {guard} */",
        "",
    ]
    return "\n".join(lines)


def _bounds_text(model: Model) -> str:
    b = bounds(model.name, model.params)
    return ", ".join(f"{n} {op} 0" for n, op in b.items()) or "none"


def _param_check(model: Model) -> list[str]:
    """check_params(p): -2 if a parameter is not finite, -3 if one is outside its physical range."""
    index = {p.name: i for i, p in enumerate(model.params)}
    conds = [f"p[{index[n]}] {op} 0.0" for n, op in bounds(model.name, model.params).items()]
    return [
        "/* 0 if the parameters are finite and in range, else -2 (not finite) or -3 (out of range). */",
        "static int check_params(const double *p)",
        "{",
        f"    if (!all_finite({len(model.params)}, p)) return -2;",
        f"    return ({' && '.join(conds)}) ? 0 : -3;" if conds else "    return 0;",
        "}",
        "",
    ]


def _body(model: Model, low: Lowered, pr: CPrinter) -> list[str]:
    used = low.used_symbols()
    used_names = {s.name for s in used}
    lines = []
    seen = set()
    for a in low.spec.args:
        if not any(s in used for s in a.symbols):
            lines.append(f"    (void){array_name(a)};")
    if not any(p.name in used_names for p in model.params):
        lines.append("    (void)p;")
    for a in low.spec.args:
        for i, s in enumerate(a.symbols):
            if s in used and s not in seen:  # x0 shares q and dq with x: the first binding wins
                seen.add(s)
                lines.append(f"    const double {s.name} = {array_name(a)}[{i}];")
    for i, p in enumerate(model.params):
        if p.name in used_names:
            lines.append(f"    const double {p.name} = p[{i}];")
    nchecks = len(low.checks)
    for kind, item in low.steps():
        if kind == "let":
            lines.append(f"    const double {item[0].name} = {pr(item[1])};")
            continue
        k = low.solves.index(item) + 1
        n, m = item.n, item.k
        full = [pr(item.matrix[i * (i + 1) // 2 + j]) if j <= i else "0.0" for i in range(n) for j in range(n)]
        lines.append(f"    double S{k}[{n * n}] = {{{', '.join(full)}}};")
        lines.append(f"    double R{k}[{n * m}] = {{{', '.join(pr(e) for e in item.rhs)}}};")
        lines.append(f"    if (spd_solve({n}, {m}, S{k}, R{k})) return {nchecks + k};")
        for i, u in enumerate(item.unknowns):
            lines.append(f"    const double {u.name} = R{k}[{i}];")
    for k, c in enumerate(low.checks, 1):
        lines.append(f"    if (!({pr(c)} > 0.0)) return {k};")
    for i, e in enumerate(low.outputs):
        lines.append(f"    out[{i}] = {pr(e)};")
    finite = " && ".join(f"isfinite(out[{i}])" for i in range(len(low.outputs)))
    lines.append(f"    return ({finite}) ? 0 : -1;")
    return lines


def _rk4_body(model: Model, max_substeps: int, ext: str = "tau_ext_in") -> list[str]:
    """Classic RK4 over `substeps` steps of size h with u and tau_ext held, on dynamics_impl."""
    n = len(model.state)
    lines = [
        "    const double h = step[0], ns = step[1];",
        f"    if (!(h > 0.0 && ns >= 1.0 && ns <= {max_substeps}.0 && ns == floor(ns))) return 1;",
        f"    double xc[{n}], xs[{n}], k1[{n}], k2[{n}], k3[{n}], k4[{n}];",
        f"    for (int i = 0; i < {n}; ++i) xc[i] = x[i];",
        "    for (int s = 0; s < (int)ns; ++s) {",
        "        int st = dynamics_impl(xc, u, tau_ext_in, p, k1);",
        f"        for (int i = 0; i < {n}; ++i) xs[i] = xc[i] + 0.5 * h * k1[i];",
        "        st = st ? st : dynamics_impl(xs, u, tau_ext_in, p, k2);",
        f"        for (int i = 0; i < {n}; ++i) xs[i] = xc[i] + 0.5 * h * k2[i];",
        "        st = st ? st : dynamics_impl(xs, u, tau_ext_in, p, k3);",
        f"        for (int i = 0; i < {n}; ++i) xs[i] = xc[i] + h * k3[i];",
        "        st = st ? st : dynamics_impl(xs, u, tau_ext_in, p, k4);",
        "        if (st) return -1;",
        f"        for (int i = 0; i < {n}; ++i) xc[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);",
        "    }",
        f"    for (int i = 0; i < {n}; ++i) out[i] = xc[i];",
        "    return (" + " && ".join(f"isfinite(out[{i}])" for i in range(n)) + ") ? 0 : -1;",
    ]
    return [line.replace("tau_ext_in", ext) for line in lines]


ALL_FINITE = """/* 1 if the n values are all finite. */
static int all_finite(int n, const double *v)
{
    for (int i = 0; i < n; ++i)
        if (!isfinite(v[i])) return 0;
    return 1;
}
"""

SPD_SOLVE = """/* X = A^-1 B in place, A (n x n row-major, lower triangle read) symmetric positive definite, B (n x k):
 * Cholesky A = L L^T, then forward and back substitution per column. Returns 1 if a pivot is not > 0. */
static int spd_solve(int n, int k, double *A, double *B)
{
    for (int j = 0; j < n; ++j) {
        double s = A[j * n + j];
        for (int c = 0; c < j; ++c) s -= A[j * n + c] * A[j * n + c];
        if (!(s > 0.0)) return 1;
        const double d = sqrt(s);
        A[j * n + j] = d;
        for (int i = j + 1; i < n; ++i) {
            double t = A[i * n + j];
            for (int c = 0; c < j; ++c) t -= A[i * n + c] * A[j * n + c];
            A[i * n + j] = t / d;
        }
    }
    for (int r = 0; r < k; ++r) {
        for (int i = 0; i < n; ++i) {
            double t = B[i * k + r];
            for (int c = 0; c < i; ++c) t -= A[i * n + c] * B[c * k + r];
            B[i * k + r] = t / A[i * n + i];
        }
        for (int i = n - 1; i >= 0; --i) {
            double t = B[i * k + r];
            for (int c = i + 1; c < n; ++c) t -= A[c * n + i] * B[c * k + r];
            B[i * k + r] = t / A[i * n + i];
        }
    }
    return 0;
}
"""


def _newton_body(model: Model, lowered: list[Lowered]) -> list[str]:
    """Newton on the gravity-free position equations from `guess`, then the rates (gravity_free_rates).
    Status: 1 singular Jacobian, 2 no convergence, 2 + k the k-th check of gravity_free_rates."""
    n = len(model.state)
    m = len(by_name(lowered, "gravity_free_newton").spec.args[1].symbols)
    return [
        f"    double w[{m}], nw[{m + 1}];",
        "    int it, st, done = 0;",
        f"    for (int i = 0; i < {m}; ++i) w[i] = guess[i];",
        f"    nw[{m}] = 0.0;",
        f"    for (it = 1; it <= {NEWTON_ITERATIONS} && !done; ++it) {{",
        "        st = gravity_free_newton_impl(x, w, p, nw);",
        "        if (st) {  /* report where Newton stopped: no x0, the iteration count */",
        f"            for (int i = 0; i < {n}; ++i) out[i] = NAN;",
        f"            out[{n}] = it;",
        f"            out[{n + 1}] = NAN;",
        "            return st > 0 ? st : 2;  /* a non-finite iterate left the valid range: no convergence */",
        "        }",
        "        double scale = 1.0;",
        f"        for (int i = 0; i < {m}; ++i) {{ w[i] = nw[i]; scale = fmax(scale, fabs(w[i])); }}",
        f"        done = nw[{m}] <= {NEWTON_TOL!r} * scale;",
        "    }",
        "    st = gravity_free_rates_impl(x, w, p, out);",
        f"    out[{n}] = it - 1;",
        f"    out[{n + 1}] = nw[{m}];",
        "    if (st) return st > 0 ? 2 + st : st;",
        "    return done ? 0 : 2;",
    ]


def _cancellation_body(model: Model, lowered: list[Lowered]) -> list[str]:
    """gravity_free_state, then the law; codes: those of gravity_free_state, then K + the law's."""
    n = len(model.state)
    free = by_name(lowered, "gravity_free_state")
    m = len(model.inputs)
    k = len(free.spec.checks)
    return [
        f"    double g[{n + 2}];",
        "    int st = gravity_free_state_impl(x, guess, p, g);",
        f"    for (int i = 0; i < {n + 2}; ++i) out[{m} + i] = g[i];",
        "    if (st) return st;",
        "    st = gravity_cancellation_law_impl(x, g, u0, p, out);",
        f"    if (st) return st > 0 ? {k} + st : st;",
        "    return (" + " && ".join(f"isfinite(out[{i}])" for i in range(m)) + ") ? 0 : -1;",
    ]


def rollout_signature(model: Model) -> str:
    return (f"int {model.name}_rollout(long n, const double *x0, const double *ref, const double *gains, "
            "const double *step, const double *umax, const double *p, double *X, double *U, int *saturated, "
            "long *fail)")


def _rollout(model: Model, nref: int, ngain: int, next_: int = 1) -> list[str]:
    """n control periods: u = fbl_tracking(x_k, ref_k) held (clipped to +-umax), then rk4 over step."""
    n, m = len(model.state), len(model.inputs)
    return [
        "/* rollout: see the header. */",
        rollout_signature(model),
        "{",
        f"    const double no_ext[{next_}] = {{{', '.join(['0.0'] * next_)}}};  /* tau_ext = 0 on every joint */",
        "    fail[0] = 0;",
        "    fail[1] = 0;",
        f"    if (!(all_finite({n}, x0) && all_finite({ngain}, gains) && all_finite(2, step)",
        f"          && all_finite({m}, umax))) return -2;",
        "    const int pst = check_params(p);",
        "    if (pst) return pst;",
        f"    for (int i = 0; i < {n}; ++i) X[i] = x0[i];",
        "    for (long k = 0; k < n; ++k) {",
        f"        double *u = U + {m} * k;",
        f"        if (!all_finite({nref}, ref + {nref} * k)) {{ fail[0] = k; return -2; }}",
        f"        int st = fbl_tracking_impl(X + {n} * k, ref + {nref} * k, gains, p, u);",
        "        if (st) { fail[0] = k; fail[1] = 0; return st; }",
        "        int flags = 0;",
        f"        for (int j = 0; j < {m}; ++j) {{",
        "            if (umax[j] > 0.0 && fabs(u[j]) > umax[j]) { u[j] = copysign(umax[j], u[j]); flags |= 1 << j; }",
        "        }",
        "        saturated[k] = flags;",
        f"        st = rk4_impl(X + {n} * k, u, step, no_ext, p, X + {n} * (k + 1));",
        "        if (st) { fail[0] = k; fail[1] = 1; return st; }",
        "    }",
        "    return 0;",
        "}",
        "",
    ]


def emit_source(model: Model, lowered: list[Lowered], banner: str, input_hash: str) -> str:
    name = model.name
    pr = CPrinter()
    lines = [
        banner.replace("#", "//"),
        "#include <math.h>",
        f'#include "{name}.h"',
        "",
        "/* Integer powers as multiplications, and sign (see symbolic/backends/lowering.py). */",
        C_HELPERS,
        "",
        f'const char *{name}_input_hash(void) {{ return "{input_hash}"; }}',
        f"int {name}_abi_version(void) {{ return {ABI_VERSION}; }}",
        "",
    ]
    lines += [ALL_FINITE, *_param_check(model)]
    if any(low.solves for low in lowered):
        lines.append(SPD_SOLVE)
    for low in lowered:
        s = low.spec
        impl_args = [f"const double *restrict {array_name(a)}" for a in s.args]
        impl_args += ["const double *restrict p", "double *restrict out"]
        lines.append(f"/* {s.name}: {s.doc} */")
        lines.append(f"static int {s.name}_impl({', '.join(impl_args)})")
        lines.append("{")
        if s.template == "rk4":
            lines += _rk4_body(model, MAX_SUBSTEPS, array_name(s.args[3]))
        elif s.template == "newton":
            lines += _newton_body(model, lowered)
        elif s.template == "cancellation":
            lines += _cancellation_body(model, lowered)
        else:
            lines += _body(model, low, pr)
        lines.append("}")
        lines.append("")
        call = ", ".join([array_name(a) for a in s.args] + ["p", "out"])
        finite = " && ".join(f"all_finite({len(a.symbols)}, {array_name(a)})" for a in s.args)
        lines += [
            _signature(name, low),
            "{",
            f"    if (!({finite})) return -2;",
            "    const int st = check_params(p);",
            f"    return st ? st : {s.name}_impl({call});",
            "}",
            "",
        ]
        size = len(s.out)
        rows = ", ".join([f"{array_name(a)} + {len(a.symbols)} * i" for a in s.args] + ["p", f"out + {size} * i"])
        row_finite = " && ".join(f"all_finite({len(a.symbols)}, {array_name(a)} + {len(a.symbols)} * i)"
                                 for a in s.args)
        lines += [
            _batch_signature(name, low),
            "{",
            "    const int pst = check_params(p);",
            "    int failed = 0;",
            "    for (long i = 0; i < n; ++i) {",
            f"        const int s = pst ? pst : !({row_finite}) ? -2 : {s.name}_impl({rows});",
            "        status[i] = s;",
            "        failed += (s != 0);",
            "    }",
            "    return failed;",
            "}",
            "",
        ]
    if has_tracking(lowered):
        tracking = by_name(lowered, "fbl_tracking")
        rk4 = by_name(lowered, "rk4")
        lines += _rollout(model, len(tracking.spec.args[1].symbols), len(tracking.spec.args[2].symbols),
                          len(rk4.spec.args[3].symbols))
    return "\n".join(lines)


def has_tracking(lowered: list[Lowered]) -> bool:
    return any(low.spec.name == "fbl_tracking" for low in lowered)
