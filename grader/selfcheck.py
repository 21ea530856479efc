"""`check("Q2")` in the student's own notebook: the grader's public checks, run in the student's
kernel on the grader's kind of inputs, printing what passed and a hint for what failed.

It shares everything with the grader: the same inputs (`checks.make_inputs`), the same probe
(`kernel_side.run`, here in-process), the same plain-data round trip and the same
verdicts (`checks.check`). It needs neither the solution nor the hidden tests, so it runs from the
student kit (`python -m grader student-kit`), which has neither: the hidden tests are not asked
for, and the student's functions call their own helpers (the grader lends correct ones).

Two more checks need no function: `check("answers")` lists the written questions still unanswered
in the notebook as last saved (found as the grader finds them, from the questions the student
notebook lists in its metadata: no solution needed), and `check("env")` prints the versions the
notebook runs with, in the line the grader's report ends with. Their modules are imported when
called, so a `check("Q2")` loads no notebook reader.
"""

from __future__ import annotations

import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from grader import kernel_side
from grader.checks import grading
from grader.kernel_side import artefact_io
from grader.model.lab import Lab, lab_of_environment
from grader.model.results import TestResult
from grader.model.runs import ProbeRun

SELF_CHECK_SEED = 7  # not the grader's seed: the self-check is a rehearsal, not the grading
# What check("answers") and check("env") import when called (the student kit ships them too).
EXTRA_MODULES = (
    "grader.answers.declared",
    "grader.answers.extract",
    "grader.reports.environment",
    "grader.reports.render",
)
SAVE_HINT = "save the notebook first, Ctrl-S (Cmd-S on a Mac): edits not yet saved are not seen"


def run_selfcheck(question: str, namespace: dict[str, Any], lab: Lab) -> tuple[TestResult, ...]:
    """Probe the functions defined in `namespace` and judge them with the public tests: the
    grading API's three steps (`checks.grading`), here in the student's own kernel, with no
    reference to lend and no hidden test."""
    declared = lab.question(question)
    inputs = grading.prepare(lab, SELF_CHECK_SEED, None, with_hidden=False, only=question)
    (request,) = grading.requests(lab, inputs)
    kernel_side.mount_probes(lab.probes_path)
    with tempfile.TemporaryDirectory(prefix=f"{lab.name}-selfcheck-") as folder:
        stem = Path(folder) / question.lower()
        inputs_path, outputs_path = artefact_io.probe_files(stem)
        artefact_io.save(inputs_path, request.inputs)
        try:
            kernel_side.run(namespace, declared.probe, str(stem))
            run = ProbeRun(question, "ok", artefact_io.load(outputs_path))
        except Exception as error:  # noqa: BLE001 - reported like the grader reports it
            run = ProbeRun(question, "error", {}, f"{type(error).__name__}: {error}")
    # The cells this kernel ran (IPython's input history), as the grader reads the submission's.
    cells = [str(source) for source in namespace.get("In", [])[1:]]
    return grading.judge(declared, inputs[question], run, cells, with_hidden=False).tests


NOT_DEFINED = " is not defined: keep the function's name and define it at the top level"
NOT_DONE = " is not implemented yet (it raises NotImplementedError)"
STUB_MESSAGE = "[Action required] {name}"  # what a stub raises (authoring.build.STUB_MESSAGE)


@dataclass(frozen=True)
class Callee:
    """The student's helper that a question's function calls (the one the grader `lends`), when
    it is why the caller fails here: `missing` (not defined in this kernel), `not_done` (still
    its stub) or `failing` (it fails its own public check)."""

    name: str
    why: Literal["missing", "not_done", "failing"]


def _missing_name(feedback: str, name: str) -> bool:
    return f"NameError: name '{name}' is not defined" in feedback


