"""Sect. 9.9: the antagonistic feedback-linearization terms from the transmission quantities alone.

The law (6.5)-(6.9) needs, per transmission, only tau_ei, sigma_i, d sigma_i/d phi_i and d^2 sigma_i/d phi_i^2,
which the estimator provides (9.35)-(9.38), plus the link and motor parameters (M, D_q, B, D_theta, m g0 d).
No model of the transmission.
"""

from __future__ import annotations

import math

import numpy as np

from .controllers import FeedbackLinearization
from .estimation import EstimatorError
from .stiffness_estimation import EstimatorSettings, StiffnessEstimator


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


class EstimatedFBL:
    """Sampled controller of Sect. 9.9 around a FeedbackLinearization (its references and gains). First a
    pre-charge: opposite motor torques swept up, down and up again over `precharge` seconds, with motor
    velocity damping `damping` (N m s/rad; the VSA-II motors have none), so that the device ends near
    rest, loaded away from the singular theta1 = theta2, and the estimator has seen the deflection range.
    Then (6.9) with the linear law (6.15) on the estimates, the references starting at the end of the
    pre-charge. profile="step" is the thesis' own pre-charge instead: the opposite torques -+precharge_torque held
    constant for `precharge` seconds (Sect. 9.9 prints +-1.2 N m for 0.1 s). Run it with Sensors quantizing the
    encoders to counts_per_rev: the estimator reads the measured positions and runs in RESIDUAL mode on the
    torque held over the last period."""

    def __init__(self, tracking: FeedbackLinearization, counts_per_rev: dict, *, precharge: float = 3.0,
                 precharge_torque: float = 0.36, damping: float = 0.1, settings: EstimatorSettings | None = None,
                 det_min: float = 1e-6, profile: str = "sweep") -> None:
        fns = tracking.fns
        mod = fns.module
        if mod.TYPOLOGY != "antagonistic":
            raise EstimatorError(f"{mod.MODEL}: EstimatedFBL is the antagonistic law (6.9); got a {mod.TYPOLOGY}")
        self.fns, self.tracking, self.params = fns, tracking, dict(mod.PARAMS)
        self.precharge, self.torque, self.damping = float(precharge), float(precharge_torque), float(damping)
        self.det_min = det_min
        if profile not in ("sweep", "step"):
            raise EstimatorError(f"{mod.MODEL}: EstimatedFBL pre-charge profile must be 'sweep' (up, down, up) or "
                                 f"'step' (the thesis' constant torques), got {profile!r}")
        self.profile = profile
        self.estimator = StiffnessEstimator(fns, counts_per_rev, settings or EstimatorSettings(n=6, hold=True),
                                            mode="residual")
        self.log: dict[str, list] = {}

    def reset(self, t0: float, x0) -> None:
        self.estimator.reset()
        self.u = np.zeros(2)
        self.log = {k: [] for k in ("sigma_hat", "q_hat", "det_A", "fbl_on")}

    def __call__(self, t: float, x) -> np.ndarray:
        nq = len(self.estimator.positions)
        sigma_hat = self.estimator.update(x[:nq], self.u)  # the torque held since the last sample
        xh = self.estimator.state.copy()
        on = t >= self.precharge
        det = float("nan")
        if not on:
            w = 1.0 if self.profile == "step" else (1 - math.cos(3 * math.pi * t / self.precharge)) / 2  # sweep:
            # up, down and up, so that the RLS sees the range
            self.u = self.torque * w * np.array([-1.0, 1.0]) - self.damping * xh[nq + 1:]
        else:
            zc, b, A = antagonistic_terms(xh, self.estimator.transmissions(), self.params)
            det = float(np.linalg.det(A))
            if not abs(det) > self.det_min:
                raise EstimatorError(f"{self.fns.module.MODEL}: estimated decoupling matrix singular at t = {t:.3f} s"
                                     f" (det A = {det:.3g}); lengthen the pre-charge or raise its torque")
            ref, k = self.tracking.reference(t - self.precharge), self.tracking.gains  # REFERENCE, GAINS order
            v1 = ref[4] + k[:4] @ (ref[:4] - zc[:4])
            v2 = ref[7] + k[4:] @ (ref[5:7] - zc[4:])
            self.u = np.linalg.solve(A, np.array([v1, v2]) - b)
        for name, v in (("sigma_hat", sigma_hat), ("q_hat", xh[0]), ("det_A", det), ("fbl_on", on)):
            self.log[name].append(v)
        return self.u.copy()
