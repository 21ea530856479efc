"""check("Q2") in the student's notebook runs the grader's public checks in the student's kernel."""

from __future__ import annotations

import subprocess
import sys
import types
from typing import Any

import nbformat
import pytest
from corpus import solution_function
from lab3 import DEFAULT_SOLUTION, DEFAULT_STUDENT, LAB, namespace_of

import grader
from grader.authoring.build import CODE_STUB, STUB_MESSAGE
from grader.reference import load_reference
from grader.reports.environment import fingerprint
from grader.selfcheck import STUB_MESSAGE as SELFCHECK_STUB_MESSAGE
from grader.selfcheck import (
    Callee,
    check,
    defining_cells,
    failing_callee,
    run_selfcheck,
    summary,
)


def reference_namespace() -> dict:
    """A stand-in for a student's kernel in which every graded function is the reference's."""
    return namespace_of(load_reference(LAB))


@pytest.mark.parametrize("question", LAB.question_ids)
@pytest.mark.kernel
def test_the_reference_passes_every_public_check(question):
    tests = run_selfcheck(question, reference_namespace(), LAB)
    assert tests and all(t.status == "passed" for t in tests if not t.hidden)
    assert f"{question} self-check: " in summary(question, tests, LAB)


def test_a_wrong_policy_gets_the_graders_hint_and_no_hidden_feedback():
    namespace = reference_namespace()
    exec("def simple_policy(state, p_random):\n    return 0 if state[2] > 0 else 1", namespace)
    tests = run_selfcheck("Q2", namespace, LAB)
    text = summary("Q2", tests, LAB)
    assert "FAIL sensible action when p_random = 0" in text
    assert "check the sign of the angle" in text
    hidden = [t for t in tests if t.hidden]
    assert hidden and all(t.name not in text for t in hidden)
    assert "hidden, run when you are graded" in text


def test_not_implemented_yet_is_said_plainly():
    namespace = reference_namespace()
    exec("def mse_loss(pred, target):\n    raise NotImplementedError", namespace)
    text = summary("Q6", run_selfcheck("Q6", namespace, LAB), LAB)
    assert "mse_loss is not done yet: it still raises NotImplementedError" in text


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


@pytest.mark.kernel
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


# ---- check("answers") and check("env") ----------------------------------------------------

PARTLY_ANSWERED = ("Q5.believable", "Q5.p_random")
# An answer long enough for any question's declared length (lab.min_words): 24 words.
OWN_ANSWER = (
    "My own answer: the prediction follows the true episode for a while, then it drifts away "
    "because each step starts from the previous prediction."
)


def partly_answered_notebook() -> nbformat.NotebookNode:
    """The student notebook with 2 answers written, Q5.uses still the placeholder and the answer
    cell of Q6.best_loss deleted; its metadata lists those four written questions only."""
    nb = nbformat.read(DEFAULT_STUDENT, as_version=4)
    lab = nb.metadata["lab"]
    lab["answers"] = [a for a in lab["answers"] if a["id"].startswith(("Q5.", "Q6."))]
    assert [a["id"] for a in lab["answers"]] == [*PARTLY_ANSWERED, "Q5.uses", "Q6.best_loss"]
    for cell in nb.cells:
        if cell.get("metadata", {}).get("lab", {}).get("answer") in PARTLY_ANSWERED:
            cell.source = OWN_ANSWER
    nb.cells = [c for c in nb.cells if c.get("id") != "answer-Q6-best_loss"]
    return nb


@pytest.fixture
def student_folder(tmp_path, monkeypatch):
    """A folder with the partly answered notebook saved as lab3.ipynb, as the current folder."""
    nbformat.write(partly_answered_notebook(), tmp_path / "lab3.ipynb")
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("JPY_SESSION_NAME", raising=False)
    monkeypatch.delenv("LAB_GRADING", raising=False)
    return tmp_path


def test_check_answers_lists_what_is_still_unanswered(student_folder, capsys):
    check("answers")
    out = capsys.readouterr().out
    assert "Written answers in lab3.ipynb as last saved: 2 of 4 required answered" in out
    assert "ok    Q5.believable" in out and "ok    Q5.p_random" in out
    assert "TODO  Q5.uses: unanswered: still the placeholder" in out
    assert "TODO  Q6.best_loss: not found: the answer cell was deleted or moved" in out
    assert "Ctrl-S" in out and "not yet saved are not seen" in out


