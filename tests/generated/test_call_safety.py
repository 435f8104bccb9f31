"""Issue 12, defects 1 and 2 and the minor input findings: every array that reaches C is contiguous float64 of
the right size whatever the caller passes, loaded objects are safe to share between threads, bad parameters
are refused by name, and C callers get distinct statuses for non-finite inputs and out-of-range parameters.

The cases that once crashed the interpreter run in a subprocess, so that a regression fails the test instead
of killing the test run."""

from __future__ import annotations

import ctypes
import shutil
import subprocess
import sys
import textwrap
import threading

import numpy as np
import pytest

from generated import _support, arm2_elastic, vsa2
from generated._support import EvaluationError, ModelInputError

from conftest import ROOT


def run_isolated(code: str, timeout: float = 120.0) -> str:
    """Run code in a fresh interpreter (cwd = repo root); fail with its output unless it exits 0."""
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)
    assert proc.returncode == 0, f"exit {proc.returncode} (negative: killed by that signal)\n{proc.stdout}{proc.stderr}"
    return proc.stdout


@pytest.fixture(scope="module")
def f():
    return vsa2.load("c")


X = np.array(vsa2.NOMINAL_STATE)


def test_strided_and_reversed_parameter_views_give_the_contiguous_result():
    """Defect 1: a view p = big[::2] read as a raw pointer gave stiffness 0.0; a reversed view crashed."""
    out = run_isolated("""
        import numpy as np
        from generated import vsa2
        f = vsa2.load("c")
        x = np.array(vsa2.NOMINAL_STATE)
        pv = f.param_vector({"k": 0.7})
        big = np.zeros(2 * pv.size); big[::2] = pv
        rev = pv[::-1].copy()[::-1]
        ref = f.stiffness(x, p=pv.copy())
        for view in (big[::2], rev):
            assert f.stiffness(x, p=view) == ref, (f.stiffness(x, p=view), ref)
            assert np.array_equal(f.fbl(x, [0.1, 0.2], p=view), f.fbl(x, [0.1, 0.2], p=pv))
            X = np.tile(x, (3, 1)); V = np.zeros((3, 2))
            assert np.array_equal(f.batch("fbl", X, V, p=view), f.batch("fbl", X, V, p=pv))
            ref_rows = np.tile([0.0] * 5 + [1.4, 0.0, 0.0], (4, 1))
            gains = [1.0, 4.0, 6.0, 4.0, 100.0, 20.0]
            a = f.rollout(x, ref_rows, gains, [1e-3, 2], p=view).states
            b = f.rollout(x, ref_rows, gains, [1e-3, 2], p=pv).states
            assert np.array_equal(a, b)
        print("ok", ref)
    """)
    assert out.startswith("ok")


def test_strided_state_and_input_views(f):
    big = np.zeros(12)
    big[::2] = X
    assert np.array_equal(f.fbl(big[::2], np.array([0.3, 0.0, 0.1])[::2]), f.fbl(X.copy(), [0.3, 0.1]))
    assert np.array_equal(f.fbl(X[::-1][::-1], [0.3, 0.1]), f.fbl(X, [0.3, 0.1]))
    assert f.stiffness(X.astype(np.float32)) == pytest.approx(f.stiffness(X.astype(np.float32).astype(float)))
    assert f.stiffness(X.astype(">f8")) == f.stiffness(X)  # byte-swapped input


def test_parameter_array_is_read_at_every_call_not_cached_by_identity(f):
    """Defect 1: the p pointer was cached by object identity; after ndarray.resize freed its memory, the next
    call read freed memory. A p changed in place must be seen too."""
    out = run_isolated("""
        import numpy as np
        from generated import vsa2
        f = vsa2.load("c")
        x = np.array(vsa2.NOMINAL_STATE)
        p = f.param_vector()
        base = f.stiffness(x, p=p)
        p.resize(100000, refcheck=False); p.resize(9, refcheck=False)  # reallocated twice
        p[1] = 1.0  # k doubled: sigma is linear in k
        assert abs(f.stiffness(x, p=p) - 2 * base) < 1e-12, f.stiffness(x, p=p)
        p[1] = 0.25
        assert abs(f.stiffness(x, p=p) - 0.5 * base) < 1e-12
        print("ok")
    """)
    assert out.startswith("ok")


