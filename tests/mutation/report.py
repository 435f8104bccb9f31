"""Write bench/mutation.md from a finished `mutmut run` (called by `make mutation`; not a test module).

Reads mutants/**/*.meta (mutmut 3's results) for the mutants named by the MUTATE patterns on the command
line, counts them per function and lists each one not killed with its diff (`mutmut show`). The
hand-written part of bench/mutation.md (the explanations, above the MARK line) is kept as it is.
"""

from __future__ import annotations

import fnmatch
import json
import re
import subprocess
import sys
from collections import Counter
from pathlib import Path

MARK = "<!-- generated below: make mutation -->"
# mutmut 3's exit codes (mutmut/stats.py); a timeout counts as caught, as mutmut's score does
STATUS = {0: "survived", 1: "killed", 3: "killed", 5: "no tests", 33: "no tests", None: "not run", 34: "skipped",
          35: "suspicious", 36: "timeout", 24: "timeout", -24: "timeout", 152: "timeout", 255: "timeout",
          -9: "segfault", -11: "segfault"}
CAUGHT = ("killed", "timeout", "segfault")


def main(patterns: list[str], out: Path, mutmut: str, seconds: str) -> None:
    results: dict[str, int | None] = {}
    for meta in sorted(Path("mutants").rglob("*.py.meta")):
        for key, code in json.loads(meta.read_text())["exit_code_by_key"].items():
            if any(fnmatch.fnmatch(key, p) for p in patterns):
                results[key] = code
    per_function: dict[str, Counter] = {}
    for key, code in results.items():
        status = STATUS.get(code, "suspicious")
        fn = re.sub(r"__mutmut_\d+$", "", key)
        per_function.setdefault(fn, Counter())["killed" if status in CAUGHT else status] += 1
    survivors = [k for k, c in results.items() if STATUS.get(c, "suspicious") not in CAUGHT]
    head = out.read_text().split(MARK)[0] if out.exists() else "# Mutation testing\n\n"
    lines = [head.rstrip() + "\n", MARK, "",
             f"Last run: {len(results)} mutants, {len(results) - len(survivors)} killed (or timed out), "
             f"{len(survivors)} not killed, in {seconds} s.", "",
             "| function | killed | not killed |", "| --- | --- | --- |"]
    for fn, c in per_function.items():
        other = ", ".join(f"{n} {s}" for s, n in c.items() if s != "killed") or "0"
        lines.append(f"| `{fn.replace('ǁ', '.')}` | {c['killed']} | {other} |")
    lines += ["", "## Mutants not killed", ""]
    for key in survivors:
        diff = subprocess.run([mutmut, "show", key], capture_output=True, text=True).stdout.strip()
        body = "\n".join(ln for ln in diff.splitlines()
                         if ln.startswith(("+", "-")) and not ln.startswith(("+++", "---")))
        lines += [f"- `{key.replace('ǁ', '.')}` ({STATUS.get(results[key], results[key])})", "  ```diff",
                  *("  " + ln for ln in body.splitlines()), "  ```"]
    out.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main(sys.argv[4:], Path(sys.argv[1]), sys.argv[2], sys.argv[3])
