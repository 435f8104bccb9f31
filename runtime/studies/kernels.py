"""What one chunk of a study runs, per kind. Each returns the chunk's table: its input columns, then the
metrics, then status ("ok" | "failed") and error (why, "" where it ran) per sample; a failing sample never
stops the others.

- tracking: the feedback-linearizing tracking (6.9, 6.15) of a rest-to-rest motion (6.16), all samples of
  the chunk in one batched C rollout (ModelFunctions.rollouts, the plant's p and the controller's pc apart,
  one C call per control period in the chunk).
- collision: the chapter-8 loop (encoders with alpha-beta velocities, the discrete momentum residual, detection,
  reaction, the plant with the obstacle's contact torque) for all samples of the chunk in one call of the
  compiled loop (runtime.collision.collision_runs); the collision-free calibration of the threshold depends only
  on the encoders and the plant, so a worker computes it once per (encoders, plant), in one more call.
- estimation: the chapter-9 scenario's excitation (runtime.scenarios.estimation: the pre-loaded VSA-II, the AwAS
  lever motion) scaled per sample, its true motion by the compiled plant once per excitation (a worker caches
  it), then all samples of that excitation in one C call (runtime.c_estimator.estimation_runs): the encoders,
  the noise drawn here from each sample's seed as runtime.scenarios.estimation.measure draws it, and the C
  estimator in RESIDUAL and SENSOR modes, scored by MSREP (9.33).
The Python loops they replace stay as _collision_python and _estimation_python, their references (equal to
1e-10: tests/studies/test_compiled_kernels.py; bench/bench_loops.py).
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import replace

import numpy as np

from .base import DEFAULT_MAX_MEMORY_GIB, MAX_CHUNKS, Axis, Spec, SpecError

TEMPLATES = {
    "tracking": {"amplitude": math.pi / 2, "a": 10.0, "b": 4.0, "sigma_init": 3.5, "c_sigma": 0.5,
                 "position_poles": [-1.0, -1.0, -10.0, -10.0], "stiffness_poles": [-10.0, -10.0],
                 "torque_limit": 0.0},
    "collision": {"amplitude": math.pi / 2, "a": 10.0, "b": 4.0, "sigma_init": 3.5, "c_sigma": 0.5,
                  "contact_time": 2.6, "damping_ratio": 0.1, "K_I": 30.0, "k_R": 50.0, "velocity_bandwidth": 100.0,
                  "reflex_poles": [-22.0, -17.4, -4.6], "stiffness_low": 2.0, "react": True},
    # the excitation, pre-load, estimator settings and window of the chapter-9 scenario (runtime.scenarios.estimation);
    # amplitudes / sensor_noise None: the scenario's
    "estimation": {"amplitudes": None, "sensor_noise": None, "torque_noise": 1e-4, "encoder_counts": 4096,
                   "excitation": 1.0},
}
METRICS = {
    "tracking": {"q_error_max": "max |q - q_d| [rad]", "q_error_rms": "rms (q - q_d) [rad]",
                 "q_error_final": "|q - q_d| at the end [rad]",
                 "sigma_error_max": "max |sigma - sigma_d| / sigma_d (VSAs; every 10th period)",
                 "torque_max": "max |u| over the inputs [N m]", "saturated_periods": "periods with a clipped input"},
    "collision": {"detected": "1 if |r| exceeded the threshold", "detection_delay_s": "detection - first contact [s]",
                  "contact_torque_peak_Nm": "max |tau_ext| [N m]", "contact_start_s": "first contact [s]",
                  "false_alarm": "1 if detected before the contact", "threshold": "the calibrated threshold [N m]"},
    "estimation": {"residual_msrep_percent": "MSREP (9.33) of the RESIDUAL estimate [%]",
                   "sensor_msrep_percent": "MSREP of the SENSOR estimate [%]",
                   "residual_mse": "MSE (9.32) of the RESIDUAL estimate", "sensor_mse": "MSE of the SENSOR estimate"},
}
SIGMA_EVERY = 10  # the stiffness error of a tracking run on every 10th control instant: y = h(x) costs 1/3 of a run
PLAIN_AXES = {"tracking": ("period",), "collision": ("obstacle_stiffness", "encoder_counts", "threshold_factor"),
              "estimation": ("encoder_counts", "torque_noise", "excitation", "replicate")}  # replicate: n noise seeds
PREFIXES = {"tracking": ("plant.", "controller.", "x0.", "gains."), "collision": ("plant.",),
            "estimation": ("settings.",)}
# estimation: the estimator settings an axis may set, settings.<field> of EstimatorSettings (Sect. 9.7's parameters)
SETTINGS_AXES = ("K_I", "P0", "c", "V_a", "V_max", "V_min", "alpha")


# [template] keys: (the expected form, its test). Poles are real (TOML has no complex numbers) and < 0.
def _finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _poles(v) -> bool:
    return isinstance(v, list) and bool(v) and all(_finite(x) and x < 0 for x in v)


_ANY = ("a finite number", _finite)
_POS = ("a finite number > 0", lambda v: _finite(v) and v > 0)
_NONNEG = ("a finite number >= 0", lambda v: _finite(v) and v >= 0)
_POLES = ("a non-empty list of finite numbers < 0 (real closed-loop poles)", _poles)
TEMPLATE_FORMS = {
    "amplitude": _ANY, "a": _ANY, "b": _POS, "sigma_init": _POS, "c_sigma": _NONNEG,
    "position_poles": _POLES, "stiffness_poles": _POLES, "reflex_poles": _POLES,
    "torque_limit": ("a finite number >= 0 (0: no limit)", _NONNEG[1]),
    "contact_time": _NONNEG, "damping_ratio": _NONNEG, "K_I": _POS, "k_R": _POS, "velocity_bandwidth": _POS,
    "stiffness_low": _POS, "react": ("true or false", lambda v: isinstance(v, bool)),
    "amplitudes": ("a non-empty list of finite numbers (the excitation's sinusoid amplitudes)",
                   lambda v: isinstance(v, list) and bool(v) and all(_finite(x) for x in v)),
    "sensor_noise": _NONNEG, "torque_noise": _NONNEG, "excitation": _POS,
    "encoder_counts": ("an integer >= 1", lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 1),
}
# the values a plain axis may take: (the expected form, its test on a value)
AXIS_FORMS = {"period": _POS, "obstacle_stiffness": _NONNEG, "threshold_factor": _POS, "torque_noise": _NONNEG,
              "excitation": _POS, "encoder_counts": ("an integer >= 1", lambda v: v >= 1),
              "replicate": ("an integer >= 0", lambda v: v >= 0)}


@functools.lru_cache(maxsize=None)
def _module(name: str):
    """The generated model module a study names: a built-in model (generated.MODELS) or the import path of a
    generated model module of a user package (codegen generate --models-file F --out P: "P.<model>")."""
    import importlib

    import generated

    if "." not in name:
        if name not in generated.MODELS:
            raise ValueError(f"no built-in model {name!r} (built-in: {', '.join(generated.MODELS)}); a model of "
                           "your own is named by its import path, e.g. \"my_controllers.saft_exp\"")
        name = f"generated.{name}"
    try:
        mod = importlib.import_module(name)
    except ImportError as exc:
        raise ImportError(f"{name} cannot be imported ({exc}): its package (the --out folder of codegen generate) "
                          "must be importable, i.e. its parent folder on sys.path / PYTHONPATH, here and on every "
                          "worker") from None
    if not all(hasattr(mod, k) for k in ("MODEL", "INPUT_HASH", "FUNCTIONS", "load")):
        raise ValueError(f"{name} is not a generated model module (no MODEL, INPUT_HASH, FUNCTIONS, load); name a "
                         "model of a generated package, e.g. my_controllers.saft_exp")
    return mod


@functools.lru_cache(maxsize=None)
def _model(name: str):
    return _module(name).load()


def model_identity(name: str) -> str:
    """The INPUT_HASH of the model as this process imports it, or "error: why" (run on every worker)."""
    try:
        return _module(name).INPUT_HASH
    except Exception as exc:  # noqa: BLE001 - reported to the driver as text
        return f"error: {type(exc).__name__}: {exc}"


def memory(spec: Spec, mod) -> list[tuple[str, float, str]]:
    """About how many bytes the study needs at once, per part: (what, bytes, how to lower it). A worker holds one
    chunk's rows (tracking and collision: every period of every sample in the chunk; estimation: the motion and
    each sample's noise and estimates);
    the driver the sample design (a Latin hypercube is drawn whole) and the results table."""
    period = min([spec.period, *(a.bounds()[0] for a in spec.axes if a.name == "period")])
    steps = spec.duration / period + 1
    nx, nu, nref = len(mod.STATE), len(mod.INPUT), len(mod.REFERENCE)
    per = (f"duration = {spec.duration:g} s at period {period:g} s is {steps:.3g} control periods")
    if spec.kind == "tracking":  # states, inputs, errors, clipped flags per sample; the reference table, margins
        worker = 8 * steps * (spec.chunk * (nx + nu + 2) + nref + 2 * nx + len(getattr(mod, "RANGE", ())) + 2)
        parts = [(f"one chunk of {spec.chunk} samples on a worker ({per})", worker,
                  "shorten duration, lengthen period or lower chunk")]
    elif spec.kind == "collision":  # the compiled loop's rows: states, inputs, residual; the shared tables
        worker = 8 * steps * (spec.chunk * (nx + nu + 1) + nref + 1 + 2 * nx)
        parts = [(f"one chunk of {spec.chunk} samples on a worker ({per})", worker,
                  "shorten duration, lengthen period or lower chunk")]
    else:  # the cached motion (states, inputs, stiffness, flexibility, outputs); per row noise and 2 estimates
        worker = 8 * steps * (3 * nx + 2 * nu + 4 + spec.chunk * (4 * nu + 2) + nx)  # noise: drawn, then stacked
        parts = [(f"one chunk of {spec.chunk} samples on a worker ({per})", worker,
                  "shorten duration, lengthen period or lower chunk")]
    d = len(spec.axes)
    if spec.method == "lhs":  # scipy draws the whole Latin hypercube: points, permutations, jitter
        parts.append((f"the Latin hypercube of {spec.samples} samples x {d} axes", 32.0 * spec.samples * d,
                      "lower space.samples or use method = \"sobol\" or \"random\" (drawn per chunk)"))
    cols = 3 + d + len(spec.metrics or METRICS[spec.kind])
    parts.append((f"the results table of {spec.samples} samples x {cols + 1} columns", spec.samples * (8.0 * cols + 24),
                  "lower space.samples (or split the study into several)"))
    return parts


def _check_sizes(where: str, spec: Spec, mod, max_memory_gib: float | None) -> None:
    """Refuse, before anything is allocated, a study whose parts need more memory than the limit."""
    limit = DEFAULT_MAX_MEMORY_GIB if max_memory_gib is None else float(max_memory_gib)
    if not (math.isfinite(limit) and limit > 0):
        raise SpecError(f"max_memory_gib (--max-memory) must be a finite number > 0, got {max_memory_gib!r}")
    for what, need, fix in memory(spec, mod):
        if need > limit * 2**30:
            raise SpecError(f"{where}: {what} needs about {need / 2**30:.3g} GiB, over the limit of {limit:g} GiB; "
                            f"{fix}, or raise the limit (--max-memory GIB, max_memory_gib=) if the machine has it")
    if spec.n_chunks > MAX_CHUNKS:
        raise SpecError(f"{where}: {spec.samples} samples in chunks of {spec.chunk} are {spec.n_chunks} chunks (one "
                        f"task and one Parquet file each), over {MAX_CHUNKS}; raise chunk to at least "
                        f"{-(-spec.samples // MAX_CHUNKS)}")


def _check_axis_values(where: str, spec: Spec) -> None:
    """Plain-axis values of the right type and range (before the sizes, which divide by the periods)."""
    for a in spec.axes:
        if a.name.startswith("settings."):  # the estimator's own checks, said for the spec
            form, ok = (("a number in (0, 1]", lambda v: _finite(v) and 0 < v <= 1) if a.name == "settings.c"
                        else _POS)
        elif a.name not in AXIS_FORMS:
            continue
        else:
            form, ok = AXIS_FORMS[a.name]
        for v in a.bounds():
            if not ok(v):
                raise SpecError(f"{where}: [space.axes] {a.name!r} takes values that must be {form}, got {v!r}")


def _check_values(where: str, spec: Spec) -> None:
    """Template values of the right type and range; every period a whole fraction of the duration (a sample of
    another period would only fail)."""
    for key, value in spec.template.items():
        form, ok = TEMPLATE_FORMS[key]
        if not ok(value):
            default = TEMPLATES[spec.kind][key]
            raise SpecError(f"{where}: [template] {key} must be {form}, got {value!r}; e.g. {key} = "
                            f"{json.dumps(default) if default is not None else '...'}")
    periods = [("period", spec.period)]
    for a in spec.axes:
        if a.name == "period":
            if a.values is None and spec.method != "grid":
                raise SpecError(f"{where}: [space.axes] 'period' must be {{ values = [...] }} (or a grid's points): a "
                                f"{spec.method} draw of periods is almost never a whole fraction of duration = "
                                f"{spec.duration:g} s, so its samples would all fail")
            periods += [("[space.axes] 'period'", v) for v in a.grid()]
    for key, period in periods:
        n = round(spec.duration / period)
        if n < 1 or abs(n * period - spec.duration) > 1e-9 * spec.duration:
            raise SpecError(f"{where}: duration {spec.duration:g} s is not a whole number of periods ({key} = "
                            f"{period:g} s: {spec.duration / period:.6g} periods); make duration a multiple of it, "
                            f"e.g. duration = {max(n, 1) * period:g}")


def check(spec: Spec, max_memory_gib: float | None = None) -> Spec:
    """The kind's checks of a parsed spec: the model, the axis names and values, the template keys and values,
    the metrics, the sizes; returns the spec with the model's input hash."""
    where = f"study spec {spec.source}"
    try:
        mod = _module(spec.model)
    except Exception as exc:  # noqa: BLE001 - a user package's import can raise anything: say which model
        raise SpecError(f"{where}: model {spec.model!r} cannot be loaded: {exc}") from None
    from ..scenarios.estimation import CASES

    if spec.kind == "estimation" and spec.model not in CASES:
        raise SpecError(f"{where}: an estimation study runs the chapter-9 scenario of its model "
                        f"(runtime.scenarios.estimation.CASES: {', '.join(CASES)}), not {spec.model}")
    if spec.kind in ("tracking", "collision") and not mod.REFERENCE:
        raise SpecError(f"{where}: model {spec.model} has no tracking controller (fbl_tracking); a {spec.kind} study "
                        "needs one")
    names = {"plant.": mod.PARAMS, "controller.": mod.PARAMS, "x0.": mod.STATE, "gains.": mod.GAINS,
             "settings.": SETTINGS_AXES}
    for a in spec.axes:
        prefix = next((p for p in PREFIXES[spec.kind] if a.name.startswith(p)), None)
        if a.name in PLAIN_AXES[spec.kind]:
            ok = not a.relative
        elif prefix is not None:
            ok = a.name[len(prefix):] in names[prefix] and (prefix not in ("x0.", "settings.") or not a.relative)
        else:
            ok = False
        if not ok:
            allowed = [*PLAIN_AXES[spec.kind], *(f"{p}<{'|'.join(names[p])}>" for p in PREFIXES[spec.kind])]
            raise SpecError(f"{where}: axis {a.name!r} is not an axis of a {spec.kind} study of {spec.model} (or "
                            f"cannot be relative); axes: {', '.join(allowed)}")
    if unknown := set(spec.template) - set(TEMPLATES[spec.kind]):
        raise SpecError(f"{where}: [template] key(s) {', '.join(sorted(unknown))} unknown for a {spec.kind} study; "
                        f"keys: {', '.join(TEMPLATES[spec.kind])}")
    if unknown := set(spec.metrics) - set(METRICS[spec.kind]):
        raise SpecError(f"{where}: metric(s) {', '.join(sorted(unknown))} unknown for a {spec.kind} study; metrics: "
                        f"{', '.join(METRICS[spec.kind])}")
    _check_axis_values(where, spec)  # before the sizes (and before any grid is built)
    _check_sizes(where, spec, mod, max_memory_gib)
    _check_values(where, spec)
    if spec.kind == "estimation" and "amplitudes" in spec.template:
        n = len(CASES[spec.model]().amplitudes)
        if len(spec.template["amplitudes"]) != n:
            raise SpecError(f"{where}: [template] amplitudes must list {n} amplitudes (one per sinusoid of the "
                            f"{spec.model} scenario), got {spec.template['amplitudes']!r}")
    spec = replace(spec, model_hash=mod.INPUT_HASH)
    if spec.kind == "tracking":  # the closed loop builds with this template, at every period: once, here
        t = json.dumps(_template(spec), sort_keys=True)
        for period in sorted({spec.period, *(v for a in spec.axes if a.name == "period" for v in a.grid())}):
            try:
                _tracking_loop(spec.model, t, spec.duration, float(period))
            except Exception as exc:  # noqa: BLE001 - the controller's own message, said for the spec
                raise SpecError(f"{where}: the tracking loop of {spec.model} cannot be built from [template] "
                                f"(with the defaults kernels.TEMPLATES): {' '.join(str(exc).split())}") from None
    return spec


