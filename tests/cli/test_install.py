"""Issue 14, as a new user: the wheel installed into a fresh venv gives a `codegen` command that generates a
user model into the user's directory; the built-in models load through C with their libraries in the per-user
cache; nothing under site-packages changes after installation, nor survives uninstallation; and the dependency
ranges install and run with their oldest numpy (1.26), scipy and casadi.

Slow: both build or resolve through pip (PyPI as configured on this machine), a few minutes in all.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import textwrap
import shlex
import re
from pathlib import Path

import pytest

from conftest import ROOT

pytestmark = pytest.mark.slow

USE = textwrap.dedent('''
    import numpy as np
    from my_controllers import saft_exp
    from runtime import simulate
    import generated

    f = saft_exp.load()
    assert f.backend == "c", f.backend
    x = np.array(saft_exp.NOMINAL_STATE)
    u = f.fbl(x, [0.3])
    assert np.all(np.isfinite(u)) and u.shape == (1,), u
    r = simulate(f, 0.2, x, lambda t, x: [0.0])
    assert r.states.shape[1] == 4 and np.all(np.isfinite(r.states))
    v = generated.load("vsa2")
    assert v.backend == "c", v.backend
    print(float(v.fbl(np.array(generated.vsa2.NOMINAL_STATE), [0.1, 0.0])[0]))
''')


def _readme_section() -> tuple[list[str], list[str]]:
    """The ```python and ```sh blocks of the manual's "Use it in your own project" (docs/guide/own-project.md)."""
    section = (ROOT / "docs" / "guide" / "own-project.md").read_text()
    assert section.startswith("# Use it in your own project\n")
    return re.findall(r"```python\n(.*?)```", section, re.S), re.findall(r"```sh\n(.*?)```", section, re.S)


def _run(cmd, cwd, env=None, timeout=900):
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)
    assert proc.returncode == 0, f"{cmd}\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc


