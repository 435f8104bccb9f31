"""Sect. 9.9: the antagonistic feedback-linearization terms from the transmission quantities alone.

The law (6.5)-(6.9) needs, per transmission, only tau_ei, sigma_i, d sigma_i/d phi_i and d^2 sigma_i/d phi_i^2,
which the estimator provides (9.35)-(9.38), plus the link and motor parameters (M, D_q, B, D_theta, m g0 d).
No model of the transmission. The closed loop on the estimates (Sect. 9.9) is not built yet.
"""

from __future__ import annotations

import math

import numpy as np


def antagonistic_terms(x, trans, params) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(z, b, A) of (6.5)-(6.9) at the state x = (q, theta1, theta2, dq, dtheta1, dtheta2) from the rows
    trans[i] = (tau_ei, sigma_i, d sigma_i/d phi_i, d^2 sigma_i/d phi_i^2), with g(q) = m g0 d sin q.
    z = (q, dq, ddq, dddq, sigma, dsigma) and (q^[4], sigma'') = b + A (tau1, tau2)."""
    q, t1, t2, dq, dt1, dt2 = x
    M, D_q, B, D = params["M"], params["D_q"], params["B"], params["D_theta"]
    mgd = params["m"] * params["g0"] * params["d"]
    g, g1, g2 = mgd * math.sin(q), mgd * math.cos(q), -mgd * math.sin(q)
    te, s, s1, s2 = (np.asarray(trans, dtype=float)[:, j] for j in range(4))
    dphi = np.array([dq - dt1, dq - dt2])
    ddq = -(te.sum() + D_q * dq + g) / M
    free = ddq - (te - D * np.array([dt1, dt2])) / B  # phi_i'' without the motor torque
    dddq = -(s @ dphi + D_q * ddq + g1 * dq) / M
    b1 = -(s1 @ dphi**2 + s @ free + D_q * dddq + g2 * dq**2 + g1 * ddq) / M
    b2 = s2 @ dphi**2 + s1 @ free
    A = np.array([s / (M * B), -s1 / B])
    return np.array([q, dq, ddq, dddq, s.sum(), s1 @ dphi]), np.array([b1, b2]), A
