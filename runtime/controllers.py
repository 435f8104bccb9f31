"""Feedback-linearizing tracking (6.9 with 6.15), gains from poles, and states matched to a reference."""

from __future__ import annotations

import inspect
import math
from typing import Callable, Sequence

import numpy as np
from scipy import optimize

from .references import Logistic, Reference, ReferenceInputError, StiffWhenSlow


def parameter_vector(fns, p) -> np.ndarray | None:
    """fns.param_vector(p) with every entry finite; None (the nominal parameters) stays None."""
    if p is None:
        return None
    mod = fns.module
    pv = fns.param_vector(p)
    bad = np.flatnonzero(~np.isfinite(pv))
    if bad.size:
        j = int(bad[0])
        raise mod.ModelInputError(f"{mod.MODEL}: parameter {list(mod.PARAMS)[j]!r} = {pv[j]} is not "
                                  f"finite; give finite parameters (nominal values in {mod.MODEL}.PARAMS)")
    return pv


# The default closed-loop poles of the tracking error (6.15): the thesis' VSA-II poles (Sect. 6.6).
POSITION_POLES, STIFFNESS_POLES = (-1.0, -1.0, -10.0, -10.0), (-10.0, -10.0)


def poles_to_gains(poles: Sequence[complex]) -> np.ndarray:
    """Gains (k_0, ..., k_{r-1}) with s^r + k_{r-1} s^{r-1} + ... + k_0 = prod (s - pole) (6.15).

    (-1, -1, -10, -10) -> (100, 220, 141, 22); the thesis lists them from k_3 down to k_0.
    """
    poles = np.asarray(poles, dtype=complex)
    if poles.size == 0 or np.any(poles.real >= 0):
        raise ValueError(f"closed-loop poles must all have negative real part (Hurwitz), got {poles.tolist()}")
    coeffs = np.poly(poles)
    if np.abs(coeffs.imag).max() > 1e-9 * np.abs(coeffs).max():
        raise ValueError(f"complex poles must come in conjugate pairs, got {poles.tolist()}")
    return coeffs.real[1:][::-1].copy()


def stiffness_range(fns, p=None, n: int = 61) -> tuple[float, float]:
    """(min, max) device stiffness over a grid of deflections (and theta_c): the sampling box widened by
    its width on each side, zero deflection included, inside the mechanical range (range_margin > 0)."""
    mod = fns.module
    axes = {}
    for key, (lo, hi) in mod.DOMAIN.items():
        if key in mod.DEFLECTIONS or key == "theta_c":
            w = hi - lo
            axes[key] = np.unique(np.concatenate([np.linspace(lo - w, hi + w, n), [0.0]]))
    grids = np.meshgrid(*axes.values(), indexing="ij")
    pts = {k: g.ravel() for k, g in zip(axes, grids)}
    X = np.zeros((grids[0].size, len(mod.STATE)))
    for phi, motor in mod.DEFLECTIONS.items():
        X[:, mod.STATE.index(motor)] = -pts[phi]  # q = 0, theta = -phi
    if "theta_c" in pts:
        X[:, mod.STATE.index("theta_c")] = pts["theta_c"]
    if "range_margin" in mod.FUNCTIONS:
        X = X[np.all(fns.batch("range_margin", X, p=p) > 0, axis=1)]
    sig = fns.batch("stiffness", X, p=p)
    return float(sig.min()), float(sig.max())


def holding_torques(f, x, p=None) -> np.ndarray:
    """Motor torques that keep the motors of x at rest, -B theta'' at u = 0: -tau_ei of each antagonistic motor,
    (-tau_e, psi_e) for a serial VSA, the pre-load of parameters.md; every model, 1-dof or arm. Shape (inputs,)."""
    mod = f.module
    n, npos = mod.LINKS, len(mod.STATE) // 2
    pv, names = f.parameters.vector(p), list(mod.PARAMS)
    B = np.array([pv[names.index(mod.MOTORS[m][0])] for m in mod.STATE[n:npos]])
    return -B * f.dynamics(x, np.zeros(len(mod.INPUT)), p=p)[npos + n:]


