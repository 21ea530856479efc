"""Issue 11's fourth figure: the solution notebook in full mode (a student's own run, with videos
and full training) against the notebook as it was at BASELINE_COMMIT, in the same run, with the
quality figures that must not get worse.

Targets: at most 25 s on an idle 2-core machine, held-out MSE at most 1e-7, at least 90% of
held-out episodes tracked open-loop. Runs alternate (notebook, baseline, notebook, ...), so that
both meet the same load; the load average is printed with every run. Medians are printed, and
where each notebook's time goes, cell by cell (nbclient's timing of each cell).

Run: .venv/bin/python benchmarks/full_mode.py [--repeats 3]   (prints the figures; asserts nothing)
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

import nbformat

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from notebook_runner import errors_of, execute  # noqa: E402

from grader.labs.lab3 import REPO_ROOT  # noqa: E402
from grader.labs.lab3 import SOLUTION as DEFAULT_SOLUTION  # noqa: E402

# The notebook before issue 11's part 4: batches of 64 for 35 epochs (5 in Q6), a gc.collect()
# after each video, one open-loop rollout at a time.
BASELINE_COMMIT = "2b7cb59"
TARGET_SECONDS, TARGET_MSE, TARGET_TRACKED = 25.0, 1e-7, 0.90
# The phases of a full run, by cell id (the same ids in both notebooks); other cells are summed.
PHASES = {
    "052a8aac": "imports",
    "327437bd": "Q1 episode video",
    "7902cec2": "data collection",
    "c1627b0a": "training (Q5)",
    "18899684": "prediction videos (Q5)",
    "8f7a0fc5": "open-loop evaluation (Q5)",
    "40b86577": "loss comparison (Q6)",
    "7ef64835": "ext: untrained video",
    "0d7fd03a": "ext: past-the-end video",
    "69d8c9c6": "ext: long data and training",
    "7b81c9d9": "self-check Q5",
}
OTHER_CELLS = "other cells (plots, demo, checks Q2 Q4 Q6)"
OUTSIDE_CELLS = "kernel start and stop, reading back"


def baseline_notebook(folder: Path) -> Path:
    text = subprocess.run(
        ["git", "show", f"{BASELINE_COMMIT}:solutions/{DEFAULT_SOLUTION.name}"],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    path = folder / "baseline.ipynb"
    path.write_text(text)
    return path


def cell_seconds(cell: nbformat.NotebookNode) -> float:
    timing = cell.get("metadata", {}).get("execution", {})
    if "iopub.execute_input" not in timing or "shell.execute_reply" not in timing:
        return 0.0
    started, ended = (
        datetime.fromisoformat(timing[key].replace("Z", "+00:00"))
        for key in ("iopub.execute_input", "shell.execute_reply")
    )
    return (ended - started).total_seconds()


def phases_of(nb: nbformat.NotebookNode, seconds: float) -> dict[str, float]:
    phases = dict.fromkeys([*PHASES.values(), OTHER_CELLS, OUTSIDE_CELLS], 0.0)
    for cell in nb.cells[:-1]:  # the last cell is the probe that reads MODEL_QUALITY back
        if cell.cell_type == "code":
            phases[PHASES.get(cell.get("id"), OTHER_CELLS)] += cell_seconds(cell)
    phases[OUTSIDE_CELLS] = seconds - sum(phases.values())
    return phases


def run(notebook: Path) -> tuple[float, dict, dict[str, float], float]:
    with tempfile.TemporaryDirectory() as folder:
        started = time.perf_counter()
        nb, quality = execute(notebook, Path(folder), grading=False, expression="MODEL_QUALITY")
        seconds = time.perf_counter() - started
    if errors := errors_of(nb):
        raise SystemExit(f"{notebook.name}: {errors}")
    return seconds, quality, phases_of(nb, seconds), os.getloadavg()[0]


def met(ok: bool) -> str:
    return "met" if ok else "NOT met"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.2f} (1 min), {os.cpu_count()} cores")
    runs: dict[str, list[tuple[float, dict, dict[str, float], float]]] = {
        "notebook": [],
        "baseline": [],
    }
    with tempfile.TemporaryDirectory() as folder:
        notebooks = {"notebook": DEFAULT_SOLUTION, "baseline": baseline_notebook(Path(folder))}
        for _ in range(args.repeats):
            for name, path in notebooks.items():
                runs[name].append(result := run(path))
                print(f"  {name}: {result[0]:.1f} s (load average {result[3]:.2f} after it)")

    print(f"\nseconds per phase, median of {args.repeats} (baseline: {BASELINE_COMMIT})")
    print(f"{'':44s} {'baseline':>8s} {'notebook':>8s}")
    for phase in runs["notebook"][0][2]:
        before, after = (
            statistics.median(r[2][phase] for r in runs[name]) for name in ("baseline", "notebook")
        )
        print(f"  {phase:42s} {before:8.2f} {after:8.2f}")

    print()
    for name in ("baseline", "notebook"):
        results = runs[name]
        seconds = statistics.median(r[0] for r in results)
        quality = results[0][1]  # the notebook is seeded: every run gives the same figures
        print(
            f"{name:8s}: {seconds:5.1f} s median of {len(results)} "
            f"({', '.join(f'{r[0]:.1f}' for r in results)}); held-out MSE "
            f"{quality['held_out_mse']:.2e}, tracked {quality['tracked']:.0%}"
        )
        print(
            f"          targets: <= {TARGET_SECONDS:.0f} s {met(seconds <= TARGET_SECONDS)}; "
            f"MSE <= {TARGET_MSE:.0e} {met(quality['held_out_mse'] <= TARGET_MSE)}; "
            f"tracked >= {TARGET_TRACKED:.0%} {met(quality['tracked'] >= TARGET_TRACKED)}"
        )
    print(
        f"load average after: {os.getloadavg()[0]:.2f} (1 min); the time target is for an idle machine"
    )


if __name__ == "__main__":
    main()
