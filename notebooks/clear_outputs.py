"""Clear the outputs and execution counts of notebooks before committing them (the tests require it).

    .venv/bin/python notebooks/clear_outputs.py [NOTEBOOK ...]     (default: every notebooks/*.ipynb)
"""

from __future__ import annotations

import sys
from pathlib import Path

import nbformat


def clear(path: Path) -> bool:
    """Strip outputs and execution counts in place; True if the file changed."""
    nb = nbformat.read(path, as_version=4)
    changed = False
    for cell in nb.cells:
        if cell.cell_type == "code" and (cell.outputs or cell.execution_count is not None):
            cell.outputs, cell.execution_count, changed = [], None, True
    if changed:
        nbformat.write(nb, path)
    return changed


def main(argv: list[str]) -> int:
    paths = [Path(a) for a in argv] or sorted(Path(__file__).resolve().parent.glob("*.ipynb"))
    for p in paths:
        if p.suffix != ".ipynb" or not p.is_file():
            raise SystemExit(f"clear_outputs.py: {p} is not a notebook file")
        print(f"{p}: {'cleared' if clear(p) else 'already clear'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
