"""Jinja2 rendering of the emitted files: one template per file kind in templates/*.jinja, StrictUndefined
(a missing context value is an error, never an empty string), and the line-breaking helpers they use."""

from __future__ import annotations

from functools import cache
from pathlib import Path

TEMPLATES = Path(__file__).parent / "templates"
C_WIDTH = 110  # emitted C: long statements break at about this column
PY_WIDTH = 120  # emitted Python: the project's line length


COMPARISONS = (">", ">=", "<", "<=", "==", "!=", "=")


def _split(text: str, level: int) -> list[str]:
    """text cut at the spaces at bracket depth `level` (binary + and - go with their right operand)."""
    words, depth, start = [], 0, 0
    for i, ch in enumerate(text):
        if ch in "([{":
            depth += 1
        elif ch in ")]}":
            depth -= 1
        elif ch == " " and depth == level:
            words.append(text[start:i])
            start = i + 1
    words.append(text[start:])
    out: list[str] = []
    glue = False
    for w in words:
        if out and (glue or out[-1] in ("+", "-", "&&", "||", "?", ":")):
            out[-1] += " " + w
        elif out and w in COMPARISONS:  # a comparison stays on one line with both operands
            out[-1] += " " + w
        else:
            out.append(w)
        glue = w in COMPARISONS
    return out


def _chunks(text: str, width: int = C_WIDTH, level: int = 0) -> list[str]:
    """text cut at its outermost spaces, a piece still too long at the next bracket depth, and one without
    spaces after a single '*'. Expressions from the printers carry no string literals."""
    if len(text) <= width or level > 24:
        return [text]
    words = _split(text, level)
    if len(words) == 1 and " " not in text:
        pieces = []
        while len(text) > width and (cut := _star(text)) > 0:
            pieces.append(text[:cut])
            text = text[cut:]
        return pieces + [text]
    if len(words) == 1:  # no space at this depth: look one bracket deeper
        return _chunks(text, width, level + 1)
    return [c for w in words for c in _chunks(w, width)]


def _star(w: str) -> int:
    """The position after the last single '*' before C_WIDTH in w, or -1."""
    for i in range(min(len(w), C_WIDTH) - 1, 0, -1):
        if w[i] == "*" and w[i - 1] != "*" and (i + 1 >= len(w) or w[i + 1] != "*"):
            return i + 1
    return -1


def wrap(head: str, text: str, tail: str = "", width: int = C_WIDTH, indent: str = "        ") -> str:
    """head + text + tail on one line if it fits in width, else text broken over lines at its spaces,
    continuation lines indented by `indent` (relative to head's own indentation)."""
    if len(head) + len(text) + len(tail) <= width:
        return head + text + tail
    lead = indent + head[: len(head) - len(head.lstrip())]
    lines, line = [], head
    chunks = _chunks(text, width - max(len(head), len(lead)) - len(tail))
    for k, chunk in enumerate(chunks):
        sep = "" if line in (head, lead) else " "
        end = len(tail) if k == len(chunks) - 1 else 0
        if line not in (head, lead) and len(line) + len(sep) + len(chunk) + end > width:
            lines.append(line)
            line, sep = lead, ""
        line += sep + chunk
    lines.append(line + tail)
    return "\n".join(lines)


def wrap_args(head: str, items, tail: str = "", width: int = C_WIDTH, indent: str = "    ") -> str:
    """head + items joined by ", " + tail, broken after a comma where a line would pass width (and an item
    too long for a line at its own spaces, as in wrap)."""
    items = list(items)
    if len(head) + sum(len(i) + 2 for i in items) + len(tail) <= width + 2:
        return head + ", ".join(items) + tail
    lead = indent + head[: len(head) - len(head.lstrip())]
    lines, line = [], head
    for k, item in enumerate(items):
        chunks = _chunks(item + ("," if k < len(items) - 1 else tail), width - max(len(head), len(lead)))
        for c, chunk in enumerate(chunks):
            # a long item starts a line of its own
            if line not in (head, lead) and (len(line) + 1 + len(chunk) > width or (c == 0 and len(chunks) > 1)):
                lines.append(line)
                line = lead
            line += ("" if line in (head, lead) else " ") + chunk
    lines.append(line)
    return "\n".join(lines)


