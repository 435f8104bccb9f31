"""The markdown report shared by the benchmark scripts: printed as it grows, written at the end."""

from __future__ import annotations

lines: list[str] = []


def emit(text: str = "") -> None:
    print(text, flush=True)
    lines.append(text)


def goal(label: str, ok: bool, detail: str) -> str:
    text = f"- goal {label}: **{'met' if ok else 'NOT met'}** ({detail})"
    emit(text)
    return text
