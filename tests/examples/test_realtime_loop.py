"""examples/realtime_loop.c: a user's 1 kHz C loop that includes generated/vsa2/vsa2.h, compiled and run."""

from __future__ import annotations

import math
import os
import shutil
import subprocess

import numpy as np
import pytest

from conftest import ROOT
from generated import vsa2
from runtime import FeedbackLinearization, Logistic, StiffWhenSlow, simulate


def _compiler() -> str:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        pytest.fail("no C compiler: the C example needs cc (or $CC), as the generated C backend does")
    return cc


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    exe = tmp_path_factory.mktemp("rt") / "realtime_loop"
    src = ROOT / "generated" / "vsa2"
    build = subprocess.run([_compiler(), "-O2", "-std=c99", "-Wall", "-Werror", "-I", str(src),
                            str(ROOT / "examples" / "realtime_loop.c"), str(src / "vsa2.c"), "-lm", "-o", str(exe)],
                           capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    proc = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    out = {"param": {}, "sample": []}
    for line in proc.stdout.splitlines():
        key, *rest = line.split()
        if key == "param":
            out["param"][rest[0]] = float(rest[1])
        elif key == "sample":
            out["sample"].append([float(v) for v in rest])
        else:
            out[key] = [float(v) for v in rest]
    out["sample"] = np.array(out["sample"])
    return out


def test_parameters_are_the_generated_nominal_ones(run):
    assert run["param"] == vsa2.PARAMS


def test_reference_in_c_equals_the_runtime_reference(run):
    """The hand-written C derivatives of (6.16) against runtime.Logistic / StiffWhenSlow."""
    t, ref = run["sample"][:, 0], run["sample"][:, 8:]
    q_d = Logistic(0.0, math.pi / 2, 10.0, 4.0)
    sigma_d = StiffWhenSlow(q_d, sigma_init=3.5, c_sigma=0.5)
    expected = np.vstack([q_d.derivatives(t, 4), sigma_d.derivatives(t, 2)]).T
    scale = np.abs(expected).max(axis=0)  # polynomials in s, evaluated in different forms: rounding only
    assert np.all(np.abs(ref - expected) <= 1e-12 * scale)


def test_c_loop_tracks_and_equals_the_python_sampled_loop(run):
    """The same loop in Python (runtime.simulate, sampled mode: fbl_tracking through ctypes, held 1 ms,
    RK4 plant with 4 substeps) from the C program's x0 gives the same states to rounding; the error is the
    1 kHz sampling error, below 2e-3 rad (continuous mode tracks to 1e-12: test_tracking.py)."""
    f = vsa2.load()
    x0 = np.array(run["x0"])
    assert abs(f.stiffness(x0) - 3.5 / (1 + 0.5 * Logistic().derivatives(0.0, 1)[1])) < 1e-12
    q_d = Logistic(0.0, math.pi / 2, 10.0, 4.0)
    c = FeedbackLinearization(f, q_d, StiffWhenSlow(q_d, sigma_init=3.5, c_sigma=0.5),
                              position_poles=(-1, -1, -10, -10), stiffness_poles=(-10, -10))
    r = simulate(f, 5.0, x0, c, mode="sampled", period=1e-3, substeps=4)
    idx = np.rint(run["sample"][:, 0] / 1e-3).astype(int)
    assert np.allclose(run["sample"][:, 1:7], r.states[idx], rtol=0, atol=1e-9)
    err_q = np.abs(r.outputs[:, 0] - r["q_d"]).max()
    assert run["max_error_q"][0] == pytest.approx(err_q, rel=1e-5)
    assert run["periods"][0] == 5000
    assert 0 < run["max_error_q"][0] < 2e-3
    assert run["max_error_sigma"][0] < 5e-3
