"""Reliability of the chapter-9 stiffness estimators, C (runtime/c/estimator.c via runtime/c_estimator.py) and
Python (runtime/estimation.py, runtime/stiffness_estimation.py): sizes are refused without overflow before
anything is written, an update whose inputs or results are not finite is refused and leaves the state
bit-for-bit as it was (the same samples refused in C and in Python), run() reports the failing sample with
the rows before it, and the C sources compile warning-free."""

from __future__ import annotations

import ctypes
import dataclasses
import os
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import generated
from runtime import c_estimator as ce
from runtime.estimation import RLS, EstimatorError, FlexibilityResidual, KinematicKalmanFilter, SecondOrderResidual
from runtime.stiffness_estimation import EstimatorSettings, StiffnessEstimator

ROOT = Path(__file__).resolve().parents[2]
COUNTS = {"vsa2": {"q": 4096, "theta1": 4096, "theta2": 4096},
          "awas": {"q": 4096, "theta": 4096, "theta_c": 4096}}
HUGE = 2**30 + 1  # 4 * HUGE wraps a 32-bit int to 4: it passed the old n m <= 32 check


def stream(name: str, N: int = 300):
    """A smooth motion with deflections of a few hundredths of a rad and moderate torques (no physics needed
    here: only what is refused and what is kept)."""
    t = np.arange(N) * 1e-3
    q = 0.3 * np.sin(2 * np.pi * t)
    if name == "vsa2":
        Z = np.stack([q, q - 0.05 * np.sin(9 * t) - 0.02, q + 0.04 * np.cos(7 * t) + 0.02], axis=1)
        TAU = np.stack([0.5 * np.sin(5 * t), -0.4 * np.cos(3 * t)], axis=1)
    else:
        Z = np.stack([q, q - 0.03 * np.sin(9 * t) - 0.01, 0.5 + 0.2 * t], axis=1)
        TAU = np.stack([0.5 * np.sin(5 * t), 0.1 * np.cos(3 * t)], axis=1)
    return Z, TAU


def estimators(name: str, mode: str = "residual"):
    fns = generated.load(name)
    return StiffnessEstimator(fns, COUNTS[name], mode=mode), ce.CStiffnessEstimator(fns, COUNTS[name], mode=mode)


def snapshot(obj):
    """Everything an estimator holds, recursively, as plain values to compare bit-for-bit (arrays as bytes)."""
    if isinstance(obj, ce.CStiffnessEstimator):
        return bytes(obj._st), obj._io_np[ce.IO_OUT:].tobytes()  # the state and the outputs (not the input slots)
    if isinstance(obj, (ctypes.Structure, ctypes.Array)):
        return bytes(obj)
    if isinstance(obj, np.ndarray):
        return obj.dtype.str, obj.shape, obj.tobytes()
    if isinstance(obj, float):
        return float(obj).hex()
    if isinstance(obj, (list, tuple)):
        return [snapshot(v) for v in obj]
    if hasattr(obj, "__dict__") and not isinstance(obj, type):
        return {k: snapshot(v) for k, v in vars(obj).items() if k not in ("fns", "settings", "p")}
    return obj


