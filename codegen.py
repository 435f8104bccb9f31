#!/usr/bin/env python3
"""codegen.py: the checkout's entry to the `codegen` command (symbolic/cli.py), on the checkout's sources.

`python codegen.py generate` regenerates this checkout's generated/. Installed (pip install .), the same
command is `codegen` (or `python -m symbolic`) and uses the installed sources instead.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))


def _installed_elsewhere() -> str | None:
    """Where another copy of the toolchain is installed (a non-editable pip install), if any: this script
    does not use it, and says so."""
    from importlib.metadata import PackageNotFoundError, distribution

    try:
        dist = distribution("compliant-codegen")
    except PackageNotFoundError:
        return None
    spec = importlib.util.find_spec("symbolic")  # the checkout's, through sys.path[0]
    where = Path(dist.locate_file("symbolic")).resolve()
    return str(where) if spec is not None and where.exists() and where != ROOT / "symbolic" else None


def main(argv: list[str] | None = None) -> int:
    from symbolic.cli import main as cli_main

    return cli_main(argv, prog="codegen.py")


if __name__ == "__main__":
    other = _installed_elsewhere()
    if other:
        print(f"codegen.py: using the sources of the checkout {ROOT} (an installed copy in {other} is not used; "
              f"run `codegen` for that one)", file=sys.stderr)
    sys.exit(main())
