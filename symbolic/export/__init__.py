"""Export of the generated C as a Functional Mock-up Unit (FMI 2.0): `codegen export fmu MODEL`.

The FMU holds binaries/linux64/<id>.so (compiled here with the system C compiler), sources/ (the FMI wrapper,
the model's .c/.h and the FMI 2.0 headers, so that a tool can rebuild it elsewhere) and modelDescription.xml.
No Python inside: the wrapper (templates/fmu2.c.jinja) includes the model's .c into one translation unit.
Plant: model exchange and co-simulation (the step: the generated rk4). With a controller the FMU is the closed
loop (sampled at the communication step in co-simulation, continuous in model exchange); with the residual it is
co-simulation only. The archive is deterministic (sorted entries, fixed timestamps) and written atomically.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path

from .fmu import CONTROLLERS, ExportError, describe, guid, model_description, wrapper_context

__all__ = ["CONTROLLERS", "ExportError", "Exported", "export_fmu"]

HERE = Path(__file__).parent
HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
# the flags of the generated package's own libraries (generated/_support.py), so that the FMU computes the same
# doubles; default visibility only for the fmi2* functions (FMI2_Export), not for the model's
CFLAGS = ("-O2", "-std=c99", "-fPIC", "-shared", "-fno-math-errno", "-fvisibility=hidden")
PLATFORM = "linux64"
EPOCH = (1980, 1, 1, 0, 0, 0)  # every archive entry's timestamp: the same bytes for the same sources


@dataclass(frozen=True)
class Exported:
    path: Path
    identifier: str
    compile_seconds: float


def _version() -> str:
    from symbolic.cli import version

    return version()


def render_wrapper(spec, guid_text: str) -> str:
    try:
        import jinja2
    except ImportError:
        raise ExportError("the FMU export renders its C wrapper with jinja2: pip install "
                          "'compliant-codegen[codegen]'") from None
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(HERE / "templates"), undefined=jinja2.StrictUndefined,
                             keep_trailing_newline=True, trim_blocks=True, lstrip_blocks=True, autoescape=False)
    return env.get_template("fmu2.c.jinja").render(**wrapper_context(spec, guid_text))


def fmu_files(model: str, controller: str | None = None, residual: bool = False) -> tuple[object, dict[str, bytes]]:
    """The spec and the archive's text files (path in the FMU -> bytes), binary not included."""
    spec = describe(model, controller, residual)
    src = Path(spec.module.__file__).parent
    m = spec.model
    model_src = {f"sources/{m}.c": (src / f"{m}.c").read_bytes(), f"sources/{m}.h": (src / f"{m}.h").read_bytes()}
    headers = {f"sources/{h}": (HERE / "fmi2" / h).read_bytes() for h in HEADERS}
    headers["sources/LICENSE_fmi2_headers.txt"] = (HERE / "fmi2" / "LICENSE.txt").read_bytes()
    g = guid(spec, {**model_src, "wrapper": render_wrapper(spec, "").encode()})
    wrapper = f"sources/{spec.identifier}_fmi2.c"
    files = {**model_src, **headers, wrapper: render_wrapper(spec, g).encode()}
    files["modelDescription.xml"] = model_description(spec, g, _version(), [Path(wrapper).name]).encode()
    return spec, files


def _compiler() -> str:
    cc = os.environ.get("CC", "cc")
    path = shutil.which(cc)
    if path is None:
        raise ExportError(f"C compiler {cc!r} (from $CC or the default 'cc') not found on PATH: the FMU's binary is "
                          "compiled on this machine; install one (e.g. gcc) or set $CC")
    return path


def compile_binary(sources: Path, identifier: str, out: Path) -> float:
    """cc CFLAGS sources/<identifier>.c -o out -lm; the seconds it took."""
    cmd = [_compiler(), *CFLAGS, "-I", str(sources), str(sources / f"{identifier}_fmi2.c"), "-o", str(out), "-lm"]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        err = proc.stderr.strip().splitlines()
        more = f"\n  ... ({len(err) - 30} more lines)" if len(err) > 30 else ""
        raise ExportError(f"{identifier}: compiling the FMU failed:\n  {' '.join(cmd)}\n" + "\n".join(err[:30]) + more)
    return time.perf_counter() - t0


def write_archive(path: Path, files: dict[str, bytes]) -> None:
    """A zip of files, sorted, fixed timestamps and modes, deflated; written to a temporary file, then renamed."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".fmu")
    os.close(fd)
    try:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
            for name in sorted(files):
                info = zipfile.ZipInfo(name, EPOCH)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = (0o755 if name.endswith(".so") else 0o644) << 16
                zf.writestr(info, files[name])
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def export_fmu(model: str, out_dir: str | os.PathLike = ".", controller: str | None = None,
               residual: bool = False) -> Exported:
    """Write <out_dir>/<identifier>.fmu for `model` (a built-in generated model), the plant or the closed loop
    with `controller` (one of CONTROLLERS that the model has), with the momentum residual output if asked."""
    spec, files = fmu_files(model, controller, residual)
    ident = spec.identifier
    with tempfile.TemporaryDirectory(prefix="fmu-") as tmp:
        src = Path(tmp) / "sources"
        src.mkdir()
        for name, data in files.items():
            if name.startswith("sources/"):
                (src / Path(name).name).write_bytes(data)
        seconds = compile_binary(src, ident, Path(tmp) / f"{ident}.so")
        files[f"binaries/{PLATFORM}/{ident}.so"] = (Path(tmp) / f"{ident}.so").read_bytes()
    path = Path(out_dir) / f"{ident}.fmu"
    write_archive(path, files)
    return Exported(path, ident, seconds)
