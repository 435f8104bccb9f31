"""The FMI 2.0 description of an FMU of a generated model: its variables (value references, units, starts,
ranges), the modelDescription.xml text and the context of the C wrapper (templates/fmu2.c.jinja).

Read from the generated Python module (STATE, INPUT, OUTPUT, EXTERNAL, REFERENCE, GAINS, PARAMS, PARAM_INFO,
PARAM_BOUNDS, FUNCTIONS): nothing here derives anything, and nothing needs sympy or fmpy.
"""

from __future__ import annotations

import hashlib
import importlib
import math
import re
from dataclasses import dataclass, field
from xml.sax.saxutils import quoteattr

CONTROLLERS = ("fbl_tracking", "pd_regulator", "gravity_cancellation")
MAX_STEP = 1e-3  # s, default fmu_max_step: the RK4 substep of a co-simulation step
STEP = 1e-3  # s, the default experiment's communication step (the project's 1 kHz control period)
PD_GAINS = (10.0, 1.0)  # [A] default K_P [N m/rad], K_D [N m s/rad] of pd_regulator (set yours)
K_I = 100.0  # [A] default residual gain [1/s]


class ExportError(Exception):
    """An FMU that cannot be exported: unknown model, missing controller, no compiler, a failed compile."""


# ------------------------------------------------------------------------------------------------ units

_BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
_SYMBOLS = {"kg": {"kg": 1}, "m": {"m": 1}, "s": {"s": 1}, "rad": {"rad": 1}, "N": {"kg": 1, "m": 1, "s": -2},
            "J": {"kg": 1, "m": 2, "s": -2}, "1": {}}


def unit_name(unit: str) -> str:
    """The unit without a qualifier: 'm (coordinate)' -> 'm'; '' for a dimensionless one ('1')."""
    u = re.sub(r"\s*\([a-z ]+\)$", "", unit.strip())
    return "" if u in ("", "1") else u


def base_exponents(unit: str) -> dict[str, int]:
    """SI base-unit exponents of 'N m s/rad', 'm/s^2', '1/s^4', 'N m/(rad s)' (every '/' group divides)."""
    groups = unit.split("/")
    exps: dict[str, int] = {}
    for k, group in enumerate(groups):
        for token in group.strip().strip("()").split():
            sym, _, power = token.partition("^")
            if sym not in _SYMBOLS or (power and not power.lstrip("-").isdigit()):
                raise ExportError(f"unit {unit!r}: unknown symbol {token!r} (known: {', '.join(_SYMBOLS)})")
            for base, e in _SYMBOLS[sym].items():
                exps[base] = exps.get(base, 0) + (1 if k == 0 else -1) * e * int(power or 1)
    return {b: exps[b] for b in _BASE if exps.get(b)}


def _per_second(unit: str, k: int) -> str:
    """unit / s^k as a unit name."""
    if k == 0:
        return unit
    s = "s" if k == 1 else f"s^{k}"
    if unit in ("", "1"):
        return f"1/{s}"
    return f"{unit}/{s}" if "/" not in unit else f"{unit.split('/')[0]}/({unit.split('/', 1)[1]} {s})"


def _signal_unit(name: str) -> str:
    """A reference, set-point or output by the project's names: q_d, dddq_d_2, sigma_d, dsigma_d_1, q_1, sigma."""
    m = re.fullmatch(r"(d*)(q|sigma)(_.*)?", name)
    if not m:
        raise ExportError(f"no unit known for the signal {name!r}")
    return _per_second("rad" if m.group(2) == "q" else "N m/rad", len(m.group(1)))


def _gain_unit(name: str, degree: int) -> str:
    """k_q{i}[_j] of a relative degree r: 1/s^(r - i)."""
    i = int(re.fullmatch(r"k_(?:q|sigma)(\d+)(_\d+)?", name).group(1))
    return _per_second("", degree - i)


# -------------------------------------------------------------------------------------------- variables


@dataclass(frozen=True)
class Var:
    name: str
    causality: str  # parameter, input, output, local
    kind: str  # C role: x state, d derivative, i input, o output, p parameter
    unit: str = ""
    start: float | None = None
    description: str = ""
    min: float | None = None
    derivative_of: int | None = None  # 1-based index of the state (derivatives)