def test_complex_values_are_refused_not_truncated(f):
    with pytest.raises(ModelInputError, match="v must be real"):
        f.fbl(X, np.array([1j, 0.0]))
    with pytest.raises(ModelInputError, match="p must be real"):
        f.stiffness(X, p=f.param_vector() + 0j)
    with pytest.raises(ModelInputError, match="parameter 'k' must be real"):
        f.stiffness(X, p={"k": 1 + 1j})
    with pytest.raises(ModelInputError, match="batch argument x must be real"):
        f.batch("stiffness", np.tile(X, (2, 1)) + 0j)


@pytest.mark.parametrize("backend", ["c", "casadi"])
def test_bad_parameters_are_named(backend):
    g = vsa2.load(backend)
    with pytest.raises(ModelInputError, match=r"parameter 'm' \[kg\] = nan must be finite"):
        g.fbl(X, [0.0, 0.0], p={"m": np.nan})  # once reported as "A singular"
    for name, value, rule in (("m", -0.2, ">= 0"), ("M", 0.0, "> 0"), ("M", -0.1, "> 0"), ("k", 0.0, "> 0"),
                              ("D_q", -0.1, ">= 0"), ("B", -1e-3, "> 0"), ("R_over_L", 0.0, "!= 0")):
        with pytest.raises(ModelInputError, match=rf"parameter '{name}' .* must be {rule}"):
            g.fbl(X, [0.0, 0.0], p={name: value})
    vec = g.param_vector()
    vec[list(vsa2.PARAMS).index("g0")] = 0.0  # unbounded: the gravity-free twin
    g.stiffness(X, p=vec)
    with pytest.raises(ModelInputError, match="must be >= 0"):
        g.batch("stiffness", np.tile(X, (3, 1)), p={"m": -1.0})


def test_nonfinite_inputs_are_named(f):
    with pytest.raises(EvaluationError, match=r"x\[1\] \(theta1\) = nan"):
        f.fbl([0.0, np.nan, 0.8, 0, 0, 0], [0.0, 0.0])
    with pytest.raises(EvaluationError, match=r"tau_ext\[0\] \(tau_ext\) = inf"):
        f.dynamics(X, [0.0, 0.0], tau_ext=np.inf)


def test_c_callers_get_distinct_statuses():
    """The C entry points: -2 for a non-finite input or parameter, -3 for a parameter out of range, -1 for a
    non-finite result, k > 0 for a failed validity check; the batch and the rollout likewise."""
    lib = _support.load_library(vsa2)
    fbl = lib.vsa2_fbl
    fbl.restype, fbl.argtypes = ctypes.c_int, [ctypes.c_void_p] * 4
    x, v, out = X.copy(), np.zeros(2), np.zeros(2)
    p = np.array(list(vsa2.PARAMS.values()))

    def call(x, v, p):
        return fbl(x.ctypes.data, v.ctypes.data, p.ctypes.data, out.ctypes.data)

    assert call(x, v, p) == 0
    assert call(np.array([0, np.nan, 0.8, 0, 0, 0.0]), v, p) == -2
    assert call(x, np.array([np.inf, 0.0]), p) == -2
    bad = p.copy()
    bad[6] = np.nan
    assert call(x, v, bad) == -2
    bad[6] = -0.2  # m < 0
    assert call(x, v, bad) == -3
    assert call(np.array([0.0, 0.3, 0.3, 0, 0, 0]), v, p) == 1  # theta1 = theta2: A singular
    stiffness = lib.vsa2_stiffness
    stiffness.restype, stiffness.argtypes = ctypes.c_int, [ctypes.c_void_p] * 3
    beyond = np.array([0.0, -1.6, 1.6, 0, 0, 0])  # past the four-bar stop: finite input, no finite result
    assert stiffness(beyond.ctypes.data, p.ctypes.data, out.ctypes.data) == -1
    batch = lib.vsa2_fbl_batch
    batch.restype, batch.argtypes = ctypes.c_int, [ctypes.c_long] + [ctypes.c_void_p] * 5
    xs = np.tile(x, (3, 1))
    xs[1, 0] = np.nan
    outs, status = np.zeros((3, 2)), np.zeros(3, dtype=np.int32)
    assert batch(3, xs.ctypes.data, np.zeros((3, 2)).ctypes.data, p.ctypes.data, outs.ctypes.data,
                 status.ctypes.data) == 1
    assert status.tolist() == [0, -2, 0]
    assert batch(3, xs.ctypes.data, np.zeros((3, 2)).ctypes.data, bad.ctypes.data, outs.ctypes.data,
                 status.ctypes.data) == 3
    assert status.tolist() == [-3, -3, -3]