def test_check_answers_reads_the_notebook_jupyter_names(student_folder, monkeypatch, capsys):
    # Jupyter Server sets JPY_SESSION_NAME to the notebook's path: a copy under another name.
    elsewhere = student_folder / "work" / "my lab (1).ipynb"
    elsewhere.parent.mkdir()
    nb = partly_answered_notebook()
    for cell in nb.cells:
        if cell.get("id") == "answer-Q5-uses":
            cell.source = OWN_ANSWER.replace("My own answer", "Planning, where it is costly")
    nbformat.write(nb, elsewhere)
    monkeypatch.setenv("JPY_SESSION_NAME", str(elsewhere))
    check("answers")
    out = capsys.readouterr().out
    assert "Written answers in my lab (1).ipynb as last saved: 3 of 4 required answered" in out
    assert "ok    Q5.uses" in out
    # a path relative to the folder the server started in works too
    monkeypatch.setenv("JPY_SESSION_NAME", "work/my lab (1).ipynb")
    check("answers")
    assert "3 of 4 required answered" in capsys.readouterr().out


def test_check_answers_when_everything_is_answered(student_folder, capsys):
    nb = nbformat.read(DEFAULT_SOLUTION, as_version=4)
    nb.metadata["lab"] = nbformat.read(DEFAULT_STUDENT, as_version=4).metadata["lab"]
    nbformat.write(nb, student_folder / "lab3.ipynb")
    check("answers")
    out = capsys.readouterr().out
    assert "4 of 4 required answered; optional: 3 of 3" in out
    assert "Every required question has an answer." in out
    assert "TODO" not in out


def test_check_answers_tells_the_optional_questions_apart(student_folder, capsys):
    # The student notebook as handed out, its four required answers written: the extensions'
    # three questions are optional (the notebook says so), never a TODO.
    nb = nbformat.read(DEFAULT_STUDENT, as_version=4)
    for cell in nb.cells:
        answer = cell.get("metadata", {}).get("lab", {}).get("answer", "")
        if answer and not answer.startswith("Ext."):
            cell.source = OWN_ANSWER
    nbformat.write(nb, student_folder / "lab3.ipynb")
    check("answers")
    out = capsys.readouterr().out
    assert "4 of 4 required answered; optional: 0 of 3" in out
    assert "Every required question has an answer." in out
    assert "TODO" not in out
    assert "-     Ext.untrained (optional, not graded): unanswered" in out


@pytest.mark.parametrize(
    ("content", "said"),
    [
        (None, "no notebook at"),
        ("this is not json", "could not read"),
        ('{"cells": 3}', "could not read"),
        (nbformat.writes(nbformat.v4.new_notebook()), "lists no written questions"),
    ],
)
def test_a_notebook_that_cannot_be_read_gets_a_message_not_a_traceback(
    student_folder, capsys, content, said
):
    path = student_folder / "lab3.ipynb"
    if content is None:
        path.unlink()
    else:
        path.write_text(content)
    check("answers")
    captured = capsys.readouterr()
    assert said in captured.out and "Traceback" not in captured.out + captured.err
    assert "could not run" not in captured.out  # a message of its own, not the catch-all


def test_check_env_prints_the_fingerprint_in_one_line(monkeypatch, capsys):
    monkeypatch.delenv("LAB_GRADING", raising=False)
    check("env")
    out = capsys.readouterr().out
    assert out.count("\n") == 1 and out.startswith("This is your own kernel, running Python ")
    expected = fingerprint(LAB.packages, grader=grader.__version__)
    for key in (*LAB.packages, "nbclient", "ipykernel", "grader"):
        assert f"{key} {expected[key]}" in out
    for library in ("matplotlib", "moviepy", "pygame"):  # what the lab imports, every one
        assert library in out
    assert f"Python {expected['python']}" in out
    assert "isolation" not in out and "sandbox of its own" in out


def test_answers_and_env_work_through_the_notebooks_own_check(student_folder, capsys):
    check_in_notebook = notebook_check()
    check_in_notebook("answers")
    assert "2 of 4 required answered" in capsys.readouterr().out
    check_in_notebook("env")
    assert capsys.readouterr().out.startswith("This is your own kernel, running Python ")


