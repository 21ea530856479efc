"""Issue 5's figures: grade every hostile scenario of tests/test_hostile.py, each in a process of its
own, and print its grading time against the budget and the peak memory of the grader and kernel.

Run: .venv/bin/python benchmarks/hostile.py   (prints the figures; asserts nothing)
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1] / "tests"
sys.path.insert(0, str(TESTS))
import test_hostile as scenarios  # noqa: E402
from corpus import make_submission  # noqa: E402

# Grades one notebook and prints JSON: status, seconds, score, peak RSS of itself and of its children
# (the kernel is a child the grader waits for, so RUSAGE_CHILDREN holds the kernel's peak).
MEASURE = """
import json, resource, sys, time
from pathlib import Path
from grader.pipeline import GradingConfig, grade_notebook
started = time.monotonic()
config = GradingConfig(**json.loads(sys.argv[2]))
results = grade_notebook(Path(sys.argv[1]), config)
print(json.dumps({
    "status": results.execution.status, "seconds": time.monotonic() - started,
    "score": results.score, "max": results.max_score,
    "grader_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    "kernel_mb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024,
}))
"""


def scenario_notebooks(folder: Path) -> list[tuple[str, Path, dict]]:
    fast = dict(scenarios.FAST)
    out = []
    for name, text in scenarios.UNREADABLE.items():
        path = folder / name
        path.write_text(text if text is not None else '{"cells": [')
        out.append((name, path, fast))
    for name, (source, _) in scenarios.RUNAWAY.items():
        out.append((name, make_submission(folder, name, extra_cells=[source]), fast))
    for name, source in scenarios.DYING.items():
        out.append((name, make_submission(folder, name, extra_cells=[source]), fast))
    blowup = "hog = []\nwhile True:\n    hog.append(bytearray(2**27))"
    limited = dict(fast, memory_limit=3 * 2**30)
    out.append(
        (
            "memory-blowup.ipynb",
            make_submission(folder, "memory-blowup.ipynb", extra_cells=[blowup]),
            limited,
        )
    )
    flood = "print('x' * 100_000_000)"
    out.append(
        (
            "print-100-mb.ipynb",
            make_submission(folder, "print-100-mb.ipynb", extra_cells=[flood]),
            fast,
        )
    )
    for name, source in scenarios.TAMPERING.items():
        wrong = {"simple_policy": scenarios.WRONG_POLICY}
        out.append((name, make_submission(folder, name, wrong, extra_cells=[source]), fast))
    return out


def main() -> None:
    with tempfile.TemporaryDirectory() as name:
        rows = []
        for scenario, path, config in scenario_notebooks(Path(name)):
            done = subprocess.run(
                [sys.executable, "-c", MEASURE, str(path), json.dumps(config)],
                capture_output=True,
                text=True,
            )
            figures = json.loads(done.stdout.strip().splitlines()[-1])
            rows.append((scenario, figures, config["budget"]))
            print(
                f"{scenario:38s} {figures['status']:17s} {figures['seconds']:5.1f} s "
                f"(budget {config['budget']:g} s)  score {figures['score']:g}/{figures['max']:g}  "
                f"grader {figures['grader_mb']:5.0f} MB  kernel {figures['kernel_mb']:5.0f} MB"
            )
    longest = max(rows, key=lambda r: r[1]["seconds"])
    print(f"{len(rows)} scenarios, all graded; longest {longest[0]} {longest[1]['seconds']:.1f} s")
    print(
        f"peak grader {max(r[1]['grader_mb'] for r in rows):.0f} MB, peak kernel {max(r[1]['kernel_mb'] for r in rows):.0f} MB"
    )


if __name__ == "__main__":
    main()
