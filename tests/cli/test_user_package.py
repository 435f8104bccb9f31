"""A user's own package through the CLI, as a CI gate would run it: `codegen check` with the arguments of the
`codegen generate` before it passes (whatever the order of MODELS, subsets, models removed from MODELS, user models
beside built-ins, the default --out), a real staleness is still reported, and the fix it prints makes it pass.
And a package named `generated` in a user's folder, which hides the installed built-ins: codegen refuses to write
the built-ins there and warns for user models; `python -m runtime run` there says what happened, no traceback."""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT

pytestmark = pytest.mark.usefixtures("lane_free")  # its models are its own and run no batch

MODEL = '''saft({name!r}, params=dict(P, K={k}), potential=K * PHI**2 / 2)'''
HEAD = '''import sympy as sp
from symbolic.catalog import BUILTIN
from symbolic.models import PHI, saft

K = sp.Symbol("K")
P = {"M": 8.333e-3, "B": 0.05, "D_q": 1e-4, "D_theta": 1e-3, "K": 0.1, "m": 0.1, "d": 0.25, "g0": 9.81}
'''


def models_file(path: Path, *names: str, k: float = 0.1, builtin: str | None = None) -> Path:
    """A models file whose MODELS are tiny SAFTs named `names`, in that order (a built-in factory inserted
    second where given)."""
    items = [MODEL.format(name=n, k=k) for n in names]
    if builtin:
        items.insert(1, f"BUILTIN[{builtin!r}]")
    path.write_text(HEAD + "MODELS = [" + ", ".join(items) + "]\n")
    return path


def codegen(*args, cwd, env=None):
    return subprocess.run([sys.executable, str(ROOT / "codegen.py"), *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, env={**os.environ, **(env or {})}, timeout=600)


def ok(proc):
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc


def fix_of(proc) -> tuple[list[str], Path | None]:
    """The command `check` prints after `fix:` (a `codegen` command; `(run in DIR)` where it says so)."""
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("fix: "))[len("fix: "):]
    text, _, where = line.partition("   (run in ")
    argv = shlex.split(text)
    assert argv[:2] == ["codegen", "generate"], line
    return argv[2:], Path(where.rstrip(")")) if where else None


def apply_fix(proc, cwd: Path):
    args, where = fix_of(proc)
    return ok(codegen("generate", *args, cwd=where or cwd))


def index_models(pkg: Path) -> tuple:
    ns: dict = {}
    exec(compile((pkg / "__init__.py").read_text(), "index", "exec"), ns)  # noqa: S102 (our own generated file)
    return ns["MODELS"]


def test_check_passes_after_generate_whatever_the_order_of_models(tmp_path):
    """The regression: MODELS out of alphabetical order made check report __init__.py stale after generate,
    and the fix it printed changed nothing."""
    f = models_file(tmp_path / "m.py", "zeta", "alpha", "mid")
    ok(codegen("generate", "--models-file", f, "--out", "pkg", cwd=tmp_path))
    assert index_models(tmp_path / "pkg") == ("alpha", "mid", "zeta")
    proc = ok(codegen("check", "--models-file", f, "--out", "pkg", cwd=tmp_path))
    assert "pkg/ is up to date" in proc.stdout
    ok(codegen("check", "--full", "--models-file", f, "--out", "pkg", cwd=tmp_path))
    models_file(f, "mid", "zeta", "alpha")  # the same models in another order: nothing to regenerate
    ok(codegen("check", "--models-file", f, "--out", "pkg", cwd=tmp_path))
    assert "0 generated, 3 up to date" in ok(codegen("generate", "--models-file", f, "--out", "pkg",
                                                    cwd=tmp_path)).stdout


def test_a_real_staleness_is_reported_and_the_printed_fix_fixes_it(tmp_path):
    f = models_file(tmp_path / "m.py", "zeta", "alpha")
    ok(codegen("generate", "--models-file", f, "--out", "pkg", cwd=tmp_path))
    models_file(f, "zeta", "alpha", k=0.2)  # both models changed
    proc = codegen("check", "--models-file", f, "--out", "pkg", cwd=tmp_path)
    assert proc.returncode == 1
    assert "zeta: inputs changed (the model definition)" in proc.stdout
    assert "alpha: inputs changed (the model definition)" in proc.stdout
    apply_fix(proc, tmp_path)
    ok(codegen("check", "--models-file", f, "--out", "pkg", cwd=tmp_path))
    index = tmp_path / "pkg" / "__init__.py"  # a hand-edited index, checked from another folder
    index.write_text(index.read_text().replace("'zeta'", "'zeta', 'gone'"))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    proc = codegen("check", "--models-file", f, "--out", tmp_path / "pkg", cwd=elsewhere)
    assert proc.returncode == 1 and "package: pkg/__init__.py is missing or out of date" in proc.stdout, proc.stdout
    assert fix_of(proc)[1] == tmp_path.resolve()  # where the printed (relative) command is to be run
    apply_fix(proc, elsewhere)
    ok(codegen("check", "--models-file", f, "--out", tmp_path / "pkg", cwd=elsewhere))


