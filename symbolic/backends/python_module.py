"""The generated Python wrapper of a model: metadata, signatures, and a typed load()."""

from __future__ import annotations

from ..derive.lie import Derivation
from ..models.base import Model
from .lowering import Lowered
from .params import bounds


def sentence(doc: str) -> str:
    """doc as the first line of a docstring: an ordinary first word capitalized, a symbol ("b(x)", "x'",
    "u =", "sigma") left as it is."""
    word = doc.split(" ", 1)[0]
    symbols = ("sigma", "tau", "theta", "phi", "rho")
    return doc[0].upper() + doc[1:] if len(word) > 1 and word.isalpha() and word.islower() and word not in symbols \
        else doc


def _parts_method(low: Lowered, model: Model) -> list[str]:
    """Functions with named output parts (gravity_free_state, gravity_cancellation): split the result, keep
    the solver information in a dict, and warm-start Newton from the previous solution."""
    s = low.spec
    plain = [a.name for a in s.args if a.name != "guess"]
    n = len(model.state)
    offsets, k = {}, 0
    for name, size in s.parts:
        offsets[name] = (k, k + size)
        k += size
    x0_start = offsets["x0"][0]
    arrays = [name for name, size in s.parts if name not in ("iterations", "step")]
    values = ", ".join(f"out[{offsets[a][0]}:{offsets[a][1]}]" for a in arrays)
    doc = [f'        """{sentence(s.doc)}.', ""]
    for a in s.args:
        if a.name != "guess":
            doc.append(f"        {a.name}: ({len(a.symbols)},) {a.doc}")
    doc += [
        "        guess: motor positions to start Newton from (default: the previous solution, else those of x)",
        f"        Returns ({', '.join(arrays)}, info): "
        + ", ".join(f"{a} ({offsets[a][1] - offsets[a][0]},)" for a in arrays)
        + "; info = {'iterations': Newton iterations (0: closed form), 'step': last Newton step}.",
        "        Raises CheckError where no valid gravity-free state exists, Newton fails, or A(x) is singular.",
        '        """',
    ]
    call = ", ".join(plain)
    npos = n // 2
    links = getattr(model, "links", 1)
    return [
        f"    def {s.name}(self, {call}, p=None, guess=None):",
        *doc,
        f"        raw = self._{s.name}",
        "        if guess is not None:",
        f"            out = raw({call}, guess, p)",
        "        elif (warm := self._warm.get()) is None:",
        f"            out = raw({call}, self._cold_start(x), p)",
        "        else:",
        "            try:",
        f"                out = raw({call}, warm, p)",
        "            except CheckError:  # the previous solution was a poor start: retry from x",
        f"                out = raw({call}, self._cold_start(x), p)",
        f"        self._warm.set(out[{x0_start + links}:{x0_start + npos}])",
        f"        info = {{'iterations': int(out[{offsets['iterations'][0]}]), "
        f"'step': float(out[{offsets['step'][0]}])}}",
        f"        return {values}, info",
        "",
    ]


def _method(low: Lowered, model: Model) -> list[str]:
    s = low.spec
    if s.parts:
        return _parts_method(low, model)
    plain = [a.name for a in s.args if a.name != "tau_ext"]
    ext = [a for a in s.args if a.name == "tau_ext"]
    per_joint = bool(ext) and len(ext[0].symbols) > 1  # arms: a torque per joint, None for none
    params = ", ".join(["self", *plain, "p=None"] + ([f"tau_ext={'None' if per_joint else '0.0'}"] if ext else []))
    names = [("_NO_EXT if tau_ext is None else tau_ext" if per_joint else a.name) if a.name == "tau_ext" else a.name
             for a in s.args]
    call = ", ".join(names + ["p"])
    shape = "float" if not s.shape else f"ndarray {tuple(s.shape)}"
    doc = [f'        """{sentence(s.doc)}.', ""]
    for a in s.args:
        doc.append(f"        {a.name}: ({len(a.symbols)},) {a.doc}")
    doc.append("        p: None for the nominal PARAMS, a dict overriding some, or param_vector(...)")
    doc.append(f"        Returns {s.out_name}: {shape}, {s.out_doc}.")
    for message in s.messages:
        doc.append(f"        Raises CheckError where {message if message.startswith('the ') else 'the ' + message}.")
    doc.append('        """')
    return [f"    def {s.name}({params}):", *doc, f"        return self._{s.name}({call})", ""]