def run_chunk_at(spec_dict: dict, i: int) -> dict:
    """Chunk i of the study: its samples drawn here (sampling.chunk), then run_chunk."""
    from . import sampling

    return run_chunk(spec_dict, sampling.chunk(_spec(spec_dict), i))


def run_chunk(spec_dict: dict, cols: dict) -> dict:
    """The chunk's table (a dict of columns): the input columns, the metrics, status and error."""
    spec = _spec(spec_dict)
    if spec.model_hash and (have := model_identity(spec.model)) != spec.model_hash:
        raise SpecError(f"study {spec.name}: this process imports model {spec.model} as {have}, not the model the "
                        f"spec was parsed with (input hash {spec.model_hash}); give every worker the same generated "
                        "package on its PYTHONPATH")
    out = {"tracking": _tracking, "collision": _collision, "estimation": _estimation}[spec.kind](spec, cols)
    table = {k: np.asarray(v) for k, v in cols.items()}
    for m in spec.metrics or METRICS[spec.kind]:
        table[m] = np.asarray(out[m], dtype=float)
    table["status"] = np.array(["failed" if e else "ok" for e in out["error"]])
    table["error"] = np.array(out["error"], dtype=object).astype(str)
    return table


def _spec(spec_dict: dict) -> Spec:
    return Spec(**{**spec_dict, "axes": tuple(Axis(**a) for a in spec_dict["axes"])})


