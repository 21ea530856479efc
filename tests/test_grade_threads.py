"""`grade` sizes the thread pools as a batch's workers do (execution/limits.py THREAD_VARIABLES):
one thread each unless the TA's environment says otherwise, for the grader's own judges and, kept
by the kernel's environment, for the student's kernel, so one notebook runs alike in `grade` and
in a batch (and the judges' tiny tensors do not spin on two threads)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest

from grader.execution import limits

pytestmark = pytest.mark.kernel  # each test runs `python -m grader grade`

MINI = Path(__file__).resolve().parent / "labs" / "mini_lab"
# The submission's first cell fails unless its kernel has the thread counts `WANTED` names.
CHECK = "import os\nseen = os.environ.get('OMP_NUM_THREADS')\nassert seen == {wanted!r}, seen\n"


def _kernel_errors(tmp_path: Path, wanted: str, environ: dict[str, str]) -> list[str]:
    nb = nbformat.read(MINI / "mini_solution.ipynb", as_version=4)
    nb.cells.insert(0, nbformat.v4.new_code_cell(CHECK.format(wanted=wanted)))
    notebook = tmp_path / "mini.ipynb"
    nbformat.write(nb, notebook)
    done = subprocess.run(
        [sys.executable, "-m", "grader", "--lab", str(MINI), "grade", str(notebook)]
        + ["--json", str(tmp_path / "r.json")],
        capture_output=True,
        text=True,
        timeout=300,
        env=environ,
    )
    assert done.returncode == 0, done.stderr
    report = json.loads((tmp_path / "r.json").read_text())
    return [e["message"] for e in report["execution"]["errors"]]


def _without_threads() -> dict[str, str]:
    environ = {k: v for k, v in os.environ.items() if k != "GRADER_LAB"}
    return {k: v for k, v in environ.items() if k not in limits.THREAD_VARIABLES}


def test_the_kernel_of_a_grade_runs_one_thread_a_pool_by_default(tmp_path):
    assert _kernel_errors(tmp_path, "1", _without_threads()) == []


def test_the_tas_own_thread_count_wins(tmp_path):
    assert _kernel_errors(tmp_path, "3", {**_without_threads(), "OMP_NUM_THREADS": "3"}) == []


def test_one_thread_is_only_a_default():
    assert limits.with_one_thread({"MKL_NUM_THREADS": "4"}) == {
        "OMP_NUM_THREADS": "1",
        "MKL_NUM_THREADS": "4",
    }
