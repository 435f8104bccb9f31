"""Standalone C99 source and header per model: libm only, no allocation, documented argument order."""

from __future__ import annotations

from ..models.base import Model
from .lowering import CPrinter, Lowered, array_name

ABI_VERSION = 1


def _signature(model: str, low: Lowered) -> str:
    args = [f"const double *{array_name(a)}" for a in low.spec.args] + ["const double *p", "double *out"]
    return f"int {model}_{low.spec.name}({', '.join(args)})"


def _batch_signature(model: str, low: Lowered) -> str:
    args = ["long n"] + [f"const double *{array_name(a)}" for a in low.spec.args]
    args += ["const double *p", "double *out", "int *status"]
    return f"int {model}_{low.spec.name}_batch({', '.join(args)})"


def emit_header(model: Model, lowered: list[Lowered], banner: str, input_hash: str) -> str:
    name = model.name
    guard = f"{name.upper()}_GENERATED_H"
    params = ", ".join(f"{i}:{p.name}" for i, p in enumerate(model.params))
    lines = [
        banner.replace("#", "//"),
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        f"/* Model {name} ({model.typology}): {model.description}.",
        f" * State x[{len(model.state)}]: {', '.join(model.state_names())}.",
        f" * Parameters p[{len(model.params)}] (SI): {params}.",
        " * Every function returns 0 on success, -1 if an output is not finite (NaN or inf), and k > 0 if",
        " * its k-th validity check failed (listed per function); `out` is then not meaningful.",
        " * The *_batch variants evaluate n states in one loop: inputs are n contiguous rows, p is shared,",
        " * status[i] receives the code of row i, and the return value counts the failed rows.",
        " * No function allocates memory or keeps state; all are reentrant. */",
        "",
        f"#define {name.upper()}_NX {len(model.state)}",
        f"#define {name.upper()}_NU {len(model.inputs)}",
        f"#define {name.upper()}_NP {len(model.params)}",
        f"#define {name.upper()}_ABI_VERSION {ABI_VERSION}",
        "",
        "/* Hash of the generator inputs this source was produced from. */",
        f"const char *{name}_input_hash(void);",
        f"int {name}_abi_version(void);",
        "",
    ]
    for low in lowered:
        s = low.spec
        size = 1
        for k in s.shape:
            size *= k
        lines.append(f"/* {s.name}: {s.doc}.")
        for a in s.args:
            lines.append(f" *   {array_name(a)}[{len(a.symbols)}]: {a.doc}")
        lines.append(f" *   p[{len(model.params)}]: parameters, order above")
        lines.append(f" *   out[{size}]: {s.out_name} {list(s.shape) if s.shape else '(scalar)'}, {s.out_doc}")
        for k, c in enumerate(s.checks, 1):
            lines.append(f" *   returns {k} if: {c.message}")
        lines.append(f" *   {low.ops} operations after CSE. */")
        lines.append(_signature(name, low) + ";")
        lines.append(_batch_signature(name, low) + ";")
        lines.append("")
    lines += [f"#endif /* {guard} */", ""]
    return "\n".join(lines)


def _body(model: Model, low: Lowered, pr: CPrinter) -> list[str]:
    used = low.used_symbols()
    lines = []
    for a in low.spec.args:
        for i, s in enumerate(a.symbols):
            if s in used:
                lines.append(f"    const double {s.name} = {array_name(a)}[{i}];")
    for i, p in enumerate(model.params):
        if any(s.name == p.name for s in used):
            lines.append(f"    const double {p.name} = p[{i}];")
    for sym, e in low.assignments:
        lines.append(f"    const double {sym.name} = {pr(e)};")
    for k, c in enumerate(low.checks, 1):
        lines.append(f"    if (!({pr(c)} > 0.0)) return {k};")
    for i, e in enumerate(low.outputs):
        lines.append(f"    out[{i}] = {pr(e)};")
    finite = " && ".join(f"isfinite(out[{i}])" for i in range(len(low.outputs)))
    lines.append(f"    return ({finite}) ? 0 : -1;")
    return lines


def emit_source(model: Model, lowered: list[Lowered], banner: str, input_hash: str) -> str:
    name = model.name
    pr = CPrinter()
    lines = [
        banner.replace("#", "//"),
        "#include <math.h>",
        f'#include "{name}.h"',
        "",
        f'const char *{name}_input_hash(void) {{ return "{input_hash}"; }}',
        f"int {name}_abi_version(void) {{ return {ABI_VERSION}; }}",
        "",
    ]
    for low in lowered:
        s = low.spec
        impl_args = [f"const double *restrict {array_name(a)}" for a in s.args]
        impl_args += ["const double *restrict p", "double *restrict out"]
        lines.append(f"/* {s.name}: {s.doc} */")
        lines.append(f"static int {s.name}_impl({', '.join(impl_args)})")
        lines.append("{")
        lines += _body(model, low, pr)
        lines.append("}")
        lines.append("")
        call = ", ".join([array_name(a) for a in s.args] + ["p", "out"])
        lines.append(_signature(name, low))
        lines.append(f"{{\n    return {s.name}_impl({call});\n}}")
        lines.append("")
        size = len(low.outputs)
        rows = ", ".join([f"{array_name(a)} + {len(a.symbols)} * i" for a in s.args] + ["p", f"out + {size} * i"])
        lines.append(_batch_signature(name, low))
        lines.append("{")
        lines.append("    int failed = 0;")
        lines.append("    for (long i = 0; i < n; ++i) {")
        lines.append(f"        const int s = {s.name}_impl({rows});")
        lines.append("        status[i] = s;")
        lines.append("        failed += (s != 0);")
        lines.append("    }")
        lines.append("    return failed;")
        lines.append("}")
        lines.append("")
    return "\n".join(lines)
