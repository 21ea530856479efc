"""`python -m grader mutants`: the general operators turn a function's source into the mutants
expected (layout kept), a lab's declared mistakes and equivalents attach to the mutants they name
(and a declaration that fits nothing is named), and the tool run on the mini lab and on Lab 3's
Q2 finds no survivor, while a rubric with a hole, a wrong declaration, a test that passes what it
is about and a mutant that hangs are each reported as such."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from corpus import grade, make_submission

from grader.cli import main
from grader.model.declarations import mutant_problems
from grader.model.lab import Declared, Mistake, Question, load_lab
from grader.model.lab import Test as LabTest
from grader.mutants import operators
from grader.mutants.generate import WHOLE_BODY, change_of, function_mutants
from grader.mutants.report import Summary, row
from grader.mutants.run import Graded
from grader.pipeline import DEFAULT_SEED
from grader.reference import load_reference

MINI = Path(__file__).resolve().parent / "labs" / "mini_lab"

SOURCE = """def f(x, n):
    # the rule
    if x > 0 and n:
        return x + 1
    else:
        return -x
"""


def changes(source: str) -> list[tuple[str, str]]:
    return [
        (m.operator, change_of(source, m.source).one_line())
        for m in operators.mutations(source)
        if m.operator != operators.BODY
    ]


# ---- the operators (no kernel, no probe) --------------------------------------------------------


def test_each_general_operator_makes_its_single_point_changes_in_source_order():
    assert changes(SOURCE) == [
        (operators.STATEMENT, "if x > 0 and n: / return x + 1 / else: / return -x -> pass"),
        (operators.BRANCHES, "else: / return -x -> return -x / else:"),
        (operators.BOOLEAN, "if x > 0 and n: -> if x > 0 or n:"),
        (operators.COMPARISON, "if x > 0 and n: -> if x >= 0 and n:"),
        (operators.COMPARISON, "if x > 0 and n: -> if x < 0 and n:"),
        (operators.CONSTANT, "if x > 0 and n: -> if x > 1 and n:"),
        (operators.CONSTANT, "if x > 0 and n: -> if x > -1 and n:"),
        (operators.STATEMENT, "return x + 1 -> pass"),
        (operators.ARITHMETIC_SWAPPED, "return x + 1 -> return x - 1"),
        (operators.CONSTANT, "return x + 1 -> return x + 2"),
        (operators.CONSTANT, "return x + 1 -> return x + 0"),
        (operators.STATEMENT, "return -x -> pass"),
        (operators.ARITHMETIC_SWAPPED, "return -x -> return x"),
    ]


def test_a_mutant_keeps_the_layout_and_the_comments_of_the_source():
    removed = next(m for m in operators.mutations(SOURCE) if m.operator == operators.STATEMENT)
    assert removed.source == "def f(x, n):\n    # the rule\n    pass\n"
    flipped = [m.source for m in operators.mutations(SOURCE) if "or n" in m.source]
    assert flipped == [SOURCE.replace("and n", "or n")]


def test_calls_lose_each_argument_and_loops_run_once():
    source = "def g(xs):\n    total = 0\n    for x in xs:\n        total += max(x, 1)\n    return total\n"
    found = changes(source)
    assert (operators.ARGUMENT, "total += max(x, 1) -> total += max(1)") in found
    assert (operators.ARGUMENT, "total += max(x, 1) -> total += max(x)") in found
    assert (operators.LOOP_ONCE, "(nothing) -> break") in found
    assert (operators.ARITHMETIC_SWAPPED, "total += max(x, 1) -> total -= max(x, 1)") in found
    once = next(m for m in operators.mutations(source) if m.operator == operators.LOOP_ONCE)
    assert "        total += max(x, 1)\n        break\n" in once.source


def test_a_line_moved_is_shown_with_where_it_went():
    source = "def h():\n    a = 1\n    b = 2\n    return a + b\n"
    moved = "def h():\n    b = 2\n    a = 1\n    return a + b\n"
    assert change_of(source, moved).one_line() in (
        "a = 1 -> moved after: b = 2",
        "b = 2 -> moved after: def h():",
    )


def test_the_body_removed_is_a_mutant_every_test_of_the_function_is_about():
    question = _question()
    made, problems = function_mutants(question, "f", SOURCE, 1)
    body = made[0]
    assert (body.operator, body.change.one_line()) == (operators.BODY, f"{WHOLE_BODY} -> pass")
    assert body.about == ("value", "sign") and problems == []


def _question(**declared) -> Question:
    return Question(
        id="Q1",
        tests=(LabTest("value", "f", 1.0), LabTest("sign", "f", 1.0)),
        make_inputs=lambda rng, reference: {},
        judges=lambda inputs: {},
        probe="q1",
        **declared,
    )


def test_declared_mistakes_come_first_under_their_names_and_equivalents_attach_to_their_mutant():
    question = _question(
        mistakes=(
            Mistake("off by one", "f", ("x + 1", "x + 2"), about=("value",)),
            Mistake("no sign", "f", lambda s: s.replace("-x", "x"), why_hidden="only hidden"),
        ),
        equivalent=(Declared("f", ("x > 0", "x >= 0"), "either at 0"),),
    )
    made, problems = function_mutants(question, "f", SOURCE, 1)
    assert [(m.operator, m.about, m.hidden_only) for m in made[:2]] == [
        ("off by one", ("value",), ""),
        ("no sign", (), "only hidden"),
    ]
    # the general operator's identical mutants are the declared ones: each mutant once
    assert sum("return x + 2" in m.source for m in made) == 1
    assert sum("return x\n" in m.source for m in made) == 1
    equivalent = [m for m in made if m.equivalent is not None]
    assert [m.change.one_line() for m in equivalent] == ["if x > 0 and n: -> if x >= 0 and n:"]
    assert problems == []


def test_a_declaration_that_fits_nothing_is_named():
    question = _question(
        mistakes=(Mistake("nothing", "f", ("not in the source", "x")),),
        equivalent=(Declared("f", ("x > 0", "x != 0"), "no such mutant"),),
    )
    made, problems = function_mutants(question, "f", SOURCE, 1)
    assert problems == [
        "Q1: the mistake 'nothing' changes nothing of f",
        "Q1: a declaration about f fits no mutant (no such mutant)",
    ]
    assert made and all(m.mistake is None for m in made)


def test_a_lab_whose_mutant_declarations_cannot_fit_does_not_load():
    question = _question(
        mistakes=(
            Mistake("elsewhere", "g", ("x", "y")),
            Mistake("odd", "f", ("x",)),
            Mistake("misnamed", "f", ("x", "y"), about=("value", "no such test")),
        ),
        equivalent=(Declared("f", ("x", "y"), " "),),
        hidden_only=(Declared("g", ("x", "y"), "why"),),
    )
    assert mutant_problems(question) == [
        "the mistake 'elsewhere' is of g, which no test exercises",
        "the mistake 'odd': its rewrite is no (text, replacement) pair",
        "the mistake 'misnamed' is about 'no such test', no test of f",
        "an equivalent mutant of f without its reason",
        "a hidden-only mutant of g, which no test exercises",
    ]
    assert mutant_problems(_question(mistakes=(Mistake("ok", "f", str.upper, ("sign",)),))) == []


def test_lab3_s_declarations_spell_no_line_of_the_solution():
    # The question modules ship in the student kit (the self-check imports them): a declared
    # mistake or mutant names a short fragment, never a line of the solution's functions.
    lab = load_lab()
    functions = load_reference(lab).functions.values()
    lines = {line.strip() for f in functions for line in f.splitlines()[1:]}
    lines = {line for line in lines if len(line) >= 12 and not line.startswith("#")}
    texts = [
        t
        for q in lab.questions
        for m in q.mistakes
        if isinstance(m.rewrite, tuple)
        for t in m.rewrite
    ]
    texts += [
        t
        for q in lab.questions
        for d in (*q.equivalent, *q.hidden_only)
        if isinstance(d.change, tuple)
        for t in d.change
    ]
    assert len(texts) > 10
    assert [t for t in texts if any(line in t for line in lines)] == []


def test_a_row_says_what_caught_the_mutant_and_what_still_passed():
    question = _question()
    made, _ = function_mutants(question, "f", SOURCE, 1)
    mutant = next(m for m in made if m.operator == operators.ARITHMETIC_SWAPPED)
    graded = Graded(mutant, 1.0, ("value",), (), ("sign",), 0.1)
    assert row(graded) == (
        f"#{mutant.number} Q1 f [arithmetic swapped] return x + 1 -> return x - 1 | -1 | "
        "caught by public tests (value) | still passed: sign"
    )
    assert Summary(5, 2, 1, 1, 1).line() == (
        "mutants: 5 made, 2 caught by public tests, 1 only by hidden tests, 1 survived, "
        "1 equivalent"
    )


def test_usage_errors_exit_2(capsys):
    assert main(["mutants", "--question", "Q9"]) == 2
    assert "has no question 'Q9'" in capsys.readouterr().err
    assert main(["mutants", "--jobs", "0"]) == 2


# ---- the tool on the labs (probes run in forked processes) --------------------------------------


def mutants(*args: str, lab: Path | None = None) -> subprocess.CompletedProcess:
    """`python -m grader [--lab LAB] mutants ARGS` as an author runs it."""
    environ = {k: v for k, v in os.environ.items() if k != "GRADER_LAB"}
    lab_args = ["--lab", str(lab)] if lab else []
    return subprocess.run(
        [sys.executable, "-m", "grader", *lab_args, "mutants", *args],
        capture_output=True,
        text=True,
        timeout=300,
        env=environ,
    )


def report(done: subprocess.CompletedProcess, path: Path) -> dict:
    assert path.is_file(), done.stderr
    return json.loads(path.read_text())


@pytest.mark.kernel
def test_no_mutant_of_the_mini_lab_survives(tmp_path):
    done = mutants("--json", str(tmp_path / "m.json"), lab=MINI)
    found = report(done, tmp_path / "m.json")
    assert done.returncode == 0, done.stdout + done.stderr
    assert found["summary"]["survived"] == 0 and found["problems"] == []
    last = done.stdout.strip().splitlines()[-1]
    s = found["summary"]
    assert last == (
        f"mutants: {s['made']} made, {s['public']} caught by public tests, {s['hidden']} only by "
        f"hidden tests, 0 survived, {s['equivalent']} equivalent"
    )
    names = {m["operator"] for m in found["mutants"]}
    assert {"the sample's deviation (ddof=1)", "windows padded (mode='same')"} <= names
    assert s["equivalent"] == 2 and s["made"] >= 20


@pytest.fixture(scope="module")
def lab3_q2(tmp_path_factory) -> tuple[subprocess.CompletedProcess, dict]:
    """The tool on Lab 3's Q2, run once for the tests below."""
    out = tmp_path_factory.mktemp("q2") / "q2.json"
    done = mutants("--question", "Q2", "--json", str(out))
    return done, report(done, out)