def test_a_single_nonfinite_value_anywhere_is_refused_and_no_finite_one_is():
    """The C checks (all_finite: v * 0 summed in chains of eight values, then the tail) find one NaN, inf or -inf
    at every position of the Panda's x (28), v (7) and p (99), and take -0.0, the smallest subnormal and 1e308
    for the finite values they are."""
    from generated import panda_saft

    lib = _support.load_library(panda_saft)
    fbl = lib.panda_saft_fbl
    fbl.restype, fbl.argtypes = ctypes.c_int, [ctypes.c_void_p] * 4
    args = [np.array(panda_saft.NOMINAL_STATE), np.zeros(7), np.array(list(panda_saft.PARAMS.values()))]
    out = np.zeros(7)

    def status(*a):
        return fbl(*(b.ctypes.data for b in a), out.ctypes.data)

    assert status(*args) == 0
    for k, arg in enumerate(args):
        for i in range(arg.size):
            for bad in (np.nan, np.inf, -np.inf):
                a = [b.copy() for b in args]
                a[k][i] = bad
                assert status(*a) == -2, (k, i, bad)
            for fine in (-0.0, 5e-324, 1e308):
                a = [b.copy() for b in args]
                a[k][i] = fine
                assert status(*a) != -2, (k, i, fine)


def test_rollout_refuses_nonfinite_reference_rows(f):
    ref = np.tile([0.0] * 5 + [1.4, 0.0, 0.0], (5, 1))
    ref[3, 0] = np.nan
    with pytest.raises(_support.RolloutError, match="period 3") as err:
        f.rollout(X, ref, [1.0, 4.0, 6.0, 4.0, 100.0, 20.0], [1e-3, 2])
    assert np.all(np.isfinite(err.value.result.states[:4]))
    with pytest.raises(ModelInputError, match="'M' .* must be > 0"):
        f.rollout(X, ref[:2], [1.0, 4.0, 6.0, 4.0, 100.0, 20.0], [1e-3, 2], p={"M": -1.0})


# ------------------------------------------------------------------------------------------- threads

THREADS, CALLS = 4, 20_000


