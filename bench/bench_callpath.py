"""The fast call path (generated/_callpath.c) against the ctypes fallback, raw C, numba and Pinocchio.

Measures, in one run (`make bench`, or `python bench/bench_callpath.py`), and writes bench/results_callpath.md:
  1. vsa2 `fbl` per call from Python at the nominal state and at 1000 sampled states: the extension kernel,
     the ctypes fallback (same process: the extension switched off before loading a second ModelFunctions),
     raw C (a small C harness calling vsa2_fbl in a loop), and the same expressions (sympy, cse) in numba.njit,
  2. arm2_elastic `mass_matrix` and `dynamics` per call vs Pinocchio's `crba` and `aba` on the same states,
     after checking that both give the same M(q) and link accelerations,
  3. batched `fbl` over 200,000 sampled states on 1 and 2 threads, and (3b) its SIMD lanes against the loop of
     single calls (the same source built without them),
  4. raw C per call of vsa2_fbl beside the figure recorded before the fast path.
Medians throughout. No asserts: each goal is reported as met or NOT met; numba or Pinocchio missing (the
`bench` extra: pip install -e ".[bench]") makes its rows "unavailable", not a failure.
"""

from __future__ import annotations

import datetime
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import sympy

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import generated._support as support  # noqa: E402
from bench_core import median_s, slower  # noqa: E402
from generated import arm2_elastic, vsa2  # noqa: E402
from report import emit, goal, lines  # noqa: E402

GOAL_EXT_US, GOAL_THREADS, GOAL_RAW = 0.30, 1.7, 1.1
# Before the fast path (bench/results.md section 2, 2026-12-14): f.fbl through ctypes, nominal / sampled.
OLD_CTYPES_US = (1.163, 1.250)
OLD_RAW_NS = 94.0  # raw C per call of vsa2_fbl before the fast path, as recorded by the lead
OLD_NOOP_US = 0.038  # the no-op harness overhead in bench/results.md section 2: a gauge of contention
N_STATES, N_BATCH = 1000, 200_000

HARNESS = r"""
#define _POSIX_C_SOURCE 199309L /* clock_gettime under -std=c99 */
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "vsa2.h"

/* harness FILE REPEATS: FILE holds doubles n, np, p[np], then n rows x[6] v[2] (row 0: the nominal state).
 * Prints "nominal_ns sampled_ns sampled_cpu_ns failed": median ns per call of vsa2_fbl over REPEATS repeats of
 * ~0.1 s, cycling over row 0 alone and over rows 1..n-1, and the median thread CPU time over rows 1..n-1. */
static volatile double sink;

static double now(clockid_t clock)
{
    struct timespec t;
    clock_gettime(clock, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static double pass(long k, long lo, long hi, const double *rows, const double *p, long *failed, double *cpu)
{
    double out[2], acc = 0.0, c0 = now(CLOCK_THREAD_CPUTIME_ID), t0 = now(CLOCK_MONOTONIC);
    for (long r = 0; r < k; r++)
        for (long i = lo; i < hi; i++) {
            *failed += vsa2_fbl(rows + 8 * i, rows + 8 * i + 6, p, out) != 0;
            acc += out[0];
        }
    sink = acc;
    double t = now(CLOCK_MONOTONIC) - t0;
    *cpu = now(CLOCK_THREAD_CPUTIME_ID) - c0;
    return t;
}

static double median_ns(long lo, long hi, const double *rows, const double *p, int repeats, long *failed,
                        double *cpu_ns)
{
    long k = 1, dummy = 0;
    double t, ts[64], cs[64];
    while ((t = pass(k, lo, hi, rows, p, &dummy, cs)) < 0.02) k *= 2;
    k = (long)(k * 0.1 / t) + 1;
    for (int r = 0; r < repeats; r++) ts[r] = pass(k, lo, hi, rows, p, failed, &cs[r]);
    qsort(ts, repeats, sizeof(double), cmp);
    qsort(cs, repeats, sizeof(double), cmp);
    *cpu_ns = cs[repeats / 2] / ((double)k * (hi - lo)) * 1e9;
    return ts[repeats / 2] / ((double)k * (hi - lo)) * 1e9;
}

int main(int argc, char **argv)
{
    FILE *f = fopen(argv[1], "rb");
    int repeats = atoi(argv[2]);
    double hdr[2];
    if (!f || fread(hdr, sizeof(double), 2, f) != 2 || repeats < 1 || repeats > 64) return 2;
    long n = (long)hdr[0], np_ = (long)hdr[1];
    double *p = malloc(sizeof(double) * np_), *rows = malloc(sizeof(double) * 8 * n);
    if (fread(p, sizeof(double), np_, f) != (size_t)np_ || fread(rows, sizeof(double), 8 * n, f) != (size_t)(8 * n))
        return 2;
    long failed = 0;
    double nominal_cpu, sampled_cpu;
    double nominal = median_ns(0, 1, rows, p, repeats, &failed, &nominal_cpu);
    double sampled = median_ns(1, n, rows, p, repeats, &failed, &sampled_cpu);
    printf("%.3f %.3f %.3f %ld\n", nominal, sampled, sampled_cpu, failed);
    return 0;
}
"""


