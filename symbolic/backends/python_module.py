"""The generated Python wrapper of a model: metadata (signatures, shapes, names, units, checks, parameter
table) and one thin documented, annotated method per function. The text is in templates/model_init.py.jinja;
this module builds its context."""

from __future__ import annotations

from ..derive.lie import Derivation
from ..models.base import Model
from .lowering import Lowered
from .render import render

SYMBOLS = ("sigma", "tau", "theta", "phi", "rho")  # Greek names that start a docstring as they are


def sentence(doc: str) -> str:
    """doc as the first line of a docstring: an ordinary first word capitalized, a symbol ("b(x)", "x'",
    "u =", "sigma") left as it is."""
    word = doc.split(" ", 1)[0]
    return doc[0].upper() + doc[1:] if len(word) > 1 and word.isalpha() and word.islower() and word not in SYMBOLS \
        else doc


def _parts(low: Lowered, model: Model) -> dict:
    """Functions with named output parts (gravity_free_state, gravity_cancellation): the method's docs and
    arguments; ModelFunctions.newton_parts splits the result and keeps the Newton warm start."""
    s = low.spec
    offsets, k = {}, 0
    for name, size in s.parts:
        offsets[name] = (k, k + size)
        k += size
    arrays = [name for name, _ in s.parts if name not in ("iterations", "step")]
    docs = [f'"""{sentence(s.doc)}.', ""]
    docs += [f"{a.name}: ({len(a.symbols)},) {a.doc}" for a in s.args if a.name != "guess"]
    docs += [
        "guess: motor positions to start Newton from (default: the previous solution, else those of x)",
        f"Returns ({', '.join(arrays)}, info): "
        + ", ".join(f"{a} ({offsets[a][1] - offsets[a][0]},)" for a in arrays)
        + "; info = {'iterations': Newton iterations (0: closed form), 'step': last Newton step}.",
        "Raises CheckError where no valid gravity-free state exists, Newton fails, or A(x) is singular.",
    ]
    plain = [a.name for a in s.args if a.name != "guess"]
    return {
        "params": ["self", *[f"{a}: ArrayLike" for a in plain], "p: Params = None", "guess: ArrayLike | None = None"],
        "returns": "tuple[" + ", ".join(["ndarray"] * len(arrays) + ["dict"]) + "]",
        "docs": docs, "call": ", ".join(plain) + ("," if len(plain) == 1 else ""),
    }


def _method(low: Lowered, model: Model) -> dict:
    s = low.spec
    f = {"name": s.name, "sig_args": tuple((a.name, len(a.symbols)) for a in s.args), "out_name": s.out_name,
         "shape": tuple(s.shape), "messages": tuple(s.messages), "doc": s.doc, "parts": tuple(s.parts)}
    if s.parts:
        return f | _parts(low, model)
    plain = [a.name for a in s.args if a.name != "tau_ext"]
    ext = [a for a in s.args if a.name == "tau_ext"]
    per_joint = bool(ext) and len(ext[0].symbols) > 1  # arms: a torque per joint, None for none
    params = ["self", *[f"{a}: ArrayLike" for a in plain], "p: Params = None"]
    if ext:
        params.append("tau_ext: ArrayLike | None = None" if per_joint else "tau_ext: float = 0.0")
    names = [("_NO_EXT if tau_ext is None else tau_ext" if per_joint else a.name) if a.name == "tau_ext" else a.name
             for a in s.args]
    docs = [f'"""{sentence(s.doc)}.', ""]
    docs += [f"{a.name}: ({len(a.symbols)},) {a.doc}" for a in s.args]
    docs.append("p: None for the nominal PARAMS, a dict overriding some, or param_vector(...)")
    docs.append(f"Returns {s.out_name}: {'float' if not s.shape else f'ndarray {tuple(s.shape)}'}, {s.out_doc}.")
    docs += [f"Raises CheckError (C status {k}): {m}." for k, m in enumerate(s.messages, 1)]
    return f | {"params": params, "returns": "ndarray" if s.shape else "float", "docs": docs,
                "call": ", ".join(names + ["p"])}


def emit_wrapper(model: Model, d: Derivation, lowered: list[Lowered], banner: str, input_hash: str,
                 bounds: dict[str, str]) -> str:
    tracking = [low for low in lowered if low.spec.name == "fbl_tracking"]
    return render(
        "model_init.py.jinja", banner=banner, name=model.name, typology=model.typology,
        description=model.description, input_hash=input_hash, state=model.state_names(),
        links=getattr(model, "links", 1), inputs=tuple(s.name for s in model.inputs),
        outputs=tuple(o for o, _ in model.outputs), relative_degrees=d.relative_degrees,
        coordinates=d.coordinate_names,
        reference=tuple(s.name for s in tracking[0].spec.args[1].symbols) if tracking else (),
        gains=tuple(s.name for s in tracking[0].spec.args[2].symbols) if tracking else (),
        flexibility=tuple(k for k, _ in model.flexibility), nominal_state=tuple(model.nominal_state),
        domain=dict(model.domain), deflections=dict(model.deflections), motors=dict(model.motors),
        range=tuple(text for text, _ in model.limits),
        params=[{"name": p.name, "value": p.value, "info": (p.unit, p.tag, p.note)} for p in model.params],
        bounds=bounds, op_counts={low.spec.name: low.ops for low in lowered},
        functions=[_method(low, model) for low in lowered],
        external=next(tuple(s.name for s in a.symbols) for low in lowered if low.spec.name == "dynamics"
                      for a in low.spec.args if a.name == "tau_ext"),
    )
