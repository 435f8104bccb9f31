"""Issue 27 sections 3 and 4: the packages' layout (no models <-> spatial cycle, the pipeline's one-job modules,
py.typed, numpy 1.26 compatibility), the CLIs' messages (logging with -v / -q, did you mean, help without internal
file names, one line per study) and the note before a long first compile."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import tomllib

import numpy as np
import pytest

from conftest import ROOT


def _imports(path) -> set[str]:
    """The modules a file imports, relative imports resolved against its package (symbolic.x.y)."""
    package = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = package.split(".")[:len(package.split(".")) - node.level + 1] if node.level else []
            mod = ".".join([*base, *(node.module.split(".") if node.module else [])])
            out |= {mod} | {f"{mod}.{a.name}" for a in node.names}
    return out


def test_symbolic_models_imports_nothing_of_symbolic_spatial_nor_the_catalog():
    """The cycle models <-> spatial is gone: spatial builds on models, models (lazily or not) never on spatial; the
    catalog of all built-ins (symbolic.catalog) sits above both."""
    for path in sorted((ROOT / "symbolic" / "models").glob("*.py")):
        bad = sorted(m for m in _imports(path) if m.startswith(("symbolic.spatial", "symbolic.catalog")))
        assert not bad, f"{path.name} imports {bad}"
    for path in sorted((ROOT / "symbolic" / "spatial").glob("*.py")):
        assert not [m for m in _imports(path) if m.startswith("symbolic.catalog")], path.name
    from symbolic import catalog

    assert list(catalog.BUILTIN)[-2:] == ["panda_saft", "ur5_saft"] and "vsa2" in catalog.BUILTIN


def test_an_arm_actuation_names_only_the_1dof_actuators():
    """An actuation entry naming an arm is refused with the 1-dof models only (before, the list held panda_saft
    and ur5_saft, as if they were 1-dof actuators)."""
    from symbolic.models import ModelDefinitionError
    from symbolic.spatial.model import _catalog_joint

    with pytest.raises(ModelDefinitionError, match="the 1-dof models are saft_elastic, .*awas, rigid$"):
        _catalog_joint("a", "j1", "panda_saft")


def test_every_pipeline_module_is_hashed_unless_it_cannot_change_an_emitted_byte():
    from symbolic import pipeline
    from symbolic.pipeline import hashing

    modules = {p.name for p in (ROOT / "symbolic" / "pipeline").glob("*.py")}
    hashed = {p.name for p in pipeline.generator_files() if p.parent.name == "pipeline"}
    assert set(hashing.NOT_HASHED) <= modules and hashed == modules - set(hashing.NOT_HASHED)
    assert {"emit.py", "hashing.py", "identity.py", "regenerate.py", "outdir.py"} <= hashed
    assert pipeline.generate.__module__ == "symbolic.pipeline.regenerate"  # the facade re-exports


def test_every_shipped_package_is_typed():
    """PEP 561: py.typed in each top-level package the wheel ships, and in the package data."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    tops = [g.rstrip("*") for g in project["packages"]["find"]["include"]]
    assert sorted(tops) == ["generated", "runtime", "symbolic"]
    for top in tops:
        assert (ROOT / top / "py.typed").is_file(), top
        assert "py.typed" in project["package-data"][top], top
    from symbolic import pipeline

    assert "py.typed" in pipeline.package_files(["m"], "0" * 64)  # every generated package, a user's too


def test_trapezoid_runs_on_numpy_1_and_2(monkeypatch):
    """runtime._compat.trapezoid: np.trapezoid where numpy 2 has it, np.trapz on numpy 1.26 (no np.trapezoid)."""
    from runtime._compat import trapezoid

    t = np.linspace(0.0, 1.0, 11)
    assert trapezoid(t**2, t) == pytest.approx(0.335, abs=1e-12)  # the trapezoid rule's value, not 1/3
    monkeypatch.delattr(np, "trapezoid")
    monkeypatch.setattr(np, "trapz", lambda y, x: 42.0, raising=False)
    assert trapezoid(t**2, t) == 42.0


def run(*args, timeout=300):
    return subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def test_runtime_help_names_commands_not_internal_files():
    proc = run("-m", "runtime", "--help")
    assert proc.returncode == 0, proc.stderr
    assert "runtime/" not in proc.stdout and ".py" not in proc.stdout, proc.stdout
    for command in ("list", "run", "demo", "sweep"):
        assert f"\n    {command} " in proc.stdout, proc.stdout
    assert "-q" in run("-m", "runtime", "run", "--help").stdout


def test_sweep_list_is_one_line_per_study_and_an_unknown_study_gets_did_you_mean():
    from runtime.studies import builtin

    proc = run("-m", "runtime", "sweep", "--list")
    lines = proc.stdout.splitlines()
    assert proc.returncode == 0 and len(lines) == len(builtin()), proc.stdout
    for line, name in zip(lines, builtin()):
        assert line.startswith(name + " ") and ".toml" not in line and len(line.split()) > 3, line
    bad = run("-m", "runtime", "sweep", "fbl_robustnes")
    assert bad.returncode == 1 and "did you mean fbl_robustness?" in bad.stderr, bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1, bad.stderr


