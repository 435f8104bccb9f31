"""`codegen export fmu`: the FMUs of the generated C, checked with fmpy (validation, simulation, rebuild from
sources/) against runtime.simulate and the scenarios. The FMUs are built once per module (vsa2 plant, vsa2 with
fbl_tracking, saft_elastic with pd_regulator and the residual, twice: the archive must be byte-identical)."""

from __future__ import annotations

import shutil
import struct
import zipfile

import numpy as np
import pytest

import generated
from runtime.collision import MomentumResidual
from runtime.controllers import matched_state, thesis_tracking
from runtime.scenarios.tracking import vsa2_fbl_sampled
from runtime.simulate import simulate
from symbolic import cli
from symbolic.export import ExportError, export_fmu, fmu_files
from symbolic.export.fmu import unit_name

fmpy = pytest.importorskip("fmpy")
from fmpy.model_description import read_model_description  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

VSA2 = generated.load("vsa2")
MOD = VSA2.module


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    return tmp_path_factory.mktemp("fmu")


@pytest.fixture(scope="module")
def plant(out):
    return export_fmu("vsa2", out).path


@pytest.fixture(scope="module")
def tracking(out):
    return export_fmu("vsa2", out, "fbl_tracking").path


@pytest.fixture(scope="module")
def pd_residual(out):
    first = export_fmu("saft_elastic", out / "a", "pd_regulator", residual=True).path
    second = export_fmu("saft_elastic", out / "b", "pd_regulator", residual=True).path
    return first, second


def _inputs(times, **columns) -> np.ndarray:
    sig = np.zeros(len(times), dtype=[("time", float)] + [(k, float) for k in columns])
    sig["time"] = times
    for k, v in columns.items():
        sig[k] = v
    return sig


def _states(result, mod=MOD) -> np.ndarray:
    return np.stack([result[s] for s in mod.STATE], axis=1)


# ------------------------------------------------------------------------------------- description, layout


def test_fmpy_validation_passes(plant, tracking, pd_residual):
    for path in (plant, tracking, pd_residual[0]):
        assert validate_fmu(str(path)) == [], path.name


def test_layout_sources_and_deterministic_archive(plant, pd_residual):
    with zipfile.ZipFile(plant) as zf:
        names = sorted(zf.namelist())
        assert names == ["binaries/linux64/vsa2.so", "modelDescription.xml", "sources/LICENSE_fmi2_headers.txt",
                         "sources/fmi2FunctionTypes.h", "sources/fmi2Functions.h", "sources/fmi2TypesPlatform.h",
                         "sources/vsa2.c", "sources/vsa2.h", "sources/vsa2_fmi2.c"]
        src = generated.load("vsa2").module.__file__.rsplit("/", 1)[0]
        assert zf.read("sources/vsa2.c") == open(f"{src}/vsa2.c", "rb").read()
        assert {i.date_time for i in zf.infolist()} == {(1980, 1, 1, 0, 0, 0)}
        wrapper = zf.read("sources/vsa2_fmi2.c").decode()
        assert '#include "vsa2.c"' in wrapper and "Python" not in wrapper
    md = read_model_description(str(plant))
    assert md.modelExchange is not None and md.coSimulation is not None
    assert md.buildConfigurations[0].sourceFileSets[0].sourceFiles == ["vsa2_fmi2.c"]
    first, second = pd_residual  # two exports of the same FMU: the same bytes, binary included
    assert first.read_bytes() == second.read_bytes()
    md = read_model_description(str(first))
    assert md.modelExchange is None and md.coSimulation is not None  # the residual is discrete: CS only


def test_parameter_starts_equal_params_bit_for_bit(plant, tracking):
    for path in (plant, tracking):
        md = read_model_description(str(path))
        by_name = {v.name: v for v in md.modelVariables}
        for name, value in MOD.PARAMS.items():
            v = by_name[name]
            assert v.causality == "parameter" and v.variability == "fixed"
            assert struct.pack("<d", float(v.start)) == struct.pack("<d", value), name
            unit, tag, note = MOD.PARAM_INFO[name]
            assert (v.unit or "") == unit_name(unit) and v.description.startswith(f"{tag}: {note}")
            bound = MOD.PARAM_BOUNDS.get(name)
            assert (v.min == "0.0") == (bound == ">="), name
            if bound in (">", "!="):
                assert v.description.endswith(f"must be {bound} 0")
    # the binary's own start values (its C table) read back through fmi2GetReal, before initialization
    md = read_model_description(str(plant))
    fmu = fmpy.instantiate_fmu(fmpy.extract(str(plant)), md, "CoSimulation")
    refs = [v.valueReference for v in md.modelVariables if v.name in MOD.PARAMS]
    got = fmu.getReal(refs)
    fmu.freeInstance()
    assert struct.pack(f"<{len(got)}d", *got) == struct.pack(f"<{len(got)}d", *MOD.PARAMS.values())