@dataclass
class Spec:
    """What one FMU holds: the model's sizes, the controller, the variables in value-reference order (vr = index)
    and the offsets of each block, for the XML and the C wrapper."""

    module: object
    controller: str | None
    residual: bool
    variables: list[Var] = field(default_factory=list)
    offsets: dict[str, int] = field(default_factory=dict)

    @property
    def model(self) -> str:
        return self.module.MODEL

    @property
    def identifier(self) -> str:
        return "_".join([self.model] + ([self.controller] if self.controller else []) +
                        (["residual"] if self.residual else []))

    @property
    def model_exchange(self) -> bool:
        return not self.residual  # the residual is discrete (updated at each communication step)

    @property
    def directional(self) -> bool:
        """fmi2GetDirectionalDerivative from the exact <m>_dynamics_tangent and <m>_outputs_jacobian: the plant
        only (a closed loop's derivatives go through its controller, the residual's outputs through rho)."""
        fns = self.module.FUNCTIONS
        return (self.controller is None and not self.residual and "dynamics_tangent" in fns
                and "outputs_jacobian" in fns)

    def block(self, name: str, vars_: list[Var]) -> None:
        self.offsets[name] = len(self.variables)
        self.variables.extend(vars_)

    def size(self, fn: str, arg: str) -> int:
        return dict(self.module.FUNCTIONS[fn].args)[arg]

    def out_size(self, fn: str) -> int:
        return self.module.FUNCTIONS[fn].size


def load_module(model: str):
    """The generated module of a built-in model, or an ExportError naming the models there are."""
    import generated

    known = sorted(generated.MODELS) if hasattr(generated, "MODELS") else None
    if not re.fullmatch(r"[a-z][a-z0-9_]*", model or ""):
        raise ExportError(f"unknown model {model!r}; the built-in models: {', '.join(known or [])}")
    try:
        module = importlib.import_module(f"generated.{model}")
    except ModuleNotFoundError as exc:
        if exc.name != f"generated.{model}":
            raise
        raise ExportError(f"unknown model {model!r}; the built-in models: {', '.join(known or [])}") from None
    if not hasattr(module, "FUNCTIONS"):
        raise ExportError(f"{model!r} is not a generated model module")
    return module


def controllers_of(module) -> list[str]:
    return [c for c in CONTROLLERS if c in module.FUNCTIONS]


def _param_vars(mod) -> list[Var]:
    out = []
    for name, value in mod.PARAMS.items():
        unit, tag, note = mod.PARAM_INFO[name]
        bound = mod.PARAM_BOUNDS.get(name)
        qualifier = re.search(r"\(([a-z ]+)\)$", unit)
        text = f"{tag}: {note}" + (f" ({qualifier.group(1)})" if qualifier else "")
        if bound in (">", "!="):  # strict: not expressible as min/max; enforced at initialization (status -3)
            text += f"; must be {bound} 0"
        out.append(Var(name, "parameter", "p", unit_name(unit), float(value), text,
                       min=0.0 if bound == ">=" else None))
    return out


def _default_gain(name: str) -> float:
    """k_q<i>[_j] / k_sigma<i>[_j] from the tracking controller's default poles (runtime.controllers)."""
    from runtime.controllers import POSITION_POLES, STIFFNESS_POLES, poles_to_gains

    m = re.fullmatch(r"k_(q|sigma)(\d+)(_\d+)?", name)
    if not m:
        raise ExportError(f"gain {name!r}: no default known (k_q<i> or k_sigma<i> expected)")
    return float(poles_to_gains(POSITION_POLES if m.group(1) == "q" else STIFFNESS_POLES)[int(m.group(2))])


