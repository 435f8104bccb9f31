"""References (analytic derivatives) and the scenario runner (CSV, PNG, JSON)."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT
from runtime import Logistic, StiffWhenSlow, scenarios
from runtime.references import ReferenceInputError


def _fd(f, t, k, h=1e-4):
    return (f.derivatives(t + h, k)[k - 1] - f.derivatives(t - h, k)[k - 1]) / (2 * h)


def test_logistic_matches_6_16_and_its_derivatives():
    q = Logistic(0.0, math.pi / 2, 10.0, 4.0)
    t = np.linspace(0.0, 5.0, 101)
    assert np.allclose(q(t), (math.pi / 2) / (1 + np.exp(10 - 4 * t)), rtol=0, atol=1e-15)
    for k in range(1, 6):
        assert np.allclose(q.derivatives(t, k)[k], _fd(q, t, k), rtol=1e-6, atol=1e-6 * 4**k)
    assert abs(q.derivatives(2.5, 1)[1] - math.pi / 2) < 1e-12  # peak speed (pi/2) * b / 4 at t = a / b


def test_stiff_when_slow():
    q = Logistic()
    s = StiffWhenSlow(q, 3.5, 0.5)
    t = np.linspace(0.0, 5.0, 101)
    assert np.allclose(s(t), 3.5 / (1 + 0.5 * q.derivatives(t, 1)[1]))
    assert abs(s(2.5) - 3.5 / (1 + 0.5 * math.pi / 2)) < 1e-12  # about 1.96 N m/rad at peak speed
    for k in (1, 2):
        assert np.allclose(s.derivatives(t, k)[k], _fd(s, t, k), rtol=1e-6, atol=1e-6)
    with pytest.raises(ReferenceInputError, match="above order 2"):
        s.derivatives(t, 3)


def test_no_runtime_name_shadows_the_builtin_ReferenceError():
    """The reference error is ReferenceInputError (a ValueError): nothing in runtime is called ReferenceError,
    which would shadow Python's builtin of that name for `from runtime import *` and in except clauses."""
    import runtime
    from runtime import references

    assert not hasattr(runtime, "ReferenceError") and not hasattr(references, "ReferenceError")
    assert "ReferenceError" not in runtime.__all__ and issubclass(ReferenceInputError, ValueError)


def test_scenarios_write_csv_plots_and_metrics(tmp_path):
    assert set(scenarios.DEMO) <= set(scenarios.SCENARIOS)
    result, m, folder = scenarios.run("vsa2_fbl_unmatched", tmp_path)
    for name in ("trajectory.csv", "metrics.json", "tracking.png", "flexibility.png"):
        assert (folder / name).stat().st_size > 0, name
    with open(folder / "trajectory.csv") as fh:
        rows = list(csv.reader(fh))
    assert rows[0][:7] == ["t [s]", "q [rad]", "theta1 [rad]", "theta2 [rad]", "dq [rad/s]", "dtheta1 [rad/s]",
                           "dtheta2 [rad/s]"]  # headers with units
    assert {"tau1 [N m]", "y_sigma [N m/rad]", "tau_e1 [N m]", "sigma_d [N m/rad]"} <= set(rows[0])
    assert len(rows) == len(result.time) + 1
    saved = json.loads((folder / "metrics.json").read_text())
    assert saved["q_error_max_rad"] == pytest.approx(10 * math.pi / 180, rel=1e-9)  # the initial error
    assert saved["q_error_final_rad"] < 0.02 and saved["det_A_min_abs"] > 0
    assert {"tau1", "tau2"} == set(saved["torque_max_Nm"])


def _run_scenario(name: str, out) -> tuple[str, dict, object]:
    """One scenario in a worker process: its metrics and folder (the runs themselves stay there)."""
    _, m, folder = scenarios.run(name, out, plots=name.startswith(("gravity_vsa2", "arm2_collision_c")))
    return name, m, folder


