"""The command line: `python -m grader VERB ...`, one module per verb, each with a plain `main(argv)`."""

from __future__ import annotations

import argparse
import sys

from grader.execution.imports import skip_slow_optional_imports

skip_slow_optional_imports()  # before any verb imports nbformat


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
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

        return grade.main(rest)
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
