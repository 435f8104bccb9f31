"""codegen: derive and emit the controllers of compliant-joint models into a Python package.

Commands (each takes --models-file FILE and --out DIR):
  list                      the models (built-in, or those of FILE) and whether their generated code is fresh
  generate [MODEL ...]      derive and emit (skips models whose input hash did not change)
  check [--full]            exit 1, with what is stale and the command that fixes it
  build [MODEL ...]         compile the generated C into the build cache (done on first use anyway)
  summary [MODEL ...]       per model: functions, op counts, backends, C and casadi call latency
  clean [--cache]           remove compiled libraries and leftovers of interrupted runs (--cache: the per-user
                            build cache too)
  export fmu MODEL          an FMI 2.0 FMU of a built-in model's generated C ([--out DIR] [--controller NAME]
                            [--residual]; needs a C compiler, not sympy)

User models: `codegen generate --models-file my_models.py --out my_controllers` emits the models listed in
MODELS = [...] of that file (built with symbolic.models.saft / antagonistic / serial) into their own package,
importable as `import my_controllers.<model>` from the folder that holds it; without --out, into ./generated
(with a warning: it hides the built-in package from Python started there). `check` with the arguments of a
`generate` passes right after it. The built-in models live in the package `generated` (read-only where it is
installed: generating them there without --out is refused).

Errors (a model that cannot be derived, a models file that fails, an output directory that is not the
generator's, a compiler that fails) print one line on stderr and exit 1; --debug shows the traceback.
Messages go to stdout beside the results, warnings to stderr (-q: warnings only; -v: each function's op counts).
"""

from __future__ import annotations

import argparse
import importlib.util
import logging
import sys
from pathlib import Path

PROG = "codegen"


class ModelsFileError(Exception):
    """A --models-file that cannot be imported or does not define MODELS."""


def version() -> str:
    try:
        from importlib.metadata import PackageNotFoundError, version as dist_version

        return dist_version("compliant-codegen")
    except (ImportError, PackageNotFoundError):  # a checkout that is not installed
        return "0.1.0 (not installed)"


#: The `codegen` extra: derivation (sympy; mpmath, its dependency, reads URDF numbers exactly) and the templates.
CODEGEN_PACKAGES = ("sympy", "mpmath", "jinja2")


def missing_codegen_packages() -> list[str]:
    """The packages of the `codegen` extra that cannot be imported."""
    missing = []
    for name in CODEGEN_PACKAGES:
        try:
            importlib.import_module(name)
        except ImportError:
            missing.append(name)
    return missing


def _user_models(path: str) -> list:
    from symbolic.models import Model, ModelDefinitionError

    spec = importlib.util.spec_from_file_location("user_models", path)
    if spec is None or spec.loader is None:
        raise ModelsFileError(f"cannot import models file {path!r} (a .py file is expected)")
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
        items = getattr(module, "MODELS", None)
        if not items:
            raise ModelsFileError(f"{path} must define MODELS = [model, ...] (symbolic.models.Model objects)")
        models = [m() if callable(m) and not isinstance(m, Model) else m for m in items]
    except ModelsFileError:
        raise
    except ModelDefinitionError as exc:  # names the model and the fix already
        raise ModelsFileError(f"{path}: {exc}") from exc
    except Exception as exc:  # the user's code: say where, without our traceback
        raise ModelsFileError(f"{path}: {type(exc).__name__}: {exc}") from exc
    bad = [m for m in models if not isinstance(m, Model)]
    if bad:
        raise ModelsFileError(f"{path}: MODELS holds non-models {bad!r}")
    return models


def _chosen(args) -> list | None:
    """The models named on the command line: of --models-file (all, or those named), else built-in names."""
    names = getattr(args, "model", None) or []
    if not args.models_file:
        return names or None
    models = _user_models(args.models_file)
    from symbolic.catalog import did_you_mean

    unknown = sorted(set(names) - {m.name for m in models})
    if unknown:
        have = [m.name for m in models]
        raise ModelsFileError(f"{args.models_file} defines no model {unknown[0]!r}{did_you_mean(unknown[0], have)}; "
                              f"its models: {', '.join(have)}")
    return [m for m in models if m.name in names] if names else models


def _out(args, writing: bool = False) -> Path:
    """--out, else: ./generated for user models; the built-in package to read, or to write in a checkout."""
    from symbolic import pipeline
    from symbolic.pipeline import paths

    if args.out:
        return Path(args.out)
    if writing or args.models_file:
        return pipeline.default_out(user_models=bool(args.models_file))
    return paths.DEFAULT_OUT


