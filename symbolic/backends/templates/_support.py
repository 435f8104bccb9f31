"""Runtime support of the generated model modules: parameters, input checks, the C and casadi backends.

Needs numpy, and a C compiler (backend "c") or casadi (backend "casadi"); never sympy. The C library of a
model is compiled on first use into a cache whose file names carry the hash of the C source, header and
flags, next to a .sha256 of the library itself: a stale library is never found under the new name, and a
corrupt one fails the checksum (or the loader) and is rebuilt.

Loaded objects are safe to share between threads: each thread calls C through its own workspace (input,
parameter and output buffers), every argument is checked for shape and type and copied into it (any strides,
any real dtype), and the C functions check finiteness and parameter ranges themselves.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# -fno-math-errno lets sqrt inline; the generated code reports non-finite results itself, not via errno.
CFLAGS = ("-O2", "-std=c99", "-fPIC", "-shared", "-fno-math-errno")
BUILD_DIR_ENV = "COMPLIANT_BUILD_DIR"


class ModelInputError(ValueError):
    """Bad input: wrong shape, unknown parameter, non-numeric or complex value, parameter out of range."""


class EvaluationError(FloatingPointError):
    """A generated function could not produce a finite, valid result at the given input."""


class CheckError(EvaluationError):
    """A validity check of a generated function failed (e.g. singular decoupling matrix)."""


class RolloutError(EvaluationError):
    """A compiled rollout stopped: .step is the failing control period, .result the partial arrays, .status
    the C status."""

    def __init__(self, message: str, step: int, result: "Rollout", status: int = -1) -> None:
        super().__init__(message)
        self.step, self.result, self.status = step, result, status


@dataclass(frozen=True)
class Rollout:
    states: "np.ndarray"  # (n + 1, nx), NaN after a failure
    inputs: "np.ndarray"  # (n, nu)
    saturated: "np.ndarray"  # (n,) bit j: input j was clipped in that period


@dataclass(frozen=True)
class Rollouts:
    """N rollouts from rollouts(): row i failed where status[i] != 0 (its arrays NaN from period step[i] on)."""

    states: "np.ndarray"  # (N, n + 1, nx)
    inputs: "np.ndarray"  # (N, n, nu)
    saturated: "np.ndarray"  # (N, n)
    status: "np.ndarray"  # (N,) 0, or the C status of the failing controller or plant call
    step: "np.ndarray"  # (N,) the failing control period, -1 where the row succeeded
    errors: tuple = ()  # (N,) why row i failed, as rollout() would raise it; "" where it succeeded


@dataclass(frozen=True)
class RolloutSummary:
    """N rollouts from rollouts_summary(): what a study's metrics need, without every state and input. Row i
    failed where status[i] != 0 (as in rollouts(): its arrays NaN after period step[i])."""

    positions: "np.ndarray"  # (N, n + 1, LINKS) the link positions at every instant
    outputs: "np.ndarray"  # (N, n // every + 1, ny) the outputs y = h(x) at instants 0, every, 2 every, ...
    input_max: "np.ndarray"  # (N,) max |u| over the periods and inputs (after the limit)
    saturated_periods: "np.ndarray"  # (N,) periods with a clipped input
    range_step: "np.ndarray"  # (N,) the first instant outside the mechanical range (a margin not > 0), -1: none
    range_margins: "np.ndarray"  # (N, len(RANGE)) range_margin at range_step (NaN where none)
    range_failed: "np.ndarray"  # (N,) the first instant whose range_margin failed (not finite), -1: none
    outputs_failed: "np.ndarray"  # (N,) the first recorded instant whose outputs failed, -1: none
    status: "np.ndarray"  # (N,) 0, or the C status of the failing controller or plant call
    step: "np.ndarray"  # (N,) the failing control period, -1 where the row succeeded
    errors: tuple = ()  # (N,) why row i failed, as rollout() would raise it; "" where it succeeded


class CompilerNotFound(RuntimeError):
    pass


class BuildError(RuntimeError):
    pass


@dataclass(frozen=True)
class Signature:
    name: str
    args: tuple[tuple[str, int], ...]  # (name, size), C argument order, p implicit and last
    out_name: str
    shape: tuple[int, ...]
    checks: tuple[str, ...]  # messages of the validity checks, status k -> checks[k - 1]
    doc: str
    parts: tuple[tuple[str, int], ...] = ()  # named parts of the output (the method splits them)

    @property
    def size(self) -> int:
        return int(np.prod(self.shape, dtype=int)) if self.shape else 1


# ---------------------------------------------------------------------------------------------- helpers


def _state_text(module, x) -> str:
    try:
        return ", ".join(f"{n}={float(v):.6g}" for n, v in zip(module.STATE, np.ravel(x)))
    except (TypeError, ValueError):
        return repr(x)


def _names_for(module, sig: Signature, argname: str) -> tuple[str, ...]:
    return {"x": module.STATE, "u": module.INPUT, "tau_ext": module.EXTERNAL}.get(
        argname, tuple(f"{argname}{i + 1}" for i in range(dict(sig.args)[argname]))
    )


def _show(value) -> str:
    """A short repr for messages (an int of 10**400 digits has none: Python refuses to print it)."""
    import reprlib

    try:
        return reprlib.repr(value)
    except ValueError:
        return f"an int of about {int(value.bit_length() * 0.30103)} digits"


def _real_array(label: str, what: str, value, dtype=float) -> np.ndarray:
    """value as a float64 array: the one conversion of every argument, parameter and option array. Takes real
    numbers (Python and numpy ints and floats, nested sequences of them, real arrays); refuses with
    ModelInputError, naming `what`, complex values, bools, text, None, ragged nestings, objects that are not
    real numbers and ints too large for a float64 (numpy would drop an imaginary part with a warning, turn
    True into 1.0 and "2" into 2.0, or fail with an OverflowError or its own message)."""
    if type(value) is np.ndarray and value.dtype.kind in "fiu":
        return value.astype(dtype, copy=False)
    if isinstance(value, (bool, np.bool_, str, bytes)) or value is None or \
            isinstance(value, (list, tuple)) and _holds_bool(value):
        raise ModelInputError(f"{label}: {what} must be a real number or array of them, got {_show(value)}")
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError, OverflowError):  # a ragged nesting, an object numpy cannot read
        raise ModelInputError(f"{label}: {what} must be numeric (a number or a regular array of numbers), got "
                              f"{_show(value)}") from None
    kind = arr.dtype.kind
    if kind in "fiu":
        return arr.astype(dtype, copy=False)
    if kind == "c" or kind == "O" and any(isinstance(v, (complex, np.complexfloating)) for v in arr.flat):
        raise ModelInputError(f"{label}: {what} must be real, got a complex value {_show(value)}")
    if kind == "O":
        out = np.empty(arr.shape, dtype=dtype)
        for i, v in enumerate(arr.flat):
            if isinstance(v, (bool, np.bool_, str, bytes)) or v is None:
                break
            try:
                out.flat[i] = float(v)
            except OverflowError:
                raise ModelInputError(f"{label}: {what} holds {_show(v)}, too large for a float64 (at most about "
                                      f"1.8e308)") from None
            except (TypeError, ValueError):
                break
        else:
            return out
    raise ModelInputError(f"{label}: {what} must be numeric (real numbers), got {_show(value)}"
                          f"{' (bools)' if kind == 'b' else ''}")


def _holds_bool(seq, depth: int = 0) -> bool:
    """A bool anywhere in nested lists or tuples (numpy reads [True, 0.5] as [1.0, 0.5] without a word)."""
    return depth < 32 and any(isinstance(v, (bool, np.bool_)) or isinstance(v, (list, tuple)) and
                              _holds_bool(v, depth + 1) for v in seq)


MAX_THREADS = 1024


def thread_count(label: str, threads) -> int | None:
    """`threads` of batch() and rollouts(): None (the default) or an integer from 1 to MAX_THREADS."""
    if threads is None:
        return None
    if isinstance(threads, (int, np.integer)) and not isinstance(threads, (bool, np.bool_)) \
            and 1 <= threads <= MAX_THREADS:
        return int(threads)
    raise ModelInputError(f"{label}: threads must be None (the default) or an integer from 1 to {MAX_THREADS}, "
                          f"got {_show(threads)}")


BOUND_RULES = {">": "the model divides by it, or its checks need it nonzero",
               ">=": "a mass, length, inertia, damping or stiffness", "!=": "the model divides by it"}


class Parameters:
    """p = None (nominal), a dict overriding some parameters, or a vector from vector()."""

    def __init__(self, module) -> None:
        self.model = module.MODEL
        self.names = tuple(module.PARAMS)
        self.index = {n: i for i, n in enumerate(self.names)}
        self.info = module.PARAM_INFO
        self.bounds = module.PARAM_BOUNDS
        self.nominal = np.array([module.PARAMS[n] for n in self.names], dtype=float)
        self.nominal.flags.writeable = False

    def vector(self, p=None) -> np.ndarray:
        """The parameter vector of p (not checked for range: see problem()); may be p itself."""
        if p is None:
            return self.nominal
        if isinstance(p, dict):
            unknown = [k for k in p if k not in self.index]
            if unknown:
                raise ModelInputError(
                    f"model {self.model}: unknown parameter(s) {', '.join(map(repr, unknown))}; "
                    f"known parameters: {', '.join(self.names)}"
                )
            vec = self.nominal.copy()
            for k, val in p.items():
                arr = _real_array(f"model {self.model}", f"parameter {k!r}", val)
                if arr.shape != ():
                    raise ModelInputError(f"model {self.model}: parameter {k!r} must be a number, got {val!r}")
                vec[self.index[k]] = arr
            return vec
        if isinstance(p, (np.ndarray, list, tuple)):
            arr = _real_array(f"model {self.model}", "p", p)
            if arr.shape == (len(self.names),):
                return arr
        raise ModelInputError(
            f"model {self.model}: p must be None (nominal), a dict name -> value, or a real vector of "
            f"length {len(self.names)} in the order ({', '.join(self.names)}); got {type(p).__name__} "
            f"with shape {np.shape(p) if isinstance(p, (np.ndarray, list, tuple)) else None}"
        )

    def problem(self, vec: np.ndarray) -> str | None:
        """Why the vector is not a valid parameter set (a non-finite value, a value out of its physical
        range: symbolic/backends/params.py), or None."""
        for name, v in zip(self.names, vec):
            unit = self.info[name][0]
            if not np.isfinite(v):
                return f"parameter {name!r} [{unit}] = {float(v)} must be finite"
            op = self.bounds.get(name)
            if op and not (v > 0.0 if op == ">" else v >= 0.0 if op == ">=" else v != 0.0):
                return f"parameter {name!r} [{unit}] = {float(v)!r} must be {op} 0 ({BOUND_RULES[op]})"
        return None

    def valid_rows(self, R: np.ndarray) -> np.ndarray:
        """(N,) bool: problem(R[i]) is None, for the rows of R (N, len(names)) at once."""
        R = np.asarray(R, dtype=float)
        ok = np.all(np.isfinite(R), axis=1)
        for name, op in self.bounds.items():
            if not op:
                continue
            v = R[:, self.index[name]]
            ok &= (v > 0.0) if op == ">" else (v >= 0.0) if op == ">=" else (v != 0.0)
        return ok

    def checked(self, p=None) -> np.ndarray:
        """vector(p), refused with ModelInputError unless finite and in range."""
        vec = self.vector(p)
        if p is not None and (why := self.problem(vec)):
            raise ModelInputError(f"model {self.model}: {why}; pass a valid value in p")
        return vec


def zeros(n: int) -> np.ndarray:
    """A read-only vector of n zeros (a default argument nobody can change)."""
    z = np.zeros(n)
    z.flags.writeable = False
    return z


class ThreadValue:
    """One value per thread (the Newton warm start): threads never see each other's."""

    def __init__(self) -> None:
        self._local = threading.local()

    def get(self):
        return getattr(self._local, "value", None)

    def set(self, value) -> None:
        self._local.value = value


