"""codegen.py: check, deterministic output, skipping, staleness, interruption, user models."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from conftest import MODELS, ROOT

from symbolic import pipeline

pytestmark = pytest.mark.usefixtures("lane_free")  # its models are its own and run no batch


def codegen(*args, env=None, cwd=ROOT):
    return subprocess.run([sys.executable, str(ROOT / "codegen.py"), *args], cwd=cwd, capture_output=True,
                          text=True, env={**os.environ, **(env or {})}, timeout=600)


def test_check_passes_on_the_committed_tree():
    proc = codegen("check")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "up to date" in proc.stdout


def test_no_change_generate_skips_everything(tmp_path):
    out = tmp_path / "pkg"
    shutil.copytree(ROOT / "generated", out, ignore=shutil.ignore_patterns("__pycache__", "_build"))
    proc = codegen("generate", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert f"0 generated, {len(MODELS)} up to date" in proc.stdout
    for name in MODELS:
        assert f"{name}: up to date, skipped" in proc.stdout


def test_hand_edit_is_stale_and_regenerated(tmp_path):
    out = tmp_path / "pkg"
    shutil.copytree(ROOT / "generated", out, ignore=shutil.ignore_patterns("__pycache__", "_build"))
    c_file = out / "vsa2" / "vsa2.c"
    original = c_file.read_text()
    c_file.write_text(original.replace("? 0 : -1;", "? 1 : -1;", 1))
    assert c_file.read_text() != original
    proc = codegen("check", "--out", str(out))
    assert proc.returncode == 1
    assert "vsa2: vsa2.c was edited by hand" in proc.stdout
    assert f"fix: python codegen.py generate --out {out}" in proc.stdout
    proc = codegen("generate", "--out", str(out))
    assert "vsa2: generating" in proc.stdout and "awas: up to date" in proc.stdout
    assert c_file.read_text() == original


def test_generator_change_marks_every_model_stale(tmp_path, monkeypatch):
    monkeypatch.setattr(pipeline.hashing, "GENERATOR_VERSION", "9.9.9")
    problems = pipeline.check(ROOT / "generated")
    assert {p.split(":")[0] for p in problems} >= set(MODELS)
    assert all("inputs changed (the generator's sources" in p for p in problems if not p.startswith("package"))


def test_manifest_records_hash_inputs_ops_and_signatures():
    man = json.loads((ROOT / "generated" / "vsa2" / "manifest.json").read_text())
    assert set(man["inputs"]) == {"model", "generator", "sympy"}  # what changes the bytes, nothing else
    assert man["functions"]["fbl"]["args"] == [["x", 6], ["v", 2], ["p", 9]]
    assert man["functions"]["fbl"]["ops"] > 0
    assert set(man["files"]) == {"__init__.py", "casadi_functions.py", "vsa2.c", "vsa2.h"}


def test_interrupted_generate_leaves_the_old_directory(tmp_path, monkeypatch):
    out = tmp_path / "pkg"
    shutil.copytree(ROOT / "generated", out, ignore=shutil.ignore_patterns("__pycache__", "_build"))
    before = {p.name: p.read_bytes() for p in (out / "awas").iterdir()}
    real = pipeline.emit_model

    class Interrupting(dict):
        def items(self):
            for i, item in enumerate(super().items()):
                if i == 2:
                    raise KeyboardInterrupt  # as if Ctrl-C arrived while writing files
                yield item

    monkeypatch.setattr(pipeline.regenerate, "emit_model", lambda *a, **k: Interrupting(real(*a, **k)))
    with pytest.raises(KeyboardInterrupt):
        pipeline.generate(["awas"], out_dir=out, force=True, progress=lambda s: None)
    assert {p.name: p.read_bytes() for p in (out / "awas").iterdir()} == before
    assert not [p for p in out.iterdir() if p.name.startswith(".") and p.name != pipeline.LOCK]


def test_interruption_between_renames_is_recovered(tmp_path):
    out = tmp_path / "pkg"
    shutil.copytree(ROOT / "generated", out, ignore=shutil.ignore_patterns("__pycache__", "_build"))
    os.replace(out / "awas", out / ".old-awas-12345")  # the old dir was moved away, the new never arrived
    (out / ".tmp-vsa2-xyz").mkdir()
    (out / ".tmp-vsa2-xyz" / "half.c").write_text("int")
    results = pipeline.generate(out_dir=out, progress=lambda s: None)
    assert all(r.action == "fresh" for r in results)
    assert (out / "awas" / "awas.c").exists()
    assert not [p for p in out.iterdir() if p.name.startswith(".") and p.name != pipeline.LOCK]


def test_list_and_help():
    proc = codegen("list")
    assert proc.returncode == 0
    for name in MODELS:
        assert name in proc.stdout
    assert "fresh" in proc.stdout
    helptext = codegen("--help").stdout
    for cmd in ("list", "generate", "check", "build", "clean", "summary"):
        assert cmd in helptext
    bad = codegen("generate", "no_such_model", "--out", "/tmp/unused-out")
    assert bad.returncode == 1 and "unknown model 'no_such_model'" in bad.stderr


USER_MODELS = '''
import sympy as sp
from symbolic.models import PHI, Parameter, saft

K, a = sp.symbols("K a")
exp_spring = saft(
    "saft_exp",
    params=[Parameter("M", 8.333e-3, "kg m^2"), Parameter("B", 0.05, "kg m^2"), Parameter("D_q", 1e-4),
            Parameter("D_theta", 1e-3), Parameter("K", 0.1, "N m/rad"), Parameter("a", 3.0, "1/rad"),
            Parameter("m", 0.1, "kg"), Parameter("d", 0.25, "m"), Parameter("g0", 9.81, "m/s^2")],
    potential=K / a**2 * (sp.cosh(a * PHI) - 1),   # tau_e = (K/a) sinh(a phi), sigma = K cosh(a phi)
    description="SAFT with an exponential spring",
)
MODELS = [exp_spring]
'''


def test_user_model_from_a_potential(tmp_path):
    """A user-defined SAFT (exponential spring) gets all functions, checked against its closed forms."""
    (tmp_path / "my_models.py").write_text(USER_MODELS)
    out = tmp_path / "my_controllers"
    proc = codegen("generate", "--models-file", str(tmp_path / "my_models.py"), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert codegen("check", "--models-file", str(tmp_path / "my_models.py"), "--out", str(out)).returncode == 0
    code = textwrap.dedent("""
        import sys, numpy as np
        sys.modules["sympy"] = None
        sys.path.insert(0, sys.argv[1])
        from my_controllers import saft_exp
        for backend in ("c", "casadi"):
            f = saft_exp.load(backend)
            P = saft_exp.PARAMS
            for x in saft_exp.sample_states(100, seed=2):
                phi = x[0] - x[1]
                sigma = P["K"] * np.cosh(P["a"] * phi)
                assert abs(f.stiffness(x) - sigma) <= 1e-12 * sigma
                A = f.decoupling_matrix(x)[0, 0]
                assert abs(A - sigma / (P["M"] * P["B"])) <= 1e-12 * abs(A)
                v = np.array([0.3])
                u = f.fbl(x, v)
                # u is the torque that makes q'''' = v: check through the drift, y^[4] = b + A u
                assert abs(f.drift(x)[0] + A * u[0] - v[0]) <= 1e-9 * max(1.0, abs(f.drift(x)[0]))
        print("ok")
    """)
    run = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    # and the derived A matches the symbolic expression of the model
    import sympy as sp

    ns: dict = {}
    exec(USER_MODELS, ns)
    from symbolic.derive.lie import derive

    d = derive(ns["exp_spring"])
    K, a, M, B, q, th = sp.symbols("K a M B q theta")
    assert sp.simplify(d.A[0, 0] - K * sp.cosh(a * (q - th)) / (M * B)) == 0
    assert np.isfinite(float(d.b[0].subs({s: 0.1 for s in d.b[0].free_symbols})))


# --- issue 14: an installable library -------------------------------------------------------------------

TINY = '''
import sympy as sp
from symbolic.models import PHI, saft

K = sp.Symbol("K")
P = {"M": 8.333e-3, "B": 0.05, "D_q": 1e-4, "D_theta": 1e-3, "K": 0.1, "m": 0.1, "d": 0.25, "g0": 9.81}
MODELS = [saft("tiny", params=P, potential=K * PHI**2 / 2)]
'''


def _tree(path):
    """Every file under path with its bytes (what "nothing written" compares)."""
    return {p.relative_to(path): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()
            and "__pycache__" not in p.parts}


def test_every_subcommand_takes_models_file_and_out_and_there_is_a_version():
    for cmd in ("list", "generate", "check", "build", "summary", "clean"):
        proc = codegen(cmd, "--help")
        assert proc.returncode == 0, proc.stderr
        assert "--models-file" in proc.stdout and "--out" in proc.stdout, (cmd, proc.stdout)
    assert "--cache" in codegen("clean", "--help").stdout
    version = codegen("--version")
    assert version.returncode == 0 and "compliant-codegen" in version.stdout
    module = subprocess.run([sys.executable, "-m", "symbolic", "--help"], capture_output=True, text=True,
                            cwd=ROOT, timeout=120)
    assert module.returncode == 0 and "generate" in module.stdout, module.stderr


def test_user_models_without_out_go_to_generated_of_the_current_directory(tmp_path):
    (tmp_path / "tiny_models.py").write_text(TINY)
    before = _tree(ROOT / "generated")
    proc = codegen("generate", "--models-file", "tiny_models.py", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "generated" / "tiny" / "manifest.json").exists()
    assert _tree(ROOT / "generated") == before  # the built-in package is not touched
    for cmd in ("list", "check", "build"):  # the same default everywhere
        proc = codegen(cmd, "--models-file", "tiny_models.py", cwd=tmp_path)
        assert proc.returncode == 0, (cmd, proc.stdout, proc.stderr)
        assert "tiny" in proc.stdout + proc.stderr or cmd == "check", (cmd, proc.stdout)


def test_user_models_are_never_written_into_the_builtin_package(tmp_path):
    ns: dict = {}
    exec(TINY, ns)
    before = _tree(ROOT / "generated")
    with pytest.raises(pipeline.OutputError, match="own package: pass out_dir="):
        pipeline.generate(ns["MODELS"], progress=lambda s: None)
    with pytest.raises(pipeline.OutputError, match="is the built-in package"):
        pipeline.generate(ns["MODELS"], out_dir=ROOT / "generated", progress=lambda s: None)
    (tmp_path / "tiny_models.py").write_text(TINY)
    proc = codegen("generate", "--models-file", str(tmp_path / "tiny_models.py"), "--out", str(ROOT / "generated"))
    assert proc.returncode == 1 and "is the built-in package" in proc.stderr, proc.stderr
    assert _tree(ROOT / "generated") == before


def test_an_installed_package_is_never_written(tmp_path, monkeypatch):
    """Where the built-in package is installed, generate refuses it and clean only says where the cache is."""
    out = tmp_path / "site-packages" / "generated"
    shutil.copytree(ROOT / "generated", out, ignore=shutil.ignore_patterns("__pycache__", "_build"))
    (out / "vsa2" / "__pycache__").mkdir()
    (out / pipeline.LOCK).unlink(missing_ok=True)
    before = _tree(out)
    with pytest.raises(pipeline.OutputError, match="installed location"):
        pipeline.generate(["vsa2"], out_dir=out, force=True, progress=lambda s: None)
    said = []
    pipeline.clean(out, progress=said.append)
    assert "clean --cache" in said[0]
    assert _tree(out) == before and (out / "vsa2" / "__pycache__").is_dir()
    assert not (out / pipeline.LOCK).exists()
    monkeypatch.setattr(pipeline.paths, "DEFAULT_OUT", out)  # as if installed: built-ins refused, user models go to
    # ./generated
    monkeypatch.chdir(tmp_path)
    with pytest.raises(pipeline.OutputError, match="installed, generated already"):
        pipeline.default_out()
    assert pipeline.default_out(user_models=True) == tmp_path / "generated"


def test_a_user_package_names_its_import_path_and_regeneration_command(tmp_path):
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "tiny_models.py").write_text(TINY)
    (tmp_path / "proj").mkdir()
    (tmp_path / "proj" / "__init__.py").write_text("")
    out = tmp_path / "proj" / "ctrl"
    proc = codegen("generate", "--models-file", "models/tiny_models.py", "--out", "proj/ctrl", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    command = "codegen generate --models-file models/tiny_models.py --out proj/ctrl"
    index = (out / "__init__.py").read_text()
    assert f"# Regenerate with: {command}" in index and "from proj.ctrl import tiny" in index
    assert "from generated" not in index
    assert f"# Regenerate with: {command}" in (out / "tiny" / "__init__.py").read_text()
    assert f"// Regenerate with: {command}" in (out / "tiny" / "tiny.c").read_text()
    assert pipeline.package_identity(out, tmp_path / "models" / "tiny_models.py").import_path == "proj.ctrl"
    # the same package checked from elsewhere, with other spellings of the paths, is fresh, bytes included
    proc = codegen("check", "--full", "--models-file", str(tmp_path / "models" / "tiny_models.py"), "--out", str(out))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    run = subprocess.run([sys.executable, "-c", "from proj.ctrl import tiny; print(tiny.load('casadi').stiffness("
                          "[0.1, 0, 0, 0]))"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0 and float(run.stdout) == pytest.approx(0.1), run.stderr


def test_check_says_which_input_changed(tmp_path):
    out = tmp_path / "pkg"
    shutil.copytree(ROOT / "generated", out, ignore=shutil.ignore_patterns("__pycache__", "_build"))
    path = out / "vsa2" / "manifest.json"
    man = json.loads(path.read_text())
    man["inputs"]["sympy"], man["input_hash"] = "1.0", "0" * 32
    path.write_text(json.dumps(man))
    proc = codegen("check", "--out", str(out))
    import sympy as sp

    assert proc.returncode == 1
    assert f"vsa2: inputs changed (sympy 1.0 -> {sp.__version__})" in proc.stdout, proc.stdout
    assert "awas: inputs changed" not in proc.stdout


def _support_copy(folder):
    """The runtime support template as the _support.py of a package in folder, imported from there."""
    import importlib.util

    folder.mkdir(parents=True)
    shutil.copy(pipeline.SUPPORT_TEMPLATE, folder / "_support.py")
    name = f"_support_{abs(hash(str(folder)))}"
    spec = importlib.util.spec_from_file_location(name, folder / "_support.py")
    sys.modules[name] = module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_compiled_libraries_go_to_the_user_cache_where_the_package_is_installed(tmp_path, monkeypatch):
    monkeypatch.delenv("COMPLIANT_BUILD_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    import platformdirs

    user = Path(platformdirs.user_cache_dir("compliant-codegen"))
    installed = _support_copy(tmp_path / "venv" / "lib" / "site-packages" / "generated")
    assert installed.cache_dirs() == [user]
    checkout = _support_copy(tmp_path / "work" / "my_controllers")
    assert checkout.cache_dirs() == [tmp_path / "work" / "my_controllers" / "_build", user]
    (tmp_path / "work" / "my_controllers").chmod(0o555)  # a read-only user package: the cache only
    try:
        assert checkout.cache_dirs() == [user] or os.geteuid() == 0  # root writes anywhere
    finally:
        (tmp_path / "work" / "my_controllers").chmod(0o755)
    monkeypatch.setenv("COMPLIANT_BUILD_DIR", str(tmp_path / "mine"))
    assert installed.cache_dirs() == checkout.cache_dirs() == [tmp_path / "mine"]
    assert installed.cache_dirs(tmp_path / "arg") == [tmp_path / "arg"]  # the argument wins
    monkeypatch.delenv("COMPLIANT_BUILD_DIR")
    monkeypatch.setitem(sys.modules, "platformdirs", None)  # missing: $XDG_CACHE_HOME
    assert installed.cache_dirs() == [tmp_path / "xdg" / "compliant-codegen"]


def test_clean_cache_removes_the_user_cache(tmp_path):
    cache = tmp_path / "cache"
    cache.mkdir()
    (cache / "vsa2-0123.so").write_text("x")
    out = tmp_path / "pkg"
    shutil.copytree(ROOT / "generated", out, ignore=shutil.ignore_patterns("__pycache__", "_build"))
    env = {"COMPLIANT_BUILD_DIR": str(cache)}
    assert codegen("clean", "--out", str(out), env=env).returncode == 0
    assert cache.exists()  # clean alone keeps the shared cache
    proc = codegen("clean", "--cache", "--out", str(out), env=env)
    assert proc.returncode == 0 and f"removed {cache}" in proc.stdout, proc.stdout + proc.stderr
    assert not cache.exists()


def _columns_aligned(lines, header_cells):
    """Each header cell starts where its column starts in every line, with a space before it."""
    starts = [lines[0].index(c) for c in header_cells]
    for line in lines[1:]:
        for s in starts[1:]:
            assert line[s - 1] == " " and line[s] != " ", (line, s)
    return starts


def test_list_and_summary_columns_are_aligned(tmp_path):
    (tmp_path / "m.py").write_text(TINY.replace('"tiny"', '"a_model_with_a_very_long_name"'))
    assert codegen("generate", "--models-file", "m.py", cwd=tmp_path).returncode == 0
    proc = codegen("list", "--models-file", "m.py", cwd=tmp_path)
    lines = proc.stdout.splitlines()[1:]
    _columns_aligned(lines, ["model", "typology", "state", "inputs", "status"])
    proc = codegen("list")
    _columns_aligned(proc.stdout.splitlines()[1:], ["model", "typology", "state", "inputs", "status"])
    proc = codegen("summary", "--models-file", "m.py", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    rows = [ln for ln in proc.stdout.splitlines() if ln.startswith("  ")]
    assert rows[0].split() == ["function", "arguments", "output", "ops", "C", "[us]", "casadi", "[us]"]
    starts = [rows[0].index(c) for c in ("arguments", "output")]
    for line in rows[1:]:
        for s in starts:
            assert line[s - 1] == " " and line[s] != " ", line
        assert len(line) == len(rows[0]), line  # the right-aligned last column ends with the header


def test_runtime_list_columns_are_aligned():
    proc = subprocess.run([sys.executable, "-m", "runtime", "list"], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    from runtime.scenarios import SCENARIOS

    col = {line.index(s.description.strip()) for line, s in zip(proc.stdout.splitlines(), SCENARIOS.values())}
    assert len(col) == 1 and col.pop() > max(map(len, SCENARIOS)), proc.stdout


def test_a_torque_without_closed_form_energy_says_to_pass_the_potential(tmp_path):
    """tau_e = K phi + log(1 + exp(a phi)) - log 2 (a stiffness K + a sigmoid): its integral is a polylog, so there
    is no energy function; generate says so and how to get it, and writes a complete package otherwise."""
    (tmp_path / "m.py").write_text(TINY.replace('K = sp.Symbol("K")', 'K, a = sp.symbols("K a")').replace(
        '"g0": 9.81}', '"g0": 9.81, "a": 3.0}').replace(
        "potential=K * PHI**2 / 2", "tau_e=K * PHI + sp.log(1 + sp.exp(a * PHI)) - sp.log(2)"))
    proc = codegen("generate", "--models-file", "m.py", "--out", "pkg", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "tiny: no `energy` function" in proc.stdout and "pass potential=U_e(phi) instead of tau_e=" in proc.stdout
    assert "energy" not in json.loads((tmp_path / "pkg" / "tiny" / "manifest.json").read_text())["functions"]
    assert not [p.name for p in (tmp_path / "pkg").iterdir() if p.name.startswith((".tmp-", ".old-"))]
    assert codegen("check", "--models-file", "m.py", "--out", "pkg", cwd=tmp_path).returncode == 0
