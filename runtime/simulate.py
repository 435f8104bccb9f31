"""simulate(): run a generated model under a controller, in continuous, sampled or compiled mode.

- continuous: the controller is evaluated at every integrator stage (scipy DOP853, tight tolerances),
  as in the thesis' simulations;
- sampled: zero-order hold at `period` (default 1 kHz), the plant integrated with fixed-step RK4
  substeps (the generated rk4), optional sensors and torque saturation, as on a real controller;
- compiled: the same as sampled for the generated tracking controller, looped in C (rollout); the plant
  takes simulate()'s p, the controller its own, as in sampled mode.

Before a run, every argument is checked (ModelInputError, naming the argument, the expected form and
the fix): x0, p and tau_ext finite, x0 inside the mechanical range, the output times finite and
increasing in [0, t_final], durations, period, substeps and tolerances in range. During a run, every
value is checked as well: a non-finite controller output or tau_ext, a non-finite or failed model
evaluation, a singular A(x) or a state leaving the mechanical range stops it with a SimulationError
that names the time, the state and the cause; its .result holds what was computed.
"""

from __future__ import annotations

import csv
import math
import time as _time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np
from scipy.integrate import DOP853

from .controllers import FeedbackLinearization, parameter_vector
from .sensors import Sensors, torque_limits

MODES = ("continuous", "sampled", "compiled")


class SimulationError(RuntimeError):
    """A run stopped: .time and .state where it failed, .result the trajectory up to there."""

    def __init__(self, message: str, time: float, state: np.ndarray, result: "SimulationResult") -> None:
        super().__init__(message)
        self.time, self.state, self.result = time, state, result


class _Stop(Exception):
    """A non-finite value or a failed evaluation at (t, x) inside a run; each mode turns it into a
    SimulationError with its partial result (_fail)."""

    def __init__(self, cause: str, t: float, x) -> None:
        super().__init__(cause)
        self.t, self.x = float(t), np.array(x, dtype=float)


class Observer:
    """A continuous-time observer integrated beside the plant by simulate(..., observer=...): state z (size,)
    with z(0) = initial(x0) and z' = rate(t, x, u, tau_ext, z). sample(t, x, z) is called at each output time
    after the integration reached it; it may change the controller (a reaction) and then returns True.
    signals(times, X, Z) gives the named arrays stored in result.signals. Subclass it, or duck-type it."""

    def initial(self, x0) -> np.ndarray:
        raise NotImplementedError

    def rate(self, t: float, x, u, tau_ext, z) -> np.ndarray:
        raise NotImplementedError

    def sample(self, t: float, x, z) -> bool:
        return False

    def signals(self, times, X, Z) -> dict:
        return {}


def signal_unit(name: str) -> str:
    """The SI unit of a signal named by the project's conventions (t, q, theta1, dq, tau1, tau_e1, sigma_d, r_e1,
    y_sigma, ...), "" for a dimensionless or unknown one."""
    n = name.removeprefix("y_")
    if n == "t" or n.endswith("_s"):
        return "s"
    if n.startswith("sigma") or n.startswith("stiffness"):
        return "N m/rad"
    if n.startswith(("tau", "r_e", "residual")) or n == "r" or (n.startswith("r_") and n[2:].isdigit()):
        return "N m"
    if n.startswith(("dq", "dtheta", "dphi")):
        return "rad/s"
    if n.startswith(("q", "theta", "phi")):
        return "rad"
    if n in ("V", "lyapunov"):
        return "J"
    return ""


