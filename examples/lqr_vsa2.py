"""LQR on the VSA-II (vsa2) linearized at its nominal pre-load, closed around the nonlinear plant.

1. x0 = vsa2.NOMINAL_STATE: link at q = 0, motors pre-loaded symmetrically (phi1 = -phi2 = 0.8 rad, sigma =
   1.35 N m/rad), at rest; u0 = the motor torques that hold it (equilibrium_input: f(x0, u0) = 0).
2. (A, B, C, D) = linearize("vsa2", x0, u0): the exact Jacobians of the generated dynamics and outputs.
3. K = control.lqr(A, B, Q, R); the law u = u0 - K (x - x0) regulates the link position and, through the motor
   positions, the pre-load (so the stiffness) back to x0.
4. runtime.simulate runs the nonlinear model under that law from a perturbed state (continuous mode).

    .venv/bin/python examples/lqr_vsa2.py
"""

from __future__ import annotations

import numpy as np

from generated import vsa2
from runtime import simulate
from runtime.control_systems import equilibrium_input, linearize

Q = np.diag([100.0, 10.0, 10.0, 1.0, 0.1, 0.1])  # q, theta1, theta2, dq, dtheta1, dtheta2
R = np.eye(2)
OFFSET = np.array([0.3, 0.1, -0.05, 0.0, 0.0, 0.0])  # the start: 0.3 rad off, pre-load changed


def design(Q=Q, R=R):
    """(x0, u0, linearization, K, closed-loop eigenvalues)."""
    import control

    x0 = np.array(vsa2.NOMINAL_STATE)
    u0 = equilibrium_input(vsa2, x0)
    lin = linearize(vsa2, x0, u0)
    K, _, eigs = control.lqr(lin.A, lin.B, Q, R)
    return x0, u0, lin, np.asarray(K), np.asarray(eigs)


def run(t_final: float = 4.0, offset=OFFSET):
    x0, u0, lin, K, eigs = design()

    def lqr(t, x):
        return u0 - K @ (x - x0)

    result = simulate(vsa2, t_final, x0 + offset, lqr, period=1e-2)
    return {"x0": x0, "u0": u0, "linearization": lin, "K": K, "eigenvalues": eigs, "result": result}


def main() -> None:
    out = run()
    res, x0 = out["result"], out["x0"]
    f = vsa2.load()
    print("u0 (holding the pre-load) [N m]:", np.round(out["u0"], 6))
    print("closed-loop eigenvalues of A - B K:", np.round(np.sort_complex(out["eigenvalues"]), 3))
    for t in (0.0, 0.5, 1.0, 2.0, 4.0):
        i = int(np.argmin(np.abs(res.time - t)))
        x = res.states[i]
        print(f"t = {res.time[i]:.1f} s: q = {x[0]: .2e} rad, sigma = {f.stiffness(x):.4f} N m/rad, "
              f"|x - x0| = {np.linalg.norm(x - x0):.2e}")


if __name__ == "__main__":
    main()
