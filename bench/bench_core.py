"""Side-by-side benchmark of the code generator and the generated vsa2 controller.

Measures, in one run (`make bench`), and writes a markdown table to bench/results.md:
  1. `codegen.py generate --force` of all built-in models into a fresh package (and a no-change rerun),
  2. vsa2 `fbl` per call from Python: C backend vs casadi wrapper vs raw casadi.Function vs sympy.lambdify,
  3. batched fbl throughput on one core: C `batch` vs casadi `Function.map` vs lambdify over numpy arrays,
  4. C per-call latency of every function of every generated model.
Medians throughout; ratios are relative to the C backend. No asserts: each goal is reported as met or not.
"""

from __future__ import annotations

import datetime
import importlib
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi
import numpy as np
import sympy

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import generated  # noqa: E402
from report import emit, goal, lines  # noqa: E402
from generated import vsa2  # noqa: E402

GOAL_GEN_S, GOAL_NOCHANGE_S, GOAL_CALL_US, GOAL_BATCH = 30.0, 2.0, 1.5, 3e6


def per_call_us(fn, arglist, kw=None, target=0.1, repeats=15) -> float:
    """Median per-call time in us of fn(*args) cycling through arglist; N calls per repeat, ~target s each."""
    def loop(k):
        t0 = time.perf_counter()
        if kw:
            for _ in range(k):
                for a in arglist:
                    fn(*a, **kw)
        else:
            for _ in range(k):
                for a in arglist:
                    fn(*a)
        return time.perf_counter() - t0

    if (t := loop(1)) > target:  # slow callables (lambdify): fewer distinct inputs per repeat
        arglist = arglist[:max(1, int(len(arglist) * target / t))]
    k = 1
    while (t := loop(k)) < 0.02:
        k *= 2
    k = max(1, round(k * target / t))
    return statistics.median(loop(k) for _ in range(repeats)) / (k * len(arglist)) * 1e6


