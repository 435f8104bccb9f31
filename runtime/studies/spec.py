"""A study spec (TOML): the closed-loop template, the space of samples and the metrics to record.

    name = "fbl_robustness"    # a plain identifier (letters, digits, _ and -): the folder is studies/<name> or --out
    kind = "tracking"          # tracking | collision | estimation: what one sample runs (see kernels.py)
    model = "vsa2"             # a built-in model, or the import path of a generated one ("my_controllers.saft_exp")
    duration = 5.0             # s
    period = 1e-3              # s, the control period
    substeps = 1               # plant RK4 steps per period
    seed = 1                   # an integer >= 0: samples and per-sample noise seeds derive from it
    chunk = 250                # samples per chunk: one task, one batched C call, one Parquet file
    metrics = ["q_error_max", "q_error_rms"]

    [template]                 # kind-specific settings of the closed loop (kernels.TEMPLATES lists them)
    sigma_init = 3.5

    [space]
    method = "lhs"             # grid | random | lhs | sobol
    samples = 10000            # random / lhs / sobol (a grid has the product of its axes)
    [space.axes]
    "plant.M" = { relative = [-0.2, 0.2] }           # the plant's M perturbed by -20..+20 %; the controller keeps M
    "x0.q" = { range = [-0.01, 0.01] }               # an offset of the initial state
    "encoder_counts" = { values = [1024, 4096] }     # a listed set
    "obstacle_stiffness" = { range = [10, 1000], log = true, points = 5 }   # points: grid only
"""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

from .base import DEFAULT_MAX_MEMORY_GIB, INTEGER_AXES, MAX_CHUNKS, Axis, Spec, SpecError
from .kernels import check

KINDS = ("tracking", "collision", "estimation")
METHODS = ("grid", "random", "lhs", "sobol")
NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_-]{0,99}")  # a folder name: no separator, no "..", not absolute
__all__ = ["Axis", "DEFAULT_MAX_MEMORY_GIB", "INTEGER_AXES", "KINDS", "MAX_CHUNKS", "METHODS", "Spec",
           "SpecError", "builtin", "check_name", "load", "parse"]


def check_name(name, where: str = "") -> str:
    """The study name as a plain identifier: it names the folder studies/<name>, so never a path."""
    if not (isinstance(name, str) and NAME.fullmatch(name)):
        _fail(where or f"{name!r}", f"name must be a plain identifier (letters, digits, _ and -, at most 100, "
                                    f"no path: it names the folder studies/<name>), got {name!r}; choose another "
                                    "folder with --out (run(spec, folder))")
    return name


def _fail(where: str, msg: str):
    raise SpecError(f"study spec {where}: {msg}")


def _number(where: str, key: str, value, *, positive=True, integer=False, minimum=None):
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if ok and integer:
        ok = float(value).is_integer()
    if ok and positive:
        ok = value > 0
    if ok and minimum is not None:
        ok = value >= minimum
    if not ok:
        what = "an integer" if integer else "a finite number"
        bound = " > 0" if positive else f" >= {minimum}" if minimum is not None else ""
        _fail(where, f"{key} must be {what}{bound}, got {value!r}")
    return int(value) if integer else float(value)


def _axis(where: str, name: str, d, method: str) -> Axis:
    w = f"{where} [space.axes] {name!r}"
    form = "{ values = [...] }, { range = [lo, hi] } (log = true, points = n for a grid) or { relative = [lo, hi] }"
    if not isinstance(d, dict) or len({"values", "range", "relative"} & set(d)) != 1:
        _fail(w, f"an axis is one of {form}, got {d!r}")
    unknown = set(d) - {"values", "range", "relative", "log", "points"}
    if unknown:
        _fail(w, f"unknown key(s) {', '.join(sorted(unknown))}; an axis is {form}")
    if "values" in d:
        if extra := {"log", "points"} & set(d):
            _fail(w, f"{' and '.join(sorted(extra))} belong to a range; a values axis lists its values: {form}")
        vals = d["values"]
        if not isinstance(vals, list) or not vals:
            _fail(w, f"values must be a non-empty list of numbers, got {vals!r}")
        return Axis(name, values=tuple(_number(w, "values[]", v, positive=False) if name not in INTEGER_AXES
                                       else _number(w, "values[]", v, integer=True, positive=False) for v in vals))
    key = "range" if "range" in d else "relative"
    r = d[key]
    if not (isinstance(r, list) and len(r) == 2):
        _fail(w, f"{key} must be [lo, hi], got {r!r}")
    lo, hi = (_number(w, key, v, positive=False) for v in r)
    if not lo < hi:
        _fail(w, f"{key} = [{lo}, {hi}] needs lo < hi")
    log = d.get("log", False)
    if not isinstance(log, bool):
        _fail(w, f"log must be true or false, got {log!r}")
    if log and lo <= 0:
        _fail(w, f"a log axis needs lo > 0, got {lo}")
    if key == "relative" and lo <= -1:
        _fail(w, f"relative = [{lo}, {hi}]: the value is nominal * (1 + u), so lo must be > -1")
    points = d.get("points")
    if points is not None:
        if method != "grid":
            _fail(w, f"points is for a grid (space.method = \"grid\"); a {method} study draws space.samples points")
        points = _number(w, "points", points, integer=True)
    return Axis(name, lo, hi, relative=key == "relative", log=log, points=points)