def describe(model: str, controller: str | None = None, residual: bool = False) -> Spec:
    """The variables of the FMU of `model` (plant, or plant + controller), with the residual output if asked."""
    mod = load_module(model)
    fns = mod.FUNCTIONS
    if controller is not None:
        if controller not in CONTROLLERS:
            raise ExportError(f"{model}: unknown controller {controller!r}; the FMU controllers: "
                              f"{', '.join(CONTROLLERS)}")
        if controller not in fns:
            have = controllers_of(mod)
            raise ExportError(f"{model} has no {controller} (its generated C lacks {model}_{controller}); its "
                              f"controllers: {', '.join(have) if have else 'none'}")
    for need in ("dynamics", "rk4", "outputs") + (("residual_update", "momentum") if residual else ()):
        if need not in fns:
            raise ExportError(f"{model}: the generated C has no {model}_{need}, which the FMU needs")
    spec = Spec(mod, controller, residual)
    nx, n = len(mod.STATE), mod.LINKS
    states = []
    for i, s in enumerate(mod.STATE):
        unit = "rad" if i < nx // 2 else "rad/s"
        states.append(Var(s, "local", "x", unit, float(mod.NOMINAL_STATE[i]), f"state x[{i}]"))
    spec.block("x", states)
    if spec.model_exchange:
        spec.block("dx", [Var(f"der({s.name})", "local", "d", "rad/s" if s.unit == "rad" else "rad/s^2",
                              derivative_of=i + 1, description=f"derivative of {s.name} (dynamics)")
                          for i, s in enumerate(states)])
    torque = [Var(u, "input", "i", "N m", 0.0, "motor torque") for u in mod.INPUT]
    if controller is None:
        spec.block("in", torque)
    elif controller == "fbl_tracking":
        spec.block("in", [Var(r, "input", "i", _signal_unit(r), 0.0, "reference of fbl_tracking (6.15)")
                          for r in mod.REFERENCE])
    elif controller == "pd_regulator":
        spec.block("in", [Var("q_d" if n == 1 else f"q_d_{j}", "input", "i", "rad", 0.0,
                              "set-point of pd_regulator (7.65-7.67)") for j in range(1, n + 1)])
    else:
        spec.block("in", [Var(f"{u}_0", "input", "i", "N m", 0.0, "input of the gravity-free twin (u0)")
                          for u in mod.INPUT])
    ext_doc = "external force [N] at the contact frame" if len(mod.EXTERNAL) > n else ""
    spec.block("ext", [Var(e, "input", "i", "N" if e.startswith("F_") else "N m", 0.0,
                           "link-side external torque" if not e.startswith(("F_", "M_")) else ext_doc or e)
                       for e in mod.EXTERNAL])
    spec.block("y", [Var(f"y_{y}", "output", "o", _signal_unit(y), description=f"output {y} (outputs)")
                     for y in mod.OUTPUT])
    if controller is not None:
        spec.block("u", [Var(u, "output", "o", "N m", description="motor torque of the controller (held over the "
                             "last communication step in co-simulation)") for u in mod.INPUT])
    if residual:
        spec.block("r", [Var("r" if n == 1 else f"r_{j}", "output", "o", "N m",
                             description="discrete momentum residual (8.2, 8.5, 8.9-8.10)")
                         for j in range(1, n + 1)])
    spec.block("p", _param_vars(mod))
    spec.block("max_step", [Var("fmu_max_step", "parameter", "p", "s", MAX_STEP, "co-simulation: largest RK4 "
                                "substep; a step h takes ceil(h / fmu_max_step) substeps; must be > 0")])
    if controller == "fbl_tracking":
        r_q = 1 + max(int(re.match(r"k_q(\d+)", g).group(1)) for g in mod.GAINS if g.startswith("k_q"))
        r_s = 1 + max((int(re.match(r"k_sigma(\d+)", g).group(1)) for g in mod.GAINS if g.startswith("k_sigma")),
                      default=0)
        spec.block("ctrl", [Var(g, "parameter", "p", _gain_unit(g, r_q if g.startswith("k_q") else r_s),
                                _default_gain(g), "gain of (6.15); default from poles (-1, -1, -10, -10) for q, "
                                "(-10, -10) for sigma") for g in mod.GAINS])
    elif controller == "pd_regulator":
        sfx = [""] if n == 1 else [f"_{j}" for j in range(1, n + 1)]
        spec.block("ctrl", [Var(f"K_P{s}", "parameter", "p", "N m/rad", PD_GAINS[0], "[A] PD gain; must be > 0")
                            for s in sfx] +
                   [Var(f"K_D{s}", "parameter", "p", "N m s/rad", PD_GAINS[1], "[A] PD gain", min=0.0) for s in sfx])
    if controller is not None:
        spec.block("umax", [Var(f"{u}_max", "parameter", "p", "N m", 0.0, "torque limit: |u| clipped to it where "
                                "> 0 (as the compiled rollout); 0: no limit", min=0.0) for u in mod.INPUT])
    if residual:
        spec.block("ki", [Var("K_I", "parameter", "p", "1/s", K_I, "[A] residual gain; must be > 0")])
    names = [v.name for v in spec.variables]
    dup = sorted({x for x in names if names.count(x) > 1})
    if dup:
        raise ExportError(f"{model}: FMU variable names clash: {', '.join(dup)}")
    spec.offsets["n"] = len(spec.variables)
    return spec


