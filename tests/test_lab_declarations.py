"""A lab whose declarations do not fit together does not load, and says what is wrong: copies of
the mini lab, each with one mistake of the kind a maintainer makes, loaded as the command line
loads a lab (no kernel: the judges' source is read), and their judges asked on fresh inputs as a
grading's first step asks them (`Lab.judged_questions`)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from grader.checks.common import JudgingError, run_judges
from grader.model import lab as lab_module
from grader.model.lab import LabError, load_lab
from grader.model.runs import ProbeRun

MINI = Path(__file__).resolve().parent / "labs" / "mini_lab"


@pytest.fixture
def mini_copy(tmp_path):
    """A copy of the mini lab, importable as `mini_lab` for this test only: the modules the real
    one left imported are set aside, and put back after."""
    folder = tmp_path / "mini_lab"
    shutil.copytree(MINI, folder, ignore=shutil.ignore_patterns("__pycache__"))
    saved_path = list(sys.path)
    saved = {n: m for n, m in sys.modules.items() if n == "mini_lab" or n.startswith("mini_lab.")}
    for name in saved:
        del sys.modules[name]
    lab_module._load.cache_clear()
    yield folder
    for name in [n for n in sys.modules if n == "mini_lab" or n.startswith("mini_lab.")]:
        del sys.modules[name]
    sys.modules.update(saved)
    sys.path[:] = saved_path
    lab_module._load.cache_clear()


def edit(path: Path, old: str, new: str) -> None:
    text = path.read_text(encoding="utf-8")
    assert old in text, f"{old!r} is not in {path}"
    path.write_text(text.replace(old, new), encoding="utf-8")


def load_error(folder: Path) -> str:
    lab = load_lab(str(folder))
    with pytest.raises(LabError) as raised:
        lab.questions  # noqa: B018 - loading them is the check
        lab.judged_questions  # noqa: B018 - and asking their judges, as a grading does first
    return str(raised.value)


@pytest.mark.kernel  # (a process that imports torch: seconds, not what make check runs)
def test_reading_the_declarations_imports_none_of_the_judges_libraries():
    """The verbs that only read a lab's declarations (gradebook, similarity, merge, a batch's own
    process) do not import torch, two seconds and more of every such command: Lab 3's judges
    import it when they first make inputs or judge."""
    script = (
        "import sys\n"
        "from grader.model.lab import load_lab\n"
        "lab = load_lab()\n"
        "print(len(lab.questions), 'torch' in sys.modules)\n"
        "lab.judged_questions\n"
        "print('torch' in sys.modules)\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["4", "False", "True"]


def test_the_mini_lab_as_it_is_loads(mini_copy):
    lab = load_lab(str(mini_copy))
    assert lab.question_ids == ("Q1", "Q2")


def test_a_verdict_for_a_mistyped_test_name_is_named(mini_copy):
    edit(
        mini_copy / "questions" / "q1.py",
        "Verdict.passed(VALUES)]",
        'Verdict.passed("equals (x - mean) / sd")]',
    )
    error = load_error(mini_copy)
    assert "Q1: a verdict for 'equals (x - mean) / sd', which no test declares" in error


def test_a_declared_test_no_judge_names_is_named(mini_copy):
    path = mini_copy / "questions" / "q1.py"
    edit(path, "NUM_CASES = 5\n", 'NUM_CASES = 5\nFINITE = "returns finite numbers"\n')
    edit(
        path,
        'Test(VALUES, "standardise", 1.5)',
        'Test(VALUES, "standardise", 1.5), Test(FINITE, "standardise", 1)',
    )
    assert "Q1: no judge gives a verdict for test 'returns finite numbers'" in load_error(mini_copy)


def test_a_hidden_verdict_for_an_undeclared_test_is_named(mini_copy):
    edit(mini_copy / "hidden.py", "verdict(LONGEST,", 'verdict("a window as long as x",')
    error = load_error(mini_copy)
    assert "Q2: a verdict for 'a window as long as x', which no test declares" in error
    assert "Q2: no judge gives a verdict for test 'a window as long as x gives one value'" in error


def test_a_graded_function_without_a_judge_is_named(mini_copy):
    edit(
        mini_copy / "questions" / "q1.py",
        'return {"standardise": lambda',
        'return {"standardize": lambda',
    )
    error = load_error(mini_copy)
    assert 'Q1: no judge for standardise, which tests "returns an array of x\'s shape"' in error
    assert "Q1: a judge for standardize, which no test declares" in error


def test_structural_mistakes_are_all_named_at_once(mini_copy):
    path = mini_copy / "questions" / "q2.py"
    edit(path, 'Test(WINDOWS, "moving_average", 1.5)', 'Test(WINDOWS, "moving_average", 0)')
    edit(path, 'probe="q2"', 'probe="q_two"')
    edit(path, 'hidden_checks="mini_lab.hidden",', "")
    error = load_error(mini_copy)
    assert error.startswith("the lab mini does not load: ")
    assert "Q2: test 'averages every window of k' is worth 0 points" in error
    assert "Q2: no probe q_two.py in" in error
    assert "Q2: hidden tests (a window as long as x gives one value) but no hidden module" in error


def test_two_questions_with_one_id_are_named(mini_copy):
    edit(mini_copy / "questions" / "q2.py", 'id="Q2"', 'id="Q1"')
    assert "two questions are Q1" in load_error(mini_copy)


def test_judges_that_cannot_be_made_are_named(mini_copy):
    edit(mini_copy / "questions" / "q1.py", "lengths = rng", "lengths = undefined_name or rng")
    error = load_error(mini_copy)
    assert "Q1: its judges could not be made: NameError: name 'undefined_name'" in error


def test_a_name_computed_at_run_time_is_caught_when_judged(mini_copy):
    """What the source cannot show (a name put together at run time) stops the judging with the
    names, never silently scoring "this test did not run"."""
    edit(
        mini_copy / "questions" / "q1.py",
        "return [*verdicts, Verdict.passed(VALUES)]",
        "return [*verdicts, Verdict.passed(VALUES.upper().lower() + ' ')]",
    )
    lab = load_lab(str(mini_copy))
    q1 = lab.questions[0]
    import numpy as np

    inputs = q1.make_inputs(np.random.default_rng(1), None)
    cases = inputs["cases"]
    outputs = {
        "errors": {},
        "returned": [((np.array(c) - np.mean(c)) / np.std(c)).tolist() for c in cases],
    }
    with pytest.raises(JudgingError, match=r"Q1's judges gave verdicts for undeclared tests"):
        run_judges(q1, ProbeRun("Q1", "ok", outputs), [q1.judges(inputs)])


@pytest.mark.kernel
def test_the_command_line_says_it_without_a_traceback(mini_copy):
    edit(mini_copy / "questions" / "q1.py", "Verdict.passed(SHAPE)", 'Verdict.passed("shape")')
    done = subprocess.run(
        [sys.executable, "-m", "grader", "--lab", str(mini_copy), "build", "--check"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2
    assert "python -m grader: the lab mini does not load: Q1: a verdict for 'shape'" in done.stderr
    assert "Traceback" not in done.stderr


@pytest.mark.kernel
def test_grading_with_a_lab_that_does_not_load_says_it(mini_copy):
    """The grade verb loads the questions while the kernel starts; their LabError still ends it
    with the names (exit 2), not with a report blaming the submission."""
    edit(mini_copy / "questions" / "q1.py", "Verdict.passed(SHAPE)", 'Verdict.passed("shape")')
    done = subprocess.run(
        [sys.executable, "-m", "grader", "--lab", str(mini_copy), "grade"]
        + [str(mini_copy / "mini_solution.ipynb"), "--isolation", "none"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 2, done.stdout + done.stderr
    assert "the lab mini does not load: Q1: a verdict for 'shape'" in done.stderr
    assert "Traceback" not in done.stderr