class _Function:
    """Common input handling and error reporting of one generated function."""

    def __init__(self, owner: "ModelFunctions", sig: Signature) -> None:
        self.owner, self.sig, self.module = owner, sig, owner.module
        self.label = f"{self.module.MODEL}.{sig.name}"

    def split(self, args: tuple, p) -> tuple[tuple, object]:
        """(arguments, p): p may come as one positional argument after the function's own."""
        k = len(self.sig.args)
        if len(args) == k + 1 and p is None:
            return args[:k], args[k]
        if len(args) != k:
            raise ModelInputError(f"{self.label}: takes {k} arguments ({', '.join(a for a, _ in self.sig.args)}) "
                                  f"and p, got {len(args)}")
        return args, p

    def coerce(self, i: int, a) -> np.ndarray:
        argname, size = self.sig.args[i]
        arr = _real_array(self.label, f"argument {argname}", a)
        if arr.shape == (size,):
            return arr
        if size == 1 and arr.shape == ():
            return arr.reshape(1)
        if argname == "tau_ext" and arr.shape == () and arr == 0.0:  # arms: no external torque on any joint
            return np.zeros(size)
        names = _names_for(self.module, self.sig, argname)
        raise ModelInputError(
            f"{self.label}: argument {argname} must be a 1-D array of shape ({size},) in the order "
            f"({', '.join(names)}); got shape {arr.shape}"
        )

    def coerce_rows(self, i: int, a) -> np.ndarray:
        argname, size = self.sig.args[i]
        arr = np.ascontiguousarray(_real_array(self.label, f"batch argument {argname}", a))
        if size == 1 and arr.ndim == 1:
            arr = arr.reshape(-1, 1)
        if arr.ndim != 2 or arr.shape[1] != size:
            names = _names_for(self.module, self.sig, argname)
            raise ModelInputError(
                f"{self.label}: batch argument {argname} must have shape (N, {size}), rows in the order "
                f"({', '.join(names)}); got shape {arr.shape}"
            )
        return arr

    def failure(self, code: int, inputs: list[np.ndarray], p, out) -> EvaluationError:
        why = self.owner.parameters.problem(self.owner.parameters.vector(p))
        if why:  # status -2 or -3 from a parameter
            return ModelInputError(f"{self.label}: {why}; pass a valid value in p")
        bad = [
            f"{name}[{j}] ({_names_for(self.module, self.sig, name)[j]}) = {v}"
            for (name, _), arr in zip(self.sig.args, inputs)
            for j, v in enumerate(np.ravel(arr))
            if not np.isfinite(v)
        ]
        where = f"at x = ({_state_text(self.module, inputs[0])})"
        if bad:
            return EvaluationError(f"{self.label}: input is not finite: {', '.join(bad)}")
        if self.sig.name != "mass_matrix" and (why := self.owner.mass_matrix_problem(inputs[0], p)):
            return ModelInputError(f"{self.label}: {why}")  # an arm's M(q) singular because of p
        if code > 0:
            got = "" if out is None else \
                f" (result {self.sig.out_name} = {np.array2string(np.ravel(out), precision=6)})"
            return CheckError(f"{self.label}: {self.sig.checks[code - 1]} {where}{got}")
        return EvaluationError(
            f"{self.label}: the result {self.sig.out_name} is not finite {where} (p = {p!r}); the state is "
            f"outside the model's valid range (domain: {self.module.DOMAIN})"
        )


