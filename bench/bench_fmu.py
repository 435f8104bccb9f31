"""FMUs of the generated C (`codegen export fmu`): agreement with runtime.simulate and the cost of a step.

Errors: the vsa2 plant in co-simulation (1 kHz, 4 RK4 substeps, given torques) against simulate(mode="sampled"),
in model exchange (fmpy's CVode, rtol 1e-12) against simulate's continuous DOP853, the vsa2 + fbl_tracking FMU
against the vsa2_fbl_sampled scenario, and the Panda + gravity_cancellation FMU against the twin scenario's loaded
run sampled at 1 kHz. Cost: one fmi2DoStep of 1 ms (4 substeps for vsa2, 1 for the Panda) called through fmpy
from Python, against the same step from Python with the generated functions (rk4, and the controller for a closed
loop); medians of repeated passes. Results in bench/results_fmu.md. Needs fmpy (the test extra).
"""

from __future__ import annotations

import ctypes
import datetime
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import fmpy  # noqa: E402
from fmpy.fmi2 import FMU2Slave  # noqa: E402
from fmpy.model_description import read_model_description  # noqa: E402

import generated  # noqa: E402
from runtime.controllers import thesis_tracking  # noqa: E402
from runtime.scenarios import arms, panda  # noqa: E402
from runtime.scenarios.tracking import vsa2_fbl_sampled  # noqa: E402
from runtime.simulate import simulate  # noqa: E402
from symbolic.export import export_fmu  # noqa: E402

PERIOD = 1e-3


def signals(times, **cols) -> np.ndarray:
    sig = np.zeros(len(times), dtype=[("time", float)] + [(k, float) for k in cols])
    sig["time"] = times
    for k, v in cols.items():
        sig[k] = v
    return sig


def states(res, mod) -> np.ndarray:
    return np.stack([res[s] for s in mod.STATE], axis=1)


def median_us(fn, n: int, repeats: int = 7) -> float:
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(n)
        samples.append((time.perf_counter() - t0) / n * 1e6)
    return statistics.median(samples)