def with_unit(name: str) -> str:
    """A CSV header: the name and, where known, its unit in brackets ("q [rad]")."""
    unit = signal_unit(name)
    return f"{name} [{unit}]" if unit else name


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
            w.writerow([with_unit(h) for h in header])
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
    observer: "Observer | None" = None,
) -> SimulationResult:
    """Simulate `model` (a name, a generated module or loaded functions) from x0.

    controller: None (zero torque), a callable u = controller(t, x), or a FeedbackLinearization;
    tau_ext: None, a constant or a callable tau_ext(t, x) [N m] on the link (one per joint for an arm: a
    sequence, or a callable returning one); timepts: output times of a
    continuous run (default every `period` up to t_final); rtol, atol, max_step: of the continuous
    integrator (max_step keeps it from stepping over short input pulses). In sampled and compiled modes the output times
    are the control instants k * period, and inputs[k] is the torque held over [t_k, t_k+1).
    observer (continuous runs): a state z integrated with x, z' = observer.rate(t, x, u, tau_ext, z), e.g. the
    momentum residual (8.9); observer.sample(t, x, z) runs at each output time (True: the controller changed
    there, the integration restarts from it); observer.signals(times, X, Z) become result.signals.
    """
    fns = _resolve(model, backend)
    mod = fns.module
    bad_input = mod.ModelInputError
    if mode not in MODES:
        raise bad_input(f"{mod.MODEL}: mode must be one of {MODES}, got {mode!r}")
    x0 = _initial_state(fns, x0)
    pv = parameter_vector(fns, p)
    if pv is not None and (why := fns.parameters.problem(pv)):  # by name, before any function sees p
        raise bad_input(f"{mod.MODEL}: {why}; pass a valid value in p (nominal values in {mod.MODEL}.PARAMS)")
    _inside_range(fns, x0, pv)
    period = _positive(mod, "period", period, "the control period in s, e.g. 1e-3")
    for name, value in (("rtol", rtol), ("atol", atol)):
        _positive(mod, name, value, "a tolerance of the continuous integrator, e.g. 1e-12")
    if not _number(max_step) > 0:
        raise bad_input(f"{mod.MODEL}: max_step must be > 0 (np.inf for no limit), got {max_step!r}")
    if not (isinstance(substeps, (int, np.integer, float)) and float(substeps).is_integer() and substeps >= 1) \
            or isinstance(substeps, bool):
        raise bad_input(f"{mod.MODEL}: substeps must be an integer >= 1, got {substeps!r}: the number of RK4 "
                        "steps of the plant per control period")
    if observer is not None and mode != "continuous":
        raise bad_input(f"{mod.MODEL}: an observer is integrated with the plant in continuous runs; give "
                        "mode='continuous' (a sampled controller keeps its own discrete-time observer)")
    if mode == "continuous":
        if sensors is not None:
            raise bad_input(f"{mod.MODEL}: sensors apply to sampled runs (mode='sampled'), not continuous ones")
        times = _grid(mod, t_final, period) if timepts is None else _output_times(mod, timepts, t_final)
    else:
        if timepts is not None:
            raise bad_input(f"{mod.MODEL}: a {mode} run outputs at the control instants; give t_final and period")
        times = _grid(mod, t_final, period)
    ext = _external(mod, tau_ext)
    limits = torque_limits(mod.MODEL, mod.INPUT, torque_limit)
    if isinstance(controller, FeedbackLinearization):
        if controller.fns.module is not mod:
            raise bad_input(f"controller is for {controller.model}, the model is {mod.MODEL}")
        if validate:
            controller.validate(times)
    if getattr(controller, "sampled_only", False) and mode == "continuous":
        raise bad_input(f"{mod.MODEL}: {type(controller).__name__} keeps discrete-time state (a residual at the "
                        "control period): run it with mode='sampled'")
    if hasattr(controller, "reset"):
        controller.reset(times[0], x0)
    t0 = _time.perf_counter()
    run = {"continuous": _continuous, "sampled": _sampled, "compiled": _compiled}[mode]
    info = {"mode": mode, "backend": fns.backend, "model": mod.MODEL}
    if observer is not None:
        info["observer"] = observer
    try:
        X, U, sat, table = run(fns, times, x0, controller, pv, ext, period, int(substeps), sensors, limits,
                               (rtol, atol, max_step), info)
    except SimulationError as exc:
        info.pop("observer", None)
        exc.result.info.update(info, wall_time_s=_time.perf_counter() - t0, failed=str(exc))
        raise
    info["wall_time_s"] = _time.perf_counter() - t0
    if hasattr(controller, "log"):
        info["controller_log"] = {k: np.asarray(v) for k, v in controller.log.items()}
    Z = info.pop("observer_states", None)
    info.pop("observer", None)
    result = _result(fns, times, X, U, controller, info, sat, pv, table)
    if observer is not None:
        result.signals.update(observer.signals(result.time, result.states, Z[:len(result.time)]))
    _check_range(fns, result, pv)
    return result


