"""The advisory lock of an output directory (flock on its .codegen.lock): generate and clean hold it
exclusively for their whole run, check shares it; a second run waits for the first, then gives up."""

from __future__ import annotations

import os
import time
from contextlib import contextmanager
from pathlib import Path

from .paths import OutputError
from .report import Progress, info

LOCK = ".codegen.lock"  # in the output directory; flock'ed by generate and clean
LOCK_TIMEOUT_ENV = "COMPLIANT_LOCK_TIMEOUT"  # seconds a run waits for another one (default LOCK_TIMEOUT)
LOCK_TIMEOUT = 600.0


def _lock_timeout() -> float:
    text = os.environ.get(LOCK_TIMEOUT_ENV, "")
    try:
        return float(text) if text else LOCK_TIMEOUT
    except ValueError:
        raise OutputError(f"${LOCK_TIMEOUT_ENV} must be a number of seconds, got {text!r}") from None


@contextmanager
def locked(out_dir: Path, progress: Progress = info, shared: bool = False):
    """Hold the output directory's lock file (flock, exclusive or shared) for the body. A run that finds it
    held says so and waits, up to $COMPLIANT_LOCK_TIMEOUT seconds, then raises OutputError. A shared lock is
    skipped where the lock file cannot be opened (a read-only package)."""
    try:
        import fcntl
    except ImportError:  # no flock (Windows): one run at a time is then up to the user
        yield
        return
    path = out_dir / LOCK
    try:
        fh = open(path, "r" if shared else "a+")
    except OSError:
        if not shared:
            raise
        yield
        return
    with fh:
        mode = fcntl.LOCK_SH if shared else fcntl.LOCK_EX
        t0, said = time.monotonic(), False
        while True:
            try:
                fcntl.flock(fh, mode | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                fh.seek(0)
                holder = fh.read().strip() or "?"
                waited, limit = time.monotonic() - t0, _lock_timeout()
                if waited >= limit:
                    raise OutputError(
                        f"{out_dir}: another codegen run (pid {holder}) still holds {LOCK} after {waited:.0f} s; "
                        f"let it finish, or set ${LOCK_TIMEOUT_ENV} to wait longer (now {limit:g} s)"
                    ) from None
                if not said:
                    progress(f"waiting for another codegen run (pid {holder}) on {out_dir} to finish ...")
                    said = True
                time.sleep(0.05)
        if not shared:
            fh.seek(0)
            fh.truncate()
            fh.write(f"{os.getpid()}\n")
            fh.flush()
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)
