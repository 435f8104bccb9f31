"""Chapter 9 building blocks, one sample at a time: the modified kinematic Kalman filter (9.6)-(9.8), the
flexibility-torque residuals (9.3) and (9.4), RLS (9.11) with the stability factor (9.26)-(9.28), and
the two linear-in-the-parameters bases with the stiffness and its derivatives (9.14)-(9.16),
(9.19)-(9.24), (9.35)-(9.38). runtime/c/estimator.c implements the same updates in C.

Every update() is all or nothing, as in C: the inputs are checked, the new state is computed into
temporaries (_next), and committed only if every value of it is finite. A non-finite input, or a finite but
absurd one whose result is not finite (an encoder reading of 1e40 rad, a regressor of 1e200), raises
EstimatorError naming the block, the quantity and the value, and leaves the state exactly as it was.
"""

from __future__ import annotations

import math

import numpy as np


class EstimatorError(ValueError):
    """An estimator parameter out of its valid range, or a non-finite sample fed to an estimator."""


def _positive(owner: str, name: str, value: float, fix: str = "") -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise EstimatorError(f"{owner}: {name} must be a finite number > 0, got {value!r}{fix}")
    return v


def _finite(owner: str, what: str, *values) -> None:
    for v in values:
        if not np.all(np.isfinite(v)):
            raise EstimatorError(f"{owner}: non-finite {what} {np.asarray(v).tolist()!r}; the estimator state is "
                                 "left as it was: check the sensor or the signal feeding it, then reset()")


def check_result(owner: str, block: str, inputs, **quantities) -> None:
    """Refuse an update whose finite inputs gave a non-finite result: raised before anything is committed.
    inputs: a description of them, or a callable giving it (formatted only for the message)."""
    for name, v in quantities.items():
        if not np.isfinite(v).all():
            given = inputs() if callable(inputs) else inputs
            raise EstimatorError(f"{owner}: the {block} gave non-finite {name} {np.asarray(v).tolist()!r} from "
                                 f"the finite {given}; the update is refused and the estimator state is left as it "
                                 "was: a reading is far outside the range the settings are made for (check the "
                                 "encoder and torque signals, or reset())")


def quiet():
    """numpy without overflow warnings around an update: its results are checked by check_result instead."""
    return np.errstate(over="ignore", invalid="ignore", divide="ignore")


class KinematicKalmanFilter:
    """Modified kinematic Kalman filter (9.6)-(9.8) on one or more encoders at once.

    Per channel, xi = (x, dx) with xi(k) = [[1, T], [0, 1]] xi(k-1) + mu, z = x + nu, Q = V_a G G^T with
    G = (T^2/2, T); the measurement variance falls from V_max at low speed to V_min at high speed,
    R = (V_max - V_min) / (1 + exp((|dx|/w_s - 1) alpha)) + V_min with w_s = (2 pi/N_enc)/T, the speed of
    one count per sample. dx in R is the predicted velocity. reset() sets the initial estimate.
    """

    def __init__(self, period: float, counts_per_rev, *, V_a: float = 1e2, V_max: float = 1e-5,
                 V_min: float = 1e-7, alpha: float = 6.0) -> None:
        own = "KinematicKalmanFilter"
        self.T = _positive(own, "period", period)
        counts = np.atleast_1d(np.asarray(counts_per_rev, dtype=float))
        if not np.all(counts >= 1):
            raise EstimatorError(f"{own}: counts_per_rev must be >= 1 per channel, got {counts.tolist()}")
        self.V_a, self.V_max, self.V_min = (_positive(own, n, v) for n, v in (("V_a", V_a), ("V_max", V_max),
                                                                              ("V_min", V_min)))
        if self.V_min > self.V_max:
            raise EstimatorError(f"{own}: V_min = {V_min} must not exceed V_max = {V_max}")
        self.alpha = _positive(own, "alpha", alpha)
        self.w_s = 2 * math.pi / counts / self.T
        T = self.T
        self.q11, self.q12, self.q22 = self.V_a * T**4 / 4, self.V_a * T**3 / 2, self.V_a * T**2
        self.reset(np.zeros(counts.size))

    def reset(self, position, velocity=0.0) -> None:
        self.x = np.array(np.broadcast_to(np.asarray(position, dtype=float), self.w_s.shape))
        self.v = np.array(np.broadcast_to(np.asarray(velocity, dtype=float), self.w_s.shape))
        self.p11 = np.full(self.w_s.shape, self.V_max)
        self.p12 = np.zeros(self.w_s.shape)
        self.p22 = np.full(self.w_s.shape, self.V_max / self.T**2)

    def variance(self, speed) -> np.ndarray:
        """R(k) of (9.8) at the given speed estimate."""
        e = np.exp(np.minimum((np.abs(speed) / self.w_s - 1.0) * self.alpha, 700.0))
        return (self.V_max - self.V_min) / (1.0 + e) + self.V_min

    def _next(self, z, start: bool = False) -> tuple[np.ndarray, ...]:
        """The new (x, v, p11, p12, p22) after reading z, the filter untouched; start: from reset(z) instead."""
        T = self.T
        if start:
            x0, v0 = np.array(np.broadcast_to(z, self.w_s.shape)), np.zeros(self.w_s.shape)
            P0 = np.full(self.w_s.shape, self.V_max), np.zeros(self.w_s.shape), np.full(self.w_s.shape,
                                                                                          self.V_max / self.T**2)
        else:
            x0, v0, P0 = self.x, self.v, (self.p11, self.p12, self.p22)
        x, v = x0 + T * v0, v0
        p11 = P0[0] + 2 * T * P0[1] + T * T * P0[2] + self.q11
        p12 = P0[1] + T * P0[2] + self.q12
        p22 = P0[2] + self.q22
        s = p11 + self.variance(v)
        k1, k2 = p11 / s, p12 / s
        e = z - x
        return x + k1 * e, v + k2 * e, (1 - k1) * p11, (1 - k1) * p12, p22 - k2 * p12

    @staticmethod
    def check(owner: str, nxt, inputs) -> None:
        check_result(owner, "Kalman filter (9.6)-(9.8)", inputs, position=nxt[0], velocity=nxt[1],
                     covariance=np.array(nxt[2:]))

    def commit(self, nxt) -> None:
        self.x, self.v, self.p11, self.p12, self.p22 = nxt

    def update(self, z) -> tuple[np.ndarray, np.ndarray]:
        """One sample of encoder readings z -> (positions, velocities); refused (EstimatorError, the filter
        unchanged) if z or the new estimate is not finite."""
        z = np.asarray(z, dtype=float)
        _finite("KinematicKalmanFilter", "encoder reading", z)
        with quiet():
            nxt = self._next(z)
        self.check("KinematicKalmanFilter", nxt, f"encoder reading z = {z.tolist()!r}")
        self.commit(nxt)
        return self.x.copy(), self.v.copy()