def _snapshot(root: Path) -> dict[str, str]:
    """Every file under root (bytecode caches included) with its content hash."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() or p.is_symlink() and p.exists()}


def _source_copy(dest: Path) -> Path:
    """The working tree as a fresh clone would have it (tracked and new, not ignored, files)."""
    names = _run(["git", "ls-files", "-co", "--exclude-standard", "-z"], ROOT).stdout.split("\0")
    for name in filter(None, names):
        src = ROOT / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)
    return dest


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The project's wheel, built once from a copy of the working tree as a fresh clone has it."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = _source_copy(tmp / "src")
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp / "dist"), str(src)], tmp)
    return next((tmp / "dist").glob("compliant_codegen-*.whl"))


@pytest.fixture(scope="module")
def installed(tmp_path_factory, wheel):
    """The wheel, installed with the `codegen` and `plot` extras into a fresh venv (exact versions from
    constraints.txt, so pip reuses what `make venv` fetched), as the manual's "Use it in your own project" says."""
    tmp = tmp_path_factory.mktemp("install")
    _run([sys.executable, "-m", "venv", str(tmp / "venv")], tmp)
    bin_ = tmp / "venv" / "bin"
    _run([str(bin_ / "pip"), "install", "-q", "-c", str(ROOT / "constraints.txt"), f"{wheel}[codegen,plot]"], tmp)
    site = Path(_run([str(bin_ / "python"), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                     tmp).stdout.strip())
    env = {k: v for k, v in os.environ.items() if not k.startswith(("COMPLIANT_", "PYTHON", "VIRTUAL_ENV"))}
    env.update(XDG_CACHE_HOME=str(tmp / "cache"), HOME=str(tmp / "home"), PATH=f"{bin_}{os.pathsep}{env['PATH']}")
    (tmp / "home").mkdir()
    work = tmp / "work"  # outside the repository and its copy
    work.mkdir()
    return bin_, site, env, work


def test_a_new_user_generates_imports_and_simulates_without_writing_site_packages(installed):
    bin_, site, env, work = installed
    assert (site / "generated" / "vsa2" / "vsa2.c").exists() and (site / "symbolic" / "cli.py").exists()
    # issue 15: the built-in arms' URDFs (and licenses) are package data, read from the installed package
    assert (site / "symbolic" / "spatial" / "data" / "LICENSE.panda").exists()
    assert all((site / top / "py.typed").exists() for top in ("symbolic", "runtime", "generated"))  # PEP 561
    chain = _run([str(bin_ / "python"), "-c", "from symbolic.spatial.catalog import URDF_DIR\n"
                  "from symbolic.spatial.urdf import load_chain\n"
                  "print(URDF_DIR, len(load_chain(URDF_DIR / 'panda.urdf', 'panda_link0', 'panda_hand_tcp').bodies))"],
                 work, env).stdout.split()
    assert Path(chain[0]).is_relative_to(site) and chain[1] == "7", chain
    before = _snapshot(site)

    helptext = _run([str(bin_ / "codegen"), "--help"], work, env).stdout
    for cmd in ("list", "generate", "check", "build", "summary", "clean"):
        assert cmd in helptext
    assert "(compliant-codegen) 0.1.0" in _run([str(bin_ / "codegen"), "--version"], work, env).stdout
    assert "generate" in _run([str(bin_ / "python"), "-m", "symbolic", "--help"], work, env).stdout
    checked = _run([str(bin_ / "codegen"), "check"], work, env).stdout  # the installed built-ins are fresh
    assert "up to date" in checked, checked

    python_blocks, sh_blocks = _readme_section()
    (work / "my_models.py").write_text(python_blocks[0])
    commands = [ln.split("#")[0].strip() for block in sh_blocks[1:] for ln in block.splitlines()]
    commands = [shlex.split(c) for c in commands if c]
    assert commands[0][:2] == ["codegen", "generate"], commands
    for cmd in commands:  # the manual's generate and check
        _run([str(bin_ / cmd[0]), *cmd[1:]], work, env)
    index = (work / "my_controllers" / "__init__.py").read_text()
    assert "from my_controllers import saft_exp" in index
    assert "codegen generate --models-file my_models.py --out my_controllers" in index
    _run([str(bin_ / "python"), "-c", python_blocks[1]], work, {**env, "MPLBACKEND": "Agg"})

    used = _run([str(bin_ / "python"), "-c", USE], work, env)
    assert float(used.stdout) == float(used.stdout)  # a number, not nan
    assert list((work / "my_controllers" / "_build").glob("saft_exp-*.so")), "a user package keeps its library"
    cache = Path(env["XDG_CACHE_HOME"]) / "compliant-codegen"
    assert list(cache.glob("vsa2-*.so")), f"the built-in library goes to the user cache {cache}"
    _run([str(bin_ / "codegen"), "build", "vsa2"], work, env)
    _run([str(bin_ / "codegen"), "list"], work, env)
    _run([str(bin_ / "codegen"), "clean"], work, env)
    _run([str(bin_ / "codegen"), "clean", "--cache"], work, env)
    assert not cache.exists()

    after = _snapshot(site)
    changed = sorted(k for k in before.keys() | after.keys() if before.get(k) != after.get(k))
    assert not changed, f"files under site-packages changed: {changed[:20]}"

    _run([str(bin_ / "pip"), "uninstall", "-y", "-q", "compliant-codegen"], work, env)
    left = [p for name in ("generated", "symbolic", "runtime") for p in (site / name).rglob("*") if p.is_file()] \
        if any((site / n).exists() for n in ("generated", "symbolic", "runtime")) else []
    assert not left, f"uninstalling left {left[:10]}"


#: The oldest minor release of each runtime range in pyproject.toml (numpy 1.26: ROS 2 Jazzy's).
OLDEST = ["numpy<1.27", "scipy<1.14", "casadi<3.7", "platformdirs<4"]

OLDEST_USE = textwrap.dedent('''
    import casadi, numpy, scipy
    from runtime import scenarios
    import generated

    print(numpy.__version__, scipy.__version__, casadi.__version__)
    _, m, _ = scenarios.run("saft_elastic_collision_reaction", "out", plots=False)  # C, simulate, residual, metrics
    assert 0.01 < m["contact_torque_integral_Nms"] < 0.03 and m["detected_at_s"] is not None, m
    k = generated.load("vsa2", "casadi")
    print(float(k.fbl(numpy.array(generated.vsa2.NOMINAL_STATE), [0.1, 0.0])[0]))
''')


def test_the_oldest_numpy_scipy_and_casadi_of_the_ranges_install_and_run_the_runtime(tmp_path, wheel):
    """The project installed (no extras) with the oldest releases of its ranges, numpy 1.26 (ROS 2 Jazzy's) and
    scipy 1.13, runs a scenario through the C backend (simulation, collision residual, the contact metrics whose
    integral was numpy 2's np.trapezoid) and a casadi function. Before issue 27 numpy>=2.0 refused numpy 1.26.
    (--no-compile: what runs compiles its own bytecode; this venv is not checked for writes.)"""
    _run([sys.executable, "-m", "venv", str(tmp_path / "venv")], tmp_path)
    bin_ = tmp_path / "venv" / "bin"
    _run([str(bin_ / "pip"), "install", "-q", "--no-compile", str(wheel), *OLDEST], tmp_path)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("COMPLIANT_", "PYTHON", "VIRTUAL_ENV"))}
    env.update(XDG_CACHE_HOME=str(tmp_path / "cache"), HOME=str(tmp_path))
    used = _run([str(bin_ / "python"), "-c", OLDEST_USE], tmp_path, env).stdout.split()
    assert used[0].startswith("1.26.") and used[1].startswith("1.13.") and used[2].startswith("3.6."), used
    assert float(used[3]) == float(used[3]), used  # a number, not nan
