"""The Python side of `run_autograder`: find the student's notebook, grade it in a subprocess, and
always write `results/results.json`, with a score of 0 and a visible message when grading fails.

    python -m grader.gradescope.autograde [--root /autograder]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from grader.execution.imports import skip_slow_optional_imports

skip_slow_optional_imports()  # before grader.batch imports nbformat

from grader.atomic import write_atomically  # noqa: E402
from grader.execution import limits  # noqa: E402
from grader.execution.limits import TIMEOUT_MARGIN  # noqa: E402
from grader.gradescope.results import gradescope_results  # noqa: E402
from grader.model.lab import Lab, load_lab  # noqa: E402
from grader.pipeline import GradingConfig, not_graded  # noqa: E402

DEFAULT_RUN_AS = "student"  # setup.sh creates this user


def find_notebook(submission: Path, lab: Lab) -> tuple[Path | None, str]:
    """The notebook to grade, and a note for the student when the choice was not obvious."""
    found = sorted(
        p
        for p in submission.rglob("*.ipynb")
        if p.is_file() and ".ipynb_checkpoints" not in p.relative_to(submission).parts
    )
    if not found:
        return None, ""
    if len(found) == 1:
        return found[0], ""
    chosen = next((p for p in found if p.name == lab.notebook_name), found[0])
    names = ", ".join(p.relative_to(submission).as_posix() for p in found)
    note = f"Your submission has {len(found)} notebooks ({names}); graded {chosen.name}."
    return chosen, note


def run_as(environ: Mapping[str, str], euid: int) -> str | None:
    """The user the student's kernel runs as: `student` when the grader is root, unless
    GRADER_RUN_AS says otherwise (an empty value: never switch)."""
    if euid != 0:
        return None
    return environ.get("GRADER_RUN_AS", DEFAULT_RUN_AS) or None


def isolation(environ: Mapping[str, str]) -> str:
    """How the student's kernel is kept apart: `auto` (bubblewrap as `student` where the container
    allows it, else `student` alone), unless GRADER_ISOLATION says otherwise."""
    return environ.get("GRADER_ISOLATION", "") or limits.ISOLATION


def grade_command(
    notebook: Path, results: Path, lab: Lab, user: str | None, isolated: str = "auto"
) -> list[str]:
    argv = [sys.executable, "-m", "grader", "--lab", lab.spec, "grade", str(notebook)]
    argv += ["--gradescope", str(results)]
    argv += ["--isolation", isolated]
    return argv + (["--run-as", user] if user else [])


def _write(path: Path, data: dict[str, Any]) -> None:
    write_atomically(path, json.dumps(data, indent=2) + "\n")


def _not_graded(lab: Lab, name: str, message: str, started: float) -> dict[str, Any]:
    seconds = time.monotonic() - started
    data = gradescope_results(not_graded(lab, name, "grader_error", message, seconds))
    data["score"] = 0.0
    return data


def autograde(root: Path, lab: Lab) -> dict[str, Any]:
    """Grade `root/submission` as `lab` and return results.json's content (never raises for a
    submission)."""
    started = time.monotonic()
    notebook, note = find_notebook(root / "submission", lab)
    if notebook is None:
        message = (
            f"No notebook (.ipynb) was found in your submission. Upload your {lab.notebook_name}."
        )
        return _not_graded(lab, "(no notebook)", message, started)
    # The grader in its own process: whatever the notebook does to it, this one writes a result.
    graded = root / "results" / "graded.json"
    graded.unlink(missing_ok=True)
    user = run_as(os.environ, os.geteuid())
    argv = grade_command(notebook, graded, lab, user, isolation(os.environ))
    timeout = GradingConfig().longest(lab) + TIMEOUT_MARGIN
    try:
        returncode: int | str = subprocess.run(argv, timeout=timeout, check=False).returncode
    except subprocess.TimeoutExpired:
        returncode = f"stopped after {timeout:g} s"
    try:
        data = json.loads(graded.read_text(encoding="utf-8")) if returncode == 0 else None
    except (OSError, ValueError):
        data = None
    if not isinstance(data, dict):
        why = f"the grader stopped without a result ({returncode})"
        message = f"Your notebook could not be graded: {why}. Please tell your TA."
        data = _not_graded(lab, notebook.name, message, started)
    if note:
        data["output"] = f"{note}\n\n{data.get('output', '')}".strip()
    return data


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m grader.gradescope.autograde")
    parser.add_argument("--root", type=Path, default=Path("/autograder"), help="[/autograder]")
    parser.add_argument(
        "--lab", metavar="LAB", help="the lab: its module, or its package's folder [Lab 3]"
    )
    args = parser.parse_args(argv)
    results = args.root / "results" / "results.json"
    results.parent.mkdir(parents=True, exist_ok=True)
    data = autograde(args.root, load_lab(args.lab))
    _write(results, data)
    print(f"results.json: score {data.get('score')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