def test_in_grading_mode_answers_and_env_print_nothing(student_folder, monkeypatch, capsys):
    monkeypatch.setenv("LAB_GRADING", "1")
    check("answers")
    check("env")
    assert capsys.readouterr().out == ""


def test_in_a_cascade_the_failing_line_names_the_students_own_helper_first():
    # A simple_policy with the wrong sign makes collect_data's own policy test fail here: the
    # line itself must say that simple_policy, failing its own check, is the likely cause.
    namespace = reference_namespace()
    exec("def simple_policy(state, p_random):\n    return 0 if state[2] > 0 else 1", namespace)
    tests = run_selfcheck("Q4", namespace, LAB)
    text = summary("Q4", tests, LAB, failing_callee("Q4", tests, namespace, LAB))
    failing = text.split("FAIL actions follow simple_policy at the given p_random\n")[1]
    first = failing.splitlines()[0]
    assert 'likely cause: your simple_policy, which fails its own check (check("Q2"))' in first


def test_a_correct_helper_is_not_blamed_for_the_callers_own_mistake():
    namespace = reference_namespace()
    exec(
        "def collect_data(env, num_episodes, p_random):\n"
        "    return _reference_collect(env, num_episodes, 0.0)",
        namespace,
    )
    namespace["_reference_collect"] = reference_namespace()["collect_data"]
    tests = run_selfcheck("Q4", namespace, LAB)
    assert any(t.status != "passed" for t in tests)
    assert failing_callee("Q4", tests, namespace, LAB) is None
    assert "likely cause" not in summary("Q4", tests, LAB, None)


def test_within_one_question_a_failing_train_step_is_named_on_train_models_line():
    namespace = reference_namespace()
    exec("def train_step(model, optimiser, loss_fn, inputs, targets):\n    return 0.0", namespace)
    tests = run_selfcheck("Q5", namespace, LAB)
    text = summary("Q5", tests, LAB, failing_callee("Q5", tests, namespace, LAB))
    assert "likely cause: your train_step, which fails its own check (above)" in text


def test_a_function_not_defined_in_this_kernel_points_to_its_cell_first(student_folder, capsys):
    # A fresh kernel where the cell defining simple_policy has not run: the likelier cause first.
    namespace = reference_namespace()
    del namespace["simple_policy"]
    tests = run_selfcheck("Q2", namespace, LAB)
    cells = defining_cells(("simple_policy",), student_folder / "lab3.ipynb")
    text = summary("Q2", tests, LAB, None, defined_in=cells)
    assert cells["simple_policy"].startswith(
        'the cell under "Question 2: a hand-made policy" (cell '
    )
    assert text.count("is not defined") == 1  # said once, not under every test
    said = text.split("simple_policy is not defined in this kernel: run ", 1)[1]
    assert said.startswith(cells["simple_policy"] + " first")
    assert said.index("first") < said.index("keep the name simple_policy")


def test_a_function_not_written_yet_is_said_once_and_blames_no_helper():
    # collect_data still the stub, and simple_policy wrong too: no "likely cause" under Q4's tests
    namespace = reference_namespace()
    exec("def simple_policy(state, p_random):\n    return 0 if state[2] > 0 else 1", namespace)
    stub = 'def collect_data(env, num_episodes, p_random):\n    raise NotImplementedError("x")'
    exec(stub, namespace)
    tests = run_selfcheck("Q4", namespace, LAB)
    text = summary("Q4", tests, LAB, failing_callee("Q4", tests, namespace, LAB))
    assert "likely cause" not in text and "calls your own simple_policy" not in text
    assert text.count("NotImplementedError") == 1
    assert "collect_data is not done yet: it still raises NotImplementedError" in text