def emit_wrapper(model: Model, d: Derivation, lowered: list[Lowered], banner: str, input_hash: str) -> str:
    state = model.state_names()
    sigs = []
    for low in lowered:
        s = low.spec
        args = tuple((a.name, len(a.symbols)) for a in s.args)
        checks = s.messages
        sigs.append(f"    {s.name!r}: _support.Signature({s.name!r}, {args!r}, {s.out_name!r}, {tuple(s.shape)!r}, "
                    f"{checks!r}, {s.doc!r}, {tuple(s.parts)!r}),")
    params = "\n".join(f"    {p.name!r}: {p.value!r}," for p in model.params)
    tracking = [low for low in lowered if low.spec.name == "fbl_tracking"]
    reference = tuple(s.name for s in tracking[0].spec.args[1].symbols) if tracking else ()
    gains = tuple(s.name for s in tracking[0].spec.args[2].symbols) if tracking else ()
    info = "\n".join(f"    {p.name!r}: ({p.unit!r}, {p.tag!r}, {p.note!r})," for p in model.params)
    lines = [
        banner,
        f'"""{model.description}.',
        "",
        f"Model {model.name!r} ({model.typology}), generated from the symbolic model by codegen.py.",
        f"State x = ({', '.join(state)}), inputs u = ({', '.join(s.name for s in model.inputs)}), "
        f"outputs y = ({', '.join(o for o, _ in model.outputs)}).",
        "Parameters in SI units: PARAMS (nominal values) and PARAM_INFO (unit, provenance tag, note);",
        "tags: T thesis value, D derived, A assumed, U user.",
        "",
        "    from generated import " + model.name,
        f"    f = {model.name}.load()          # backend 'c' (default) or 'casadi'",
        "    f.fbl(x, v)                # u = A(x)^-1 (v - b(x))",
        '"""',
        "",
        "import sys as _sys",
        "",
        "from .. import _support",
        "from .._support import CheckError, EvaluationError, ModelInputError  # noqa: F401",
        "",
        f"MODEL = {model.name!r}",
        f"TYPOLOGY = {model.typology!r}",
        f"DESCRIPTION = {model.description!r}",
        f"INPUT_HASH = {input_hash!r}",
        f"STATE = {state!r}",
        "# Number of links: the state is (q, motor positions, dq, motor rates), q and dq of this length.",
        f"LINKS = {getattr(model, 'links', 1)!r}",
        f"INPUT = {tuple(s.name for s in model.inputs)!r}",
        f"OUTPUT = {tuple(o for o, _ in model.outputs)!r}",
        f"RELATIVE_DEGREES = {d.relative_degrees!r}",
        f"COORDINATES = {d.coordinate_names!r}",
        f"REFERENCE = {reference!r}",
        f"GAINS = {gains!r}",
        f"FLEXIBILITY = {tuple(k for k, _ in model.flexibility)!r}",
        f"NOMINAL_STATE = {tuple(model.nominal_state)!r}",
        "# Sampling box: q, deflections phi (motor angle theta = q - phi), theta_c, velocities.",
        f"DOMAIN = {dict(model.domain)!r}",
        f"DEFLECTIONS = {dict(model.deflections)!r}",
        "# Motor state -> (inertia, damping) parameter names.",
        f"MOTORS = {dict(model.motors)!r}",
        "# Mechanical range: range_margin(x)[i] > 0 inside, for each description here.",
        f"RANGE = {tuple(text for text, _ in model.limits)!r}",
        "PARAMS = {",
        params,
        "}",
        "PARAM_INFO = {",
        info,
        "}",
        "# Physical ranges, from the units: '>' must be > 0, '>=' must be >= 0 (else the functions refuse p).",
        f"PARAM_BOUNDS = {bounds(model.name, model.params)!r}",
        f"_NO_EXT = _support.zeros({getattr(model, 'links', 1)})  # tau_ext = 0 on every joint",
        "OP_COUNTS = {" + ", ".join(f"{low.spec.name!r}: {low.ops}" for low in lowered) + "}",
        "FUNCTIONS = {",
        *sigs,
        "}",
        "",
        "",
        "class Functions(_support.ModelFunctions):",
        f'    """Numeric functions of {model.name}; get an instance with load(). Arrays are 1-D numpy arrays."""',
        "",
    ]
    for low in lowered:
        lines += _method(low, model)
    lines += [
        "",
        'def load(backend: str = "c") -> Functions:',
        '    """Compiled C functions (default; falls back to casadi without a C compiler) or casadi ones."""',
        "    return _support.load(_sys.modules[__name__], Functions, backend)",
        "",
        "",
        "def sample_states(n: int, seed: int = 0):",
        '    """n states drawn uniformly from DOMAIN, shape (n, len(STATE))."""',
        "    return _support.sample_states(_sys.modules[__name__], n, seed)",
        "",
    ]
    return "\n".join(lines)
