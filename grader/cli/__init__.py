"""The command line: `python -m grader [--lab LAB] VERB ...`, one module per verb, each with a plain
`main(argv)`. `--lab` (a lab's module, or its package's folder; default Lab 3, or $GRADER_LAB) picks
the lab every verb works on; it is passed on to the processes a verb starts."""

from __future__ import annotations

import argparse
import os
import sys

from grader.execution.imports import skip_slow_optional_imports
from grader.model.lab import LabNotFound, select_lab

skip_slow_optional_imports()  # before any verb imports nbformat


def exit_now(status: int) -> None:
    """End the process without Python's shutdown, which takes half a second once torch is imported
    (and more with torch._dynamo): it tears down every module's objects one by one. A grading has
    closed its kernel, removed its scratch folder and written its reports by then; only the
    standard streams may hold output."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)


def main(argv: list[str] | None = None) -> int:
    """Run one verb. As the program itself (`argv` None: `python -m grader`, `lab3-grader`), the
    grade verb ends the process when it is done; called with arguments, every verb returns."""
    program = argv is None
    argv = list(sys.argv[1:] if argv is None else argv)
    lab, argv = _lab_option(argv)
    if lab is not None:
        try:
            select_lab(lab)
        except LabNotFound as error:
            print(f"python -m grader: --lab {lab}: {error}", file=sys.stderr)
            return 2
    verbs = {"grade", "batch", "gradebook", "build", "gradescope-zip", "student-kit"}
    if not argv or argv[0] not in verbs:
        parser = argparse.ArgumentParser(prog="python -m grader")
        parser.add_argument("verb", choices=sorted(verbs))
        parser.print_usage(sys.stderr)
        print(f"python -m grader: choose one of {', '.join(sorted(verbs))}", file=sys.stderr)
        return 2
    verb, rest = argv[0], argv[1:]
    if verb == "build":
        from grader.cli import build

        return build.main(rest)
    if verb == "grade":
        from grader.cli import grade

        status = grade.main(rest)
        if program:  # the whole process: nothing is left to do but Python's own slow shutdown
            exit_now(status)
        return status
    if verb == "batch":
        from grader.cli import batch

        return batch.main(rest)
    if verb == "gradebook":
        from grader.cli import gradebook

        return gradebook.main(rest)
    if verb == "student-kit":
        from grader.cli import student_kit

        return student_kit.main(rest)
    from grader.cli import gradescope_zip

    return gradescope_zip.main(rest)


def _lab_option(argv: list[str]) -> tuple[str | None, list[str]]:
    """`--lab LAB` (or `--lab=LAB`) before the verb, and the arguments without it."""
    if argv and argv[0].startswith("--lab="):
        return argv[0].split("=", 1)[1], argv[1:]
    if len(argv) >= 2 and argv[0] == "--lab":
        return argv[1], argv[2:]
    return None, argv