def _bad_entries(arg: str, names, values) -> str:
    """'arg[j] (name) = value' for each non-finite entry, as the generated functions name them."""
    v = np.ravel(values)
    return ", ".join(f"{arg}[{j}] ({names[j]}) = {v[j]}" for j in np.flatnonzero(~np.isfinite(v)))


def _initial_state(fns, x0) -> np.ndarray:
    mod = fns.module
    form = f"shape ({len(mod.STATE)},) in the order ({', '.join(mod.STATE)})"
    if x0 is None:
        raise mod.ModelInputError(f"{mod.MODEL}: x0 is required, {form}")
    try:
        x0 = np.array(x0, dtype=float)
    except (TypeError, ValueError):
        raise mod.ModelInputError(f"{mod.MODEL}: x0 must be numbers, {form}; got {x0!r}") from None
    if x0.shape != (len(mod.STATE),):
        raise mod.ModelInputError(f"{mod.MODEL}: x0 must have {form}, got {x0.shape}")
    if not np.all(np.isfinite(x0)):
        bad = ", ".join(f"{n} = {v}" for n, v in zip(mod.STATE, x0) if not np.isfinite(v))
        raise mod.ModelInputError(f"{mod.MODEL}: x0 is not finite: {bad}; give a finite initial state ({form})")
    return x0


def _inside_range(fns, x0, pv) -> None:
    """Refuse an x0 outside the mechanical range (range_margin(x0) > 0 for each limit in RANGE)."""
    mod = fns.module
    if "range_margin" not in mod.FUNCTIONS:
        return
    try:
        margins = fns.range_margin(x0, p=pv)
    except mod.EvaluationError as exc:
        raise mod.ModelInputError(f"{mod.MODEL}: the mechanical range cannot be evaluated at x0: {exc}") from None
    bad = np.flatnonzero(~(margins > 0))
    if bad.size:
        which = "; ".join(f"{mod.RANGE[j]} (margin {margins[j]:.3g})" for j in bad)
        raise mod.ModelInputError(
            f"{mod.MODEL}: x0 is outside the mechanical range: {which} at x0 = ({_state_text(mod, x0)}); start "
            f"inside it (e.g. NOMINAL_STATE = {mod.NOMINAL_STATE})")


def _number(value) -> float:
    """value as a float; NaN for anything that is not a number (a string, a bool, None, an array)."""
    if isinstance(value, (str, bool)):
        return math.nan
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def _positive(mod, name: str, value, what: str) -> float:
    v = _number(value)
    if not (math.isfinite(v) and v > 0):
        raise mod.ModelInputError(f"{mod.MODEL}: {name} must be a finite number > 0, got {value!r} ({what})")
    return v


def _grid(mod, t_final, period: float) -> np.ndarray:
    """Every period from 0 to t_final, which must be a whole number of periods."""
    if t_final is None:
        raise mod.ModelInputError(f"{mod.MODEL}: give t_final (the duration in s, a finite number > 0) or timepts")
    t_final = _positive(mod, "t_final", t_final, "the duration in s")
    n = round(t_final / period)
    if n < 1:
        raise mod.ModelInputError(f"{mod.MODEL}: t_final = {t_final:g} s is shorter than one period "
                                  f"(period = {period:g} s); give t_final >= period")
    if abs(n * period - t_final) > 1e-9 * t_final:
        raise mod.ModelInputError(f"{mod.MODEL}: t_final = {t_final:g} s is not a whole number of periods "
                                  f"(period = {period:g} s); give t_final = n * period, e.g. {n * period:g}")
    return np.arange(n + 1) * period


