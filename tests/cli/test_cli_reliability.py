"""generate / check / clean never lose a model directory, refuse what is not theirs, and fail in one line.

Every test generates a 1-dof elastic SAFT user model into tmp_path (well under a second per run).
"""

from __future__ import annotations

import fcntl
import os
import stat
import subprocess
import sys
import textwrap
import time

import pytest

from conftest import ROOT

pytestmark = pytest.mark.usefixtures("lane_free")  # its models are its own and run no batch

TINY = '''
import sympy as sp
from symbolic.models import PHI, saft

K = sp.Symbol("K")
P = {"M": 8.333e-3, "B": 0.05, "D_q": 1e-4, "D_theta": 1e-3, "K": 0.1, "m": 0.1, "d": 0.25, "g0": 9.81}
MODELS = [saft("tiny", params=P, potential=K * PHI**2 / 2)]
'''

# Run codegen.main in a child whose os.replace stops before the first rename of the live model directory:
# the run then sits inside its directory swap (new files written in its temp dir). It touches argv[1] when
# it gets there and goes on once argv[2] exists (or after 60 s).
SLOW_SWAP = textwrap.dedent('''
    import os, sys, time
    sys.path.insert(0, sys.argv[3])
    marker, release, args = sys.argv[1], sys.argv[2], sys.argv[4:]
    real = os.replace
    def slow_replace(src, dst, *a, **k):
        if os.path.basename(str(src)) == "tiny" and not os.path.exists(marker):
            open(marker, "w").close()
            deadline = time.monotonic() + 60
            while not os.path.exists(release) and time.monotonic() < deadline:
                time.sleep(0.02)
        return real(src, dst, *a, **k)
    os.replace = slow_replace
    import codegen
    sys.exit(codegen.main(args))
''')

LOADS = textwrap.dedent('''
    import sys
    sys.path.insert(0, sys.argv[1])
    from pkg import tiny
    f = tiny.load("casadi")
    print(f.stiffness([0.1, 0.0, 0.0, 0.0]))
''')


def run(*args, env=None, timeout=120):
    return subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, **(env or {})})


def codegen(*args, env=None):
    return run(str(ROOT / "codegen.py"), *args, env=env)


@pytest.fixture
def tiny(tmp_path):
    models = tmp_path / "tiny_models.py"
    models.write_text(TINY)
    out = tmp_path / "pkg"
    return models, out


def gen_args(models, out, *extra):
    return ["generate", "--models-file", str(models), "--out", str(out), *extra]


def assert_loads(out):
    proc = run("-c", LOADS, str(out.parent))
    assert proc.returncode == 0, proc.stderr
    assert float(proc.stdout) == pytest.approx(0.1)


def assert_one_line_error(proc, *fragments, compiler_output=False):
    """Exit 1 with one line on stderr (a failed compile adds the compiler's command and output)."""
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 or compiler_output, proc.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


