"""python -m runtime sweep SPEC [--out DIR] [--scheduler synchronous|local|tcp://host:port] [--workers N] [--fresh]
[--no-plots] [--list] [--debug]

SPEC: a TOML file (runtime/studies/spec.py describes the format) or a built-in study (--list). Runs the study on
Dask (default: a LocalCluster with one worker process per core), writes one Parquet file per chunk into --out
(default studies/<name>) as chunks finish, and at the end table.parquet, summary.json and the summary plots. A
rerun resumes; Ctrl-C stops it (the finished chunks stay). Exit status 0, or 1 with a one-line message.
"""

from __future__ import annotations

import argparse
import sys
import traceback

from . import builtin, load, run
from .spec import SpecError


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m runtime sweep", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("spec", nargs="?", help="a TOML spec or the name of a built-in study")
    parser.add_argument("--out", help="study folder (default: studies/<name>)")
    parser.add_argument("--scheduler", default=None,
                        help="synchronous (one process), local (default: LocalCluster) or tcp://host:port")
    parser.add_argument("--workers", type=int, default=None, help="LocalCluster worker processes (default: cores)")
    parser.add_argument("--fresh", action="store_true", help="discard the folder's earlier chunks")
    parser.add_argument("--no-plots", action="store_true")
    parser.add_argument("--list", action="store_true", help="list the built-in studies")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error")
    args = parser.parse_args(argv)
    if args.list or not args.spec:
        for name, path in builtin().items():
            print(f"{name:18} {path}")
        return 0 if args.list else 1
    try:
        spec = load(args.spec)
        result = run(spec, args.out, scheduler=args.scheduler, workers=args.workers, fresh=args.fresh,
                     plots=not args.no_plots)
    except KeyboardInterrupt:
        print("sweep: interrupted; the finished chunks are kept, rerun the same command to resume", file=sys.stderr)
        return 130
    except (SpecError, ValueError, FloatingPointError, OSError, RuntimeError) as exc:
        if args.debug:
            traceback.print_exception(exc)
        print(f"sweep: {' '.join(str(exc).split())}", file=sys.stderr)
        return 1
    n, bad = result.table.num_rows if result.table is not None else 0, result.failed_samples
    print(f"{spec.name}: {n} samples ({bad} failed) in {result.wall_s:.2f} s on {result.workers} worker(s); "
          f"{len(result.computed)} chunks computed, {len(result.resumed)} resumed; {result.folder}/")
    if result.failed_chunks:
        print(f"sweep: {len(result.failed_chunks)} chunk(s) could not be computed: "
              f"{next(iter(result.failed_chunks.values()))}; rerun to retry them", file=sys.stderr)
        return 1
    return 0
