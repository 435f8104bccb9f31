"""One progress bar for every long run (encoder sweeps, studies, arm generation, notebooks).

tqdm draws it on stderr when it is installed (the `studies` and `test` extras) and stderr is a terminal, or when
COMPLIANT_PROGRESS=1; otherwise (a log file, CI, a deployed controller without tqdm) the bar is silent.
"""

from __future__ import annotations

import os
import sys
from contextlib import contextmanager


def enabled() -> bool:
    flag = os.environ.get("COMPLIANT_PROGRESS")
    if flag is not None:
        return flag not in ("", "0")
    return sys.stderr.isatty()


class _Silent:
    def update(self, n: int = 1) -> None:
        pass

    def set_postfix_str(self, s: str) -> None:
        pass


@contextmanager
def progress(total: int, desc: str, unit: str = "it"):
    """Context manager yielding a bar with .update(n) and .set_postfix_str(s)."""
    try:
        from tqdm.auto import tqdm
    except ImportError:
        tqdm = None
    if tqdm is None or not enabled():
        yield _Silent()
        return
    with tqdm(total=total, desc=desc, unit=unit, dynamic_ncols=True, leave=False) as bar:
        yield bar


def track(iterable, desc: str, total: int | None = None, unit: str = "it"):
    """Iterate with a bar (silent when disabled)."""
    total = len(iterable) if total is None and hasattr(iterable, "__len__") else total
    with progress(total or 0, desc, unit) as bar:
        for item in iterable:
            yield item
            bar.update(1)
