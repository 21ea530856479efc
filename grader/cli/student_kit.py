"""`python -m grader student-kit OUT.zip`: what to hand students, the student notebook and the
self-check, without the solution or the hidden tests."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from grader.authoring.build import MarkerError
from grader.authoring.student_kit import StudentKitError, write_student_kit
from grader.model.lab import Lab, load_lab

PROG = "python -m grader student-kit"


def main(argv: list[str] | None = None, lab: Lab | None = None) -> int:
    lab = lab or load_lab()
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__)
    parser.add_argument("out", type=Path, metavar="OUT.zip", help="where to write the zip")
    parser.add_argument(
        "--solution",
        type=Path,
        metavar="PATH",
        help="the solution notebook the kit's notebook is built from [the lab's]",
    )
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    args.solution = args.solution or lab.solution_path
    if args.out.suffix != ".zip":
        print(f"{PROG}: {args.out}: the kit is a zip; name it OUT.zip", file=sys.stderr)
        return 2
    try:
        names = write_student_kit(args.out, lab, args.solution)
    except MarkerError as error:
        print(f"{PROG}: {args.solution}: {error}", file=sys.stderr)
        return 2
    except (OSError, ValueError, StudentKitError) as error:
        print(f"{PROG}: {error}", file=sys.stderr)
        return 1
    modules = sum(name.endswith(".py") for name in names)
    print(
        f"wrote {args.out}: the student notebook, a README and the self-check ({modules} modules; "
        "no solution, no hidden tests). Hand it to students as it is."
    )
    return 0