def do_step_us(path: Path, start: dict, n: int = 2000) -> tuple[float, float]:
    """fmi2DoStep of PERIOD, n in a row from the start values (median per call): through fmpy, and the binary's
    fmi2DoStep called by ctypes directly (no fmpy wrapper)."""
    md = read_model_description(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=fmpy.extract(str(path)),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
    refs = {v.name: v.valueReference for v in md.modelVariables}

    def start_run():
        fmu.reset()
        fmu.setupExperiment(startTime=0.0)
        fmu.setReal([refs[n] for n in start], list(start.values()))
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()

    def run(k):
        start_run()
        for i in range(k):
            fmu.doStep(currentCommunicationPoint=i * PERIOD, communicationStepSize=PERIOD)

    def run_raw(k):
        start_run()
        step, comp = fmu.dll.fmi2DoStep, fmu.component
        for i in range(k):
            if step(comp, i * PERIOD, PERIOD, 1):
                raise RuntimeError(f"{path.name}: fmi2DoStep failed at step {i}")

    fmu.instantiate()
    fmu.dll.fmi2DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
    fmu.dll.fmi2DoStep.restype = ctypes.c_int
    us = median_us(run, n), median_us(run_raw, n)
    fmu.terminate()
    fmu.freeInstance()
    return us


def main() -> None:
    out = Path(tempfile.mkdtemp(prefix="bench-fmu-"))
    f = generated.load("vsa2")
    mod = f.module
    x0 = np.array(mod.NOMINAL_STATE)
    plant = export_fmu("vsa2", out).path
    tracking = export_fmu("vsa2", out, "fbl_tracking").path
    t0 = time.perf_counter()
    gc = export_fmu("panda_saft", out, "gravity_cancellation")
    panda_s = time.perf_counter() - t0

    # errors
    T = 2.0
    times = np.arange(round(T / PERIOD) + 1) * PERIOD
    U = np.stack([0.05 * np.sin(3 * times), -0.04 * np.cos(2 * times)], axis=1)
    res = fmpy.simulate_fmu(str(plant), fmi_type="CoSimulation", stop_time=T, output_interval=PERIOD,
                            input=signals(times, tau1=U[:, 0], tau2=U[:, 1], tau_ext=0.01),
                            start_values={"fmu_max_step": PERIOD / 4}, output=list(mod.STATE))
    ref = simulate(f, T, x0, lambda t, x: U[round(t / PERIOD)], mode="sampled", period=PERIOD, substeps=4,
                   tau_ext=0.01)
    err_cs = np.abs(states(res, mod) - ref.states).max()
    res = fmpy.simulate_fmu(str(plant), fmi_type="ModelExchange", stop_time=T, output_interval=0.01,
                            relative_tolerance=1e-12, output=list(mod.STATE),
                            start_values={"tau1": 0.03, "tau2": -0.02, "tau_ext": 0.01})
    ref = simulate(f, T, x0, lambda t, x: np.array([0.03, -0.02]), tau_ext=0.01, period=0.01)
    err_me = np.abs(states(res, mod) - ref.states).max()
    err_me_q = np.abs(res["q"] - ref.states[:, 0]).max()
    scen = vsa2_fbl_sampled()
    c = thesis_tracking(f)
    table = c.reference(scen.time)
    res = fmpy.simulate_fmu(str(tracking), fmi_type="CoSimulation", stop_time=5.0, output_interval=PERIOD,
                            input=signals(scen.time, tau_ext=0.0,
                                          **{n: table[:, j] for j, n in enumerate(mod.REFERENCE)}),
                            start_values={"fmu_max_step": PERIOD / 4, **dict(zip(mod.STATE, scen.states[0]))},
                            output=list(mod.STATE))
    err_fbl = np.abs(states(res, mod) - scen.states).max()
    fp = generated.load("panda_saft")
    pm = fp.module
    px0 = arms.static_equilibrium(fp, panda.Q_START)
    w = 3.0 * np.arange(1, 8) / 7

    def u0(t):
        return panda.TWIN_AMPLITUDE * np.sin(w * t)

    pref = simulate(fp, T, px0, lambda t, x: fp.gravity_cancellation(x, u0(t))[0], mode="sampled", period=PERIOD)
    U0 = np.array([u0(t) for t in pref.time])
    res = fmpy.simulate_fmu(str(gc.path), fmi_type="CoSimulation", stop_time=T, output_interval=PERIOD,
                            input=signals(pref.time, **{f"{u}_0": U0[:, j] for j, u in enumerate(pm.INPUT)},
                                          **{e: 0.0 for e in pm.EXTERNAL}),
                            start_values={"fmu_max_step": PERIOD, **dict(zip(pm.STATE, px0))}, output=list(pm.STATE))
    err_panda = np.abs(states(res, pm) - pref.states).max()

    # cost of one 1 ms step
    step4, step1 = np.array([PERIOD / 4, 4.0]), np.array([PERIOD, 1.0])
    u = np.array([0.03, -0.02])

    def py_plant(k):
        x = x0
        for _ in range(k):
            x = f.rk4(x, u, step4)

    ref_row, gains = table[0], c.gains

    def py_tracking(k):
        x = scen.states[0]
        for _ in range(k):
            x = f.rk4(x, f.fbl_tracking(x, ref_row, gains), step4)

    def py_panda(k):
        x = px0
        for _ in range(k):
            x = fp.rk4(x, fp.gravity_cancellation(x, U0[0])[0], step1)

    rows = [
        ("vsa2 plant (rk4, 4 substeps)", do_step_us(plant, {"tau1": 0.03, "tau2": -0.02, "fmu_max_step": 2.5e-4}),
         median_us(py_plant, 2000)),
        ("vsa2 + fbl_tracking", do_step_us(tracking, {"fmu_max_step": 2.5e-4, **dict(zip(mod.STATE, scen.states[0])),
                                                      **dict(zip(mod.REFERENCE, ref_row))}),
         median_us(py_tracking, 2000)),
        ("panda_saft + gravity_cancellation (1 substep)",
         do_step_us(gc.path, {"fmu_max_step": PERIOD, **dict(zip(pm.STATE, px0)),
                              **{f"{u}_0": v for u, v in zip(pm.INPUT, U0[0])}}, n=1000),
         median_us(py_panda, 1000)),
    ]
    lines = [
        "# bench_fmu results", "",
        f"- date: {datetime.datetime.now().isoformat(timespec='seconds')}",
        f"- machine: {platform.machine()}, cpu_count={os.cpu_count()}, python {platform.python_version()}, "
        f"fmpy {fmpy.__version__}",
        f"- Panda + gravity_cancellation FMU: exported in {panda_s:.1f} s (compile {gc.compile_seconds:.1f} s)",
        "",
        "| FMU vs runtime.simulate | max abs state error |",
        "|---|---:|",
        f"| vsa2 plant, co-simulation (1 kHz, 4 substeps) vs sampled | {err_cs:.1e} |",
        f"| vsa2 plant, model exchange (CVode rtol 1e-12) vs continuous (DOP853 1e-12) | {err_me:.1e} "
        f"(q: {err_me_q:.1e}) |",
        f"| vsa2 + fbl_tracking vs vsa2_fbl_sampled | {err_fbl:.1e} |",
        f"| panda_saft + gravity_cancellation vs the twin scenario's loaded run, sampled at 1 kHz | {err_panda:.1e} |",
        "",
        "| one 1 ms step | FMU doStep via fmpy [us] | FMU doStep, raw ctypes [us] | generated functions from "
        "Python [us] |",
        "|---|---:|---:|---:|",
        *[f"| {name} | {fmu_us[0]:.1f} | {fmu_us[1]:.1f} | {py_us:.1f} |" for name, fmu_us, py_us in rows],
        "",
        "- fmpy's doStep adds its Python wrapper (status check, call logger) to the ctypes call; the last column calls",
        "  the generated package's functions (rk4, and the controller) from Python, one call each",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    (ROOT / "bench" / "results_fmu.md").write_text(text)


if __name__ == "__main__":
    main()
