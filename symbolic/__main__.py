"""python -m symbolic: the codegen command (symbolic.cli)."""

import sys

from .cli import main

sys.exit(main(prog="python -m symbolic"))