def run_isolated(code: str, timeout: float = 60) -> subprocess.CompletedProcess:
    """Run `code` in a fresh interpreter (a crash or an out-of-bounds write must not take pytest down),
    with 3 GiB of address space so that a runaway allocation fails instead of swapping the machine."""
    prelude = "import resource; resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))\n"
    ce.load_library()  # build (or check) the cached library here, not under the limit
    return subprocess.run([sys.executable, "-c", prelude + textwrap.dedent(code)], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


# ------------------------------------------------------------------------------------------------ sizes


def test_huge_and_negative_orders_are_refused_before_c():
    """n m = 4 (2^30 + 1) used to wrap to 4 in C and write 34 GB past the RLS (SIGSEGV); every order out of range
    is now refused by the binding with the quantity, the range and the fix, before any C call or allocation."""
    proc = run_isolated(f"""
        import dataclasses, generated
        from runtime import c_estimator as ce
        from runtime.estimation import EstimatorError
        from runtime.stiffness_estimation import EstimatorSettings
        cases = [("awas", dict(m={HUGE})), ("awas", dict(n=4, m=2**31 - 1)), ("vsa2", dict(m={HUGE})),
                 ("vsa2", dict(n={HUGE})), ("vsa2", dict(n=-3)), ("awas", dict(m=-1)), ("vsa2", dict(n=2**40))]
        for name, change in cases:
            settings = dataclasses.replace(EstimatorSettings(), **change)
            counts = dict.fromkeys(generated.load(name).module.STATE[:3], 4096)
            try:
                ce.CStiffnessEstimator(generated.load(name), counts, settings)
                print("ACCEPTED", name, change)
            except EstimatorError as exc:
                print("REFUSED", exc)
        for call in ("ce.separable_regressor(4, {HUGE}, 1.0, 0.1)", "ce.separable_derivatives(4, {HUGE}, [], 1.0, 0.1)",
                     "ce.odd_regressor(-5, 0.1)", "ce.CRLS({HUGE}, 1e6)", "ce.odd_derivatives(2**33, [], 0.1)"):
            try:
                eval(call)
                print("ACCEPTED", call)
            except EstimatorError as exc:
                print("REFUSED", exc)
    """)
    assert proc.returncode == 0, f"crashed (rc {proc.returncode}): {proc.stderr[-2000:]}"
    lines = proc.stdout.splitlines()
    assert len(lines) == 12 and not [line for line in lines if not line.startswith("REFUSED")], proc.stdout
    for line in lines[:7]:
        assert re.match(r"REFUSED (vsa2|awas): EstimatorSettings: ", line), line
    for line in lines:
        assert ("order" in line and ">= 1" in line) or ("too many RLS parameters" in line and "1 .. 32" in line
                                                        and "lower n" in line), line


def _c_config(**change):
    cfg = ce._Config(period=1e-3, K_I=300.0, n=4, m=3, P0=1e6, c=1e-5, use_factor=0, factor=1.0, V_a=10.0,
                     V_max=1e-5, V_min=1e-7, alpha=6.0, n_channels=3, n_transmissions=1, link=0, serial=1, theta_c=2)
    cfg.counts[0] = cfg.counts[1] = cfg.counts[2] = 4096.0
    cfg.motor[0], cfg.B[0] = 1, 0.01
    for k, v in change.items():
        setattr(cfg, k, v)
    return cfg


CONFIG_CASES = [  # est_config field change -> status (estimator.h)
    (dict(m=HUGE), "EST_ERR_PARAMS"), (dict(n=HUGE, m=4), "EST_ERR_PARAMS"), (dict(n=-1), "EST_ERR_N"),
    (dict(m=-(2**31)), "EST_ERR_M"), (dict(serial=0, m=HUGE), "EST_ERR_PARAMS"), (dict(serial=0, m=0), "EST_ERR_M"),
    (dict(n_channels=-1), "EST_ERR_CHANNELS"), (dict(n_channels=HUGE), "EST_ERR_CHANNELS"),
    (dict(n_transmissions=-1), "EST_ERR_TRANSMISSIONS"), (dict(n_transmissions=2**31 - 1), "EST_ERR_TRANSMISSIONS"),
    (dict(motor=(ce.c_int * 2)(-(2**31), 0)), "EST_ERR_MOTOR"), (dict(motor=(ce.c_int * 2)(HUGE, 0)), "EST_ERR_MOTOR"),
    (dict(link=-1), "EST_ERR_LINK"), (dict(theta_c=HUGE), "EST_ERR_THETA_C"), (dict(theta_c=-7), "EST_ERR_THETA_C"),
]
STATUS = {"EST_ERR_N": 12, "EST_ERR_M": 13, "EST_ERR_PARAMS": 14, "EST_ERR_CHANNELS": 23,
          "EST_ERR_TRANSMISSIONS": 25, "EST_ERR_MOTOR": 26, "EST_ERR_LINK": 29, "EST_ERR_THETA_C": 30}


def test_c_config_and_basis_sizes_are_checked_without_overflow():
    """est_init / est_config_check and the basis functions, called directly: every size or index out of range,
    huge or negative, gets its status and nothing is written (a crash fails the subprocess)."""
    proc = run_isolated(f"""
        import ctypes, sys
        from runtime import c_estimator as ce
        sys.path.insert(0, "tests/runtime")
        from test_estimator_reliability import CONFIG_CASES, _c_config
        lib = ce.load_library()
        st = ce._State()
        for change, _ in CONFIG_CASES:
            before = bytes(st)
            print(lib.est_init(ctypes.addressof(st), ctypes.addressof(_c_config(**change))), bytes(st) == before)
        F = (ctypes.c_double * 40)(*([7.0] * 40))
        out = (ctypes.c_double * 4)(*([7.0] * 4))
        for call in (lambda: lib.est_separable_regressor(4, {HUGE}, 1.0, 0.1, F),
                     lambda: lib.est_separable_regressor({HUGE}, 4, 1.0, 0.1, F),
                     lambda: lib.est_separable_derivatives(4, {HUGE}, F, 1.0, 0.1, out),
                     lambda: lib.est_odd_regressor(-3, 0.1, F), lambda: lib.est_rls_init(F, 33, 1e6, 1.0, 0, 1.0)):
            print(call(), list(F) == [7.0] * 40 and list(out) == [7.0] * 4)
    """)
    assert proc.returncode == 0, f"crashed (rc {proc.returncode}): {proc.stderr[-2000:]}"
    got = [line.split() for line in proc.stdout.splitlines()]
    expected = [STATUS[s] for _, s in CONFIG_CASES] + [14, 14, 14, 12, 14]
    assert [int(s) for s, _ in got] == expected
    assert all(untouched == "True" for _, untouched in got)


# ------------------------------------------------------------------------------ non-finite results: blocks


def _refused(update, obj, match: str):
    """update() raises EstimatorError matching `match`, and obj is bit-for-bit as before."""
    before = snapshot(obj)
    with pytest.raises(EstimatorError, match=match):
        update()
    assert snapshot(obj) == before, "a refused update changed the state"


def _fresh_rls(cls):
    r = cls(4, 1e6, c=1e-5)
    for k in range(20):
        r.update(np.array([0.01, 0.02, 0.03, 0.04]) * (k + 1), 0.1 * k)
    return r


@pytest.mark.parametrize("cls", [RLS, ce.CRLS])
def test_rls_refuses_a_regressor_of_1e200(cls):
    """est_rls_update with F = 1e200 returned 0 and left alpha and P NaN; now refused, alpha and P kept."""
    r = _fresh_rls(cls)
    alpha, P = r.alpha.copy(), r.P.copy()
    _refused(lambda: r.update(np.full(4, 1e200), 1.0), r.s if cls is ce.CRLS else r, "non-finite")
    assert np.array_equal(r.alpha, alpha) and np.array_equal(r.P, P)
    r.update(np.full(4, 0.1), 0.5)  # and it goes on as if the bad sample never came
    ref = _fresh_rls(cls)
    ref.update(np.full(4, 0.1), 0.5)
    assert np.array_equal(r.alpha, ref.alpha) and np.array_equal(r.P, ref.P)


def test_rls_refusals_agree_and_name_the_block():
    """A sweep of regressor and measurement sizes: C and Python refuse the same updates, naming the RLS."""
    refused = 0
    for scale in (1.0, 1e50, 1e100, 1e153, 1e160, 1e200, 1e300):
        for y in (1.0, 1e200, 1e300):
            outcome = []
            for cls in (RLS, ce.CRLS):
                r = _fresh_rls(cls)
                try:
                    outcome.append(bool(np.all(np.isfinite(r.update(np.array([1.0, 0.5, 0.0, -2.0]) * scale, y)))))
                except EstimatorError as exc:
                    assert "RLS" in str(exc) and "non-finite" in str(exc), str(exc)
                    outcome.append("refused")
            assert outcome[0] == outcome[1] and outcome[0] in ("refused", True), (scale, y, outcome)
            refused += outcome[0] == "refused"
    assert 0 < refused < 21


@pytest.mark.parametrize("cls", [KinematicKalmanFilter, ce.CKalmanFilter])
def test_kalman_filter_refuses_a_non_finite_estimate(cls):
    f = cls(1e-3, [4096, 4096], V_a=10.0)
    for k in range(5):
        f.update([0.01 * k, -0.01 * k])
    state = f.ch if cls is ce.CKalmanFilter else f
    _refused(lambda: f.update([0.0, -1.7e308]), state, "Kalman filter|non-finite")
    assert np.all(np.isfinite(f.update([0.05, -0.05])[1]))


def test_residuals_refuse_a_non_finite_result():
    for r in (FlexibilityResidual(1.0, 0.1, 300.0, 1e-3), ce.CFlexibilityResidual(1.0, 0.1, 300.0, 1e-3)):
        r.update(0.1, 0.0, 0.0)
        _refused(lambda r=r: r.update(0.1, 0.0, 1e307), getattr(r, "s", r), "residual|non-finite")
    for r in (SecondOrderResidual(1.0, 0.1, 1e4, 200.0, 1e-3), ce.CSecondOrderResidual(1.0, 0.1, 1e4, 200.0, 1e-3)):
        r.update(0.1, 0.0)
        _refused(lambda r=r: r.update(0.1, 1.7e308), getattr(r, "s", r), "residual|non-finite")


# --------------------------------------------------------------------- non-finite results: the estimator

ABSURD = [  # (model, channel, value): finite readings the estimator cannot take
    ("vsa2", 1, -1e40), ("vsa2", 2, 1e40), ("vsa2", 0, 1e300), ("awas", 1, -1e40), ("awas", 2, 1e200),
    ("awas", 0, 1e60),
]


@pytest.mark.parametrize("name, channel, value", ABSURD)
def test_an_absurd_reading_is_refused_and_the_state_kept(name, channel, value):
    """theta1 = -1e40 made both estimators NaN for every later sample; now it is refused with the block and the
    value named, the state is bit-for-bit as before, and the next samples are those of a run without it."""
    Z, TAU = stream(name)
    (py, c), (py_ref, c_ref) = estimators(name), estimators(name)
    for est in (py, c, py_ref, c_ref):
        est.run(Z[:100], TAU[:100])
    bad = Z[100].copy()
    bad[channel] = value
    blocks = []
    for est in (py, c):
        before = snapshot(est)
        with pytest.raises(EstimatorError, match=f"^{name}: .*non-finite") as exc:
            est.update(bad, TAU[100])
        assert snapshot(est) == before, f"{type(est).__name__}: the refused sample changed the state"
        assert repr(value) in str(exc.value) or f"{value:g}" in str(exc.value), str(exc.value)
        blocks.append(re.search(r"(Kalman filter|residual|regressor|RLS|stiffness output)", str(exc.value))[1])
    assert blocks[0] == blocks[1], f"Python and C name different blocks: {blocks}"
    for est, ref in ((py, py_ref), (c, c_ref)):
        out, out_ref = est.run(Z[100:], TAU[100:]), ref.run(Z[100:], TAU[100:])
        for key in out:
            assert np.array_equal(out[key], out_ref[key]), key
        assert np.all(np.isfinite(out["stiffness"]))


@pytest.mark.parametrize("name", ["vsa2", "awas"])
def test_python_and_c_refuse_the_same_samples(name):
    """A sweep of offsets on every channel, from ordinary to absurd: each sample is refused by both or by
    neither, and where kept both give finite outputs."""
    Z, TAU = stream(name)
    py, c = estimators(name)
    py.run(Z[:50], TAU[:50])
    c.run(Z[:50], TAU[:50])
    refused = 0
    for channel in range(3):
        for value in (0.5, -3.0, 1e3, 1e8, 1e20, -1e40, 1e100, 1e300, -1.7e308):
            z = Z[50].copy()
            z[channel] += value
            outcome = []
            for est in (py, c):
                try:
                    est.update(z, TAU[50])
                    outcome.append(np.isfinite(est.stiffness) and np.all(np.isfinite(est.transmissions())))
                except EstimatorError:
                    outcome.append("refused")
            assert outcome[0] == outcome[1], f"channel {channel} + {value}: Python {outcome[0]}, C {outcome[1]}"
            assert outcome[0] in ("refused", True)
            refused += outcome[0] == "refused"
            py.run(Z[:50], TAU[:50])  # back to an ordinary state (both alike)
            c.run(Z[:50], TAU[:50])
    assert refused >= 9


@pytest.mark.parametrize("name", ["vsa2", "awas"])
def test_run_reports_the_failing_sample_and_keeps_the_rows_before(name):
    Z, TAU = stream(name)
    Z_bad = Z.copy()
    Z_bad[137, 1] = -1e40
    for est, ref in zip(estimators(name), estimators(name)):
        with pytest.raises(EstimatorError, match=rf"^{name}\.run sample 137: .*non-finite") as exc:
            est.run(Z_bad, TAU)
        assert exc.value.step == 137
        clean = ref.run(Z[:137], TAU[:137])
        for key, rows in exc.value.result.items():
            assert rows.shape[0] == 137 and np.array_equal(rows, clean[key]), key
        assert snapshot(est) == snapshot(ref), "the state is not that after sample 136"


def test_sensor_mode_refusals_agree():
    """SENSOR mode: huge but finite sensor readings are taken alike (the RLS stays finite), an absurd encoder
    reading is refused by both with the state kept."""
    Z, TAU = stream("vsa2")
    for te, z_bad, refused in (([1e300, 0.0], None, False), ([1.7e308, -1.7e308], None, False),
                               ([0.1, 0.1], -1e40, True)):
        z = Z[20].copy()
        if z_bad is not None:
            z[1] = z_bad
        for est in estimators("vsa2", mode="sensor"):
            est.run(Z[:20], TAU[:20], np.zeros((20, 2)))
            if refused:
                _refused(lambda est=est, z=z, te=te: est.update(z, TAU[20], te), est, "non-finite")
            else:
                assert np.isfinite(est.update(z, TAU[20], te))


def test_python_settings_orders_are_checked():
    fns = generated.load("vsa2")
    for change in (dict(m=0), dict(n=-1), dict(m=2.0)):
        with pytest.raises(EstimatorError, match=r"vsa2: EstimatorSettings: order [nm] must be an integer >= 1"):
            StiffnessEstimator(fns, COUNTS["vsa2"], dataclasses.replace(EstimatorSettings(), **change))


# --------------------------------------------------------------------------------------- compile warnings

WARNING_FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wconversion", "-Wshadow", "-Werror"]


def _cc() -> str:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        pytest.fail("no C compiler: the C estimator needs cc (or $CC)")
    return cc


@pytest.mark.parametrize("opt", ["-O0", "-O2"])
def test_c_sources_compile_warning_free(opt, tmp_path):
    """runtime/c/estimator.c and examples/*.c under -Wall -Wextra -Wpedantic -Wconversion -Wshadow -Werror;
    an example includes the generated headers of the models it names (as tests/examples compile it)."""
    sources = [(ROOT / "runtime" / "c" / "estimator.c", [])]
    for example in sorted((ROOT / "examples").glob("*.c")):
        includes = re.findall(r'#include\s+"(\w+)\.h"', example.read_text())
        dirs = [ROOT / "generated" / h for h in includes if (ROOT / "generated" / h).is_dir()]
        sources.append((example, [f"-I{d}" for d in dirs]))
    assert len(sources) >= 2
    for src, flags in sources:
        proc = subprocess.run([_cc(), opt, *WARNING_FLAGS, *flags, "-c", str(src), "-o", str(tmp_path / "x.o")],
                              capture_output=True, text=True)
        assert proc.returncode == 0, f"{src.relative_to(ROOT)}:\n{proc.stderr}"
