"""The scenario commands of `python -m runtime`: list | run NAME [NAME ...] | demo, with [--out DIR] [--no-plots]
[--format png,pdf,svg] [--size one|two] [--debug].

Exit status 0 on success; 1, with a one-line message on stderr, for an unknown scenario, an unusable
--out directory or an error the library reports (a simulation that stopped, bad input, a model that
cannot be evaluated or built, a file that cannot be written). --debug shows the traceback as well.
"""

from __future__ import annotations

import argparse
import difflib
import json
import sys
import traceback
from pathlib import Path

import generated
from generated._support import BuildError, CompilerNotFound

from ..cli_logging import announcing_first_compiles, configure_logging
from ..simulate import SimulationError
from . import DEMO, FORMATS, SCENARIOS, run, writable_folder

# The library's documented errors: SimulationError; ValueError (ModelInputError, ReferenceInputError, ...);
# FloatingPointError (EvaluationError, CheckError); the C build; OSError writing the outputs.
REPORTED = (SimulationError, ValueError, FloatingPointError, BuildError, CompilerNotFound, OSError)
COMMANDS = ("list", "run", "demo")


def _print(name: str, m: dict, folder) -> None:
    print(f"{name}: {m['description'].strip()}")
    for k, v in m.items():
        if k in ("scenario", "description", "plots", "model", "mode", "total_time_s"):
            continue
        if isinstance(v, float):
            print(f"  {k:34} {v:.3e}")
        elif isinstance(v, (dict, list)):
            print(f"  {k:34} {json.dumps(v, default=lambda o: round(o, 6))}")
    print(f"  outputs in {folder}/ ({', '.join(sorted(p.name for p in folder.iterdir()))})")


def error(prefix: str, exc: BaseException, debug: bool) -> int:
    """Print a one-line message (the traceback too with debug) and return the exit status 1."""
    if debug:
        traceback.print_exception(exc)
    print(f"{prefix}: {' '.join(str(exc).split()) if not debug else exc}", file=sys.stderr)
    return 1


def _lacking(exc: KeyError) -> str | None:
    """The message for a scenario whose model the imported `generated` package lacks (its load() refused the
    name), naming where that package was imported from and the fix; None for any other KeyError (a bug)."""
    text = str(exc.args[0]) if exc.args else ""
    if not text.startswith("unknown generated model"):
        return None
    text = text.split(" (the package ")[0]  # where: said below
    where = Path(generated.__file__).resolve().parent
    builtin = Path(__file__).resolve().parents[2] / "generated"  # installed (or checked out) beside runtime/
    if where != builtin.resolve():
        return (f"{text}; `generated` was imported from {where}, not the built-in package beside runtime "
                f"({builtin}): a package named `generated` in {where.parent} hides the built-in one from Python "
                f"started there; run from another folder, or regenerate yours under another name "
                f"(codegen generate ... --out my_controllers)")
    return f"{text}; regenerate the built-in package (python codegen.py generate) or reinstall compliant-codegen"


def _unknown(names: list[str]) -> str:
    close = [m for n in names for m in difflib.get_close_matches(n, list(SCENARIOS), n=1)]
    hint = f" (did you mean {', '.join(close)}?)" if close else ""
    return (f"unknown scenario {', '.join(map(repr, names))}{hint}; `python -m runtime list` shows the "
            f"{len(SCENARIOS)} scenarios")


def _formats(text: str) -> tuple[str, ...]:
    chosen = tuple(f.strip().lower() for f in text.split(",") if f.strip())
    bad = [f for f in chosen if f not in FORMATS]
    if bad or not chosen:
        raise argparse.ArgumentTypeError(f"unknown figure format {', '.join(bad) or repr(text)}; give a comma-"
                                         f"separated list of {', '.join(FORMATS)} (e.g. --format png,pdf)")
    return chosen


def add_commands(sub) -> None:
    """Add list, run and demo to the subparsers of the `python -m runtime` parser."""
    ls = sub.add_parser("list", help="list the scenarios")
    r = sub.add_parser("run", help="run scenarios")
    r.add_argument("names", nargs="+", metavar="NAME", help="scenario names (python -m runtime list)")
    d = sub.add_parser("demo", help=f"run the demo scenarios ({', '.join(DEMO)})")
    for p in (ls, r, d):
        p.add_argument("-v", "--verbose", action="store_true", help="also the library's details on stderr")
        p.add_argument("-q", "--quiet", action="store_true", help="only warnings and errors on stderr, no progress "
                       "bars")
    for p in (r, d):
        p.add_argument("--out", default="out", help="output directory (default: out/)")
        p.add_argument("--no-plots", action="store_true")
        p.add_argument("--format", type=_formats, default=("png",),
                       help="figure formats, comma-separated: png (200 dpi), pdf, svg (default: png)")
        p.add_argument("--size", choices=("one", "two"), default="two",
                       help="figure width: one column (3.5 in) or two columns (7.16 in, IEEE) (default: two)")
        p.add_argument("--debug", action="store_true", help="show the traceback of an error")


def dispatch(args) -> int:
    """Run the command parsed by add_commands' parsers; the exit status."""
    configure_logging(verbose=args.verbose, quiet=args.quiet)
    if args.command == "list":
        width = max(map(len, SCENARIOS))  # the longest name sets the column
        for name, s in SCENARIOS.items():
            print(f"{name:{width}}  {s.description.strip()}")
        return 0
    names = DEMO if args.command == "demo" else args.names
    unknown = [n for n in names if n not in SCENARIOS]
    if unknown:
        print(_unknown(unknown), file=sys.stderr)
        return 1
    try:
        writable_folder(args.out)
    except OSError as exc:
        return error("--out", exc, args.debug)
    if not args.no_plots:
        from .figures import set_formats, set_size  # matplotlib only where figures are drawn

        set_formats(args.format)
        set_size(args.size)
    for name in names:
        try:
            with announcing_first_compiles():
                _, m, folder = run(name, args.out, plots=not args.no_plots)
        except REPORTED as exc:
            return error(name, exc, args.debug)
        except KeyError as exc:  # the imported `generated` lacks the scenario's model (one shadowing the built-ins)
            message = _lacking(exc)
            if message is None:
                raise
            if args.debug:
                traceback.print_exception(exc)
            print(f"{name}: {message}", file=sys.stderr)
            return 1
        _print(name, m, folder)
    return 0
