"""The compiled-library cache (issue 12, minor findings): found again when $CC changes, a read-only directory
falls back to the next one, a corrupt library with a matching checksum is rebuilt, and four processes
loading a cold cache build it once and all get the same results."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from generated import _support, saft_elastic
from generated._support import BuildError

from conftest import ROOT

pytestmark = pytest.mark.usefixtures("lane_free")  # tests of the cache, not of the SIMD lanes


@pytest.fixture
def cold(tmp_path, monkeypatch):
    """An empty cache directory, and nothing loaded in this process."""
    monkeypatch.setenv(_support.BUILD_DIR_ENV, str(tmp_path / "cache"))
    monkeypatch.setattr(_support, "_LOADED", {})
    return tmp_path / "cache"


def _value(f) -> float:
    return float(f.fbl(np.array(saft_elastic.NOMINAL_STATE), [0.3])[0])


def test_valid_library_is_found_when_cc_changes(cold, monkeypatch):
    expected = _value(saft_elastic.load("c"))
    built = sorted(cold.glob("saft_elastic-*.so"))
    assert len(built) == 1
    monkeypatch.setattr(_support, "_LOADED", {})
    monkeypatch.setenv("CC", "false")  # a "compiler" that would fail: not needed for an intact library
    assert _value(saft_elastic.load("c")) == expected
    monkeypatch.setattr(_support, "_LOADED", {})
    monkeypatch.setenv("CC", "no-such-compiler-xyz")
    assert _value(saft_elastic.load("c")) == expected
    assert sorted(cold.glob("saft_elastic-*.so")) == built


def test_build_errors_name_the_compiler_and_source(cold, monkeypatch):
    monkeypatch.setenv("CC", "false")
    with pytest.raises(BuildError, match=r"model saft_elastic: compiling .*saft_elastic\.c failed"):
        _support.load_library(saft_elastic)


def test_unwritable_cache_directory_falls_back_to_the_next(tmp_path, monkeypatch):
    """A cache directory that cannot be written (here a path under a regular file, which even root cannot
    create) is skipped; the library is built into the next one."""
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    monkeypatch.setattr(_support, "cache_dirs", lambda override=None: [blocker / "_build", tmp_path / "user-cache"])
    monkeypatch.setattr(_support, "_LOADED", {})
    _value(saft_elastic.load("c"))
    assert len(list((tmp_path / "user-cache").glob("saft_elastic-*.so"))) == 1
    monkeypatch.setattr(_support, "cache_dirs", lambda override=None: [blocker / "a", blocker / "b"])
    monkeypatch.setattr(_support, "_LOADED", {})
    with pytest.raises(BuildError, match="no writable cache directory.*COMPLIANT_BUILD_DIR"):
        _support.load_library(saft_elastic)


LOAD_AND_PRINT = textwrap.dedent("""
    import numpy as np
    from generated import saft_elastic
    f = saft_elastic.load("c")
    print(repr(float(f.fbl(np.array(saft_elastic.NOMINAL_STATE), [0.3])[0])))
""")


def _load_elsewhere(cache: Path) -> subprocess.Popen:
    """A fresh process (nothing dlopen'ed yet) loading saft_elastic through the cache `cache`."""
    return subprocess.Popen([sys.executable, "-c", LOAD_AND_PRINT], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env={**os.environ, _support.BUILD_DIR_ENV: str(cache)})


def test_corrupt_library_with_matching_checksum_is_rebuilt(cold):
    expected = _value(saft_elastic.load("c"))
    lib = next(cold.glob("saft_elastic-*.so"))
    lib.unlink()
    lib.write_bytes(b"\x7fELF garbage")
    _support._write_atomic(lib.with_name(lib.name + ".sha256"), _support._sha256(lib) + "\n")  # "valid" sidecar
    out, err = _load_elsewhere(cold).communicate(timeout=120)
    assert float(out) == expected, err
    assert lib.stat().st_size > 1000 and _support._intact(lib)


def test_sidecar_honours_the_umask(cold):
    old = os.umask(0o022)
    try:
        _support.load_library(saft_elastic)
    finally:
        os.umask(old)
    sidecar = next(cold.glob("*.sha256"))
    assert sidecar.stat().st_mode & 0o777 == 0o644


def test_four_processes_loading_a_cold_cache(tmp_path):
    cache = tmp_path / "cache"
    procs = [_load_elsewhere(cache) for _ in range(4)]
    outs = [p.communicate(timeout=120) for p in procs]
    assert [p.returncode for p in procs] == [0] * 4, outs
    assert len({o for o, _ in outs}) == 1
    assert len(list(cache.glob("saft_elastic-*.so"))) == 1 and len(list(cache.glob("*.so"))) == 2  # + extension
    assert not [p for p in cache.iterdir() if p.name.startswith(".tmp-")]
    lib = next(cache.glob("saft_elastic-*.so"))
    assert _support._intact(lib)


def test_generated_c_compiles_without_warnings(tmp_path):
    """Every generated model under the strict warning set of the issue (-Werror)."""
    cc = _support.find_compiler()
    flags = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wconversion", "-Wshadow", "-Werror", "-O1",
             "-fsyntax-only"]
    for d in sorted(Path(ROOT, "generated").iterdir()):
        if (d / "manifest.json").exists():
            proc = subprocess.run([cc, *flags, "-I", str(d), str(d / f"{d.name}.c")], capture_output=True, text=True)
            assert proc.returncode == 0, f"{d.name}:\n{proc.stderr}"


def test_load_takes_the_cache_directory_as_an_argument(tmp_path, monkeypatch):
    monkeypatch.setattr(_support, "_LOADED", {})
    import generated

    expected = _value(saft_elastic.load("c"))
    monkeypatch.setattr(_support, "_LOADED", {})
    assert _value(generated.load("saft_elastic", "c", build_dir=tmp_path / "mine")) == expected
    assert len(list((tmp_path / "mine").glob("saft_elastic-*.so"))) == 1


def test_one_joint_models_build_at_O3_and_arms_at_O2():
    """model_flags(module): -O3 for a one-joint model (its rollouts, the same bits), -O2 for an arm; the library
    the module loads is the one built with its own flags (the cache name hashes them)."""
    from generated import panda_saft, vsa2  # the modules only: nothing compiled

    assert "-O3" in _support.model_flags(vsa2) and "-O2" not in _support.model_flags(vsa2)
    assert "-O2" in _support.model_flags(panda_saft) and "-O3" not in _support.model_flags(panda_saft)
    assert _support.model_flags() == _support.model_flags(panda_saft)
    src = Path(vsa2.__file__).parent, ("vsa2.c", "vsa2.h")
    assert _support.library_path(vsa2) == _support.cached_library_path(
        "vsa2", *src, _support.optimized(_support.model_flags()))
    assert _support.library_path(vsa2) != _support.cached_library_path("vsa2", *src, _support.model_flags())
