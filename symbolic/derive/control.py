"""Control laws built on the derivation: feedback linearization u = A(x)^-1 (v - b(x)) (6.3, 6.9, 6.12)."""

from __future__ import annotations

import sympy as sp

from .lie import Derivation, singularity_margin


def explicit_solve(A: sp.Matrix, w: sp.Matrix) -> tuple[sp.Matrix, sp.Expr]:
    """A^-1 w with the explicit inverse (no symbolic LU), and the regularity margin of A (> 0: regular)."""
    if A.shape == (1, 1):
        return sp.Matrix([w[0] / A[0, 0]]), singularity_margin(A)
    if A.shape == (2, 2):
        det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
        return sp.Matrix([A[1, 1] * w[0] - A[0, 1] * w[1], A[0, 0] * w[1] - A[1, 0] * w[0]]) / det, \
            singularity_margin(A)
    raise NotImplementedError(f"explicit solves with {A.shape[0]} unknowns are not supported yet")


def fbl_law(d: Derivation, v: tuple[sp.Symbol, ...]) -> tuple[sp.Matrix, sp.Expr]:
    """u = A^-1 (v - b) and the regularity margin of A."""
    return explicit_solve(d.A, sp.Matrix(v) - d.b)
