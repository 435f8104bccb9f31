"""simulate(): run a generated model under a controller, in continuous, sampled or compiled mode.

- continuous: the controller is evaluated at every integrator stage (scipy DOP853, tight tolerances),
  as in the thesis' simulations;
- sampled: zero-order hold at `period` (default 1 kHz), the plant integrated with fixed-step RK4
  substeps (the generated rk4), optional sensors and torque saturation, as on a real controller;
- compiled: the same as sampled for the generated tracking controller, looped in C (rollout).

A run stops at a non-finite state, a singular A(x) or a state leaving the mechanical range with a
SimulationError that names the time, the state and the cause; its .result holds what was computed.
"""

from __future__ import annotations

import csv
import time as _time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np
from scipy.integrate import DOP853

from .controllers import FeedbackLinearization
from .sensors import Sensors, torque_limits

MODES = ("continuous", "sampled", "compiled")


class SimulationError(RuntimeError):
    def __init__(self, message: str, time: float, state: np.ndarray, result: "SimulationResult") -> None:
        super().__init__(message)
        self.time, self.state, self.result = time, state, result


@dataclass
class SimulationResult:
    """Trajectories on the output times: .time (N,), .states (N, nx), .inputs (N, nu), .outputs (N, ny)
    (sigma included for VSAs), .references (N, nref) for the tracking controller (or set by a scenario whose
    controller is a plain callable), .signals: further named arrays (N,) or (N, k) that a scenario computed on
    the same times (e.g. a residual per joint), written to the CSV as name or name_1..name_k; and .info."""

    model: str
    time: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    outputs: np.ndarray
    references: np.ndarray | None
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    reference_names: tuple[str, ...] = ()
    info: dict = field(default_factory=dict)
    signals: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        """A column by name: a state, an input, an output (y_q, y_sigma) or a reference."""
        for names, arr, prefix in ((self.state_names, self.states, ""), (self.input_names, self.inputs, ""),
                                   (self.output_names, self.outputs, "y_"),
                                   (self.reference_names, self.references, "")):
            for i, n in enumerate(names):
                if prefix + n == name or (not prefix and n == name):
                    return arr[:, i]
        raise KeyError(f"{self.model}: no column {name!r}; columns: {', '.join(self.columns())}")

    def columns(self) -> list[str]:
        return (["t", *self.state_names, *self.input_names, *[f"y_{n}" for n in self.output_names],
                 *self.reference_names])

    def to_csv(self, path: str | Path, extra: dict[str, np.ndarray] | None = None) -> Path:
        path = Path(path)
        blocks = [self.time[:, None], self.states, self.inputs, self.outputs]
        if self.references is not None:
            blocks.append(self.references)
        header = self.columns()
        for k, v in {**self.signals, **(extra or {})}.items():
            v = np.asarray(v, dtype=float).reshape(len(self.time), -1)
            header += [k] if v.shape[1] == 1 else [f"{k}_{i}" for i in range(1, v.shape[1] + 1)]
            blocks.append(v)
        dup = sorted({h for h in header if header.count(h) > 1})
        if dup:
            raise ValueError(f"{self.model}: CSV columns {', '.join(dup)} appear twice; rename the signals")
        data = np.hstack(blocks)
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(header)
            w.writerows(data.tolist())
        return path

    def head(self, n: int) -> "SimulationResult":
        refs = None if self.references is None else self.references[:n]
        return replace(self, time=self.time[:n], states=self.states[:n], inputs=self.inputs[:n],
                       outputs=self.outputs[:n], references=refs,
                       signals={k: np.asarray(v)[:n] for k, v in self.signals.items()})


def _resolve(model, backend: str):
    if isinstance(model, str):
        import generated

        return generated.load(model, backend)
    if hasattr(model, "FUNCTIONS") and hasattr(model, "load"):
        return model.load(backend)
    return model  # already loaded functions


def _state_text(mod, x) -> str:
    return ", ".join(f"{n}={v:.6g}" for n, v in zip(mod.STATE, np.ravel(x)))


