"""The manual's "Define your own actuator" (docs/guide/own-actuator.md): examples/my_models.py through the CLI into
a package of one's own."""

from __future__ import annotations

import math
import os
import re
import shlex
import subprocess
import sys
import textwrap

import pytest

from conftest import ROOT

MODELS_FILE = ROOT / "examples" / "my_models.py"
PAGE = ROOT / "docs" / "guide" / "own-actuator.md"  # the manual's page (the README before issue 27)


def _readme_command(prefix: str) -> list[str]:
    """The manual's command line that starts with `prefix` (so the manual shows what is tested)."""
    lines = [ln.strip() for ln in PAGE.read_text().splitlines() if ln.strip().startswith(prefix)]
    assert lines, f"{PAGE.name} has no command starting with {prefix!r}"
    return shlex.split(lines[0])


def test_readme_quotes_the_example_file():
    code = MODELS_FILE.read_text()
    body = code[code.index("import sympy"):].strip()
    assert body in PAGE.read_text(), f"{PAGE.name} must quote examples/my_models.py verbatim"


@pytest.fixture(scope="module")
def package(tmp_path_factory):
    """Run the manual's generate command, with --out redirected into a temporary directory."""
    tmp = tmp_path_factory.mktemp("user")
    cmd = _readme_command(".venv/bin/python codegen.py generate --models-file")
    assert cmd[cmd.index("--models-file") + 1] == "examples/my_models.py"
    cmd[0], cmd[cmd.index("--out") + 1] = sys.executable, str(tmp / "my_controllers")
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "1 generated" in proc.stdout
    return tmp


def test_readme_usage_line_runs(package):
    cmd = _readme_command('.venv/bin/python -c "from my_controllers')
    proc = subprocess.run([sys.executable, *cmd[1:]], cwd=package, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "fbl([0.1, 0, 0, 0], [0.0])" in cmd[-1]  # the input the closed form below is for
    printed = float(proc.stdout.strip().strip("[]"))
    # by hand for the SAFT (3.2)-(3.3) at rest at q = 0.1 = phi with v = 0: u = -b M B / sigma, A = sigma/(M B),
    # b = (-D_q dddq - (sigma + g') ddq + sigma tau_e / B) / M, ddq = -(tau_e + g)/M, dddq = -D_q ddq / M
    M, B, D_q, K, a, mgd, phi = 8.333e-3, 0.05, 1e-4, 0.1, 3.0, 0.1 * 9.81 * 0.25, 0.1
    tau_e, sigma, g, dg = K / a * math.sinh(a * phi), K * math.cosh(a * phi), mgd * math.sin(0.1), mgd * math.cos(0.1)
    ddq = -(tau_e + g) / M
    b = (-D_q * (-D_q * ddq / M) - (sigma + dg) * ddq + sigma * tau_e / B) / M
    assert printed == pytest.approx(-b * M * B / sigma, rel=1e-6)


def test_generated_functions_without_sympy(package):
    """Both backends, sympy blocked: the stiffness is K cosh(a phi), fbl gives q'''' = v through b + A u,
    the closed-form gravity-free state satisfies (7.21), C and casadi agree, PARAM_INFO carries the file's
    units and tags, and runtime.simulate tracks with it."""
    code = textwrap.dedent("""
        import sys
        import numpy as np
        sys.modules["sympy"] = None
        from my_controllers import saft_exp as mod
        P = mod.PARAMS
        assert mod.PARAM_INFO["a"] == ("1/rad", "U", "growth rate of the stiffness with the deflection")
        assert mod.PARAM_INFO["M"][:2] == ("kg m^2", "T")
        c, cas = mod.load("c"), mod.load("casadi")
        assert c.backend == "c" and cas.backend == "casadi"
        def tau_e(phi):
            return P["K"] / P["a"] * np.sinh(P["a"] * phi)
        for x in mod.sample_states(50, seed=4):
            phi = x[0] - x[1]
            sigma = P["K"] * np.cosh(P["a"] * phi)
            for f in (c, cas):
                assert abs(f.stiffness(x) - sigma) <= 1e-12 * sigma
                v = np.array([0.7])
                u = f.fbl(x, v)
                A, b = f.decoupling_matrix(x)[0, 0], f.drift(x)[0]
                assert abs(A - sigma / (P["M"] * P["B"])) <= 1e-12 * A
                assert abs(b + A * u[0] - v[0]) <= 1e-9 * max(1.0, abs(b))
            assert np.allclose(c.fbl(x, v), cas.fbl(x, v), rtol=1e-12, atol=1e-12)
            x0, info = c.gravity_free_state(x)
            g = P["m"] * P["g0"] * P["d"] * np.sin(x[0])
            assert abs(tau_e(x0[0] - x0[1]) - (tau_e(phi) + g)) <= 1e-10 * max(1.0, abs(g))  # (7.21)
            assert info["iterations"] == 0  # closed form: no Newton
        # the runtime takes the user model like a built-in one: continuous-time tracking is exact
        from runtime import FeedbackLinearization, Logistic, matched_state, simulate
        ctrl = FeedbackLinearization(c, Logistic(0.0, 0.5, 10.0, 4.0), position_poles=(-1, -1, -10, -10))
        r = simulate(c, 5.0, matched_state(ctrl), ctrl)
        assert np.abs(r["y_q"] - r["q_d"]).max() < 1e-9
        print("ok")
    """)
    proc = subprocess.run([sys.executable, "-c", code], cwd=package, capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(package)}, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "ok"


def test_check_accepts_the_generated_package(package):
    proc = subprocess.run([sys.executable, "codegen.py", "check", "--models-file", str(MODELS_FILE),
                           "--out", str(package / "my_controllers")], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_unsupported_function_is_a_clear_error(tmp_path):
    """A model the backends cannot print (asinh) fails with exit 1 and names the node, not a traceback."""
    text = MODELS_FILE.read_text()
    bad = re.sub(r"inverse=.*\n", "inverse=sp.asinh(a * TAU / K) / a,\n", text)
    assert bad != text
    (tmp_path / "bad_models.py").write_text(bad)
    proc = subprocess.run([sys.executable, "codegen.py", "generate", "--models-file", str(tmp_path / "bad_models.py"),
                           "--out", str(tmp_path / "out")], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1
    assert "asinh" in proc.stderr and "Traceback" not in proc.stderr
