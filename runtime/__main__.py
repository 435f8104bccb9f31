"""python -m runtime: run the thesis scenarios and the studies on the generated models.

  list                       the scenarios, one line each
  run NAME [NAME ...]        run scenarios: metrics on stdout, data and figures in --out/NAME
  demo                       run the demo scenarios
  sweep SPEC                 run a study on Dask (python -m runtime sweep --list, python -m runtime sweep -h)

Exit status 0 on success; 1, with a one-line message on stderr, for an unknown scenario, an unusable
--out directory or an error the library reports (a simulation that stopped, bad input, a model that
cannot be evaluated or built, a file that cannot be written). --debug shows the traceback as well; -q keeps
stderr to warnings and errors (no progress bars), -v adds details.
"""

# The scenario commands are in runtime/scenarios/cli.py, the studies' in runtime/studies/cli.py (it parses its
# own arguments); this module only builds the parser and dispatches.

from __future__ import annotations

import argparse
import sys

from .scenarios import cli


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["sweep"]:  # studies on Dask
        from .studies.cli import main as sweep

        return sweep(argv[1:])
    parser = argparse.ArgumentParser(prog="python -m runtime", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    cli.add_commands(sub)
    sub.add_parser("sweep", help="run a study (python -m runtime sweep -h)")
    args = parser.parse_args(argv)
    if args.command in cli.COMMANDS:
        return cli.dispatch(args)
    parser.error(f"unknown command {args.command!r}")  # pragma: no cover


if __name__ == "__main__":
    sys.exit(main())
