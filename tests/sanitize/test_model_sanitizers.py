"""Every generated model's C under AddressSanitizer and UndefinedBehaviorSanitizer (issue 12): a driver,
written here from the module's metadata, calls every entry point (single, batch, rollout) with nominal and
adversarial inputs: NaN, inf, +-1e300, zero and negative steps, huge substep counts, bad parameters, n = 0.
It must run clean, and every status must be a documented one: -2 wherever an input or parameter is not
finite, -3 for a parameter outside its range, else 0, -1 or a listed validity check."""

from __future__ import annotations

import importlib
import subprocess
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from generated._support import LANE_FLAGS, example_arguments, find_compiler, link_libraries, model_flags

from conftest import MODELS, ROOT

SANITIZE = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer", "-g", "-O0"]
SPECIAL = {"nan": "NAN", "inf": "INFINITY", "-inf": "-INFINITY", "huge": "1e300", "-huge": "-1e300", "zero": "0.0"}


@lru_cache(maxsize=None)
def sanitizers_available(tmp: str) -> str | None:
    """None if the compiler builds and runs a sanitized program, else why not."""
    src = Path(tmp) / "probe.c"
    src.write_text("int main(void) { return 0; }\n")
    cc = find_compiler()
    proc = subprocess.run([cc, *SANITIZE, str(src), "-o", str(Path(tmp) / "probe")], capture_output=True, text=True)
    if proc.returncode != 0:
        return f"{cc} cannot build with -fsanitize=address,undefined: {proc.stderr.strip()[:200]}"
    run = subprocess.run([str(Path(tmp) / "probe")], capture_output=True, text=True)
    return None if run.returncode == 0 else f"sanitized programs do not run here: {run.stderr.strip()[:200]}"


def _array(name: str, values) -> str:
    vals = ", ".join(repr(float(v)) for v in values) or "0.0"
    return f"double {name}[{max(len(values), 1)}] = {{{vals}}};"


