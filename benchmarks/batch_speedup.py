"""Issue 4's figure: batch grading throughput with one worker and with two, on the same class.

Builds N submissions (copies of the solution notebook, one folder each, as a course export has
them), runs `python -m grader batch` on them with each -j into a fresh output folder, and prints
submissions per minute, seconds per submission and the speedup over the first -j, and the CPU
seconds spent per submission: by a cgroup of the batch's own where one can be made (every process
the batch starts, the sandboxed kernels too), split into the kernels' CPU (sampled from /proc while
they run) and the rest, the grader's; else the machine's, from /proc/stat (anything else running
counts too: measure on an idle machine then).

Each -j runs twice where the batch can have a zygote (issue 11: kernels forked from a parent that
imported ipykernel, torch and gymnasium once): with it, and with `GRADER_ZYGOTE=off` (every kernel
starts afresh), interleaved.

Run: .venv/bin/python benchmarks/batch_speedup.py [--submissions 10] [--jobs 1 2]
"""

from __future__ import annotations

import argparse
import csv
import os
import shutil
import sys
import tempfile
from pathlib import Path

from grader.execution.zygote import OFF, ZYGOTE_VARIABLE, zygote_problem
from grader.labs.lab3 import LAB

sys.path.insert(0, str(Path(__file__).resolve().parent))
from whole_process import Cgroup, run_measured  # noqa: E402


def make_class(folder: Path, count: int) -> None:
    for i in range(count):
        student = folder / f"student-{i:03d}"
        student.mkdir(parents=True)
        shutil.copy(LAB.solution_path, student / "lab3.ipynb")


def run_batch(
    submissions: Path, out: Path, jobs: int, zygote: bool, checkout: Path | None = None
) -> tuple[float, float, float]:
    """Wall-clock, CPU and kernel CPU seconds of one batch (the kernels' NaN without a cgroup,
    whose CPU is then the whole machine's: measure on an idle machine); fails loudly unless every
    submission ran ok. With `checkout`, that checkout's grader grades."""
    argv = [sys.executable, "-m", "grader", "batch", str(submissions), "--out", str(out)]
    env = {ZYGOTE_VARIABLE: "" if zygote else OFF}
    if checkout is not None:
        env["PYTHONPATH"] = str(checkout)
    cwd = checkout or Path.cwd()
    measured = run_measured([*argv, "-j", str(jobs)], cwd=cwd, extra_env=env)
    with (out / "gradebook.csv").open(encoding="utf-8", newline="") as source:
        rows = list(csv.DictReader(source))
    statuses = [row["status"] for row in rows]
    if statuses.count("ok") != len(statuses):
        raise SystemExit(f"batch -j{jobs}: not every submission ran ok: {statuses}")
    # The same notebook every time: one score, or grading is not deterministic.
    scores = sorted({row["total"] for row in rows})
    if len(scores) != 1:
        raise SystemExit(f"batch -j{jobs}: copies of one notebook got different scores: {scores}")
    return measured["wall"], measured["cpu"], measured["kernel"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--submissions", type=int, default=10)
    parser.add_argument("--jobs", type=int, nargs="+", default=[1, 2])
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="batch-speedup-") as tmp:
        submissions = Path(tmp) / "class"
        make_class(submissions, args.submissions)
        kinds = [True, False] if zygote_problem() is None else [False]
        timings = {
            (j, zygote): run_batch(submissions, Path(tmp) / f"out-j{j}-{zygote}", j, zygote)
            for j in args.jobs
            for zygote in kinds
        }
    load = os.getloadavg()[0]
    print(f"{args.submissions} submissions (copies of the solution), {os.cpu_count()} cores")
    print("every run: every submission ok, and all of them one score (deterministic grading)")
    print(f"load average at the end: {load:.1f} (other work on the machine slows wall-clock times)")
    base = {zygote: timings[args.jobs[0], zygote][0] for zygote in kinds}
    accounting = "a cgroup" if timings and Cgroup.available() else "/proc/stat"
    print(f"CPU by {accounting}")
    for (jobs, zygote), (seconds, cpu, kernels) in timings.items():
        per_minute = args.submissions / seconds * 60
        kind = "zygote" if zygote else "afresh"
        print(
            f"  -j{jobs} {kind}: {seconds:6.1f} s  {per_minute:5.1f} submissions/min  "
            f"{seconds / args.submissions:5.2f} s/submission  "
            f"speedup {base[zygote] / seconds:4.2f}x  "
            f"CPU {cpu / args.submissions:5.2f} s/submission (kernel "
            f"{kernels / args.submissions:4.2f}, grader {(cpu - kernels) / args.submissions:4.2f})"
        )


if __name__ == "__main__":
    main()