def test_a_subset_then_the_whole_models(tmp_path):
    f = models_file(tmp_path / "m.py", "zeta", "alpha", "mid")
    ok(codegen("generate", "--models-file", f, "--out", "pkg", "zeta", cwd=tmp_path))
    assert index_models(tmp_path / "pkg") == ("zeta",)
    proc = codegen("check", "--models-file", f, "--out", "pkg", cwd=tmp_path)
    assert proc.returncode == 1 and "alpha: not generated" in proc.stdout and "mid: not generated" in proc.stdout
    assert "zeta" not in proc.stdout.split("fix:")[0].replace("pkg/", ""), proc.stdout  # zeta itself is fresh
    apply_fix(proc, tmp_path)
    ok(codegen("check", "--models-file", f, "--out", "pkg", cwd=tmp_path))
    # a subset generated again leaves the others (and the index) as they are
    ok(codegen("generate", "--models-file", f, "--out", "pkg", "mid", "--force", cwd=tmp_path))
    assert index_models(tmp_path / "pkg") == ("alpha", "mid", "zeta")
    ok(codegen("check", "--models-file", f, "--out", "pkg", cwd=tmp_path))


def test_a_model_removed_from_models_is_reported_then_removed(tmp_path):
    f = models_file(tmp_path / "m.py", "zeta", "alpha", "mid")
    ok(codegen("generate", "--models-file", f, "--out", "pkg", cwd=tmp_path))
    models_file(f, "zeta", "alpha")
    proc = codegen("check", "--models-file", f, "--out", "pkg", cwd=tmp_path)
    assert proc.returncode == 1 and "mid: generated but not in MODELS" in proc.stdout, proc.stdout
    gen = codegen("generate", "--models-file", f, "--out", "pkg", "alpha", cwd=tmp_path)  # a subset keeps it
    assert ok(gen) and (tmp_path / "pkg" / "mid").is_dir()
    gen = apply_fix(proc, tmp_path)
    assert "mid: not in MODELS any more, removed" in gen.stdout
    assert not (tmp_path / "pkg" / "mid").exists() and index_models(tmp_path / "pkg") == ("alpha", "zeta")
    ok(codegen("check", "--models-file", f, "--out", "pkg", cwd=tmp_path))


def test_another_models_file_does_not_remove_a_packages_models(tmp_path):
    """One package per models file: the models of another file's package are never deleted by this one."""
    ok(codegen("generate", "--models-file", models_file(tmp_path / "a.py", "alpha"), "--out", "pkg", cwd=tmp_path))
    proc = codegen("generate", "--models-file", models_file(tmp_path / "b.py", "beta"), "--out", "pkg", cwd=tmp_path)
    assert proc.returncode == 1 and "refusing to remove them" in proc.stderr and "a.py" in proc.stderr, proc.stderr
    assert (tmp_path / "pkg" / "alpha" / "manifest.json").exists() and index_models(tmp_path / "pkg") == ("alpha",)


def test_user_models_beside_a_builtin(tmp_path):
    """A built-in model in a user's MODELS: the index lists it first (catalog order), the others sorted."""
    f = models_file(tmp_path / "m.py", "zeta", "alpha", builtin="saft_elastic")
    ok(codegen("generate", "--models-file", f, "--out", "pkg", cwd=tmp_path))
    assert index_models(tmp_path / "pkg") == ("saft_elastic", "alpha", "zeta")
    ok(codegen("check", "--full", "--models-file", f, "--out", "pkg", cwd=tmp_path))


def test_the_default_out_is_the_same_for_generate_and_check_and_is_warned_about(tmp_path):
    f = models_file(tmp_path / "m.py", "zeta", "alpha")
    gen = ok(codegen("generate", "--models-file", "m.py", cwd=tmp_path))
    assert (tmp_path / "generated" / "zeta" / "manifest.json").exists()
    assert "named like the built-in package `generated`" in gen.stderr and "--out my_controllers" in gen.stderr
    ok(codegen("check", "--models-file", f.name, cwd=tmp_path))
    ok(codegen("check", "--models-file", f, "--out", tmp_path / "generated", cwd=ROOT))  # the same, spelled out
    assert "named like the built-in" not in ok(codegen("generate", "--models-file", f, "--out", "mine",
                                                       cwd=tmp_path)).stderr


