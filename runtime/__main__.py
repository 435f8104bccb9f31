"""python -m runtime list | run NAME [NAME ...] [--out DIR] [--no-plots] [--debug] | demo [--out DIR] | sweep SPEC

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

from generated._support import BuildError, CompilerNotFound

from .scenarios import DEMO, SCENARIOS, run, writable_folder
from .simulate import SimulationError

# The library's documented errors: SimulationError; ValueError (ModelInputError, ReferenceError, ...);
# FloatingPointError (EvaluationError, CheckError); the C build; OSError writing the outputs.
REPORTED = (SimulationError, ValueError, FloatingPointError, BuildError, CompilerNotFound, OSError)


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


def _error(prefix: str, exc: BaseException, debug: bool) -> int:
    if debug:
        traceback.print_exception(exc)
    print(f"{prefix}: {' '.join(str(exc).split()) if not debug else exc}", file=sys.stderr)
    return 1


def _unknown(names: list[str]) -> str:
    close = [m for n in names for m in difflib.get_close_matches(n, SCENARIOS, n=1)]
    hint = f" (did you mean {', '.join(close)}?)" if close else ""
    return (f"unknown scenario {', '.join(map(repr, names))}{hint}; `python -m runtime list` shows the "
            f"{len(SCENARIOS)} scenarios")


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["sweep"]:  # studies on Dask: runtime/studies/cli.py parses its own arguments
        from .studies.cli import main as sweep

        return sweep(argv[1:])
    parser = argparse.ArgumentParser(prog="python -m runtime", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="list the scenarios")
    sub.add_parser("sweep", help="run a study: python -m runtime sweep SPEC (see python -m runtime sweep -h)")
    r = sub.add_parser("run", help="run scenarios")
    r.add_argument("names", nargs="+")
    d = sub.add_parser("demo", help=f"run the demo scenarios ({', '.join(DEMO)})")
    for p in (r, d):
        p.add_argument("--out", default="out", help="output directory (default: out/)")
        p.add_argument("--no-plots", action="store_true")
        p.add_argument("--debug", action="store_true", help="show the traceback of an error")
    args = parser.parse_args(argv)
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
        return _error("--out", exc, args.debug)
    for name in names:
        try:
            _, m, folder = run(name, args.out, plots=not args.no_plots)
        except REPORTED as exc:
            return _error(name, exc, args.debug)
        _print(name, m, folder)
    return 0


if __name__ == "__main__":
    sys.exit(main())
