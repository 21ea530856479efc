"""Issue 5's and 9's figures: grade every hostile scenario of tests/test_hostile.py and
tests/test_sandbox.py, each in a process of its own, and print its grading time against its time
limit (the notebook's budget plus the probes' time) and the peak memory of the grader (and of the
kernel, where the kernel is a child the grader waits for: not under bubblewrap, whose kernels are
killed with their sandbox).

Run: .venv/bin/python benchmarks/hostile.py   (prints the figures; asserts nothing)
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

DEFAULT_BUDGET = 300.0  # GradingConfig's budget in grading mode
TESTS = Path(__file__).resolve().parents[1] / "tests"
sys.path.insert(0, str(TESTS))
import test_hostile as scenarios  # noqa: E402
import test_sandbox as sandbox_scenarios  # noqa: E402

PROBE_TIME = 4 * 60.0  # GradingConfig's probe_timeout for each of the four questions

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


def main() -> None:
    with tempfile.TemporaryDirectory() as name:
        rows, missing = [], []
        (Path(name) / "sandbox").mkdir()
        corpus = scenarios.corpus(Path(name)) + sandbox_scenarios.corpus(Path(name) / "sandbox")
        for scenario, path, config in corpus:
            done = subprocess.run(
                [sys.executable, "-c", MEASURE, str(path), json.dumps(config)],
                capture_output=True,
                text=True,
            )
            lines = done.stdout.strip().splitlines()
            if done.returncode != 0 or not lines:  # the grader itself failed: no report
                print(f"{scenario:38s} NO REPORT: {done.stderr.strip()[-300:]}")
                missing.append(scenario)
                continue
            figures = json.loads(lines[-1])
            probes = 4 * config["probe_timeout"] if "probe_timeout" in config else PROBE_TIME
            budget = config.get("budget", DEFAULT_BUDGET) + probes
            rows.append((scenario, figures, budget))
            print(
                f"{scenario:38s} {figures['status']:17s} {figures['seconds']:5.1f} s "
                f"(limit {budget:g} s)  score {figures['score']:g}/{figures['max']:g}  "
                f"grader {figures['grader_mb']:5.0f} MB  kernel {figures['kernel_mb']:5.0f} MB"
            )
    longest = max(rows, key=lambda r: r[1]["seconds"])
    over = [r[0] for r in rows if r[1]["seconds"] > r[2]]
    print(
        f"{len(rows)} of {len(rows) + len(missing)} scenarios graded; longest {longest[0]} "
        f"{longest[1]['seconds']:.1f} s (limit {longest[2]:g} s); over their limit: {over or 'none'}"
    )
    print(
        f"peak grader {max(r[1]['grader_mb'] for r in rows):.0f} MB, "
        f"peak kernel {max(r[1]['kernel_mb'] for r in rows):.0f} MB"
    )


if __name__ == "__main__":
    main()
