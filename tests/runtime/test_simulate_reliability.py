"""simulate() and `python -m runtime` never hang, crash or return NaN as success (issue 12).

Non-finite inputs (x0, p, tau_ext, timepts, a controller or tau_ext callable returning NaN/inf, a dynamics
that overflows) run in a child process, one case after the other, each under a timer: a case that does not
return within CASE_TIMEOUT_S is reported as a hang, and the child itself is killed after CHILD_TIMEOUT_S.
Run this file directly (`python tests/runtime/test_simulate_reliability.py MODE`) to see the outcomes.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import generated  # noqa: E402
import generated.vsa2  # noqa: E402
from generated._support import ModelInputError  # noqa: E402
from runtime import (  # noqa: E402
    Constant, FeedbackLinearization, Logistic, SimulationError, UserReference, matched_state,
)
from runtime import __main__ as cli  # noqa: E402
from runtime import scenarios, simulate  # noqa: E402
from runtime.controllers import thesis_tracking  # noqa: E402

CASE_TIMEOUT_S = 3.0
CHILD_TIMEOUT_S = 20
NOMINAL = np.array(generated.vsa2.NOMINAL_STATE)
BEYOND_STOP = np.array([0.0, -1.6, 1.6, 0.0, 0.0, 0.0])  # |phi| = 1.6 > phi_max = 2 asin(1/1.75) = 1.22


def _nan_after(t0: float):
    return lambda t, x: np.array([np.nan, 0.0]) if t > t0 else np.zeros(2)


def _nan_reference(vsa2, t0: float) -> FeedbackLinearization:
    """The tracking controller with q_d = NaN after t0 (for the compiled mode, which only runs it)."""
    q = UserReference([lambda t: np.where(t > t0, np.nan, 0.0)] + [lambda t: 0.0 * t] * 4)
    return FeedbackLinearization(vsa2, q, Constant(3.5))


def cases(vsa2, mode: str) -> dict[str, dict]:
    """simulate() keyword arguments per case; the controller fits the mode (compiled runs only the tracking
    controller)."""
    fbl = thesis_tracking(vsa2)
    ctl = {"controller": fbl} if mode == "compiled" else {}
    p_nan = vsa2.param_vector()
    p_nan[list(vsa2.module.PARAMS).index("k")] = np.nan
    out = {
        "tau_ext_nan": dict(tau_ext=np.nan, **ctl),
        "tau_ext_callable_nan": dict(tau_ext=lambda t, x: np.nan, **ctl),
        "tau_ext_overflows_dynamics": dict(tau_ext=1e308, **ctl),
        "p_vector_nan": dict(p=p_nan, **ctl),
        "x0_beyond_stop": dict(x0=BEYOND_STOP, **ctl),
        "x0_beyond_phi2_stop": dict(x0=[0.0, -0.8, 1.6, 0.0, 0.0, 0.0], **ctl),
        "x0_inf": dict(x0=[0.0, -0.8, 0.8, np.inf, 0.0, 0.0], **ctl),
        "timepts_nan_end": dict(timepts=[0.0, 0.25, np.nan], **ctl),
        "timepts_inf_end": dict(timepts=[0.0, 0.25, np.inf], **ctl),
        "timepts_nan_middle": dict(timepts=[0.0, np.nan, 0.5], **ctl),
        "t_final_inf": dict(t_final=np.inf, **ctl),
        "period_inf": dict(period=np.inf, **ctl),
        "rtol_nan": dict(rtol=np.nan, **ctl),
    }
    if mode == "compiled":
        out["controller_nan"] = dict(controller=_nan_reference(vsa2, 0.0), validate=False)
        out["controller_nan_after_0.1s"] = dict(controller=_nan_reference(vsa2, 0.1), validate=False)
    else:
        out["controller_nan"] = dict(controller=lambda t, x: np.array([np.nan, 0.0]))
        out["controller_inf"] = dict(controller=lambda t, x: np.array([0.0, np.inf]))
        out["controller_nan_after_0.1s"] = dict(controller=_nan_after(0.1))
    return out


class _Hang(Exception):
    pass


def _on_alarm(signum, frame):
    raise _Hang


def _outcome(vsa2, mode: str, kwargs: dict) -> dict:
    args = {"t_final": 0.5, "x0": NOMINAL, "mode": mode, **kwargs}
    if args.get("controller") is not None and isinstance(args["controller"], FeedbackLinearization) \
            and "x0" not in kwargs:
        args["x0"] = matched_state(args["controller"])
    signal.setitimer(signal.ITIMER_REAL, CASE_TIMEOUT_S)
    try:
        r = simulate(vsa2, **args)
        return {"kind": "returned", "n": len(r.time), "finite": bool(np.all(np.isfinite(r.states)))}
    except _Hang:
        return {"kind": "hang"}
    except SimulationError as exc:
        res = exc.result
        return {"kind": "SimulationError", "msg": str(exc), "time": exc.time, "n": len(res.time),
                "finite": bool(np.all(np.isfinite(res.states))), "last_time": float(res.time[-1])}
    except Exception as exc:  # noqa: BLE001 - the test compares the class
        return {"kind": type(exc).__name__, "msg": str(exc), "is_model_input_error": isinstance(exc, ModelInputError)}
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)


def _child(mode: str) -> None:
    signal.signal(signal.SIGALRM, _on_alarm)
    vsa2 = generated.load("vsa2")
    for name, kwargs in cases(vsa2, mode).items():
        print(json.dumps({"case": name, **_outcome(vsa2, mode, kwargs)}), flush=True)


def _outcomes(mode: str) -> dict[str, dict]:
    try:
        proc = subprocess.run([sys.executable, __file__, mode], cwd=ROOT, capture_output=True, text=True,
                              timeout=CHILD_TIMEOUT_S)
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f"the child did not finish in {CHILD_TIMEOUT_S} s; it printed:\n{exc.stdout}")
    assert proc.returncode == 0, proc.stderr
    return {d.pop("case"): d for d in map(json.loads, proc.stdout.splitlines())}


# What each case must give: a refusal before the run (ModelInputError naming the argument) or a
# SimulationError at t = 0 (or 0.1) naming the non-finite quantity, never a hang or a return.
REFUSED = {
    "tau_ext_nan": r"tau_ext .*not finite",
    "p_vector_nan": r"parameter 'k' .*not finite",
    "x0_beyond_stop": r"x0 is outside the mechanical range: .*four-bar stop \(4\.1\) \(phi1\)",
    # theta2 alone beyond its stop: only the phi2 limit is named, with its margin phi_max - |phi2| (4.1)
    "x0_beyond_phi2_stop": r"x0 is outside the mechanical range: \|phi\| < phi_max [^;]*\(phi2\) "
                           rf"\(margin {2 * math.asin(1 / 1.75) - 1.6:.3g}\) at",
    "x0_inf": r"x0 is not finite: .*dq = inf",
    "t_final_inf": r"t_final must be a finite number > 0",
    "period_inf": r"period must be a finite number > 0",
    "rtol_nan": r"rtol must be a finite number > 0",
}
STOPPED = {
    "tau_ext_callable_nan": (0.0, r"tau_ext\(t, x\): input is not finite: tau_ext\[0\] \(tau_ext\) = nan"),
    "tau_ext_overflows_dynamics": (0.0, r"vsa2\.(dynamics|rk4): the result \w+ is not finite"),
    "controller_nan": (0.0, r"controller\(t, x\): input is not finite: u\[0\] \(tau1\) = nan"),
    "controller_inf": (0.0, r"controller\(t, x\): input is not finite: u\[1\] \(tau2\) = inf"),
    "controller_nan_after_0.1s": (0.1, r"input is not finite"),
}
TIMEPTS = {  # continuous mode: timepts checked; sampled and compiled: timepts refused
    "timepts_nan_end": r"timepts\[2\] = nan is not finite",
    "timepts_inf_end": r"timepts\[2\] = inf is not finite",
    "timepts_nan_middle": r"timepts\[1\] = nan is not finite",
}


@pytest.mark.parametrize("mode", ["continuous", "sampled", "compiled"])
def test_non_finite_inputs_stop_with_a_clear_error(mode):
    got = _outcomes(mode)
    hung = [c for c, o in got.items() if o["kind"] == "hang"]
    assert not hung, f"{mode}: hung in {hung}"
    for case, pattern in {**REFUSED, **TIMEPTS}.items():
        o = got[case]
        assert o.get("is_model_input_error"), f"{mode} {case}: {o}"
        if mode != "continuous" and case in TIMEPTS:
            pattern = "outputs at the control instants"
        assert re.search(pattern, o["msg"]), f"{mode} {case}: {o['msg']}"
        assert o["msg"].startswith("vsa2"), o["msg"]  # names the model
    for case, (t_bad, pattern) in STOPPED.items():
        o = got.get(case)
        if o is None:  # a compiled run has no controller callable
            continue
        if mode == "compiled" and case.startswith("tau_ext"):  # compiled runs take no tau_ext at all
            assert o.get("is_model_input_error") and "tau_ext" in o["msg"], f"{case}: {o}"
            continue
        assert o["kind"] == "SimulationError", f"{mode} {case}: {o}"
        if mode == "compiled":
            pattern = r"input is not finite: ref\[0\] \(\w+\) = nan"
        assert re.search(pattern, o["msg"]), f"{mode} {case}: {o['msg']}"
        assert re.search(r"^vsa2: simulation stopped at t = [0-9.e-]+ s, state \(q=", o["msg"]), o["msg"]
        assert t_bad <= o["time"] < t_bad + 2e-3, f"{mode} {case}: {o}"
        assert o["finite"] and o["n"] >= 1 and o["last_time"] <= o["time"], f"{mode} {case}: {o}"
        if t_bad > 0:  # the partial result holds the run up to the last accepted step before 0.1 s
            assert o["last_time"] >= 0.9 * t_bad, f"{mode} {case}: {o}"


@pytest.fixture(scope="module")
def vsa2():
    return generated.load("vsa2")


@pytest.mark.parametrize("kwargs, pattern", [
    (dict(timepts=[0.0, 0.5, 0.5, 1.0]), r"timepts must be strictly increasing: timepts\[2\] = 0.5 <= timepts\[1\]"),
    (dict(timepts=[0.0, 1.0, 0.5]), r"timepts must be strictly increasing"),
    (dict(timepts=[0.5]), r"timepts must hold at least two times"),
    (dict(timepts=[[0.0, 1.0]]), r"timepts must be a 1-D sequence"),
    (dict(timepts=["a", "b"]), r"timepts must be a 1-D sequence of numbers"),
    (dict(timepts=[-0.1, 0.5]), r"timepts\[0\] = -0.1 is before 0"),
    (dict(t_final=1.0, timepts=[0.0, 1.5]), r"timepts\[1\] = 1.5 is after t_final = 1"),
    (dict(t_final=np.nan), r"t_final must be a finite number > 0, got nan"),
    (dict(t_final=0.0), r"t_final must be a finite number > 0, got 0"),
    (dict(t_final=-1.0), r"t_final must be a finite number > 0"),
    (dict(t_final=None), r"give t_final"),
    (dict(t_final="1"), r"t_final must be a finite number > 0"),
    (dict(t_final=1e-4), r"t_final = 0.0001 s is shorter than one period"),
    (dict(t_final=1.0005), r"t_final = 1.0005 s is not a whole number of periods"),
    (dict(period=0.0), r"period must be a finite number > 0"),
    (dict(period=-1e-3), r"period must be a finite number > 0"),
    (dict(period=np.nan), r"period must be a finite number > 0"),
    (dict(mode="sampled", substeps=0), r"substeps must be an integer >= 1, got 0"),
    (dict(mode="sampled", substeps=1.5), r"substeps must be an integer >= 1, got 1.5"),
    (dict(mode="sampled", substeps="4"), r"substeps must be an integer >= 1"),
    (dict(atol=-1.0), r"atol must be a finite number > 0"),
    (dict(max_step=0.0), r"max_step must be > 0"),
    (dict(tau_ext=[np.nan]), r"tau_ext must be a number or a callable"),
])
def test_bad_arguments_are_refused_naming_the_argument(vsa2, kwargs, pattern):
    args = {"t_final": 1.0, "x0": NOMINAL, **kwargs}
    with pytest.raises(ModelInputError, match=pattern) as info:
        simulate(vsa2, **args)
    assert str(info.value).startswith("vsa2: ")


def test_compiled_substeps_and_period(vsa2):
    c = thesis_tracking(vsa2)
    for kw, pattern in ((dict(substeps=17), r"substeps.* 1\.\.16"), (dict(period=np.inf), r"period must be")):
        with pytest.raises(ModelInputError, match=pattern):
            simulate(vsa2, 0.5, matched_state(c), c, mode="compiled", **kw)


def test_x0_beyond_the_mechanical_range_names_the_limit():
    """The AwAS lever: theta_c < 0 would make r > r_0 (4.7). (The VSA-II stops are cases of the child above.)"""
    awas = generated.load("awas")
    x0 = np.array(awas.module.NOMINAL_STATE)
    x0[awas.module.STATE.index("theta_c")] = -1.0
    with pytest.raises(ModelInputError, match=r"awas: x0 is outside the mechanical range: lever r <= r_0, i\.e\. "
                                               r"theta_c >= 0 \(4\.7\) \(margin -[0-9.e-]+\) at x0 = \(") as info:
        simulate(awas, 0.5, x0, mode="sampled")
    assert "sigma > 0" not in str(info.value) and "r_0 - b theta_c > 0" not in str(info.value)


def test_controller_parameters_must_be_finite(vsa2):
    pv = vsa2.param_vector()
    pv[0] = np.nan
    with pytest.raises(ModelInputError, match=r"vsa2: parameter 'R_over_L' = nan is not finite"):
        FeedbackLinearization(vsa2, Logistic(), Constant(3.5), p=pv)


def test_a_valid_run_is_unchanged(vsa2):
    """The guards cost nothing in accuracy: the matched VSA-II start tracks q_d as before (1e-9 rad)."""
    c = thesis_tracking(vsa2)
    r = simulate(vsa2, 1.0, matched_state(c), c)
    assert np.abs(r["q"] - r["q_d"]).max() < 1e-8 and np.all(np.isfinite(r.inputs))


# ---------------------------------------------------------------------------------------------------- CLI


@pytest.fixture
def recorded(monkeypatch):
    """Replaces the scenario builders with one that records its call (nothing is simulated)."""
    calls = []
    for name, s in list(scenarios.SCENARIOS.items()):
        monkeypatch.setitem(scenarios.SCENARIOS, name, scenarios.Scenario(name, s.description,
                                                                          lambda n=name: calls.append(n)))
    return calls


def _unwritable(tmp_path: Path) -> Path:
    if os.geteuid() == 0:  # root ignores permission bits; sysfs refuses new entries even to root
        return Path("/sys/compliant-codegen-test-out")
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o500)
    return d


@pytest.mark.parametrize("where", ["file", "under_file", "unwritable"])
def test_cli_bad_out_fails_before_simulating(tmp_path, capsys, recorded, where):
    file = tmp_path / "a_file"
    file.write_text("x")
    out = {"file": file, "under_file": file / "sub", "unwritable": _unwritable(tmp_path)}[where]
    assert cli.main(["run", "vsa2_fbl_matched", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert recorded == [], "the scenario ran although --out is unusable"
    assert len(err.strip().splitlines()) == 1 and err.startswith("--out: ") and str(out) in err, err
    assert {"file": "is a file", "under_file": f"{file} is a file", "unwritable": "not writable"}[where] in err


def test_cli_unknown_scenario_is_one_line(capsys, recorded):
    assert cli.main(["run", "vsa2_fbl_matchd"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "unknown scenario 'vsa2_fbl_matchd'" in err
    assert "python -m runtime list" in err and "vsa2_fbl_matched" in err  # how to see the names; the close match


@pytest.mark.parametrize("exc", [
    ModelInputError("vsa2: x0 is outside the mechanical range"),
    SimulationError("vsa2: simulation stopped at t = 1 s", 1.0, NOMINAL, None),
    generated._support.EvaluationError("vsa2.fbl: the result u is not finite"),
    OSError(28, "No space left on device"),
])
def test_cli_library_errors_are_one_line_exit_1(tmp_path, capsys, monkeypatch, exc):
    def fail():
        raise exc

    monkeypatch.setitem(scenarios.SCENARIOS, "vsa2_fbl_matched",
                        scenarios.Scenario("vsa2_fbl_matched", "d", fail))
    argv = ["run", "vsa2_fbl_matched", "--no-plots", "--out", str(tmp_path)]
    assert cli.main(argv) == 1
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [f"vsa2_fbl_matched: {exc}"], err
    assert cli.main([*argv, "--debug"]) == 1
    assert "Traceback" in capsys.readouterr().err


def test_cli_process_exit_status(tmp_path):
    file = tmp_path / "a_file"
    file.write_text("x")
    for argv in (["run", "vsa2_fbl_matched", "--out", str(file)], ["run", "nope"]):
        proc = subprocess.run([sys.executable, "-m", "runtime", *argv], cwd=ROOT, capture_output=True, text=True,
                              timeout=60)
        assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr


if __name__ == "__main__":
    _child(sys.argv[1])
