"""A C or C++ program of a user's, built with the system's cc and g++ against generated/<model>/<model>.{c,h}:
the header links from C++ (extern "C"), compiles warning-free as C++17 under -Wall -Wextra -pedantic, and its
tables (nominal parameters and state, names) let the program call fbl and dynamics with nothing from Python.
The numbers it prints equal the Python binding's to 1e-14; its tables equal PARAMS and NOMINAL_STATE exactly."""

from __future__ import annotations

import os
import shutil
import subprocess
from importlib import import_module

import numpy as np
import pytest

from conftest import ROOT

CASES = ("vsa2", "arm2_elastic")  # a one-dof VSA and an arm (per-joint tau_ext)
CFLAGS = ("-O2", "-std=c99", "-fno-math-errno")  # as the Python binding builds the library (_support.CFLAGS)
WARN = ("-Wall", "-Wextra", "-pedantic", "-Werror")


def _tool(env: str, *names: str) -> str:
    found = os.environ.get(env) or next((shutil.which(n) for n in names if shutil.which(n)), None)
    if not found:
        pytest.fail(f"no {'/'.join(names)}: this test needs the system's C and C++ compilers (or ${env})")
    return found


def _run(cmd, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=300, **kw)


def _inputs(mod) -> dict[str, list[float]]:
    """Fixed arguments near the nominal state (exact decimal literals, the same doubles in C and Python)."""
    sig_dyn, sig_fbl = mod.FUNCTIONS["dynamics"], mod.FUNCTIONS["fbl"]
    n_u, n_ext = sig_dyn.args[1][1], sig_dyn.args[2][1]
    x = [round(v + 0.01 * (i + 1) * (-1) ** i, 12) for i, v in enumerate(mod.NOMINAL_STATE)]
    return {"x": x, "u": [0.1 * (i + 1) for i in range(n_u)], "ext": [0.01 * (j + 1) for j in range(n_ext)],
            "v": [0.3 - 0.1 * i for i in range(sig_fbl.args[1][1])]}


def _literal(values) -> str:
    return "{" + ", ".join(repr(float(v)) for v in values) + "}"


def program(name: str, cxx: bool) -> str:
    """main(): prints the header's tables, then fbl and dynamics at fixed arguments with the nominal params."""
    mod = import_module(f"generated.{name}")
    a, N = _inputs(mod), name.upper()
    n_x, n_v = len(mod.STATE), mod.FUNCTIONS["fbl"].shape[0]
    pr = "std::printf" if cxx else "printf"
    head = "#include <cstdio>\n#include <vector>\n" if cxx else "#include <stdio.h>\n"
    out = (f"    std::vector<double> dx({N}_NX), u_fbl({n_v});\n" if cxx else
           f"    double dx[{N}_NX], u_fbl[{n_v}];\n")
    ptr = ".data()" if cxx else ""
    return f"""{head}#include "{name}.h"

static void row(const char *what, int status, int n, const double *v)
{{
    {pr}("%s %d", what, status);
    for (int i = 0; i < n; ++i) {pr}(" %.17g", v[i]);
    {pr}("\\n");
}}

int main(void)
{{
    const double x[{n_x}] = {_literal(a["x"])};
    const double u[{len(a["u"])}] = {_literal(a["u"])};
    const double ext[{len(a["ext"])}] = {_literal(a["ext"])};
    const double v[{len(a["v"])}] = {_literal(a["v"])};
{out}    for (int i = 0; i < {N}_NP; ++i) {pr}("param %s %.17g\\n", {name}_param_names[i], {name}_nominal_params[i]);
    for (int i = 0; i < {N}_NX; ++i) {pr}("state %s %.17g\\n", {name}_state_names[i], {name}_nominal_state[i]);
    for (int i = 0; i < {N}_NU; ++i) {pr}("input %s\\n", {name}_input_names[i]);
    int st = {name}_fbl(x, v, {name}_nominal_params, u_fbl{ptr});
    row("fbl", st, {n_v}, u_fbl{ptr});
    st = {name}_dynamics(x, u, ext, {name}_nominal_params, dx{ptr});
    row("dynamics", st, {N}_NX, dx{ptr});
    return 0;
}}
"""


def _parse(stdout: str) -> dict:
    out = {"param": {}, "state": {}, "input": []}
    for line in stdout.splitlines():
        key, *rest = line.split()
        if key in ("param", "state"):
            out[key][rest[0]] = float(rest[1])
        elif key == "input":
            out["input"].append(rest[0])
        else:
            out[key] = (int(rest[0]), np.array([float(v) for v in rest[1:]]))
    return out