def simulate(
    model,
    t_final: float | None = None,
    x0=None,
    controller: Callable | FeedbackLinearization | None = None,
    *,
    timepts=None,
    p=None,
    tau_ext: float | Callable | None = None,
    mode: str = "continuous",
    period: float = 1e-3,
    substeps: int = 1,
    sensors: Sensors | None = None,
    torque_limit=None,
    rtol: float = 1e-12,
    atol: float = 1e-12,
    max_step: float = np.inf,
    backend: str = "c",
    validate: bool = True,
) -> SimulationResult:
    """Simulate `model` (a name, a generated module or loaded functions) from x0.

    controller: None (zero torque), a callable u = controller(t, x), or a FeedbackLinearization;
    tau_ext: None, a constant or a callable tau_ext(t, x) [N m] on the link (one per joint for an arm: a
    sequence, or a callable returning one); timepts: output times of a
    continuous run (default every `period` up to t_final); rtol, atol, max_step: of the continuous
    integrator (max_step keeps it from stepping over short input pulses). In sampled and compiled modes the output times
    are the control instants k * period, and inputs[k] is the torque held over [t_k, t_k+1).
    """
    fns = _resolve(model, backend)
    mod = fns.module
    if mode not in MODES:
        raise ValueError(f"{mod.MODEL}: mode must be one of {MODES}, got {mode!r}")
    if x0 is None:
        raise ValueError(
            f"{mod.MODEL}: x0 is required, shape ({len(mod.STATE)},) in the order ({', '.join(mod.STATE)})")
    x0 = np.array(x0, dtype=float)
    if x0.shape != (len(mod.STATE),):
        raise ValueError(f"{mod.MODEL}: x0 must have shape ({len(mod.STATE)},) in the order ({', '.join(mod.STATE)}), "
                         f"got {x0.shape}")
    if not np.all(np.isfinite(x0)):
        raise ValueError(f"{mod.MODEL}: x0 is not finite: ({_state_text(mod, x0)})")
    if not period > 0 or not float(substeps).is_integer() or substeps < 1:
        raise ValueError(f"{mod.MODEL}: period must be > 0 and substeps a positive integer")
    if mode == "continuous":
        if sensors is not None:
            raise ValueError(f"{mod.MODEL}: sensors apply to sampled runs (mode='sampled'), not continuous ones")
        times = np.asarray(timepts, dtype=float) if timepts is not None else _grid(t_final, period)
    else:
        if timepts is not None:
            raise ValueError(f"{mod.MODEL}: a {mode} run outputs at the control instants; give t_final and period")
        times = _grid(t_final, period)
    if times.ndim != 1 or len(times) < 2 or np.any(np.diff(times) <= 0):
        raise ValueError(f"{mod.MODEL}: output times must be increasing, at least two of them")
    pv = None if p is None else fns.param_vector(p)
    limits = torque_limits(mod.MODEL, mod.INPUT, torque_limit)
    if isinstance(controller, FeedbackLinearization):
        if controller.fns.module is not mod:
            raise ValueError(f"controller is for {controller.model}, the model is {mod.MODEL}")
        if validate:
            controller.validate(times)
    if getattr(controller, "sampled_only", False) and mode == "continuous":
        raise ValueError(f"{mod.MODEL}: {type(controller).__name__} keeps discrete-time state (a residual at the "
                         "control period): run it with mode='sampled'")
    if hasattr(controller, "reset"):
        controller.reset(times[0], x0)
    ext = _external(mod, tau_ext)
    t0 = _time.perf_counter()
    run = {"continuous": _continuous, "sampled": _sampled, "compiled": _compiled}[mode]
    info = {"mode": mode, "backend": fns.backend, "model": mod.MODEL}
    try:
        X, U, sat, table = run(fns, times, x0, controller, pv, ext, period, int(substeps), sensors, limits,
                        (rtol, atol, max_step), info)
    except SimulationError as exc:
        exc.result.info.update(info, wall_time_s=_time.perf_counter() - t0, failed=str(exc))
        raise
    info["wall_time_s"] = _time.perf_counter() - t0
    if hasattr(controller, "log"):
        info["controller_log"] = {k: np.asarray(v) for k, v in controller.log.items()}
    result = _result(fns, times, X, U, controller, info, sat, table)
    _check_range(fns, result, pv)
    return result