def _output_times(mod, timepts, t_final) -> np.ndarray:
    """timepts as finite, strictly increasing times in [0, t_final] (t_final optional)."""
    bad_input, what = mod.ModelInputError, f"{mod.MODEL}: timepts"
    try:
        t = np.array(timepts, dtype=float)
    except (TypeError, ValueError):
        t = None
    if t is None or t.ndim != 1:
        raise bad_input(f"{what} must be a 1-D sequence of numbers (the output times in s, e.g. "
                        f"np.linspace(0, T, n)), got {timepts!r}")
    if len(t) < 2:
        raise bad_input(f"{what} must hold at least two times (the start and the end), got {len(t)}")
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise bad_input(f"{what}[{bad[0]}] = {t[bad[0]]} is not finite; give finite output times")
    down = np.flatnonzero(np.diff(t) <= 0)
    if down.size:
        i = int(down[0])
        raise bad_input(f"{what} must be strictly increasing: timepts[{i + 1}] = {t[i + 1]:g} <= timepts[{i}] = "
                        f"{t[i]:g}; sort them and drop repeated times (np.unique)")
    if t[0] < 0:
        raise bad_input(f"{what}[0] = {t[0]:g} is before 0: the run starts at timepts[0] >= 0")
    if t_final is not None:
        t_final = _positive(mod, "t_final", t_final, "the duration in s")
        late = np.flatnonzero(t > t_final * (1 + 1e-12))
        if late.size:
            raise bad_input(f"{what}[{late[0]}] = {t[late[0]]:g} is after t_final = {t_final:g} s; give output "
                            "times in [0, t_final] (or leave t_final out)")
    return t


def _external(mod, tau_ext):
    """tau_ext as a callable (t, x) -> a float (1-dof) or one torque per joint (an arm's dynamics take LINKS),
    refused up front when a constant is not finite; a callable's non-finite value stops the run (_Stop)."""
    links = dict(mod.FUNCTIONS["dynamics"].args)["tau_ext"]
    if tau_ext is None:
        return None
    names = ("tau_ext",) if links == 1 else tuple(f"tau_ext_{i}" for i in range(1, links + 1))

    def checked(v, t=None, x=None):
        if links == 1 and type(v) is float and math.isfinite(v):  # the common case, fast
            return v
        try:
            v = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            v = np.full((0,), np.nan)
        shapes = [(links,)] if links > 1 else [()] if t is None else [(), (1,)]  # as the dynamics take it
        if v.shape not in shapes:
            if links > 1:
                msg = f"tau_ext must give one torque per joint, shape ({links},), got {v.shape}"
            elif t is None:
                msg = f"tau_ext must be a number or a callable tau_ext(t, x), got {tau_ext!r}"
            else:
                msg = f"tau_ext(t, x) must return a number, got shape {v.shape}"
            raise mod.ModelInputError(f"{mod.MODEL}: {msg}")
        if not all(map(math.isfinite, v.ravel().tolist())):
            bad = _bad_entries("tau_ext", names, v)
            if t is None:
                raise mod.ModelInputError(f"{mod.MODEL}: tau_ext is not finite: {bad}; give a finite torque [N m] "
                                          "or a callable tau_ext(t, x)")
            raise _Stop(f"tau_ext(t, x): input is not finite: {bad}", t, x)
        return float(v.reshape(())) if links == 1 else v

    if callable(tau_ext):
        return lambda t, x: checked(tau_ext(t, x), t, x)
    const = checked(tau_ext)
    return lambda t, x: const


def _saturate(u: np.ndarray, limits):
    if limits is None:
        return u, 0
    flags = int(sum(1 << j for j in range(len(u)) if abs(u[j]) > limits[j]))
    return (np.clip(u, -limits, limits), flags) if flags else (u, 0)


def _result(fns, times, X, U, controller, info, sat, pv, table=None) -> SimulationResult:
    mod = fns.module
    n = len(X)
    times = times[:n]
    refs, ref_names = None, ()
    if isinstance(controller, FeedbackLinearization):
        refs = table[:n].copy() if table is not None else controller.reference(times)
        ref_names = mod.REFERENCE
    if sat is not None:
        sat = np.asarray(sat[:n])
        hit = np.flatnonzero(sat)
        info["saturation"] = {
            "samples": int(hit.size),
            "first_time": float(times[hit[0]]) if hit.size else None,
            "per_input": {u: int(np.count_nonzero(sat & (1 << j))) for j, u in enumerate(mod.INPUT)},
        }
    return SimulationResult(mod.MODEL, times, X, U[:n], _outputs(fns, X, pv), refs, mod.STATE, mod.INPUT, mod.OUTPUT,
                            ref_names, info)