def overlapped(tmp_path, first: list[str], second: list[str]):
    """Start `first` and stop it inside its directory swap; start `second`, and let the first go on once the
    second waits for it (says "waiting") or has finished. Returns (first's rc, first's output, second's
    (rc, stdout, stderr))."""
    marker, release = tmp_path / "in_swap", tmp_path / "release"
    a = subprocess.Popen([sys.executable, "-c", SLOW_SWAP, str(marker), str(release), str(ROOT), *first],
                         cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 60
    while not marker.exists():
        assert a.poll() is None, a.communicate()
        assert time.monotonic() < deadline, "the first run never reached its directory swap"
        time.sleep(0.02)
    b_out, b_err = tmp_path / "second.out", tmp_path / "second.err"
    with open(b_out, "w") as fo, open(b_err, "w") as fe:
        b = subprocess.Popen([sys.executable, *second], cwd=ROOT, stdout=fo, stderr=fe, text=True,
                             env={**os.environ, "PYTHONUNBUFFERED": "1"})
        deadline = time.monotonic() + 60
        while b.poll() is None and "waiting" not in b_out.read_text() and time.monotonic() < deadline:
            time.sleep(0.02)
        release.touch()
        a_text = a.communicate(timeout=120)[0]
        b.wait(timeout=120)
    return a.returncode, a_text, (b.returncode, b_out.read_text(), b_err.read_text())


def test_two_generates_into_one_directory_keep_the_model(tiny, tmp_path):
    models, out = tiny
    assert codegen(*gen_args(models, out)).returncode == 0
    rc, a_text, b = overlapped(tmp_path, gen_args(models, out, "--force"),
                               [str(ROOT / "codegen.py"), *gen_args(models, out, "--force")])
    assert rc == 0, a_text
    assert b[0] == 0, b
    assert "waiting" in b[1]
    assert_loads(out)
    assert not [p.name for p in out.iterdir() if p.name.startswith((".tmp-", ".old-"))]
    assert codegen("check", "--models-file", str(models), "--out", str(out)).returncode == 0


def test_clean_during_generate_keeps_the_model(tiny, tmp_path, monkeypatch):
    models, out = tiny
    monkeypatch.setenv("COMPLIANT_BUILD_DIR", str(tmp_path / "build"))  # the children's clean removes this one
    assert codegen(*gen_args(models, out)).returncode == 0
    rc, a_text, b = overlapped(tmp_path, gen_args(models, out, "--force"),
                               [str(ROOT / "codegen.py"), "clean", "--out", str(out)])
    assert rc == 0, a_text
    assert b[0] == 0, b
    assert "waiting" in b[1]
    assert_loads(out)
    assert codegen("check", "--models-file", str(models), "--out", str(out)).returncode == 0


def test_a_held_lock_times_out_with_a_message(tiny):
    models, out = tiny
    assert codegen(*gen_args(models, out)).returncode == 0
    with open(out / ".codegen.lock", "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        t0 = time.monotonic()
        proc = codegen(*gen_args(models, out, "--force"), env={"COMPLIANT_LOCK_TIMEOUT": "1"})
        waited = time.monotonic() - t0
        clean = codegen("clean", "--out", str(out), env={"COMPLIANT_LOCK_TIMEOUT": "0.5"})
    assert_one_line_error(proc, str(out), "another codegen run", "COMPLIANT_LOCK_TIMEOUT")
    assert waited >= 1.0
    assert "waiting" in proc.stdout
    assert_one_line_error(clean, "another codegen run")
    assert_loads(out)


def test_out_that_is_not_a_generated_package_is_refused(tiny):
    models, out = tiny
    out.mkdir()
    (out / "__init__.py").write_text("print('my own package')\n")
    (out / "tiny").mkdir()
    (out / "tiny" / "notes.txt").write_text("mine")
    proc = codegen(*gen_args(models, out))
    assert_one_line_error(proc, str(out), "not a package made by codegen.py")
    assert (out / "__init__.py").read_text() == "print('my own package')\n"
    assert (out / "tiny" / "notes.txt").read_text() == "mine"
    assert sorted(p.name for p in out.iterdir()) == ["__init__.py", "tiny"]
    assert_one_line_error(codegen("clean", "--out", str(out)), "not a package made by codegen.py")


def test_a_user_folder_named_like_the_model_is_not_replaced(tiny):
    """Inside a generated package, a model-named folder without the generator's manifest is the user's."""
    models, out = tiny
    assert codegen(*gen_args(models, out)).returncode == 0
    (out / "tiny" / "manifest.json").unlink()
    (out / "tiny" / "notes.txt").write_text("mine")
    proc = codegen(*gen_args(models, out))
    assert_one_line_error(proc, "tiny", "manifest.json")
    assert (out / "tiny" / "notes.txt").read_text() == "mine"


def test_empty_out_and_existing_generated_package_are_accepted(tiny):
    models, out = tiny
    out.mkdir()
    assert codegen(*gen_args(models, out)).returncode == 0
    proc = codegen(*gen_args(models, out, "--force"))
    assert proc.returncode == 0, proc.stderr
    assert_loads(out)


@pytest.mark.parametrize("umask", [0o022, 0o002, 0o077])
def test_written_files_honour_the_umask(tiny, umask):
    models, out = tiny
    old = os.umask(umask)
    try:
        proc = subprocess.run([sys.executable, str(ROOT / "codegen.py"), *gen_args(models, out)], cwd=ROOT,
                              capture_output=True, text=True, timeout=120)
    finally:
        os.umask(old)
    assert proc.returncode == 0, proc.stderr
    paths = [out, *out.rglob("*")]
    assert len(paths) > 5
    for p in paths:
        if p.name == "__pycache__" or p.parent.name == "__pycache__":
            continue
        mode = stat.S_IMODE(p.stat().st_mode)
        want = (0o777 if p.is_dir() else 0o666) & ~umask
        assert mode == want, (str(p), oct(mode), oct(want))


def test_cli_errors_are_one_line(tiny, tmp_path):
    models, out = tiny
    assert_one_line_error(codegen("build", "nosuch"), "nosuch")
    assert_one_line_error(codegen("summary", "nosuch"), "nosuch")
    assert_one_line_error(codegen(*gen_args(models, out, "nosuch")), "no model 'nosuch'", "tiny")
    assert not out.exists()
    broken = tmp_path / "broken.py"
    broken.write_text("MODELS = [\n")
    assert_one_line_error(codegen(*gen_args(broken, out)), str(broken), "SyntaxError")
    assert_one_line_error(codegen(*gen_args(tmp_path / "missing.py", out)), "missing.py")
    raising = tmp_path / "raising.py"
    raising.write_text("import sympy\nMODELS = [1 / 0]\n")
    assert_one_line_error(codegen(*gen_args(raising, out)), str(raising), "ZeroDivisionError")
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    assert_one_line_error(codegen(*gen_args(models, a_file / "pkg")), str(a_file))
    assert_one_line_error(codegen(*gen_args(models, a_file)), str(a_file))
    # --debug shows the traceback
    debug = codegen("--debug", *gen_args(broken, out))
    assert debug.returncode == 1 and "Traceback" in debug.stderr


def test_build_without_a_compiler_is_one_line(tmp_path):
    env = {"COMPLIANT_BUILD_DIR": str(tmp_path / "build")}
    assert_one_line_error(codegen("build", "saft_elastic", env={**env, "CC": "false"}), "saft_elastic", "failed",
                          compiler_output=True)
    assert_one_line_error(codegen("build", "saft_elastic", env={**env, "CC": "no-such-cc"}), "no-such-cc")


def test_corrupt_library_is_rebuilt_or_one_line(tmp_path):
    """A library whose bytes and sidecar hash were both replaced passes the checksum but not the loader: it is
    rebuilt. A compiler that only ever produces such files gets a one-line error."""
    env = {"COMPLIANT_BUILD_DIR": str(tmp_path / "build")}
    proc = codegen("build", "saft_elastic", env=env)
    if proc.returncode != 0 and "not found" in proc.stderr:
        pytest.fail("this test needs a C compiler")
    assert proc.returncode == 0, proc.stderr
    (lib,) = (tmp_path / "build").glob("saft_elastic-*.so")
    lib.write_bytes(b"not a shared library")
    import hashlib

    lib.with_name(lib.name + ".sha256").write_text(hashlib.sha256(lib.read_bytes()).hexdigest() + "\n")
    assert codegen("build", "saft_elastic", env=env).returncode == 0
    assert lib.stat().st_size > 1000
    fake = tmp_path / "fake-cc"  # "compiles" into a file that no loader accepts
    fake.write_text('#!/bin/sh\nwhile [ $# -gt 1 ]; do [ "$1" = -o ] && echo garbage > "$2"; shift; done\n')
    fake.chmod(0o755)
    env = {"COMPLIANT_BUILD_DIR": str(tmp_path / "build2"), "CC": str(fake)}
    assert_one_line_error(codegen("build", "saft_elastic", env=env), "cannot be loaded")


@pytest.mark.parametrize("error", ["GravityDerivationError", "ObserverDerivationError", "DerivationError",
                                   "ModelDefinitionError", "UnsupportedExpression"])
def test_derivation_errors_are_one_line(tiny, error):
    """Errors raised deep in the derivation reach main() and come out as one line, whatever the command."""
    models, out = tiny
    code = textwrap.dedent(f'''
        import sys
        sys.path.insert(0, sys.argv[1])
        import codegen
        from symbolic import pipeline
        from symbolic.derive import gravity, lie, observers
        from symbolic.backends import lowering
        from symbolic import models
        cls = {{"GravityDerivationError": gravity.GravityDerivationError,
               "ObserverDerivationError": observers.ObserverDerivationError,
               "DerivationError": lie.DerivationError, "ModelDefinitionError": models.ModelDefinitionError,
               "UnsupportedExpression": lowering.UnsupportedExpression}}["{error}"]
        def fail(*a, **k):
            raise cls("model 'tiny': cannot be derived")
        pipeline.regenerate.emit_model = fail
        sys.exit(codegen.main(sys.argv[2:]))
    ''')
    proc = run("-c", code, str(ROOT), *gen_args(models, out))
    assert_one_line_error(proc, "model 'tiny': cannot be derived")