def _external(mod, tau_ext):
    """tau_ext as a callable (t, x) -> a float (1-dof) or one torque per joint (an arm's dynamics take LINKS)."""
    links = dict(mod.FUNCTIONS["dynamics"].args)["tau_ext"]
    if tau_ext is None:
        return None
    if links == 1:
        if callable(tau_ext):
            return lambda t, x: float(tau_ext(t, x))
        if np.ndim(tau_ext) != 0:
            raise ValueError(f"{mod.MODEL}: tau_ext must be a number or a callable tau_ext(t, x), got {tau_ext!r}")
        value = float(tau_ext)
        return lambda t, x: value

    def checked(v):
        v = np.asarray(v, dtype=float)
        if v.shape != (links,):
            raise ValueError(f"{mod.MODEL}: tau_ext must give one torque per joint, shape ({links},), got {v.shape}")
        return v

    if callable(tau_ext):
        return lambda t, x: checked(tau_ext(t, x))
    const = checked(tau_ext)
    return lambda t, x: const


def _grid(t_final, period: float) -> np.ndarray:
    if t_final is None or not t_final > 0:
        raise ValueError("t_final must be > 0 (or give timepts)")
    n = int(round(t_final / period))
    return np.arange(n + 1) * period


def _saturate(u: np.ndarray, limits):
    if limits is None:
        return u, 0
    flags = int(sum(1 << j for j in range(len(u)) if abs(u[j]) > limits[j]))
    return (np.clip(u, -limits, limits), flags) if flags else (u, 0)


def _result(fns, times, X, U, controller, info, sat, table=None) -> SimulationResult:
    mod = fns.module
    n = len(X)
    times = times[:n]
    refs, ref_names = None, ()
    if isinstance(controller, FeedbackLinearization):
        refs = table[:n] if table is not None else controller.reference(times)
        ref_names = mod.REFERENCE
    Y = fns.batch("outputs", X) if n else np.zeros((0, len(mod.OUTPUT)))
    if sat is not None:
        sat = np.asarray(sat[:n])
        hit = np.flatnonzero(sat)
        info["saturation"] = {
            "samples": int(hit.size),
            "first_time": float(times[hit[0]]) if hit.size else None,
            "per_input": {u: int(np.count_nonzero(sat & (1 << j))) for j, u in enumerate(mod.INPUT)},
        }
    return SimulationResult(mod.MODEL, times, X, U[:n], Y, refs, mod.STATE, mod.INPUT, mod.OUTPUT, ref_names, info)


def _nearest_limit(fns, x) -> str:
    """The mechanical limit closest to x, for error messages ('' if the model has none)."""
    mod = fns.module
    if "range_margin" not in mod.FUNCTIONS:
        return ""
    try:
        margins = fns.range_margin(x)
    except FloatingPointError:
        return ""
    j = int(np.argmin(margins))
    return f"; nearest mechanical limit: {mod.RANGE[j]} (margin {margins[j]:.3g})"


def _fail(fns, times, X, U, controller, info, sat, k: int, t: float, x, cause: str) -> SimulationError:
    mod = fns.module
    cause += _nearest_limit(fns, x)
    partial = _result(fns, times, X[:k + 1], U[:k + 1], controller, dict(info), sat)
    return SimulationError(f"{mod.MODEL}: simulation stopped at t = {t:.6g} s, state ({_state_text(mod, x)}): {cause}",
                           t, np.array(x), partial)