def _in_threads(work):
    """Run work(i) in THREADS threads started together; the results in thread order, errors re-raised."""
    results, errors = [None] * THREADS, []
    barrier = threading.Barrier(THREADS)

    def run(i):
        try:
            barrier.wait()
            results[i] = work(i)
        except BaseException as exc:  # noqa: B036 - reported below
            errors.append(exc)

    threads = [threading.Thread(target=run, args=(i,)) for i in range(THREADS)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:
        raise errors[0]
    return results


def test_one_loaded_object_shared_by_four_threads_is_bit_identical(f):
    """Defect 2: with shared buffers, about 1.2 % of fbl calls from 4 threads returned another thread's result."""
    rng = np.random.default_rng(12)
    states = vsa2.sample_states(CALLS, seed=12)
    inputs = rng.uniform(-1, 1, (THREADS, CALLS, 2))
    single = [[f.fbl(states[k], inputs[i, k]) for k in range(CALLS)] for i in range(THREADS)]
    shared = _in_threads(lambda i: [f.fbl(states[k], inputs[i, k]) for k in range(CALLS)])
    for i in range(THREADS):
        assert np.array_equal(np.array(shared[i]), np.array(single[i])), f"thread {i} got other results"


def test_threads_do_not_share_the_newton_warm_start():
    """gravity_free_state warm-starts from the previous solution of the same thread only: each thread's
    sequence of results (values and iteration counts) is the one it gets alone."""
    g = vsa2.load("c")
    n = 2000
    states = [vsa2.sample_states(n, seed=100 + i) for i in range(THREADS)]

    def sequence(i, h):
        h._warm.set(None)
        out = []
        for x in states[i]:
            try:
                x0, info = h.gravity_free_state(x)
                out.append(np.concatenate([x0, [info["iterations"], info["step"]]]))
            except EvaluationError:
                out.append(np.full(8, np.nan))
        return np.array(out)

    single = [sequence(i, g) for i in range(THREADS)]
    g2 = vsa2.load("c")
    shared = _in_threads(lambda i: sequence(i, g2))
    for i in range(THREADS):
        assert np.array_equal(shared[i], single[i], equal_nan=True)


def test_batch_from_four_threads(f):
    states = vsa2.sample_states(5000, seed=3)
    v = np.random.default_rng(3).uniform(-1, 1, (THREADS, 5000, 2))
    single = [f.batch("fbl", states, v[i]) for i in range(THREADS)]
    shared = _in_threads(lambda i: [f.batch("fbl", states, v[i]) for _ in range(4)])
    for i in range(THREADS):
        for out in shared[i]:
            assert np.array_equal(out, single[i])


def test_arm_functions_from_four_threads():
    g = arm2_elastic.load("c")
    states = arm2_elastic.sample_states(CALLS // 4, seed=4)
    single = [g.mass_matrix(x) for x in states]
    shared = _in_threads(lambda i: [g.mass_matrix(x) for x in states])
    for out in shared:
        assert np.array_equal(np.array(out), np.array(single))


# ------------------------------------------------------------------------------------ fast path and fallback


def test_fast_path_is_the_extension_kernel(f):
    assert type(f._fbl).__name__ == "Kernel"  # the extension was built here (headers and compiler present)


FALLBACK = """
    import json, warnings, numpy as np
    from generated import _support, vsa2
    {patch}
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        f = vsa2.load("c")
    x = np.array(vsa2.NOMINAL_STATE)
    out = {{"kind": type(f._fbl).__name__, "warnings": [str(m.message) for m in w],
            "fbl": f.fbl(x, [0.1, 0.2]).tolist(), "batch": f.batch("fbl", vsa2.sample_states(50, 1),
            np.zeros((50, 2))).tolist(), "p": f.stiffness(x, p={{"k": 0.7}})}}
    try:
        f.fbl([0, 0.3, 0.3, 0, 0, 0], [0, 0])
    except _support.CheckError as exc:
        out["error"] = str(exc)
    print(json.dumps(out))
"""


def _cache_with_the_model(tmp_path):
    """A cache directory of the test's own (so the extension is built or refused there, as the patch says) that
    already holds the intact vsa2 library: the fallback calls that library, which need not be compiled again."""
    lib = _support.library_path(vsa2)
    for src in (lib, lib.with_name(lib.name + ".sha256")):
        shutil.copy2(src, tmp_path / src.name)
    return tmp_path


@pytest.mark.parametrize("patch, warned", [
    # no Python headers: the extension cannot compile
    ("_support._extension_flags = lambda: ('-O2', '-fPIC', '-shared', '-I/nonexistent')", True),
    ("import os; os.environ['COMPLIANT_NO_EXTENSION'] = '1'", False),  # the user's choice: no warning
])
def test_ctypes_fallback_gives_the_same_results(f, patch, warned, tmp_path):
    import json

    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(FALLBACK.format(patch=patch))], cwd=ROOT,
                          capture_output=True, text=True, timeout=120,
                          env={**__import__("os").environ, "COMPLIANT_BUILD_DIR": str(_cache_with_the_model(tmp_path))})
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["kind"] == "_CFunction"
    assert any("fast call path is not available" in m for m in out["warnings"]) == warned, out["warnings"]
    assert out["fbl"] == f.fbl(X, [0.1, 0.2]).tolist()
    assert out["batch"] == f.batch("fbl", vsa2.sample_states(50, 1), np.zeros((50, 2))).tolist()
    assert out["p"] == f.stiffness(X, p={"k": 0.7})
    assert "singular" in out["error"]


