"""python -m runtime sweep SPEC [--out DIR] [--scheduler synchronous|local|tcp://host:port] [--workers N] [--fresh]
[--max-memory GIB] [--no-plots] [--list] [--debug] [-v | -q]

SPEC: a study's TOML file (docs/studies.md describes the format) or a built-in study (--list). Runs the study on
Dask (default: a LocalCluster with one worker process per core), writes one Parquet file per chunk into --out
(default studies/<name>) as chunks finish, and at the end table.parquet, summary.json and the summary plots. A
rerun resumes; Ctrl-C stops it (the finished chunks stay). Exit status 0, or 1 with a one-line message: a spec
or folder refused, a chunk that could not be computed, or a study whose every sample failed (the table is still
written: a sample's failure is a result, all of them failing says the spec is wrong).
"""

from __future__ import annotations

import argparse
import difflib
import re
import sys
import traceback
from pathlib import Path

from ..cli_logging import configure_logging
from . import builtin, load, run
from .spec import SpecError


def describe(path: Path, width: int = 100) -> str:
    """The first sentence of a study file's opening comment, at most `width` characters."""
    lines = []
    for line in path.read_text().splitlines():
        if not line.startswith("#"):
            break
        lines.append(line.lstrip("#").strip())
    text = " ".join(lines)
    end = re.search(r"(?<!Sect)(?<!Fig)(?<!Eq)(?<!e\.g)\. ", text)  # not the dot of an abbreviation
    text = text if end is None else text[:end.start() + 1]
    return text if len(text) <= width else text[:width - 3].rstrip() + "..."


def listing() -> list[str]:
    """One line per built-in study: its name and what it sweeps."""
    studies = builtin()
    width = max(map(len, studies))
    return [f"{name:{width}}  {describe(path)}" for name, path in studies.items()]


def unknown_study(spec: str) -> str | None:
    """The message for SPEC that is neither a file nor a built-in study (with the closest name), else None."""
    if Path(spec).suffix or Path(spec).exists() or spec in builtin():
        return None
    close = difflib.get_close_matches(spec, list(builtin()), n=1)
    hint = f" (did you mean {close[0]}?)" if close else ""
    return (f"sweep: study {spec!r}: no such file and no built-in study of that name{hint}; "
            f"`python -m runtime sweep --list` shows the {len(builtin())} built-in studies")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m runtime sweep", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("spec", nargs="?", help="a TOML spec or the name of a built-in study")
    parser.add_argument("--out", help="study folder (default: studies/<name>)")
    parser.add_argument("--scheduler", default=None,
                        help="synchronous (one process), local (default: LocalCluster) or tcp://host:port")
    parser.add_argument("--workers", type=int, default=None, help="LocalCluster worker processes (default: cores)")
    parser.add_argument("--fresh", action="store_true", help="discard the folder's earlier chunks")
    parser.add_argument("--max-memory", type=float, default=None, metavar="GIB",
                        help="the bound on each memory estimate of the study: a worker's chunk, the sample design, "
                             "the results table (default 4 GiB)")
    parser.add_argument("--no-plots", action="store_true")
    parser.add_argument("--list", action="store_true", help="list the built-in studies")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error")
    parser.add_argument("-v", "--verbose", action="store_true", help="also the library's details on stderr")
    parser.add_argument("-q", "--quiet", action="store_true", help="only warnings and errors on stderr, no progress "
                        "bars")
    args = parser.parse_args(argv)
    configure_logging(verbose=args.verbose, quiet=args.quiet)
    if args.list or not args.spec:
        if not args.list:
            print("sweep: give a study (a TOML file or a built-in name); the built-in studies:", file=sys.stderr)
        print("\n".join(listing()), file=sys.stdout if args.list else sys.stderr)
        return 0 if args.list else 1
    message = unknown_study(args.spec)
    if message:
        print(message, file=sys.stderr)
        return 1
    try:
        spec = load(args.spec, max_memory_gib=args.max_memory)
        result = run(spec, args.out, scheduler=args.scheduler, workers=args.workers, fresh=args.fresh,
                     plots=not args.no_plots, max_memory_gib=args.max_memory)
    except KeyboardInterrupt:
        print("sweep: interrupted; the finished chunks are kept, rerun the same command to resume", file=sys.stderr)
        return 130
    except (SpecError, ValueError, FloatingPointError, OSError, RuntimeError) as exc:
        if args.debug:
            traceback.print_exception(exc)
        print(f"sweep: {' '.join(str(exc).split())}", file=sys.stderr)
        return 1
    n, bad = result.rows, result.failed_samples
    print(f"{spec.name}: {n} samples ({bad} failed) in {result.wall_s:.2f} s on {result.workers} worker(s); "
          f"{len(result.computed)} chunks computed, {len(result.resumed)} resumed; {result.folder}/")
    if result.failed_chunks:
        print(f"sweep: {len(result.failed_chunks)} chunk(s) could not be computed: "
              f"{next(iter(result.failed_chunks.values()))}; rerun to retry them", file=sys.stderr)
        return 1
    if result.all_failed:
        print(f"sweep: every sample failed, e.g. {' '.join(result.first_error.split())}; the spec is the likely "
              f"cause (see the error column of {result.folder}/table.parquet)", file=sys.stderr)
        return 1
    return 0