def test_a_helper_not_defined_yet_is_said_once_with_its_cell_and_blamed_nowhere_else(
    student_folder,
):
    # collect_data checked in a kernel where simple_policy's cell has not run: each of its five
    # tests fails with the same NameError. Said once, with the cell to run, not five times.
    namespace = reference_namespace()
    del namespace["simple_policy"]
    tests = run_selfcheck("Q4", namespace, LAB)
    callee = failing_callee("Q4", tests, namespace, LAB)
    assert callee == Callee("simple_policy", "missing")
    cells = defining_cells(("simple_policy",), student_folder / "lab3.ipynb")
    text = summary("Q4", tests, LAB, callee, defined_in=cells)
    assert "likely cause" not in text and "fails its own check" not in text
    assert text.count("simple_policy is not defined yet: run its cell first") == 1
    assert f"run its cell first: {cells['simple_policy']}" in text
    assert text.count("NameError") == 0  # the five identical tracebacks are not repeated
    assert "calls your own simple_policy" not in text  # nor the cascade note


def test_check_names_the_missing_helpers_cell_from_the_saved_notebook(
    student_folder, monkeypatch, capsys
):
    main = types.ModuleType("__main__")  # a fresh kernel that ran collect_data's cell only
    main.__dict__.update(reference_namespace())
    del main.__dict__["simple_policy"]
    exec(solution_function("collect_data"), main.__dict__)
    monkeypatch.setitem(sys.modules, "__main__", main)
    check("Q4")
    out = capsys.readouterr().out
    assert out.startswith("Q4 self-check: 0 of 5 tests passed")
    said = 'simple_policy is not defined yet: run its cell first: the cell under "Question 2'
    assert out.count(said) == 1, out


def test_a_helper_still_its_stub_is_named_not_the_caller():
    # collect_data written, simple_policy still the stub: collect_data is not "not done".
    namespace = reference_namespace()
    stub = "def simple_policy(state, p_random):\n" + CODE_STUB.format(
        indent="    ", name="simple_policy"
    )
    exec(stub, namespace)
    tests = run_selfcheck("Q4", namespace, LAB)
    callee = failing_callee("Q4", tests, namespace, LAB)
    assert callee == Callee("simple_policy", "not_done")
    text = summary("Q4", tests, LAB, callee)
    assert "collect_data is not done yet" not in text
    assert text.count("simple_policy is not done yet") == 1
    assert 'Complete simple_policy (check("Q2"))' in text


def test_the_self_check_knows_the_stub_the_build_writes():
    assert SELFCHECK_STUB_MESSAGE == STUB_MESSAGE


def test_check_answers_says_which_answers_look_too_short_without_blocking(student_folder, capsys):
    # "yes" is an answer (it counts), but one that earns no marks: said, with the length the
    # question declares (its answer cell's lab.min_words), and the rest stays as it was.
    nb = partly_answered_notebook()
    declared = {a["id"]: a["min_words"] for a in nb.metadata["lab"]["answers"]}
    assert all(words >= 10 for words in declared.values()), declared
    for cell in nb.cells:
        if cell.get("metadata", {}).get("lab", {}).get("answer") == "Q5.p_random":
            cell.source = "yes"
        if cell.get("id") == "answer-Q5-uses":
            cell.source = "Planning ahead. " * 2 + "Dyna."  # 5 words
    nbformat.write(nb, student_folder / "lab3.ipynb")
    check("answers")
    out = capsys.readouterr().out
    assert "3 of 4 required answered" in out  # "yes" counts as answered
    assert "ok    Q5.believable" in out
    least = declared["Q5.p_random"]
    assert (
        f'short Q5.p_random: 1 word ("yes"): likely too short to earn its marks; this question '
        f"takes {least} words or more" in out
    )
    assert 'short Q5.uses: 5 words ("Planning ahead. Planning ahead. Dyna.")' in out
    assert "2 answers look too short to earn their marks: they count as answered" in out
    assert "TODO  Q6.best_loss: not found" in out


def test_a_notebook_that_declares_no_length_flags_no_answer(student_folder, capsys):
    # A student notebook built before lengths were declared: "yes" is simply answered.
    nb = partly_answered_notebook()
    for entry in nb.metadata["lab"]["answers"]:
        del entry["min_words"]
    for cell in nb.cells:
        if cell.get("metadata", {}).get("lab", {}).get("answer") == "Q5.p_random":
            cell.source = "yes"
    nbformat.write(nb, student_folder / "lab3.ipynb")
    check("answers")
    out = capsys.readouterr().out
    assert "ok    Q5.p_random" in out and "short" not in out