# ------------------------------------------------------------------------------------------------- plant


def test_cosimulation_plant_equals_sampled_simulate(plant):
    """CS of vsa2 under given torques and tau_ext against simulate(mode="sampled"): the same rk4 substeps."""
    period, substeps, t_final = 1e-3, 4, 2.0
    times = np.arange(round(t_final / period) + 1) * period
    U = np.stack([0.05 * np.sin(3 * times), -0.04 * np.cos(2 * times)], axis=1)
    res = fmpy.simulate_fmu(str(plant), fmi_type="CoSimulation", stop_time=t_final, output_interval=period,
                            input=_inputs(times, tau1=U[:, 0], tau2=U[:, 1], tau_ext=0.01),
                            start_values={"fmu_max_step": period / substeps},
                            output=[*MOD.STATE, "y_q", "y_sigma"])
    ref = simulate(VSA2, t_final, MOD.NOMINAL_STATE, lambda t, x: U[round(t / period)], mode="sampled",
                   period=period, substeps=substeps, tau_ext=0.01)
    assert np.array_equal(res["time"], ref.time)
    err = np.abs(_states(res) - ref.states).max()
    assert err < 1e-9, err  # about 2e-14: the substep h / 4 of fmpy's step (k+1)h - kh, 1 ulp from simulate's
    assert np.abs(np.stack([res["y_q"], res["y_sigma"]], 1) - ref.outputs).max() < 1e-9


def test_model_exchange_plant_under_cvode_against_continuous_simulate(plant):
    """ME of vsa2 under fmpy's CVode (BDF, rtol = atol = 1e-12) against simulate's DOP853 at 1e-12. Constant
    inputs: fmpy holds ME inputs between communication points. The motors (B = 7.3e-3 kg m^2) are the fast modes:
    CVode's local error control leaves them at about 1e-8 rad/s globally, q at about 1e-11 rad."""
    u, tau_ext, t_final = (0.03, -0.02), 0.01, 2.0
    res = fmpy.simulate_fmu(str(plant), fmi_type="ModelExchange", stop_time=t_final, output_interval=0.01,
                            relative_tolerance=1e-12, output=list(MOD.STATE),
                            start_values={"tau1": u[0], "tau2": u[1], "tau_ext": tau_ext})
    ref = simulate(VSA2, t_final, MOD.NOMINAL_STATE, lambda t, x: np.array(u), tau_ext=tau_ext, period=0.01)
    X = _states(res)
    assert np.abs(X - ref.states).max() < 5e-8
    assert np.abs(X[:, 0] - ref.states[:, 0]).max() < 1e-10
    assert np.abs(X[-1] - X[0]).max() > 0.1  # it moved


def test_rebuilt_from_sources_gives_the_same_result(plant, tmp_path):
    """fmpy rebuilds the binary from sources/ alone (CMake, its own flags) and gets the same trajectory."""
    from fmpy.build import build_platform_binary

    if shutil.which("cmake") is None:
        pytest.fail("cmake is needed to rebuild the FMU from its sources (fmpy.build uses it)")
    unzipped = tmp_path / "vsa2"
    with zipfile.ZipFile(plant) as zf:
        zf.extractall(unzipped)
    (unzipped / "binaries/linux64/vsa2.so").unlink()
    build_platform_binary(unzipped)
    assert (unzipped / "binaries/linux64/vsa2.so").is_file()
    args = dict(fmi_type="CoSimulation", stop_time=0.5, start_values={"tau1": 0.03, "tau_ext": 0.01},
                output=list(MOD.STATE))
    a, b = fmpy.simulate_fmu(str(plant), **args), fmpy.simulate_fmu(str(unzipped), **args)
    assert np.abs(_states(a) - _states(b)).max() <= 1e-14
    assert np.abs(_states(a)[-1] - _states(a)[0]).max() > 1e-3


