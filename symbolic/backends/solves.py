"""The C of the linear solves with M(q) (ddq, dddq, A(x) and b(x) of an arm): A = L D L^T, straight-line code
for each matrix size and column count a model uses.

LDL^T instead of Cholesky: no square roots, and one reciprocal per pivot instead of a division per entry, so
the substitutions multiply. Written out for the size, every value is a local: the compiler keeps the factor and
the unknowns in registers, where loops over the arrays went through memory between dependent steps (the
Panda's fbl 5 % faster than with the same LDL^T as loops). The CasADi backend's _spd_solve computes the same
operations in the same order.
"""

from __future__ import annotations

from .render import wrap


def _let(name: str, expr: str) -> str:
    return wrap(f"    const double {name} = ", expr, ";")


def factor_c(n: int, inline: str) -> str:
    """int spd_factor_<n>(double *A): A (n x n row-major, lower triangle read) = L D L^T in place, L's strict
    lower triangle below the diagonal and 1/D on it; 1 where a pivot D_j is not > 0 (A is not positive
    definite), else 0. Row j: w_c = L_jc D_c, D_j = A_jj - sum_c w_c L_jc, L_ij = (A_ij - sum_c L_ic w_c) / D_j."""
    lines = [f"/* A = L D L^T in place ({n} x {n}): L below the diagonal, 1/D on it; 1 if a pivot is not > 0. */",
             f"{inline} int spd_factor_{n}(double *restrict A)", "{"]
    for j in range(n):
        for c in range(j):
            lines.append(f"    const double w{j}_{c} = l{j}_{c} * d{c};")
        lines.append(_let(f"d{j}", f"A[{j * n + j}]" + "".join(f" - w{j}_{c} * l{j}_{c}" for c in range(j))))
        lines.append(f"    if (!(d{j} > 0.0)) return 1;")
        lines.append(f"    const double r{j} = 1.0 / d{j};")
        for i in range(j + 1, n):
            t = f"A[{i * n + j}]" + "".join(f" - l{i}_{c} * w{j}_{c}" for c in range(j))
            lines.append(_let(f"l{i}_{j}", f"({t}) * r{j}" if j else f"{t} * r{j}"))
    for j in range(n):
        lines += [f"    A[{j * n + j}] = r{j};", *(f"    A[{i * n + j}] = l{i}_{j};" for i in range(j + 1, n))]
    return "\n".join([*lines, "    return 0;", "}", ""])


def substitute_c(n: int, k: int, inline: str) -> str:
    """void spd_substitute_<n>x<k>(const double *A, double *B): B = A^-1 B in place (B n x k row-major) for A
    factored by spd_factor_<n>: per column, L y = b (forward), then L^T x = y / D (back)."""
    lines = [f"/* B = A^-1 B in place ({n} x {k}) for A factored by spd_factor_{n}. */",
             f"{inline} void spd_substitute_{n}x{k}(const double *restrict A, double *restrict B)", "{"]
    for j in range(n):
        lines.append(f"    const double r{j} = A[{j * n + j}];")
        lines += [f"    const double l{i}_{j} = A[{i * n + j}];" for i in range(j + 1, n)]
    for r in range(k):
        for i in range(n):
            lines.append(_let(f"y{r}_{i}", f"B[{i * k + r}]" + "".join(f" - l{i}_{c} * y{r}_{c}" for c in range(i))))
        for i in reversed(range(n)):
            back = "".join(f" - l{c}_{i} * x{r}_{c}" for c in range(i + 1, n))
            lines.append(_let(f"x{r}_{i}", f"y{r}_{i} * r{i}{back}"))
        lines += [f"    B[{i * k + r}] = x{r}_{i};" for i in range(n)]
    return "\n".join([*lines, "}", ""])


def solves_c(steps, inline: str) -> str:
    """The factor and substitution functions of the sizes the solve steps (c.py) use, in a fixed order; inline:
    the model's INLINE macro (forced inlining, so that the caller's arrays become registers)."""
    factored = sorted({s["n"] for s in steps if not s["reuse"]})
    substituted = sorted({(s["n"], s["m"]) for s in steps})
    return "\n".join([*(factor_c(n, inline) for n in factored), *(substitute_c(n, k, inline) for n, k in substituted)])


def solve_ops(n: int, k: int) -> int:
    """Flops of one solve as emitted: the factor (w, D_j, its reciprocal, the column of L), then per column of B
    the forward and back substitution."""
    factor = sum(j + 2 * j + 1 + (n - 1 - j) * (2 * j + 1) for j in range(n))
    return factor + k * (2 * n * n - n)