def _outputs(fns, X, pv) -> np.ndarray:
    """y = h(x) on each row; NaN in a row where h cannot be evaluated (a state beyond the mechanical range,
    which _check_range reports, or the last state of a failed run)."""
    mod = fns.module
    try:  # one thread: X was just written by this thread (a second one costs more than it saves at 5,000 rows)
        return fns.batch("outputs", X, p=pv, threads=1) if len(X) else np.zeros((0, len(mod.OUTPUT)))
    except mod.EvaluationError:
        Y = np.full((len(X), len(mod.OUTPUT)), np.nan)
        for i, x in enumerate(X):
            try:
                Y[i] = fns.outputs(x, p=pv)
            except mod.EvaluationError:
                pass
        return Y


def _nearest_limit(fns, x, pv) -> str:
    """The mechanical limit closest to x, for error messages ('' if the model has none)."""
    mod = fns.module
    if "range_margin" not in mod.FUNCTIONS:
        return ""
    try:
        margins = fns.range_margin(x, p=pv)
    except mod.EvaluationError:
        return ""
    j = int(np.argmin(margins))
    return f"; nearest mechanical limit: {mod.RANGE[j]} (margin {margins[j]:.3g})"


def _fail(fns, times, X, U, controller, info, sat, pv, stop: _Stop) -> SimulationError:
    """The SimulationError of a run stopped by `stop`; X, U: the samples computed before it."""
    mod = fns.module
    partial = _result(fns, times, X, U, controller, dict(info), sat, pv)
    where = f"t = {stop.t:.6g} s, state ({_state_text(mod, stop.x)})"
    return SimulationError(f"{mod.MODEL}: simulation stopped at {where}: {stop}{_nearest_limit(fns, stop.x, pv)}",
                           stop.t, stop.x, partial)


def _check_range(fns, result: SimulationResult, pv) -> None:
    """A completed run must stay inside the mechanical range, with finite outputs."""
    mod = fns.module
    if not len(result.time):
        return
    margins = (fns.batch("range_margin", result.states, p=pv, threads=1) if "range_margin" in mod.FUNCTIONS
               else np.ones((len(result.time), 1)))
    bad = np.flatnonzero(~np.all(margins > 0, axis=1) | ~np.all(np.isfinite(result.outputs), axis=1))
    if bad.size:
        k = int(bad[0])
        which = [mod.RANGE[j] for j in np.flatnonzero(~(margins[k] > 0))]
        cause = f"{'; '.join(which)} violated" if which else \
            f"outputs not finite: {_bad_entries('y', mod.OUTPUT, result.outputs[k])}"
        raise SimulationError(
            f"{mod.MODEL}: simulation {'left the mechanical range' if which else 'stopped'} at t = "
            f"{result.time[k]:.6g} s, state "
            f"({_state_text(mod, result.states[k])}): {cause}",
            float(result.time[k]), result.states[k].copy(), result.head(max(k, 1)))


def _control(mod, u, t, x, limits):
    """A controller's output at (t, x) as (nu,) floats, saturated, and the saturation flags. A wrong shape is
    refused; a non-finite entry stops the run (before saturation, which would clip inf to the limit)."""
    nu = len(mod.INPUT)
    try:
        u = np.asarray(u, dtype=float)
    except (TypeError, ValueError):
        raise mod.ModelInputError(f"{mod.MODEL}: controller(t, x) must return numbers, got {u!r}") from None
    if u.shape != (nu,):
        if u.size != nu or u.ndim > 1:
            raise mod.ModelInputError(f"{mod.MODEL}: controller(t, x) must return {nu} torques "
                                      f"({', '.join(mod.INPUT)}), got shape {u.shape}")
        u = u.reshape(nu)
    if not all(map(math.isfinite, u.tolist())):  # the fastest test for a few entries
        raise _Stop(f"controller(t, x): input is not finite: {_bad_entries('u', mod.INPUT, u)}", t, x)
    return _saturate(u, limits)