def test_directional_derivatives_equal_the_generated_jacobians(plant, tracking):
    """fmi2GetDirectionalDerivative of the vsa2 plant (ME and CS) at a state and input: the Jacobian of
    (der(x), y) in (x, u), column by column, equals dynamics_jacobian and [outputs_jacobian | 0]; a combined
    direction is J v; tau_ext as a known is refused (fmi2Error, logged). The closed loop provides none."""
    from fmpy.fmi1 import FMICallException

    md = read_model_description(str(plant))
    assert md.modelExchange.providesDirectionalDerivative and md.coSimulation.providesDirectionalDerivative
    assert not read_model_description(str(tracking)).coSimulation.providesDirectionalDerivative
    ref = {v.name: v.valueReference for v in md.modelVariables}
    states, inputs = [ref[s] for s in MOD.STATE], [ref[u] for u in MOD.INPUT]
    derivs, outputs = [ref[f"der({s})"] for s in MOD.STATE], [ref[f"y_{y}"] for y in MOD.OUTPUT]
    knowns = {ref[s] for s in (*MOD.STATE, *MOD.INPUT, *MOD.EXTERNAL)}
    for unknown in md.derivatives + md.outputs:  # the ModelStructure's dependencies: states (and inputs)
        deps = {v.valueReference for v in unknown.dependencies}
        assert deps == (knowns if unknown.variable.name.startswith("der(") else set(states))
    x = np.array(MOD.NOMINAL_STATE) + [0.3, 0.1, -0.05, 0.4, -0.2, 0.1]
    u, tau_ext = np.array([0.03, -0.02]), 0.01
    J = np.vstack([VSA2.dynamics_jacobian(x, u, tau_ext=tau_ext),
                   np.hstack([VSA2.outputs_jacobian(x), np.zeros((len(MOD.OUTPUT), len(u)))])])
    assert np.abs(J).max() > 1 and np.count_nonzero(J[:len(x), len(x):]) > 0  # not a trivial Jacobian
    messages = []
    unzipped = fmpy.extract(str(plant))
    for kind in ("ModelExchange", "CoSimulation"):
        fmu = fmpy.instantiate_fmu(unzipped, md, kind, logger=lambda e, n, st, c, m: messages.append(m.decode()))
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.setReal(states + inputs + [ref["tau_ext"]], [*x, *u, tau_ext])
        fmu.exitInitializationMode()
        got = np.array([fmu.getDirectionalDerivative(derivs + outputs, [k], [1.0])
                        for k in states + inputs]).T
        assert np.abs(got - J).max() <= 1e-12 * np.abs(J).max(), (kind, np.abs(got - J).max())
        v = np.linspace(-1.0, 2.0, len(x) + len(u))
        combined = fmu.getDirectionalDerivative(outputs[::-1] + derivs, states + inputs, list(v))
        assert np.allclose(combined, np.concatenate([(J @ v)[len(x):][::-1], (J @ v)[:len(x)]]),
                           rtol=1e-12, atol=1e-12)
        with pytest.raises(FMICallException, match="fmi2GetDirectionalDerivative failed with status 3"):
            fmu.getDirectionalDerivative(derivs, [states[0], ref["tau_ext"]], [1.0, 1.0])
        fmu.freeInstance()
    assert any("known tau_ext is refused: no derivative in the external inputs" in m for m in messages), messages


# -------------------------------------------------------------------------------------------- closed loop


def _tracking_run(path, times, controller, x0, **start):
    mod = MOD
    table = controller.reference(times)
    res = fmpy.simulate_fmu(str(path), fmi_type="CoSimulation", stop_time=times[-1], output_interval=1e-3,
                            input=_inputs(times, **{n: table[:, j] for j, n in enumerate(mod.REFERENCE)},
                                          tau_ext=0.0),
                            start_values={"fmu_max_step": 2.5e-4, **dict(zip(mod.STATE, x0)), **start},
                            output=[*mod.STATE, *mod.INPUT])
    return _states(res), np.stack([res[u] for u in mod.INPUT], 1)


def test_closed_loop_fbl_tracking_reproduces_the_vsa2_sampled_scenario(tracking):
    """vsa2 + fbl_tracking (the FMU's default gains are the thesis poles) against vsa2_fbl_sampled (1 kHz, 4
    substeps) and the compiled rollout: the torque output at t_k+1 is the one held over [t_k, t_k+1)."""
    ref = vsa2_fbl_sampled()
    c = thesis_tracking(VSA2)
    X, U = _tracking_run(tracking, ref.time, c, ref.states[0])
    assert np.abs(X - ref.states).max() < 1e-9
    assert np.abs(U[1:] - ref.inputs[:-1]).max() < 1e-9
    compiled = simulate(VSA2, 5.0, ref.states[0], c, mode="compiled", period=1e-3, substeps=4)
    assert np.abs(X - compiled.states).max() < 1e-9
    assert np.abs(X[:, 0] - c.reference(ref.time)[:, 0]).max() < 2e-3  # and it tracks