class FeedbackLinearization:
    """u = fbl_tracking(x, ref(t), gains): feedback linearization (6.9) with the linear law (6.15).

    position: q_d (C^4); stiffness: sigma_d (C^2), for VSAs only. Gains in the order of the model's
    GAINS (k_q0..k_q3[, k_sigma0, k_sigma1]), from poles unless given directly.
    """

    def __init__(
        self,
        fns,
        position: Reference,
        stiffness: Reference | None = None,
        *,
        position_poles: Sequence[complex] = POSITION_POLES,
        stiffness_poles: Sequence[complex] = STIFFNESS_POLES,
        position_gains: Sequence[float] | None = None,
        stiffness_gains: Sequence[float] | None = None,
        p=None,
    ) -> None:
        mod = fns.module
        self.fns, self.model = fns, mod.MODEL
        self.p = parameter_vector(fns, p)
        degrees = mod.RELATIVE_DEGREES
        position.require(degrees[0], f"{mod.MODEL}: position reference q_d")
        self.references = [position]
        kq = np.asarray(position_gains if position_gains is not None else poles_to_gains(position_poles), float)
        gains = [kq]
        if len(degrees) > 1:
            if stiffness is None:
                raise ReferenceInputError(f"{mod.MODEL} is a VSA: give a stiffness reference sigma_d (C^2) as well")
            stiffness.require(degrees[1], f"{mod.MODEL}: stiffness reference sigma_d")
            self.references.append(stiffness)
            ks = stiffness_gains if stiffness_gains is not None else poles_to_gains(stiffness_poles)
            gains.append(np.asarray(ks, float))
        elif stiffness is not None:
            raise ReferenceInputError(
                f"{mod.MODEL} is a SAFT: its stiffness is not controlled; drop the stiffness reference")
        for g, r, what in zip(gains, degrees, ("position", "stiffness")):
            if g.shape != (r,):
                raise ValueError(f"{mod.MODEL}: {what} gains must be {r} values (k_0..k_{r - 1}), got {g.tolist()}")
        self.gains = np.concatenate(gains)
        self.degrees = degrees

    def reference(self, t) -> np.ndarray:
        """The ref vector (REFERENCE order) at t: shape (nref,), or (len(t), nref) for an array."""
        rows = [r.derivatives(t, k) for r, k in zip(self.references, self.degrees)]
        if np.ndim(t) == 0:
            return np.concatenate(rows)
        out = np.empty((np.size(t), sum(len(r) for r in rows)))
        col = 0
        for block in rows:
            for row in block:  # column by column: much cheaper than concatenating and transposing
                out[:, col] = row
                col += 1
        return out

    def validate(self, times: np.ndarray) -> None:
        """Reject, before a run, references that are not smooth or ask for an infeasible stiffness. The costly
        parts run once: the smoothness check once per reference and time span, the stiffness range once, the
        stiffness check once per set of times."""
        what = ("position reference q_d", "stiffness reference sigma_d")
        for r, k, w in zip(self.references, self.degrees, what):
            r.check_consistent(times, k, f"{self.model}: {w}")
        passed, key = self.__dict__.setdefault("_feasible", set()), _times_key(times)
        if len(self.references) > 1 and key not in passed:
            if getattr(self, "_stiffness_range", None) is None:  # once per controller (its p is fixed)
                self._stiffness_range = stiffness_range(self.fns, self.p)
            lo, hi = self._stiffness_range
            sig = self.references[1].derivatives(times, 0)[0]
            bad = np.flatnonzero((sig <= lo) | (sig >= hi))
            if bad.size:
                i = int(bad[0])
                raise ReferenceInputError(
                    f"{self.model}: sigma_d({times[i]:.4g} s) = {sig[i]:.6g} N m/rad is outside the stiffness the "
                    f"device can reach, ({lo:.6g}, {hi:.6g}) N m/rad over its mechanical range; at the minimum "
                    f"an antagonistic device has theta1 = theta2, where A(x) is singular. Keep sigma_d inside."
                )
            passed.add(key)  # once per set of times, as the smoothness check

    def __call__(self, t: float, x) -> np.ndarray:
        return self.fns.fbl_tracking(x, self.reference(t), self.gains, p=self.p)

    def law(self, times: np.ndarray):
        """A sampled-time law u_k = law(k, x) with the references tabulated at `times` once. The table (read-only)
        is kept for the next call on the same times, as validate() keeps its checks: references are not changed
        after use."""
        times = np.asarray(times, dtype=float)
        key = _times_key(times)
        cached = getattr(self, "_table", None)
        if cached is not None and cached[0] == key:
            table = cached[1]
        else:
            table = self.reference(times)
            table.flags.writeable = False
            self._table = (key, table)
        track, gains, p = self.fns.fbl_tracking, self.gains, self.p
        return (lambda k, x: track(x, table[k], gains, p)), table


