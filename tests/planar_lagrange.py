"""An independent closed-form derivation of the planar arms' link terms, for tests: centre-of-mass positions ->
kinetic and potential energy -> M = d^2T/d dq^2, c = dM/dt dq - dT/dq, g = dU/dq (Lagrange), for the links of
symbolic.models.arms.arm (q = 0 hanging down, e(a) = (sin a, -cos a) in the vertical plane)."""

from __future__ import annotations

import sympy as sp


def lagrange(a) -> tuple[sp.Matrix, sp.Matrix, sp.Matrix, sp.Expr]:
    """(M(q), C(q, dq) dq, g(q), U_g(q)) of the planar arm `a` in its own symbols (m_i, l_i, d_i, I_i, g0)."""
    n = a.links
    q, dq = sp.Matrix(a.q), sp.Matrix(a.dq)
    m, l_, d, inertia = ([sp.Symbol(f"{k}_{i}") for i in range(1, n + 1)] for k in "mldI")
    g0 = sp.Symbol("g0")
    T, U = sp.S.Zero, sp.S.Zero
    angle, base = sp.S.Zero, sp.Matrix([0, 0])
    for i in range(n):
        angle = angle + q[i]
        com = base + d[i] * sp.Matrix([sp.sin(angle), -sp.cos(angle)])
        v = com.jacobian(q) * dq
        w = sp.Matrix([[1] * (i + 1) + [0] * (n - i - 1)]) * dq
        T += (m[i] * (v.T * v)[0] + inertia[i] * w[0] ** 2) / 2
        U += m[i] * g0 * com[1]
        base = base + l_[i] * sp.Matrix([sp.sin(angle), -sp.cos(angle)])
    M = sp.hessian(T, list(dq))
    Mdot = M.applyfunc(lambda e: sum(sp.diff(e, qi) * dqi for qi, dqi in zip(q, dq)))
    c = Mdot * dq - sp.Matrix([sp.diff(T, qi) for qi in q])
    U = U - U.subs({qi: 0 for qi in q})  # zero hanging down
    return M, c, sp.Matrix([sp.diff(U, qi) for qi in q]), U