def test_unknown_names_get_did_you_mean():
    proc = run("codegen.py", "generate", "vsa3", "--out", "/tmp/unused-out")
    assert proc.returncode == 1 and "unknown model 'vsa3' (did you mean 'vsa2'?)" in proc.stderr, proc.stderr
    proc = run("codegen.py", "build", "panda_sat")
    assert proc.returncode == 1 and "(did you mean 'panda_saft'?)" in proc.stderr, proc.stderr
    proc = run("-m", "runtime", "run", "vsa2_colision")
    assert proc.returncode == 1 and "did you mean vsa2_collision?" in proc.stderr, proc.stderr


def test_generate_messages_follow_v_and_q(tmp_path):
    """The library's messages are `symbolic` log records: INFO on stdout by default, each function's op count
    with -v (DEBUG), none with -q; errors stay one line on stderr."""
    out = tmp_path / "pkg"
    quiet = run("codegen.py", "generate", "saft_elastic", "--out", str(out), "-q")
    assert quiet.returncode == 0 and "generating" not in quiet.stdout and not quiet.stderr, quiet
    assert "1 generated" in quiet.stdout  # the result
    loud = run("codegen.py", "generate", "saft_elastic", "--out", str(out), "--force", "-v")
    assert "saft_elastic: generating" in loud.stdout and "saft_elastic.fbl: " in loud.stdout, loud.stdout
    plain = run("codegen.py", "generate", "saft_elastic", "--out", str(out), "--force")
    assert "saft_elastic: generating" in plain.stdout and "ops after CSE" not in plain.stdout, plain.stdout
    helptext = run("codegen.py", "generate", "--help").stdout
    assert "named like a Python module" in " ".join(helptext.split()), helptext


def test_a_large_first_compile_is_announced(tmp_path, monkeypatch):
    """panda_saft's first C compile (seconds) is announced with what, where, how long and how to build
    ahead; a small model's is not, nor a built library's."""
    import importlib

    from runtime.cli_logging import first_compile_notice

    monkeypatch.setenv("COMPLIANT_BUILD_DIR", str(tmp_path / "cache"))
    panda = importlib.import_module("generated.panda_saft")
    monkeypatch.setattr(panda._support, "_LOADED", {})  # as in a fresh process
    note = first_compile_notice(panda)
    assert note is not None and "panda_saft.c" in note and str(tmp_path / "cache") in note, note
    assert "lines" in note and "takes about" in note and "codegen build panda_saft" in note, note
    assert first_compile_notice(importlib.import_module("generated.vsa2")) is None


def test_no_compile_note_for_a_library_loaded_in_this_process(tmp_path, monkeypatch):
    """A model whose library this process has loaded compiles nothing on its next load, whatever the build
    directory now: no note (before, a second load into another cache announced a compile that never came)."""
    import importlib

    import generated
    from runtime import cli_logging

    generated.load("vsa2")
    monkeypatch.setenv("COMPLIANT_BUILD_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(cli_logging, "LARGE_LINES", 1000)
    assert cli_logging.first_compile_notice(importlib.import_module("generated.vsa2")) is None


@pytest.mark.parametrize("package", ["jinja2", "sympy"])
def test_a_missing_codegen_package_names_it_and_the_extra(package, monkeypatch, capsys):
    """Without jinja2 (before, only sympy was checked: a traceback from the templates) or sympy, `codegen` says
    which package is missing and the extra to install, in one line."""
    from symbolic import cli

    import logging

    log = logging.getLogger("symbolic")
    for attr in ("handlers", "propagate", "level"):  # main() configures the CLI's handlers: undone after the test
        monkeypatch.setattr(log, attr, list(log.handlers) if attr == "handlers" else getattr(log, attr))
    monkeypatch.setitem(sys.modules, package, None)  # import raises ImportError
    assert cli.main(["list"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and package in err and "compliant-codegen[codegen]" in err, err


@pytest.mark.usefixtures("lane_free")  # the note, not the lanes: a third of the compile
def test_runtime_run_announces_the_first_compile_of_a_large_model(tmp_path):
    """Through generated.load inside announcing_first_compiles (what `python -m runtime run` wraps each scenario
    in): the note comes once, before the compile, and not for the library then cached. vsa2 stands in for a large
    model (the threshold lowered), so that the test compiles 1 s of C; in a fresh process, so that no library is
    loaded yet whatever ran before in this one."""
    code = """
import logging, sys
import generated
from runtime import cli_logging
cli_logging.LARGE_LINES = 1000
logging.basicConfig(stream=sys.stdout, level=logging.INFO, format="%(message)s")
real = generated.load
with cli_logging.announcing_first_compiles():
    generated.load("vsa2", build_dir=None)
    generated.load("vsa2")
assert generated.load is real
"""
    env = {**os.environ, "COMPLIANT_BUILD_DIR": str(tmp_path / "cache"), "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    notes = [line for line in out.stdout.splitlines() if "compiling its generated C" in line]
    assert len(notes) == 1 and notes[0].startswith("vsa2: ") and "codegen build vsa2" in notes[0], out.stdout
