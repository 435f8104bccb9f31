"""codegen.py: check, deterministic output, skipping, staleness, interruption, user models."""

from __future__ import annotations

import filecmp
import json
import os
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from conftest import MODELS, ROOT
from symbolic import pipeline


def codegen(*args, env=None, cwd=ROOT):
    return subprocess.run([sys.executable, str(ROOT / "codegen.py"), *args], cwd=cwd, capture_output=True,
                          text=True, env={**os.environ, **(env or {})}, timeout=600)


def test_check_passes_on_the_committed_tree():
    proc = codegen("check")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "up to date" in proc.stdout


@pytest.mark.slow  # two full generations, the arms included: about 30 s
def test_regeneration_is_byte_identical_across_hash_seeds(tmp_path):
    """Generate from scratch in two processes with different PYTHONHASHSEED; both equal the commit."""
    for seed in ("0", "4242"):
        out = tmp_path / f"gen{seed}"
        proc = codegen("generate", "--out", str(out), env={"PYTHONHASHSEED": seed})
        assert proc.returncode == 0, proc.stderr
        cmp = filecmp.dircmp(ROOT / "generated", out, ignore=["__pycache__", "_build", pipeline.LOCK])
        for name in MODELS:
            sub = cmp.subdirs[name]
            assert not sub.diff_files and not sub.left_only and not sub.right_only, (seed, name, sub.diff_files)
        assert not cmp.diff_files, cmp.diff_files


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
    monkeypatch.setattr(pipeline, "GENERATOR_VERSION", "9.9.9")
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

    monkeypatch.setattr(pipeline, "emit_model", lambda *a, **k: Interrupting(real(*a, **k)))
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