def driver(mod) -> str:
    """C source calling every entry point of the model; exits 1 on an undocumented status."""
    m = mod.MODEL
    pnom = [mod.PARAMS[n] for n in mod.PARAMS]
    lines = ["#include <math.h>", "#include <stdio.h>", "#include <string.h>", f'#include "{m}.h"', "",
             "static int bad = 0;",
             "static void expect(const char *what, int st, int lo, int hi, int exact)",
             "{",
             "    if (exact != 99 ? st != exact : (st < lo || st > hi)) {",
             '        fprintf(stderr, "%s: status %d, expected %d or in [%d, %d]\\n", what, st, exact, lo, hi);',
             "        bad = 1;",
             "    }",
             "}", "",
             "int main(void)", "{", "    " + _array("pnom", pnom), f"    double p[{len(pnom)}];"]
    bounded = [i for i, n in enumerate(mod.PARAMS) if mod.PARAM_BOUNDS.get(n) in (">", ">=")]  # -1 is out of range
    for name, sig in mod.FUNCTIONS.items():
        k = len(sig.checks)
        nominal = dict(zip([a for a, _ in sig.args if a not in ("tau_ext", "guess")], example_arguments(mod, name)))
        x = np.array(mod.NOMINAL_STATE)
        init = [nominal.get(a, x[mod.LINKS:len(x) // 2] if a == "guess" else np.zeros(size)) for a, size in sig.args]
        args = [f"a{i}" for i in range(len(sig.args))]
        call = f"{m}_{name}({', '.join(args)}, p, out)"
        lines += [f"    {{  /* {name} */", f"        double out[{sig.size}];", "        int st;"]
        lines += [f"        {_array(f'n{i}', v)}" for i, v in enumerate(init)]
        lines += [f"        double a{i}[{len(v)}];" for i, v in enumerate(init)]
        reset = " ".join(f"memcpy(a{i}, n{i}, sizeof a{i});" for i in range(len(init))) + " memcpy(p, pnom, sizeof p);"
        lines += [f"        {reset}", f"        st = {call};", f'        expect("{name} nominal", st, -1, {k}, 99);']
        for i, (argname, size) in enumerate(sig.args):
            for label, value in SPECIAL.items():
                exact = -2 if label in ("nan", "inf", "-inf") else 99
                lines += [f"        {reset} for (int j = 0; j < {size}; ++j) a{i}[j] = {value};",
                          f"        st = {call};", f'        expect("{name} {argname}={label}", st, -1, {k}, {exact});']
        lines += [f"        {reset} p[0] = NAN;", f"        st = {call};",
                  f'        expect("{name} p nan", st, 0, 0, -2);']
        if bounded:
            lines += [f"        {reset} p[{bounded[0]}] = -1.0;", f"        st = {call};",
                      f'        expect("{name} p out of range", st, 0, 0, -3);']
        # batch: n = 0 (nothing touched), and 3 rows with a NaN in the middle row
        rows = [f"b{i}" for i in range(len(sig.args))]
        lines += [f"        double {r}[{3 * len(v)}];" for r, v in zip(rows, init)]
        lines += [f"        double bout[{3 * sig.size}]; int bst[3] = {{7, 7, 7}};"]
        for r, v in zip(rows, init):
            lines.append(f"        for (int i = 0; i < 3; ++i) for (int j = 0; j < {len(v)}; ++j) "
                         f"{r}[i * {len(v)} + j] = n{rows.index(r)}[j];")
        bcall = f"{m}_{name}_batch({{n}}, {', '.join(rows)}, pnom, bout, bst)"
        lines += [f"        expect(\"{name} batch n=0\", {bcall.format(n=0)}, 0, 0, 0);",
                  f'        expect("{name} batch n=0 untouched", bst[0], 0, 0, 7);',
                  f"        b0[{len(init[0])}] = NAN;",
                  f"        {bcall.format(n=3)};",
                  f'        expect("{name} batch row 1", bst[1], 0, 0, -2);',
                  f'        expect("{name} batch row 0", bst[0], -1, {k}, 99);', "    }"]
    if mod.REFERENCE:
        nx, nu, nr, ng = len(mod.STATE), len(mod.INPUT), len(mod.REFERENCE), len(mod.GAINS)
        kr = len(mod.FUNCTIONS["rk4"].checks) + len(mod.FUNCTIONS["fbl_tracking"].checks)
        lines += ["    {  /* rollout */", "        " + _array("x0", mod.NOMINAL_STATE),
                  f"        double ref[3 * {nr}]; for (int i = 0; i < 3 * {nr}; ++i) ref[i] = 0.0;",
                  "        " + _array("gains", [1.0] * ng), "        double step[2] = {1e-3, 2.0};",
                  f"        double umax[{nu}]; for (int i = 0; i < {nu}; ++i) umax[i] = 0.0;",
                  f"        double X[4 * {nx}], U[3 * {nu}]; int sat[3], st = 7; long fail[2];"]
        roll = f"{m}_rollout({{n}}, x0, ref, gains, step, umax, pnom, pnom, X, U, sat, fail)"
        rolls = f"{m}_rollouts(1, {{n}}, x0, ref, gains, step, umax, pnom, pnom, X, U, sat, fail, &st)"
        summ = f"{m}_rollouts_summary(1, {{n}}, {{e}}, x0, ref, gains, step, umax, pnom, pnom, Q, Y, D, I, &st)"
        lines += [f'        expect("rollout nominal", {roll.format(n=3)}, -1, {kr}, 99);',
                  f'        expect("rollout n=0", {roll.format(n=0)}, 0, 0, 0);',
                  f'        expect("rollouts one row", (int){rolls.format(n=3)}, 0, 1, 99);',
                  '        expect("rollouts row status", st, -1, ' + str(kr) + ', 99);',
                  f"        double Q[4 * {mod.LINKS}], Y[4 * {len(mod.OUTPUT)}], "
                  f"D[{1 + nx + nu + len(getattr(mod, 'RANGE', ()))}]; long I[6];",
                  f'        expect("rollouts_summary one row", (int){summ.format(n=3, e=1)}, 0, 1, 99);',
                  '        expect("rollouts_summary row status", st, -1, ' + str(kr) + ', 99);',
                  f'        expect("rollouts_summary every 2", (int){summ.format(n=3, e=2)}, 0, 1, 99);',
                  f'        expect("rollouts_summary every 0", (int){summ.format(n=3, e=0)}, 0, 1, 99);',
                  f'        expect("rollouts_summary n=0", (int){summ.format(n=0, e=1)}, 0, 0, 0);',
                  # 11 rows (the lanes refilled, a last group with free lanes), row 4 not finite: -2 alone
                  f"        double x11[11 * {nx}], g11[11 * {ng}], p11[11 * {len(mod.PARAMS)}], "
                  f"Q11[11 * 4 * {mod.LINKS}], Y11[11 * 4 * {len(mod.OUTPUT)}], "
                  f"D11[11 * {1 + nx + nu + len(getattr(mod, 'RANGE', ()))}]; long I11[11 * 6]; int st11[11];",
                  f"        for (int i = 0; i < 11; ++i) {{ memcpy(x11 + {nx} * i, x0, sizeof x0); "
                  f"memcpy(g11 + {ng} * i, gains, sizeof gains); memcpy(p11 + {len(mod.PARAMS)} * i, pnom, "
                  "sizeof pnom); }",
                  f"        x11[4 * {nx}] = INFINITY;",
                  f"        expect(\"rollouts_summary 11 rows\", (int){m}_rollouts_summary(11, 3, 2, x11, ref, g11, "
                  "step, umax, p11, p11, Q11, Y11, D11, I11, st11), 1, 11, 99);",
                  '        expect("rollouts_summary 11 rows, row 4", st11[4], 0, 0, -2);',
                  "        step[0] = 0.0;", f'        expect("rollout zero step", {roll.format(n=3)}, -1, {kr}, 99);',
                  "        step[0] = 1e-3; step[1] = 1e9;",
                  f'        expect("rollout huge substeps", {roll.format(n=3)}, -1, {kr}, 99);',
                  "        step[1] = 2.0; ref[1] = NAN;",
                  f'        expect("rollout nan ref", {roll.format(n=3)}, 0, 0, -2);',
                  '        expect("rollout nan ref period", (int)fail[0], 0, 0, 0);',
                  f'        expect("rollouts_summary nan ref", (int){summ.format(n=3, e=1)}, 0, 0, 1);',
                  '        expect("rollouts_summary nan ref status", st, 0, 0, -2);',
                  "        ref[1] = 0.0; x0[0] = INFINITY;",
                  f'        expect("rollout inf x0", {roll.format(n=3)}, 0, 0, -2);',
                  f'        expect("rollouts_summary inf x0", (int){summ.format(n=3, e=1)}, 0, 0, 1);',
                  '        expect("rollouts_summary inf x0 status", st, 0, 0, -2);', "    }"]
    lines += ["    return bad;", "}", ""]
    return "\n".join(lines)


@pytest.mark.parametrize("model", MODELS)
def test_every_entry_point_runs_clean_under_sanitizers(model, tmp_path_factory):
    tmp = tmp_path_factory.getbasetemp()
    why = sanitizers_available(str(tmp))
    if why:
        pytest.skip(why)
    mod = importlib.import_module(f"generated.{model}")
    src_dir = ROOT / "generated" / model
    work = tmp_path_factory.mktemp(model)
    (work / "driver.c").write_text(driver(mod))
    exe = work / "driver"
    lanes = tuple(f for f in model_flags() if f in LANE_FLAGS)  # the SIMD batches too, where the runtime builds them
    build = subprocess.run([find_compiler(), "-std=c99", *SANITIZE, *lanes, "-I", str(src_dir),
                            str(src_dir / f"{model}.c"), str(work / "driver.c"), "-o", str(exe),
                            *link_libraries(lanes)], capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    run = subprocess.run([str(exe)], capture_output=True, text=True, timeout=120,
                         env={"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0", "UBSAN_OPTIONS": "print_stacktrace=1"})
    assert run.returncode == 0 and not run.stderr, run.stderr[-4000:]