def _template(spec: Spec) -> dict:
    return {**TEMPLATES[spec.kind], **spec.template}


def _relative(spec: Spec) -> set[str]:
    return {a.name for a in spec.axes if a.relative}


def _params(f, spec: Spec, cols: dict, prefix: str) -> np.ndarray:
    """(n, len(PARAMS)) rows: nominal, with the sample's value (or nominal * (1 + u) on a relative axis)."""
    n, names, rel = len(cols["sample"]), list(f.module.PARAMS), _relative(spec)
    P = np.tile(f.param_vector(), (n, 1))
    for key, v in cols.items():
        if key.startswith(prefix):
            j = names.index(key[len(prefix):])
            P[:, j] = P[:, j] * (1.0 + v) if key in rel else v
    return P


# ------------------------------------------------------------------------------------------- tracking
@functools.lru_cache(maxsize=16)
def _tracking_loop(model: str, template_json: str, duration: float, period: float):
    """(controller, x0 on the reference, reference table) of the tracking template, once per worker."""
    from ..controllers import FeedbackLinearization, matched_state
    from ..references import Logistic, StiffWhenSlow

    f, t = _model(model), json.loads(template_json)
    q_d = Logistic(0.0, t["amplitude"], t["a"], t["b"])
    vsa = len(f.module.RELATIVE_DEGREES) > 1
    c = FeedbackLinearization(f, q_d, StiffWhenSlow(q_d, t["sigma_init"], t["c_sigma"]) if vsa else None,
                              position_poles=t["position_poles"], stiffness_poles=t["stiffness_poles"])
    times = np.arange(round(duration / period) + 1) * period
    c.validate(times)
    return c, matched_state(c), c.reference(times)


