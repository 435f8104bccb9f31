"""The compiled side of a generated package: import it, build its C libraries (build), time its functions
(summary), and remove its libraries and the leftovers of interrupted runs (clean)."""

from __future__ import annotations

import importlib
import importlib.util
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Iterable

from .. import catalog
from . import paths
from .atomic import recover
from .hashing import sha
from .locking import locked
from .outdir import check_out_dir, is_builtin_package, is_generated_package, runtime_support
from .paths import OutputError
from .report import Progress, info
from .tables import table
from .timing import median_us


def import_package(out_dir: Path | None = None):
    """The generated package in out_dir, imported (default: the built-in `generated`). A user package is
    imported under its own name with its parent folder on sys.path, as its users would import it."""
    if out_dir is None or is_builtin_package(out_dir):
        return importlib.import_module("generated")
    out_dir = Path(out_dir).resolve()
    if not (out_dir / "__init__.py").exists() or not is_generated_package(out_dir):
        raise OutputError(f"{out_dir} is not a package made by codegen (no generated __init__.py); "
                          f"generate it first: codegen generate --models-file FILE --out {out_dir}")
    name = out_dir.name
    if not name.isidentifier():
        raise OutputError(f"{out_dir}: the folder name {name!r} is not a Python identifier, so it cannot be "
                          f"imported; name the output directory like a module (e.g. my_controllers)")
    have = sys.modules.get(name)
    if have is not None and Path(getattr(have, "__file__", "") or "").resolve().parent != out_dir:
        raise OutputError(f"{out_dir}: another module named {name!r} is already imported ({have!r}); "
                          f"rename the output directory")
    if str(out_dir.parent) not in sys.path:
        sys.path.insert(0, str(out_dir.parent))
    return importlib.import_module(name)


def build(models: Iterable[str] | None = None, progress: Progress = info,
          out_dir: Path | None = None) -> dict[str, Path]:
    """Compile the C library of each model of a generated package (default: the built-in one) into its build
    cache (cached by source hash), one compiler per core at a time, the largest sources first."""
    from concurrent.futures import ThreadPoolExecutor

    gen = import_package(out_dir)
    modules = {name: importlib.import_module(f"{gen.__name__}.{name}") for name in _generated_names(gen, models)}
    lines = {name: (Path(m.__file__).parent / f"{name}.c").read_bytes().count(b"\n") for name, m in modules.items()}
    for name, m in modules.items():
        lib = m._support.library_path(m)
        if not lib.exists():  # a first compile: the URDF arms' take tens of seconds
            progress(f"{name}: compiling {lines[name]:,} lines of generated C into {lib.parent} (about "
                     f"{max(1, round(m._support.compile_seconds(lines[name])))} s) ...")

    def one(name: str) -> float:
        t0 = time.perf_counter()
        modules[name]._support.load_library(modules[name])
        return time.perf_counter() - t0

    order = sorted(modules, key=lambda n: -lines[n])
    with ThreadPoolExecutor(max(1, min(len(order), os.cpu_count() or 1))) as pool:  # each compile: a process
        seconds = dict(zip(order, pool.map(one, order)))
    out = {}
    for name, m in modules.items():
        out[name] = m._support.library_path(m)
        progress(f"{name}: {out[name]} ({seconds[name]:.2f} s)")
    return out


def _generated_names(gen, models: Iterable[str] | None) -> list[str]:
    names = list(models or gen.MODELS)
    unknown = [n for n in names if n not in gen.MODELS]
    if unknown:
        raise catalog.UnknownModel(f"unknown generated model {unknown[0]!r}"
                                   f"{catalog.did_you_mean(unknown[0], gen.MODELS)}; generated models: "
                                   f"{', '.join(gen.MODELS)}")
    return names


def _support_module(out_dir: Path):
    """The runtime binding of a generated package (its _support.py), or None where it has none."""
    if is_builtin_package(out_dir):
        return importlib.import_module("generated._support")
    path = out_dir / "_support.py"
    if not path.exists():
        return None
    name = f"_codegen_support_{sha(str(path.resolve()))[:12]}"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, path)
        sys.modules[name] = module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    return sys.modules[name]


def clean(out_dir: Path | None = None, progress: Progress = info, cache: bool = False) -> None:
    """Remove the package's own compiled libraries (its _build/) and leftovers of interrupted runs, under the
    lock; cache=True also removes the per-user build cache (shared by all packages; rebuilt on first use). An
    installed package is never written: only the cache is cleaned for it."""
    out_dir = Path(paths.DEFAULT_OUT if out_dir is None else out_dir)
    if cache:
        user = runtime_support().user_cache_dir()
        if user.exists():
            shutil.rmtree(user)
            progress(f"removed {user}")
        else:
            progress(f"{user}: no build cache")
    if not out_dir.is_dir():
        progress(f"{out_dir}: nothing to clean")
        return
    if runtime_support().installed_location(out_dir):
        if not cache:
            progress(f"{out_dir} is installed and never written; its libraries are in "
                     f"{runtime_support().user_cache_dir()}: remove them with `codegen clean --cache`")
        return
    check_out_dir(out_dir)
    with locked(out_dir, progress):
        recover(out_dir)
        support = _support_module(out_dir)
        own = support.cache_dirs()[0] if support is not None else None
        if own is not None and own.parent.resolve() == out_dir.resolve() and own.exists():
            shutil.rmtree(own)
            progress(f"removed {own}")
        for pyc in out_dir.rglob("__pycache__"):
            shutil.rmtree(pyc, ignore_errors=True)


def summary(models: Iterable[str] | None = None, progress: Progress = info, out_dir: Path | None = None) -> None:
    """Per model of a generated package (default: the built-in one): each function's signature, op count and
    median call latency in both backends, at the nominal state (arguments from _support.example_arguments)."""

    gen = import_package(out_dir)
    for name in _generated_names(gen, models):
        mod = importlib.import_module(f"{gen.__name__}.{name}")
        fc, fk = mod.load("c"), mod.load("casadi")
        progress(f"\n{name} ({mod.TYPOLOGY}): state ({', '.join(mod.STATE)}), inputs ({', '.join(mod.INPUT)}), "
                 f"outputs ({', '.join(mod.OUTPUT)}), relative degrees {mod.RELATIVE_DEGREES}")
        rows = []
        for fname, sig in mod.FUNCTIONS.items():
            args = mod._support.example_arguments(mod, fname)
            c_fn, k_fn = getattr(fc, fname), getattr(fk, fname)
            c_us = median_us(lambda c_fn=c_fn, args=args: c_fn(*args), 2000)
            k_us = median_us(lambda k_fn=k_fn, args=args: k_fn(*args), 100)
            argtxt = ", ".join(f"{a}[{n}]" for a, n in sig.args) + ", p"
            out = f"{sig.out_name}{list(sig.shape) if sig.shape else ''}"
            rows.append([fname, argtxt, out, str(mod.OP_COUNTS[fname]), f"{c_us:.2f}", f"{k_us:.1f}"])
        header = ["function", "arguments", "output", "ops", "C [us]", "casadi [us]"]
        for line in table(header, rows, right=(3, 4, 5), indent="  "):
            progress(line)