def test_closed_loop_torque_limit_clips_as_simulate(tracking):
    c = thesis_tracking(VSA2)
    times = np.arange(1001) * 1e-3
    x0 = matched_state(c, offset=[0.2, 0, 0, 0, 0.05, 0])  # an initial error: large torques at first
    X, U = _tracking_run(tracking, times, c, x0, tau1_max=0.05, tau2_max=0.05)
    ref = simulate(VSA2, 1.0, x0, c, mode="sampled", period=1e-3, substeps=4, torque_limit=0.05)
    assert ref.info["saturation"]["samples"] > 10
    assert np.abs(X - ref.states).max() < 1e-9 and np.abs(U).max() <= 0.05


def test_pd_regulator_with_residual_equals_python(pd_residual):
    """saft_elastic + pd_regulator with the discrete momentum residual (co-simulation only) against simulate
    (sampled) and runtime.collision.MomentumResidual along the same states: r_k = K_I (p(x_k) - rho_k)."""
    f = generated.load("saft_elastic")
    mod = f.module
    period, t_final, tau_ext, K_I = 1e-3, 1.0, 0.02, 50.0
    x0 = np.array(mod.NOMINAL_STATE)
    times = np.arange(round(t_final / period) + 1) * period
    pd = np.array([0.5, 10.0, 1.0])  # q_d, then the FMU's default K_P, K_D
    res = fmpy.simulate_fmu(str(pd_residual[0]), stop_time=t_final, output_interval=period,
                            input=_inputs(times, q_d=pd[0], tau_ext=tau_ext), start_values={"K_I": K_I},
                            output=[*mod.STATE, "r"])
    ref = simulate(f, t_final, x0, lambda t, x: f.pd_regulator(x, pd), mode="sampled", period=period,
                   tau_ext=tau_ext)
    assert np.abs(_states(res, mod) - ref.states).max() < 1e-9
    residual = MomentumResidual(f, K_I, period)
    residual.reset(x0)
    r = []
    for x, u in zip(ref.states, ref.inputs):
        r.append(residual.value(x))
        residual.update(x, u)
    assert np.abs(res["r"] - np.array(r)).max() < 1e-9
    assert abs(res["r"][-1] - tau_ext) < 1e-3  # r follows tau_ext (K_I = 50 /s, 1 s)


# -------------------------------------------------------------------------------------------------- errors


