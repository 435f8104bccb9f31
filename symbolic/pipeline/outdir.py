"""Which directories the generator may write, and what it finds in them: the default output, the refusals
(an installed location, a foreign directory, the built-in package for user models), the models present."""

from __future__ import annotations

import importlib.util
import json
import os
import sys
from pathlib import Path
from typing import Iterable

from .. import catalog
from . import paths
from .identity import MARK
from .locking import LOCK
from .paths import OutputError, SUPPORT_TEMPLATE


def is_builtin_package(out_dir: Path) -> bool:
    return Path(out_dir).resolve() == paths.DEFAULT_OUT.resolve()

_TEMPLATE = None


def runtime_support():
    """The runtime support template (symbolic/backends/templates/_support.py) as a module: where the runtime
    caches libraries and what counts as installed, shared with every generated package."""
    global _TEMPLATE
    if _TEMPLATE is None:
        name = "_codegen_support_template"
        spec = importlib.util.spec_from_file_location(name, SUPPORT_TEMPLATE)
        sys.modules[name] = module = importlib.util.module_from_spec(spec)  # dataclasses look it up
        spec.loader.exec_module(module)
        _TEMPLATE = module
    return _TEMPLATE


def default_out(user_models: bool = False) -> Path:
    """The CLI's output directory without --out: the built-in package of a checkout for the built-in models;
    ./generated of the current directory for user models. Where the built-in package is installed (or not
    writable) the built-in models are refused: they are generated there already, and a ./generated copy would
    hide that package from every Python started in this folder (`import generated` finds ./generated first)."""
    if user_models:
        return Path.cwd() / "generated"
    if os.access(paths.DEFAULT_OUT, os.W_OK) and not runtime_support().installed_location(paths.DEFAULT_OUT):
        return paths.DEFAULT_OUT
    raise OutputError(
        f"the built-in models are installed, generated already, in {paths.DEFAULT_OUT} (read-only); use them as they "
        f"are (`codegen check` says whether they are fresh). For a copy of your own pass --out DIR with a name "
        f"other than `generated`: a ./generated would hide the installed package from Python started here"
    )


def shadows_builtin(out_dir: Path) -> bool:
    """A package folder named `generated` that is not the built-in package: Python started in its parent folder
    imports it as `generated` instead of the built-ins (`python -m runtime run ...` then lacks them)."""
    return Path(out_dir).name == "generated" and not is_builtin_package(out_dir)


def check_target(out_dir: Path, user_models: bool) -> None:
    """Refuse to write user models into the built-in package, and anything into an installed location."""
    if runtime_support().installed_location(out_dir):
        raise OutputError(
            f"{out_dir} is inside an installed location (site-packages): pip owns it and it is never written "
            f"after installation; generate into a directory of yours (--out DIR / out_dir=)"
        )
    if user_models and is_builtin_package(out_dir):
        raise OutputError(
            f"{out_dir} is the built-in package: user models go into their own package; pass --out DIR "
            f"(out_dir=) naming a directory of yours"
        )


def _ours(name: str) -> bool:
    """The lock and the temporaries of (interrupted) runs."""
    return name == LOCK or name.startswith((".tmp-", ".old-"))


def is_generated_package(out_dir: Path) -> bool:
    """Made by the generator: its index or _support.py carries the generator's mark, or a model directory
    its manifest (a first run interrupted before it wrote the index)."""
    for fname in ("__init__.py", "_support.py"):
        try:
            with open(out_dir / fname) as fh:
                if fh.readline().startswith(MARK):
                    return True
        except (OSError, UnicodeDecodeError):
            pass
    return any(read_manifest(out_dir, p.name) is not None for p in out_dir.iterdir() if p.is_dir())


def check_out_dir(out_dir: Path) -> None:
    """Refuse an output directory that is neither new, empty, nor a package the generator made."""
    if not out_dir.exists():
        return
    if not out_dir.is_dir():
        raise OutputError(f"{out_dir} is not a directory; choose another output directory")
    if not [p for p in out_dir.iterdir() if not _ours(p.name)] or is_generated_package(out_dir):
        return
    raise OutputError(
        f"{out_dir} is not a package made by codegen.py (no generated __init__.py, _support.py or "
        f"<model>/manifest.json) and not empty: refusing to write into it; choose a new or empty directory"
    )


def check_model_dirs(out_dir: Path, names: Iterable[str]) -> None:
    """A folder named like a model is replaced only if the generator made it (it holds a manifest)."""
    for name in names:
        if (out_dir / name).exists() and read_manifest(out_dir, name) is None:
            raise OutputError(
                f"{out_dir / name} exists but was not made by codegen.py (no valid manifest.json): refusing to "
                f"replace it; move it away, or give model {name!r} another name"
            )


def index_command(out_dir: Path) -> str | None:
    """The regeneration command recorded in the banner of out_dir's index, None without one."""
    try:
        with open(out_dir / "__init__.py") as fh:
            for line in (fh.readline(), fh.readline()):
                if line.startswith("# Regenerate with: "):
                    return line[len("# Regenerate with: "):].strip()
    except (OSError, UnicodeDecodeError):
        pass
    return None


def read_manifest(out_dir: Path, name: str) -> dict | None:
    try:
        return json.loads((out_dir / name / "manifest.json").read_text())
    except (OSError, ValueError):
        return None


def index_order(names: Iterable[str]) -> list[str]:
    """The order of a package index: built-in models in catalog order, then the others sorted. It depends on
    the set of names only (not on the order of MODELS or of the command line), so generate and check agree."""
    found = set(names)
    order = [n for n in catalog.BUILTIN if n in found]
    return order + sorted(found - set(order))


def present_models(out_dir: Path) -> list[str]:
    """The models generated in out_dir (those with a manifest), in index order."""
    return index_order(p.parent.name for p in out_dir.glob("*/manifest.json"))
