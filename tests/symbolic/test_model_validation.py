"""User models: names that make a loadable package, no duplicates, and the non-smooth functions of the README
(Abs, sign, Max, Min) through the whole derivation and both backends."""

from __future__ import annotations

import ast
import importlib
import sys

import numpy as np
import pytest
import sympy as sp

from conftest import call_single, random_args, reference, rel_err

from symbolic import models, pipeline
from symbolic.derive.functions import derivation_and_functions
from symbolic.derive.lie import derive
from symbolic.models import PHI, ModelDefinitionError

pytestmark = pytest.mark.usefixtures("lane_free")  # its models are its own and run no batch

K, K_c = sp.symbols("K K_c")
P = {"M": 8.333e-3, "B": 0.05, "D_q": 1e-4, "D_theta": 1e-3, "K": 0.1, "K_c": 0.5, "m": 0.1, "d": 0.25, "g0": 9.81}
QUIET = {"progress": lambda s: None}


def tiny(name="tiny", **kw):
    return models.saft(name, params=P, **(kw or {"potential": K * PHI**2 / 2}))


@pytest.mark.parametrize("name, rule", [
    ("my-model", "identifier"), ("1abc", "identifier"), ("a b", "identifier"), ("", "identifier"),
    ("../evil", "identifier"), ("modèle", "ASCII"), ("class", "keyword"), ("_support", "underscore"),
    ("_private", "underscore"), ("load", "package"), ("MODELS", "package"),
])
def test_bad_model_names_are_refused_at_construction(name, rule):
    with pytest.raises(ModelDefinitionError, match=rf"model {name!r}.*{rule}"):
        tiny(name)
    for build in (lambda: models.antagonistic(name, params=P, potential=K * PHI**2 / 2 + K_c * PHI**4 / 4),
                  lambda: models.serial(name, params={**P, "B_c": 1e-3, "D_theta_c": 1e-3},
                                        potential=K * PHI**2 / 2)):
        with pytest.raises(ModelDefinitionError, match=rule):
            build()


def test_good_names_are_accepted():
    for name in ("saft_exp", "Vsa3", "m2", "x"):
        assert tiny(name).name == name


def test_every_name_the_package_index_defines_is_reserved():
    """The package __init__ binds these names itself: a model with one of them would shadow or be shadowed."""
    text = pipeline.package_files(["tiny"], "0" * 64)["__init__.py"]
    bound = set()
    for node in ast.parse(text).body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            bound.add(node.name)
        elif isinstance(node, ast.Assign):
            bound |= {t.id for t in node.targets if isinstance(t, ast.Name)}
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            bound |= {(a.asname or a.name).split(".")[0] for a in node.names}
    assert bound >= {"load", "MODELS"}
    for name in bound | set(pipeline.package_files(["tiny"], "0" * 64)) | {"_build"}:
        with pytest.raises(ModelDefinitionError):
            tiny(name.removesuffix(".py"))


def test_a_renamed_model_is_refused_at_generate(tmp_path):
    m = tiny()
    m.name = "my-model"
    with pytest.raises(ModelDefinitionError, match="'my-model'.*identifier"):
        pipeline.generate([m], out_dir=tmp_path / "pkg", **QUIET)
    assert not (tmp_path / "pkg").exists()


def test_duplicate_names_are_refused_before_writing(tmp_path):
    a, b = tiny("twin"), tiny("twin", potential=2 * K * PHI**2 / 2)
    out = tmp_path / "pkg"
    with pytest.raises(ModelDefinitionError, match="'twin'.*twice"):
        pipeline.generate([a, b], out_dir=out, **QUIET)
    assert not out.exists()
    with pytest.raises(ModelDefinitionError, match="'Twin' and 'twin' differ only in case"):
        pipeline.generate([a, tiny("Twin")], out_dir=out, **QUIET)
    assert not out.exists()
    pipeline.generate([a], out_dir=out, **QUIET)
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    with pytest.raises(ModelDefinitionError, match="twice"):
        pipeline.generate([a, b], out_dir=out, force=True, **QUIET)
    with pytest.raises(ModelDefinitionError, match="twice"):
        pipeline.check(out, [a, b])
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before


NONSMOOTH = {
    # tau_e with |phi|: sigma = K + 2 K_c |phi|, d sigma/dphi = 2 K_c sign(phi)
    "saft_abs": K * PHI + K_c * PHI * sp.Abs(PHI),
    # the same law written with sign
    "saft_sign": K * PHI + K_c * sp.sign(PHI) * PHI**2,
    # a one-sided cubic stiffening: Max gives a Heaviside in sigma's derivative
    "saft_max": K * PHI + K_c * sp.Max(PHI, 0) ** 3 + K_c * sp.Min(PHI, 0) ** 3,
}


