"""From symbolic models to a generated package (the committed generated/, or a user's): one job per module.

- paths: where the built-in package and the templates are; OutputError.
- hashing: the input hash (model, generator sources, sympy version) that decides what is stale.
- identity: a package's import path and regeneration command, and the banner of its files.
- emit: the files of a model directory and of the package index, as text.
- outdir: which output directories may be written, and the models present in one.
- atomic: writes an interruption cannot leave half done, and the recovery of interrupted runs.
- locking: the output directory's advisory lock (generate and clean exclusive, check shared).
- regenerate: generate and check.
- libraries: import a generated package, build, summary and clean its compiled libraries.
- report, timing, tables: the logger and progress callback, call latency, text tables.

Nothing is written into a directory the generator did not make, nor into an installed location (site-packages):
user models go where the user says. This package re-exports the names the CLI, the tests and the notebooks use.
"""

from .atomic import recover, replace_dir, write_atomic
from .emit import emit_model, index_files, package_files
from .hashing import (
    GENERATOR_VERSION, changed_inputs, generator_files, generator_hash, input_hash, model_fingerprint,
)
from .identity import BUILTIN_IDENTITY, FIX, MARK, PackageIdentity, banner, package_identity
from .libraries import build, clean, import_package, summary
from .locking import LOCK, LOCK_TIMEOUT, LOCK_TIMEOUT_ENV, locked
from .outdir import (
    check_out_dir, check_target, default_out, index_order, is_builtin_package, is_generated_package,
    present_models, runtime_support, shadows_builtin,
)
from .paths import DEFAULT_OUT, ROOT, SUPPORT_TEMPLATE, OutputError
from .regenerate import Result, check, generate, model_problems
from .report import Progress, log
from .tables import table
from .timing import median_us

__all__ = [
    "BUILTIN_IDENTITY", "DEFAULT_OUT", "FIX", "GENERATOR_VERSION", "LOCK", "LOCK_TIMEOUT", "LOCK_TIMEOUT_ENV", "MARK",
    "OutputError", "PackageIdentity", "Progress", "ROOT", "Result", "SUPPORT_TEMPLATE", "banner", "build",
    "changed_inputs", "check", "check_out_dir", "check_target", "clean", "default_out", "emit_model", "generate",
    "generator_files", "generator_hash", "import_package", "index_files", "index_order", "input_hash",
    "is_builtin_package", "is_generated_package", "locked", "log", "median_us", "model_fingerprint", "model_problems",
    "package_files", "package_identity", "present_models", "recover", "replace_dir", "runtime_support",
    "shadows_builtin", "summary", "table", "write_atomic",
]