# ---------------------------------------------------------------- a ./generated hiding the installed built-ins


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """The toolchain as installed: symbolic/, runtime/ and generated/ under a site-packages folder (what the
    generator and the runtime take for installed), imported through PYTHONPATH; tests/cli/test_install.py does
    the real install from a wheel (slow)."""
    site = tmp_path_factory.mktemp("venv") / "lib" / "site-packages"
    ignore = shutil.ignore_patterns("__pycache__", "_build", ".codegen.lock")
    for name in ("symbolic", "runtime", "generated"):
        shutil.copytree(ROOT / name, site / name, ignore=ignore)
    return site


def installed(site: Path, *args, cwd: Path, tmp: Path):
    env = {**os.environ, "PYTHONPATH": str(site), "COMPLIANT_BUILD_DIR": str(tmp / "cache")}
    return subprocess.run([sys.executable, *map(str, args)], cwd=cwd, capture_output=True, text=True, env=env,
                          timeout=600)


def test_builtins_are_not_generated_into_a_users_folder_where_they_are_installed(site, tmp_path):
    user = tmp_path / "user"
    user.mkdir()
    proc = installed(site, "-m", "symbolic", "generate", "vsa2", cwd=user, tmp=tmp_path)
    assert proc.returncode == 1 and proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "installed, generated already" in proc.stderr and "--out DIR" in proc.stderr
    assert str(site / "generated") in proc.stderr
    assert not (user / "generated").exists()
    proc = installed(site, "-m", "symbolic", "generate", "vsa2", "--out", "my_builtins", cwd=user, tmp=tmp_path)
    assert proc.returncode == 0 and (user / "my_builtins" / "vsa2" / "vsa2.c").exists(), proc.stderr
    assert "named like the built-in" not in proc.stderr
    # check without --out reads the installed package, as generate would have: fresh, and a fix that applies
    assert installed(site, "-m", "symbolic", "check", cwd=user, tmp=tmp_path).returncode == 0
    c_file = site / "generated" / "vsa2" / "vsa2.c"
    text = c_file.read_text()
    c_file.write_text(text + "\n")
    try:
        proc = installed(site, "-m", "symbolic", "check", cwd=user, tmp=tmp_path)
    finally:
        c_file.write_text(text)
    assert proc.returncode == 1 and "vsa2: vsa2.c was edited by hand" in proc.stdout, proc.stdout + proc.stderr
    assert "fix: reinstall compliant-codegen" in proc.stdout, proc.stdout


def test_runtime_run_beside_a_package_named_generated_says_so(site, tmp_path):
    """A user package generated with the default --out (./generated) hides the installed built-ins from Python
    started in its folder: `python -m runtime run vsa2_fbl_matched` there exits 1 with one line naming the
    folder it imported `generated` from and the fix (it was a KeyError traceback); after the fix it runs."""
    user = tmp_path / "user"
    user.mkdir()
    models_file(user / "m.py", "tiny")
    gen = installed(site, "-m", "symbolic", "generate", "--models-file", "m.py", cwd=user, tmp=tmp_path)
    assert gen.returncode == 0 and "named like the built-in package" in gen.stderr, gen.stderr
    run = ("-m", "runtime", "run", "vsa2_fbl_matched", "--no-plots", "--out", tmp_path / "out")
    proc = installed(site, *run, cwd=user, tmp=tmp_path)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr and proc.stderr.count("\n") == 1, proc.stderr
    msg = proc.stderr
    assert msg.startswith("vsa2_fbl_matched: unknown generated model 'vsa2'; generated models: tiny"), msg
    assert f"imported from {user / 'generated'}" in msg and str(site / "generated") in msg, msg
    assert "--out my_controllers" in msg and "run from another folder" in msg, msg
    lib = installed(site, "-c", "import generated; generated.load('vsa2')", cwd=user, tmp=tmp_path)  # the library
    assert lib.returncode == 1 and "a user package named like the built-in one" in lib.stderr, lib.stderr
    # the fix: the user package under another name
    ok(installed(site, "-m", "symbolic", "generate", "--models-file", "m.py", "--out", "my_controllers", cwd=user,
                 tmp=tmp_path))
    shutil.rmtree(user / "generated")
    proc = installed(site, *run, cwd=user, tmp=tmp_path)
    assert proc.returncode == 0 and "vsa2_fbl_matched:" in proc.stdout, proc.stderr
