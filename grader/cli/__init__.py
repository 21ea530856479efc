"""The command line: `python -m grader [--lab LAB] VERB ...`, one module per verb, each with a plain
`main(argv, lab)`. The lab is resolved once, here (`--lab`: a lab's module, or its package's
folder; Lab 3 without it), and handed to the verb as a value; a verb that starts processes hands
it on by name."""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from grader.execution.imports import skip_slow_optional_imports
from grader.model.lab import DEFAULT_LAB, LabError, LabNotFound, load_lab

skip_slow_optional_imports()  # before any verb imports nbformat

# verb -> (its module in grader.cli, what it does in one line)
VERBS = {
    "grade": ("grade", "grade one notebook in a sandbox: a score table, and the reports asked for"),
    "batch": ("batch", "grade a class: a report each, gradebook.csv, the written answers' pages"),
    "gradebook": ("gradebook", "rewrite a graded folder's gradebook.csv, the TA's scores merged"),
    "merge": ("merge", "join the shards of `batch --shard K/N` into one batch's outputs"),
    "similarity": (
        "similarity",
        "compare a graded class's functions pair by pair: similarity.html, similarity.csv",
    ),
    "open": ("open", "serve a graded folder's pages on http://127.0.0.1 for a browser here"),
    "build": (
        "build",
        "write the student notebook from the solution notebook (--check: up to date?)",
    ),
    "mutants": (
        "mutants",
        "for a lab's author: mutate the solution, grade each mutant, list survivors",
    ),
    "gradescope-zip": ("gradescope_zip", "write a Gradescope autograder zip"),
    "student-kit": (
        "student_kit",
        "write the students' zip: the notebook, a README, the self-check",
    ),
}
USAGE_ERROR = 2
# Verbs that load the lab's questions in the background, while a kernel starts (a LabError then
# comes from the verb itself); the others load and check them first.
LAZY_QUESTIONS = frozenset({"grade"})


def exit_now(status: int) -> None:
    """End the process without Python's shutdown, which takes half a second once torch is imported
    (and more with torch._dynamo): it tears down every module's objects one by one. A grading has
    closed its kernel, removed its scratch folder and written its reports by then; only the
    standard streams may hold output."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)


def parser() -> argparse.ArgumentParser:
    verbs = "\n".join(f"  {verb:15s} {summary}" for verb, (_, summary) in VERBS.items())
    p = argparse.ArgumentParser(
        prog="python -m grader",
        description="A lab kit's grader and authoring tools: grade notebooks, build the lab.",
        epilog=f"verbs:\n{verbs}\n\n`python -m grader VERB --help` gives a verb's own options.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--lab",
        metavar="LAB",
        help=f"the lab every verb works on: a lab's module, or its package's folder [{DEFAULT_LAB}]",
    )
    p.add_argument("verb", choices=list(VERBS), metavar="VERB", help="what to do (below)")
    p.add_argument("args", nargs=argparse.REMAINDER, help="the verb's own arguments")
    return p


def main(argv: list[str] | None = None) -> int:
    """Run one verb. As the program itself (`argv` None: `python -m grader`, `lab3-grader`), the
    grade verb ends the process when it is done; called with arguments, every verb returns."""
    program = argv is None
    try:
        args = parser().parse_args(sys.argv[1:] if argv is None else argv)
    except SystemExit as stop:  # --help (0), or a usage error (2): argparse has said which
        return int(stop.code or 0)
    try:
        lab = load_lab(args.lab)
    except LabNotFound as error:
        print(f"python -m grader: --lab {args.lab}: {error}", file=sys.stderr)
        return USAGE_ERROR
    module = importlib.import_module(f"grader.cli.{VERBS[args.verb][0]}")
    try:
        if args.verb not in LAZY_QUESTIONS:
            lab.questions  # noqa: B018 - loads and checks them: a lab that does not fit stops here
        status = module.main(args.args, lab)
    except LabError as error:  # its questions, loaded when first needed, do not fit together
        print(f"python -m grader: {error}", file=sys.stderr)
        return USAGE_ERROR
    if program and args.verb == "grade":  # the whole process: only Python's slow shutdown is left
        exit_now(status)
    return status