def _tracking(spec: Spec, cols: dict) -> dict:
    f = _model(spec.model)
    mod, t = f.module, _template(spec)
    n = len(cols["sample"])
    P, PC = _params(f, spec, cols, "plant."), _params(f, spec, cols, "controller.")
    periods = np.asarray(cols.get("period", np.full(n, spec.period)), dtype=float)
    res = {m: np.full(n, np.nan) for m in METRICS["tracking"]}
    res["error"] = [""] * n
    want = set(spec.metrics or METRICS["tracking"])
    umax = np.full(len(mod.INPUT), float(t["torque_limit"]))
    for period in np.unique(periods):  # one batched C call per control period in the chunk
        rows = np.flatnonzero(periods == period)
        if abs(round(spec.duration / period) * period - spec.duration) > 1e-9 * spec.duration:
            for i in rows:
                res["error"][i] = f"duration {spec.duration} s is not a whole number of periods ({period} s)"
            continue
        c, x_ref, table = _tracking_loop(spec.model, json.dumps(t, sort_keys=True), spec.duration, float(period))
        X0 = np.tile(x_ref, (len(rows), 1))
        G = np.tile(c.gains, (len(rows), 1))
        for key, v in cols.items():
            if key.startswith("x0."):
                X0[:, mod.STATE.index(key[3:])] += v[rows]
            elif key.startswith("gains."):
                j = mod.GAINS.index(key[6:])
                G[:, j] = G[:, j] * (1.0 + v[rows]) if key in _relative(spec) else v[rows]
        ok = []
        bad = ~(f.parameters.valid_rows(P[rows]) & f.parameters.valid_rows(PC[rows]))  # problem() only there
        ranged = "range_margin" in mod.FUNCTIONS
        for r, i in enumerate(rows):  # a sample with bad parameters or x0 fails alone, before the C call
            why = (f.parameters.problem(P[i]) or f.parameters.problem(PC[i])) if bad[r] else None
            if not why and ranged and not np.all(f.range_margin(X0[r], p=P[i]) > 0):
                why = f"x0 is outside the mechanical range: {dict(zip(mod.STATE, X0[r].round(6)))}"
            if why:
                res["error"][i] = why
            else:
                ok.append(r)
        if not ok:
            continue
        ok = np.array(ok)
        idx = rows[ok]
        sigma = "sigma_error_max" in want and "sigma_d" in mod.REFERENCE  # on every SIGMA_EVERY-th instant
        roll = f.rollouts_summary(X0[ok], table[:-1], G[ok], [period / spec.substeps, spec.substeps], umax=umax,
                                  p=P[idx], pc=PC[idx], every=SIGMA_EVERY, threads=1)
        err = roll.positions[:, :, 0] - table[None, :, 0]
        e2 = np.square(err)
        np.abs(err, out=err)
        for m, v in (("q_error_max", err.max(axis=1)), ("q_error_rms", np.sqrt(np.mean(e2, axis=1))),
                     ("q_error_final", err[:, -1]), ("torque_max", roll.input_max),
                     ("saturated_periods", roll.saturated_periods)):
            res[m][idx] = v
        for r, i in enumerate(idx):
            if roll.errors[r]:
                res["error"][i] = " ".join(roll.errors[r].split())
                continue
            # a run must stay inside the mechanical range (a stop) with finite outputs
            inside = not ranged or roll.range_step[r] < 0
            if (ranged and roll.range_failed[r] >= 0) or (inside and sigma and roll.outputs_failed[r] >= 0):
                # a margin or an output not finite: f.batch refuses the chunk, as on the run's every state
                Xs = f.rollouts(X0[ok[r]], table[:-1], G[ok[r]], [period / spec.substeps, spec.substeps],
                                umax=umax, p=P[i], pc=PC[i], threads=1).states[0]
                if ranged:
                    f.batch("range_margin", Xs, p=P[i], threads=1)
                if inside and sigma:
                    f.batch("outputs", Xs[::SIGMA_EVERY], p=P[i], threads=1)
            if not inside:
                k = int(roll.range_step[r])
                res["error"][i] = (f"left the mechanical range at t = {k * period:.6g} s: "
                                   f"{'; '.join(mod.RANGE[j] for j in np.flatnonzero(~(roll.range_margins[r] > 0)))}")
            elif sigma:
                sd = table[::SIGMA_EVERY, mod.REFERENCE.index("sigma_d")]
                res["sigma_error_max"][i] = np.abs((roll.outputs[r, :, 1] - sd) / sd).max()
        for i in idx:
            if res["error"][i]:
                for m in METRICS["tracking"]:
                    res[m][i] = np.nan
    return res