class FlexibilityResidual:
    """Discrete first-order residual (9.3) on one motor, B theta'' + D theta' - tau_e = tau:
    r_e' = K_I (tau_e - r_e), from the motor torque, position and velocity.

    The first update() starts it (r_e = 0) from whatever state the motor is in: the momentum enters
    through differences r(k) - r(k-1), so no rest assumption is needed. The thesis' trapezoid takes
    tau(k), the torque of the current sample; with `hold=True` update() takes the torque held since the
    last sample instead, which is exact under a zero-order hold and what a control loop has at hand.
    """

    def __init__(self, B: float, D: float, K_I: float, period: float, *, hold: bool = False) -> None:
        own = "FlexibilityResidual"
        self.B, self.T = _positive(own, "B (motor inertia)", B), _positive(own, "period", period)
        self.K_I = _positive(own, "K_I", K_I, " (the residual is the filter K_I/(s + K_I) of tau_e)")
        if not (math.isfinite(D) and D >= 0):
            raise EstimatorError(f"{own}: D (motor damping) must be finite and >= 0, got {D!r}")
        self.D, self.hold = float(D), hold
        den = 2 + self.T * self.K_I
        self.a, self.b = (2 - self.T * self.K_I) / den, 2 / den
        self.reset()

    def reset(self) -> None:
        self.started, self.integral, self.tau_prev, self.r_prev, self.value = False, 0.0, 0.0, 0.0, 0.0

    def _next(self, tau: float, theta: float, dtheta: float) -> tuple[float, float, float, float]:
        """The new (integral, r, value, tau), the residual untouched."""
        integral, value = self.integral, self.value
        if self.started:
            w = (tau if self.hold else (tau + self.tau_prev) / 2) * self.T
            integral += w
        r = self.K_I * (self.B * dtheta + self.D * theta - integral)
        if self.started:
            value = self.a * value + self.b * (r - self.r_prev)
        return integral, r, value, float(tau)

    @staticmethod
    def check(owner: str, nxt, inputs, which: str = "") -> None:
        check_result(owner, f"residual (9.3){which}", inputs,
                     **dict(zip(("momentum integral", "filter input", "residual"), nxt[:3])))

    def commit(self, nxt) -> None:
        self.integral, self.r_prev, self.value, self.tau_prev = nxt
        self.started = True

    def update(self, tau: float, theta: float, dtheta: float) -> float:
        """One sample; refused (EstimatorError, the residual unchanged) if an input or the result is not finite."""
        _finite("FlexibilityResidual", "input (tau, theta, dtheta)", (tau, theta, dtheta))
        with quiet():
            nxt = self._next(tau, theta, dtheta)
        self.check("FlexibilityResidual", nxt, f"(tau, theta, dtheta) = ({tau!r}, {theta!r}, {dtheta!r})")
        self.commit(nxt)
        return self.value


