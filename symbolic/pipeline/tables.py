"""Plain text tables (codegen list, codegen summary)."""

from __future__ import annotations

from typing import Iterable


def table(header: list[str], rows: list[list[str]], right: Iterable[int] = (), indent: str = "") -> list[str]:
    """Lines of a text table whose columns are as wide as their widest cell (two spaces apart); columns in
    `right` are right-aligned. The last column is not padded."""
    right = set(right)
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]

    def line(cells):
        out = [c.rjust(w) if i in right else c.ljust(w) for i, (c, w) in enumerate(zip(cells, widths))]
        return (indent + "  ".join(out)).rstrip()

    return [line(header), *(line(r) for r in rows)]