def interleaved_us(cases: dict, target: float = 0.1, repeats: int = 15) -> dict[str, tuple[float, float]]:
    """{name: (wall, CPU) median us per call} of fn(*args, **kw) cycling through arglist, for cases {name: (fn,
    arglist[, kw])}. Each repeat (~target s) of every case runs in one round, so that all cases see the same
    load from other jobs, which keeps their ratios meaningful; the thread's CPU time leaves out the time the
    thread was not scheduled, so it is the steadier figure on a shared machine."""
    def make(fn, arglist, kw=None):
        def loop(k):
            t0, c0 = time.perf_counter(), time.thread_time()
            if kw:
                for _ in range(k):
                    for a in arglist:
                        fn(*a, **kw)
            else:  # as bench_core.per_call_us: no empty **kw in the loop
                for _ in range(k):
                    for a in arglist:
                        fn(*a)
            return time.perf_counter() - t0, time.thread_time() - c0
        return loop

    plan = {}
    for name, (fn, arglist, *kw) in cases.items():
        loop, k = make(fn, arglist, *kw), 1
        while (t := loop(k)[0]) < 0.02:
            k *= 2
        plan[name] = (loop, max(1, round(k * target / t)), len(arglist))
    times = {name: [] for name in cases}
    for _ in range(repeats):
        for name, (loop, k, m) in plan.items():
            times[name].append(np.array(loop(k)) / (k * m) * 1e6)
    return {name: tuple(float(statistics.median(r[i] for r in t)) for i in (0, 1)) for name, t in times.items()}


def raw_c_ns(x0, v0, keep, p, repeats=15) -> tuple[float, float, float]:
    """ns per call of vsa2_fbl in a C loop compiled with the library's flags, medians: (nominal, sampled,
    sampled CPU time)."""
    src = ROOT / "generated" / "vsa2"
    flags = [f for f in support.CFLAGS if f != "-shared"]
    with tempfile.TemporaryDirectory() as tmp:
        harness, exe, data = Path(tmp) / "harness.c", Path(tmp) / "harness", Path(tmp) / "states.bin"
        harness.write_text(HARNESS)
        rows = np.array([np.concatenate([x0, v0])] + [np.concatenate([x, v]) for x, v in keep])
        np.concatenate([[len(rows), len(p)], p, rows.ravel()]).astype(np.float64).tofile(data)
        cc = subprocess.run([support.find_compiler(), *flags, f"-I{src}", str(harness), str(src / "vsa2.c"), "-lm",
                             "-o", str(exe)], capture_output=True, text=True)
        if cc.returncode:
            raise RuntimeError(f"raw C harness did not compile:\n{cc.stderr}")
        out = subprocess.run([str(exe), str(data), str(repeats)], check=True, capture_output=True, text=True)
    *ns, failed = out.stdout.split()
    if int(failed):
        raise RuntimeError(f"raw C harness: {failed} vsa2_fbl calls failed at states the C path accepted")
    return tuple(float(v) for v in ns)


def ctypes_functions(module):
    """A fresh ModelFunctions of module calling C through ctypes: the extension is switched off while it is
    constructed (what COMPLIANT_NO_EXTENSION=1 or a missing build gives), then switched back on."""
    saved = list(support._EXTENSION)
    support._EXTENSION[:] = [None]
    try:
        f = module.load()
    finally:
        support._EXTENSION[:] = saved
    if any(fn.kernel is not None for fn in f._functions.values()):
        raise RuntimeError("ctypes_functions: a kernel was built although the extension was off")
    return f