def summary(
    question: str,
    tests: tuple[TestResult, ...],
    lab: Lab,
    callee_failing: Callee | str | None = None,
    defined_in: dict[str, str] | None = None,
) -> str:
    """What check(question) prints. `callee_failing` is the student's own helper that the
    question's function calls (the one it `lends`) when that helper is why it fails
    (`failing_callee`; a bare name means it fails its own check): where the function itself ran,
    each of its failing lines then says first that the helper is the likely cause. A helper not
    defined in this kernel, or not written yet, is said once instead, as is a function of the
    question that is not written yet (it still raises NotImplementedError) or not defined in this
    kernel; `defined_in` names the cell that defines each function ("the cell under "Question
    2", cell 11")."""
    if isinstance(callee_failing, str):
        callee_failing = Callee(callee_failing, "failing")
    callee = callee_failing
    public = [t for t in tests if not t.hidden]
    passed = sum(t.status == "passed" for t in public)
    hidden = len(tests) - len(public)
    lent = next(iter(lab.question(question).lends), None)
    caller = lent.caller if lent else None
    function = {t.name: function_of(lab, question, t.name) for t in public}
    unwritten = {  # function -> why it did not run at all: said once
        function[t.name]: t.feedback
        for t in public
        if t.status != "passed" and t.feedback.endswith((NOT_DEFINED, NOT_DONE))
    }
    # The caller's failures that are only its helper's absence: said once, under the list.
    helper_missing = {
        t.name
        for t in public
        if callee is not None
        and callee.why == "missing"
        and function[t.name] == caller
        and t.status != "passed"
        and _missing_name(t.feedback, callee.name)
    }
    lines = [f"{question} self-check: {passed} of {len(public)} tests passed"]
    if hidden:
        lines[0] += f" ({hidden} more, hidden, run when you are graded)"
    for test in public:
        lines.append(f"  {'ok  ' if test.status == 'passed' else 'FAIL'} {test.name}")
        if test.status == "passed" or function[test.name] in unwritten:
            continue
        if test.name in helper_missing:
            continue
        if callee and callee.why == "failing" and caller and function[test.name] == caller:
            home = question_of(lab, callee.name)
            where = "above" if home == question else f'check("{home}")'
            lines.append(
                f"         likely cause: your {callee.name}, which fails its own check ({where}); "
                f"mend it first. What {caller} gave:"
            )
        lines.extend(f"         {line}" for line in test.feedback.splitlines())
    helper_said = False
    if helper_missing and callee is not None:
        cell = (defined_in or {}).get(callee.name)
        lines.append(
            f"  {callee.name} is not defined yet: run its cell first"
            + (f": {cell}" if cell else "")
            + f". Then run this check again ({caller} calls {callee.name})."
        )
        helper_said = True
    for name, why in unwritten.items():
        if why.endswith(NOT_DONE) and callee and callee.why == "not_done" and name == caller:
            home = question_of(lab, callee.name)
            lines.append(
                f"  {callee.name} is not done yet: it still raises NotImplementedError, and "
                f'{caller} calls it. Complete {callee.name} (check("{home}")), run its cell, '
                "then this check again."
            )
            helper_said = True
        elif why.endswith(NOT_DONE):
            lines.append(
                f"  {name} is not done yet: it still raises NotImplementedError. Replace the "
                "stub's raise with your code, run its cell, then this check again."
            )
        else:
            cell = (defined_in or {}).get(name, "the cell that defines it")
            lines.append(
                f"  {name} is not defined in this kernel: run {cell} first (after a restart, "
                f"run the cells above it too). If you did, keep the name {name} and define it "
                "at the top level of a cell."
            )
    # A function that calls another of the student's: here it calls theirs, the grader lends its own.
    if (
        passed < len(public)
        and lent is not None
        and lent.caller not in unwritten
        and not helper_said
    ):
        caller, callee_name = lent.caller, lent.callee
        lines.append(
            f"  (here {caller} calls your own {callee_name}: if {callee_name}'s own check fails, "
            f"mend it first. When you are graded {caller} gets a correct {callee_name}, so a "
            f"mistake in {callee_name} costs its own points only.)"
        )
    return "\n".join(lines)


def defining_cells(functions: tuple[str, ...], path: Path) -> dict[str, str]:
    """Where the notebook saved at `path` defines each function: "the cell under "Question 2: a
    hand-made policy" (cell 11)"; {} when it cannot be read."""
    import ast

    import nbformat

    try:
        nb = nbformat.read(path, as_version=4)
    except Exception:  # noqa: BLE001 - no notebook to read (Colab, unsaved): say it generally
        return {}
    found, heading = {}, ""
    for number, cell in enumerate(nb.cells, start=1):
        if cell.cell_type == "markdown":
            titles = [
                ln.lstrip("#").strip() for ln in cell.source.splitlines() if ln.startswith("#")
            ]
            heading = titles[-1] if titles else heading
            continue
        try:
            tree = ast.parse(cell.source)
        except SyntaxError:
            continue
        for node in tree.body:
            if isinstance(node, ast.FunctionDef) and node.name in functions:
                under = (
                    f'the cell under "{heading}" (cell {number})' if heading else f"cell {number}"
                )
                found.setdefault(node.name, under)
    return found


