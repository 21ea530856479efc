"""`python -m grader build [--check]`: generate the student notebook from the solution notebook,
and the lists of the lab's questions in its docs (authoring/lists.py)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from grader.authoring.build import MarkerError, is_up_to_date, write_student_notebook
from grader.authoring.lists import refresh_docs, stale_docs
from grader.model.lab import Lab, load_lab

PROG = "python -m grader build"


def _shown(path: Path) -> str:
    # Paths inside the current folder are shown relative to it, as a user would type them.
    try:
        return path.resolve().relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        return str(path)


def main(argv: list[str] | None = None, lab: Lab | None = None) -> int:
    lab = lab or load_lab()
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__)
    parser.add_argument(
        "--check",
        action="store_true",
        help="write nothing; exit 1 if the student notebook is missing or out of date",
    )
    parser.add_argument(
        "--solution",
        type=Path,
        metavar="PATH",
        help="the solution notebook to build from [the lab's]",
    )
    parser.add_argument(
        "--student",
        type=Path,
        metavar="PATH",
        help="the student notebook to write or check [the lab's]",
    )
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    args.solution = args.solution or lab.solution_path
    args.student = args.student or lab.student_path
    student = _shown(args.student)

    # 1. Build (and, without --check, write); bad markers or an unreadable file end here.
    try:
        if args.check:
            fresh = is_up_to_date(args.solution, args.student)
        else:
            changed = write_student_notebook(args.solution, args.student)
    except MarkerError as error:
        print(f"{PROG}: {_shown(args.solution)}: {error}", file=sys.stderr)
        return 2
    except (OSError, ValueError) as error:
        print(f"{PROG}: {error}", file=sys.stderr)
        return 2

    # 2. The docs' lists of the lab's questions.
    try:
        docs = stale_docs(lab) if args.check else refresh_docs(lab)
    except (OSError, ValueError) as error:
        print(f"{PROG}: {error}", file=sys.stderr)
        return 2

    # 3. Report.
    status = 0
    if args.check and not fresh:
        state = "is out of date" if args.student.is_file() else "is missing"
        print(f"{student} {state}: run `{PROG}` to regenerate it", file=sys.stderr)
        status = 1
    else:
        print(f"wrote {student}" if not args.check and changed else f"{student} is up to date")
    for doc in docs:
        if args.check:
            print(
                f"{_shown(doc)}'s lists of the questions are out of date: run `{PROG}`",
                file=sys.stderr,
            )
            status = 1
        else:
            print(f"wrote the lists of the questions in {_shown(doc)}")
    return status