def parse(text: str, where: str = "<text>", *, max_memory_gib: float | None = None) -> Spec:
    """A Spec from TOML text; SpecError names the key, the expected form and the fix. max_memory_gib: the bound on
    each memory estimate (spec.memory; default DEFAULT_MAX_MEMORY_GIB)."""
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"study spec {where}: not valid TOML: {exc}") from None
    known = {"name", "kind", "model", "duration", "period", "substeps", "seed", "chunk", "metrics", "template",
             "space"}
    if unknown := set(d) - known:
        _fail(where, f"unknown key(s) {', '.join(sorted(unknown))}; keys: {', '.join(sorted(known))}")
    for key in ("name", "kind", "model", "duration", "space"):
        if key not in d:
            _fail(where, f"{key} is required (see runtime/studies/spec.py for the format)")
    check_name(d["name"], where)
    if not isinstance(d["kind"], str) or d["kind"] not in KINDS:
        _fail(where, f"kind must be one of {', '.join(KINDS)}, got {d['kind']!r}")
    if not isinstance(d["model"], str) or not d["model"].strip():
        _fail(where, f"model must be the name of a built-in model (vsa2) or the import path of a generated one "
                     f"(my_controllers.saft_exp), got {d['model']!r}")
    space = d["space"]
    if not isinstance(space, dict) or not isinstance(space.get("axes"), dict) or not space["axes"]:
        _fail(where, "[space.axes] must name at least one axis, e.g. \"plant.M\" = { relative = [-0.2, 0.2] }")
    if unknown := set(space) - {"method", "samples", "axes"}:
        _fail(where, f"unknown key(s) space.{', space.'.join(sorted(unknown))}; [space] has method, samples, axes")
    method = space.get("method", "grid")
    if not isinstance(method, str) or method not in METHODS:
        _fail(where, f"space.method must be one of {', '.join(METHODS)}, got {method!r}")
    axes = tuple(_axis(where, k, v, method) for k, v in space["axes"].items())
    if method == "grid":
        for a in axes:
            if a.values is None and a.points is None:
                _fail(where, f"axis {a.name!r}: a grid needs values = [...] or points = n with its range")
        samples = math.prod(a.size() for a in axes)
        if "samples" in space and space["samples"] != samples:
            _fail(where, f"space.samples = {space['samples']} but the grid has {samples}; drop samples for a grid")
    else:
        if "samples" not in space:
            _fail(where, f"space.samples is required for a {method} study (the number of samples, an integer > 0)")
        samples = _number(where, "space.samples", space["samples"], integer=True)
    metrics = d.get("metrics", [])
    if not isinstance(metrics, list) or not all(isinstance(m, str) for m in metrics):
        _fail(where, f"metrics must be a list of names, got {metrics!r}")
    if dup := sorted({m for m in metrics if metrics.count(m) > 1}):
        _fail(where, f"metrics lists {', '.join(dup)} more than once")
    template = d.get("template", {})
    if not isinstance(template, dict):
        _fail(where, f"[template] must be a table of settings, got {template!r}")
    spec = Spec(
        name=d["name"], kind=d["kind"], model=d["model"].strip(),
        duration=_number(where, "duration", d["duration"]),
        period=_number(where, "period", d.get("period", 1e-3)),
        substeps=_number(where, "substeps", d.get("substeps", 1), integer=True),
        seed=_number(where, "seed", d.get("seed", 0), integer=True, positive=False, minimum=0),
        chunk=_number(where, "chunk", d.get("chunk", 200), integer=True),
        method=method, samples=samples, axes=axes, metrics=tuple(metrics), template=template, source=where)
    return check(spec, max_memory_gib)  # the kind's checks: axis names and values, template, metrics, sizes, model


def load(path_or_name: str | Path, *, max_memory_gib: float | None = None) -> Spec:
    """A spec from a TOML file, or one of the built-in studies by name (builtin())."""
    p = Path(path_or_name)
    if not p.suffix and not p.exists():
        if str(path_or_name) not in builtin():
            raise SpecError(f"study {str(path_or_name)!r}: no such file and no built-in study of that name; built-in: "
                            f"{', '.join(builtin())}")
        p = builtin()[str(path_or_name)]
    try:
        text = p.read_text()
    except OSError as exc:
        raise SpecError(f"study spec {p}: cannot be read: {exc.strerror}") from None
    return parse(text, str(p), max_memory_gib=max_memory_gib)


def builtin() -> dict[str, Path]:
    """The built-in studies (TOML files in this package) by name."""
    return {p.stem: p for p in sorted(Path(__file__).parent.glob("*.toml"))}