class SecondOrderResidual:
    """Second-order residual (9.4)-(9.5) from motor positions only: r'' = K_1 (tau_e - r) - K_2 r', i.e.
    r = K_1 / (s^2 + K_2 s + K_1) [(B s^2 + D s) theta - tau], discretized with Tustin. It starts at 0
    with the motor assumed at rest at its first position."""

    def __init__(self, B: float, D: float, K_1: float, K_2: float, period: float) -> None:
        own = "SecondOrderResidual"
        B, T = _positive(own, "B (motor inertia)", B), _positive(own, "period", period)
        K_1, K_2 = _positive(own, "K_1", K_1), _positive(own, "K_2", K_2)
        if not (math.isfinite(D) and D >= 0):
            raise EstimatorError(f"{own}: D (motor damping) must be finite and >= 0, got {D!r}")
        c = 2 / T
        a0 = c * c + K_2 * c + K_1
        self.den = np.array([-2 * c * c + 2 * K_1, c * c - K_2 * c + K_1]) / a0
        self.num_theta = K_1 * np.array([B * c * c + D * c, -2 * B * c * c, B * c * c - D * c]) / a0
        self.num_tau = -K_1 * np.array([1.0, 2.0, 1.0]) / a0
        self.reset()

    def reset(self) -> None:
        self.started, self.value = False, 0.0

    def update(self, tau: float, theta: float) -> float:
        """One sample; refused (EstimatorError, the residual unchanged) if an input or the result is not finite."""
        _finite("SecondOrderResidual", "input (tau, theta)", (tau, theta))
        if self.started:
            th, ta, rh = self.theta_h, self.tau_h, self.r_h
        else:  # past samples: at rest at the first position, r = 0
            th, ta, rh = [theta, theta], [tau, tau], [0.0, 0.0]
        nt, nu, d = self.num_theta, self.num_tau, self.den
        with quiet():
            r = (nt[0] * theta + nt[1] * th[0] + nt[2] * th[1] + nu[0] * tau + nu[1] * ta[0] + nu[2] * ta[1]
                 - d[0] * rh[0] - d[1] * rh[1])
        check_result("SecondOrderResidual", "residual (9.4)", f"(tau, theta) = ({tau!r}, {theta!r})", residual=r)
        self.theta_h, self.tau_h, self.r_h = [theta, th[0]], [tau, ta[0]], [r, rh[0]]
        self.value, self.started = r, True
        return r


class RLS:
    """Recursive least squares (9.11) with the stability factor of the enhanced RLS (9.26)-(9.28).

    c = 1 is plain RLS (a(k) = 1); 0 < c < 1 gives a(k) = (c + c rho)/(1 + c rho); `factor` fixes a
    constant a instead (Fig. 9.10). P(0) is a positive scalar (times I) or a positive definite matrix.
    """

    def __init__(self, n: int, P0, *, c: float = 1.0, factor: float | None = None, alpha0=None) -> None:
        own = "RLS"
        if not (isinstance(n, int) and n >= 1):
            raise EstimatorError(f"{own}: the number of parameters must be an integer >= 1, got {n!r}")
        P = np.asarray(P0, dtype=float)
        P = P * np.eye(n) if P.ndim == 0 else P
        if P.shape != (n, n) or not np.all(np.isfinite(P)) or not np.allclose(P, P.T):
            raise EstimatorError(f"{own}: P(0) must be a positive scalar or a symmetric ({n}, {n}) matrix")
        if np.linalg.eigvalsh(P).min() <= 0:
            raise EstimatorError(f"{own}: P(0) must be positive definite; its smallest eigenvalue is "
                                 f"{np.linalg.eigvalsh(P).min():.3g} (use e.g. P0 = 1e6 for 1e6 I)")
        if not (math.isfinite(c) and 0 < c <= 1):
            raise EstimatorError(f"{own}: the stability constant c must be in (0, 1] (1 = plain RLS), got {c!r}")
        if factor is not None and not (math.isfinite(factor) and 0 < factor <= 1):
            raise EstimatorError(f"{own}: a constant stability factor must be in (0, 1], got {factor!r}")
        self.n, self.c, self.factor, self.P0 = n, float(c), factor, P.copy()
        self.alpha0 = np.zeros(n) if alpha0 is None else np.asarray(alpha0, dtype=float).reshape(n)
        self.reset()

    def reset(self) -> None:
        self.alpha, self.P, self.a = self.alpha0.copy(), self.P0.copy(), 1.0

    def _next(self, F, y: float) -> tuple[np.ndarray, np.ndarray, float]:
        """The new (alpha, P, a), the RLS untouched."""
        PF = self.P @ F
        rho = float(F @ PF)
        eps = y - float(F @ self.alpha)
        K = PF / (1.0 + rho)
        a = self.factor if self.factor is not None else (self.c + self.c * rho) / (1.0 + self.c * rho)
        P = self.P - a * np.outer(K, PF)
        return self.alpha + a * K * eps, (P + P.T) / 2, a

    @staticmethod
    def check(owner: str, nxt, inputs, which: str = "") -> None:
        check_result(owner, f"RLS (9.11), (9.26)-(9.28){which}", inputs, parameters=nxt[0], covariance=nxt[1],
                     **{"stability factor": nxt[2]})

    def commit(self, nxt) -> None:
        self.alpha, self.P, self.a = nxt

    def update(self, F, y: float) -> np.ndarray:
        """One sample; refused (EstimatorError, alpha, P and a unchanged) if F, y or the result is not finite."""
        F = np.asarray(F, dtype=float)
        _finite("RLS", "regressor or measurement", F, y)
        with quiet():
            nxt = self._next(F, y)
        self.check("RLS", nxt, f"regressor F = {F.tolist()!r} and measurement y = {y!r}")
        self.commit(nxt)
        return self.alpha