# ------------------------------------------------------------------------------------------------ C


_F64 = np.dtype(np.float64)


class _Workspace:
    """One thread's buffers for one C function: inputs, parameters, output, and the pointer tuples."""

    __slots__ = ("bufs", "pbuf", "out", "nominal_args", "p_args")

    def __init__(self, sig: Signature, nominal: np.ndarray) -> None:
        self.bufs = tuple(np.zeros(size) for _, size in sig.args)
        self.pbuf = np.zeros(nominal.size)
        self.out = np.zeros(sig.size)
        ptrs = tuple(b.ctypes.data for b in self.bufs)
        self.nominal_args = (*ptrs, nominal.ctypes.data, self.out.ctypes.data)  # nominal: read-only, shared
        self.p_args = (*ptrs, self.pbuf.ctypes.data, self.out.ctypes.data)


class _CFunction(_Function):
    """Calls into C through a per-thread workspace: every argument is checked (shape, real dtype) and copied
    into the workspace, so C only ever sees contiguous float64 buffers of the right size, and no two threads
    share a buffer. C checks finiteness and parameter ranges (status -2, -3)."""

    def __init__(self, owner: "ModelFunctions", sig: Signature, lib: ctypes.CDLL) -> None:
        super().__init__(owner, sig)
        k = len(sig.args)
        self.fn = getattr(lib, f"{self.module.MODEL}_{sig.name}")
        self.fn.restype, self.fn.argtypes = ctypes.c_int, [ctypes.c_void_p] * (k + 2)
        self.bfn = getattr(lib, f"{self.module.MODEL}_{sig.name}_batch")
        self.bfn.restype = ctypes.c_int
        self.bfn.argtypes = [ctypes.c_long] + [ctypes.c_void_p] * (k + 3)
        self.scalar = sig.shape == ()
        self._local = threading.local()
        ext = extension()
        self.kernel = None if ext is None else ext.Kernel(
            ctypes.cast(self.fn, ctypes.c_void_p).value, ctypes.cast(self.bfn, ctypes.c_void_p).value,
            tuple(size for _, size in sig.args), tuple(sig.shape), owner.parameters.nominal, self.slow)

    def slow(self, *args, p=None):
        """The kernel's fallback: convert and check every argument, call, and report a failed status."""
        args, p = self.split(args, p)
        canon = [np.ascontiguousarray(self.coerce(i, a)) for i, a in enumerate(args)]
        pv = np.ascontiguousarray(self.owner.parameters.vector(p), dtype=float)
        status, out = self.kernel.status(*canon, pv)
        if status:
            raise self.failure(status, canon, p, out)
        return out.item() if self.scalar else out.reshape(self.sig.shape)

    def __call__(self, *args, p=None):
        """The function at args (p may be the last positional argument): through the kernel where the
        extension is built, else through this thread's ctypes workspace."""
        if self.kernel is not None:
            return self.kernel(*args) if p is None else self.kernel(*args, p)
        args, p = self.split(args, p)
        try:
            ws = self._local.ws
        except AttributeError:  # this thread's first call
            ws = self._local.ws = _Workspace(self.sig, self.owner.parameters.nominal)
        for i, (a, b) in enumerate(zip(args, ws.bufs)):
            if type(a) is np.ndarray and a.dtype is _F64 and a.shape == b.shape:
                b[:] = a  # any strides: the copy makes it contiguous
            elif type(a) is float and b.size == 1:
                b[0] = a
            else:
                b[:] = self.coerce(i, a)
        if p is None:
            status = self.fn(*ws.nominal_args)
        else:
            ws.pbuf[:] = self.owner.parameters.vector(p)
            status = self.fn(*ws.p_args)
        if status:
            raise self.failure(status, [b.copy() for b in ws.bufs], p, ws.out)
        return ws.out.item() if self.scalar else ws.out.reshape(self.sig.shape).copy()

    def batch(self, *arrays, p=None, threads: int | None = None) -> np.ndarray:
        threads = thread_count(self.label, threads)
        rows = [self.coerce_rows(i, a) for i, a in enumerate(arrays)]
        n = _common_rows(self.label, rows)
        pv = np.ascontiguousarray(self.owner.parameters.vector(p), dtype=float)
        if self.kernel is not None:
            out, status, failed = self.kernel.batch(default_threads(n) if threads is None else threads, *rows, pv)
        else:
            out = np.empty((n, self.sig.size))
            status = np.zeros(n, dtype=np.int32)
            failed = self.bfn(n, *[r.ctypes.data for r in rows], pv.ctypes.data, out.ctypes.data,
                              status.ctypes.data)
        if failed:
            i = int(np.flatnonzero(status)[0])
            err = self.failure(int(status[i]), [r[i] for r in rows], p, out[i])
            raise type(err)(f"{failed} of {n} rows failed; first is row {i}: {err}")
        return out.reshape((n, *self.sig.shape))


def _positive_definite(M, rtol: float = 1e-10) -> bool:
    w = np.linalg.eigvalsh(0.5 * (M + M.T))
    return bool(w[0] > rtol * max(abs(w[-1]), 1e-300))


