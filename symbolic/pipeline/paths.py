"""Where the generator reads and writes: the checkout's built-in package, the templates copied into every
generated package, and the error for an output directory that cannot be used."""

from __future__ import annotations

from pathlib import Path

SYMBOLIC = Path(__file__).resolve().parent.parent
ROOT = SYMBOLIC.parent
DEFAULT_OUT = ROOT / "generated"  # the built-in package
SUPPORT_TEMPLATE = SYMBOLIC / "backends" / "templates" / "_support.py"
CALLPATH_TEMPLATE = SYMBOLIC / "backends" / "templates" / "_callpath.c"


class OutputError(RuntimeError):
    """The output directory cannot be used: not made by the generator, locked by another run, not a directory."""
