"""Spatial arms from URDF (issue 15): generation time and op counts for N = 1..7, C call times beside Pinocchio.

Scale: the Panda URDF cut after joint N (panda_link0 -> panda_link<N>, the last one to panda_hand_tcp), SAFT
joints, every function generated (emit_model: derivation, CSE, emission of C, casadi and the wrapper); the C
compile time of the N = 7 source with the runtime's flags. Calls: the generated panda_saft (C fast path from
Python, single calls and .batch over many states with its threads) beside Pinocchio's crba, aba and
computeGeneralizedGravity on the same states (single calls, and abaInParallel where this pin has it).
Results in bench/results_spatial.md. Goals: Panda with SAFT joints, all functions, generated in <= 180 s;
C M and dynamics faster per call than crba / aba from Python, batched >= 3x abaInParallel per state.
Usage: python bench/bench_spatial.py [N_MAX]
"""

from __future__ import annotations

import datetime
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "spatial"))

from symbolic import pipeline  # noqa: E402
from symbolic.pipeline import median_us  # noqa: E402
from symbolic.spatial.catalog import URDF_DIR, _saft  # noqa: E402
from symbolic.spatial.model import urdf_arm  # noqa: E402

GOAL_S = 180.0
ROWS = {"M": ("mass_matrix",), "dynamics": ("dynamics",), "inverse dynamics": ("inverse_dynamics",),
        "gravity cancellation": ("gravity_free_state", "gravity_cancellation_law"), "PD regulator": ("pd_regulator",),
        "residual update": ("residual_update",)}




def scale(n_max: int) -> list[list[str]]:
    rows = []
    gen_hash = pipeline.generator_hash()
    for n in range(1, n_max + 1):
        tip = "panda_hand_tcp" if n == 7 else f"panda_link{n}"
        act = {f"panda_joint{i}": _saft(1e4 if i <= 4 else 5e3, 0.5 if i <= 4 else 0.2) for i in range(1, n + 1)}
        t0 = time.perf_counter()
        arm = urdf_arm(f"panda{n}", URDF_DIR / "panda.urdf", "panda_link0", tip, act)  # as panda_saft
        files = pipeline.emit_model(arm, gen_hash)
        seconds = time.perf_counter() - t0
        import json

        ops = json.loads(files["manifest.json"])["functions"]
        c_lines = files[f"panda{n}.c"].count("\n")
        rows.append([str(n), f"{seconds:.1f}", str(len(arm.program))]
                    + [str(sum(ops[f]["ops"] for f in fs)) for fs in ROWS.values()] + [str(c_lines)])
        print(" | ".join(rows[-1]), flush=True)
    return rows


def compile_time() -> float:
    src = ROOT / "generated" / "panda_saft" / "panda_saft.c"
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run([os.environ.get("CC", "cc"), "-O2", "-std=c99", "-fPIC", "-shared", "-fno-math-errno",
                        str(src), "-o", str(Path(tmp) / "lib.so"), "-lm"], check=True)
        return time.perf_counter() - t0


def calls() -> list[list[str]]:
    import pinocchio as pin
    from spatial_ref import reference, states

    import generated

    f = generated.load("panda_saft")
    ref = reference("panda_saft")  # Pinocchio's model of the whole URDF, reduced to the chain
    model, data = ref.model, ref.data
    n = model.nq
    half = len(f.module.STATE) // 2
    xs = states(f, 1000, seed=7)
    q, dq = np.array([ref.q(a) for a in xs[:, :n]]), xs[:, half:half + n]
    u = np.zeros((len(xs), n))
    tau = -np.array([f.flexibility_torque(x) for x in xs]) - dq * 0.05
    ext = np.zeros((len(xs), 13))
    x, q0, dq0, t0 = xs[0], q[0], dq[0], tau[0]
    rows = [
        ["M(q)", f"{median_us(lambda: f.mass_matrix(x), 2000):.2f}", "crba",
         f"{median_us(lambda: pin.crba(model, data, q0), 2000):.2f}"],
        ["dynamics (elastic: ddq and motor rows)", f"{median_us(lambda: f.dynamics(x, u[0]), 2000):.2f}", "aba",
         f"{median_us(lambda: pin.aba(model, data, q0, dq0, t0), 2000):.2f}"],
        ["gravity_torque g(q)", f"{median_us(lambda: f.gravity_torque(x), 2000):.2f}", "computeGeneralizedGravity",
         f"{median_us(lambda: pin.computeGeneralizedGravity(model, data, q0), 2000):.2f}"],
        ["gravity_cancellation (7.60)", f"{median_us(lambda: f.gravity_cancellation(x, u[0]), 2000):.2f}",
         "-", "-"],
    ]
    nb = len(xs)
    qT, dqT, tT = (np.asfortranarray(a.T) for a in (q, dq, tau))
    for threads in (1, os.cpu_count() or 1):  # both sides with the same number of threads
        b_M = median_us(lambda t=threads: f.batch("mass_matrix", xs, threads=t), 3) / nb
        b_dyn = median_us(lambda t=threads: f.batch("dynamics", xs, u, ext, threads=t), 3) / nb
        b_g = median_us(lambda t=threads: f.batch("gravity_torque", xs, threads=t), 3) / nb
        par = "-"
        if hasattr(pin, "abaInParallel"):
            pool = pin.ModelPool(model, threads)
            par = f"{median_us(lambda t=threads, pl=pool: pin.abaInParallel(t, pl, qT, dqT, tT), 3) / nb:.3f}"
        rows += [
            [f"batch of {nb}, {threads} thread(s): M per state", f"{b_M:.3f}", "", ""],
            [f"batch of {nb}, {threads} thread(s): dynamics per state", f"{b_dyn:.3f}", "abaInParallel per state",
             par],
            [f"batch of {nb}, {threads} thread(s): g per state", f"{b_g:.3f}", "", ""],
        ]
    loop_aba = median_us(lambda: [pin.aba(model, data, a, b, c) for a, b, c in zip(q, dq, tau)], 3) / nb
    rows.append(["", "", "aba in a Python loop, per state", f"{loop_aba:.3f}"])
    return rows


def main() -> None:
    n_max = int(sys.argv[1]) if len(sys.argv) > 1 else 7
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    head = ["N", "generate [s]", "program symbols", *[f"{k} ops" for k in ROWS], "C lines"]
    scale_rows = scale(n_max)
    lines = [
        "# Spatial arms from URDF: scale and call times (bench/bench_spatial.py)", "",
        f"Last run {stamp} on {platform.machine()} ({os.cpu_count()} CPUs), Python {platform.python_version()}.", "",
        "Panda cut after joint N, SAFT joints, every function generated (derivation + CSE + emission, no compile).",
        f"Goal: N = 7 in <= {GOAL_S:.0f} s.", "",
        "| " + " | ".join(head) + " |", "|" + "---|" * len(head),
        *["| " + " | ".join(r) + " |" for r in scale_rows], "",
    ]
    gen = ROOT / "generated" / "panda_saft" / "panda_saft.c"
    if gen.exists():
        lines += [f"C compile of generated/panda_saft/panda_saft.c (-O2): {compile_time():.1f} s", ""]
        try:
            rows = calls()
        except ImportError as exc:
            rows = []
            lines += [f"(call times skipped: {exc})", ""]
        if rows:
            lines += ["Call times [us per call or per state], generated panda_saft (C fast path) beside Pinocchio "
                      "on the same states:", "", "| ours | [us] | Pinocchio | [us] |", "|---|---|---|---|",
                      *["| " + " | ".join(r) + " |" for r in rows], ""]
    out = ROOT / "bench" / "results_spatial.md"
    out.write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