def test_ctypes_fallback_is_thread_safe_too(tmp_path):
    out = run_isolated("""
        import os, threading
        os.environ["COMPLIANT_NO_EXTENSION"] = "1"
        import numpy as np
        from generated import vsa2
        f = vsa2.load("c")
        assert type(f._fbl).__name__ == "_CFunction"
        states = vsa2.sample_states(20000, seed=5)
        v = np.random.default_rng(5).uniform(-1, 1, (4, 20000, 2))
        single = [np.array([f.fbl(states[k], v[i, k]) for k in range(20000)]) for i in range(4)]
        shared = [None] * 4
        def work(i):
            shared[i] = np.array([f.fbl(states[k], v[i, k]) for k in range(20000)])
        threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
        [t.start() for t in threads]; [t.join() for t in threads]
        assert all(np.array_equal(a, b) for a, b in zip(shared, single))
        print("ok")
    """)
    assert out.startswith("ok")


# ---------------------------------------------------------- issue 23: values numpy reads wrongly or not at all

# (value in place of one number, what the message says): once a bare OverflowError (ints too large for a
# float64), a silent 1.0 / 2.0 (a bool, a numeric string), or numpy's own TypeError or ValueError
BAD_NUMBERS = [(10**400, "too large for a float64"), (-(10**309), "too large for a float64"),
               (True, "must be"), (np.True_, "must be"), ("2", "must be"), (None, "must be"), (1j, "must be real"),
               ([1.0, [2.0]], "must be numeric"), (b"1", "must be")]


def _with(size: int, bad):
    """A (size,) argument whose first entry is bad: a list (the slow path), or bad itself for size 1."""
    return [bad] + [0.0] * (size - 1)


