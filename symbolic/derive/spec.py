"""What a generated function is, independent of the backend that emits it."""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp


@dataclass(frozen=True)
class Arg:
    name: str  # argument name in every backend (x, u, v, tau_ext); p is implicit and always last
    symbols: tuple[sp.Symbol, ...]
    doc: str


@dataclass(frozen=True)
class Check:
    """expr > 0 must hold, else the function fails with `message` (e.g. a singular A(x))."""

    expr: sp.Expr
    message: str


@dataclass(frozen=True)
class Solve:
    """Intermediate unknowns X = A^-1 R, A symmetric positive definite, R (n, k); `unknowns` name X row-major.

    The emitted code factors A (Cholesky) numerically instead of inverting it symbolically, so nested
    evaluations (q'' from one solve with M(q), q''' from the next) stay polynomial in n. Later solves, the
    outputs and the checks may use the unknowns of earlier solves. A pivot <= 0 fails with `message`.
    """

    unknowns: tuple[sp.Symbol, ...]
    matrix: sp.Matrix
    rhs: sp.Matrix
    message: str


@dataclass(frozen=True)
class FunctionSpec:
    name: str
    doc: str
    args: tuple[Arg, ...]
    out_name: str
    out: sp.Matrix  # shape (rows, cols); emitted row-major
    shape: tuple[int, ...]  # () scalar, (k,) vector, (r, c) matrix, as numpy returns it
    out_doc: str
    checks: tuple[Check, ...] = ()
    # None: `out` is emitted from its expressions. "rk4": each backend emits its integration loop over
    # the model's dynamics instead (out then only documents the result's layout).
    template: str | None = None
    # Named parts of the output vector; the generated method returns them split, e.g. (u, x0, info).
    parts: tuple[tuple[str, int], ...] = ()
    solves: tuple[Solve, ...] = ()  # evaluated in order before the outputs; status len(checks) + k on failure
    # A straight-line program (symbol, definition) in order, that the outputs, checks and solves may use: the
    # lowering emits the definitions they need (symbolic.spatial: recursions that never expand M(q)).
    program: tuple[tuple[sp.Symbol, sp.Expr], ...] = ()

    @property
    def messages(self) -> tuple[str, ...]:
        """Failure messages by status code 1, 2, ...: the checks, then the solves."""
        return tuple(c.message for c in self.checks) + tuple(s.message for s in self.solves)