@pytest.mark.kernel
def test_no_mutant_of_lab3_q2_survives_and_the_issue_s_cases_are_caught(lab3_q2):
    done, found = lab3_q2
    assert done.returncode == 0, done.stdout + done.stderr
    assert found["summary"]["survived"] == 0 and found["problems"] == []
    assert set(found["questions"]) == {"Q2"}
    by_change = {m["change"]: m for m in found["mutants"]}
    swapped = by_change["if random.random() < p_random: -> if random.random() > p_random:"]
    assert "uniformly random when p_random = 1" in swapped["caught_by_public"]
    equivalent = by_change["return 1 if theta > 0 else 0 -> return 1 if theta >= 0 else 0"]
    assert equivalent["verdict"] == "equivalent" and equivalent["lost"] == 0
    assert found["seed"] == DEFAULT_SEED


@pytest.mark.kernel
def test_a_mutant_loses_what_the_grader_takes_from_that_notebook_in_a_kernel(lab3_q2, tmp_path):
    _, found = lab3_q2
    swapped = next(m for m in found["mutants"] if m["operator"].startswith("branches swapped:"))
    path = make_submission(tmp_path, "swapped.ipynb", {"simple_policy": swapped["source"]})
    in_kernel = grade(path).question("Q2")
    failed = {t.name for t in in_kernel.tests if t.score < t.max_score}
    assert failed == {*swapped["caught_by_public"], *swapped["caught_by_hidden"]}
    assert in_kernel.max_score - in_kernel.score == pytest.approx(swapped["lost"])


