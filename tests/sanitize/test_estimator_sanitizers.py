"""runtime/c/estimator.c under AddressSanitizer and UndefinedBehaviorSanitizer: tests/sanitize/estimator_driver.c
calls every public entry point of estimator.h with normal and adversarial inputs (NaN, inf, 1e300, -1e40, zero
period, huge and negative sizes and indices, minimal and maximal configs) and must run clean: exit 0, every
check of the driver holding, no sanitizer report."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SRC = ROOT / "runtime" / "c"
DRIVER = Path(__file__).resolve().parent / "estimator_driver.c"
SANITIZE = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-g", "-O1", "-fno-omit-frame-pointer"]
ENV = {**os.environ, "ASAN_OPTIONS": "detect_leaks=0:abort_on_error=0:exitcode=99",  # no heap in estimator.c
       "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1"}


def _cc() -> str:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        pytest.fail("no C compiler: the C estimator needs cc (or $CC)")
    return cc


@pytest.fixture(scope="module")
def sanitizers(tmp_path_factory) -> str:
    """The compiler, if it builds and runs a sanitized program; else the test is skipped with the reason."""
    cc, tmp = _cc(), tmp_path_factory.mktemp("probe")
    (tmp / "probe.c").write_text("int main(void) { return 0; }\n")
    build = subprocess.run([cc, *SANITIZE, str(tmp / "probe.c"), "-o", str(tmp / "probe")], capture_output=True,
                           text=True)
    if build.returncode != 0:
        pytest.skip(f"{cc} cannot build with -fsanitize=address,undefined (libasan/libubsan missing?): "
                    f"{build.stderr.strip()[-300:]}")
    run = subprocess.run([str(tmp / "probe")], capture_output=True, text=True, env=ENV, timeout=30)
    if run.returncode != 0:  # e.g. ASan cannot map its shadow memory under this kernel or sandbox
        pytest.skip(f"sanitized programs do not run here (rc {run.returncode}): {run.stderr.strip()[-300:]}")
    return cc


def test_estimator_runs_clean_under_asan_and_ubsan(sanitizers, tmp_path):
    exe = tmp_path / "estimator_driver"
    build = subprocess.run([sanitizers, "-std=c99", *SANITIZE, "-Wall", "-Wextra", "-I", str(SRC),
                            str(SRC / "estimator.c"), str(DRIVER), "-lm", "-o", str(exe)], capture_output=True,
                           text=True)
    assert build.returncode == 0, build.stderr
    run = subprocess.run([str(exe)], capture_output=True, text=True, env=ENV, timeout=60)
    report = [line for line in run.stderr.splitlines() if "Sanitizer" in line or "runtime error" in line]
    assert run.returncode == 0 and not report, f"rc {run.returncode}:\n{run.stderr[-4000:]}"
    assert "all checks passed" in run.stdout
