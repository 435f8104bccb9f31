"""The emitted text itself: Jinja2 templates rendered with StrictUndefined, line lengths, docstrings that keep
symbol case and double no word, the C header's units and provenance, and powers lowered to multiplications
and sqrt in both backends (also in CasADi's own code generator)."""

from __future__ import annotations

import math
import re
import subprocess
import sys
from functools import lru_cache

import pytest
import sympy as sp

from conftest import MODELS, ROOT, specs
from symbolic import catalog, pipeline
from symbolic.backends import render
from symbolic.backends.casadi_py import emit_casadi_module
from symbolic.backends.lowering import CasadiPrinter, CPrinter, UnsupportedExpression, lower

TEMPLATES = ("model.c.jinja", "model.h.jinja", "casadi_functions.py.jinja", "model_init.py.jinja")
# a word twice in a row ("the the"); "the thesis" and "A(x) A0" are not
DOUBLED = re.compile(r"\b([A-Za-z]+) \1\b")


@lru_cache(maxsize=None)
def emitted(name: str) -> dict[str, str]:
    return pipeline.emit_model(catalog.get(name), pipeline.generator_hash())


def docstrings(text: str) -> list[str]:
    return re.findall(r'"""(.*?)"""', text, re.S)


def check_text(name: str, files: dict[str, str]) -> None:
    """Python at most 120 columns, C statements at most ~120, docstrings with no doubled word and the
    first word of each spec doc as written (a symbol keeps its case)."""
    for fname, text in files.items():
        if fname == "manifest.json":
            continue
        width = max(len(line) for line in text.splitlines())
        assert width <= 120, f"{name}/{fname}: a line of {width} columns"
    init = files["__init__.py"]
    for doc in docstrings(init) + docstrings(files["casadi_functions.py"]):
        m = DOUBLED.search(doc)
        assert m is None, f"{name}: doubled word {m.group(0)!r} in docstring {doc[:80]!r}"
    for spec in specs(name).values():
        first = spec.doc.split(" ", 1)[0]
        starts = [first]
        if first.isalpha() and first.islower() and len(first) > 1:  # an ordinary word may be capitalized
            starts.append(first[0].upper() + first[1:])
        m = re.search(rf'def {spec.name}\(.*?"""(\S+)', init, re.S)
        assert m and m.group(1) in starts, f"{name}.{spec.name}: docstring starts {m and m.group(1)!r}, not {first!r}"


def test_doubled_word_check_fails_on_doubled_words():
    assert DOUBLED.search("returns the the state")
    assert not DOUBLED.search("the thesis value, A(x) A0(x0)")


def test_missing_context_value_is_an_error():
    import jinja2

    with pytest.raises(jinja2.UndefinedError, match="functions"):
        render.render("casadi_functions.py.jinja", banner="#", name="m", np=1, nx=2, helpers="", has_solves=False,
                      max_substeps=1, newton_iterations=1, newton_tol="1e-12")


def test_templates_are_packaged_and_hashed():
    files = pipeline.generator_files()
    for t in TEMPLATES:
        assert render.TEMPLATES / t in files, f"{t} is not in the generator hash"
    import fnmatch
    import tomllib

    globs = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    for t in TEMPLATES:  # shipped in the wheel: matched by a package-data glob of symbolic.backends
        assert any(fnmatch.fnmatch(f"templates/{t}", g) for g in globs["symbolic.backends"]), t


def test_emitted_code_does_not_import_jinja():
    """generated/ and runtime/ are usable without the build-time dependencies."""
    code = ("import sys, generated.vsa2, generated._support, runtime; "
            "assert 'jinja2' not in sys.modules and 'sympy' not in sys.modules, sorted(sys.modules)")
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True, timeout=120)


def test_saft_elastic_renders_and_reads_well():
    name = "saft_elastic"
    files = emitted(name)
    check_text(name, files)
    assert files == pipeline.emit_model(catalog.get(name), pipeline.generator_hash()), "emission is not deterministic"


@pytest.mark.slow
@pytest.mark.parametrize("name", MODELS)
def test_every_model_renders_and_reads_well(name):
    """On the committed files: byte-identical to a fresh emission (codegen check, and the hash-seed test)."""
    folder = ROOT / "generated" / name
    check_text(name, {f.name: f.read_text() for f in sorted(folder.iterdir()) if f.is_file()})