def powers(x: float, count: int) -> np.ndarray:
    """(1, x, x^2, ..., x^(count-1)) as the products x^(e-1) x, in order (runtime/c/estimator.c does the same):
    within e - 1 roundings of x^e, and in C about 15 times cheaper than pow()."""
    return np.multiply.accumulate(np.concatenate(([1.0], np.full(count - 1, float(x)))))


class OddPolynomial:
    """tau_e = sum_{h=1..n} alpha_h phi^(2h-1) (9.14) with the stiffness and its derivatives in phi
    (9.15)-(9.16), (9.35)-(9.38)."""

    def __init__(self, n: int) -> None:
        if not (isinstance(n, int) and n >= 1):
            raise EstimatorError(f"OddPolynomial: the order n must be an integer >= 1, got {n!r}")
        self.n = n
        h = np.arange(1, n + 1)
        self.p = 2 * h - 1  # powers of phi in tau_e
        self.size = n
        # per derivative k: the factors p (p - 1) ... (p - k + 1) (exact integers), the power of each term and
        # the terms that vanish
        self._terms = []
        for k in range(4):
            coef = np.ones(n)
            for j in range(k):
                coef = coef * (self.p - j)
            self._terms.append((coef, np.maximum(self.p - k, 0), coef != 0))

    def regressor(self, phi: float) -> np.ndarray:
        return powers(phi, 2 * self.n)[self.p]

    def derivatives(self, alpha, phi: float) -> np.ndarray:
        """(tau_e, sigma, d sigma/d phi, d^2 sigma/d phi^2) at phi."""
        a, pw = np.asarray(alpha, dtype=float), powers(phi, 2 * self.n)
        out = np.zeros(4)
        for k, (coef, power, nonzero) in enumerate(self._terms):
            out[k] = float(a @ np.where(nonzero, coef * pw[power], 0.0))
        return out


class Separable:
    """Serial VSA: tau_e(theta_c, phi) = l(theta_c) h(phi) with h odd of order n and l a polynomial of
    m terms (9.18)-(9.20), re-parameterized linearly as eta_{i,j} = alpha_i beta_j (9.21)-(9.23), with
    the regressor ordered as (9.23): F = (phi, ..., phi^(2n-1), theta_c phi, ..., theta_c^(m-1) phi^(2n-1))."""

    def __init__(self, n: int, m: int) -> None:
        if not (isinstance(m, int) and m >= 1):
            raise EstimatorError(f"Separable: the order m must be an integer >= 1, got {m!r}")
        self.odd = OddPolynomial(n)
        self.n, self.m = n, m
        self.size = n * m

    def _l(self, theta_c: float) -> np.ndarray:
        return powers(theta_c, self.m)

    def regressor(self, theta_c: float, phi: float) -> np.ndarray:
        return np.kron(self._l(theta_c), self.odd.regressor(phi))

    def derivatives(self, eta, theta_c: float, phi: float) -> np.ndarray:
        """(tau_e, sigma, d sigma/d phi, d^2 sigma/d phi^2) at (theta_c, phi) (9.22), (9.24)."""
        alpha = self._l(theta_c) @ np.asarray(eta, dtype=float).reshape(self.m, self.n)
        return self.odd.derivatives(alpha, phi)


def mse_msrep(actual, estimate) -> tuple[float, float]:
    """(9.32)-(9.33): mean square error and mean square relative error in percent (no square root)."""
    a, e = np.asarray(actual, dtype=float), np.asarray(estimate, dtype=float)
    return float(np.mean((a - e) ** 2)), float(100 * np.mean(((a - e) / a) ** 2))
