"""The generated package: imports without sympy, rejects bad input clearly, never returns NaN."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from conftest import MODELS, ONE_DOF, ROOT, gen_module

import generated
from generated import _support, vsa2


def _run(code: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=ROOT, capture_output=True,
                          text=True, env={**os.environ, **(env or {})}, timeout=300)


def test_imports_and_evaluates_without_sympy():
    proc = _run(f"""
        import importlib, sys
        sys.modules["sympy"] = None  # any import of sympy now raises ImportError
        import numpy as np
        import generated
        for name in {MODELS!r}:
            mod = importlib.import_module("generated." + name)
            x = np.array(mod.NOMINAL_STATE)
            for backend in ("c", "casadi"):
                f = mod.load(backend)
                u = (f.fbl(x, np.zeros(len(mod.INPUT))) if "fbl" in mod.FUNCTIONS  # spatial arms: no FBL
                     else f.dynamics(x, np.zeros(len(mod.INPUT))))
                assert np.all(np.isfinite(u)), (name, backend, u)
        assert "sympy" not in [m.split(".")[0] for m in sys.modules if sys.modules[m] is not None]
        print("ok", generated.MODELS)
    """)
    assert proc.returncode == 0, proc.stderr
    assert "ok" in proc.stdout


def test_metadata_follows_public_conventions():
    assert generated.MODELS == MODELS
    states = {
        "saft": ("q", "theta", "dq", "dtheta"),
        "antagonistic": ("q", "theta1", "theta2", "dq", "dtheta1", "dtheta2"),
        "serial": ("q", "theta", "theta_c", "dq", "dtheta", "dtheta_c"),
    }
    inputs = {"saft": ("tau",), "antagonistic": ("tau1", "tau2"), "serial": ("tau", "tau_c")}
    for name in ONE_DOF:  # arms: tests/symbolic/test_arm_model.py
        mod = gen_module(name)
        assert mod.STATE == states[mod.TYPOLOGY]
        assert mod.INPUT == inputs[mod.TYPOLOGY]
        assert mod.OUTPUT == (("q",) if mod.TYPOLOGY == "saft" else ("q", "sigma"))
        assert set(mod.PARAMS) == set(mod.PARAM_INFO)
        assert all(tag in "TDAU" for _, tag, _ in mod.PARAM_INFO.values())
        assert mod.PARAMS["g0"] == 9.81


def test_parameters_match_parameters_md():
    assert vsa2.PARAMS["R_over_L"] == 1.75 and vsa2.PARAMS["k"] == 0.5 and vsa2.PARAMS["B"] == 7.3e-3
    assert vsa2.PARAM_INFO["m"][1] == "A"
    awas = gen_module("awas")
    assert awas.PARAMS["k_s"] == 1.7e4 and awas.PARAMS["r_0"] == 0.1
    assert abs(awas.PARAMS["b"] - 2e-3 / (2 * np.pi)) < 1e-18
    saft = gen_module("saft_elastic")
    assert saft.PARAMS["M"] == 8.333e-3 and saft.PARAMS["K"] == 0.1


@pytest.mark.parametrize("backend", ["c", "casadi"])
def test_bad_input_is_rejected_with_the_expected_order(backend):
    f = vsa2.load(backend)
    x = np.array(vsa2.NOMINAL_STATE)
    with pytest.raises(ValueError, match=r"vsa2.fbl: argument x must .* shape \(6,\) in the order \(q, theta1"):
        f.fbl(x[:4], np.zeros(2))
    with pytest.raises(ValueError, match=r"argument v .*\(v1, v2\)"):
        f.fbl(x, np.zeros(3))
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) 'K'.*R_over_L"):
        f.fbl(x, np.zeros(2), p={"K": 1.0})
    with pytest.raises(ValueError, match="must be numeric"):
        f.fbl(["a"] * 6, np.zeros(2))
    with pytest.raises(ValueError, match=r"shape \(N, 6\)"):
        f.batch("fbl", np.zeros((3, 5)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="no function 'nope'"):
        f.batch("nope", np.zeros((3, 6)))


@pytest.mark.parametrize("backend", ["c", "casadi"])
def test_fbl_at_singular_state_raises_never_nan(backend):
    f = vsa2.load(backend)
    x = np.array([0.3, 0.1, 0.1, 0.0, 0.0, 0.0])  # theta1 = theta2: A(x) singular (6.9)
    with pytest.raises(_support.CheckError, match=r"vsa2.fbl: decoupling matrix A\(x\) is singular.*theta1=0.1"):
        f.fbl(x, np.zeros(2))
    X = vsa2.sample_states(5)
    X[3] = x
    with pytest.raises(_support.CheckError, match="1 of 5 rows failed; first is row 3"):
        f.batch("fbl", X, np.zeros((5, 2)))
    # a regular state still works afterwards
    assert np.all(np.isfinite(f.fbl(np.array(vsa2.NOMINAL_STATE), np.zeros(2))))


@pytest.mark.parametrize("backend", ["c", "casadi"])
def test_non_finite_input_and_out_of_range_state_raise(backend):
    f = vsa2.load(backend)
    x = np.array(vsa2.NOMINAL_STATE)
    bad = x.copy()
    bad[3] = np.nan
    with pytest.raises(_support.EvaluationError, match=r"input is not finite: x\[3\] \(dq\) = nan"):
        f.dynamics(bad, np.zeros(2))
    beyond = np.array([0.0, -1.3, 1.0, 0.0, 0.0, 0.0])  # phi1 = 1.3 > phi_max = 1.2165 (VSA-II stop)
    with pytest.raises(_support.EvaluationError, match="not finite at x = .*outside the model's valid range"):
        f.stiffness(beyond)


def test_parameter_override_and_vector():
    f = vsa2.load("c")
    x = np.array(vsa2.NOMINAL_STATE)
    base = f.stiffness(x)
    assert abs(f.stiffness(x, p={"k": 1.0}) - 2 * base) < 1e-12  # sigma is linear in k
    pv = f.param_vector({"k": 1.0})
    assert abs(f.stiffness(x, p=pv) - 2 * base) < 1e-12
    assert f.stiffness(x) == base  # overrides do not stick
    with pytest.raises(ValueError, match="must be finite"):
        f.stiffness(x, p={"k": float("inf")})


def test_shapes_and_tau_ext():
    f = vsa2.load("c")
    x = np.array(vsa2.NOMINAL_STATE)
    assert f.decoupling_matrix(x).shape == (2, 2)
    assert f.stiffness_hessian(x).shape == (3, 3)
    assert isinstance(f.stiffness(x), float)
    dx0 = f.dynamics(x, np.zeros(2))
    dx1 = f.dynamics(x, np.zeros(2), tau_ext=0.5)
    assert abs((dx1 - dx0)[3] - 0.5 / vsa2.PARAMS["M"]) < 1e-12  # tau_ext enters the link equation
    assert np.allclose(f.dynamics(list(x), [0, 0], tau_ext=np.array([0.5])), dx1)
    out = f.fbl(x, np.zeros(2))
    out[:] = 99.0  # results are copies, not views of the internal buffers
    assert not np.allclose(f.fbl(x, np.zeros(2)), 99.0)


def test_falls_back_to_casadi_without_compiler(tmp_path):
    proc = _run("""
        import warnings, numpy as np
        from generated import awas
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            f = awas.load("c")
        assert f.backend == "casadi", f.backend
        messages = [str(x.message) for x in w]
        assert any("no_such_cc" in m and "casadi" in m for m in messages), messages
        print(f.fbl(np.array(awas.NOMINAL_STATE), np.zeros(2)))
    """, env={"CC": "no_such_cc", "COMPLIANT_BUILD_DIR": str(tmp_path)})
    assert proc.returncode == 0, proc.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.usefixtures("lane_free")  # a test of the cache: no batch
def test_corrupt_library_is_rebuilt_not_loaded(tmp_path):
    env = {"COMPLIANT_BUILD_DIR": str(tmp_path)}
    code = """
        import numpy as np
        from generated import saft_cubic, _support
        f = saft_cubic.load("c")
        print(_support.library_path(saft_cubic))
        print(f.fbl(np.array([0.1, 0.0, 0.0, 0.0]), np.array([1.0]))[0])
    """
    first = _run(code, env)
    assert first.returncode == 0, first.stderr
    lib = tmp_path / os.path.basename(first.stdout.split()[0])
    assert lib.exists() and lib.with_name(lib.name + ".sha256").exists()
    data = bytearray(lib.read_bytes())
    data[len(data) // 2: len(data) // 2 + 64] = b"\xff" * 64  # corrupt in place
    lib.write_bytes(bytes(data))
    second = _run(code, env)
    assert second.returncode == 0, second.stderr
    assert second.stdout == first.stdout  # same value: the library was rebuilt from source
    assert _support._sha256(lib) == lib.with_name(lib.name + ".sha256").read_text().strip()


def test_library_name_follows_the_source(tmp_path, monkeypatch):
    """A changed C source maps to a different library file: a stale build is never found."""
    import shutil
    import types

    pkg = tmp_path / "saft_elastic"
    shutil.copytree(ROOT / "generated" / "saft_elastic", pkg)
    fake = types.SimpleNamespace(MODEL="saft_elastic", __file__=str(pkg / "__init__.py"))
    before = _support.library_path(fake)
    assert before == _support.library_path(gen_module("saft_elastic")).with_name(before.name)
    (pkg / "saft_elastic.c").write_text((pkg / "saft_elastic.c").read_text() + "\n/* edit */\n")
    assert _support.library_path(fake) != before


def _rk4(f, x, dt, steps, p):
    u = np.zeros(len(f.module.INPUT))
    for _ in range(steps):
        k1 = f.dynamics(x, u, p=p)
        k2 = f.dynamics(x + dt / 2 * k1, u, p=p)
        k3 = f.dynamics(x + dt / 2 * k2, u, p=p)
        k4 = f.dynamics(x + dt * k3, u, p=p)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


@pytest.mark.parametrize("name", MODELS)
def test_energy_is_conserved_without_damping(name):
    mod = gen_module(name)
    f = mod.load("c")
    p = f.param_vector({k: 0.0 for k in mod.PARAMS if k.startswith("D_")})
    x0 = mod.sample_states(1, seed=11)[0]
    e0 = f.energy(x0, p=p).sum()
    scale = np.abs(f.energy(x0, p=p)).sum()
    x, drift = x0, 0.0
    # 0.2 s of free motion, checked along the way; the spatial arms' harmonic-drive stiffness (10^4 N m/rad, modes
    # near 10^3 rad/s) needs the smaller step for RK4's own energy error to stay below the tolerance
    dt = 1e-5 if "inverse_dynamics" in mod.FUNCTIONS else 2e-5
    for _ in range(10):
        x = _rk4(f, x, dt, round(0.02 / dt), p)
        drift = max(drift, abs(f.energy(x, p=p).sum() - e0) / scale)
    assert np.linalg.norm(x - x0) > 1e-3  # it did move
    assert drift < 1e-9, drift
    # with damping the energy decreases
    pd = f.param_vector({k: 1e-2 for k in mod.PARAMS if k.startswith("D_")})
    assert f.energy(_rk4(f, x0, 2e-5, 2000, pd), p=pd).sum() < e0
