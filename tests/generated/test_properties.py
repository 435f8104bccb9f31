"""Property-based tests (hypothesis) over every generated function of every built-in model, both backends:
arbitrary shapes, dtypes, strides, NaN / inf / huge values and parameter dicts. The outcome is always either
a finite value equal to the call on the same values as contiguous float64 arrays, or one of the documented
exceptions (ModelInputError, EvaluationError and its CheckError); never a crash, another exception, a NaN
or a numpy warning."""

from __future__ import annotations

import importlib
import inspect
import warnings
from functools import lru_cache

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from generated._support import EvaluationError, ModelInputError, example_arguments

from conftest import MODELS

SPECIAL = (np.nan, np.inf, -np.inf, 1e300, -1e300, 0.0, -0.0, 5e-324)


@lru_cache(maxsize=None)
def loaded(model: str, backend: str):
    mod = importlib.import_module(f"generated.{model}")
    return mod, mod.load(backend)


def _methods(mod):
    return sorted(mod.FUNCTIONS)


@st.composite
def array_like(draw, valid: np.ndarray):
    """An argument derived from a valid value: itself, perturbed, with special values, as another dtype, as a
    strided or reversed view, as a list, with a wrong shape, or not numeric at all."""
    kind = draw(st.sampled_from(["valid", "noise", "special", "dtype", "strided", "reversed", "list", "shape",
                                 "scalar", "junk"]))
    a = valid.copy()
    if kind == "noise":
        a = a + draw(st.floats(-1.0, 1.0)) * np.arange(1, a.size + 1) / a.size
    elif kind == "special":
        a[draw(st.integers(0, a.size - 1))] = draw(st.sampled_from(SPECIAL))
    elif kind == "dtype":
        dtype = draw(st.sampled_from(["float32", "int64", ">f8", "complex128", "bool", "float16"]))
        a = a.astype(dtype)
    elif kind == "strided":
        big = np.zeros(2 * a.size)
        big[::2] = a
        a = big[::2]
    elif kind == "reversed":
        a = a[::-1].copy()[::-1]
    elif kind == "list":
        return a.tolist()
    elif kind == "shape":
        return np.zeros(draw(st.sampled_from([(0,), (a.size + 1,), (1, a.size), (a.size, 1), (2, 2, 2)])))
    elif kind == "scalar":
        return draw(st.sampled_from([0.0, 1.0, np.nan, 3]))
    elif kind == "junk":
        return draw(st.sampled_from(["abc", None, {"x": 1}, [1, "a"], object()]))
    return a


@st.composite
def parameters(draw, mod):
    kind = draw(st.sampled_from(["none", "none", "dict", "vector", "bad"]))
    names = list(mod.PARAMS)
    if kind == "none":
        return None
    if kind == "dict":
        chosen = draw(st.lists(st.sampled_from(names), max_size=3, unique=True))
        return {n: mod.PARAMS[n] * draw(st.sampled_from([0.5, 1.0, 2.0, -1.0, 0.0])) for n in chosen}
    vec = np.array([mod.PARAMS[n] for n in names])
    if kind == "vector":
        return draw(array_like(vec))
    return draw(st.sampled_from([{"no_such": 1.0}, {names[0]: np.nan}, {names[0]: "x"}, vec[:-1], "nominal"]))


def _canonical(a):
    """The same values as a contiguous float64 array (what the call must have seen)."""
    return np.ascontiguousarray(np.asarray(a, dtype=float)) if isinstance(a, (np.ndarray, list)) else a


def _call(f, name, args, p):
    f._warm.set(None)  # Newton starts from the state itself in both calls (no history)
    return getattr(f, name)(*args, p=p)


@pytest.mark.parametrize("backend", ["c", "casadi"])
@pytest.mark.parametrize("model", MODELS)
def test_any_input_gives_a_correct_value_or_a_documented_error(model, backend):
    mod, f = loaded(model, backend)

    @settings(max_examples=60, deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow])
    @given(data=st.data())
    def check(data):
        name = data.draw(st.sampled_from(_methods(mod)), label="function")
        params = [n for n in inspect.signature(getattr(f, name)).parameters if n not in ("p", "tau_ext", "guess")]
        valid = dict(zip([a for a, _ in mod.FUNCTIONS[name].args if a not in ("tau_ext", "guess")],
                         example_arguments(mod, name)))
        args = [data.draw(array_like(np.asarray(valid[n], dtype=float)), label=n) for n in params]
        p = data.draw(parameters(mod), label="p")
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a ComplexWarning or RuntimeWarning is a defect too
            try:
                out = _call(f, name, args, p)
            except (ModelInputError, EvaluationError):
                return
        values = out[:-1] if isinstance(out, tuple) else (out,)  # parts methods: arrays, then the info dict
        for v in values:
            assert np.all(np.isfinite(v)), f"{model}.{name} returned a non-finite value {v}"
        again = _call(f, name, [_canonical(a) for a in args], p)
        again = again[:-1] if isinstance(again, tuple) else (again,)
        for v, w in zip(values, again):
            assert np.array_equal(v, w), f"{model}.{name}: {v} != {w} on the same values as float64"

    check()