# ------------------------------------------------------------------------------------------- collision
def _tracking_controller(f, t):
    from ..controllers import FeedbackLinearization
    from ..references import Logistic, StiffWhenSlow

    q_d = Logistic(0.0, t["amplitude"], t["a"], t["b"])
    vsa = len(f.module.RELATIVE_DEGREES) > 1
    return FeedbackLinearization(f, q_d, StiffWhenSlow(q_d, t["sigma_init"], t["c_sigma"]) if vsa else None)


def _collision_run(spec: Spec, t: dict, p: np.ndarray, counts: int, obstacle, threshold: float, react: bool):
    from ..collision import CollisionReaction
    from ..controllers import matched_state
    from ..sensors import Sensors
    from ..simulate import simulate

    f = _model(spec.model)
    tracking = _tracking_controller(f, t)
    vsa = len(f.module.RELATIVE_DEGREES) > 1
    ctl = CollisionReaction(tracking, K_I=t["K_I"], threshold=threshold, period=spec.period, react=react,
                            k_R=t["k_R"], reflex_poles=t["reflex_poles"],
                            stiffness_low=t["stiffness_low"] if vsa else None)
    # every position quantized, the velocities estimated from the encoders (alpha-beta filter), as a controller has
    enc = Sensors(counts_per_rev=dict.fromkeys(f.module.STATE[:len(f.module.STATE) // 2], int(counts)),
                  velocity_bandwidth=t["velocity_bandwidth"], period=spec.period)
    r = simulate(f, spec.duration, matched_state(tracking), ctl, mode="sampled", period=spec.period,
                 substeps=spec.substeps, tau_ext=obstacle, sensors=enc, p=p)
    return r, ctl


@functools.lru_cache(maxsize=64)
def _calibration(spec_json: str, p: tuple, counts: int) -> float:
    """max |r| of the collision-free run with these encoders and this plant (calibrate_threshold's base), by the
    Python loop (the reference of _calibrations)."""
    spec = _spec(json.loads(spec_json))
    t = _template(spec)
    _, ctl = _collision_run(spec, t, np.array(p), counts, None, 1e300, react=False)
    return float(np.abs(ctl.log["r"]).max())


_CALIBRATED: dict = {}  # (spec_json, p, counts) -> max |r| of the collision-free run, per worker


def _compiled_runs(spec: Spec, t: dict, P: np.ndarray, counts: np.ndarray, obstacles, thresholds, react: bool):
    """Rows of _collision_run in one call of the compiled loop (runtime.collision.collision_runs)."""
    from ..collision import collision_runs

    f = _model(spec.model)
    vsa = len(f.module.RELATIVE_DEGREES) > 1
    nq = len(f.module.STATE) // 2
    return collision_runs(_tracking_controller(f, t), spec.duration, K_I=t["K_I"], thresholds=thresholds,
                          period=spec.period, substeps=spec.substeps, p=P,
                          counts=np.repeat(np.asarray(counts, dtype=float)[:, None], nq, axis=1),
                          velocity_bandwidth=t["velocity_bandwidth"], obstacles=obstacles, react=react,
                          k_R=t["k_R"], reflex_poles=t["reflex_poles"],
                          stiffness_low=t["stiffness_low"] if vsa else None)


def _calibrations(spec: Spec, t: dict, P: np.ndarray, counts: np.ndarray) -> list:
    """_calibration of each row (a float, or the error text of a failed run), the missing ones in one compiled
    call; a worker keeps them (one per (encoders, plant))."""
    spec_json = json.dumps({**spec.as_dict(), "source": ""}, sort_keys=True)
    keys = [(spec_json, tuple(P[i]), int(counts[i])) for i in range(len(P))]
    todo = list(dict.fromkeys(k for k in keys if k not in _CALIBRATED))
    if todo:
        if len(_CALIBRATED) > 4096:
            _CALIBRATED.clear()
        runs = _compiled_runs(spec, t, np.array([k[1] for k in todo]), np.array([k[2] for k in todo]), None,
                              np.full(len(todo), 1e300), react=False)
        for i, k in enumerate(todo):
            _CALIBRATED[k] = runs.errors[i] or float(np.abs(runs.residual[i]).max())
    return [_CALIBRATED[k] for k in keys]


def _collision_inputs(spec: Spec, cols: dict):
    f = _model(spec.model)
    n = len(cols["sample"])
    K = np.asarray(cols.get("obstacle_stiffness", [10.0] * n), dtype=float)
    counts = np.asarray(cols.get("encoder_counts", [4096] * n)).astype(int)
    factor = np.asarray(cols.get("threshold_factor", [3.0] * n), dtype=float)
    return f, _template(spec), n, _params(f, spec, cols, "plant."), K, counts, factor


def _collision_metrics(res: dict, i: int, obstacle, times, states, detected_at, threshold: float) -> None:
    nq = states.shape[1] // 2
    tau = obstacle.torque(states[:, 0], states[:, nq])
    contact = np.flatnonzero(tau != 0)
    start = float(times[contact[0]]) if contact.size else math.nan
    det = detected_at
    res["threshold"][i] = threshold
    res["detected"][i] = float(det is not None)
    res["contact_start_s"][i] = start
    res["contact_torque_peak_Nm"][i] = float(np.abs(tau).max())
    res["false_alarm"][i] = float(det is not None and (not contact.size or det < start))
    res["detection_delay_s"][i] = det - start if det is not None and contact.size else math.nan


def _collision(spec: Spec, cols: dict) -> dict:
    """The chunk's collision runs in the compiled loop (runtime.collision.collision_runs), the calibrations of
    its (encoders, plant) pairs first, in one more call; equal to _collision_python to rounding."""
    from ..collision import CompliantObstacle, calibrate_threshold

    f, t, n, P, K, counts, factor = _collision_inputs(spec, cols)
    res = {m: np.full(n, np.nan) for m in METRICS["collision"]}
    res["error"] = [""] * n
    contact_at = float(_tracking_controller(f, t).references[0](t["contact_time"]))
    obstacles, ok = {}, []
    for i in range(n):
        try:
            if why := f.parameters.problem(P[i]):
                raise ValueError(why)
            obstacles[i] = CompliantObstacle(contact_at, K[i], t["damping_ratio"] * K[i])
            ok.append(i)
        except ValueError as exc:
            res["error"][i] = " ".join(str(exc).split())
    if not ok:
        return res
    base = dict(zip(ok, _calibrations(spec, t, P[ok], counts[ok])))
    run = []
    for i in ok:
        if isinstance(base[i], str):
            res["error"][i] = " ".join(base[i].split())
        else:
            run.append(i)
    if not run:
        return res
    thresholds = [calibrate_threshold(np.array([base[i]]), factor[i]) for i in run]
    ob = [[obstacles[i].position, obstacles[i].stiffness, obstacles[i].damping] for i in run]
    runs = _compiled_runs(spec, t, P[run], counts[run], ob, thresholds, react=bool(t["react"]))
    for r, i in enumerate(run):
        if runs.errors[r]:
            res["error"][i] = " ".join(runs.errors[r].split())
            continue
        det = runs.detected_at[r]
        _collision_metrics(res, i, obstacles[i], runs.time, runs.states[r], None if math.isnan(det) else float(det),
                           thresholds[r])
    return res


def _collision_python(spec: Spec, cols: dict) -> dict:
    """_collision by the Python loop, one simulate(mode="sampled") per sample: the reference of the compiled
    loop (tests/studies, bench/bench_loops.py)."""
    from ..collision import CompliantObstacle, calibrate_threshold
    from ..simulate import SimulationError

    f, t, n, P, K, counts, factor = _collision_inputs(spec, cols)
    res = {m: np.full(n, np.nan) for m in METRICS["collision"]}
    res["error"] = [""] * n
    spec_json = json.dumps({**spec.as_dict(), "source": ""}, sort_keys=True)
    contact_at = float(_tracking_controller(f, t).references[0](t["contact_time"]))
    for i in range(n):
        try:
            if why := f.parameters.problem(P[i]):
                raise ValueError(why)
            base = _calibration(spec_json, tuple(P[i]), int(counts[i]))
            threshold = calibrate_threshold(np.array([base]), factor[i])
            obstacle = CompliantObstacle(contact_at, K[i], t["damping_ratio"] * K[i])
            r, ctl = _collision_run(spec, t, P[i], int(counts[i]), obstacle, threshold, react=bool(t["react"]))
        except (SimulationError, ValueError, FloatingPointError) as exc:
            res["error"][i] = " ".join(str(exc).split())
            continue
        _collision_metrics(res, i, obstacle, r.time, r.states, ctl.detected_at, threshold)
    return res


# ------------------------------------------------------------------------------------------- estimation
def _case(spec: Spec, excitation: float):
    """The chapter-9 scenario's case of the model (runtime.scenarios.estimation: its excitation, pre-load,
    estimator settings and sensor noise), over the spec's duration, with the sinusoids scaled by `excitation`."""
    from dataclasses import replace

    from ..scenarios import estimation as es

    base = es.CASES[spec.model]()
    amplitudes = _template(spec).get("amplitudes") or base.amplitudes
    return replace(base, duration=spec.duration, amplitudes=tuple(excitation * a for a in amplitudes),
                   substeps=spec.substeps, settings=replace(base.settings, period=spec.period))


@functools.lru_cache(maxsize=16)
def _motion(spec_json: str, excitation: float):
    """The true motion of one excitation, once per worker (runtime.scenarios.estimation.motion)."""
    from ..scenarios import estimation as es

    return es.motion(_case(_spec(json.loads(spec_json)), excitation))


@functools.lru_cache(maxsize=16)
def _compiled_motion(spec_json: str, excitation: float):
    """_motion by the compiled plant loop (runtime.c_estimator.plant_run): the same motion to rounding."""
    from ..c_estimator import plant_run
    from ..collision import _range_problem
    from ..controllers import holding_torques

    case = _case(_spec(json.loads(spec_json)), excitation)
    f, p = _model(case.model), case.p or None
    times = np.arange(round(case.duration / case.settings.period) + 1) * case.settings.period
    bias = holding_torques(f, np.asarray(case.x0, dtype=float), p=p) if case.hold else 0.0
    U = bias + np.array(case.amplitudes) * np.sin(np.array(case.frequencies)[None, :] * times[:, None])
    X = plant_run(f, case.x0, U, case.settings.period, case.substeps, p=p)
    pv = f.param_vector(p)
    if why := _range_problem(f, times, X, pv):
        raise ValueError(why)
    flex = f.batch("flexibility_torque", X, p=p)[:, :len(f.module.DEFLECTIONS)]
    return times, X, U, f.batch("stiffness", X, p=p), flex


def _estimation_rows(spec: Spec, cols: dict):
    """Per sample: (excitation, the case, its Measurement, its EstimatorSettings) as the chapter-9 scenario has
    them, or the error of a sample that cannot be set up."""
    from ..scenarios import estimation as es  # noqa: F401 - the scenario's cases (via _case)

    t = _template(spec)
    n = len(cols["sample"])
    out = []
    for i in range(n):
        scale = float(cols.get("excitation", [t["excitation"]] * n)[i])
        counts = int(cols.get("encoder_counts", [t["encoder_counts"]] * n)[i])
        noise = float(cols.get("torque_noise", [t["torque_noise"]] * n)[i])
        try:
            case = _case(spec, scale)
            enc = {k: (counts if k != "theta_c" else v) for k, v in case.measurement.counts_per_rev.items()}  # as
            # encoder_sweep: the AwAS secondary-motor encoder keeps its 1024 counts
            sensor_noise = case.measurement.sensor_noise if t["sensor_noise"] is None else t["sensor_noise"]
            meas = replace(case.measurement, counts_per_rev=enc, torque_noise=noise, seed=int(cols["noise_seed"][i]),
                           sensor_noise=sensor_noise)
            settings = replace(case.settings, **{k: float(cols[f"settings.{k}"][i]) for k in SETTINGS_AXES
                                                 if f"settings.{k}" in cols})
            out.append((scale, case, meas, settings))
        except (ValueError, FloatingPointError, RuntimeError) as exc:
            out.append(" ".join(str(exc).split()))
    return out


def _estimation(spec: Spec, cols: dict) -> dict:
    """The chunk's samples in the compiled loop: the motion of each excitation by the compiled plant (a worker
    caches it), then per excitation one C call (runtime.c_estimator.estimation_runs) for the encoders, the
    noise (drawn here from each sample's seed, as measure() draws it) and the C estimator in both modes; equal
    to _estimation_python to rounding."""
    from ..c_estimator import estimation_runs
    from ..estimation import mse_msrep

    f = _model(spec.model)
    n = len(cols["sample"])
    res = {m: np.full(n, np.nan) for m in METRICS["estimation"]}
    res["error"] = [""] * n
    spec_json = json.dumps(spec.as_dict(), sort_keys=True)
    rows = _estimation_rows(spec, cols)
    for i, r in enumerate(rows):
        if isinstance(r, str):
            res["error"][i] = r
    for scale in dict.fromkeys(r[0] for r in rows if not isinstance(r, str)):
        idx = [i for i, r in enumerate(rows) if not isinstance(r, str) and r[0] == scale]
        try:
            motion = _compiled_motion(spec_json, scale)
            tau_noise = np.empty((len(idx), *motion[2].shape))
            sensor_noise = np.empty((len(idx), *motion[4].shape))
            for r, i in enumerate(idx):  # measure()'s draws: the torque noise (9.29), then the sensor noise (9.30)
                meas = rows[i][2]
                rng = np.random.default_rng(meas.seed)
                for z, sd in ((tau_noise[r], meas.torque_noise), (sensor_noise[r], meas.sensor_noise)):
                    rng.standard_normal(out=z)  # = rng.normal(0.0, sd, shape) = 0.0 + sd z bit for bit, in place
                    z *= sd
                    z += 0.0
            out = estimation_runs(f, motion, [rows[i][2].counts_per_rev for i in idx], [rows[i][3] for i in idx],
                                  tau_noise, sensor_noise)
        except (ValueError, FloatingPointError, RuntimeError) as exc:
            for i in idx:
                res["error"][i] = " ".join(str(exc).split())
            continue
        for r, i in enumerate(idx):
            if out["errors"][r]:
                res["error"][i] = " ".join(out["errors"][r].split())
                continue
            w = motion[0] >= rows[i][1].window
            for m in ("residual", "sensor"):
                res[f"{m}_mse"][i], res[f"{m}_msrep_percent"][i] = mse_msrep(motion[3][w], out[m][r][w])
    return res


def _estimation_python(spec: Spec, cols: dict) -> dict:
    """_estimation by the Python loop (simulate, measure, CStiffnessEstimator.run per sample): the reference of
    the compiled one (tests/studies, bench/bench_loops.py)."""
    from ..c_estimator import CStiffnessEstimator
    from ..estimation import mse_msrep
    from ..scenarios import estimation as es

    f = _model(spec.model)
    n = len(cols["sample"])
    res = {m: np.full(n, np.nan) for m in METRICS["estimation"]}
    res["error"] = [""] * n
    spec_json = json.dumps(spec.as_dict(), sort_keys=True)
    for i, r in enumerate(_estimation_rows(spec, cols)):
        if isinstance(r, str):
            res["error"][i] = r
            continue
        scale, case, meas, settings = r
        try:
            rec = es.measure(spec.model, _motion(spec_json, scale), meas)
            w = rec.time >= case.window
            for m in ("residual", "sensor"):
                est = CStiffnessEstimator(f, meas.counts_per_rev, settings, mode=m).run(
                    rec.encoders, rec.torques, rec.sensed if m == "sensor" else None)
                res[f"{m}_mse"][i], res[f"{m}_msrep_percent"][i] = mse_msrep(rec.stiffness[w], est["stiffness"][w])
        except (ValueError, FloatingPointError, RuntimeError) as exc:
            res["error"][i] = " ".join(str(exc).split())
            for m in METRICS["estimation"]:
                res[m][i] = np.nan
    return res