@pytest.mark.slow
def test_every_scenario_runs(tmp_path):
    """Every scenario, two at a time in fresh processes (one per core), the sweeps first."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    names = sorted(scenarios.SCENARIOS, key=lambda n: "sweep" not in n)
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        done = list(pool.map(_run_scenario, names, [tmp_path] * len(names)))
    assert [n for n, _, _ in done] == names
    for name, m, folder in done:
        if "cancellation_q_error_max_rad" in m:  # chapter 7: the loaded joint reproduces its twin
            assert m["cancellation_q_error_max_rad"] < 1e-6, (name, m)
            assert (folder / "gravity_free.csv").exists() and (folder / "cancellation.csv").exists()
        elif "pd_q_error_max_rad" in m:  # MuJoCo as the plant: its RK4 trajectories equal simulate's at the same step
            assert max(m["gravity_cancellation_q_error_max_rad"], m["pd_q_error_max_rad"]) < 1e-8, (name, m)
            assert m["gravity_cancellation_q_range_rad"] > 0.1 and (folder / "scene.xml").exists(), (name, m)
        elif "contact_torque_peak_Nm" in m:  # chapter 8: contact happened and was detected, within 20 ms; from
            # encoders (panda_contact) within threshold / (contact torque rate) + 1 / K_I + 5 samples = 25 ms
            # (tests/runtime/test_arm_encoders.py, _delay_bound). Delays are differences of 1 ms sample times: 1e-9 s
            # of slack, so that 0.734 - 0.714 = 0.020000000000000018 counts as 20 ms.
            delay_max = 0.025 if m.get("encoders_counts_per_rev") else 0.02
            assert m["detection_delay_s"] is not None, (name, m)  # None: never detected
            assert m["contact_torque_peak_Nm"] > 0 and 0 <= m["detection_delay_s"] <= delay_max + 1e-9, (name, m)
            if "qfrc_constraint_vs_jtf_max_Nm" in m:  # MuJoCo's contact: r = J^T f at rest (r lags in between)
                assert m["qfrc_constraint_vs_jtf_max_Nm"] < 1e-9, (name, m)
                assert m["residual_vs_contact_at_rest_max_Nm"] < 0.01 * m["contact_at_rest_max_Nm"], (name, m)
            if "contact_duration_s" in m:  # an arm: the reaction ended the contact
                assert m["contact_duration_s"] < 0.5 and (folder / "trajectory.csv").exists(), (name, m)
        elif "joint_error_max_rad" in m:  # arms, FBL per joint from a matched start
            assert m["joint_error_max_rad"] < 1e-8 and m["q_d_range_rad"] > 0.1, (name, m)
            assert m.get("stiffness_error_max", 0.0) < 1e-8, (name, m)
        elif "twin_joint_error_max_rad" in m:  # arms: gravity cancellation reproduces the gravity-free twin
            assert m["twin_joint_error_max_rad"] < 1e-6 and m["gravity_free_q_range_rad"] > 1e-3, (name, m)
            assert m.get("twin_stiffness_error_max", 0.0) < 1e-6, (name, m)
        elif "lyapunov_max_increase_rel" in m:  # arms, Theorem 1: V non-increasing, q -> q_d from every start
            assert m["lyapunov_max_increase_rel"] <= 1e-12 and m["lyapunov_final_rel"] < 1e-6, (name, m)
            assert m["q_error_final_rad"] < 1e-3 and m["starts"] == 3, (name, m)
        elif "residual_msrep_percent" in m:  # chapter 9: estimation in the three modes
            assert m["residual_msrep_percent"] < 1.0 and (folder / "estimation.csv").exists(), (name, m)
        elif "msrep_percent" in m:  # chapter 9 sweeps: one MSREP per setting and mode
            assert len(m["msrep_percent"]) >= 4 and (folder / "msrep.csv").exists(), (name, m)
        elif "det_A_max_abs" in m:  # Fig. 6.1: det A vanishes only on theta1 = theta2
            assert m["det_A_on_diagonal_max_abs"] <= 1e-12 * m["det_A_max_abs"] and (folder / "det_A.csv").exists()
        elif "alpha_roots_rad" in m:  # Fig. 7.1: the closed form of (7.36) equals Newton
            assert m["closed_form_vs_newton_max"] <= 1e-12 and (folder / "trig_equation.csv").exists(), (name, m)
        elif "cases" in m:  # Tables 9.1-9.2 as printed beside ours: every case below the thesis' 1 %
            assert all(c["residual_msrep_percent"] < 1.0 for c in m["cases"].values()), (name, m)
            assert (folder / "variants.csv").exists() and (folder / "case1" / "estimation.csv").exists()
        elif m.get("completed") is False:  # Sect. 9.9 with the printed pre-charge: diverges, reported where
            assert name == "vsa2_estimated_fbl_printed" and m["stopped_at_s"] > m["fbl_start_s"], (name, m)
        elif "estimate_rel_error_final" in m:  # Sect. 9.9: closed on the estimates
            assert m["q_error_final_rad"] < 0.02 and m["estimate_rel_error_final"] < 0.05, (name, m)
        else:
            assert m["q_error_final_rad"] < 0.01, (name, m)
    assert (tmp_path / "gravity_vsa2" / "runs.png").exists()
    assert (tmp_path / "arm2_collision_cartesian" / "residual.png").exists()  # the residual per joint


def test_cli_lists_and_runs(tmp_path):
    out = subprocess.run([sys.executable, "-m", "runtime", "list"], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0
    for name in scenarios.SCENARIOS:
        assert name in out.stdout
    run = subprocess.run([sys.executable, "-m", "runtime", "run", "saft_cubic_tracking", "--out", str(tmp_path),
                          "--no-plots"], cwd=ROOT, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert "q_error_final_rad" in run.stdout and (tmp_path / "saft_cubic_tracking" / "metrics.json").exists()
    bad = subprocess.run([sys.executable, "-m", "runtime", "run", "nope"], cwd=ROOT, capture_output=True, text=True)
    assert bad.returncode == 1 and "unknown scenario" in bad.stderr


def test_feedback_linearization_holds_a_constant_set_point():
    """A constant reference passes the consistency check (its finite differences are round-off of the set-point's
    size, not zero, on the check's grid): before, Constant(0.5) was refused by simulate in every mode."""
    import generated
    from runtime.controllers import FeedbackLinearization
    from runtime.references import Constant
    from runtime.simulate import simulate

    f = generated.load("saft_elastic")
    for mode in ("continuous", "sampled"):
        r = simulate(f, x0=np.array(f.module.NOMINAL_STATE), controller=FeedbackLinearization(f, Constant(0.5)),
                     t_final=10.0, mode=mode)
        assert abs(r.states[-1, 0] - 0.5) < 0.01, (mode, r.states[-1])  # from q = 0
