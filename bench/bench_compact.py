"""Compact C for the arms (issue 25, section 1): the built-in Panda with every function, FBL included, beside
the generator of a baseline commit (default BASELINE, the last one before the shared blocks), in one run.

- C lines and the compile time (the runtime's flags, -O2) of: the baseline's committed panda_saft.c (no FBL),
  the baseline generator's Panda with FBL (urdf_arm(..., fbl=True), emitted here into a temporary tree), and
  today's generated/panda_saft/panda_saft.c (FBL included).
- Raw C time per call of every function both have: one harness dlopens both libraries and alternates their rounds
  over the same seeded states (so a busy machine slows both alike), the fastest round of each, ratio today /
  baseline. (Two harnesses run one after the other gave 2x for identical code on a shared 2-core machine.)
- fbl from Python (the generated fast path) beside Pinocchio's aba from Python, on the same states.
Goals: <= 12k lines, <= 10 s compile, fbl <= 0.6x aba, no function slower than the baseline's.
Results in bench/results_compact.md. Usage: python bench/bench_compact.py [BASELINE_COMMIT]
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "spatial"))

from symbolic.pipeline import median_us  # noqa: E402
from report import worktree  # noqa: E402

BASELINE = "223152c"  # main before the shared program blocks and the Newton-Euler FBL
MODEL = "panda_saft"
# the timed libraries: the runtime's flags, functions and loops aligned to cache lines in both (without, identical
# code measured 0.93-1.07 of itself with the rest of the file changed)
CFLAGS = ["-O2", "-std=c99", "-fPIC", "-fno-math-errno", "-falign-functions=64", "-falign-loops=64"]
# the compile times use the flags the runtime builds a model with (model_flags: with the SIMD lanes where
# libmvec is there), the timed libraries plain CFLAGS (single calls only)
STATES, ROUNDS = 200, 61
EMIT_FBL = """
import sys, pathlib
from symbolic.spatial import catalog
from symbolic.pipeline import emit_model, generator_hash
arm = catalog.panda_saft()
arm.fbl = True
for name, text in emit_model(arm, generator_hash()).items():
    pathlib.Path(sys.argv[1], name).write_text(text)
