"""Output derivatives along the dynamics, relative degree, A(x) and b(x) (thesis 6.1-6.4).

For each output h_i: differentiate along f until an input appears, h_i^[r_i] = b_i(x) + A_i(x) u.
Plain Symbols, no simplification: expressions stay as sympy builds them; CSE happens once at emission.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp

from ..models.base import Model, derivative, real_abs, sample_states

#: A(x) counts as singular where |det A| <= SINGULAR_RTOL * sum of |products| in the determinant.
SINGULAR_RTOL = 1e-10


class DerivationError(ValueError):
    """The model cannot be feedback-linearized with its outputs (no relative degree, zero dynamics, ...)."""


@dataclass
class Derivation:
    model: Model
    relative_degrees: tuple[int, ...]
    coordinates: tuple[sp.Expr, ...]  # z(x) = (h1, L_f h1, ..., h2, L_f h2, ...)
    coordinate_names: tuple[str, ...]  # (q, dq, ddq, dddq[, sigma, dsigma])
    A: sp.Matrix  # decoupling matrix, (m, m)
    b: sp.Matrix  # drift, (m, 1)


def lie_derivative(h: sp.Expr, vec: sp.Matrix, x: tuple[sp.Symbol, ...]) -> sp.Expr:
    """L_vec h = dh/dx . vec."""
    return sp.Add(*[derivative(h, xi) * vi for xi, vi in zip(x, vec) if vi != 0])


def _numeric_points(model: Model, n: int = 3) -> list[dict[sp.Symbol, sp.Float]]:
    rng = np.random.default_rng(12345)
    pts = []
    for xs in sample_states(model, rng, n):
        subs = {s: sp.Float(v) for s, v in zip(model.state, xs)}
        subs.update({s: sp.Float(v) for s, v in model.nominal.items()})
        pts.append(subs)
    return pts


def _vanishes(expr: sp.Expr, points) -> bool:
    """True if expr is structurally zero or zero at all sample points (generic-rank test)."""
    if expr == 0:
        return True
    return all(abs(complex(expr.xreplace(pt).evalf())) < 1e-12 for pt in points)


def derive(model: Model, outputs: tuple[tuple[str, sp.Expr], ...] | None = None) -> Derivation:
    """Lie derivatives of the outputs up to their relative degrees; A(x), b(x), z(x)."""
    outputs = model.outputs if outputs is None else outputs
    x, f, G = model.state, model.f, model.G
    n, m = len(x), G.shape[1]
    if len(outputs) != m:
        raise DerivationError(
            f"model {model.name!r}: {len(outputs)} outputs for {m} inputs; feedback linearization needs a "
            f"square system (as many outputs as inputs)"
        )
    points = _numeric_points(model)
    degrees, coords, names, A_rows, b_rows = [], [], [], [], []
    for out_name, h in outputs:
        L = h
        for k in range(1, n + 1):
            coords.append(L)
            names.append("d" * (k - 1) + out_name)
            row = [lie_derivative(L, G[:, j], x) for j in range(m)]
            if not all(_vanishes(e, points) for e in row):
                degrees.append(k)
                A_rows.append(row)
                b_rows.append(lie_derivative(L, f, x))
                break
            L = lie_derivative(L, f, x)
        else:
            raise DerivationError(
                f"model {model.name!r}: output {out_name!r} has no relative degree: no input appears in its "
                f"first {n} time derivatives. Its value does not depend on the motors through the dynamics "
                f"(e.g. an antagonistic VSA with linear transmissions has constant stiffness, thesis 3.2). "
                f"Use transmissions whose stiffness depends on the state."
            )
    if sum(degrees) != n:
        raise DerivationError(
            f"model {model.name!r}: the relative degrees {tuple(degrees)} of the outputs "
            f"{tuple(o for o, _ in outputs)} add up to {sum(degrees)}, not the state dimension {n}: the model "
            f"has zero dynamics of dimension {n - sum(degrees)}, and z(x) is not a change of coordinates. "
            f"Choose outputs whose relative degrees sum to {n} (q and sigma for a 1-dof VSA)."
        )
    d = Derivation(model, tuple(degrees), tuple(coords), tuple(names), sp.Matrix(A_rows), sp.Matrix(b_rows))
    check_regular_at_nominal(model, [("the decoupling matrix A(x)", d.A)])
    return d


def singularity_margin(A: sp.Matrix) -> sp.Expr:
    """Positive where A is regular: |det A| - SINGULAR_RTOL * (sum of |terms| of det A); |a| for 1x1.
    |.| of real expressions (real_abs): sympy's Abs of plain symbols writes |exp(z)| as exp(re(z))."""
    if A.shape == (1, 1):
        return real_abs(A[0, 0])
    if A.shape == (2, 2):
        p, q = A[0, 0] * A[1, 1], A[0, 1] * A[1, 0]
        return real_abs(p - q) - SINGULAR_RTOL * (real_abs(p) + real_abs(q))
    raise NotImplementedError(f"decoupling matrices larger than 2x2 (got {A.shape}) are not supported yet")


def check_regular_at_nominal(model: Model, blocks: list[tuple[str, sp.Matrix]]) -> None:
    """Each decoupling matrix (what, A) must be regular at the nominal state with nominal parameters (6.3, 6.9,
    6.12; per joint for the arms). One with parameters left symbolic is not judged here."""
    subs = {s: sp.Float(v) for s, v in zip(model.state, model.nominal_state)}
    subs.update({s: sp.Float(v) for s, v in model.nominal.items()})
    state = ", ".join(f"{s.name}={v:g}" for s, v in zip(model.state, model.nominal_state))
    for what, A in blocks:
        A_nom = A.xreplace(subs).evalf()
        if A_nom.free_symbols:
            continue
        if not float(singularity_margin(A_nom)) > 0:
            raise DerivationError(
                f"{'arm' if model.typology == 'arm' else 'model'} {model.name!r}: {what} is singular at the nominal "
                f"state ({state}) with nominal parameters: {A_nom.tolist()}. Feedback linearization (6.3, 6.9, 6.12) "
                f"and gravity cancellation need it invertible; an antagonistic actuator needs nonlinear "
                f"transmissions and a pre-load (theta1 != theta2), a serial one a stiffness that depends on theta_c."
            )