def cmd_list(args) -> int:
    from symbolic import catalog, pipeline

    gen_hash = pipeline.generator_hash()
    out = _out(args)
    chosen = _chosen(args) or [factory() for factory in catalog.BUILTIN.values()]
    rows = []
    for m in chosen:
        problems = pipeline.model_problems(out, m, gen_hash)
        status = "fresh" if not problems else "stale: " + "; ".join(p.split(": ", 1)[1] for p in problems)
        rows.append([m.name, m.typology, "(" + ", ".join(m.state_names()) + ")",
                     "(" + ", ".join(s.name for s in m.inputs) + ")", status])
    print(f"in {out}:")
    for line in pipeline.table(["model", "typology", "state", "inputs", "status"], rows):
        print(line)
    return 0


def _fix(args, out: Path) -> str:
    """The command that makes `check` with the same arguments pass: generate with the same arguments."""
    from symbolic import pipeline

    if args.models_file:
        identity = pipeline.package_identity(out, args.models_file)
        base = Path(out).resolve().parents[identity.import_path.count(".")]  # the folder that holds the top package
        return identity.command + ("" if base == Path.cwd().resolve() else f"   (run in {base})")
    if not args.out and pipeline.runtime_support().installed_location(out):
        return f"reinstall compliant-codegen (pip install --force-reinstall): the installed {out} is never written"
    return pipeline.FIX + (f" --out {args.out}" if args.out else "")


def _shadow_warning(out: Path) -> None:
    from symbolic import pipeline

    if pipeline.shadows_builtin(out):
        pipeline.log.warning(
            f"{PROG} generate: note: {out} is named like the built-in package `generated`: Python started in "
            f"{Path(out).resolve().parent} imports it instead of the built-in models (`python -m runtime run` "
            f"there then lacks them); name it otherwise (--out my_controllers) to keep both")


def cmd_generate(args) -> int:
    from symbolic import pipeline

    out = _out(args, writing=True)
    results = pipeline.generate(_chosen(args), out_dir=out, force=args.force, models_file=args.models_file,
                                whole=not args.model)
    done = sum(r.action == "generated" for r in results)
    print(f"{done} generated, {len(results) - done} up to date, in {out}")
    _shadow_warning(out)
    return 0


def cmd_check(args) -> int:
    from symbolic import pipeline

    out = _out(args)
    problems = pipeline.check(out, _chosen(args), full=args.full, models_file=args.models_file, whole=True)
    where = f"{out.name}/"
    if not problems:
        print(f"{where} is up to date" + (" (regenerated bytes identical)" if args.full else ""))
        return 0
    print(f"{where} is stale ({len(problems)} problem(s)):")
    for p in problems:
        print(f"  - {p}")
    print(f"fix: {_fix(args, out)}")
    return 1


def _package_names(args) -> list[str] | None:
    chosen = _chosen(args)
    return None if chosen is None else [m if isinstance(m, str) else m.name for m in chosen]


def cmd_build(args) -> int:
    from symbolic import pipeline

    pipeline.build(_package_names(args), out_dir=_out(args))
    return 0


def cmd_summary(args) -> int:
    from symbolic import pipeline

    pipeline.summary(_package_names(args), out_dir=_out(args))
    return 0


def cmd_clean(args) -> int:
    from symbolic import pipeline

    pipeline.clean(_out(args), cache=args.cache)
    return 0


def cmd_export(args) -> int:
    from symbolic.export import export_fmu

    done = export_fmu(args.model, args.out or ".", args.controller, args.residual)
    kinds = "co-simulation" if args.residual else "model exchange and co-simulation"
    print(f"wrote {done.path} ({kinds}, FMI 2.0, binary for linux64 compiled in {done.compile_seconds:.1f} s)")
    return 0


def _is_expected(exc: BaseException) -> bool:
    """The documented errors of the pipeline and of a generated package (any package's copy of _support, so
    by name there): a message, not a bug."""
    from symbolic import pipeline
    from symbolic.backends.lowering import UnsupportedExpression
    from symbolic.derive.lie import DerivationError
    from symbolic.export import ExportError
    from symbolic.models import ModelDefinitionError

    if isinstance(exc, (ModelsFileError, DerivationError, ModelDefinitionError, UnsupportedExpression,
                        pipeline.OutputError, ExportError, OSError)):
        return True
    names = {"BuildError", "CompilerNotFound", "EvaluationError", "ModelInputError"}
    return any(c.__name__ in names and c.__module__.endswith("_support") for c in type(exc).__mro__)