@pytest.fixture(scope="module")
def objects(tmp_path_factory):
    """Each model's C source compiled once by cc, as a caller's build would: name -> object file."""
    cc, folder = _tool("CC", "cc", "gcc"), tmp_path_factory.mktemp("objects")
    out = {}
    for name in CASES:
        src = ROOT / "generated" / name
        out[name] = folder / f"{name}.o"
        build = _run([cc, *CFLAGS, *WARN, "-c", src / f"{name}.c", "-o", out[name]])
        assert build.returncode == 0, build.stderr
    return out


def _build_and_run(name, cxx, objects, folder):
    src = ROOT / "generated" / name
    main = folder / f"main_{name}.{'cpp' if cxx else 'c'}"
    main.write_text(program(name, cxx))
    compiler = [_tool("CXX", "g++", "c++"), "-O2", "-std=c++17"] if cxx else [_tool("CC", "cc", "gcc"), *CFLAGS]
    exe = folder / f"main_{name}_{'cxx' if cxx else 'c'}"
    build = _run([*compiler, *WARN, "-I", src, main, objects[name], "-lm", "-o", exe])
    assert build.returncode == 0, build.stderr
    proc = _run([exe])
    assert proc.returncode == 0, proc.stderr
    return _parse(proc.stdout)


@pytest.mark.parametrize("cxx", [True, False], ids=["c++", "c"])
@pytest.mark.parametrize("name", CASES)
def test_a_c_and_a_cxx_caller_need_nothing_from_python(name, cxx, objects, tmp_path):
    got = _build_and_run(name, cxx, objects, tmp_path)
    mod = import_module(f"generated.{name}")
    assert got["param"] == mod.PARAMS and list(got["param"]) == list(mod.PARAMS)  # values and order, exactly
    assert list(got["state"]) == list(mod.STATE) and tuple(got["state"].values()) == tuple(mod.NOMINAL_STATE)
    assert got["input"] == list(mod.INPUT)
    f, a = mod.load("c"), _inputs(mod)
    ext = a["ext"] if mod.FUNCTIONS["dynamics"].args[2][1] > 1 else a["ext"][0]
    for fname, expected in (("fbl", f.fbl(a["x"], a["v"])), ("dynamics", f.dynamics(a["x"], a["u"], tau_ext=ext))):
        status, values = got[fname]
        assert status == 0, (name, fname, status)
        assert np.all(np.isfinite(values)) and np.abs(values).max() > 0, (name, fname, values)
        np.testing.assert_allclose(values, expected, rtol=1e-14, atol=1e-14 * np.abs(expected).max(),
                                   err_msg=f"{name}.{fname}")


@pytest.mark.parametrize("name", CASES)
def test_the_header_is_clean_cxx17(name, tmp_path):
    """Included alone in a C++17 translation unit under -Wall -Wextra -pedantic: no warning at all."""
    tu = tmp_path / "tu.cpp"
    tu.write_text(f'#include "{name}.h"\nint main() {{ return {name.upper()}_NP > 0 ? 0 : 1; }}\n')
    proc = _run([_tool("CXX", "g++", "c++"), "-std=c++17", "-Wall", "-Wextra", "-pedantic", "-fsyntax-only",
                 "-I", ROOT / "generated" / name, tu])
    assert proc.returncode == 0 and not proc.stderr, proc.stderr


def test_without_the_guard_a_cxx_caller_does_not_link(objects, tmp_path):
    """The negative control: the same header with its extern "C" lines removed mangles the names, and the
    C++ program no longer links against the C object (what every C++ caller met before the guard)."""
    header = (ROOT / "generated" / "vsa2" / "vsa2.h").read_text()
    stripped = [ln for ln in header.splitlines(True) if 'extern "C"' not in ln and ln.strip() != "}"]
    assert len(stripped) < len(header.splitlines(True)), "the header has no extern \"C\" guard to remove"
    (tmp_path / "vsa2.h").write_text("".join(stripped))
    main = tmp_path / "main.cpp"
    main.write_text(program("vsa2", True))
    proc = _run([_tool("CXX", "g++", "c++"), "-std=c++17", "-I", tmp_path, main, objects["vsa2"], "-lm",
                 "-o", tmp_path / "main"])
    assert proc.returncode != 0 and "undefined reference" in proc.stderr and "vsa2_fbl" in proc.stderr, proc.stderr