def median_s(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def slower(t: float, ref: float) -> str:
    return "1x (reference)" if t == ref else f"{t / ref:.1f}x slower" if t >= ref else f"{ref / t:.1f}x faster"


def main() -> None:
    # ------------------------------------------------------------------------------------------- header
    emit("# bench_core results")
    emit()
    emit(f"- date: {datetime.datetime.now().isoformat(timespec='seconds')}")
    emit(f"- machine: processor={platform.processor() or platform.machine()!r}, cpu_count={os.cpu_count()}, "
         f"{platform.system()} {platform.release()}")
    emit(f"- python {platform.python_version()}, numpy {np.__version__}, casadi {casadi.__version__}, "
         f"sympy {sympy.__version__}; OPENBLAS_CORETYPE={os.environ.get('OPENBLAS_CORETYPE', '(unset)')}")
    emit()

    # ------------------------------------------------------------------------------- 1. code generation
    gen_cmd = [sys.executable, "codegen.py", "generate"]
    with tempfile.TemporaryDirectory() as tmp:
        out = str(Path(tmp) / "genpkg")

        def run(*extra):
            r = subprocess.run([*gen_cmd, *extra, "--out", out], cwd=ROOT, capture_output=True, text=True)
            if r.returncode:
                raise SystemExit(f"codegen.py failed ({r.returncode}):\n{r.stdout}\n{r.stderr}")

        gen_s = median_s(lambda: run("--force"), 3)
        nochange_s = median_s(run, 3)
    emit("## 1. Code generation (all built-in models, subprocess wall clock, median of 3)")
    emit()
    emit("| run | median [s] | goal |")
    emit("|---|---:|---|")
    emit(f"| `generate --force --out <tmp>` (from scratch) | {gen_s:.2f} | <= {GOAL_GEN_S:g} s |")
    emit(f"| `generate --out <tmp>` (no change) | {nochange_s:.2f} | <= {GOAL_NOCHANGE_S:g} s |")
    emit()
    goals = [goal("generation", gen_s <= GOAL_GEN_S, f"{gen_s:.2f} s vs {GOAL_GEN_S:g} s"),
             goal("no-change generate", nochange_s <= GOAL_NOCHANGE_S, f"{nochange_s:.2f} s vs {GOAL_NOCHANGE_S:g} s")]
    emit()

    # --------------------------------------------------------------------------- 2. vsa2 fbl per call
    from symbolic import catalog  # noqa: E402
    from symbolic.derive.functions import model_functions  # noqa: E402

    fc, fk = vsa2.load("c"), vsa2.load("casadi")
    import generated.vsa2.casadi_functions as cf  # noqa: E402

    F = cf.build()["fbl"]
    p = np.array(list(vsa2.PARAMS.values()))
    model = catalog.get("vsa2")
    spec = [s for s in model_functions(model) if s.name == "fbl"][0]
    x_syms, v_syms = spec.args[0].symbols, spec.args[1].symbols
    p_syms = model.param_symbols
    assert [s.name for s in p_syms] == list(vsa2.PARAMS), "param order differs from PARAMS"
    lam = sympy.lambdify([*x_syms, *v_syms, *p_syms], list(spec.out), modules="numpy", cse=True)
    pf = [float(a) for a in p]

    rng = np.random.default_rng(1)
    x0, v0 = np.array(vsa2.NOMINAL_STATE, dtype=float), rng.uniform(-0.1, 0.1, 2)
    XS = list(np.ascontiguousarray(vsa2.sample_states(1000, seed=1)))
    VS = list(np.ascontiguousarray(rng.uniform(-0.1, 0.1, (1000, 2))))

    # values agree at the sampled states (rows where a check fails in C are left out of everything below)
    keep, diffs = [], {"casadi wrapper": 0.0, "casadi.Function": 0.0, "lambdify": 0.0}
    for x, v in zip(XS, VS):
        try:
            uc = fc.fbl(x, v)
        except vsa2.EvaluationError:
            continue
        keep.append((x, v))
        others = {"casadi wrapper": fk.fbl(x, v), "casadi.Function": np.asarray(F(x, v, p)[0]).ravel(),
                  "lambdify": np.array(lam(*map(float, x), *map(float, v), *pf), dtype=float)}
        for name, u in others.items():
            diffs[name] = max(diffs[name], float(np.max(np.abs(u - uc))))

    cases = {  # name -> (callable, nominal args, sampled args)
        f"C `f.fbl` (backend {fc.backend!r})": (fc.fbl, [(x0, v0)], keep),
        "casadi wrapper `load('casadi').fbl`": (fk.fbl, [(x0, v0)], keep),
        "raw `casadi.Function` F(x, v, p)": (F, [(x0, v0, p)], [(x, v, p) for x, v in keep]),
        "`sympy.lambdify` (numpy, cse), floats": (
            lam, [(*map(float, x0), *map(float, v0), *pf)],
            [(*map(float, x), *map(float, v), *pf) for x, v in keep]),
    }
    res = {name: (per_call_us(fn, nom * 1000), per_call_us(fn, smp)) for name, (fn, nom, smp) in cases.items()}
    c_nom, c_smp = next(iter(res.values()))
    emit(f"## 2. vsa2 `fbl` per call from Python (median of 15 repeats, ~0.1 s each; {len(keep)} of 1000 "
         "sampled states)")
    emit()
    emit("| implementation | nominal x [us] | sampled x [us] | vs C (sampled) | max abs diff vs C |")
    emit("|---|---:|---:|---|---:|")
    for i, (name, (t_nom, t_smp)) in enumerate(res.items()):
        d = "-" if i == 0 else f"{list(diffs.values())[i - 1]:.2e}"
        emit(f"| {name} | {t_nom:.3f} | {t_smp:.3f} | {slower(t_smp, c_smp)} | {d} |")
    emit()
    c_worst = max(c_nom, c_smp)
    over = (f", {c_worst - GOAL_CALL_US:.3f} us ({c_worst / GOAL_CALL_US - 1:.0%}) over"
            if c_worst > GOAL_CALL_US else "")
    goals.append(goal("C fbl per call", c_worst <= GOAL_CALL_US,
                      f"nominal {c_nom:.3f} us, sampled {c_smp:.3f} us vs {GOAL_CALL_US} us{over}"))
    noop_us = per_call_us(lambda x, v: None, keep)
    emit(f"- harness overhead (loop + call of a no-op Python function of (x, v)): {noop_us:.3f} us per call, "
         "included in every figure above")
    emit("- max abs difference vs C at the sampled states: "
         + ", ".join(f"{k} {v:.2e}" for k, v in diffs.items()))
    emit()

    # ------------------------------------------------------------------------------ 3. batched fbl
    N = 200_000
    X = vsa2.sample_states(N)
    V = np.random.default_rng(2).uniform(-0.1, 0.1, (N, 2))
    batch = {
        "C `f.batch('fbl', X, V)`": (lambda: fc.batch("fbl", X, V), 7),
        "casadi `load('casadi').batch` (Function.map)": (lambda: fk.batch("fbl", X, V), 5),
        "`sympy.lambdify` over numpy columns": (
            lambda: lam(*(X[:, i] for i in range(6)), V[:, 0], V[:, 1], *pf), 5),
    }
    uc = fc.batch("fbl", X, V)
    bdiff = [float(np.max(np.abs(np.asarray(fk.batch("fbl", X, V)) - uc))),
             float(np.max(np.abs(np.column_stack(batch["`sympy.lambdify` over numpy columns"][0]()) - uc)))]
    rates = {name: N / median_s(fn, reps) for name, (fn, reps) in batch.items()}
    c_rate = next(iter(rates.values()))
    emit(f"## 3. Batched vsa2 `fbl`, N = {N:,} sampled states, one core (median of 7 C / 5 other repeats)")
    emit()
    emit("| implementation | states/s | time per state [us] | vs C | max abs diff vs C |")
    emit("|---|---:|---:|---|---:|")
    for i, (name, r) in enumerate(rates.items()):
        d = "-" if i == 0 else f"{bdiff[i - 1]:.2e}"
        emit(f"| {name} | {r / 1e6:.2f} M | {1e6 / r:.3f} | {slower(1 / r, 1 / c_rate)} | {d} |")
    emit()
    goals.append(goal("C batch throughput", c_rate >= GOAL_BATCH,
                      f"{c_rate / 1e6:.2f} M states/s vs {GOAL_BATCH / 1e6:g} M"))
    emit()

    # ------------------------------------------------------------ 4. C latency of every function
    emit("## 4. C per-call latency of every function (nominal state, `_support.example_arguments`; median of 7 x "
         "~0.05 s)")
    emit()
    emit("| model | function | ops | us per call |")
    emit("|---|---|---:|---:|")
    for mname in generated.MODELS:
        mod = importlib.import_module(f"generated.{mname}")
        f = mod.load("c")
        for fname, sig in mod.FUNCTIONS.items():
            args = tuple(mod._support.example_arguments(mod, fname))
            kw = {"tau_ext": 0.0} if any(a == "tau_ext" for a, _ in sig.args) else None
            try:
                cell = f"{per_call_us(getattr(f, fname), [args] * 100, kw, target=0.05, repeats=7):.3f}"
            except Exception as exc:  # noqa: BLE001 - reported, not fatal
                cell = f"error: {type(exc).__name__}"
            emit(f"| {mname} | {fname} | {mod.OP_COUNTS.get(fname, '-')} | {cell} |")
    emit()

    emit("## Goals")
    emit()
    lines.extend(goals)
    print("\n".join(goals))
    (ROOT / "bench" / "results.md").write_text("\n".join(lines) + "\n")
    print(f"\nwrote {ROOT / 'bench' / 'results.md'}")


if __name__ == "__main__":
    main()