@pytest.mark.parametrize("name", sorted(NONSMOOTH))
def test_nonsmooth_flexibility_torque_derives(name):
    m = tiny(name, tau_e=NONSMOOTH[name])
    d = derive(m)
    assert d.relative_degrees == (4,)
    q, th, M, B = sp.symbols("q theta M B")
    phi = q - th
    sigma = K + 2 * K_c * sp.Abs(phi) if name != "saft_max" else K + 3 * K_c * phi**2
    pts = np.random.default_rng(3).uniform(-0.5, 0.5, size=(20, 2))
    for qv, tv in pts:
        sub = {q: qv, th: tv, K: P["K"], K_c: P["K_c"], M: P["M"], B: P["B"]}
        assert float(m.stiffness.subs(sub)) == pytest.approx(float(sigma.subs(sub)), rel=1e-12)
        assert float(d.A[0, 0].subs(sub)) == pytest.approx(float((sigma / (M * B)).subs(sub)), rel=1e-12)
    for e in (*d.coordinates, d.b[0]):
        assert not e.has(sp.Derivative, sp.re, sp.im, sp.DiracDelta), e


@pytest.mark.parametrize("name", sorted(NONSMOOTH))
def test_nonsmooth_model_generates_and_both_backends_match_sympy(name, tmp_path, monkeypatch):
    m = tiny(name, tau_e=NONSMOOTH[name])
    pkg = f"nonsmooth_{name}"
    monkeypatch.setenv("COMPLIANT_BUILD_DIR", str(tmp_path / "build"))
    pipeline.generate([m], out_dir=tmp_path / pkg, **QUIET)
    monkeypatch.syspath_prepend(str(tmp_path))
    mod = importlib.import_module(f"{pkg}.{name}")
    try:
        _, specs = derivation_and_functions(m)
        for backend in ("c", "casadi"):
            fns = mod.load(backend)
            for k, spec in enumerate(specs):
                if spec.template:
                    continue
                arrays = random_args(mod, spec, 40, seed=10 + k)
                ref = reference(m, spec, arrays, fns.param_vector(None))
                assert np.all(np.isfinite(ref)), spec.name
                got = np.array([call_single(fns, spec, [a[i] for a in arrays]) for i in range(40)])
                assert rel_err(got, ref) <= 1e-10, (backend, spec.name, rel_err(got, ref))
    finally:
        for key in [k for k in sys.modules if k == pkg or k.startswith(pkg + ".")]:
            del sys.modules[key]


def test_the_allowed_functions_are_those_both_printers_translate():
    from symbolic.backends.lowering import CasadiPrinter, CPrinter
    from symbolic.models.base import FUNCTIONS

    x, y = sp.symbols("x y")
    assert set(CasadiPrinter.functions) | {sp.Heaviside, sp.Piecewise} == set(FUNCTIONS)
    for fn in FUNCTIONS:  # each prints in C, to a call of a C99 function or of the helpers
        if fn is sp.Piecewise:
            continue
        expr = fn(x, y, evaluate=False) if fn in (sp.atan2, sp.Max, sp.Min) else fn(x, evaluate=False)
        text = CPrinter().doprint(expr)
        assert "(" in text and "x" in text, (fn, text)
    # a Piecewise with its conditions: a C conditional expression, nested casadi if_else
    pw = sp.Piecewise((x, sp.And(x < 1, y >= 2)), (y, sp.Or(sp.Eq(x, y), sp.Not(x > y))), (2 * x, True))
    assert CPrinter().doprint(pw) == "(y >= 2.0 && x < 1.0 ? x : (x == y || x <= y ? y : 2.0*x))"
    assert CasadiPrinter().print(pw) == ("ca.if_else(ca.logic_and(ca.ge(y, 2.0), ca.lt(x, 1.0)), x, "
                                         "ca.if_else(ca.logic_or(ca.eq(x, y), ca.le(x, y)), y, 2.0*x))")
    with pytest.raises(Exception, match="floor"):
        CPrinter().doprint(sp.floor(x))


@pytest.mark.parametrize("law, node", [
    (K * sp.asinh(PHI), "asinh"), (K * sp.floor(PHI), "floor"), (sp.Function("f")(PHI), "f"),
    (K * sp.erf(PHI), "erf"),
])
def test_unprintable_functions_are_refused_at_construction(law, node):
    """Before the derivation, which would otherwise fail inside sympy (`Can't calculate derivative wrt`)."""
    with pytest.raises(ModelDefinitionError, match=rf"model 'tiny': the flexibility torque uses {node}\b.*log"):
        tiny(tau_e=law)


def test_a_piecewise_without_a_last_true_case_is_refused():
    """Piecewise laws are allowed (issue 23: piecewise linear springs), but one undefined somewhere is not."""
    with pytest.raises(ModelDefinitionError, match=r"model 'tiny': the flexibility torque has a Piecewise without"):
        tiny(tau_e=sp.Piecewise((K * PHI, PHI > 0), (2 * K * PHI, PHI < -1)))
    assert tiny(tau_e=sp.Piecewise((K * PHI, PHI > 0), (2 * K * PHI, True))).potential is not None


def test_symbols_with_assumptions_are_refused_with_the_fix():
    """sp.Symbol('K', positive=True) is not the parameter K: once reported as an unknown symbol named K."""
    Kp = sp.Symbol("K", positive=True)
    with pytest.raises(ModelDefinitionError, match=r"K declared with assumptions .* sp\.Symbol\('K'\)"):
        tiny(tau_e=Kp * PHI)
