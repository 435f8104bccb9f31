"""python -m runtime list | run NAME [NAME ...] [--out DIR] [--no-plots] | demo [--out DIR]"""

from __future__ import annotations

import argparse
import json
import sys

from .scenarios import DEMO, SCENARIOS, run
from .simulate import SimulationError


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


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m runtime", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="list the scenarios")
    r = sub.add_parser("run", help="run scenarios")
    r.add_argument("names", nargs="+")
    d = sub.add_parser("demo", help=f"run the demo scenarios ({', '.join(DEMO)})")
    for p in (r, d):
        p.add_argument("--out", default="out", help="output directory (default: out/)")
        p.add_argument("--no-plots", action="store_true")
    args = parser.parse_args(argv)
    if args.command == "list":
        width = max(map(len, SCENARIOS))  # the longest name sets the column
        for name, s in SCENARIOS.items():
            print(f"{name:{width}}  {s.description.strip()}")
        return 0
    names = DEMO if args.command == "demo" else args.names
    unknown = [n for n in names if n not in SCENARIOS]
    if unknown:
        print(f"unknown scenario(s) {', '.join(unknown)}; scenarios: {', '.join(SCENARIOS)}", file=sys.stderr)
        return 2
    for name in names:
        try:
            _, m, folder = run(name, args.out, plots=not args.no_plots)
        except SimulationError as exc:
            print(f"{name}: {exc}", file=sys.stderr)
            return 1
        _print(name, m, folder)
    return 0


if __name__ == "__main__":
    sys.exit(main())
