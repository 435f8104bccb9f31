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
