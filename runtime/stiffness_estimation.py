"""The two-stage stiffness estimator of chapter 9 for a generated model, from encoders and motor torques.

Per sample: a kinematic Kalman filter on every position encoder (9.6)-(9.8) gives positions and
velocities; per transmission, the residual on its motor (9.3) estimates the flexibility torque, which an
enhanced RLS (9.26)-(9.28) fits on the deflection phi_i = q - theta_i: an odd polynomial per transmission
for SAFTs and antagonistic VSAs (9.14), a separable polynomial in (theta_c, phi) for serial VSAs (9.22).
The mode picks what the RLS is fed (9.31): MODEL the nominal flexibility torque at the filtered state,
SENSOR a (noisy) torque-sensor reading, RESIDUAL the residual.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .estimation import (
    EstimatorError, FlexibilityResidual, KinematicKalmanFilter, OddPolynomial, RLS, Separable, check_result, quiet,
)

MODES = ("model", "sensor", "residual")


@dataclass(frozen=True)
class EstimatorSettings:
    """Estimator parameters; defaults are the VSA-II values of Sect. 9.6 (T, K_I, n, P(0), c, alpha,
    V_max) and [A] where the thesis lost them (V_min, V_a)."""

    period: float = 1e-3
    K_I: float = 300.0
    n: int = 4  # odd powers phi, phi^3, ..., phi^(2n-1)
    m: int = 3  # serial VSAs: powers 1, theta_c, ..., theta_c^(m-1)
    P0: float = 1e6
    c: float = 1e-5
    factor: float | None = None  # a constant stability factor instead of (9.28)
    V_a: float = 10.0  # [A]: tuned on the VSA-II run (velocity error 0.005 rad/s rms at 4096 counts)
    V_max: float = 1e-5
    V_min: float = 1e-7
    alpha: float = 6.0
    hold: bool = False  # residual integral: trapezoid (9.3) or zero-order hold


def check_model(mod, mode: str) -> None:
    """The estimator takes a 1-dof model (one joint) and one of MODES."""
    if mode not in MODES:
        raise EstimatorError(f"{mod.MODEL}: estimation mode must be one of {MODES}, got {mode!r}")
    if mod.TYPOLOGY not in ("saft", "antagonistic", "serial"):
        raise EstimatorError(f"{mod.MODEL}: the estimator is per joint (a {mod.TYPOLOGY} model was given); "
                             "for an arm, run one per joint on its 1-dof model, as Sect. 9.1 decentralizes it")


class StiffnessEstimator:
    """update(z, tau, tau_e_sensor=None) once per sample; then .stiffness, .transmissions, .state.

    Each sample is all or nothing (as est_update in C): the inputs are checked, then the new filter, residual,
    regressor, RLS and stiffness are computed into temporaries and committed only if all are finite. A
    non-finite input, or a finite but absurd one whose result is not finite (theta1 = -1e40), raises
    EstimatorError naming the block, the quantity and the value, and the state is left exactly as it was.
    """

    def __init__(self, fns, counts_per_rev: dict[str, int], settings: EstimatorSettings = EstimatorSettings(),
                 mode: str = "residual", p: dict | None = None) -> None:
        mod = fns.module
        self.fns, self.mode, self.settings, self.p = fns, mode, settings, p
        self.name = mod.MODEL
        check_model(mod, mode)
        nq = len(mod.STATE) // 2
        self.positions = mod.STATE[:nq]
        missing = [s for s in self.positions if s not in counts_per_rev]
        if missing:
            raise EstimatorError(f"{self.name}: counts_per_rev needs every position encoder "
                                 f"({', '.join(self.positions)}); missing {', '.join(missing)}")
        s = settings
        for field in ("n", "m"):  # m too where it is unused, as the C estimator checks it
            v = getattr(s, field)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise EstimatorError(f"{self.name}: EstimatorSettings: order {field} must be an integer >= 1, got "
                                     f"{v!r}; the default is {field} = {getattr(EstimatorSettings(), field)}")
        self.kalman = KinematicKalmanFilter(s.period, [counts_per_rev[n] for n in self.positions], V_a=s.V_a,
                                            V_max=s.V_max, V_min=s.V_min, alpha=s.alpha)
        params = {**mod.PARAMS, **(p or {})}
        self.motors = [self.positions.index(m) for m in mod.DEFLECTIONS.values()]
        self.residuals = []
        for m in mod.DEFLECTIONS.values():
            B, D = mod.MOTORS[m]
            self.residuals.append(FlexibilityResidual(params[B], params[D], s.K_I, s.period, hold=s.hold))
        self.serial = mod.TYPOLOGY == "serial"
        self.theta_c = self.positions.index("theta_c") if self.serial else None
        self.bases = ([Separable(s.n, s.m)] if self.serial
                      else [OddPolynomial(s.n) for _ in self.motors])
        self.rls = [RLS(b.size, s.P0, c=s.c, factor=s.factor) for b in self.bases]
        self.state = np.zeros(len(mod.STATE))
        self.residual = np.zeros(len(self.motors))
        self.started = False

    def reset(self) -> None:
        self.started = False
        for r in (*self.residuals, *self.rls):
            r.reset()

    def deflections(self) -> np.ndarray:
        x = self.state
        return np.array([x[0] - x[i] for i in self.motors])

    def update(self, z, tau, tau_e_sensor=None) -> float:
        """z: encoder positions (state order); tau: motor torques as commanded (noisy); tau_e_sensor: one
        torque-sensor reading per transmission (SENSOR mode). Returns the device-stiffness estimate."""
        return float(self._step(z, tau, tau_e_sensor)[:, 1].sum())

    def _step(self, z, tau, tau_e_sensor, where: str = "") -> np.ndarray:
        """One sample, all or nothing; returns the new transmissions() (computed for the check anyway)."""
        owner = f"{self.name}{where}"
        z = np.asarray(z, dtype=float)
        tau = np.asarray(tau, dtype=float).reshape(-1)
        sensed = None if tau_e_sensor is None else np.asarray(tau_e_sensor, dtype=float).reshape(-1)
        ntr, nq = len(self.motors), len(self.positions)
        if self.mode == "sensor" and (sensed is None or sensed.size != ntr):
            raise EstimatorError(f"{owner}: SENSOR mode needs tau_e_sensor, one reading per transmission "
                                 f"({ntr}), got {None if sensed is None else sensed.tolist()}")
        if z.shape != (nq,):
            raise EstimatorError(f"{owner}: z must hold one encoder position per channel ({', '.join(self.positions)})"
                                 f"; got {z.tolist()!r}")
        if tau.size < ntr:
            raise EstimatorError(f"{owner}: tau must hold the motor torques ({', '.join(self.fns.module.INPUT)}), "
                                 f"at least one per transmission; got {tau.tolist()!r}")
        for what, v in (("encoder reading z", z), ("motor torque tau", tau), ("torque-sensor reading", sensed)):
            if v is not None and not np.all(np.isfinite(v)):  # checked before any state changes
                raise EstimatorError(f"{owner}: non-finite {what} {v.tolist()}; the estimator state is left "
                                     "as it was: check the sensor or the signal feeding it")
        # the new state of every block into temporaries, each checked finite, then committed together
        def inputs() -> str:  # for the messages only
            te = "" if sensed is None else f", tau_e_sensor = {sensed.tolist()!r}"
            return f"readings z = {z.tolist()!r}, tau = {tau.tolist()!r}{te}"

        with quiet():
            kf = self.kalman._next(z, start=not self.started)  # the first reading starts the filter at z
            self.kalman.check(owner, kf, inputs)
            pos, vel = kf[0], kf[1]
            res = []
            for i, (block, m) in enumerate(zip(self.residuals, self.motors)):
                res.append(block._next(tau[i], pos[m], vel[m]))
                block.check(owner, res[-1], inputs, f" of transmission {i}")
            r = np.array([x[2] for x in res])
            state = np.concatenate([pos, vel])
            if self.mode == "residual":
                y = r
            elif self.mode == "sensor":
                y = sensed
            else:
                y = np.asarray(self.fns.flexibility_torque(state, p=self.p), dtype=float).reshape(-1)[:ntr]
                check_result(owner, "model (MODEL mode)", inputs, **{"flexibility torque": y})
            phi = np.array([pos[0] - pos[m] for m in self.motors])
            rls = []
            for i, (b, block) in enumerate(zip(self.bases, self.rls)):
                F = b.regressor(pos[self.theta_c], phi[i]) if self.serial else b.regressor(phi[i])
                check_result(owner, f"regressor (9.14)/(9.23) of transmission {i}", inputs, regressor=F)
                rls.append(block._next(F, float(y[i])))
                block.check(owner, rls[-1], inputs, f" of transmission {i}")
            trans = self._transmissions(pos, phi, [x[0] for x in rls])
            sigma = trans[:, 1].sum()
            check_result(owner, "stiffness output (9.15)-(9.16), (9.22)", inputs,
                         **{"(tau_e, sigma, dsigma, d2sigma)": trans, "device stiffness": sigma})
        self.kalman.commit(kf)
        for block, x in zip(self.residuals, res):
            block.commit(x)
        for block, x in zip(self.rls, rls):
            block.commit(x)
        self.started, self.state, self.residual = True, state, r
        return trans

    def run(self, Z, TAU, TAU_E=None) -> dict[str, np.ndarray]:
        """N samples (as N update() calls): the arrays of CStiffnessEstimator.run, stiffness (N,),
        transmissions (N, transmissions, 4), state (N, states) and residual (N, transmissions), and the stability
        factor a(k) of each RLS, factor (N, RLS blocks). A sample with
        a non-finite input or result raises EstimatorError with .step (its index) and .result (the rows before
        it); the state is then as after the sample before it, and no NaN row is returned."""
        n, ntr = len(Z), len(self.motors)
        out = {"stiffness": np.empty(n), "transmissions": np.empty((n, ntr, 4)),
               "state": np.empty((n, len(self.state))), "residual": np.empty((n, ntr)),
               "factor": np.empty((n, len(self.rls)))}
        for k in range(n):
            try:
                trans = self._step(Z[k], TAU[k], None if TAU_E is None else TAU_E[k], where=f".run sample {k}")
            except EstimatorError as err:
                err.step, err.result = k, {key: v[:k] for key, v in out.items()}
                raise
            out["transmissions"][k] = trans
            out["stiffness"][k] = trans[:, 1].sum()
            out["state"][k], out["residual"][k] = self.state, self.residual
            out["factor"][k] = [block.a for block in self.rls]  # the stability factor a(k) of (9.28) (Fig. 9.9)
        return out

    def _transmissions(self, pos, phi, alphas) -> np.ndarray:
        if self.serial:
            return self.bases[0].derivatives(alphas[0], pos[self.theta_c], phi[0])[None, :]
        return np.array([b.derivatives(a, ph) for b, a, ph in zip(self.bases, alphas, phi)])

    def transmissions(self) -> np.ndarray:
        """Per transmission (tau_e, sigma, d sigma/d phi, d^2 sigma/d phi^2) from the current estimate."""
        return self._transmissions(self.state, self.deflections(), [r.alpha for r in self.rls])

    @property
    def stiffness(self) -> float:
        return float(self.transmissions()[:, 1].sum())