def function_of(lab: Lab, question: str, test_name: str) -> str | None:
    """The graded function that a test of `question` exercises (from its declaration)."""
    test = lab.question(question).test_named(test_name)
    return test.function if test else None


def question_of(lab: Lab, function: str) -> str | None:
    """The question whose tests exercise `function` (from the declarations)."""
    home = lab.question_of(function)
    return home.id if home else None


def is_stub(function: object, name: str) -> bool:
    """Whether `function` is still the student notebook's stub of `name` (it raises
    NotImplementedError with the stub's message)."""
    code = getattr(function, "__code__", None)
    return code is not None and STUB_MESSAGE.format(name=name) in code.co_consts


def failing_callee(
    question: str, tests: tuple[TestResult, ...], namespace: dict[str, Any], lab: Lab
) -> Callee | None:
    """The student's helper that `question`'s function calls, if the caller fails a public test
    and the helper is why: it is not defined in this kernel, is still its stub, or fails its own
    public check (its own question's, run here too if need be)."""
    lent = next(iter(lab.question(question).lends), None)
    if lent is None:
        return None
    caller, callee = lent.caller, lent.callee
    if all(
        t.status == "passed"
        for t in tests
        if not t.hidden and function_of(lab, question, t.name) == caller
    ):
        return None
    if not callable(namespace.get(callee)):
        return Callee(callee, "missing")
    if is_stub(namespace[callee], callee) and not is_stub(namespace.get(caller), caller):
        return Callee(callee, "not_done")
    home = question_of(lab, callee)
    if home is None:
        return None
    own = tests if home == question else run_selfcheck(home, namespace, lab)
    failing = any(
        t.status != "passed"
        for t in own
        if not t.hidden and function_of(lab, home, t.name) == callee
    )
    return Callee(callee, "failing") if failing else None


def notebook_path(lab: Lab, environ: dict[str, str] | None = None) -> Path:
    """The student's notebook file: Jupyter Server gives its path in JPY_SESSION_NAME (absolute,
    or relative to where the server started); else the lab's notebook name in the current folder."""
    environ = dict(os.environ) if environ is None else environ
    session = environ.get("JPY_SESSION_NAME", "").strip()
    if session and session.endswith(".ipynb"):
        path = Path(session).expanduser()
        for candidate in (path, Path.cwd() / path, Path.cwd() / path.name):
            if candidate.is_file():
                return candidate
    return Path.cwd() / lab.notebook_name