def _inputs_at(mod, controller, times, X, limits, sat, safe=False):
    """u at each output sample (continuous mode), after saturation; safe: NaN where the controller fails."""
    U = np.zeros((len(X), len(mod.INPUT)))
    if controller is None:
        return U
    for i, x in enumerate(X):
        try:
            U[i], sat[i] = _control(mod, controller(times[i], x), times[i], x, limits)
        except Exception:  # noqa: BLE001 - the partial result of a failed run survives a failing controller
            if not safe:
                raise
            U[i] = np.nan
    return U


def _continuous(fns, times, x0, controller, pv, ext, period, substeps, sensors, limits, tolerances, info):
    rtol, atol, max_step = tolerances
    mod = fns.module
    zero = np.zeros(len(mod.INPUT))
    dyn = fns.dynamics
    has_range = "range_margin" in mod.FUNCTIONS
    evals, rejected = [0], [None]
    obs = info.get("observer")
    nx = len(x0)
    z0 = np.zeros(0) if obs is None else np.asarray(obs.initial(x0), dtype=float).ravel()
    y0 = np.concatenate([x0, z0])
    nan = np.full(len(y0), np.nan)

    def beyond_range(x) -> bool:
        if not np.all(np.isfinite(x)):
            return True
        try:
            return has_range and not np.all(fns.range_margin(x, p=pv) > 0)
        except mod.EvaluationError:
            return True

    def rhs(t, y):
        # Every value is checked: a non-finite controller output, tau_ext or derivative stops the run. At the
        # first evaluation a NaN would give the integrator a NaN step size, and it would never finish. Only a
        # trial stage that an adaptive step put beyond the mechanical range (never x0, checked to be inside)
        # is rejected instead, by a NaN derivative: the integrator then shrinks its finite step (by >= 5x).
        evals[0] += 1
        x = y[:nx]
        try:
            u = zero if controller is None else _control(mod, controller(t, x), t, x, limits)[0]
            te = 0.0 if ext is None else ext(t, x)
            dx = dyn(x, u, p=pv, tau_ext=te)
        except (_Stop, mod.EvaluationError) as exc:
            if beyond_range(x):
                rejected[0] = exc
                return nan
            if isinstance(exc, _Stop):
                raise
            raise _Stop(str(exc), t, x) from exc
        return dx if obs is None else np.concatenate([dx, obs.rate(t, x, u, te, y[nx:])])

    X = np.full((len(times), nx), np.nan)
    Z = np.full((len(times), len(z0)), np.nan)
    X[0], Z[0] = x0, z0
    sat = np.zeros(len(times), dtype=np.int64)
    U_live = np.zeros((len(times), len(mod.INPUT))) if obs is not None else None
    idx = 1

    def record_input(i):  # with an observer the controller may change during the run: u where it was used
        if U_live is not None and controller is not None:
            U_live[i], sat[i] = _control(mod, controller(times[i], X[i]), times[i], X[i], limits)

    try:
        record_input(0)
        if obs is not None and obs.sample(times[0], x0, z0):
            record_input(0)
        solver = DOP853(rhs, times[0], y0, times[-1], rtol=rtol, atol=atol, max_step=max_step)
        while solver.status == "running":
            message = solver.step()
            if solver.status == "failed":
                last = f"; last failure: {rejected[0]}" if rejected[0] else ""
                raise _Stop(f"integrator failed: {message}{last}", solver.t, solver.y[:nx])
            dense = solver.dense_output()
            restart = False
            while idx < len(times) and times[idx] <= solver.t:
                y = dense(times[idx])
                X[idx], Z[idx] = y[:nx], y[nx:]
                record_input(idx)
                restart = obs is not None and bool(obs.sample(times[idx], X[idx], Z[idx]))
                idx += 1
                if restart:  # the controller changed at times[idx - 1]: integrate on from there
                    break
            if has_range and not np.all(fns.range_margin(solver.y[:nx], p=pv) > 0):
                break  # reported with the output samples by _check_range
            if restart and idx < len(times):
                solver = DOP853(rhs, times[idx - 1], np.concatenate([X[idx - 1], Z[idx - 1]]), times[-1], rtol=rtol,
                                atol=atol, max_step=max_step)
        X = X[:idx]
        U = _inputs_at(mod, controller, times, X, limits, sat) if U_live is None else U_live[:idx]
    except _Stop as stop:
        info["rhs_evaluations"] = evals[0]
        U = _inputs_at(mod, controller, times, X[:idx], limits, sat, safe=True)
        raise _fail(fns, times, X[:idx], U, controller, info, sat, pv, stop) from stop
    info["rhs_evaluations"] = evals[0]
    info["observer_states"] = Z[:idx]
    return X, U, sat if limits is not None else None, None