#: --out, for the command that writes a package and for those that read one.
OUT_HELP = {
    "generate": "the package folder to write, named like a Python module (e.g. my_controllers): "
                "`import my_controllers` from the folder that holds it. Default: the built-in package "
                "(generated/ of a checkout); with --models-file, ./generated",
    "read": "the generated package folder to use (default: the built-in package; with --models-file, ./generated)",
}


def _verbosity(p: argparse.ArgumentParser, default=False) -> None:
    """-v / -q: the level of the library's messages on stderr (results stay on stdout)."""
    help_v, help_q = "also the details (each function's op count and timings)", "only warnings and errors"
    if default is argparse.SUPPRESS:
        help_v = help_q = argparse.SUPPRESS
    p.add_argument("-v", "--verbose", action="store_true", default=default, help=help_v)
    p.add_argument("-q", "--quiet", action="store_true", default=default, help=help_q)


def configure_logging(verbose: bool = False, quiet: bool = False) -> None:
    """The CLI's handlers of the `symbolic` logger (the runtime support's cli_handlers, as the runtime's CLIs)."""
    from symbolic import pipeline

    pipeline.runtime_support().cli_handlers(logging.getLogger("symbolic"), verbose, quiet)


def parser(prog: str = PROG) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"%(prog)s (compliant-codegen) {version()}")
    p.add_argument("--debug", action="store_true", help="show the traceback of an error")
    _verbosity(p)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    sub.add_parser("list", help="list the models and their status").set_defaults(fn=cmd_list)
    g = sub.add_parser("generate", help="derive and emit models (default: all built-ins)")
    g.add_argument("--force", action="store_true", help="regenerate even if the input hash is unchanged")
    g.set_defaults(fn=cmd_generate)
    c = sub.add_parser("check", help="exit 1 if the generated package is stale")
    c.add_argument("--full", action="store_true", help="also regenerate in memory and compare bytes")
    c.set_defaults(fn=cmd_check)
    b = sub.add_parser("build", help="compile the generated C libraries into the build cache")
    b.set_defaults(fn=cmd_build)
    s = sub.add_parser("summary", help="table per model: functions, op counts, backends, call latency")
    s.set_defaults(fn=cmd_summary)
    k = sub.add_parser("clean", help="remove compiled libraries and temporaries")
    k.add_argument("--cache", action="store_true", help="also remove the per-user build cache "
                   "($COMPLIANT_BUILD_DIR or the platform's user cache directory)")
    k.set_defaults(fn=cmd_clean)
    for command in (g, b, s):
        command.add_argument("model", nargs="*", help="model names (default: all)")
    for name, command in sub.choices.items():
        command.add_argument("--models-file", metavar="FILE",
                             help="a Python file defining MODELS = [...] (your models; default: the built-in ones)")
        command.add_argument("--out", metavar="DIR", help=OUT_HELP["generate" if name == "generate" else "read"])
        # --debug, -v and -q after the command too
        command.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
        _verbosity(command, argparse.SUPPRESS)
    from symbolic.export.fmu import CONTROLLERS

    e = sub.add_parser("export", help="export a built-in model's generated C as an FMU (FMI 2.0)")
    e.add_argument("format", choices=["fmu"], help="the export format")
    e.add_argument("model", help="a built-in model (codegen list)")
    e.add_argument("--out", help="the directory of the .fmu file (default: the current one)")
    e.add_argument("--controller", choices=CONTROLLERS, help="the closed loop: plant plus this generated controller "
                   "(default: the plant alone)")
    e.add_argument("--residual", action="store_true", help="add the discrete momentum residual output (the FMU is "
                   "then co-simulation only)")
    e.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    _verbosity(e, argparse.SUPPRESS)
    e.set_defaults(fn=cmd_export)
    return p


def main(argv: list[str] | None = None, prog: str = PROG) -> int:
    args = parser(prog).parse_args(argv)
    configure_logging(verbose=args.verbose, quiet=args.quiet)
    missing = [] if args.command == "export" else missing_codegen_packages()  # export compiles C: no derivation
    if missing:
        print(f"{prog}: the code generator needs {' and '.join(missing)} (not installed): "
              f"pip install 'compliant-codegen[codegen]'", file=sys.stderr)
        return 1
    try:
        return args.fn(args)
    except KeyboardInterrupt:
        if args.debug:
            raise
        print(f"{prog} {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        if args.debug or not _is_expected(exc):
            raise
        print(f"{prog} {args.command}: {exc}", file=sys.stderr)
        return 1
