"""The mutants tool's figures (issue 29): `python -m grader mutants` on the whole of a lab (Lab 3
without --lab), run as an author runs it, in its own process: the wall time from the command to
its last line (the lab's imports, the solution defined once, every mutant graded), the mutants
graded a minute, and the table per question: made, caught by public tests, only by hidden tests,
equivalent, survived. Target (issue 29): at least 60 mutants a minute on a 2-core machine, the
whole lab within 5 minutes, 0 survived.

    .venv/bin/python benchmarks/mutants.py [--lab LAB] [-j N] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--lab", help="the lab to mutate [lab3]")
    p.add_argument("-j", "--jobs", type=int, default=2, help="mutants graded at once [2]")
    p.add_argument("--json", type=Path, help="keep the tool's JSON report here")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        out = args.json or Path(folder) / "mutants.json"
        lab = ["--lab", args.lab] if args.lab else []
        command = [sys.executable, "-m", "grader", *lab, "mutants", "-j", str(args.jobs)]
        started = time.monotonic()
        done = subprocess.run(
            [*command, "--json", str(out)],
            capture_output=True,
            text=True,
            cwd=ROOT,
            env={k: v for k, v in os.environ.items() if k != "GRADER_LAB"},
        )
        wall = time.monotonic() - started
        if not out.is_file():
            print(done.stdout + done.stderr, file=sys.stderr)
            return 2
        report = json.loads(out.read_text())
    made = report["summary"]["made"]
    print(f"{' '.join(command[1:])}: exit {done.returncode}")
    print(f"wall time {wall:.1f} s ({report['seconds']:.1f} s inside the tool)")
    print(
        f"{made / wall * 60:.0f} mutants a minute (wall), {args.jobs} workers, {os.cpu_count()} CPUs"
    )
    print()
    header = ("question", "made", "public", "only hidden", "equivalent", "survived")
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    rows = [*report["questions"].items(), ("all", report["summary"])]
    for question, counts in rows:
        cells = [counts[k] for k in ("made", "public", "hidden", "equivalent", "survived")]
        print(f"| {question} | " + " | ".join(str(c) for c in cells) + " |")
    if report["problems"]:
        print("\nproblems:")
        for problem in report["problems"]:
            print(f"- {problem}")
    print()
    print(done.stdout.strip().splitlines()[-1])
    return done.returncode


if __name__ == "__main__":
    sys.exit(main())
