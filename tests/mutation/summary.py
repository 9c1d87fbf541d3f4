"""The mutation table per module from mutmut's results, equivalent mutants set apart.

    python -m tests.mutation.summary [--min RATE] [--show] MODULE[:PART,...] ...

Reads ``mutmut results --all true`` (run in the project root after ``mutmut run``).
A mutant is listed as equivalent in ``tests/mutation/equivalent.txt`` by its
function and its mutated line (not by mutmut's number, which shifts when the
function changes): ``module.function | mutated line | reason``. The kill rate is
killed / (all - equivalent); ``--min`` makes the exit status 1 when a module is
below it. ``--show`` prints the diff of every survivor that is not equivalent.
``MODULE:PART,...`` counts the mutants of those parts only (a Class, a Class.method or a
function; ``tools/mutation.sh`` takes the same names and runs only those).
"""

from __future__ import annotations

import argparse
import functools
import re
import subprocess
import sys
from collections import Counter
from pathlib import Path

EQUIVALENT = Path(__file__).with_name("equivalent.txt")
NAME = re.compile(r"^(?P<func>(?P<module>[\w.]+?)\.x[_ǁ].*?)__mutmut_\d+$")
MUTMUT = str(Path(sys.executable).with_name("mutmut"))


def results() -> dict[str, str]:
    out = subprocess.run([MUTMUT, "results", "--all", "true"], capture_output=True, text=True, check=True).stdout
    pairs = (line.strip().rsplit(": ", 1) for line in out.splitlines() if ": " in line)
    return {name: status for name, status in pairs}


@functools.cache
def _show(name: str) -> str:
    return subprocess.run([MUTMUT, "show", name], capture_output=True, text=True).stdout  # seconds per call


def mutated_line(name: str) -> str:
    diff = _show(name)
    plus = [ln[1:].strip() for ln in diff.splitlines() if ln.startswith("+") and not ln.startswith("+++")]
    return " / ".join(plus)


def diff_of(name: str) -> str:
    diff = _show(name)
    return "\n".join(ln for ln in diff.splitlines() if ln[:1] in "+-" and ln[:3] not in ("+++", "---"))


def equivalents() -> set[tuple[str, str]]:
    if not EQUIVALENT.exists():
        return set()
    out = set()
    for ln in EQUIVALENT.read_text(encoding="utf-8").splitlines():
        if ln.strip() and not ln.startswith("#"):
            func, rest = ln.split(" | ", 1)
            line, _why = rest.rsplit(" | ", 1)  # the mutated line may hold " | " itself
            out.add((func.strip(), line.strip()))
    return out


def table(modules: list[str], rate_min: float | None, show: bool) -> int:
    res, equiv = results(), equivalents()
    counts: dict[str, Counter] = {m: Counter() for m in modules}
    survivors: list[str] = []
    for name, status in res.items():
        m = NAME.match(name)
        row = m and _row_of(m, counts)
        if not row:
            continue
        if status in ("survived", "no tests"):
            if (m["func"], mutated_line(name)) in equiv:
                status = "equivalent"
            else:
                survivors.append(name)
        counts[row][status] += 1
    print("| module | mutants | killed | survived | no tests | equivalent | not run | kill rate (non-equivalent) |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    worst, total = 100.0, Counter()
    for module, c in counts.items():
        total.update(c)
        worst = min(worst, _row(module, c))
    _row("**all**", total)
    if show:
        for name in sorted(survivors):
            print(f"\n{name}\n{diff_of(name)}")
    if rate_min is not None and worst < rate_min:
        print(f"kill rate below {rate_min} % in a module", file=sys.stderr)
        return 1
    return 0


def _row_of(m: re.Match, counts: dict[str, Counter]) -> str | None:
    """The table row of a mutant: its module, or ``module:PART,...`` (a Class, a Class.method, a function)."""
    for key in (m["module"], *(k for k in counts if ":" in k)):
        module, _, parts = key.partition(":")
        if key in counts and module == m["module"] and (not parts or any(
                _is_part(m["func"][len(module) + 1:], p) for p in parts.split(","))):
            return key
    return None


def _is_part(func: str, part: str) -> bool:
    if "." in part:
        return func == "xǁ" + part.replace(".", "ǁ", 1)
    return func.startswith(f"xǁ{part}ǁ") if part[:1].isupper() else func == f"x_{part}"


def _row(module: str, c: Counter) -> float:
    n = sum(c.values())
    killed = c["killed"] + c["timeout"]
    live = n - c["equivalent"] - c["not checked"] - c["skipped"]
    rate = 100.0 * killed / live if live else 100.0
    print(f"| {module} | {n} | {killed} | {c['survived']} | {c['no tests']} | {c['equivalent']} | {c['not checked']} "
          f"| {rate:.1f} % |")
    return rate


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("modules", nargs="+")
    ap.add_argument("--min", type=float, default=None, help="fail below this kill rate [%%]")
    ap.add_argument("--show", action="store_true", help="print the survivors' diffs")
    a = ap.parse_args()
    return table(a.modules, a.min, a.show)


if __name__ == "__main__":
    sys.exit(main())