def numba_fbl():
    """vsa2 fbl(x, v, p) -> (2,) array: the model's sympy fbl expressions (lambdify, cse, math) in numba.njit.
    Returns (function, note); function is None where numba is missing."""
    try:
        import numba
    except ImportError as exc:
        return None, f"unavailable ({exc}; pip install -e '.[bench]')"
    from symbolic import catalog
    from symbolic.derive.functions import model_functions

    model = catalog.get("vsa2")
    spec = next(s for s in model_functions(model) if s.name == "fbl")
    if spec.solves:
        return None, "unavailable (fbl has nested solves: not lambdified as one expression)"
    x_syms, v_syms, p_syms = spec.args[0].symbols, spec.args[1].symbols, model.param_symbols
    if [s.name for s in p_syms] != list(vsa2.PARAMS):
        raise RuntimeError("numba_fbl: parameter symbols are not in PARAMS order")
    inner = numba.njit(sympy.lambdify([*x_syms, *v_syms, *p_syms], tuple(spec.out), modules="math", cse=True))
    # the array interface of f.fbl: unpack x, v, p in numba, return a fresh array
    unpack = ", ".join([f"x[{i}]" for i in range(len(x_syms))] + [f"v[{i}]" for i in range(len(v_syms))]
                       + [f"p[{i}]" for i in range(len(p_syms))])
    src = (f"def fbl(x, v, p):\n    u = inner({unpack})\n    out = np.empty({len(spec.out)})\n"
           + "".join(f"    out[{k}] = u[{k}]\n" for k in range(len(spec.out))) + "    return out\n")
    env = {"inner": inner, "np": np}
    exec(src, env)  # noqa: S102 - source built above from fixed sizes
    return numba.njit(env["fbl"]), f"numba {numba.__version__}"


# ------------------------------------------------------------------------------------------------- Pinocchio


def pinocchio_arm(module, params: dict):
    """The planar 2-link arm of symbolic/models/arms.py as a Pinocchio model: revolute joints about z (normal
    to the plane), link i's COM d_i from its joint along -y at q = 0 (hanging down), the next joint l_i
    along -y, inertia I_i about the COM, gravity -g0 along y. Returns (pin, model, data) or (None, note)."""
    try:
        import pinocchio as pin
    except ImportError as exc:
        return None, f"unavailable ({exc}; pip install -e '.[bench]')", None
    model = pin.Model()
    parent, placement = 0, pin.SE3.Identity()
    for i in range(1, module.LINKS + 1):
        m, l_, d, inertia = (params[f"{k}_{i}"] for k in ("m", "l", "d", "I"))
        parent = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint_{i}")
        model.appendBodyToJoint(parent, pin.Inertia(m, np.array([0.0, -d, 0.0]), np.diag([inertia] * 3)),
                                pin.SE3.Identity())
        placement = pin.SE3(np.eye(3), np.array([0.0, -l_, 0.0]))
    model.gravity.linear = np.array([0.0, -params["g0"], 0.0])
    return pin, model, model.createData()


def unavailable(label: str, detail: str) -> str:
    """A goal that could not be measured here (an optional package missing): neither met nor NOT met."""
    text = f"- goal {label}: **unavailable** ({detail})"
    emit(text)
    return text


