"""The guard on grading's speed (issue 31): the benchmark's quick mode (one bare/grade pair and a
small batch) fails only on a gross regression, twice the figures recorded on the development
machine, never on a busy machine's noise (the CPU is counted by a cgroup, the ratio is of two
runs side by side)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAST_LINE = re.compile(
    r"grade/bare (?P<ratio>[\d.]+)x .* batch of \d+ at -j 2: (?P<cpu>[\d.]+) CPU-s a submission"
)


@pytest.mark.kernel
def test_the_quick_benchmark_finds_no_gross_regression():
    # (what it measures is the real thing: kernels started afresh, a batch with its own zygote)
    env = {k: v for k, v in os.environ.items() if k != "GRADER_ZYGOTE"}
    done = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "whole_process.py"), "--quick"],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        timeout=900,
    )
    last = done.stdout.strip().splitlines()[-1] if done.stdout.strip() else done.stderr[-2000:]
    assert LAST_LINE.search(last), last
    assert done.returncode == 0, done.stdout[-3000:]
    assert last.endswith("no gross regression"), last
