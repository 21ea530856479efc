"""Issue 11's fourth figure: the solution notebook in full mode (a student's own run) against its
previous training schedule, in the same run, with the quality figures that must not get worse.

The baseline is today's notebook with the schedule it had before (80 epochs at lr 3e-3, 8
comparison epochs, 15 long-data epochs, Adam not fused), so that the difference is the schedule alone. Targets:
at most 25 s on an idle 2-core machine, held-out MSE at most 1e-7, at least 90% of held-out
episodes tracked open-loop. Runs alternate (notebook, baseline, notebook, ...); medians printed.

Run: .venv/bin/python benchmarks/full_mode.py [--repeats 3]   (prints the figures; asserts nothing)
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import nbformat

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from notebook_runner import errors_of, execute  # noqa: E402

from grader.labs.lab3 import SOLUTION as DEFAULT_SOLUTION  # noqa: E402

# (today's line, the baseline's line) in the solution notebook
PREVIOUS_SCHEDULE = (
    ("NUM_EPOCHS = 1 if GRADING else 35", "NUM_EPOCHS = 1 if GRADING else 80"),
    ("LEARNING_RATE = 8e-3", "LEARNING_RATE = 3e-3"),
    ("lr=LEARNING_RATE, fused=True)", "lr=LEARNING_RATE)"),
    ("NUM_COMPARE_EPOCHS = 1 if GRADING else 5", "NUM_COMPARE_EPOCHS = 1 if GRADING else 8"),
    ("NUM_LONG_EPOCHS = 1 if GRADING else 8", "NUM_LONG_EPOCHS = 1 if GRADING else 15"),
)
TARGET_SECONDS, TARGET_MSE, TARGET_TRACKED = 25.0, 1e-7, 0.90


def baseline_notebook(folder: Path) -> Path:
    nb = nbformat.read(DEFAULT_SOLUTION, as_version=4)
    text = nbformat.writes(nb)
    for today, before in PREVIOUS_SCHEDULE:
        if today not in text:
            raise SystemExit(f"the solution notebook no longer has {today!r}: update this script")
        text = text.replace(today, before)
    path = folder / "baseline.ipynb"
    path.write_text(text)
    return path


def run(notebook: Path) -> tuple[float, dict]:
    with tempfile.TemporaryDirectory() as folder:
        started = time.perf_counter()
        nb, quality = execute(notebook, Path(folder), grading=False, expression="MODEL_QUALITY")
        seconds = time.perf_counter() - started
    if errors := errors_of(nb):
        raise SystemExit(f"{notebook.name}: {errors}")
    return seconds, quality


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.2f} (1 min), {os.cpu_count()} cores")
    runs: dict[str, list[tuple[float, dict]]] = {"notebook": [], "baseline": []}
    with tempfile.TemporaryDirectory() as folder:
        notebooks = {"notebook": DEFAULT_SOLUTION, "baseline": baseline_notebook(Path(folder))}
        for _ in range(args.repeats):
            for name, path in notebooks.items():
                runs[name].append(run(path))
    for name, results in runs.items():
        seconds = statistics.median(s for s, _ in results)
        quality = results[0][1]  # the notebook is seeded: every run gives the same figures
        print(
            f"{name:8s}: {seconds:5.1f} s median of {len(results)} "
            f"({', '.join(f'{s:.1f}' for s, _ in results)}); held-out MSE "
            f"{quality['held_out_mse']:.2e}, tracked {quality['tracked']:.0%}"
        )
    seconds = statistics.median(s for s, _ in runs["notebook"])
    quality = runs["notebook"][0][1]
    print(
        f"targets: <= {TARGET_SECONDS:.0f} s: {'met' if seconds <= TARGET_SECONDS else 'NOT met'}; "
        f"MSE <= {TARGET_MSE:.0e}: {'met' if quality['held_out_mse'] <= TARGET_MSE else 'NOT met'}; "
        f"tracked >= {TARGET_TRACKED:.0%}: {'met' if quality['tracked'] >= TARGET_TRACKED else 'NOT met'}"
    )
    print(f"load average after: {os.getloadavg()[0]:.2f} (1 min)")


if __name__ == "__main__":
    main()
