"""The files of a generated package as text: a model directory (the C source and header, the Python wrapper,
the casadi module, the manifest) and the package's own index, _support.py and _callpath.c."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Iterable

from ..backends.c import emit_c
from ..backends.casadi_py import emit_casadi_module
from ..backends.blocks import Lowering, lower_all
from ..backends.lowering import UnsupportedExpression
from ..backends.params import bounds
from ..backends.python_module import emit_wrapper
from ..backends.render import render
from ..derive.functions import derivation_and_functions
from ..models.arms import Arm, check_mass_matrix
from ..models.base import Model
from . import hashing
from .hashing import input_hash, sha
from .identity import BUILTIN_IDENTITY, PackageIdentity, banner
from .outdir import present_models
from .paths import CALLPATH_TEMPLATE, SUPPORT_TEMPLATE
from .report import Progress, log


def _emit_files(model: Model, d, lowering: Lowering, mark: str, h: str) -> dict[str, str]:
    lowered = lowering.lowered
    b = bounds(model, lowered)  # the nominal values obey them, else refused
    if isinstance(model, Arm):
        check_mass_matrix(model)  # the nominal link parameters keep M(q) positive definite
    source, header = emit_c(model, lowering, mark, h, b)
    return {
        "__init__.py": emit_wrapper(model, d, lowered, mark, h, b),
        "casadi_functions.py": emit_casadi_module(model, lowered, mark),
        f"{model.name}.c": source,
        f"{model.name}.h": header,
    }


def emit_model(model: Model, gen_hash: str, progress: Progress = lambda s: None,
               identity: PackageIdentity = BUILTIN_IDENTITY) -> dict[str, str]:
    """All files of one model directory, name -> text (manifest.json included)."""
    t0 = time.perf_counter()
    d, specs = derivation_and_functions(model)
    log.debug(f"  {model.name}: derived relative degrees {d.relative_degrees} ({time.perf_counter() - t0:.2f} s)")
    if model.potential is None:  # the energy function needs U in closed form (thesis ch. 3: tau_e = dU_e/dphi)
        progress(f"  {model.name}: no `energy` function: the potential energy has no closed form the backends can "
                 f"print (sympy cannot integrate tau_e, or g(q), over the reals, or only with functions such as "
                 f"polylog or erf, as for log(1 + exp(a phi))); pass potential=U_e(phi) instead of tau_e= "
                 f"(gravity=: a g with a closed-form integral) to get it")
    t = time.perf_counter()
    try:
        lowering = lower_all(specs, {p.name for p in model.params})
    except UnsupportedExpression as exc:  # names the function; add the model
        raise UnsupportedExpression(f"model {model.name!r}: {exc}") from None
    lowered = lowering.lowered
    for low in lowered:
        log.debug(f"  {model.name}.{low.spec.name}: {low.ops} ops after CSE")
    log.debug(f"  {model.name}: lowered in {time.perf_counter() - t:.2f} s")
    h, inputs = input_hash(model, gen_hash)
    mark = banner(f"from model '{model.name}'", gen_hash, identity.command)
    try:
        files = _emit_files(model, d, lowering, mark, h)
    except UnsupportedExpression as exc:
        raise UnsupportedExpression(f"model {model.name!r}: {exc}") from None
    manifest = {
        "model": model.name,
        "typology": model.typology,
        "generator_version": hashing.GENERATOR_VERSION,
        "input_hash": h,
        "inputs": inputs,
        "relative_degrees": list(d.relative_degrees),
        "functions": {
            low.spec.name: {
                "args": [[a.name, len(a.symbols)] for a in low.spec.args] + [["p", len(model.params)]],
                "output": [low.spec.out_name, list(low.spec.shape)],
                "checks": list(low.spec.messages),
                "ops": low.ops,
            }
            for low in lowered
        },
        "files": {name: sha(text) for name, text in sorted(files.items())},
    }
    files["manifest.json"] = json.dumps(manifest, indent=2, sort_keys=True) + "\n"
    return files


def package_files(model_names: Iterable[str], gen_hash: str,
                  identity: PackageIdentity = BUILTIN_IDENTITY) -> dict[str, str]:
    """The package's __init__.py, _support.py, _callpath.c and py.typed (PEP 561: its wrappers are annotated)."""
    names = tuple(model_names)
    first = "vsa2" if identity.builtin and "vsa2" in names else (names[0] if names else "MODEL")
    # a user package named `generated` hides the built-in one from Python started in the folder that holds it
    shadows = not identity.builtin and identity.import_path == "generated"
    init = render("package_init.py.jinja", banner=banner("as the package index", gen_hash, identity.command),
                  models=names, builtin=identity.builtin, top=identity.top, command=identity.command,
                  import_path=identity.import_path, first=first, shadows=shadows)
    support = banner("from symbolic/backends/templates/_support.py", gen_hash, identity.command) + "\n" + \
        SUPPORT_TEMPLATE.read_text()
    callpath = banner("from symbolic/backends/templates/_callpath.c", gen_hash, identity.command).replace(
        "#", "//") + "\n" + CALLPATH_TEMPLATE.read_text()
    return {"__init__.py": init, "_support.py": support, "_callpath.c": callpath, "py.typed": ""}


def index_files(out_dir: Path, gen_hash: str, identity: PackageIdentity) -> dict[str, str]:
    """The package files (index, _support.py, _callpath.c, py.typed) for the models present in out_dir: what generate
    writes and check compares, from this one function."""
    return package_files(present_models(out_dir), gen_hash, identity)
