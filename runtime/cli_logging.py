"""What the runtime's CLIs (python -m runtime, python -m runtime sweep) say on stderr: the `runtime` logger's
records at the level -v / -q choose, and the note before a long first compile. A large generated model (the URDF
arms: 8k to 10k lines of C) takes seconds to compile the first time it is loaded through C, and without a
word that looks like a hang. The note says what is compiled, into where, about how long such a compile takes, and
how to build ahead."""

from __future__ import annotations

import contextlib
import os
import importlib
import logging
from pathlib import Path

log = logging.getLogger("runtime")

LARGE_LINES = 7_000  # lines of generated C from which the first compile is announced: the URDF arms (7.8k-9.3k
# lines, 7-9 s), not the 1-dof models and planar arms (2.8k-5.6k lines with their SIMD lanes, 1-4 s)


def first_compile_notice(module) -> str | None:
    """The note for a generated model module whose C library is not in the build cache yet and whose C source is
    large (LARGE_LINES); None where it is built already, small, or not a generated model."""
    support = getattr(module, "_support", None)
    if support is None or not hasattr(support, "library_path"):
        return None
    try:
        lib = support.library_path(module)
        source = Path(module.__file__).parent / f"{module.MODEL}.c"
        if lib.exists() or lib.name in getattr(support, "_LOADED", {}):  # built, or loaded in this process
            return None
        lines = source.read_bytes().count(b"\n")
    except (OSError, AttributeError):
        return None
    if lines < LARGE_LINES:
        return None
    package = module.__name__.rpartition(".")[0]
    ahead = f"codegen build {module.MODEL}" if package == "generated" else \
        f"codegen build --out {Path(module.__file__).parent.parent} {module.MODEL}"
    return (f"{module.MODEL}: compiling its generated C ({source.name}, {lines:,} lines) into {lib.parent} once; a "
            f"compile of this size takes about {support.compile_seconds(lines):.0f} s (later runs load the cached "
            f"library). Build ahead with: {ahead}")


@contextlib.contextmanager
def announcing_first_compiles():
    """For the body, generated.load(model) (through C) logs first_compile_notice before a long first compile."""
    import generated

    real = generated.load

    def load(model: str, backend: str = "c", build_dir=None):
        log.debug(f"loading {model} ({backend})")
        if backend == "c" and build_dir is None and model in generated.MODELS:
            note = first_compile_notice(importlib.import_module(f"generated.{model}"))
            if note:
                log.info(note)
        return real(model, backend, build_dir)

    generated.load = load
    try:
        yield
    finally:
        generated.load = real


def configure_logging(verbose: bool = False, quiet: bool = False) -> None:
    """The CLI's handlers of the `runtime` logger (generated._support.cli_handlers); -q also stops the progress
    bars."""
    from generated import _support

    _support.cli_handlers(log, verbose, quiet)
    if quiet:
        os.environ["COMPLIANT_PROGRESS"] = "0"  # runtime.progress: no bars (the Dask workers inherit it)