def _mini_copy(tmp_path: Path) -> Path:
    copy = tmp_path / "mini_lab"
    shutil.copytree(MINI, copy, ignore=shutil.ignore_patterns("__pycache__"))
    return copy


@pytest.mark.kernel
def test_a_hole_in_the_rubric_is_a_survivor_and_exits_1(tmp_path):
    lab = _mini_copy(tmp_path)
    q1 = lab / "questions" / "q1.py"
    q1.write_text(q1.read_text().replace("    equivalent=EQUIVALENT,\n", ""))
    done = mutants("--question", "Q1", lab=lab)
    assert done.returncode == 1, done.stdout + done.stderr
    survivors = [line for line in done.stdout.splitlines() if "| SURVIVED" in line]
    assert (
        len(survivors) == 2
        and "x = np.asarray(x, dtype=float) -> x = np.asarray(x)" in (survivors[1])
    )
    assert ", 2 survived, 0 equivalent" in done.stdout.splitlines()[-1]


HANGS = (
    "import signal\n    signal.signal(signal.SIGALRM, signal.SIG_IGN)\n"
    "    while True:\n        pass\n    x = np.asarray"
)


@pytest.mark.kernel
def test_wrong_declarations_a_test_passing_what_it_is_about_and_a_hang_are_reported(tmp_path):
    lab = _mini_copy(tmp_path)
    q1 = lab / "questions" / "q1.py"
    text = q1.read_text()
    more = (
        "\nMISTAKES += (\n"
        '    Mistake("shape only", "standardise", ("x.std()", "x.std() * 2"), (SHAPE,)),\n'
        '    Mistake("a no-op", "standardise", ("not there", "x")),\n'
        f'    Mistake("hangs", "standardise", ("x = np.asarray", {HANGS!r})),\n'
        ")\n"
        "EQUIVALENT += (\n"
        '    Declared("standardise", ("/ x.std()", "* x.std()"), "wrongly declared"),\n'
        ")\n\n\nQUESTION = Question("
    )
    q1.write_text(text.replace("\n\nQUESTION = Question(", more, 1))
    done = mutants(
        "--question", "Q1", "--timeout", "1", "--json", str(tmp_path / "m.json"), lab=lab
    )
    found = report(done, tmp_path / "m.json")
    assert done.returncode == 0, done.stdout + done.stderr  # nothing survived
    problems = found["problems"]
    assert "Q1: the mistake 'a no-op' changes nothing of standardise" in problems
    assert any(
        "returns an array of x's shape\" passed it, though it is about it" in p for p in problems
    )
    assert any(
        "declared equivalent (wrongly declared) but it lost 1.5 points" in p for p in problems
    )
    hang = next(m for m in found["mutants"] if m["operator"] == "hangs")
    assert hang["timed_out"] and hang["verdict"] == "public" and hang["lost"] == 2
    assert all(line in done.stdout for line in (f"problem: {p}" for p in problems))