def c_text(text: str) -> str:
    """Text for a C block comment: a '*/' in it (a URDF link or a description may hold one) would close it."""
    return text.replace("*/", "*\\/")


def py_text(text: str) -> str:
    """Text for a (non-raw) Python docstring: backslashes doubled (a '\\N' would not parse), '\"\"\"' escaped."""
    return text.replace("\\", "\\\\").replace('"""', '\\"\\"\\"')


def comment(text: str, close: bool = True, cont: str = " * ", width: int = C_WIDTH) -> str:
    """A C block comment of text (its first line where not `close`), wrapped at width."""
    import textwrap

    lines = textwrap.wrap(c_text(text), width - 6, break_long_words=False, break_on_hyphens=False)
    return "/* " + ("\n" + cont).join(lines) + (" */" if close else "")


def cline(text: str, lead: str = " *   ", cont: str = " *       ", width: int = C_WIDTH) -> str:
    """A line inside a C block comment, wrapped at width with a deeper continuation indent."""
    import textwrap

    return "\n".join(textwrap.wrap(c_text(text), width, initial_indent=lead, subsequent_indent=cont,
                                   break_long_words=False, break_on_hyphens=False))


def pywrap(head: str, text: str, width: int = PY_WIDTH) -> str:
    """A Python assignment `head + text`, parenthesized and broken over lines where it is too long."""
    if len(head) + len(text) <= width:
        return head + text
    return wrap(head + "(", text, ")", width, "    ")


def pyfmt(value, column: int = 0, indent: int = 0, width: int = PY_WIDTH) -> str:
    """repr(value) where it fits in width from `column`, else one element per line (tuples, lists, dicts),
    recursively, on a line indented by `indent`; a long string becomes adjacent literals in parentheses."""
    text = repr(value)
    if column + len(text) + 1 <= width:  # + 1: a trailing comma
        return text
    pad, inner = " " * indent, " " * (indent + 4)
    if isinstance(value, dict):
        items = [f"{inner}{k!r}: {pyfmt(v, indent + 6 + len(repr(k)), indent + 4, width)}," for k, v in value.items()]
        return "{\n" + "\n".join(items) + "\n" + pad + "}"
    if isinstance(value, (tuple, list)):
        items = [f"{inner}{pyfmt(v, indent + 4, indent + 4, width)}," for v in value]
        o, c = ("(", ")") if isinstance(value, tuple) else ("[", "]")
        return o + "\n" + "\n".join(items) + "\n" + pad + c
    if isinstance(value, str):
        parts, line = [], ""
        for w in value.split(" "):
            if line and indent + 4 + len(repr(line + " " + w + " ")) > width:
                parts.append(line + " ")
                line = w
            else:
                line = f"{line} {w}" if line else w
        parts.append(line)
        return "(\n" + "\n".join(inner + repr(s) for s in parts) + "\n" + pad + ")"
    return text


def doc_lines(text: str, indent: int, width: int = PY_WIDTH) -> str:
    """A docstring line (the docstring's own quotes at its ends kept), wrapped at width with the same
    indentation."""
    import textwrap

    pad = " " * indent
    q = '"""'
    head = q if text.startswith(q) else ""
    tail = q if text.endswith(q) and len(text) >= len(head) + 3 else ""
    text = head + py_text(text[len(head):len(text) - len(tail)]) + tail  # the delimiters of a one-line docstring
    return "\n".join(textwrap.wrap(text, width, initial_indent=pad, subsequent_indent=pad + "    ",
                                   break_long_words=False, break_on_hyphens=False)) or pad.rstrip()


@cache
def environment():
    import jinja2  # build time only: generated/ and runtime/ never import it

    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(TEMPLATES),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=True,
        lstrip_blocks=True,
        autoescape=False,
    )
    env.filters["pyrepr"] = repr
    env.filters["py_text"] = py_text
    env.globals.update(wrap=wrap, wrap_args=wrap_args, comment=comment, cline=cline, pywrap=pywrap, pyfmt=pyfmt,
                       doc=doc_lines)
    return env


def render(template: str, **context) -> str:
    """The text of templates/<template> for this context."""
    return environment().get_template(template).render(**context)
