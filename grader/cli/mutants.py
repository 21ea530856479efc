"""`python -m grader mutants [--lab NAME] [--question Q] [--json OUT]`: for a lab's author, proof
that the rubric notices mistakes. It makes mutants of the solution's graded functions (the general
operators, and the mistakes the lab declares beside each question), grades each with the
pipeline's seed and the hidden tests too, and prints one row a mutant (its question, function,
change, the points it lost, which tests caught it, the tests of its function that still passed),
the problems found, and last `mutants: N made, K caught by public tests, H only by hidden tests,
S survived, E equivalent`. Exit 0 when none survived, 1 when some did, 2 for a usage error.

The solution is the author's trusted code: its mutants run in this process's forked children,
outside the sandbox (docs/lab-authors.md)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from grader.execution.in_process import NeedsKernel
from grader.model.lab import Lab, LabError, LabNotFound, load_lab
from grader.mutants.generate import generate
from grader.mutants.report import as_dict, print_report, summary, write_json
from grader.mutants.run import define_solution, grade_mutants
from grader.pipeline import DEFAULT_SEED

PROG = "python -m grader mutants"
USAGE_ERROR = 2
INTERRUPTED = 130
DEFAULT_TIMEOUT = 15.0  # seconds for one question's probe on one mutant


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--lab",
        metavar="NAME",
        help="the lab whose solution is mutated: a lab's module, or its package's folder "
        "[the one given before the verb, else lab3]",
    )
    p.add_argument(
        "--question",
        metavar="Q",
        help="mutate only this question's functions (its id, e.g. Q2) [every question]",
    )
    p.add_argument(
        "--json", type=Path, metavar="OUT", help="also write every result to OUT as JSON"
    )
    p.add_argument(
        "-j",
        "--jobs",
        type=int,
        default=2,
        metavar="N",
        help="mutants graded at once, each in a forked process [2]",
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=DEFAULT_TIMEOUT,
        metavar="S",
        help="seconds for one question's probe on one mutant; a mutant that runs past it is "
        f"stopped and its tests time out (each call's own timeout shrinks alike) [{DEFAULT_TIMEOUT:g}]",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=DEFAULT_SEED,
        metavar="N",
        help=f"the inputs' seed [{DEFAULT_SEED}, the grader's]",
    )
    return p


def main(argv: list[str] | None = None, lab: Lab | None = None) -> int:
    try:
        args = parser().parse_args(sys.argv[1:] if argv is None else argv)
    except SystemExit as stop:  # --help (0) or a usage error (2), said by argparse
        return int(stop.code or 0)
    try:
        lab = load_lab(args.lab) if args.lab else (lab or load_lab())
        questions = lab.question_ids
    except (LabNotFound, LabError) as error:
        print(f"{PROG}: {error}", file=sys.stderr)
        return USAGE_ERROR
    if args.question is not None and args.question not in questions:
        print(
            f"{PROG}: {lab.title} has no question {args.question!r} "
            f"(its questions: {', '.join(questions)})",
            file=sys.stderr,
        )
        return USAGE_ERROR
    if args.jobs < 1 or args.timeout <= 0:
        print(f"{PROG}: --jobs must be at least 1 and --timeout above 0", file=sys.stderr)
        return USAGE_ERROR
    started = time.monotonic()
    try:
        solution = define_solution(lab, args.seed, args.timeout, args.question)
    except (NeedsKernel, OSError, ValueError) as error:
        print(f"{PROG}: the solution of {lab.title} cannot be run here: {error}", file=sys.stderr)
        return USAGE_ERROR
    made = generate(lab, solution.functions, args.question)
    print(f"{PROG}: {len(made.mutants)} mutants of {lab.title}'s solution", file=sys.stderr)
    try:
        baseline, results = grade_mutants(solution, made.mutants, args.jobs)
    except KeyboardInterrupt:  # the children are stopped with it (run_tasks)
        print(f"{PROG}: interrupted", file=sys.stderr)
        return INTERRUPTED
    seconds = time.monotonic() - started
    print_report(results, baseline, made.problems, seconds, sys.stdout)
    if args.json:
        report = as_dict(lab.name, args.seed, results, baseline, made.problems, seconds)
        try:
            write_json(args.json, report)
        except OSError as error:
            print(f"{PROG}: --json {args.json}: {error.strerror or error}", file=sys.stderr)
            return USAGE_ERROR
    return 1 if summary(results).survived else 0