def _law(controller, times):
    """(u_k = law(k, x), reference table or None) for a sampled run."""
    if controller is None:
        return None, None
    if isinstance(controller, FeedbackLinearization):
        return controller.law(times)
    return (lambda k, x: controller(times[k], x)), None


def _sampled(fns, times, x0, controller, pv, ext, period, substeps, sensors, limits, tolerances, info):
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
                u, sat[k] = _control(mod, law(k, measure(x) if measure is not None else x), times[k], x, limits)
            U[k] = u
            if ext is None:
                for st in steps:
                    x = rk4(x, u, st, p=pv)
            else:
                for s in range(substeps):
                    x = rk4(x, u, one, p=pv, tau_ext=ext(times[k] + s * h, x))
            X[k + 1] = x
    except (_Stop, mod.EvaluationError) as exc:
        stop = exc if isinstance(exc, _Stop) else _Stop(str(exc), times[k], X[k])
        raise _fail(fns, times, X[:k + 1], U[:k + 1], controller, info, sat, pv, stop) from exc
    U[n] = _final_input(mod, law, n, times[n], X[n], measure, limits)
    info["control_period_s"], info["substeps"] = period, substeps
    return X, U, sat if limits is not None else None, table


def _final_input(mod, law, n, t, x, measure, limits):
    """The input at the last sample (computed, never applied): NaN where the controller fails there."""
    if law is None:
        return np.zeros(len(mod.INPUT))
    try:
        return _control(mod, law(n, measure(x) if measure else x), t, x, limits)[0]
    except Exception:  # noqa: BLE001 - the last sample's input is informative only
        return np.full(len(mod.INPUT), np.nan)


def _compiled(fns, times, x0, controller, pv, ext, period, substeps, sensors, limits, tolerances, info):
    mod = fns.module
    if not isinstance(controller, FeedbackLinearization) or ext is not None or sensors is not None:
        raise mod.ModelInputError(f"{mod.MODEL}: mode='compiled' runs the generated tracking controller "
                                  "(FeedbackLinearization) without sensors or tau_ext; use mode='sampled' otherwise")
    if fns.backend != "c" or substeps > 16:
        raise mod.ModelInputError(f"{mod.MODEL}: mode='compiled' needs the C backend and substeps in 1..16, got "
                                  f"backend {fns.backend!r}, substeps {substeps}; use mode='sampled' otherwise")
    law, table = controller.law(times)
    umax = np.zeros(len(mod.INPUT)) if limits is None else limits
    n = len(times) - 1
    try:  # the plant with simulate()'s p, the controller with its own (model mismatch where they differ)
        roll = fns.rollout(x0, table[:-1], controller.gains, [period / substeps, substeps], umax=umax, p=pv,
                           pc=fns.param_vector() if controller.p is None else controller.p)
    except mod._support.RolloutError as exc:
        k = exc.step
        X, U = exc.result.states[:k + 1], np.vstack([exc.result.inputs[:k], np.full((1, len(mod.INPUT)), np.nan)])
        sat = np.append(exc.result.saturated[:k], 0)
        raise _fail(fns, times, X, U, controller, info, sat, pv, _Stop(str(exc), times[k], X[k])) from exc
    U = np.vstack([roll.inputs, _final_input(mod, law, n, times[n], roll.states[n], None, limits)])
    info["control_period_s"], info["substeps"] = period, substeps
    return roll.states, U, np.append(roll.saturated, 0) if limits is not None else None, table