def default_threads(n: int) -> int:
    """Threads for a batch of n rows: one per 2048 rows, at most one per core."""
    return max(1, min(os.cpu_count() or 1, n // 2048))


def _common_rows(label: str, rows: list[np.ndarray]) -> int:
    counts = {r.shape[0] for r in rows}
    if len(counts) != 1:
        raise ModelInputError(f"{label}: batch arguments have different numbers of rows {sorted(counts)}")
    return counts.pop()


def installed_location(path: Path) -> bool:
    """Inside an installed location (site-packages, dist-packages, the interpreter's purelib or platlib): pip
    owns those files, so nothing is written there after installation."""
    import sysconfig

    path = Path(path).resolve()
    if {"site-packages", "dist-packages"} & set(path.parts):
        return True
    roots = {sysconfig.get_paths().get(k) for k in ("purelib", "platlib")} - {None}
    return any(path.is_relative_to(Path(r).resolve()) for r in roots)


def user_cache_dir() -> Path:
    """The per-user build cache: $COMPLIANT_BUILD_DIR if set, else platformdirs' user cache directory."""
    env = os.environ.get(BUILD_DIR_ENV)
    if env:
        return Path(env)
    try:
        import platformdirs
    except ImportError:  # a dependency, but the generated package must not fail for want of it
        return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "compliant-codegen"
    return Path(platformdirs.user_cache_dir("compliant-codegen"))


def cache_dirs(override: str | os.PathLike | None = None) -> list[Path]:
    """Where compiled libraries are looked for, in order, and built (the first writable one): `override` (a
    load() argument) or $COMPLIANT_BUILD_DIR alone when given; else _build/ beside the package, but only where
    the package directory is writable and not installed (a checkout, a user's package), then the per-user
    cache. Nothing is ever written into an installed package."""
    if override is not None:
        return [Path(override)]
    if os.environ.get(BUILD_DIR_ENV):
        return [user_cache_dir()]
    here = Path(__file__).resolve().parent
    beside = [here / "_build"] if os.access(here, os.W_OK) and not installed_location(here) else []
    return [*beside, user_cache_dir()]


def build_dir() -> Path:
    """The first cache directory (the one `clean` empties)."""
    return cache_dirs()[0]


def find_compiler() -> str:
    cc = os.environ.get("CC", "cc")
    path = shutil.which(cc)
    if path is None:
        raise CompilerNotFound(f"C compiler {cc!r} (from $CC or the default 'cc') not found on PATH")
    return path


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _write_atomic(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-")
    with os.fdopen(fd, "w") as fh:
        fh.write(text)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600
    os.replace(tmp, path)


def _library_name(stem: str, src_dir: Path, sources: tuple[str, ...], flags: tuple[str, ...] = CFLAGS) -> str:
    """The file name hashes the sources and the flags (not the compiler: a valid library stays valid when
    $CC changes, and loading never needs a compiler). Remembered per source files' (size, mtime, inode): a
    loop creating many estimators or models does not read and hash them each time."""
    stats = [(src_dir / f).stat() for f in sources]
    key = (stem, str(src_dir), sources, flags, tuple((st.st_size, st.st_mtime_ns, st.st_ino) for st in stats))
    name = _NAMES.get(key)
    if name is None:
        h = hashlib.sha256()
        for f in sources:
            h.update((src_dir / f).read_bytes())
        h.update(" ".join(flags).encode())
        name = _NAMES[key] = f"{stem}-{h.hexdigest()[:20]}.so"
    return name


_NAMES: dict[tuple, str] = {}


def _intact(lib: Path) -> bool:
    sig = lib.with_name(lib.name + ".sha256")
    try:
        return sig.read_text().strip() == _sha256(lib)
    except OSError:
        return False


def cli_handlers(log, verbose: bool = False, quiet: bool = False) -> None:
    """A CLI's handlers of a library logger (codegen's `symbolic`, the runtime's `runtime`): its messages as plain
    lines, INFO (and DEBUG with -v) on stdout beside the results, warnings on stderr (errors stay one line there);
    -q keeps only the warnings. Replaces the handlers an earlier call added."""
    import logging
    import sys

    for old in [h for h in log.handlers if getattr(h, "compliant_cli", False)]:
        log.removeHandler(old)
    out, err = logging.StreamHandler(sys.stdout), logging.StreamHandler(sys.stderr)
    out.addFilter(lambda record: record.levelno < logging.WARNING)
    err.setLevel(logging.WARNING)
    for handler in (out, err):
        handler.setFormatter(logging.Formatter("%(message)s"))
        handler.compliant_cli = True
        log.addHandler(handler)
    log.setLevel(logging.DEBUG if verbose else logging.WARNING if quiet else logging.INFO)
    log.propagate = False


def compile_seconds(lines: int) -> float:
    """About how long a first compile of this many lines of generated C takes (cc -O2 with the SIMD lanes'
    flags, one core of a 2-core development machine: panda_saft 9,348 lines 7.7 s, vsa2 5,508 lines 3.6 s,
    saft_elastic 2,817 lines 1.7 s; the power law through the first two). What codegen build and python -m
    runtime announce before a first compile."""
    return 3.6 * (lines / 5_508) ** 1.44


def cached_library_path(stem: str, src_dir: Path, sources: tuple[str, ...], flags: tuple[str, ...] = CFLAGS,
                        build_dir: str | os.PathLike | None = None) -> Path:
    """Where the library compiled from src_dir/sources lives: the first cache directory holding an intact
    copy, else the first one (where it would be built)."""
    name = _library_name(stem, src_dir, sources, flags)
    dirs = cache_dirs(build_dir)
    return next((d / name for d in dirs if _intact(d / name)), dirs[0] / name)


def _open_lock(lib: Path):
    """The lock file beside lib, creating its directory; OSError where the directory cannot be written."""
    lib.parent.mkdir(parents=True, exist_ok=True)
    return open(lib.with_name(lib.name + ".lock"), "a")


def _compile(lib: Path, lock, src_dir: Path, sources: tuple[str, ...], what: str, flags: tuple[str, ...]) -> None:
    """Build lib under an exclusive lock: concurrent processes build once, the others wait and reuse it."""
    import fcntl

    with lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if _intact(lib):  # built by another process while this one waited
            return
        cmd = [find_compiler(), *flags, "-I", str(src_dir), str(src_dir / sources[0]), "-o"]
        with tempfile.TemporaryDirectory(dir=lib.parent, prefix=".tmp-") as tmp:
            out = Path(tmp) / lib.name
            proc = subprocess.run([*cmd, str(out), *link_libraries(flags)], capture_output=True, text=True)
            if proc.returncode != 0:
                raise BuildError(f"{what}: compiling {src_dir / sources[0]} failed:\n  {' '.join(cmd)} ...\n"
                                 f"{proc.stderr.strip()}")
            digest = _sha256(out)
            os.replace(out, lib)
        _write_atomic(lib.with_name(lib.name + ".sha256"), digest + "\n")


def cached_library(stem: str, src_dir: Path, sources: tuple[str, ...], what: str, rebuild: bool = False,
                   flags: tuple[str, ...] = CFLAGS, build_dir: str | os.PathLike | None = None) -> Path:
    """The library of sources[0] (compiled with -I src_dir and flags): an intact cached copy (its .sha256
    sidecar matches), else built into the first cache directory that can be written. `what` names it in
    errors."""
    name = _library_name(stem, src_dir, sources, flags)
    dirs = cache_dirs(build_dir)
    if not rebuild:
        for d in dirs:
            if _intact(d / name):
                return d / name
    find_compiler()  # no compiler: nothing written
    refused = []
    for d in dirs:
        try:
            lock = _open_lock(d / name)
        except OSError as exc:  # read-only, or not a directory: try the next one
            refused.append(f"{d} ({exc.strerror})")
            continue
        if rebuild:
            (d / (name + ".sha256")).unlink(missing_ok=True)
        _compile(d / name, lock, src_dir, sources, what, flags)
        return d / name
    raise BuildError(f"{what}: no writable cache directory for the compiled library: {', '.join(refused)}; "
                     f"set ${BUILD_DIR_ENV} to a writable directory")


_LOADED: dict[str, ctypes.CDLL] = {}


def load_cached(stem: str, src_dir: Path, sources: tuple[str, ...], what: str, rebuild: bool = False,
                build_dir: str | os.PathLike | None = None, flags: tuple[str, ...] = CFLAGS) -> ctypes.CDLL:
    """Load the cached library (built if needed; build_dir: the cache directory, see cache_dirs); one that the
    loader rejects although its checksum matches (a corrupt file with a matching sidecar) is rebuilt once, then
    refused with a BuildError."""
    name = _library_name(stem, src_dir, sources, flags)
    if name in _LOADED and not rebuild:
        return _LOADED[name]
    lib = cached_library(stem, src_dir, sources, what, rebuild, flags, build_dir)
    try:
        handle = ctypes.CDLL(str(lib))
    except OSError:
        lib = cached_library(stem, src_dir, sources, what, True, flags, build_dir)
        try:
            handle = ctypes.CDLL(str(lib))
        except OSError as exc:
            raise BuildError(f"{what}: the compiled library {lib} cannot be loaded: {exc}") from None
    _LOADED[name] = handle
    return handle


def model_flags(module=None, lanes: bool = True) -> tuple[str, ...]:
    """The flags of a model's library: CFLAGS, ISA_FLAGS on an x86-64 Linux CPU with AVX2 and FMA, and where
    glibc's vector math library can be linked (x86-64 Linux, glibc >= 2.35, libmvec found), $COMPLIANT_NO_LANES
    is not set and lanes is true, -fopenmp-simd -DCM_LANES_OK, with which the generated batches run in SIMD lanes
    on a CPU with AVX2 (model.c.jinja); _compile links -lmvec then.
    A one-joint model (module.LINKS == 1) is compiled at -O3: its rollouts run about 12 % faster (vsa2's
    fbl_robustness chunk, the same bits); the arms keep -O2 (the Panda's fbl is 5 % slower at -O3)."""
    lanes = lanes and os.environ.get(NO_LANES_ENV, "") in ("", "0")  # read at each call: a test may set it
    flags = _platform_flags() if lanes else tuple(f for f in _platform_flags() if f not in LANE_FLAGS)
    return optimized(flags) if getattr(module, "LINKS", 0) == 1 else flags


def optimized(flags: tuple[str, ...]) -> tuple[str, ...]:
    """flags at -O3 instead of -O2 (no fast-math: the same rounding)."""
    return tuple("-O3" if f == "-O2" else f for f in flags)


@functools.cache
def _platform_flags() -> tuple[str, ...]:
    """CFLAGS, the CPU's AVX2 and FMA instructions where Linux says it has them (ISA_FLAGS) and the lanes' flags
    where this platform has them (model_flags leaves them out where $COMPLIANT_NO_LANES is set); read once per
    process."""
    import ctypes.util
    import platform

    libc, version = platform.libc_ver()
    try:
        new = tuple(int(v) for v in version.split(".")[:2]) >= (2, 35)
    except ValueError:
        new = False
    linux = platform.system() == "Linux" and platform.machine() == "x86_64"
    isa = ISA_FLAGS if linux and {"avx2", "fma"} <= _cpu_flags() else ()
    ok = linux and libc == "glibc" and new
    return CFLAGS + isa + (LANE_FLAGS if ok and ctypes.util.find_library("mvec") else ())


def _cpu_flags() -> set[str]:
    """The CPU's feature flags as the Linux kernel lists them (those it lets programs use), else none."""
    try:
        with open("/proc/cpuinfo") as fh:
            return next((set(ln.split(":", 1)[1].split()) for ln in fh if ln.startswith("flags")), set())
    except OSError:
        return set()


LANE_FLAGS = ("-fopenmp-simd", "-DCM_LANES_OK")
# AVX2 and FMA encodings for every function (VEX three-operand code, 256-bit SLP vectors): the Panda's fbl 15 %
# faster on B; no contraction into fused multiply-adds, so the same bits as without. The library's name holds its
# flags: a cache shared with a CPU without AVX2 gives that CPU a library of its own, never this one.
ISA_FLAGS = ("-mavx2", "-mfma", "-ffp-contract=off")


def link_libraries(flags: tuple[str, ...]) -> list[str]:
    """What a library compiled with flags links: libm, and libmvec with the SIMD lanes (LANE_FLAGS)."""
    return ["-lm", "-lmvec"] if LANE_FLAGS[-1] in flags else ["-lm"]
NO_LANES_ENV = "COMPLIANT_NO_LANES"  # set to 1: batches as the loop of single calls (bit for bit those calls)


def _model_sources(module) -> tuple[Path, tuple[str, str]]:
    return Path(module.__file__).parent, (f"{module.MODEL}.c", f"{module.MODEL}.h")


def library_path(module) -> Path:
    """Where the compiled library of this model's current C source lives (built or not)."""
    return cached_library_path(module.MODEL, *_model_sources(module), model_flags(module))


EXTENSION_ENV = "COMPLIANT_NO_EXTENSION"  # set to 1: call C through ctypes only
_EXTENSION: list = []  # [module or None], resolved once per process


def _extension_flags() -> tuple[str, ...]:
    """Flags of the call-path extension: the interpreter's and numpy's headers; the ABI tag makes the cached
    file name differ per interpreter and numpy version."""
    import sysconfig

    abi = f"{sysconfig.get_config_var('EXT_SUFFIX')}+numpy{np.__version__}"
    return ("-O2", "-fPIC", "-shared", "-pthread", f"-I{sysconfig.get_paths()['include']}", f"-I{np.get_include()}",
            f'-DCOMPLIANT_ABI="{abi}"')


def extension():
    """The compiled call-path extension (_callpath.c), or None where it cannot be had (no Python or numpy
    headers, no compiler, $COMPLIANT_NO_EXTENSION set): then calls go through ctypes, with one warning."""
    if _EXTENSION:
        return _EXTENSION[0]
    module = None
    if os.environ.get(EXTENSION_ENV, "") not in ("", "0"):
        _EXTENSION.append(None)
        return None
    try:
        import importlib.util

        lib = cached_library("_compliant_callpath", Path(__file__).resolve().parent, ("_callpath.c",),
                             "the call-path extension", flags=_extension_flags())
        spec = importlib.util.spec_from_file_location("_compliant_callpath", lib)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    except (BuildError, CompilerNotFound, ImportError, OSError) as exc:
        lines = str(exc).strip().splitlines() or [type(exc).__name__]
        first = " ".join([lines[0], *[ln.strip() for ln in lines if "error" in ln][:1]])
        warnings.warn(f"the fast call path is not available ({first}); calling C through ctypes "
                      "(about 5x slower per call, same results)", RuntimeWarning, stacklevel=3)
        module = None
    _EXTENSION.append(module)
    return module


def load_library(module, rebuild: bool = False, build_dir: str | os.PathLike | None = None,
                 lanes: bool = True) -> ctypes.CDLL:
    """The model's compiled library: found in the cache if intact, else (re)built, then verified; lanes=False:
    built without the SIMD lanes (model_flags), every batch and rollouts_summary the loop of single calls."""
    handle = load_cached(module.MODEL, *_model_sources(module), f"model {module.MODEL}", rebuild, build_dir,
                         model_flags(module, lanes))
    getter = getattr(handle, f"{module.MODEL}_input_hash")
    getter.restype = ctypes.c_char_p
    if getter().decode() != module.INPUT_HASH:
        raise BuildError(
            f"model {module.MODEL}: library {library_path(module)} was built from other inputs than the generated "
            f"module (input hash {getter().decode()} != {module.INPUT_HASH}); run `python codegen.py clean`"
        )
    return handle


# ------------------------------------------------------------------------------------------- casadi


class _CasadiFunction(_Function):
    def __init__(self, owner: "ModelFunctions", sig: Signature, fn) -> None:
        super().__init__(owner, sig)
        self.fn = fn

    def _evaluate(self, fn, inputs, pv):
        res = fn.call([*inputs, pv])
        out = np.asarray(res[0], dtype=float)
        checks = np.asarray(res[1], dtype=float) if self.sig.checks else None
        return out, checks

    def __call__(self, *args, p=None):
        args, p = self.split(args, p)
        inputs = [self.coerce(i, a) for i, a in enumerate(args)]
        out, checks = self._evaluate(self.fn, inputs, self.owner.parameters.checked(p))
        if checks is not None:
            failed = np.flatnonzero(~(checks.reshape(-1) > 0))
            if failed.size:
                raise self.failure(int(failed[0]) + 1, inputs, p, out)
        if not np.all(np.isfinite(out)):
            raise self.failure(-1, inputs, p, out)
        return float(out.reshape(-1)[0]) if not self.sig.shape else out.reshape(self.sig.shape).copy()

    def batch(self, *arrays, p=None, threads: int | None = None) -> np.ndarray:  # threads: C only
        thread_count(self.label, threads)
        rows = [self.coerce_rows(i, a) for i, a in enumerate(arrays)]
        n = _common_rows(self.label, rows)
        pv = self.owner.parameters.checked(p)
        out, checks = self._evaluate(self.fn.map(n), [r.T for r in rows], np.tile(pv[:, None], (1, n)))
        # casadi returns (rows, cols * n) blocks for matrices; reorder to (n, *shape)
        shape = self.sig.shape
        if len(shape) == 2:
            out = out.reshape(shape[0], n, shape[1]).transpose(1, 0, 2)
        else:
            out = out.T.reshape((n, *shape))
        bad = ~np.all(np.isfinite(out.reshape(n, -1)), axis=1)
        if checks is not None:
            bad |= ~np.all(checks.T > 0, axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            code = -1
            if checks is not None and not np.all(checks[:, i] > 0):
                code = int(np.flatnonzero(~(checks[:, i] > 0))[0]) + 1
            err = self.failure(code, [r[i] for r in rows], p, out[i])
            raise type(err)(f"{int(bad.sum())} of {n} rows failed; first is row {i}: {err}")
        return out


# ------------------------------------------------------------------------------------------- public


class ModelFunctions:
    """Numeric callables of one generated model; obtain with `<model>.load(backend)`."""

    def __init__(self, module, backend: str, build_dir: str | os.PathLike | None = None, lanes: bool = True) -> None:
        self.module = module
        self.model = module.MODEL
        self.parameters = Parameters(module)
        self.backend = backend
        self.lanes = False  # the C batches of the expression functions run in SIMD lanes (model_flags, AVX2)
        if backend == "c":  # lanes=False: a library without them (the bit-for-bit references of tests and benches)
            lib = load_library(module, build_dir=build_dir, lanes=lanes)
            self.lanes = bool(getattr(lib, f"{module.MODEL}_lanes")())
            fns = {n: _CFunction(self, s, lib) for n, s in module.FUNCTIONS.items()}
            if module.REFERENCE:  # models with a tracking controller have the C rollout
                self._rollout_fn = getattr(lib, f"{module.MODEL}_rollout")
                self._rollout_fn.restype = ctypes.c_int
                self._rollout_fn.argtypes = [ctypes.c_long] + [ctypes.c_void_p] * 11
                self._rollouts_fn = getattr(lib, f"{module.MODEL}_rollouts")
                self._rollouts_fn.restype = ctypes.c_long
                self._rollouts_fn.argtypes = [ctypes.c_long, ctypes.c_long] + [ctypes.c_void_p] * 12
                self._summary_fn = getattr(lib, f"{module.MODEL}_rollouts_summary")
                self._summary_fn.restype = ctypes.c_long
                self._summary_fn.argtypes = [ctypes.c_long] * 3 + [ctypes.c_void_p] * 12
        else:
            import importlib

            built = importlib.import_module(f"{module.__name__}.casadi_functions").build()
            fns = {n: _CasadiFunction(self, s, built[n]) for n, s in module.FUNCTIONS.items()}
        self._functions = fns
        for n, f in fns.items():  # the public methods call self._<name>: the kernel itself where there is one
            setattr(self, "_" + n, getattr(f, "kernel", None) or f)
        self._warm = ThreadValue()  # Newton warm start (gravity_free_state, gravity_cancellation), per thread

    def _rollout_shared(self, label: str, ref, step, umax) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The arguments every row of a rollout shares, checked: ref (n, nref), step (h, substeps), umax."""
        if self.backend != "c":
            raise ModelInputError(f"model {self.model}: rollout() runs in C; load the model with backend 'c'")
        if not self.module.REFERENCE:
            raise ModelInputError(f"model {self.model}: has no tracking controller (fbl_tracking), so no rollout")
        mod, nu = self.module, len(self.module.INPUT)
        ref = np.ascontiguousarray(_real_array(label, "ref", ref))
        if ref.ndim != 2 or ref.shape[1] != len(mod.REFERENCE):
            raise ModelInputError(
                f"{label}: ref must have shape (n, {len(mod.REFERENCE)}), columns ({', '.join(mod.REFERENCE)}); "
                f"got {ref.shape}"
            )
        step = self._functions["rk4"].coerce(2, step).copy()
        umax = np.zeros(nu) if umax is None else \
            np.ascontiguousarray(np.broadcast_to(_real_array(label, "umax", umax), (nu,)))
        for what, arr in (("step", step), ("umax", umax)):
            if not np.all(np.isfinite(arr)):
                raise EvaluationError(f"{label}: {what} is not finite: {arr}")
        return ref, step, umax

    def _rollout_error(self, k: int, stage: int, status: int, x, u, ref, gains, step, p, pc) -> EvaluationError:
        """The error of a rollout stopped in period k (state x, input u) by the controller (stage 0) or the plant
        (stage 1)."""
        mod = self.module
        func = self._functions["rk4" if stage else "fbl_tracking"]
        args = [x, u, step, np.zeros(mod.LINKS)] if stage else [x, ref[k], gains]
        err = func.failure(status, args, p if stage else pc, None)
        return type(err)(f"{self.model}.rollout: period {k} ({'plant' if stage else 'controller'}): {err}")

    def rollout(self, x0, ref, gains, step, umax=None, p=None, pc=None) -> "Rollout":
        """The tracking controller (fbl_tracking, held over each period) on the model, looped in C.

        ref: (n, len(REFERENCE)) reference row per control period; gains: (len(GAINS),);
        step: (h, substeps) of the plant RK4 per period; umax: (len(INPUT),) torque limits (<= 0: none);
        p: the plant's parameters, pc: the controller's (default: p; differing: model mismatch).
        Returns X (n + 1, nx), U (n, nu) and the saturation flags; raises RolloutError (with the partial
        arrays) where the controller or the plant fails.
        """
        label = f"{self.model}.rollout"
        ref, step, umax = self._rollout_shared(label, ref, step, umax)
        nx, nu = len(self.module.STATE), len(self.module.INPUT)
        x0 = self._functions["fbl_tracking"].coerce(0, x0).copy()
        gains = self._functions["fbl_tracking"].coerce(2, gains).copy()
        pv = np.ascontiguousarray(self.parameters.checked(p), dtype=float)
        pcv = pv if pc is None else np.ascontiguousarray(self.parameters.checked(pc), dtype=float)
        for what, arr in (("x0", x0), ("gains", gains)):
            if not np.all(np.isfinite(arr)):
                raise EvaluationError(f"{label}: {what} is not finite: {arr}")
        n = ref.shape[0]
        X, U = np.full((n + 1, nx), np.nan), np.full((n, nu), np.nan)
        sat, fail = np.zeros(n, dtype=np.int32), np.zeros(2, dtype=np.int_)
        status = self._rollout_fn(n, x0.ctypes.data, ref.ctypes.data, gains.ctypes.data, step.ctypes.data,
                                  umax.ctypes.data, pv.ctypes.data, pcv.ctypes.data, X.ctypes.data, U.ctypes.data,
                                  sat.ctypes.data, fail.ctypes.data)
        result = Rollout(X, U, sat)
        if status:
            k = int(fail[0])
            err = self._rollout_error(k, int(fail[1]), status, X[k], U[k], ref, gains, step, p,
                                      pc if pc is not None else p)
            raise RolloutError(str(err), k, result, int(status))
        return result

    def _rollout_rows(self, label: str, x0, gains, p, pc) -> tuple:
        """(x0, gains, P, PC) of rollouts(), each (N, size) contiguous, checked (a bad parameter row refused)."""
        mod = self.module
        nx, npar, ngain = len(mod.STATE), len(self.parameters.names), len(mod.GAINS)
        x0 = np.atleast_2d(_real_array(label, "x0", x0))
        gains = np.atleast_2d(_real_array(label, "gains", gains))

        def param_rows(q, what):
            if isinstance(q, (np.ndarray, list, tuple)) and np.ndim(q) == 2:
                return np.asarray(_real_array(label, what, q), dtype=float)
            return self.parameters.checked(q)[None, :]

        P = param_rows(p, "p")
        PC = P if pc is None else param_rows(pc, "pc")
        n_rows = max(x0.shape[0], gains.shape[0], P.shape[0], PC.shape[0])
        if x0.shape[1:] != (nx,) or gains.shape[1:] != (ngain,) or P.shape[1:] != (npar,) or \
                PC.shape[1:] != (npar,) or {x0.shape[0], gains.shape[0], P.shape[0], PC.shape[0]} - {1, n_rows}:
            raise ModelInputError(
                f"{label}: x0 must be (N, {nx}) or ({nx},), gains (N, {ngain}) or ({ngain},), p and pc None, one "
                f"parameter set or (N, {npar}) rows; got x0 {x0.shape}, gains {gains.shape}, p {P.shape}, pc "
                f"{PC.shape}")
        for what, R in [("p", P)] + ([("pc", PC)] if pc is not None else []):
            for i in np.flatnonzero(~self.parameters.valid_rows(R)):  # problem() only where a row is refused
                if why := self.parameters.problem(R[i]):
                    raise ModelInputError(f"{label}: {what} row {i}: {why}")

        def rows(a):
            return np.ascontiguousarray(np.broadcast_to(a, (n_rows, a.shape[1])), dtype=float)

        return rows(x0), rows(gains), rows(P), rows(PC)

    def _rollout_text(self, label: str, i: int, k: int, stage: int, status: int, x, u, ref, x0, gains, step, p,
                      pc) -> str:
        """Why row i of rollouts() / rollouts_summary() failed in period k (state x, input u there)."""
        if not (np.all(np.isfinite(x0)) and np.all(np.isfinite(gains))):
            return f"{label}: row {i}: x0 or gains not finite: x0 {x0}, gains {gains}"
        return str(self._rollout_error(k, stage, status, x, u, ref, gains, step, p, pc))

    @staticmethod
    def _blocks(n_rows: int, threads: int | None, run) -> None:
        """run(range) over n_rows split in blocks, one thread each (threads None: one per core)."""
        import concurrent.futures

        workers = max(1, min(os.cpu_count() or 1, n_rows, 64)) if threads is None else min(threads, n_rows)
        bounds = np.linspace(0, n_rows, workers + 1).astype(int)
        blocks = [range(a, b) for a, b in zip(bounds[:-1], bounds[1:])]
        if workers == 1:
            run(blocks[0])
        else:
            with concurrent.futures.ThreadPoolExecutor(workers) as pool:
                list(pool.map(run, blocks))

    def rollouts(self, x0, ref, gains, step, umax=None, p=None, pc=None, threads: int | None = None) -> Rollouts:
        """rollout() from N initial states, gains and/or parameter sets: one C call per thread over a block of
        rows (the GIL released; `threads` default: one per core, at most one per row). x0: (N, nx) or one
        state; gains: (N, len(GAINS)) or one set; p (the plant) and pc (the controller, default: p): None,
        one parameter set (dict or vector) for all rows, or (N, len(PARAMS)) rows. ref, step and umax are
        shared. A failing row does not stop the others: see Rollouts.status and .errors; row i equals
        rollout() with row i's arguments."""
        mod, label = self.module, f"{self.model}.rollouts"
        threads = thread_count(label, threads)
        ref, step, umax = self._rollout_shared(label, ref, step, umax)
        x0, gains, P, PC = self._rollout_rows(label, x0, gains, p, pc)
        nx, nu, npar, ngain, n_rows = len(mod.STATE), len(mod.INPUT), len(self.parameters.names), len(mod.GAINS), \
            x0.shape[0]
        n = ref.shape[0]
        X = np.full((n_rows, n + 1, nx), np.nan)
        U = np.full((n_rows, n, nu), np.nan)
        sat = np.zeros((n_rows, n), dtype=np.int32)
        status, fail = np.zeros(n_rows, dtype=np.int32), np.zeros((n_rows, 2), dtype=np.int_)

        def run(block: range) -> None:
            i, d = block.start, 8  # byte offsets of row i
            self._rollouts_fn(len(block), n, x0.ctypes.data + d * nx * i, ref.ctypes.data,
                              gains.ctypes.data + d * ngain * i, step.ctypes.data, umax.ctypes.data,
                              P.ctypes.data + d * npar * i, PC.ctypes.data + d * npar * i,
                              X.ctypes.data + d * (n + 1) * nx * i, U.ctypes.data + d * n * nu * i,
                              sat.ctypes.data + 4 * n * i, fail.ctypes.data + fail.itemsize * 2 * i,
                              status.ctypes.data + 4 * i)

        self._blocks(n_rows, threads, run)
        fail_step, errors = np.full(n_rows, -1), [""] * n_rows
        for i in np.flatnonzero(status):
            k, stage = int(fail[i, 0]), int(fail[i, 1])
            fail_step[i] = k
            errors[i] = self._rollout_text(label, i, k, stage, int(status[i]), X[i, k], U[i, k], ref, x0[i],
                                           gains[i], step, P[i], PC[i])
            X[i, k + 1:], U[i, k + stage:], sat[i, k + stage:] = np.nan, np.nan, 0  # nothing after the failure
        return Rollouts(X, U, sat, status, fail_step, tuple(errors))

    def rollouts_summary(self, x0, ref, gains, step, umax=None, p=None, pc=None, every: int = 1,
                         threads: int | None = None) -> RolloutSummary:
        """rollouts() keeping per row only what a study's metrics need (RolloutSummary): the link positions at
        every instant, the outputs y = h(x) at every `every`-th instant, max |u|, the periods with a clipped
        input and, where the model has a mechanical range (range_margin), the first instant outside it; the
        same runs without the (N, n + 1, nx) states in memory. Where the batches run in SIMD lanes (self.lanes)
        and the model has one joint, the rows run 8 at a time in them (libm through libmvec): the values within
        ulps of rollouts()', the statuses and instants the same but where a run ends within ulps of a failure,
        a row's values independent of the rows beside it and of threads; elsewhere, and with
        $COMPLIANT_NO_LANES=1, the loop of single rollouts, bit for bit rollouts()' values."""
        mod, label = self.module, f"{self.model}.rollouts_summary"
        threads = thread_count(label, threads)
        if not (isinstance(every, (int, np.integer)) and not isinstance(every, (bool, np.bool_)) and every >= 1):
            raise ModelInputError(f"{label}: every must be an integer >= 1, got {_show(every)}")
        ref, step, umax = self._rollout_shared(label, ref, step, umax)
        x0, gains, P, PC = self._rollout_rows(label, x0, gains, p, pc)
        nx, nu, npar, ngain, n_rows = len(mod.STATE), len(mod.INPUT), len(self.parameters.names), len(mod.GAINS), \
            x0.shape[0]
        links, ny, nr = mod.LINKS, len(mod.OUTPUT), len(getattr(mod, "RANGE", ()))
        n, every = ref.shape[0], int(every)
        nd, ni = 1 + nx + nu + nr, 6
        Q = np.empty((n_rows, n + 1, links))
        Y = np.empty((n_rows, n // every + 1, ny))
        D, L = np.empty((n_rows, nd)), np.empty((n_rows, ni), dtype=np.int_)
        status = np.zeros(n_rows, dtype=np.int32)

        def run(block: range) -> None:
            i, d = block.start, 8  # byte offsets of row i
            self._summary_fn(len(block), n, every, x0.ctypes.data + d * nx * i, ref.ctypes.data,
                             gains.ctypes.data + d * ngain * i, step.ctypes.data, umax.ctypes.data,
                             P.ctypes.data + d * npar * i, PC.ctypes.data + d * npar * i,
                             Q.ctypes.data + d * (n + 1) * links * i, Y.ctypes.data + d * (n // every + 1) * ny * i,
                             D.ctypes.data + d * nd * i, L.ctypes.data + L.itemsize * ni * i,
                             status.ctypes.data + 4 * i)

        self._blocks(n_rows, threads, run)
        fail_step, errors = np.full(n_rows, -1), [""] * n_rows
        for i in np.flatnonzero(status):
            k, stage = int(L[i, 0]), int(L[i, 1])
            fail_step[i] = k
            errors[i] = self._rollout_text(label, i, k, stage, int(status[i]), D[i, 1:1 + nx],
                                           D[i, 1 + nx:1 + nx + nu], ref, x0[i], gains[i], step, P[i], PC[i])
        return RolloutSummary(Q, Y, D[:, 0].copy(), L[:, 2].copy(), L[:, 4].copy(), D[:, 1 + nx + nu:].copy(),
                              L[:, 5].copy(), L[:, 3].copy(), status, fail_step, tuple(errors))

    def newton_parts(self, name: str, args: tuple, p, guess) -> tuple:
        """gravity_free_state / gravity_cancellation: call from guess, else from this thread's previous solution
        (then, if that fails a check, from the motor positions of x), keep the solution as the next start, and
        split the result into its arrays and an info dict (iterations, last Newton step)."""
        raw = getattr(self, "_" + name)
        if guess is not None:
            out = raw(*args, guess, p)
        elif (warm := self._warm.get()) is None:
            out = raw(*args, self._cold_start(args[0]), p)
        else:
            try:
                out = raw(*args, warm, p)
            except CheckError:  # the previous solution was a poor start: retry from x
                out = raw(*args, self._cold_start(args[0]), p)
        parts, k = {}, 0
        for part, size in self.module.FUNCTIONS[name].parts:
            parts[part], k = out[k:k + size], k + size
        self._warm.set(parts["x0"][self.module.LINKS: len(self.module.STATE) // 2].copy())
        info = {"iterations": int(parts.pop("iterations")[0]), "step": float(parts.pop("step")[0])}
        return (*parts.values(), info)

    def _cold_start(self, x) -> np.ndarray:
        """Newton start without a previous solution: the motor positions of x itself."""
        x = self._functions["gravity_free_state"].coerce(0, x)  # the checks and errors of any argument x
        return x[self.module.LINKS: len(self.module.STATE) // 2].copy()

    def mass_matrix_problem(self, x, p) -> str | None:
        """Where an arm's function failed: why M(q) is singular because of the parameters p, naming them, or
        None (no mass matrix, M(q) positive definite at x, or singular at x with the nominal parameters too).
        Per-link masses and inertias may be zero; M(q) as a whole must stay positive definite."""
        mm = self._functions.get("mass_matrix")
        if mm is None or p is None:
            return None
        pv = self.parameters.vector(p)
        names = [n for n, v in zip(self.parameters.names, pv) if v == 0.0 and self.parameters.info[n][0] in
                 ("kg", "kg m^2", "m")]
        zero = f" (zero: {', '.join(f'{n} = 0' for n in names)})" if names else ""
        try:
            x = np.asarray(x, dtype=float)
            M = mm(x, pv)
            if _positive_definite(M) or not _positive_definite(mm(x)):
                return None
            generic = sample_states(self.module, 3, seed=0)
            everywhere = not any(_positive_definite(mm(xs, pv)) for xs in generic)
        except EvaluationError:
            return None
        v = np.abs(np.linalg.eigh(0.5 * (M + M.T))[1][:, 0])
        joints = ", ".join(str(j + 1) for j in np.flatnonzero(v > 1e-6 * v.max()))
        if everywhere:
            return (f"the parameters make the mass matrix M(q) singular at every configuration{zero}: a motion of "
                    f"joint(s) {joints} moves no mass; give the links beyond them a mass off their axes or an "
                    f"inertia about them")
        q = ", ".join(f"{n}={v:.6g}" for n, v in zip(self.module.STATE[:self.module.LINKS], x))
        return (f"the parameters make the mass matrix M(q) singular at q = ({q}){zero}, where the nominal "
                f"parameters do not: give the links a mass or an inertia that keeps M(q) positive definite")

    def param_vector(self, p: dict | None = None) -> np.ndarray:
        """The parameter vector (PARAMS order) for p; pass it as p to skip the dict lookup per call."""
        return self.parameters.vector(p).copy() if p is not None else self.parameters.nominal.copy()

    def batch(self, function: str, *arrays, p=None, threads: int | None = None) -> np.ndarray:
        """Evaluate `function` at N rows at once (one C loop, the GIL released): arrays of shape (N, size); p
        shared; rows split over `threads` threads (default: one per 2048 rows, at most one per core)."""
        try:
            f = self._functions[function]
        except KeyError:
            raise ModelInputError(
                f"model {self.model}: no function {function!r}; functions: {', '.join(self._functions)}"
            ) from None
        return f.batch(*arrays, p=p, threads=threads)

    def __repr__(self) -> str:
        return f"<{self.model} functions, backend={self.backend!r}: {', '.join(self._functions)}>"


def load(module, cls: type, backend: str = "c", build_dir: str | os.PathLike | None = None) -> ModelFunctions:
    if not isinstance(backend, str) or backend not in ("c", "casadi"):
        raise ModelInputError(f"model {module.MODEL}: backend must be 'c' or 'casadi', got {_show(backend)}")
    if build_dir is not None and not isinstance(build_dir, (str, os.PathLike)):
        raise ModelInputError(f"model {module.MODEL}: build_dir must be None (the default cache) or a directory "
                              f"path (str or os.PathLike), got {_show(build_dir)}")
    if backend == "c":
        try:
            return cls(module, "c", build_dir)
        except CompilerNotFound as exc:
            warnings.warn(
                f"model {module.MODEL}: {exc}; falling back to the casadi backend", RuntimeWarning, stacklevel=3
            )
            backend = "casadi"
    return cls(module, backend)


def sample_states(module, n: int, seed: int = 0) -> np.ndarray:
    """n states drawn uniformly from module.DOMAIN (deflections phi mapped to theta = q - phi)."""
    for what, v in (("n", n), ("seed", seed)):
        if not isinstance(v, (int, np.integer)) or isinstance(v, (bool, np.bool_)) or v < 0:
            raise ModelInputError(f"model {module.MODEL}: sample_states {what} must be an integer >= 0, got "
                                  f"{_show(v)}")
    rng = np.random.default_rng(seed)
    out = np.empty((n, len(module.STATE)))
    for i in range(n):
        draw = {k: rng.uniform(lo, hi) for k, (lo, hi) in module.DOMAIN.items()}
        for phi_name, motor in module.DEFLECTIONS.items():
            motor, link = (motor, "q") if isinstance(motor, str) else motor  # arms: (motor, link) per joint
            draw[motor] = draw[link] - draw.pop(phi_name)
        out[i] = [draw[s] for s in module.STATE]
    return out


def example_arguments(module, name: str) -> list[np.ndarray]:
    """Valid positional arguments of the public method `name` at the nominal state (for tables and
    benchmarks): other inputs zero, a 1 ms rk4 step, Newton guesses and x0 from the nominal state itself,
    a PD set-point 0.1 rad away. tau_ext and guess are keywords with defaults, so they are left out."""
    x = np.array(module.NOMINAL_STATE, dtype=float)
    npos = len(x) // 2
    special = {"x": x, "x0": x, "w": x[module.LINKS:npos], "step": np.array([1e-3, 1.0]),
               "pd": np.concatenate([x[:module.LINKS] + 0.1, [0.1] * module.LINKS, [0.08] * module.LINKS])}
    return [special.get(a, np.zeros(size)) for a, size in module.FUNCTIONS[name].args if a not in ("tau_ext", "guess")]
