"""check("Q2") in the student's notebook runs the grader's public checks in the student's kernel."""

from __future__ import annotations

import subprocess
import sys
import types
from typing import Any

import nbformat
import pytest

from grader.reference import load_reference
from grader.reference.solution import DEFAULT_SOLUTION
from grader.selfcheck import check, run_selfcheck, summary


def reference_namespace() -> dict:
    """A stand-in for a student's kernel in which every graded function is the reference's."""
    return load_reference().namespace()


@pytest.mark.parametrize("question", ["Q2", "Q4", "Q5", "Q6"])
def test_the_reference_passes_every_public_check(question):
    tests = run_selfcheck(question, reference_namespace())
    assert tests and all(t.status == "passed" for t in tests if not t.hidden)
    assert f"{question} self-check: " in summary(question, tests)


def test_a_wrong_policy_gets_the_graders_hint_and_no_hidden_feedback():
    namespace = reference_namespace()
    exec("def simple_policy(state, p_random):\n    return 0 if state[2] > 0 else 1", namespace)
    tests = run_selfcheck("Q2", namespace)
    text = summary("Q2", tests)
    assert "FAIL sensible action when p_random = 0" in text
    assert "check the sign of the angle" in text
    hidden = [t for t in tests if t.hidden]
    assert hidden and all(t.name not in text for t in hidden)
    assert "hidden, run when you are graded" in text


def test_not_implemented_yet_is_said_plainly():
    namespace = reference_namespace()
    exec("def mse_loss(pred, target):\n    raise NotImplementedError", namespace)
    text = summary("Q6", run_selfcheck("Q6", namespace))
    assert "mse_loss is not implemented yet" in text


def test_in_grading_mode_the_self_check_does_nothing(monkeypatch, capsys):
    monkeypatch.setenv("LAB_GRADING", "1")
    check("Q2")
    assert capsys.readouterr().out == ""


def notebook_check() -> Any:
    """The notebook's own `check`, from its import cell."""
    nb = nbformat.read(DEFAULT_SOLUTION, as_version=4)
    (cell,) = [c for c in nb.cells if "from grader.selfcheck import check" in c.source]
    namespace: dict = {"os": __import__("os")}  # imported by the cell before it
    exec(compile(cell.source, "import-cell", "exec"), namespace)
    return namespace["check"]


def test_without_the_kit_the_cell_says_how_to_get_it(monkeypatch, capsys):
    check_in_notebook = notebook_check()
    # Where `grader` cannot be imported (a bare Colab), the import now raises ImportError.
    monkeypatch.setitem(sys.modules, "grader.selfcheck", None)
    check_in_notebook("Q2")
    out = capsys.readouterr().out
    assert "student kit beside this notebook" in out
    assert "!unzip -o lab3-student-kit.zip" in out


def test_the_kit_unzipped_after_the_import_cell_is_found_at_the_next_call(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "grader.selfcheck", None)
    check_in_notebook = notebook_check()  # the cell ran before the kit was there
    monkeypatch.delitem(sys.modules, "grader.selfcheck")  # ... and now it is
    monkeypatch.delenv("LAB_GRADING", raising=False)
    monkeypatch.setitem(sys.modules, "__main__", types.ModuleType("__main__"))  # defines nothing
    check_in_notebook("Q2")
    out = capsys.readouterr().out
    assert out.startswith("Q2 self-check: 0 of 3 tests passed")
    assert "simple_policy is not defined" in out


def test_the_kernel_side_loads_without_the_kernel_machinery():
    # The student's kernel imports the self-check and the grader's probe entry point; neither
    # should pull in nbclient, jupyter_client or zmq (they cost a fifth of a second per grading).
    code = (
        "import sys, grader.selfcheck, grader.kernel_side; "
        "print(sorted(m for m in ('nbclient', 'jupyter_client', 'zmq') if m in sys.modules))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"