"""


def _cc() -> str:
    return os.environ.get("CC", "cc")


def compile_seconds(src: Path) -> float:
    from generated._support import link_libraries, model_flags

    flags = model_flags()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run([_cc(), *flags, str(src), "-o", str(Path(tmp) / "lib.so"), *link_libraries(flags)],
                       check=True)
        return time.perf_counter() - t0


def baseline_sources(rev: str, work: Path) -> tuple[Path, Path]:
    """(the baseline's committed C, the baseline generator's Panda with FBL), both under work/."""
    committed = work / "committed" / f"{MODEL}.c"
    committed.parent.mkdir()
    for ext in ("c", "h"):
        committed.with_suffix(f".{ext}").write_text(subprocess.run(
            ["git", "show", f"{rev}:generated/{MODEL}/{MODEL}.{ext}"], cwd=ROOT, check=True, capture_output=True,
            text=True).stdout)
    out = work / "fbl"
    out.mkdir()
    with worktree(rev) as tree:
        env = {**os.environ, "PYTHONPATH": str(tree)}
        subprocess.run([sys.executable, "-c", EMIT_FBL, str(out)], cwd=tree, env=env, check=True)
    return committed, out / f"{MODEL}.c"


def _arg_values(name: str, size: int, x: np.ndarray, links: int, rng) -> np.ndarray:
    """Inputs that keep every function on its normal path (checks pass) at state x."""
    if name in ("x", "x0"):
        return x
    if name == "guess" or name == "w":
        return x[links:2 * links]
    if name == "step":
        return np.array([1e-3, 1.0])
    if name == "pd":
        return np.concatenate([rng.uniform(-0.5, 0.5, links), np.full(links, 100.0), np.full(links, 10.0)])
    if name == "gains":
        return np.full(size, 2.0)
    if name == "obs":
        return np.concatenate([np.zeros(links), [30.0, 1e-3]])
    return rng.uniform(-0.1, 0.1, size)


def _library(src: Path, work: Path, tag: str) -> Path:
    lib = work / f"lib_{tag}.so"
    subprocess.run([_cc(), *CFLAGS, "-shared", f"-I{src.parent}", str(src), "-o", str(lib), "-lm"], check=True)
    return lib


def harness(sources: dict[str, Path], functions: dict, states: np.ndarray, links: int,
            work: Path) -> tuple[Path, list[str]]:
    """The executable timing each function of both libraries (dlopen'ed, the baseline's and today's, compiled
    with the same flags), raw C, over the same states. Rounds of the two alternate (one round: every state once,
    the baseline's then today's); per function it prints the fastest round of each, ns per call, and the failed
    calls. Interleaving puts both under the same load (this machine's other work only slows a round)."""
    rng = np.random.default_rng(3)
    libs = [str(_library(src, work, tag)) for tag, src in sources.items()]
    data, lines = [], []
    for name, meta in functions.items():
        arrays = []
        for arg, size in meta["args"][:-1]:
            vals = np.stack([_arg_values(arg, size, x, links, rng) for x in states])
            arrays.append((arg, size, vals))
        for k, (_, _, vals) in enumerate(arrays):
            data.append(f"static const double {name}_a{k}[] = {{{', '.join(repr(float(v)) for v in vals.ravel())}}};")
        outsize = int(np.prod(meta["output"][1])) if meta["output"][1] else 1
        params = ", ".join(["const double *"] * (len(arrays) + 1) + ["double *"])  # the arrays, p, out
        call_args = ", ".join(f"{name}_a{k} + {size} * i" for k, (_, size, _) in enumerate(arrays))
        lines.append(f"""    {{
        double out[{outsize + 64}]; int bad[2] = {{0, 0}}; double best[2] = {{1e300, 1e300}};
        int (*f[2])({params});
        for (int k = 0; k < 2; ++k) f[k] = (int (*)({params}))sym(k, "{MODEL}_{name}");
        for (int r = 0; r < ROUNDS; ++r)
            for (int k = 0; k < 2; ++k) {{
                const double t0 = now();
                for (int i = 0; i < {len(states)}; ++i) bad[k] += f[k]({call_args}, P[k], out) != 0;
                const double t = (now() - t0) / {len(states)} * 1e9;
                if (t < best[k]) best[k] = t;
            }}
        printf("%s %.1f %.1f %d %d\\n", "{name}", best[0], best[1], bad[0] / ROUNDS, bad[1] / ROUNDS);
    }}""")
    text = "\n".join([
        "#define _POSIX_C_SOURCE 199309L", "#include <dlfcn.h>", "#include <stdio.h>", "#include <stdlib.h>",
        "#include <time.h>", f"#define ROUNDS {ROUNDS}",
        "static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); "
        "return t.tv_sec + 1e-9 * t.tv_nsec; }",
        "static void *lib[2];",
        "static void *sym(int k, const char *name) { void *s = dlsym(lib[k], name); "
        "if (!s) { fprintf(stderr, \"%s: %s\\n\", name, dlerror()); exit(1); } return s; }",
        *data, "int main(int argc, char **argv)", "{",
        "    if (argc != 3) return 2;",
        "    for (int k = 0; k < 2; ++k) if (!(lib[k] = dlopen(argv[1 + k], RTLD_NOW | RTLD_LOCAL))) "
        "{ fprintf(stderr, \"%s\\n\", dlerror()); return 1; }",
        f"    const double *P[2] = {{sym(0, \"{MODEL}_nominal_params\"), sym(1, \"{MODEL}_nominal_params\")}};",
        *lines, "    return 0;", "}", ""])
    c = work / "harness.c"
    c.write_text(text)
    exe = work / "harness"
    subprocess.run([_cc(), *CFLAGS, str(c), "-o", str(exe), "-ldl"], check=True)
    return exe, libs


def run_harness(exe: Path, libs: list[str]) -> dict[str, tuple[float, float, int, int]]:
    out = subprocess.run([str(exe), *libs], check=True, capture_output=True, text=True).stdout
    return {w[0]: (float(w[1]), float(w[2]), int(w[3]), int(w[4])) for w in (ln.split() for ln in out.splitlines())}


def python_calls() -> list[list[str]]:
    import pinocchio as pin
    from spatial_ref import reference, states

    import generated

    f = generated.load(MODEL)
    ref = reference(MODEL)  # Pinocchio's model of the whole URDF, reduced to the chain
    model, data = ref.model, ref.data
    n = model.nq
    half = len(f.module.STATE) // 2
    xs = states(f, 200, seed=7)
    q, dq = np.array([ref.q(a) for a in xs[:, :n]]), xs[:, half:half + n]
    tau = -np.array([f.flexibility_torque(x) for x in xs]) - dq * 0.05
    v, u = np.zeros(n), np.zeros(n)
    # per state the three back to back, so that a change of the machine's load between them cannot make the ratio
    times = np.array([(median_us(lambda x=x: f.fbl(x, v), 200),
                       median_us(lambda a=a, b=b, c=c: pin.aba(model, data, a, b, c), 200),
                       median_us(lambda x=x: f.dynamics(x, u), 200))
                      for x, a, b, c in zip(xs[:20], q[:20], dq[:20], tau[:20])])
    ours, aba, dyn = np.median(times, axis=0)
    return [["fbl (ours, C fast path from Python)", f"{ours:.2f}", "aba (Pinocchio from Python)", f"{aba:.2f}",
             f"{ours / aba:.2f}x"],
            ["dynamics (ours)", f"{dyn:.2f}", "aba", f"{aba:.2f}", f"{dyn / aba:.2f}x"]]


def same_code(old: Path, new: Path, names) -> set[str]:
    """The functions whose C is the same text in both sources: their static <name>_impl, calling no block and no
    other function (whose code may differ)."""
    def body(text: str, name: str) -> str | None:
        m = re.search(rf"^static int {name}_impl\(.*?^}}$", text, re.S | re.M)
        return m.group(0) if m else None

    a, b = old.read_text(), new.read_text()
    return {n for n in names if (x := body(a, n)) is not None and x == body(b, n)
            and not re.search(r"_block\d+\(|_impl\(", x.split("{", 1)[1])}


def main() -> None:
    rev = sys.argv[1] if len(sys.argv) > 1 else BASELINE
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    load0 = os.getloadavg()
    import generated
    from spatial_ref import states

    f = generated.load(MODEL)
    xs = states(f, STATES, seed=11)
    links = f.module.LINKS
    today = ROOT / "generated" / MODEL / f"{MODEL}.c"
    functions = json.loads((ROOT / "generated" / MODEL / "manifest.json").read_text())["functions"]
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        committed, with_fbl = baseline_sources(rev, work)
        sources = {"baseline, committed (no FBL)": committed, "baseline generator, FBL": with_fbl,
                   "today (FBL)": today}
        size = {k: (len(s.read_text().splitlines()), compile_seconds(s)) for k, s in sources.items()}
        old_manifest = json.loads((with_fbl.parent / "manifest.json").read_text())["functions"]
        common = {k: v for k, v in functions.items() if k in old_manifest and v["args"] == old_manifest[k]["args"]}
        t = run_harness(*harness({"old": with_fbl, "new": today}, common, xs, links, work))
        same = same_code(with_fbl, today, common)  # the noise: the same C in both, its ratio only the machine's
    rows = [[k, f"{t[k][0]:.1f}", f"{t[k][1]:.1f}", f"{t[k][1] / t[k][0]:.2f}", f"{t[k][2]}/{t[k][3]}"]
            for k in common]
    slower = [r[0] for r in rows if float(r[3]) > 1.05 and r[0] not in same]
    noise = max((abs(float(r[3]) - 1.0) for r in rows if r[0] in same), default=0.0)
    try:
        py = python_calls()
    except ImportError as exc:
        py = [[f"(skipped: {exc})", "", "", "", ""]]
    load1 = os.getloadavg()
    from generated._support import model_flags

    lines = [
        "# Compact C for the arms: the built-in Panda (bench/bench_compact.py)", "",
        f"- date: {stamp}; machine: {platform.machine()}, cpu_count={os.cpu_count()}, python "
        f"{platform.python_version()}; load average before {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}, after "
        f"{load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}",
        f"- baseline: commit {rev} (its committed C, and its generator with fbl=True)", "",
        f"- compile flags (the runtime's model_flags): {' '.join(model_flags())}", "",
        "| source | C lines | compile -O2 [s] |", "|---|---:|---:|",
        *[f"| {k} | {n} | {s:.1f} |" for k, (n, s) in size.items()], "",
        f"Raw C, ns per call: the fastest of {ROUNDS} rounds over {STATES} seeded states, the two libraries' rounds "
        f"alternating in one process (failed calls per round old/new). The functions whose C is the same in both "
        f"({', '.join(sorted(same))}) show the noise: up to {noise:.0%} here.", "",
        "| function | baseline [ns] | today [ns] | today / baseline | failed |", "|---|---:|---:|---:|---:|",
        *["| " + " | ".join(r) + " |" for r in rows], "",
        "From Python, us per call (median over 20 states of medians of 200 calls, per state the three timed back to "
        "back):", "",
        "| ours | [us] | Pinocchio | [us] | ratio |", "|---|---:|---|---:|---:|",
        *["| " + " | ".join(r) + " |" for r in py], "",
        "Goals:",
        f"- C lines <= 12000: {'met' if size['today (FBL)'][0] <= 12000 else 'NOT met'} ({size['today (FBL)'][0]})",
        f"- compile <= 10 s: {'met' if size['today (FBL)'][1] <= 10 else 'NOT met'} ({size['today (FBL)'][1]:.1f} s "
        f"at load {load0[0]:.1f})",
        f"- no function slower than the baseline's (> 5 %; of those whose C changed): "
        f"{'met' if not slower else 'NOT met: ' + ', '.join(slower)}",
        f"- fbl <= 0.6x aba from Python: {py[0][4] if len(py[0]) > 4 else '-'}", "",
    ]
    (ROOT / "bench" / "results_compact.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