def test_bad_requests_are_refused_clearly(tmp_path, monkeypatch, capsys):
    with pytest.raises(ExportError, match="unknown model 'nosuch'; the built-in models: .*vsa2"):
        fmu_files("nosuch")
    with pytest.raises(ExportError, match="unknown controller 'lqr'"):
        fmu_files("vsa2", "lqr")
    assert cli.main(["export", "fmu", "vsa2", "--controller", "pd_regulator", "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "vsa2 has no pd_regulator" in err and "fbl_tracking, gravity_cancellation" in err
    monkeypatch.setenv("CC", "no-such-compiler")
    with pytest.raises(ExportError, match="C compiler 'no-such-compiler'"):
        export_fmu("saft_elastic", tmp_path)
    monkeypatch.setenv("CC", "false")  # a compiler that fails
    with pytest.raises(ExportError, match="compiling the FMU failed"):
        export_fmu("saft_elastic", tmp_path)
    assert list(tmp_path.iterdir()) == []  # nothing written, no temporary left


def test_runtime_errors_name_the_function_status_and_time(plant):
    messages = []

    def logger(env, name, status, category, message):
        messages.append(message.decode())

    from fmpy.fmi1 import FMICallException

    with pytest.raises(FMICallException, match="fmi2ExitInitializationMode failed with status 3"):
        fmpy.simulate_fmu(str(plant), fmi_type="CoSimulation", stop_time=0.1, start_values={"k": -1.0},
                          logger=logger)
    assert any("parameter k = -1 must be > 0" in m for m in messages), messages
    messages.clear()
    times = np.array([0.0, 0.05, 0.05, 0.1])
    with pytest.raises(FMICallException, match="fmi2DoStep failed with status 3"):
        fmpy.simulate_fmu(str(plant), fmi_type="CoSimulation", stop_time=0.1, logger=logger,
                          input=_inputs(times, tau1=[0.0, 0.0, np.nan, np.nan], tau2=0.0, tau_ext=0.0))
    assert any("vsa2_rk4 failed at t = 0.05" in m and "status -2: an input or a parameter is not finite" in m
               for m in messages), messages


def test_memory_goes_through_the_environments_callbacks(plant, tmp_path):
    """FMI 2.0 (2.1.5): the FMU allocates with the environment's allocateMemory and frees with its freeMemory (the
    instance and a saved FMU state), not with the C library's behind the environment's back."""
    import ctypes

    from fmpy import extract
    from fmpy.fmi2 import FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions

    libc = ctypes.CDLL(None)
    libc.calloc.restype, libc.calloc.argtypes = ctypes.c_void_p, [ctypes.c_size_t, ctypes.c_size_t]
    libc.free.argtypes = [ctypes.c_void_p]
    counts = {"allocate": 0, "free": 0}

    def allocate(n, size):
        counts["allocate"] += 1
        return libc.calloc(n, size)

    def release(ptr):
        counts["free"] += 1
        libc.free(ptr)

    cb = fmi2CallbackFunctions()
    cb.allocateMemory, cb.freeMemory = fmi2CallbackAllocateMemoryTYPE(allocate), fmi2CallbackFreeMemoryTYPE(release)
    md = read_model_description(str(plant))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(plant), str(tmp_path / "x")),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="memory")
    fmu.instantiate(callbacks=cb)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    state = fmu.getFMUstate()
    fmu.doStep(0.0, 1e-3)
    fmu.setFMUstate(state)
    fmu.freeFMUstate(state)
    assert counts == {"allocate": 2, "free": 1}
    fmu.terminate()
    fmu.freeInstance()
    assert counts == {"allocate": 2, "free": 2}


def test_model_exchange_closed_loop_evaluates_the_controller_continuously(tmp_path):
    """saft_elastic + pd_regulator in model exchange (constant set-point: fmpy holds ME inputs between
    communication points) against simulate's continuous mode with the same controller."""
    f = generated.load("saft_elastic")
    mod = f.module
    path = export_fmu("saft_elastic", tmp_path, "pd_regulator").path
    pd = np.array([0.5, 10.0, 1.0])
    res = fmpy.simulate_fmu(str(path), fmi_type="ModelExchange", stop_time=2.0, output_interval=0.01,
                            relative_tolerance=1e-12, start_values={"q_d": pd[0]}, output=[*mod.STATE, "tau"])
    ref = simulate(f, 2.0, mod.NOMINAL_STATE, lambda t, x: f.pd_regulator(x, pd), period=0.01)
    assert np.abs(_states(res, mod) - ref.states).max() < 1e-7
    assert np.abs(res["tau"] - ref.inputs[:, 0]).max() < 1e-6
    assert res["q"][-1] - ref.states[0, 0] > 0.01  # it moves towards q_d


def test_gravity_cancellation_newton_warm_start_equals_python(tmp_path):
    """vsa2 + gravity_cancellation (Newton from the previous solution, as the Python module) sampled at 1 kHz
    against simulate(mode="sampled") with f.gravity_cancellation, u0 = holding torques + sines."""
    from runtime.controllers import holding_torques

    path = export_fmu("vsa2", tmp_path, "gravity_cancellation").path
    x0 = np.array(MOD.NOMINAL_STATE)
    times = np.arange(2001) * 1e-3
    s2, s3 = 0.05 * np.sin(2 * times), 0.02 * np.sin(3 * times)
    U0 = holding_torques(VSA2, x0) + np.stack([s2 + s3, s2 - s3], axis=1)
    res = fmpy.simulate_fmu(str(path), fmi_type="CoSimulation", stop_time=2.0, output_interval=1e-3,
                            input=_inputs(times, tau1_0=U0[:, 0], tau2_0=U0[:, 1], tau_ext=0.0),
                            start_values={"fmu_max_step": 2.5e-4}, output=list(MOD.STATE))
    ref = simulate(VSA2, 2.0, x0, lambda t, x: VSA2.gravity_cancellation(x, U0[round(t / 1e-3)])[0],
                   mode="sampled", period=1e-3, substeps=4)
    X = _states(res)
    assert np.abs(X - ref.states).max() < 1e-9  # about 3e-14
    assert np.ptp(X[:, 0]) > 0.3
