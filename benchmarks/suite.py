"""Issue 12's figure: how long `make test` takes on a fresh clone, step by step, and where the test
suite's CPU goes (each test file run alone), with the machine-wide CPU each step used.

The suite is bound by CPU on a small machine: the machine-wide figure (all processes, kernels and
sandboxes included, read from /proc/stat) divided by the cores is the least wall time any
scheduling of it can take.

Run: .venv/bin/python benchmarks/suite.py [--per-file] [--busy]   (prints the figures; asserts
nothing). Linux only. Run it on a quiet machine: it measures the machine, not only itself.
  --per-file  also run each test file alone, one after another (several minutes more)
  --busy      run the suite beside one busy process per core (the load-proof run)
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from whole_process import machine_cpu  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
SUITE = ["-m", "pytest", "-n", "3", "--dist", "worksteal", "-q", "-p", "no:cacheprovider"]


def timed(argv: Sequence[str], cwd: Path) -> tuple[float, float, str]:
    """Run `argv` in `cwd`: its wall seconds, the machine's busy CPU seconds meanwhile, and the
    last line of its output."""
    env = dict(os.environ, SDL_VIDEODRIVER="dummy", MPLBACKEND="Agg")
    cpu, started = machine_cpu(), time.monotonic()
    done = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True)
    wall, used = time.monotonic() - started, machine_cpu() - cpu
    lines = [line for line in (done.stdout + done.stderr).splitlines() if line.strip()]
    last = lines[-1] if lines else ""
    if done.returncode != 0:
        last = f"FAILED ({done.returncode}): {last}"
    return wall, used, last


def busy() -> None:  # (busy_machine.py has its twin, but importing it costs 2.7 s of nbclient)
    while True:
        pass


def row(name: str, wall: float, cpu: float, note: str = "") -> None:
    print(f"  {name:<34} {wall:7.1f} s wall {cpu:7.1f} CPU-s  {note}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--per-file", action="store_true")
    parser.add_argument("--busy", action="store_true")
    args = parser.parse_args()
    cores = len(os.sched_getaffinity(0))
    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True
    ).stdout.strip()
    with tempfile.TemporaryDirectory(prefix="suite-") as folder:
        clone = Path(folder) / "clone"
        subprocess.run(["git", "clone", "-q", str(REPO), str(clone)], check=True)
        python = str(clone / ".venv" / "bin" / "python")
        print(f"make test on a fresh clone of {commit}, {cores} cores:")
        total_wall = total_cpu = 0.0
        tests = [python, *SUITE]
        steps = [
            ("setup (venv, pip install)", ["make", "setup"]),
            ("ruff, format (make lint)", ["make", "lint"]),
            ("build --check", [python, "-m", "grader", "build", "--check"]),
            ("the tests (pytest -n 3)", tests),
        ]
        for name, argv in steps:
            workers = []
            if argv is tests and args.busy:
                workers = [multiprocessing.Process(target=busy, daemon=True) for _ in range(cores)]
                for worker in workers:
                    worker.start()
                name += f", {cores} busy"
            wall, cpu, last = timed(argv, clone)
            for worker in workers:
                worker.terminate()
            total_wall, total_cpu = total_wall + wall, total_cpu + cpu
            note = last if argv is tests or last.startswith("FAILED") else ""
            row(name, wall, cpu, note)
            if last.startswith("FAILED") and argv is not tests:
                return
        row("make test", total_wall, total_cpu)
        if args.busy:
            print("  (the busy processes' CPU is in the test step's figure)")
        else:
            print(f"  least wall time of the tests' CPU on {cores} cores: {cpu / cores:.0f} s")
        if not args.per_file:
            return
        print("each test file alone, one after another (its process start included):")
        files = sorted((clone / "tests").glob("test_*.py"))
        figures = []
        for path in files:
            wall, cpu, last = timed(
                [python, *SUITE[:2], "-q", "-p", "no:cacheprovider", str(path)], clone
            )
            counted = re.search(r"(\d+) passed", last)
            figures.append((cpu, wall, path.name, counted.group(1) if counted else last))
        for cpu, wall, name, note in sorted(figures, reverse=True):
            row(name, wall, cpu, f"{note} tests" if note.isdigit() else note)
        row("all files", sum(f[1] for f in figures), sum(f[0] for f in figures))


if __name__ == "__main__":
    main()
