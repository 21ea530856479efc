"""Issue 9's figures: what the sandbox costs, and what a crash or a hang costs a submission.

1. The sandbox's cost per grading: `python -m grader grade` of the solution notebook, whole processes,
   `--isolation bwrap` against `--isolation none`, interleaved pairs; the median wall time of each, and
   the same for a kernel that runs one tiny cell (where little else blurs the difference).
2. The crash and hang scenarios of tests/test_sandbox.py: each one's score against the score of the
   same notebook without the crash or hang (the solution notebook: full marks).

Run: .venv/bin/python benchmarks/sandbox.py [--pairs 5]   (prints the figures; asserts nothing)
The hostile corpus's figures (every scenario, its time against its budget) are benchmarks/hostile.py's.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import nbformat

from grader.execution.kernel import ExecutionConfig
from grader.execution.run import run_submission
from grader.labs.lab3 import SOLUTION as DEFAULT_SOLUTION

TESTS = Path(__file__).resolve().parents[1] / "tests"
sys.path.insert(0, str(TESTS))
import test_sandbox as scenarios  # noqa: E402
from corpus import grade  # noqa: E402


def whole_grading(isolation: str) -> float:
    started = time.monotonic()
    subprocess.run(
        [sys.executable, "-m", "grader", "grade", str(DEFAULT_SOLUTION), "--isolation", isolation],
        capture_output=True,
        check=True,
    )
    return time.monotonic() - started


def tiny_kernel(isolation: str, folder: Path) -> float:
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("answer = 6 * 7")])
    started = time.monotonic()
    run_submission(nb, folder, lambda: [], ExecutionConfig(isolation=isolation))  # type: ignore[arg-type]
    return time.monotonic() - started


def cost(pairs: int) -> None:
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory() as name:
        for label, measure in (
            ("grade the solution notebook (whole process)", whole_grading),
            (
                "run a one-cell notebook (kernel start and stop)",
                lambda i: tiny_kernel(i, Path(name)),
            ),
        ):
            times: dict[str, list[float]] = {"none": [], "bwrap": []}
            for _ in range(pairs):
                for isolation in ("none", "bwrap"):
                    times[isolation].append(measure(isolation))
            none, bwrap = (statistics.median(times[k]) for k in ("none", "bwrap"))
            print(
                f"{label}: none {none:.2f} s, bwrap {bwrap:.2f} s, sandbox costs "
                f"{bwrap - none:+.2f} s (median of {pairs} interleaved pairs)"
            )


def crash_and_hang() -> None:
    with tempfile.TemporaryDirectory() as name:
        folder = Path(name)
        baseline = grade(DEFAULT_SOLUTION, isolation="bwrap")
        print(f"without a crash or hang (the solution): {baseline.score:g}/{baseline.max_score:g}")
        for scenario, path, config in scenarios.crash_and_hang_corpus(folder):
            started = time.monotonic()
            results = grade(path, **config)
            skipped = ", ".join(f"cell {c.cell}" for c in results.execution.skipped_cells)
            print(
                f"{scenario:34s} {results.score:5g}/{results.max_score:g} "
                f"(without it {baseline.score:g}) in {time.monotonic() - started:5.1f} s; "
                f"{results.execution.status}{'; skipped ' + skipped if skipped else ''}"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=5)
    args = parser.parse_args()
    cost(args.pairs)
    crash_and_hang()


if __name__ == "__main__":
    main()
