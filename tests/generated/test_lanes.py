"""The SIMD lanes of the batches (symbolic/backends/c.py _lanes, model.c.jinja): where a model's library is
built with them (generated._support.model_flags) and the CPU has AVX2, the batch of an expression function runs
8 rows at a time, libm through libmvec. Its reference is the loop of single calls: the same library source built
without CM_LANES_OK, called through the same C batch entry point."""

from __future__ import annotations

import ctypes
import platform

import numpy as np
import pytest

from conftest import cpu_flags, gen_module, lane_functions, lanes_expected, random_args, rel_err, scalar_library, specs
from generated import _support

MODELS = ("saft_elastic", "saft_cubic", "vsa2", "avsa_cubic", "awas", "arm2_elastic")
TOL = 1e-12  # per row, relative to the row's largest output: libmvec is within 4 ulp of libm


def c_batch(lib, mod, fname, arrays, size):
    """(out (n, size) NaN where not written, status (n,)) of <model>_<fname>_batch."""
    n = len(arrays[0])
    arrays = [np.ascontiguousarray(a, dtype=float) for a in arrays]
    p = np.ascontiguousarray(mod.load("c").param_vector(), dtype=float)
    out, status = np.full((n, size), np.nan), np.zeros(n, dtype=np.intc)
    fn = getattr(lib, f"{mod.MODEL}_{fname}_batch")
    fn.restype = ctypes.c_int
    ptr = [a.ctypes.data_as(ctypes.c_void_p) for a in (*arrays, p, out, status)]
    failed = fn(ctypes.c_long(n), *ptr)
    assert failed == np.count_nonzero(status)
    return out, status


def test_lanes_are_on_where_the_machine_has_them():
    f = gen_module("vsa2").load("c")
    libc, version = platform.libc_ver()
    expected = lanes_expected(_support.model_flags())
    assert f.lanes == expected, (platform.machine(), libc, version, _support.model_flags())
    if platform.machine() == "x86_64" and libc == "glibc" and tuple(map(int, version.split(".")[:2])) >= (2, 35):
        assert f.lanes == ("avx2" in cpu_flags())  # here (and on CI) the flags are set: only the CPU decides
    assert "fbl" in lane_functions(gen_module("vsa2"))


@pytest.mark.parametrize("name", MODELS)
def test_lane_batches_equal_the_loop_of_single_calls(name):
    """Every function with lanes: the same statuses as the loop of single calls, the same outputs within TOL per
    row (bit for bit where no libm call is made), rows failing a check or with non-finite arguments untouched."""
    mod = gen_module(name)
    scalar, lanes, sp = scalar_library(mod), _support.load_library(mod), specs(name)
    for k, fname in enumerate(lane_functions(mod)):
        spec, size = sp[fname], int(np.prod(sp[fname].shape or (1,)))
        arrays = random_args(mod, spec, 61, seed=300 + k)  # 61: a last group of 8 padded
        rng = np.random.default_rng(k)
        for a in arrays:  # rows far from the domain: checks fail (status 1 .. 4 here), outputs overflow (-1)
            a[8:40] *= rng.choice([1.5, 3.0, 10.0, 100.0, -5.0, 0.0, 1e6], size=(32, 1))
        arrays[0][5] = np.nan  # a non-finite argument: -2, untouched
        want, want_st = c_batch(scalar, mod, fname, arrays, size)
        got, got_st = c_batch(lanes, mod, fname, arrays, size)
        assert np.array_equal(got_st, want_st), (fname, got_st, want_st)
        ok = want_st == 0
        assert np.array_equal(np.isnan(got[~ok]), np.isnan(want[~ok])), fname  # the untouched rows alike
        inside = ok & ~np.isin(np.arange(61), np.arange(8, 40))  # far outside, ulps are amplified: statuses only
        assert rel_err(got[inside], want[inside]) <= TOL, (fname, rel_err(got[inside], want[inside]))


def test_vsa2_fbl_in_lanes_equals_single_calls_to_1e14():
    """The issue's criterion, on the sampled states of bench/bench_callpath.py's batch."""
    mod = gen_module("vsa2")
    f = mod.load("c")
    X = mod.sample_states(4000, seed=5)
    V = np.random.default_rng(2).uniform(-0.1, 0.1, (len(X), 2))
    single = np.array([f.fbl(x, v) for x, v in zip(X, V)])
    diff = np.abs(f.batch("fbl", X, V) - single)
    # each output relative to its largest magnitude over the states (measured 6.0e-15); per row, relative to the
    # row's largest output, 3.1e-14 at the worst of the 4000 rows (libmvec's sin, cos and asin within 4 ulp)
    assert np.all(diff.max(axis=0) <= 1e-14 * np.abs(single).max(axis=0))
    assert rel_err(diff + single, single) <= 1e-13


def test_a_rows_result_does_not_depend_on_its_place_in_the_batch():
    """Every row runs in a full vector (the last group padded): shifting, reversing or splitting the rows over
    threads gives the same bits."""
    mod = gen_module("vsa2")
    f = mod.load("c")
    X = mod.sample_states(1003, seed=8)
    V = np.random.default_rng(3).uniform(-0.1, 0.1, (len(X), 2))
    full = f.batch("fbl", X, V)
    assert np.array_equal(f.batch("fbl", X[3:], V[3:]), full[3:])
    assert np.array_equal(f.batch("fbl", X[::-1].copy(), V[::-1].copy()), full[::-1])
    assert np.array_equal(f.batch("fbl", X, V, threads=2), full)
    assert np.array_equal(f.batch("fbl", X[:1], V[:1]), full[:1])