def arm_section(goals: list[str]) -> None:
    mod, n = arm2_elastic, arm2_elastic.LINKS
    f = mod.load()
    P = mod.PARAMS
    pin, model, data = pinocchio_arm(mod, P)
    emit("## 2. arm2_elastic vs Pinocchio, single calls from Python")
    emit()
    if pin is None:
        emit(f"- Pinocchio: {model}")
        emit()
        goals.append(unavailable("arm2_elastic vs Pinocchio", f"Pinocchio {model}"))
        emit()
        return
    D_q = np.array([P[f"D_q_{i}"] for i in range(1, n + 1)])
    u0, ext0 = np.zeros(n), np.zeros(n)

    def pin_tau(x):  # M ddq + C dq + g = tau with tau = -tau_e(q, theta) - D_q dq, tau_ext = 0 (3.5)
        return -f.flexibility_torque(x) - D_q * x[len(x) // 2: len(x) // 2 + n]

    def full(M):  # crba fills the upper triangle
        return np.triu(M) + np.triu(M, 1).T

    check = mod.sample_states(20, seed=3)
    dM = max(float(np.max(np.abs(f.mass_matrix(x) - full(pin.crba(model, data, x[:n]))))) for x in check)
    rel_a, abs_a = 0.0, 0.0
    for x in check:
        ours = f.dynamics(x, u0, tau_ext=ext0)[len(x) // 2: len(x) // 2 + n]  # x' = (dq, dtheta, ddq, ddtheta)
        theirs = pin.aba(model, data, x[:n], x[len(x) // 2: len(x) // 2 + n], pin_tau(x))
        abs_a = max(abs_a, float(np.max(np.abs(ours - theirs))))
        rel_a = max(rel_a, float(np.max(np.abs(ours - theirs)) / max(1.0, float(np.max(np.abs(theirs))))))

    X = [np.ascontiguousarray(x) for x in mod.sample_states(N_STATES, seed=4)]
    Q = [np.ascontiguousarray(x[:n]) for x in X]
    DQ = [np.ascontiguousarray(x[len(x) // 2: len(x) // 2 + n]) for x in X]
    TAU = [np.ascontiguousarray(pin_tau(x)) for x in X]
    t = interleaved_us({
        "ours M": (f.mass_matrix, [(x,) for x in X]),
        "crba": (pin.crba, [(model, data, q) for q in Q]),
        "ours dyn": (f.dynamics, [(x, u0) for x in X], {"tau_ext": ext0}),
        "aba": (pin.aba, [(model, data, q, dq, tau) for q, dq, tau in zip(Q, DQ, TAU)]),
    })
    rows = {
        "M(q)": (t["ours M"], t["crba"], "`f.mass_matrix(x)`", "`pin.crba(model, data, q)`"),
        "forward dynamics": (t["ours dyn"], t["aba"], "`f.dynamics(x, u, tau_ext=0)` (all 8 rates)",
                             "`pin.aba(model, data, q, dq, tau)` (tau precomputed)"),
    }
    emit(f"Pinocchio {pin.__version__}; {N_STATES} sampled states (`arm2_elastic.sample_states`), the same for both; "
         "median of 15 interleaved repeats of ~0.1 s.")
    emit()
    emit("| quantity | ours | ours [us] | Pinocchio | Pinocchio [us] | ours vs Pinocchio | same, CPU time |")
    emit("|---|---|---:|---|---:|---|---|")
    for what, (t_ours, t_pin, name_ours, name_pin) in rows.items():
        emit(f"| {what} | {name_ours} | {t_ours[0]:.3f} | {name_pin} | {t_pin[0]:.3f} | {slower(t_ours[0], t_pin[0])} "
             f"| {slower(t_ours[1], t_pin[1])} |")
    emit()
    emit(f"- agreement at 20 sampled states: M(q) vs crba max abs diff {dM:.2e}; link accelerations of `dynamics` vs "
         f"aba(q, dq, -tau_e - D_q dq) max abs diff {abs_a:.2e} (relative {rel_a:.2e})")
    emit("- ours includes the argument checks, the motor rows and the finiteness / positive-definiteness checks; "
         "Pinocchio's aba gets tau computed beforehand")
    emit()
    goals.append(goal("M(q) agrees with crba to 1e-12", dM <= 1e-12, f"max abs diff {dM:.2e}"))
    goals.append(goal("link accelerations agree with aba to 1e-12", rel_a <= 1e-12, f"max rel diff {rel_a:.2e}"))
    for what, (t_ours, t_pin, *_r) in rows.items():
        goals.append(goal(f"{what} faster than Pinocchio", t_ours[0] < t_pin[0],
                          f"{t_ours[0]:.3f} us vs {t_pin[0]:.3f} us"))
    emit()


def main() -> None:
    ext = support.extension()
    emit("# bench_callpath results")
    emit()
    emit(f"- date: {datetime.datetime.now().isoformat(timespec='seconds')}")
    emit(f"- machine: processor={platform.processor() or platform.machine()!r}, cpu_count={os.cpu_count()}, "
         f"{platform.system()} {platform.release()}; load average {', '.join(f'{a:.2f}' for a in os.getloadavg())} "
         "at start (shared machines: medians, not minima)")
    emit(f"- python {platform.python_version()}, numpy {np.__version__}, sympy {sympy.__version__}; extension "
         f"{'built' if ext is not None else 'NOT available (all rows below go through ctypes)'}")
    emit()
    goals: list[str] = []

    # ----------------------------------------------------------------------------- 1. vsa2 fbl per call
    fx, fc = vsa2.load(), ctypes_functions(vsa2)
    p = np.ascontiguousarray(fx.param_vector())
    rng = np.random.default_rng(1)
    x0, v0 = np.array(vsa2.NOMINAL_STATE, dtype=float), rng.uniform(-0.1, 0.1, 2)
    XS = [np.ascontiguousarray(x) for x in vsa2.sample_states(N_STATES, seed=1)]
    VS = [np.ascontiguousarray(v) for v in rng.uniform(-0.1, 0.1, (N_STATES, 2))]
    keep = []
    for x, v in zip(XS, VS):  # states where the C checks fail are left out of every row
        try:
            fx.fbl(x, v)
        except vsa2.EvaluationError:
            continue
        keep.append((x, v))
    nb, nb_note = numba_fbl()
    diffs = {"ctypes": max(float(np.max(np.abs(fc.fbl(x, v) - fx.fbl(x, v)))) for x, v in keep)}
    if nb is not None:
        diffs["numba"] = max(float(np.max(np.abs(nb(x, v, p) - fx.fbl(x, v)))) for x, v in keep)

    cases = {"ext nom": (fx.fbl, [(x0, v0)] * 1000), "ext smp": (fx.fbl, keep),
             "ctypes nom": (fc.fbl, [(x0, v0)] * 1000), "ctypes smp": (fc.fbl, keep),
             "noop": (lambda x, v: None, keep)}
    if nb is not None:
        cases.update({"numba nom": (nb, [(x0, v0, p)] * 1000), "numba smp": (nb, [(x, v, p) for x, v in keep])})
    t = interleaved_us(cases)
    res = {k: (t[f"{k} nom"][0], t[f"{k} smp"][0], t[f"{k} smp"][1]) for k in ("ext", "ctypes", "numba")
           if f"{k} nom" in t}
    noop_us, noop_cpu = t["noop"]
    raw_nom, raw_smp, raw_cpu = raw_c_ns(x0, v0, keep, p)
    res["raw"] = (raw_nom / 1e3, raw_smp / 1e3, raw_cpu / 1e3)

    names = {"ext": "extension kernel `f.fbl(x, v)`" if ext is not None else
             "extension kernel: NOT available, `f.fbl(x, v)` through ctypes",
             "ctypes": "ctypes fallback `f.fbl(x, v)` (extension off)",
             "numba": f"`numba.njit` of the sympy fbl (lambdify, cse) `fbl(x, v, p)` ({nb_note})",
             "raw": "raw C: `vsa2_fbl` in a C loop (no Python)"}
    ref_nom, ref_smp, _ = res["ext"]
    emit(f"## 1. vsa2 `fbl` per call (median of 15 interleaved repeats, ~0.1 s each; nominal state, and {len(keep)} "
         f"of {N_STATES} sampled states)")
    emit()
    emit("| implementation | nominal x [us] | sampled x [us] | sampled, CPU time [us] | vs extension (sampled) "
         "| max abs diff vs extension |")
    emit("|---|---:|---:|---:|---|---:|")
    for key in ("ext", "ctypes", "numba", "raw"):
        if key not in res:
            emit(f"| {names[key]} | unavailable | unavailable | - | - | - |")
            continue
        t_nom, t_smp, t_min = res[key]
        d = f"{diffs[key]:.2e}" if key in diffs else "-" if key == "ext" else "same C"
        emit(f"| {names[key]} | {t_nom:.3f} | {t_smp:.3f} | {t_min:.3f} | {slower(t_smp, ref_smp)} | {d} |")
    emit(f"| before the fast path: ctypes `f.fbl` (bench/results.md section 2) | {OLD_CTYPES_US[0]:.3f} | "
         f"{OLD_CTYPES_US[1]:.3f} | - | {slower(OLD_CTYPES_US[1], ref_smp)} | - |")
    emit()
    emit(f"- harness overhead (loop + call of a no-op Python function of (x, v)): {noop_us:.3f} us per call, "
         "included in every Python figure above")
    emit(f"- contention gauge: that overhead was {OLD_NOOP_US} us in bench/results.md; now "
         f"{noop_us / OLD_NOOP_US:.1f}x that (about 1x on a machine as quiet as that run's; well above 1x: the "
         "figures here are inflated by other jobs, so compare ratios within this run, not the recorded figures); "
         f"its CPU time {noop_cpu:.3f} us")
    emit(f"- Python-side overhead of the extension over raw C: nominal {ref_nom - res['raw'][0]:.3f} us, sampled "
         f"{ref_smp - res['raw'][1]:.3f} us (CPU time {res['ext'][2] - res['raw'][2]:.3f} us)")
    emit()
    worst = max(ref_nom, ref_smp)
    detail = (f"nominal {ref_nom:.3f} us, sampled {ref_smp:.3f} us (CPU time {res['ext'][2]:.3f} us) vs "
              f"{GOAL_EXT_US} us; "
              f"{slower(ref_nom, OLD_CTYPES_US[0])} than the old ctypes path ({OLD_CTYPES_US[0]} us nominal), "
              f"{slower(ref_nom, res['ctypes'][0])} than today's ctypes fallback, ")
    detail += (f"{slower(ref_nom, res['numba'][0])} than numba ({res['numba'][0]:.3f} us nominal)" if "numba" in res
               else "numba unavailable")
    goals.append(goal("extension fbl per call", ext is not None and worst <= GOAL_EXT_US,
                      detail if ext is not None else f"the extension is NOT available; {detail}"))
    emit()

    # ------------------------------------------------------------------------- 2. arm2_elastic vs Pinocchio
    arm_section(goals)

    # ------------------------------------------------------------------------------- 3. batch over threads
    X = vsa2.sample_states(N_BATCH, seed=5)
    V = np.random.default_rng(2).uniform(-0.1, 0.1, (N_BATCH, 2))
    try:  # rows failing a C check would make the batch raise: leave them out
        fx.batch("fbl", X, V, threads=1)
    except vsa2.EvaluationError:
        ok = np.array([_ok(fx, x, v) for x, v in zip(X, V)])
        X, V = np.ascontiguousarray(X[ok]), np.ascontiguousarray(V[ok])
    n_rows = len(X)
    u1, u2 = fx.batch("fbl", X, V, threads=1), fx.batch("fbl", X, V, threads=2)
    bdiff = float(np.max(np.abs(u1 - u2)))
    rates = {k: n_rows / median_s(lambda k=k: fx.batch("fbl", X, V, threads=k), 7) for k in (1, 2)}
    emit(f"## 3. Batched vsa2 `fbl` over {n_rows:,} sampled states, `f.batch('fbl', X, V, threads=k)` "
         "(median of 7)")
    emit()
    emit("| threads | states/s | time per state [us] | vs 1 thread |")
    emit("|---:|---:|---:|---|")
    for k, r in rates.items():
        emit(f"| {k} | {r / 1e6:.2f} M | {1e6 / r:.4f} | {r / rates[1]:.2f}x |")
    emit()
    emit(f"- 1 and 2 threads give the same results: max abs diff {bdiff:.1e}; cpu_count {os.cpu_count()}")
    emit()
    speedup = rates[2] / rates[1]
    goals.append(goal("2 threads vs 1", speedup >= GOAL_THREADS, f"{speedup:.2f}x vs {GOAL_THREADS}x"))
    emit()
    lanes_section(X, V, goals)

    # ------------------------------------------------------------------------------------- 4. raw C
    emit("## 4. Raw C per call of `vsa2_fbl` (C loop, library flags without -shared; median of 15 x ~0.1 s)")
    emit()
    emit("| state | now, wall [ns] | now, CPU time [ns] | before the fast path [ns] | ratio (wall) |")
    emit("|---|---:|---:|---:|---:|")
    emit(f"| nominal | {raw_nom:.1f} | - | {OLD_RAW_NS:g} | {raw_nom / OLD_RAW_NS:.2f}x |")
    emit(f"| sampled ({len(keep)}) | {raw_smp:.1f} | {raw_cpu:.1f} | - | - |")
    emit()
    goals.append(goal("raw C within 1.1x of before", raw_nom <= GOAL_RAW * OLD_RAW_NS,
                      f"{raw_nom:.1f} ns vs {OLD_RAW_NS:g} ns, {raw_nom / OLD_RAW_NS:.2f}x; sampled CPU time "
                      f"{raw_cpu:.1f} ns"))
    emit()

    emit(f"- load average at the end: {', '.join(f'{a:.2f}' for a in os.getloadavg())} (cpu_count {os.cpu_count()})")
    emit()
    emit("## Goals")
    emit()
    lines.extend(goals)
    print("\n".join(goals))
    out = ROOT / "bench" / "results_callpath.md"
    out.write_text("\n".join(lines) + "\n")
    print(f"\nwrote {out}")


def lanes_section(X: np.ndarray, V: np.ndarray, goals: list) -> None:
    """3b. The batch in SIMD lanes against the loop of single calls: the same C entry point vsa2_fbl_batch of the
    library the runtime builds (model_flags: lanes where libmvec and AVX2 are there) and of the same source built
    with CFLAGS alone, both through ctypes, single thread, interleaved."""
    import ctypes

    src_dir, sources = support._model_sources(vsa2)
    libs = {"lanes": support.load_library(vsa2),
            "loop of single calls": ctypes.CDLL(str(support.cached_library(
                "vsa2", src_dir, sources, "vsa2 without lanes", flags=support.CFLAGS)))}
    n = len(X)
    p = np.ascontiguousarray(vsa2.load("c").param_vector())
    outs = {k: np.empty((n, 2)) for k in libs}
    status = np.empty(n, dtype=np.intc)

    def run(k):
        fn = libs[k].vsa2_fbl_batch
        fn(ctypes.c_long(n), *[a.ctypes.data_as(ctypes.c_void_p) for a in (X, V, p, outs[k], status)])

    times = {k: [] for k in libs}
    for _ in range(7):
        for k in libs:
            t0 = time.perf_counter()
            run(k)
            times[k].append(time.perf_counter() - t0)
    rate = {k: n / statistics.median(v) for k, v in times.items()}
    ref, got = outs["loop of single calls"], outs["lanes"]
    d = np.abs(got - ref)
    normwise = float((d.max(axis=0) / np.abs(ref).max(axis=0)).max())
    per_row = float((d.max(axis=1) / np.abs(ref).max(axis=1)).max())
    active = bool(libs["lanes"].vsa2_lanes())
    emit(f"## 3b. SIMD lanes: `vsa2_fbl_batch` over the same {n:,} states, one thread, C entry point through ctypes "
         "(median of 7, interleaved)")
    emit()
    emit(f"- lanes active here: {active} (flags {' '.join(support.model_flags())}; AVX2, libmvec)")
    emit()
    emit("| batch | states/s | time per state [ns] | vs the loop of single calls |")
    emit("|---|---:|---:|---|")
    for k, r in rate.items():
        emit(f"| {k} | {r / 1e6:.2f} M | {1e9 / r:.1f} | {r / rate['loop of single calls']:.2f}x |")
    emit()
    emit(f"- lanes vs the loop of single calls: max |difference| relative to each output's largest magnitude "
         f"{normwise:.1e}; per row, relative to the row's largest output, {per_row:.1e} (libmvec's sin, cos, asin "
         "within 4 ulp of libm's)")
    emit("- the issue's baseline: single-thread batch('fbl') 7.6 M states/s (bench/results_callpath.md before "
         "the lanes); the extension's f.batch (section 3, 1 thread) runs the lanes")
    emit()
    ratio = rate["lanes"] / rate["loop of single calls"]
    goals.append(goal("batch('fbl') in SIMD lanes >= 2x the loop of single calls, equal to 1e-14", ratio >= 2.0
                      and normwise <= 1e-14, f"{ratio:.2f}x ({rate['lanes'] / 1e6:.2f} M vs "
                      f"{rate['loop of single calls'] / 1e6:.2f} M states/s), normwise {normwise:.1e}, per row "
                      f"{per_row:.1e}"))
    emit()


def _ok(f, x, v) -> bool:
    try:
        f.fbl(x, v)
        return True
    except vsa2.EvaluationError:
        return False


if __name__ == "__main__":
    main()
