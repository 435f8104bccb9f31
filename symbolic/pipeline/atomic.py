"""Writes that an interruption cannot leave half done: a file replaced by one rename, a model directory by
another, and the recovery of what an interrupted run left (only ever under the output directory's lock)."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".tmp-{os.getpid()}-")
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; a plain open() would honour the umask
        with os.fdopen(fd, "w", newline="\n") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def replace_dir(out_dir: Path, name: str, files: dict[str, str]) -> None:
    # the temporaries name their owner's pid, for whoever looks
    tmp = Path(tempfile.mkdtemp(dir=out_dir, prefix=f".tmp-{os.getpid()}-{name}-"))
    os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes 0700
    old = out_dir / f".old-{name}-{os.getpid()}"
    try:
        for fname, text in files.items():
            with open(tmp / fname, "w", newline="\n") as fh:
                fh.write(text)
        final = out_dir / name
        if final.exists():
            os.replace(final, old)
        os.replace(tmp, final)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(old, ignore_errors=True)


def recover(out_dir: Path) -> None:
    """Undo what interrupted runs left: restore a model dir renamed away, drop temporaries. Only ever called
    under the lock (generate, clean): every other run that writes here is then finished."""
    for old in sorted(out_dir.glob(".old-*")):
        name = old.name[len(".old-"):].rpartition("-")[0]  # .old-<name>-<pid>
        if name and not (out_dir / name).exists():
            os.replace(old, out_dir / name)
        else:
            shutil.rmtree(old, ignore_errors=True)
    for tmp in out_dir.glob(".tmp-*"):
        shutil.rmtree(tmp, ignore_errors=True) if tmp.is_dir() else tmp.unlink()