@pytest.mark.parametrize("name", ["saft_elastic", "arm2_elastic"])
def test_header_documents_units_and_provenance(name):
    model = catalog.get(name)
    header = emitted(name)[f"{name}.h"]
    n = len(model.state) // 2
    for i, s in enumerate(model.state_names()):
        assert f" *   x[{i}] {s} [{'rad' if i < n else 'rad/s'}]" in header
    for i, u in enumerate(model.inputs):
        assert f" *   u[{i}] {u.name} [N m]" in header
    for i, p in enumerate(model.params):
        line = rf"^ \*   p\[{i}\] {re.escape(p.name)} \[{re.escape(p.unit or '1')}\] {p.tag}\b"
        assert re.search(line, header, re.M), f"{name}: parameter {p.name} without its unit and tag"
    assert "T thesis value, D derived, A assumed, U user" in header


def test_c_printer_lowers_powers_and_refuses_unknown_nodes():
    x, y = sp.symbols("x y")
    pr = CPrinter()
    helpers = {f"p{n}": (lambda k: lambda t: t ** k)(n) for n in range(2, 9)} | {"sqrt": math.sqrt}
    for e in (x ** sp.Rational(5, 2), (x + y) ** sp.Rational(-3, 2), x ** sp.Rational(7, 2), (x + y) ** 6, 1 / x ** 3,
              y / (x + y) ** sp.Rational(3, 2)):
        text = pr(e)
        assert "pow(" not in text, text
        value = eval(text, helpers | {"x": 1.7, "y": 0.4})  # the C text is also a Python expression
        assert value == pytest.approx(float(e.subs({x: 1.7, y: 0.4})), rel=1e-14), text
    for const in (sp.pi / 4, sp.sqrt(2), 1 / sp.pi, sp.pi / 2 + x):  # sympy's C99 printer emits POSIX M_PI_4 ...
        text = pr(const)
        assert "M_" not in text, text
        assert eval(text, helpers | {"x": 0.3}) == pytest.approx(float(const.subs(x, 0.3)), rel=1e-15), text
    assert pr(sp.sign(x)) == "sgn(x)" and pr(sp.Heaviside(x)) == "hvs(x)" and pr(sp.pi) == repr(float(sp.pi))
    for bad in (sp.gamma(x), sp.floor(x), sp.Function("f")(x), sp.E * x):
        with pytest.raises(UnsupportedExpression, match="no translation for the C backend"):
            pr(bad)


def test_casadi_printer_lowers_half_integer_powers():
    x = sp.Symbol("x")
    pr = CasadiPrinter()
    for e in (x ** sp.Rational(-3, 2), x ** sp.Rational(5, 2), x ** sp.Rational(7, 2), (x + 1) ** sp.Rational(5, 2)):
        assert "**" not in pr(e), pr(e)


def test_casadi_code_generator_emits_no_pow_for_vsa2_fbl(tmp_path):
    """vsa2's fbl has x^(-3/2) terms: SX x**1.5 is a CONSTPOW node that casadi.CodeGenerator prints as pow()."""
    ca = pytest.importorskip("casadi")
    model = catalog.get("vsa2")
    low = lower(specs("vsa2")["fbl"])
    assert any(isinstance(e, sp.Pow) and not e.exp.is_Integer
               for a in low.assignments for e in sp.preorder_traversal(a[1])), "fbl has no fractional power"
    namespace: dict = {}
    exec(emit_casadi_module(model, [low], "# test"), namespace)
    fbl = namespace["build"]()["fbl"]
    cg = ca.CodeGenerator("fbl.c")
    cg.add(fbl)
    text = cg.dump()
    assert len(re.findall(r"\bpow\(", text)) == 0, [m for m in text.splitlines() if "pow(" in m][:5]
    assert "sqrt(" in text


@pytest.mark.parametrize("name", ["saft_elastic", "arm2_elastic"])
def test_methods_are_annotated_for_ides(name):
    """Every method of Functions names its arguments as FUNCTIONS does and annotates them and its return."""
    import ast

    tree = ast.parse(emitted(name)["__init__.py"])
    cls = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "Functions")
    methods = {f.name: f for f in cls.body if isinstance(f, ast.FunctionDef)}
    assert set(methods) == set(specs(name))
    for fname, spec in specs(name).items():
        f = methods[fname]
        args = [a.arg for a in f.args.args]
        expected = [a.name for a in spec.args if a.name not in ("tau_ext", "guess")]
        assert args[1:len(expected) + 1] == expected and "p" in args, (fname, args)
        assert all(a.annotation is not None for a in f.args.args[1:]), f"{name}.{fname}: an argument lacks a type"
        assert f.returns is not None, f"{name}.{fname}: no return type"
        assert ast.get_docstring(f), f"{name}.{fname}: no docstring"