# ------------------------------------------------------------------------------------------------- XML


def _num(v: float) -> str:
    if not math.isfinite(v):
        raise ExportError(f"non-finite start value {v!r}")
    return repr(float(v))  # shortest text that reads back to the same double


def guid(spec: Spec, sources: dict[str, bytes]) -> str:
    """A deterministic GUID: a hash of the variables and of the C sources."""
    h = hashlib.sha256(repr([(v.name, v.causality, v.unit, v.start) for v in spec.variables]).encode())
    for name in sorted(sources):
        h.update(name.encode() + b"\0" + sources[name])
    d = h.hexdigest()
    return "{" + f"{d[:8]}-{d[8:12]}-{d[12:16]}-{d[16:20]}-{d[20:32]}" + "}"


def model_description(spec: Spec, guid_text: str, version: str, sources: list[str]) -> str:
    """modelDescription.xml (FMI 2.0): ModelExchange (where the FMU has no discrete residual) and
    CoSimulation, unit definitions, the variables and the model structure."""
    mod, ident = spec.module, spec.identifier
    kind = f"plant + {spec.controller}" if spec.controller else "plant"
    desc = f"{mod.DESCRIPTION}: {kind}" + (", momentum residual" if spec.residual else "") + \
        " (generated C, compliant-codegen)"
    files = "".join(f'\n      <File name={quoteattr(s)}/>' for s in sources)
    caps = 'needsExecutionTool="false" canNotUseMemoryManagementFunctions="true" canGetAndSetFMUstate="true"' + \
        (' providesDirectionalDerivative="true"' if spec.directional else "")
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             '<fmiModelDescription fmiVersion="2.0" modelName=' + quoteattr(ident) +
             f' guid="{guid_text}"\n  description={quoteattr(desc)}\n  generationTool='
             f'{quoteattr("compliant-codegen " + version)} variableNamingConvention="flat"'
             ' numberOfEventIndicators="0">']
    if spec.model_exchange:
        lines += [f'  <ModelExchange modelIdentifier="{ident}" {caps} completedIntegratorStepNotNeeded="true">',
                  f"    <SourceFiles>{files}\n    </SourceFiles>", "  </ModelExchange>"]
    lines += [f'  <CoSimulation modelIdentifier="{ident}" {caps} canHandleVariableCommunicationStepSize="true">',
              f"    <SourceFiles>{files}\n    </SourceFiles>", "  </CoSimulation>"]
    units = sorted({v.unit for v in spec.variables if v.unit})
    lines.append("  <UnitDefinitions>")
    for u in units:
        exps = " ".join(f'{b}="{e}"' for b, e in base_exponents(u).items())
        lines.append(f"    <Unit name={quoteattr(u)}><BaseUnit {exps}/></Unit>" if exps else
                     f"    <Unit name={quoteattr(u)}/>")
    lines.append("  </UnitDefinitions>")
    lines += ["  <LogCategories>", '    <Category name="logStatusError" description="a failed evaluation or a refused '
              'value"/>', "  </LogCategories>"]
    lines.append(f'  <DefaultExperiment startTime="0.0" stopTime="1.0" stepSize="{_num(STEP)}"/>')
    lines.append("  <ModelVariables>")
    for vr, v in enumerate(spec.variables):
        if v.kind == "p":
            head = 'causality="parameter" variability="fixed"'
        elif v.kind == "i":
            head = 'causality="input" variability="continuous"'
        elif v.kind == "o":
            head = 'causality="output" variability="continuous"'
        elif v.kind == "x":
            head = 'causality="local" variability="continuous" initial="exact"'
        else:
            head = 'causality="local" variability="continuous"'
        attrs = []
        if v.start is not None:
            attrs.append(f'start="{_num(v.start)}"')
        if v.unit:
            attrs.append(f"unit={quoteattr(v.unit)}")
        if v.min is not None:
            attrs.append(f'min="{_num(v.min)}"')
        if v.derivative_of is not None:
            attrs.append(f'derivative="{v.derivative_of}"')
        lines.append(f"    <!-- {vr + 1} -->")
        lines.append(f"    <ScalarVariable name={quoteattr(v.name)} valueReference=\"{vr}\" {head}\n"
                     f"      description={quoteattr(v.description)}>")
        lines.append(f"      <Real {' '.join(attrs)}/>" if attrs else "      <Real/>")
        lines.append("    </ScalarVariable>")
    lines.append("  </ModelVariables>")
    outputs = [i + 1 for i, v in enumerate(spec.variables) if v.kind == "o"]
    derivs = [i + 1 for i, v in enumerate(spec.variables) if v.kind == "d"]
    # With directional derivatives, the knowns each Output and Derivative depends on (FMI 2.0, 2.2.8): by the
    # signatures, y = outputs(x, p) on all states, x' = dynamics(x, u, tau_ext, p) on all states and inputs (a
    # superset of the structural dependencies, which FMI allows). InitialUnknowns: none given (on all knowns).
    states = [i + 1 for i, v in enumerate(spec.variables) if v.kind == "x"]
    inputs = [i + 1 for i, v in enumerate(spec.variables) if v.kind == "i"]
    deps = {"Outputs": states, "Derivatives": sorted(states + inputs)} if spec.directional else {}
    lines.append("  <ModelStructure>")
    for tag, idx in (("Outputs", outputs), ("Derivatives", derivs), ("InitialUnknowns", sorted(outputs + derivs))):
        if idx:
            on = f' dependencies="{" ".join(map(str, deps[tag]))}"' if tag in deps else ""
            lines.append(f"    <{tag}>")
            lines += [f'      <Unknown index="{i}"{on}/>' for i in idx]
            lines.append(f"    </{tag}>")
    lines += ["  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------- C context


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def wrapper_context(spec: Spec, guid_text: str) -> dict:
    """The values templates/fmu2.c.jinja renders: sizes, offsets, tables and the model's check messages."""
    mod = spec.module
    fns = mod.FUNCTIONS
    used = ["dynamics", "rk4", "outputs"] + ([spec.controller] if spec.controller else []) + \
        (["residual_update", "momentum"] if spec.residual else []) + \
        (["range_margin"] if "range_margin" in fns else []) + \
        (["dynamics_tangent", "outputs_jacobian"] if spec.directional else [])
    bounds = [(i, name, op) for i, name in enumerate(mod.PARAMS) if (op := mod.PARAM_BOUNDS.get(name))]
    ctx = {
        "m": mod.MODEL, "ident": spec.identifier, "guid": guid_text, "controller": spec.controller or "",
        "residual": spec.residual, "me": spec.model_exchange, "dd": spec.directional, "o": spec.offsets,
        "nx": len(mod.STATE), "nu": len(mod.INPUT), "ne": len(mod.EXTERNAL), "ny": spec.out_size("outputs"),
        "np": len(mod.PARAMS), "links": mod.LINKS,
        "nin": spec.offsets["ext"] - spec.offsets["in"],
        "names": [_c_string(v.name) for v in spec.variables],
        "kinds": "".join(v.kind for v in spec.variables),
        "starts": [repr(float(v.start)) if v.start is not None else "0.0" for v in spec.variables],
        "bounds": bounds, "ops": {">": "> 0", ">=": ">= 0", "!=": "!= 0"},
        "checks": {f: [_c_string(c) for c in fns[f].checks] for f in used},
        "range": [_c_string(r) for r in getattr(mod, "RANGE", ())] if "range_margin" in fns else [],
        "bound_text": _c_string(", ".join(f"{name} {op} 0" for _, name, op in bounds)),
    }
    if spec.directional and spec.out_size("outputs_jacobian") != ctx["ny"] * ctx["nx"]:
        raise ExportError(f"{mod.MODEL}_outputs_jacobian has {spec.out_size('outputs_jacobian')} values, not "
                          f"ny nx = {ctx['ny'] * ctx['nx']} (dy/dx, row-major)")
    if spec.controller == "fbl_tracking":
        ctx["ngains"] = spec.size("fbl_tracking", "gains")
    if spec.controller == "gravity_cancellation":
        ctx["nguess"] = spec.size("gravity_cancellation", "guess")
        ctx["ngc"] = spec.out_size("gravity_cancellation")
    if spec.residual:
        ctx["nr"] = spec.size("residual_update", "obs") - 2
    return ctx