@pytest.mark.parametrize("backend", ["c", "casadi"])
@pytest.mark.parametrize("module", [vsa2, arm2_elastic], ids=["vsa2", "arm2_elastic"])
def test_every_argument_of_every_function_refuses_bad_numbers_by_name(module, backend):
    fns = module.load(backend)
    for name, sig in module.FUNCTIONS.items():
        good = dict(zip([a for a, _ in sig.args if a not in ("tau_ext", "guess")],
                        _support.example_arguments(module, name)))
        x = np.array(module.NOMINAL_STATE)
        args = [good.get(a, x[module.LINKS:len(x) // 2] if a == "guess" else np.zeros(n)) for a, n in sig.args]
        raw = fns._functions[name]
        for i, (argname, size) in enumerate(sig.args):
            for bad, says in BAD_NUMBERS:
                call = list(args)
                call[i] = _with(size, bad)
                with pytest.raises(ModelInputError, match=rf"{module.MODEL}\.{name}: argument {argname} .*{says}"):
                    raw(*call)
                rows = [np.tile(a, (2, 1)) for a in args]
                rows[i] = [_with(size, bad)] * 2
                with pytest.raises(ModelInputError, match=rf"{module.MODEL}\.{name}: batch argument {argname} "):
                    fns.batch(name, *rows)


@pytest.mark.parametrize("backend", ["c", "casadi"])
def test_parameters_refuse_bad_numbers_by_name(backend):
    """p = {"m": 10**400} was a bare OverflowError; {"m": True} or {"m": "0.1"} read as numbers."""
    g = vsa2.load(backend)
    n = len(vsa2.PARAMS)
    for bad, says in BAD_NUMBERS:
        for call in (lambda p: g.fbl(X, [0.0, 0.0], p=p), lambda p: g.dynamics(X, [0.0, 0.0], p=p),
                     lambda p: g.param_vector(p), lambda p: g.batch("stiffness", np.tile(X, (2, 1)), p=p),
                     lambda p: g.gravity_free_state(X, p=p)):
            with pytest.raises(ModelInputError, match=rf"model vsa2: parameter 'm' .*{says}"):
                call({"m": bad})
            with pytest.raises(ModelInputError, match=rf"model vsa2: p .*{says}"):
                call(_with(n, bad))
    with pytest.raises(ModelInputError, match="model vsa2: p must be numeric"):
        g.fbl(X, [0.0, 0.0], p=np.array([None] * n, dtype=object))
    assert g.fbl(X, [0.0, 0.0], p=np.array(g.param_vector(), dtype=object)).tolist() == g.fbl(X, [0.0, 0.0]).tolist()
    assert g.param_vector({"m": 10**30})[list(vsa2.PARAMS).index("m")] == 1e30  # a big int that fits is a number


def test_tau_ext_and_the_rollout_arguments_refuse_bad_numbers_by_name(f):
    gains, ref = [1.0, 4.0, 6.0, 4.0, 100.0, 20.0], np.tile([0.0] * 5 + [1.4, 0.0, 0.0], (3, 1))
    for bad, says in BAD_NUMBERS:
        with pytest.raises(ModelInputError, match=rf"vsa2\.dynamics: argument tau_ext .*{says}"):
            f.dynamics(X, [0.0, 0.0], tau_ext=bad)
        with pytest.raises(ModelInputError, match=rf"vsa2\.fbl_tracking: argument gains .*{says}"):
            f.rollout(X, ref, _with(6, bad), [1e-3, 2])
        with pytest.raises(ModelInputError, match=rf"vsa2\.rk4: argument step .*{says}"):
            f.rollout(X, ref, gains, _with(2, bad))
        with pytest.raises(ModelInputError, match=rf"vsa2\.rollouts: x0 .*{says}"):
            f.rollouts([_with(6, bad)], ref, gains, [1e-3, 2])
        with pytest.raises(ModelInputError, match=rf"vsa2\.rollout: ref .*{says}"):
            f.rollout(X, [_with(8, bad)], gains, [1e-3, 2])
        with pytest.raises(ModelInputError, match=rf"vsa2\.rollout: umax .*{says}"):
            f.rollout(X, ref, gains, [1e-3, 2], umax=_with(2, bad))


@pytest.mark.parametrize("threads", [10**30, float("nan"), "x", True, 0, -1, 2.5, None.__class__, [2]])
def test_threads_must_be_a_count(f, threads):
    """threads=10**30 was a bare OverflowError, nan and "x" a bare ValueError."""
    rows = (np.tile(X, (3, 1)), np.zeros((3, 2)))
    with pytest.raises(ModelInputError, match=r"vsa2\.fbl: threads must be None \(the default\) or an integer"):
        f.batch("fbl", *rows, threads=threads)
    with pytest.raises(ModelInputError, match=r"vsa2\.fbl: threads must be"):
        vsa2.load("casadi").batch("fbl", *rows, threads=threads)
    with pytest.raises(ModelInputError, match=r"vsa2\.rollouts: threads must be"):
        f.rollouts(X, np.tile([0.0] * 5 + [1.4, 0.0, 0.0], (2, 1)), [1.0, 4.0, 6.0, 4.0, 100.0, 20.0], [1e-3, 2],
                   threads=threads)
    assert f.batch("fbl", *rows, threads=np.int64(3)).shape == (3, 2)


def test_load_and_sampling_options_are_checked():
    with pytest.raises(ModelInputError, match="model vsa2: build_dir must be None"):
        vsa2.load(build_dir=5)
    with pytest.raises(ModelInputError, match="model vsa2: backend must be 'c' or 'casadi'"):
        vsa2.load(["c"])
    for n, seed in ((-1, 0), (2.5, 0), (True, 0), (2, -1), (2, "x")):
        with pytest.raises(ModelInputError, match=r"model vsa2: sample_states (n|seed) must be an integer >= 0"):
            vsa2.sample_states(n, seed)


def test_the_ctypes_path_refuses_the_same_values():
    out = run_isolated("""
        import os
        os.environ["COMPLIANT_NO_EXTENSION"] = "1"
        from generated import vsa2
        from generated._support import ModelInputError
        f = vsa2.load("c")
        assert type(f._fbl).__name__ == "_CFunction"
        x = vsa2.NOMINAL_STATE
        for call in (lambda: f.fbl(x, [10**400, 0]), lambda: f.fbl(x, [True, 0.0]),
                     lambda: f.fbl(x, [0.0, 0.0], p={"m": 10**400}),
                     lambda: f.batch("fbl", [x] * 2, [[0.0, 0.0]] * 2, threads=10**30)):
            try:
                call()
            except ModelInputError as exc:
                assert str(exc).startswith("vsa2.fbl: ") or str(exc).startswith("model vsa2: "), exc
            else:
                raise AssertionError("accepted")
        print("ok")
    """)
    assert out.startswith("ok")
