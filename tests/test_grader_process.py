"""The grader's own process: what it does not import (grader.execution.imports) and how the grade
verb ends it (grader.cli.exit_now)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from grader.cli import main

pytestmark = pytest.mark.kernel  # every test here starts kernels or grader processes


def run(code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)


def test_the_grader_reads_notebooks_without_rfc3987_syntax():
    done = run(
        "import sys, grader.cli, nbformat\n"
        "nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell('x = 1')])\n"
        "nbformat.validate(nbformat.reads(nbformat.writes(nb), as_version=4))\n"
        "print(sys.modules.get('rfc3987_syntax', 'absent'))"
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() in ("None", "absent")


def test_an_earlier_import_of_rfc3987_syntax_is_left_alone():
    done = run(
        "import sys\n"
        "sys.modules['rfc3987_syntax'] = marker = type(sys)('rfc3987_syntax')\n"
        "import grader.cli\n"
        "print(sys.modules['rfc3987_syntax'] is marker)"
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "True"


def test_main_called_with_arguments_returns(tmp_path):
    assert main(["grade", str(tmp_path / "missing.ipynb")]) == 2  # and this test is still running


def test_the_grade_program_exits_with_its_status_and_its_output(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "grader", "grade", str(tmp_path / "missing.ipynb")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2
    assert "no such file" in done.stderr