def answers_summary(path: Path, lab: Lab) -> str:
    """Which written questions of the notebook saved at `path` are still unanswered or not found."""
    import nbformat

    from grader.answers.declared import specs_from_index, word_count
    from grader.answers.extract import extract_answers

    try:
        nb = nbformat.read(path, as_version=4)
    except FileNotFoundError:
        return (
            f'answers: no notebook at {path}. Run check("answers") in the lab\'s notebook, '
            f"saved as {lab.notebook_name} beside the grader/ folder. (In Colab the notebook is "
            "not a file the kernel can read: check your answers by eye.)"
        )
    except Exception as error:  # noqa: BLE001 - any unreadable file is the student's to mend
        reason = (str(error).strip().splitlines() or [type(error).__name__])[0]
        return f"answers: could not read {path} as a notebook ({reason}); {SAVE_HINT}, then retry."
    specs, own_cells = specs_from_index(nb.metadata)
    if not specs:
        return (
            f"answers: {path.name} lists no written questions (its metadata has lost them): "
            f"start from the course's {lab.notebook_name}, or ask a TA."
        )
    answers = extract_answers(nb, specs, own_cells)
    optional = {spec.id for spec in specs if spec.optional}
    required = [a for a in answers if a.id not in optional]
    extra = [a for a in answers if a.id in optional]
    head = (
        f"Written answers in {path.name} as last saved: "
        f"{sum(a.status == 'answered' for a in required)} of {len(required)} required answered"
    )
    if extra:
        head += f"; optional: {sum(a.status == 'answered' for a in extra)} of {len(extra)}"
    lines = [head]
    least = {spec.id: spec.min_words for spec in specs}
    short = 0
    for answer in answers:
        is_optional = answer.id in optional
        mark, label = ("-   " if is_optional else "TODO"), answer.id
        if is_optional:
            label += " (optional, not graded)"
        words = word_count(answer.text)
        if answer.status == "answered" and words < least.get(answer.id, 0):
            short += 1
            lines.append(
                f"  short {label}: {words} word{'s' if words != 1 else ''} "
                f"({_preview(answer.text)}): likely too short to earn its marks; this question "
                f"takes {least[answer.id]} words or more (say what you saw, and why)"
            )
        elif answer.status == "answered":
            lines.append(f"  ok    {label}")
        elif answer.status == "unanswered":
            lines.append(f"  {mark}  {label}: unanswered: still the placeholder")
        else:
            lines.append(
                f"  {mark}  {label}: not found: the answer cell was deleted or moved; "
                "write your answer in the cell right after its question"
            )
    if all(a.status == "answered" for a in required):
        lines.append("  Every required question has an answer.")
    if short:
        lines.append(
            f"  {short} answer{' looks' if short == 1 else 's look'} too short to earn "
            f"{'its' if short == 1 else 'their'} marks: "
            f"{'it counts' if short == 1 else 'they count'} as answered, but a TA marks what "
            f"{'it says' if short == 1 else 'they say'}."
        )
    lines.append(f"  ({SAVE_HINT}.)")
    return "\n".join(lines)


def _preview(text: str, width: int = 40) -> str:
    """An answer's start, on one line and quoted: '"yes"', '"It drifts after a whi..."'."""
    flat = " ".join(text.split())
    return '"' + (flat if len(flat) <= width else flat[: width - 3] + "...") + '"'


def environment_line(lab: Lab) -> str:
    """The versions this kernel runs with, in the form of the line the grader's report ends with
    (its `environment`): two of them settle a "passes here, fails in the grader" question."""
    from grader import __version__
    from grader.reports.environment import fingerprint
    from grader.reports.render import environment_text

    env = fingerprint(lab.packages, grader=__version__)
    return (
        f"This is your own kernel, running {environment_text(env)}. (The course grades your "
        "notebook in a sandbox of its own; its report ends with the same line for its versions.)"
    )


def check(question: str) -> None:
    """Check one question of the lab of the notebook that calls it (its `GRADER_LAB`, Lab 3 by
    default), and print the result; "answers" lists the written questions still to answer, "env"
    prints the environment."""
    if os.environ.get("LAB_GRADING") == "1":
        return  # the grader is running this notebook: it checks everything itself
    lab = lab_of_environment(os.environ)  # the notebook's own kernel: a process of its own
    if question in ("answers", "env"):
        try:
            if question == "answers":
                print(answers_summary(notebook_path(lab), lab))
            else:
                print(environment_line(lab))
        except Exception as error:  # noqa: BLE001 - a fault of the self-check's own
            print(
                f"check({question!r}) could not run ({type(error).__name__}: {error}); tell a TA."
            )
        return
    ids = lab.question_ids
    if question not in ids:
        print(f'check: choose one of {", ".join(ids)}, "answers" or "env"')
        return
    try:
        namespace = vars(sys.modules["__main__"])
        tests = run_selfcheck(question, namespace, lab)
        callee = failing_callee(question, tests, namespace, lab)
        missing = [t for t in tests if t.feedback.endswith(NOT_DEFINED)]
        functions = lab.question(question).functions
        if callee is not None and callee.why == "missing":
            functions, missing = (*functions, callee.name), True
        cells = defining_cells(functions, notebook_path(lab)) if missing else {}
    except Exception as error:  # noqa: BLE001 - a fault of the self-check's own, not the student's
        print(f"{question} self-check could not run ({type(error).__name__}: {error}); tell a TA.")
        return
    print(summary(question, tests, lab, callee, defined_in=cells))
