"""How the pipeline reports what it does: the `symbolic` logger (the CLI's -v / -q set its level) and the
progress callback every long step takes (default: the logger's info)."""

from __future__ import annotations

import logging
from typing import Callable

log = logging.getLogger("symbolic")

Progress = Callable[[str], None]


def info(message: str) -> None:
    """The default progress callback: one INFO record of the `symbolic` logger."""
    log.info(message)