def _check_range(fns, result: SimulationResult, pv) -> None:
    mod = fns.module
    if "range_margin" not in mod.FUNCTIONS or not len(result.time):
        return
    margins = fns.batch("range_margin", result.states, p=pv)
    bad = np.flatnonzero(~np.all(margins > 0, axis=1))
    if bad.size:
        k = int(bad[0])
        which = [mod.RANGE[j] for j in np.flatnonzero(~(margins[k] > 0))]
        raise SimulationError(
            f"{mod.MODEL}: simulation left the mechanical range at t = {result.time[k]:.6g} s, state "
            f"({_state_text(mod, result.states[k])}): {'; '.join(which)} violated",
            float(result.time[k]), result.states[k].copy(), result.head(max(k, 1)))


def _inputs_at(fns, controller, times, X, limits, sat):
    """u at each output sample (continuous mode), after saturation."""
    U = np.zeros((len(X), len(fns.module.INPUT)))
    if controller is None:
        return U
    for i, x in enumerate(X):
        u = np.asarray(controller(times[i], x), dtype=float)
        U[i], sat[i] = _saturate(u, limits)
    return U


def _continuous(fns, times, x0, controller, pv, ext, period, substeps, sensors, limits, tolerances, info):
    from generated._support import EvaluationError

    rtol, atol, max_step = tolerances
    mod = fns.module
    nu = len(mod.INPUT)
    zero = np.zeros(nu)
    dyn = fns.dynamics
    evals = [0]

    last_error = [None]
    nan = np.full(len(x0), np.nan)

    def rhs(t, x):
        # A trial step of the adaptive integrator may probe a stage outside the model's valid range; a
        # NaN derivative makes it reject the step and shrink it. A run that really leaves the range ends
        # with the integrator's failure, reported with this last cause.
        evals[0] += 1
        try:
            u = zero if controller is None else _saturate(np.asarray(controller(t, x), dtype=float), limits)[0]
            return dyn(x, u, p=pv, tau_ext=0.0 if ext is None else ext(t, x))
        except EvaluationError as exc:
            last_error[0] = exc
            return nan

    X = np.full((len(times), len(x0)), np.nan)
    X[0] = x0
    sat = np.zeros(len(times), dtype=np.int64)
    solver = DOP853(rhs, times[0], x0, times[-1], rtol=rtol, atol=atol, max_step=max_step)
    idx = 1
    has_range = "range_margin" in mod.FUNCTIONS
    while solver.status == "running":
        try:
            message = solver.step()
        except (EvaluationError, ValueError) as exc:
            k = idx - 1
            U = _safe_inputs(fns, controller, times, X[:idx], limits, sat)
            raise _fail(fns, times, X[:idx], U, controller, info, sat, k, solver.t, solver.y, str(exc)) from exc
        if solver.status == "failed":
            U = _safe_inputs(fns, controller, times, X[:idx], limits, sat)
            cause = f"integrator failed: {message}" + (f"; last failure: {last_error[0]}" if last_error[0] else "")
            raise _fail(fns, times, X[:idx], U, controller, info, sat, idx - 1, solver.t, solver.y, cause)
        dense = solver.dense_output()
        while idx < len(times) and times[idx] <= solver.t:
            X[idx] = dense(times[idx])
            idx += 1
        if has_range and not np.all(fns.range_margin(solver.y, p=pv) > 0):
            break  # reported with the output samples by _check_range
    info["rhs_evaluations"] = evals[0]
    X = X[:idx]
    U = _inputs_at(fns, controller, times, X, limits, sat)
    return X, U, sat if limits is not None else None, None


def _safe_inputs(fns, controller, times, X, limits, sat):
    try:
        return _inputs_at(fns, controller, times, X, limits, sat)
    except Exception:  # noqa: BLE001 - the partial result must survive a failing controller
        return np.full((len(X), len(fns.module.INPUT)), np.nan)


def _law(controller, times):
    """(u_k = law(k, x), reference table or None) for a sampled run."""
    if controller is None:
        return None, None
    if isinstance(controller, FeedbackLinearization):
        return controller.law(times)
    return (lambda k, x: controller(times[k], x)), None


