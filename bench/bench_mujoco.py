"""The cost of one MuJoCo step of the Panda scene (runtime.mujoco) with our controller in the loop against MuJoCo's
step alone, and MuJoCo against simulate (max joint errors): medians of repeated runs, written to
bench/results_mujoco.md."""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import generated  # noqa: E402
from runtime.mujoco import MujocoPlant, simulate_mujoco  # noqa: E402
from runtime.scenarios import mujoco_scenes as ms  # noqa: E402
from runtime.simulate import simulate  # noqa: E402

STEPS, REPEAT = 2000, 7


def per_step(fn) -> float:
    times = []
    for _ in range(REPEAT):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) / STEPS)
    return statistics.median(times)


def main() -> None:
    f = generated.load("panda_saft")
    x0 = ms._start(f)
    (_, gc), (_, pd) = ms.panda_controllers(f)
    rows, errors = [], []
    for spring in ("callback", "tendon"):
        with MujocoPlant(f, spring=spring) as plant:
            mj, m, d = plant.mj, plant.model, plant.data

            def alone(mj=mj, m=m, d=d, plant=plant):
                plant.set_state(x0)
                for _ in range(STEPS):
                    mj.mj_step(m, d)

            def with_pd(plant=plant):
                simulate_mujoco(plant, STEPS * 1e-3, x0, pd)

            def with_gc(plant=plant):
                simulate_mujoco(plant, STEPS * 1e-3, x0, gc)

            base = per_step(alone)
            rows.append((spring, "mj_step alone", base, 1.0))
            for name, fn in (("PD (pd_regulator) in the loop", with_pd), ("gravity cancellation in the loop", with_gc)):
                t = per_step(fn)
                rows.append((spring, name, t, t / base))
    for name, c in ms.panda_controllers(f):
        with MujocoPlant(f) as plant:
            a = simulate_mujoco(plant, 2.0, x0, c)
        b = simulate(f, 2.0, x0, c, mode="sampled", period=1e-3, substeps=1)
        errors.append((name, float(np.abs(a.states[:, :7] - b.states[:, :7]).max())))
    run, _, _ = ms.contact_run(f)
    ca = ms.contact_agreement(run)
    lines = ["# MuJoCo plant (bench/bench_mujoco.py)", "",
             f"Panda scene, RK4 at 1 ms, {STEPS} steps, median of {REPEAT}; one CPU core of a shared machine.", "",
             "| spring | what | us per step | ratio to mj_step alone |", "|---|---|---|---|"]
    lines += [f"| {s} | {w} | {t * 1e6:.1f} | {r:.2f} |" for s, w, t, r in rows]
    lines += ["", "| MuJoCo against simulate(mode='sampled', substeps=1), 2 s | max joint error [rad] |", "|---|---|"]
    lines += [f"| {n} | {e:.2e} |" for n, e in errors]
    lines += ["", "| contact (mujoco_panda_contact) | value |", "|---|---|"]
    lines += [f"| {k} | {v:.3g} |" for k, v in ca.items() if isinstance(v, float)]
    text = "\n".join(lines) + "\n"
    print(text)
    (Path(__file__).resolve().parent / "results_mujoco.md").write_text(text)


if __name__ == "__main__":
    main()
