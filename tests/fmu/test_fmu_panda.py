"""The Panda (panda_saft, 28 states, 99 parameters) as a closed-loop FMU with dynamic gravity cancellation (7.60):
runtime/scenarios/panda.py panda_gravity_twin's loaded run, re-run sampled at 1 kHz (the scenario is continuous),
reproduced by the FMU. Compiling the Panda's C takes about 10-15 s: the slowest FMU test."""

from __future__ import annotations

import time

import numpy as np
import pytest

import generated
from runtime.scenarios import arms, panda
from runtime.simulate import simulate
from symbolic.export import export_fmu

fmpy = pytest.importorskip("fmpy")
from fmpy.validation import validate_fmu  # noqa: E402

pytestmark = pytest.mark.slow


def test_panda_gravity_cancellation_fmu_reproduces_the_twin_scenario_sampled(tmp_path):
    f = generated.load("panda_saft")
    mod = f.module
    t0 = time.perf_counter()
    path = export_fmu("panda_saft", tmp_path, "gravity_cancellation").path
    print(f"panda_saft gravity_cancellation FMU exported in {time.perf_counter() - t0:.1f} s")
    assert validate_fmu(str(path)) == []
    x0 = arms.static_equilibrium(f, panda.Q_START)  # as panda_gravity_twin
    w = 3.0 * np.arange(1, 8) / 7

    def u0(t):
        return panda.TWIN_AMPLITUDE * np.sin(w * t)

    period, t_final = 1e-3, 2.0
    ref = simulate(f, t_final, x0, lambda t, x: f.gravity_cancellation(x, u0(t))[0], mode="sampled",
                   period=period)
    U0 = np.array([u0(t) for t in ref.time])
    names = [f"{u}_0" for u in mod.INPUT]
    sig = np.zeros(len(ref.time), dtype=[("time", float)] + [(n, float) for n in names + list(mod.EXTERNAL)])
    sig["time"] = ref.time
    for j, n in enumerate(names):
        sig[n] = U0[:, j]
    res = fmpy.simulate_fmu(str(path), fmi_type="CoSimulation", stop_time=t_final, output_interval=period,
                            input=sig, start_values={"fmu_max_step": period, **dict(zip(mod.STATE, x0))},
                            output=list(mod.STATE))
    X = np.stack([res[s] for s in mod.STATE], axis=1)
    assert np.abs(X[:, :7] - ref.states[:, :7]).max() < 1e-9  # q: about 2e-14
    assert np.abs(X - ref.states).max() < 1e-9  # all 28 (stiff motor rates up to ~10 rad/s): about 3e-12
    # the sampled re-run is the scenario's loaded run up to the 1 kHz hold of u0 and of the law (first order in
    # the period: 1.2e-2 rad at 1 ms, 1.2e-3 at 0.1 ms)
    loaded = panda.panda_gravity_twin()["cancellation"]
    k = np.round(loaded.time / period).astype(int)
    assert np.abs(ref.states[k, :7] - loaded.states[:, :7]).max() < 0.02