def _sampled(fns, times, x0, controller, pv, ext, period, substeps, sensors, limits, tolerances, info):
    from generated._support import EvaluationError

    mod = fns.module
    n, nx, nu = len(times) - 1, len(x0), len(mod.INPUT)
    X = np.full((n + 1, nx), np.nan)
    U = np.full((n + 1, nu), np.nan)
    sat = np.zeros(n + 1, dtype=np.int64)
    X[0] = x0
    law, table = _law(controller, times)
    measure = sensors.bind(mod.MODEL, mod.STATE) if sensors is not None else None
    h = period / substeps
    chunks = [min(16, substeps - i) for i in range(0, substeps, 16)]  # rk4 takes at most 16 substeps
    steps = [np.array([h, float(c)]) for c in chunks]
    one = np.array([h, 1.0])
    rk4 = fns.rk4
    zero = np.zeros(nu)
    k = 0
    try:
        for k in range(n):
            x = X[k]
            if law is None:
                u = zero
            else:
                u = law(k, measure(x) if measure is not None else x)
                if limits is not None:
                    u, sat[k] = _saturate(u, limits)
            U[k] = u
            if ext is None:
                for st in steps:
                    x = rk4(x, u, st, p=pv)
            else:
                for s in range(substeps):
                    x = rk4(x, u, one, p=pv, tau_ext=ext(times[k] + s * h, x))
            X[k + 1] = x
    except (EvaluationError, ValueError) as exc:
        raise _fail(fns, times, X[:k + 1], U[:k + 1], controller, info, sat, k, times[k], X[k], str(exc)) from exc
    U[n] = _final_input(law, n, X[n], measure, limits, nu)
    info["control_period_s"], info["substeps"] = period, substeps
    return X, U, sat if limits is not None else None, table


def _final_input(law, n, x, measure, limits, nu):
    if law is None:
        return np.zeros(nu)
    try:
        return _saturate(np.asarray(law(n, measure(x) if measure else x)), limits)[0]
    except Exception:  # noqa: BLE001 - the last sample's input is informative only
        return np.full(nu, np.nan)


def _compiled(fns, times, x0, controller, pv, ext, period, substeps, sensors, limits, tolerances, info):
    from generated._support import RolloutError

    mod = fns.module
    if not isinstance(controller, FeedbackLinearization) or ext is not None or sensors is not None:
        raise ValueError(f"{mod.MODEL}: mode='compiled' runs the generated tracking controller "
                         "(FeedbackLinearization) without sensors or tau_ext; use mode='sampled' otherwise")
    if fns.backend != "c" or substeps > 16:
        raise ValueError(f"{mod.MODEL}: mode='compiled' needs the C backend and at most 16 substeps")
    same = (pv is None and controller.p is None) or (
        pv is not None and controller.p is not None and np.array_equal(pv, controller.p))
    if not same:
        raise ValueError(f"{mod.MODEL}: mode='compiled' uses one parameter set for plant and controller; "
                         "give the controller and simulate() the same p, or use mode='sampled'")
    law, table = controller.law(times)
    umax = np.zeros(len(mod.INPUT)) if limits is None else limits
    n = len(times) - 1
    try:
        roll = fns.rollout(x0, table[:-1], controller.gains, [period / substeps, substeps], umax=umax, p=pv)
    except RolloutError as exc:
        k = exc.step
        X, U = exc.result.states[:k + 1], np.vstack([exc.result.inputs[:k], np.full((1, len(mod.INPUT)), np.nan)])
        sat = np.append(exc.result.saturated[:k], 0)
        raise _fail(fns, times, X, U, controller, info, sat, k, times[k], X[k], str(exc)) from exc
    U = np.vstack([roll.inputs, _final_input(law, n, roll.states[n], None, limits, len(mod.INPUT))])
    info["control_period_s"], info["substeps"] = period, substeps
    return roll.states, U, np.append(roll.saturated, 0) if limits is not None else None, table