def _times_key(times) -> tuple:
    times = np.asarray(times, dtype=float)
    return times.shape, hash(times.tobytes())


def thesis_tracking(fns) -> FeedbackLinearization:
    """The rest-to-rest tracking of Sect. 6.6 (6.16, parameters.md): q_d 90 deg in 5 s; for the VSA-II
    sigma_init = 3.5 N m/rad with poles (-1, -1, -10, -10), (-10, -10); for the AwAS sigma_init = 150 N m/rad
    [A] with the thesis gains; other models the position poles only."""
    q_d = Logistic(0.0, math.pi / 2, 10.0, 4.0)
    name = fns.module.MODEL
    if name == "vsa2":
        return FeedbackLinearization(fns, q_d, StiffWhenSlow(q_d, 3.5, 0.5))
    if name == "awas":
        return FeedbackLinearization(fns, q_d, StiffWhenSlow(q_d, 150.0, 0.5), position_gains=(100, 140, 69, 14),
                                     stiffness_gains=(9, 6))
    return FeedbackLinearization(fns, q_d)


def state_from_coordinates(fns, z, guess=None, p=None, tol: float = 1e-10) -> np.ndarray:
    """The state x with linearizing_coordinates(x) = z (q, dq, ddq, dddq[, sigma, dsigma]).

    Newton-type solve (scipy hybr) from `guess` or from the nominal deflections (antagonistic devices
    keep their pre-load sign, theta1 != theta2), then from the sampling-box centre. For an arm (z in its
    COORDINATES order) the guess is required. Accepted where max |z(x) - z| <= tol max(1, |z|); stiff joints
    (K of 1e4 N m/rad: ddq and dddq carry the spring's scale) may need a larger tol.
    """
    mod = fns.module
    if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol > 0):
        raise ValueError(f"{mod.MODEL}: state_from_coordinates tol must be a finite number > 0 (a relative "
                         f"tolerance on z, default 1e-10), got {tol!r}")
    z = np.asarray(z, dtype=float)
    pv = fns.param_vector(p)
    guesses = [np.asarray(guess, float)] if guess is not None else []
    if mod.TYPOLOGY == "arm":  # an arm: the 1-dof guesses below do not apply
        if guess is None:
            raise ValueError(f"{mod.MODEL}: give a guess (e.g. runtime.scenarios.arms.matched_joint_state)")
        thetas = ()
    else:
        thetas = (mod.NOMINAL_STATE[mod.STATE.index("theta_c")],
                  sum(mod.DOMAIN["theta_c"]) / 2) if "theta_c" in mod.STATE else (None,)
    for theta_c in thetas:
        g = np.array(mod.NOMINAL_STATE, dtype=float)
        npos = len(g) // 2
        g[npos:] = z[1]
        for motor in mod.DEFLECTIONS.values():
            i = mod.STATE.index(motor)
            g[i] = z[0] + (mod.NOMINAL_STATE[i] - mod.NOMINAL_STATE[0])
        if theta_c is not None:
            g[mod.STATE.index("theta_c")], g[mod.STATE.index("dtheta_c")] = theta_c, 0.0
        g[0] = z[0]
        guesses.append(g)

    def residual(x):
        try:
            return fns.linearizing_coordinates(x, p=pv) - z
        except FloatingPointError:
            return np.full(len(z), 1e6)

    best = None
    for g in guesses:
        sol = optimize.root(residual, g, method="hybr", options={"xtol": 1e-15})
        err = np.abs(residual(sol.x)).max()
        if best is None or err < best[1]:
            best = (sol.x, err)
        if err <= tol * max(1.0, np.abs(z).max()):
            return sol.x
    raise ValueError(
        f"{mod.MODEL}: no state with linearizing coordinates z = {z.tolist()} found (best residual "
        f"{best[1]:.3g}, tol={tol:g} relative); the target may be outside the device's range (e.g. a stiffness it "
        f"cannot reach), or for stiff joints pass a larger tol"
    )


