"""The markdown report shared by the benchmark scripts: printed as it grows, written at the end."""

from __future__ import annotations

import contextlib
import subprocess
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
lines: list[str] = []


@contextlib.contextmanager
def worktree(rev: str):
    """A detached git worktree of commit rev (a baseline to run from, in a subprocess with PYTHONPATH on it),
    removed afterwards."""
    with tempfile.TemporaryDirectory(prefix="bench-baseline-") as work:
        tree = Path(work) / "tree"
        subprocess.run(["git", "worktree", "add", "--detach", "-q", str(tree), rev], cwd=ROOT, check=True)
        try:
            yield tree
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT, check=True)


def emit(text: str = "") -> None:
    print(text, flush=True)
    lines.append(text)


def goal(label: str, ok: bool, detail: str) -> str:
    text = f"- goal {label}: **{'met' if ok else 'NOT met'}** ({detail})"
    emit(text)
    return text
