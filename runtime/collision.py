"""Collision detection from encoders with the momentum residual, and reaction (thesis ch. 8).

- CompliantObstacle: a unilateral spring-damper on the link, tau_ext(t, x).
- MomentumResidual: the discrete residual at the control period (generated residual_update, 8.2, 8.5; 8.9-8.10
  per joint for an arm).
- SampledReaction: a sampled arm controller from encoder readings with that residual, and the reaction on
  detection (the set-point moved from the next sample on).
- ResidualObserver: the continuous momentum residual of an arm (8.9-8.10) as an observer of simulate(),
  integrated with the plant, optionally beside the first-order filter of tau_ext it must reproduce.
- continuous_residual / first_order_filter: the continuous-time residual along a simulated trajectory,
  r' = K_I (tau_ext - r), for analysis (both integrate the same exact first-order-hold recursion).
- CollisionReaction: feedback linearization that, once |r| exceeds the threshold, switches v1 to the
  reflex law v1 = -k_q3 q''' - k_q2 q'' - k_q1 q' + k_R r (8.7) and drops the stiffness reference
  smoothly (C^2) to a low value; the generated fbl_tracking evaluates both laws.
- collision_runs: rows of that sampled loop (encoders, residual, detection, reaction, the plant with the
  obstacle) in one C call (runtime/c/collision_loop.c, per-row plant parameters, encoders, obstacles and
  thresholds), equal to simulate(mode="sampled") with Sensors and a CollisionReaction to rounding.
The scenarios are in runtime/scenarios/collision.py.
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
from generated._support import ModelInputError

from ._compat import trapezoid
from .controllers import FeedbackLinearization, poles_to_gains
from .simulate import Observer


class CompliantObstacle:
    """tau_ext = -side * max(0, K delta + D delta side dq), delta = side (q - position) > 0 in contact.

    Hunt-Crossley damping (proportional to the penetration): the contact torque is continuous at impact.
    side = +1: the obstacle stops motion towards larger q. The obstacle only pushes (unilateral)."""

    def __init__(self, position: float, stiffness: float, damping: float = 0.0, side: int = 1) -> None:
        if stiffness <= 0 or damping < 0 or side not in (1, -1):
            raise ValueError("obstacle: stiffness must be > 0, damping >= 0 and side +1 or -1")
        self.position, self.stiffness, self.damping, self.side = float(position), float(stiffness), float(damping), side

    def torque(self, q, dq):
        """Vectorized over arrays of q and dq."""
        delta = self.side * (np.asarray(q) - self.position)
        force = np.maximum(0.0, delta * (self.stiffness + self.damping * self.side * np.asarray(dq)))
        return np.where(delta > 0, -self.side * force, 0.0)

    def __call__(self, t: float, x) -> float:
        """torque() at one state, on floats (the same operations; called at every RK4 stage)."""
        n = len(x) // 2
        delta = self.side * (float(x[0]) - self.position)
        if not delta > 0:
            return 0.0
        force = delta * (self.stiffness + self.damping * self.side * float(x[n]))
        return -self.side * (force if force > 0.0 or force != force else 0.0)  # np.maximum(0, force), NaN kept


class MomentumResidual:
    """r_k = K_I (p(x_k) - rho_k), rho_{k+1} = rho_k + T (beta(x_k, u_k) + r_k), rho_0 = p(x_0) so that r
    starts at 0 from any initial state (moving or not): the generated residual_update (8.2, 8.5; per joint for an
    arm, 8.9-8.10). A float for a 1-dof model, one value per joint for an arm. p: the parameter overrides."""

    def __init__(self, fns, K_I: float, period: float, p=None) -> None:
        if not K_I > 0:
            raise ValueError(f"residual gain K_I must be > 0 (r' = K_I (tau_ext - r) is stable only then), got {K_I}")
        if not period > 0:
            raise ValueError(f"control period must be > 0, got {period}")
        self.fns, self.K_I, self.T, self.p = fns, float(K_I), float(period), p
        self.n = dict(fns.module.FUNCTIONS["residual_update"].args)["obs"] - 2  # obs = (rho, K_I, T)
        self.obs = np.concatenate([np.zeros(self.n), [self.K_I, self.T]])

    def _out(self, r):
        return float(r[0]) if self.fns.module.FUNCTIONS["momentum"].shape == () else np.array(r)

    def reset(self, x0) -> None:
        self.obs[:self.n] = self.fns.momentum(x0, p=self.p)

    def value(self, x):
        return self._out(np.atleast_1d(self.K_I * (self.fns.momentum(x, p=self.p) - self.obs[:self.n])))

    def update(self, x, u):
        """r_k for (x_k, u_k), and advance rho to k + 1."""
        out = self.fns.residual_update(x, u, self.obs, p=self.p)
        self.obs[:self.n] = out[self.n:]
        return self._out(out[:self.n])


class SampledReaction:
    """Sampled-time arm controller (simulate mode='sampled'): u_k = law(t_k, y_k, q_d) from the measured state y_k
    (encoders through simulate's sensors), with the discrete momentum residual r_k (MomentumResidual, 8.9-8.10)
    of y_k and u_k beside it. The first sample with max |r_k| > threshold is the detection; reaction(q_k, r_k)
    (if given) then sets q_d, which acts from the next sample on (u_{k+1}). rho starts at p(y_0), so r_0 = 0.
    Keeps .log (t, r per sample); simulate() stores it in result.info["controller_log"]."""

    sampled_only = True

    def __init__(self, fns, law, q_d, K_I: float, threshold: float, period: float = 1e-3, reaction=None,
                 p=None) -> None:
        if not threshold > 0:  # NaN too
            raise ValueError(f"{fns.module.MODEL}: the detection threshold must be a number > 0 (N m; inf never "
                             f"detects), got {threshold!r}")
        self.fns, self.law, self.reaction, self.threshold = fns, law, reaction, float(threshold)
        self.residual = MomentumResidual(fns, K_I, period, p=p)
        self.q_d0 = np.array(q_d, dtype=float)
        self.reset(0.0, None)

    def reset(self, t0: float, x0) -> None:
        self.q_d, self.detected_at, self._started = self.q_d0.copy(), None, False
        self.log: dict[str, list] = {"t": [], "r": []}

    def __call__(self, t: float, y) -> np.ndarray:
        if not self._started:
            self.residual.reset(y)
            self._started = True
        r = self.residual.value(y)
        u = self.law(t, y, self.q_d)
        if self.detected_at is None and np.abs(r).max() > self.threshold:
            self.detected_at = t
            if self.reaction is not None:
                self.q_d = np.asarray(self.reaction(y[:len(self.q_d)], r), dtype=float)
        self.residual.update(y, u)
        self.log["t"].append(t)
        self.log["r"].append(r)
        return u


class ResidualObserver(Observer):
    """The continuous momentum residual (8.9-8.10) of an arm for simulate(..., observer=...): rho' = beta(x, u)
    + r with r = K_I (p(x) - rho) and rho(0) = p(x0), so r(0) = 0 and r' = K_I (tau_ext - r). With filter=True
    it also integrates y' = K_I (tau_ext - y), the first-order filter r must reproduce. Signals: residual
    (N, joints), and filtered (N, joints) with filter=True. p: the parameter overrides of the run."""

    def __init__(self, fns, K_I: float, p=None, filter: bool = False) -> None:
        if not (math.isfinite(K_I) and K_I > 0):
            raise ValueError(f"{fns.module.MODEL}: K_I must be a finite number > 0 (the residual gain in 1/s), got "
                             f"{K_I!r}")
        self.fns, self.K_I, self.p, self.filter = fns, float(K_I), p, filter
        self.n = fns.module.LINKS

    def initial(self, x0) -> np.ndarray:
        rho = self.fns.momentum(x0, p=self.p)
        return np.concatenate([rho, np.zeros(self.n)]) if self.filter else rho

    def residual(self, x, z) -> np.ndarray:
        return self.K_I * (self.fns.momentum(x, p=self.p) - z[:self.n])

    def rate(self, t, x, u, tau_ext, z) -> np.ndarray:
        r = self.residual(x, z)
        drho = self.fns.momentum_rate(x, u, p=self.p) + r
        if not self.filter:
            return drho
        return np.concatenate([drho, self.K_I * (np.asarray(tau_ext, dtype=float) - z[self.n:])])

    def signals(self, times, X, Z) -> dict:
        out = {"residual": self.K_I * (self.fns.batch("momentum", X, p=self.p) - Z[:, :self.n])}
        if self.filter:
            out["filtered"] = Z[:, self.n:]
        return out


def first_order_filter(times: np.ndarray, signal: np.ndarray, K_I: float, y0: float = 0.0) -> np.ndarray:
    """y' = K_I (signal - y), exact for a signal linear between samples."""
    y = np.empty(len(times))
    y[0] = y0
    for k in range(1, len(times)):
        h = times[k] - times[k - 1]
        e = math.exp(-K_I * h)
        a, b = signal[k - 1], signal[k]
        c = (1 - e) / (K_I * h)  # weight of the slope term
        y[k] = y[k - 1] * e + a * (1 - e) + (b - a) * (1 - c)
    return y


def continuous_residual(fns, result, K_I: float) -> np.ndarray:
    """r(t) along a simulated trajectory from the momentum and the known torques only (8.2, 8.5):
    r = K_I (p - rho), rho' = beta + r, i.e. (p - rho)' = p' - beta - K_I (p - rho); with s = p - rho,
    K_I s is the first-order filter of w = (p' - beta) = tau_ext, computed here from p and beta alone."""
    p = fns.batch("momentum", result.states)
    beta = fns.batch("momentum_rate", result.states, result.inputs)
    t = result.time
    # s' = p' - beta - K_I s: integrate exactly with p linear and beta linear between samples
    s = np.empty(len(t))
    s[0] = 0.0
    for k in range(1, len(t)):
        h = t[k] - t[k - 1]
        e = math.exp(-K_I * h)
        c = (1 - e) / (K_I * h)
        dp = (p[k] - p[k - 1]) / h
        a, b = beta[k - 1], beta[k]
        s[k] = s[k - 1] * e + (dp - a) * (1 - e) / K_I - (b - a) * (1 - c) / K_I
    return K_I * s


def smooth_drop(t: float, t0: float, start: float, end: float, duration: float) -> np.ndarray:
    """(value, first, second derivative) of a C^2 quintic from `start` at t0 to `end` at t0 + duration."""
    u = min(max((t - t0) / duration, 0.0), 1.0)
    s = 10 * u**3 - 15 * u**4 + 6 * u**5
    ds, dds = 30 * u**2 - 60 * u**3 + 30 * u**4, 60 * u - 180 * u**2 + 120 * u**3
    d = end - start
    return np.array([start + d * s, d * ds / duration, d * dds / duration**2])


class CollisionReaction:
    """Sampled-time controller: feedback linearization with the momentum residual running alongside;
    on |r| > threshold it reacts (react=True) with the reflex law (8.7) and a stiffness drop (VSAs).

    Keeps a log (time, r, detected) in .log; simulate() stores it in result.info["controller_log"]."""

    sampled_only = True

    def __init__(self, tracking: FeedbackLinearization, K_I: float, threshold: float, period: float = 1e-3, *,
                 react: bool = True, k_R: float = 50.0, reflex_poles: Sequence[complex] = (-110, -87, -23),
                 stiffness_low: float | None = None, drop_time: float = 0.2) -> None:
        if not threshold > 0:
            raise ValueError(f"detection threshold must be > 0, got {threshold}")
        self.tracking, self.fns = tracking, tracking.fns
        self.residual = MomentumResidual(self.fns, K_I, period)
        self.threshold, self.react, self.k_R, self.drop_time = float(threshold), react, float(k_R), float(drop_time)
        k = poles_to_gains(reflex_poles)  # (k_q1, k_q2, k_q3) of s^3 + k_q3 s^2 + k_q2 s + k_q1 (8.7)
        if k.shape != (3,):
            raise ValueError(f"the reflex law (8.7) needs 3 poles, got {list(reflex_poles)}")
        self.reflex_gains = np.concatenate([[0.0], k, tracking.gains[4:]])  # no position term (8.7)
        vsa = len(tracking.degrees) > 1
        if vsa and stiffness_low is None:
            raise ValueError("give stiffness_low, the stiffness to drop to after a collision (VSA)")
        self.stiffness_low = stiffness_low
        self.log: dict[str, list] = {"t": [], "r": []}
        self.detected_at: float | None = None

    def reset(self, t0: float, x0) -> None:
        self.residual.reset(x0)
        self.detected_at, self._sigma0 = None, None
        self.log = {"t": [], "r": []}

    def __call__(self, t: float, x) -> np.ndarray:
        r = self.residual.value(x)
        if self.detected_at is None and abs(r) > self.threshold:
            self.detected_at = t
            self._sigma0 = float(self.tracking.reference(t)[5]) if len(self.tracking.degrees) > 1 else None
        if self.react and self.detected_at is not None:
            ref = np.zeros(len(self.tracking.reference(t)))
            ref[4] = self.k_R * r
            if self._sigma0 is not None:
                ref[5:8] = smooth_drop(t, self.detected_at, self._sigma0, self.stiffness_low, self.drop_time)
            u = self.fns.fbl_tracking(x, ref, self.reflex_gains, p=self.tracking.p)
        else:
            u = self.tracking(t, x)
        self.residual.update(x, u)
        self.log["t"].append(t)
        self.log["r"].append(r)
        return u


def calibrate_threshold(residual: np.ndarray, factor: float = 3.0) -> float:
    """Detection threshold from a collision-free run with the sensors in place: factor x max |r|."""
    return factor * float(np.abs(residual).max())


def contact_metrics(obstacle: CompliantObstacle, result, detected_at: float | None) -> dict:
    n = len(result.state_names) // 2
    tau = obstacle.torque(result.states[:, 0], result.states[:, n])
    contact = np.flatnonzero(tau != 0)
    t = result.time
    out = {"contact_start_s": float(t[contact[0]]) if contact.size else None,
           "contact_time_s": float(contact.size * np.mean(np.diff(t))),
           "contact_torque_peak_Nm": float(np.abs(tau).max()),
           "contact_torque_integral_Nms": trapezoid(np.abs(tau), t),
           "detected_at_s": detected_at}
    if detected_at is not None and contact.size:
        out["detection_delay_s"] = detected_at - out["contact_start_s"]
        after = t >= detected_at
        out["retreat_angle_rad"] = float(result.states[after, 0].max() - result.states[-1, 0])
    return out


# ------------------------------------------------------------------------------------ the compiled loop

LOOP_SOURCES = ("collision_loop.c",)
LOOP_MAX = {"nx": 16, "nu": 8, "nref": 16}  # CL_MAX_* of collision_loop.c
LOOP_FAILS = {1: "fbl_tracking", 2: "rk4", 3: "momentum", 4: "residual_update", 5: "the contact torque tau_ext"}


class _LoopConfig(ctypes.Structure):  # cl_config of runtime/c/collision_loop.c
    _fields_ = [("rk4", ctypes.c_void_p), ("track", ctypes.c_void_p), ("residual", ctypes.c_void_p),
                ("momentum", ctypes.c_void_p), *[(k, ctypes.c_int) for k in ("nx", "nu", "nref", "ngains", "np",
                                                                             "substeps", "velocity", "react", "drop")],
                ("n", ctypes.c_long), *[(k, ctypes.c_double) for k in ("period", "K_I", "k_R", "stiffness_low",
                                                                       "drop_time", "alpha", "beta")]]


def loop_library():
    """runtime/c/collision_loop.c, compiled into the cache of the generated models on first use."""
    from generated._support import BuildError, CompilerNotFound, load_cached

    try:
        lib = load_cached("collision_loop", Path(__file__).resolve().parent / "c", LOOP_SOURCES,
                          "the compiled collision loop")
    except CompilerNotFound as exc:
        raise BuildError(f"the compiled collision loop: {exc}; set $CC, or run the Python loop "
                         "(simulate(mode='sampled') with a CollisionReaction)") from None
    if not getattr(lib, "_configured", False):
        lib.cl_sizeof.restype = ctypes.c_long
        if lib.cl_sizeof() != ctypes.sizeof(_LoopConfig):
            raise BuildError(f"the compiled collision loop: cl_config is {lib.cl_sizeof()} bytes in collision_loop.c "
                             f"but {ctypes.sizeof(_LoopConfig)} in runtime/collision.py: update _LoopConfig")
        lib.cl_runs.restype = ctypes.c_long
        lib.cl_runs.argtypes = [ctypes.c_void_p, ctypes.c_long] + [ctypes.c_void_p] * 16
        lib._configured = True
    return lib


def c_array(model: str, what: str, a, shape: tuple, dtype=np.float64, fix: str = "") -> np.ndarray:
    """a as it goes to C: refused unless of this dtype, this shape (so this size) and C-contiguous."""
    if not isinstance(a, np.ndarray) or a.dtype != dtype or a.shape != shape or not a.flags.c_contiguous:
        got = (f"{a.dtype} {a.shape}{'' if a.flags.c_contiguous else ' not C-contiguous'}"
               if isinstance(a, np.ndarray) else type(a).__name__)
        raise ModelInputError(f"{model}: {what} must be a C-contiguous {np.dtype(dtype)} array of shape {shape}, "
                              f"got {got}; {fix or 'pass np.ascontiguousarray(a, dtype=' + np.dtype(dtype).name + ')'}")
    return a


@dataclass
class CollisionRuns:
    """The compiled collision loop's rows: time (n + 1,), states (rows, n + 1, nx), inputs (rows, n + 1, nu; the
    last row the input at the final sample, never applied), residual (rows, n + 1; r_k), detected_at (rows,; NaN:
    none), errors (rows; "" where the row ran, else why it stopped; its arrays hold the samples before)."""

    time: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    residual: np.ndarray
    detected_at: np.ndarray
    errors: list


def collision_runs(tracking: FeedbackLinearization, duration: float, *, K_I: float, thresholds, period: float = 1e-3,
                   substeps: int = 1, p=None, counts=None, velocity_bandwidth: float | None = None, obstacles=None,
                   react: bool = True, k_R: float = 50.0, reflex_poles: Sequence[complex] = (-110, -87, -23),
                   stiffness_low: float | None = None, drop_time: float = 0.2) -> CollisionRuns:
    """Rows of simulate(f, duration, matched_state(tracking), CollisionReaction(tracking, K_I, threshold_i,
    period, react=..., ...), mode="sampled", period, substeps, tau_ext=obstacle_i, sensors=Sensors(counts_i,
    velocity_bandwidth, period), p=p_i) in one C call: equal to that Python loop to rounding. Per row: thresholds
    (rows,), p (rows, len(PARAMS)) or None (nominal), counts (rows, positions) of encoder counts per revolution
    (0: that position read exactly) or None (no encoders), obstacles (rows, 3) = (position, stiffness, damping)
    of a CompliantObstacle on side +1 (stiffness 0: none) or None. The controller uses tracking.p (or nominal)."""
    from generated import _support

    from .controllers import matched_state
    from .sensors import _AlphaBeta
    from .simulate import _grid

    f, mod = tracking.fns, tracking.fns.module
    name = mod.MODEL
    thr = np.atleast_1d(np.asarray(thresholds, dtype=float))
    if thr.ndim != 1 or not np.all(thr > 0):
        raise ModelInputError(f"{name}: thresholds must be one detection threshold > 0 per row (N m; inf never "
                              f"detects), got {np.asarray(thresholds).tolist()!r}")
    rows = len(thr)
    nx, nu, nref, npar, nq = len(mod.STATE), len(mod.INPUT), len(mod.REFERENCE), len(mod.PARAMS), len(mod.STATE) // 2
    if nx > LOOP_MAX["nx"] or nu > LOOP_MAX["nu"] or not 5 <= nref <= LOOP_MAX["nref"] or \
            len(mod.RELATIVE_DEGREES) > 2 or mod.FUNCTIONS["momentum"].shape != ():
        raise ModelInputError(f"{name}: the compiled collision loop takes a 1-dof model with a tracking controller "
                              f"(nx <= {LOOP_MAX['nx']}, a scalar momentum); run the Python loop for this one")
    ctl = CollisionReaction(tracking, K_I=K_I, threshold=1.0, period=period, react=react, k_R=k_R,
                            reflex_poles=reflex_poles, stiffness_low=stiffness_low, drop_time=drop_time)
    times = _grid(mod, duration, period)
    n = len(times) - 1
    if not (isinstance(substeps, (int, np.integer)) and substeps >= 1):
        raise ModelInputError(f"{name}: substeps must be an integer >= 1 (RK4 steps per period), got {substeps!r}")
    P = np.tile(f.param_vector(), (rows, 1)) if p is None else np.ascontiguousarray(p, dtype=float)
    for i, row in enumerate(P if P.shape == (rows, npar) else []):
        if why := f.parameters.problem(row):
            raise ModelInputError(f"{name}: p row {i}: {why}")
    res = np.zeros((rows, nq))
    if counts is not None:
        C = np.asarray(counts)
        if C.shape != (rows, nq) or not np.all((C == np.round(C)) & (C >= 0)):
            raise ModelInputError(f"{name}: counts must be (rows, {nq}) = ({rows}, {nq}) integers >= 0, counts per "
                                  f"revolution of the encoders on ({', '.join(mod.STATE[:nq])}) (0: none), got "
                                  f"{C.shape}")
        res = np.where(C > 0, 2 * math.pi / np.where(C > 0, C, 1), 0.0)
    velocity = velocity_bandwidth is not None
    ab = _AlphaBeta(float(velocity_bandwidth), float(period)) if velocity else None
    if velocity and not velocity_bandwidth > 0:
        raise ModelInputError(f"{name}: velocity_bandwidth must be > 0 rad/s (or None), got {velocity_bandwidth!r}")
    obs = np.zeros((rows, 3)) if obstacles is None else np.ascontiguousarray(obstacles, dtype=float)
    cfg = _LoopConfig(nx=nx, nu=nu, nref=nref, ngains=len(mod.GAINS), np=npar, substeps=int(substeps),
                      velocity=int(velocity), react=int(bool(react)), drop=int(ctl.stiffness_low is not None), n=n,
                      period=period, K_I=ctl.residual.K_I, k_R=ctl.k_R,
                      stiffness_low=ctl.stiffness_low if ctl.stiffness_low is not None else 0.0,
                      drop_time=ctl.drop_time, alpha=ab.alpha if ab else 0.0, beta=ab.beta if ab else 0.0)
    model_lib = _support.load_library(mod)
    for field_, fn in (("rk4", "rk4"), ("track", "fbl_tracking"), ("residual", "residual_update"),
                       ("momentum", "momentum")):
        setattr(cfg, field_, ctypes.cast(getattr(model_lib, f"{name}_{fn}"), ctypes.c_void_p).value)
    x0 = np.tile(matched_state(tracking), (rows, 1))
    pc = f.param_vector() if tracking.p is None else np.asarray(tracking.p, dtype=float)
    fix = "build the rows with runtime.collision.collision_runs"
    table = np.ascontiguousarray(tracking.reference(times))
    ins = [c_array(name, "times", times, (n + 1,), fix=fix),
           c_array(name, "the reference table", table, (n + 1, nref), fix=fix),
           c_array(name, "gains", np.ascontiguousarray(tracking.gains, dtype=float), (len(mod.GAINS),), fix=fix),
           c_array(name, "the reflex gains", np.ascontiguousarray(ctl.reflex_gains), (len(mod.GAINS),), fix=fix),
           c_array(name, "pc (the controller's parameters)", np.ascontiguousarray(pc), (npar,), fix=fix),
           c_array(name, "x0", x0, (rows, nx), fix=fix),
           c_array(name, "p (one parameter row per run)", P, (rows, npar),
                   fix=f"give p as (rows, {npar}) = ({rows}, {npar}) rows in PARAMS order ({', '.join(mod.PARAMS)})"),
           c_array(name, "the encoder resolutions", np.ascontiguousarray(res), (rows, nq), fix=fix),
           c_array(name, "obstacles", obs, (rows, 3),
                   fix=f"give obstacles as (rows, 3) = ({rows}, 3) rows (position, stiffness, damping)"),
           c_array(name, "thresholds", thr, (rows,), fix=fix)]
    X = np.full((rows, n + 1, nx), np.nan)
    U = np.full((rows, n + 1, nu), np.nan)
    R = np.full((rows, n + 1), np.nan)
    det = np.zeros(rows, dtype=np.dtype(ctypes.c_long))
    fail = np.zeros((rows, 2), dtype=np.dtype(ctypes.c_long))
    status = np.zeros(rows, dtype=np.dtype(ctypes.c_int))
    lib = loop_library()
    if lib.cl_runs(ctypes.addressof(cfg), rows, *(a.ctypes.data for a in ins),
                   *(a.ctypes.data for a in (X, U, R, det, fail, status))) < 0:
        raise ModelInputError(f"{name}: the compiled collision loop refused the configuration (sizes nx {nx}, nu {nu}, "
                              f"nref {nref}, n {n}, substeps {substeps}, period {period})")
    errors = []
    for i in range(rows):
        if status[i]:
            k, which = int(fail[i, 0]), LOOP_FAILS.get(int(fail[i, 1]), "?")
            errors.append(f"{name}: simulation stopped at t = {times[k]:.6g} s, state "
                          f"({', '.join(f'{s}={v:.6g}' for s, v in zip(mod.STATE, X[i, k]))}): {which} failed "
                          f"(status {int(status[i])})")
            X[i, k + 1:] = np.nan
        else:
            errors.append(_range_problem(f, times, X[i], P[i]))
    return CollisionRuns(times, X, U, R, np.where(det >= 0, times[np.maximum(det, 0)], np.nan), errors)


def _range_problem(f, times, X, p) -> str:
    """"" if the run stays inside the mechanical range with finite outputs (simulate's check), else why not."""
    mod = f.module
    margins = f.batch("range_margin", X, p=p, threads=1) if "range_margin" in mod.FUNCTIONS else None
    if margins is not None and not np.all(margins > 0):
        k = int(np.flatnonzero(~np.all(margins > 0, axis=1))[0])
        return (f"{mod.MODEL}: simulation left the mechanical range at t = {times[k]:.6g} s: "
                f"{'; '.join(mod.RANGE[j] for j in np.flatnonzero(~(margins[k] > 0)))} violated")
    try:
        ok = np.all(np.isfinite(f.batch("outputs", X, p=p, threads=1)))
    except mod.EvaluationError:
        ok = False
    return "" if ok else f"{mod.MODEL}: simulation stopped: outputs not finite"