def matched_state(controller: FeedbackLinearization, t: float = 0.0, offset=None) -> np.ndarray:
    """The state whose linearizing coordinates equal the reference at t (plus `offset`, in z order)."""
    ref = controller.reference(t)
    keep, i = [], 0
    for r in controller.degrees:
        keep += list(range(i, i + r))  # drop the top derivative of each output (it is v, not a state)
        i += r + 1
    z = ref[keep] + (0.0 if offset is None else np.asarray(offset, dtype=float))
    return state_from_coordinates(controller.fns, z, p=controller.p)


class GravityCancellation:
    """u = gravity_cancellation(x, u0): the loaded joint reproduces its gravity-free twin driven by u0
    (7.12, 7.19, 7.32, 7.45). u0 is open loop, u0(t), or a controller of the twin, u0(t, x0), which
    then sees the gravity-free state x0."""

    def __init__(self, fns, u0: Callable, p=None) -> None:
        self.fns, self.u0, self.p = fns, u0, parameter_vector(fns, p)
        self.model = fns.module.MODEL
        self.last_info: dict = {}
        try:
            self._closed_loop = len(inspect.signature(u0).parameters) >= 2
        except (TypeError, ValueError):
            self._closed_loop = False

    def __call__(self, t: float, x) -> np.ndarray:
        if self._closed_loop:
            x0, _ = self.fns.gravity_free_state(x, p=self.p)
            u0 = self.u0(t, x0)
        else:
            u0 = self.u0(t)
        u, _, self.last_info = self.fns.gravity_cancellation(x, np.atleast_1d(np.asarray(u0, float)), p=self.p)
        return u


class PDGravityCancellation:
    """PD regulator with exact gravity cancellation (7.65-7.67) for SAFT joints: tau = tau_g + tau_0,
    tau_0 = K_P (q_d - theta0) - K_D dtheta0 on the gravity-free motor variables."""

    def __init__(self, fns, q_d: float, K_P: float, K_D: float, p=None) -> None:
        if "pd_regulator" not in fns.module.FUNCTIONS:
            raise ValueError(f"{fns.module.MODEL}: the PD regulator needs a SAFT with a closed-form "
                             "gravity-free state (saft_elastic, saft_cubic)")
        if not (K_P > 0 and K_D >= 0):
            raise ValueError(f"PD gains must satisfy K_P > 0, K_D >= 0 (Theorem 1), got K_P={K_P}, K_D={K_D}")
        self.fns, self.pd, self.p = fns, np.array([q_d, K_P, K_D], float), parameter_vector(fns, p)
        self.model = fns.module.MODEL

    def __call__(self, t: float, x) -> np.ndarray:
        return self.fns.pd_regulator(x, self.pd, p=self.p)

    def lyapunov(self, states: np.ndarray) -> np.ndarray:
        """V of Sect. 7.7 along a trajectory (rows of states)."""
        return self.fns.batch("lyapunov", states, np.tile(self.pd, (len(states), 1)), p=self.p)
