"""`python -m grader gradebook GRADED_DIR [--manual manual-scores.csv]`: rewrite `gradebook.csv` from
the reports in a batch's output folder, with the TA's scores of the written answers merged in.

With `--manual`, every row of the TA's file must fit (a file among the reports, once; each score a
number from 0 to the question's points, or empty: not scored yet; the header naming `file` and every
scored question), or nothing in GRADED_DIR changes and each problem is printed on a line of its own
(exit 1). A merge that fits rewrites `gradebook.csv` and keeps a copy of the scores in GRADED_DIR
(`manual-scores.merged.csv`), which a later `batch` re-applies. Without `--manual`, the last merged
copy is re-applied.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from grader.answers import manual
from grader.atomic import write_atomically
from grader.batch import GRADEBOOK, graded_folder, saved_scores, write_gradebook_rows
from grader.model.lab import Lab, load_lab

EXIT_MISFIT, EXIT_USAGE = 1, 2


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m grader gradebook", description=__doc__)
    p.add_argument("graded", type=Path, metavar="GRADED_DIR", help="the folder `batch --out` wrote")
    p.add_argument(
        "--manual",
        type=Path,
        metavar="CSV",
        help=f"the TA's scores of the written answers (the {manual.MANUAL} batch wrote, filled in)",
    )
    return p


def main(argv: list[str] | None = None, lab: Lab | None = None) -> int:
    lab = lab or load_lab()
    try:
        args = parser().parse_args(argv)
    except SystemExit as stop:  # argparse's own usage errors
        return EXIT_USAGE if stop.code else 0
    out: Path = args.graded
    if not out.is_dir():
        print(f"gradebook: no such folder: {out}", file=sys.stderr)
        return EXIT_USAGE
    graded = graded_folder(out)
    if not graded:
        print(
            f"gradebook: no reports in {out} (run `python -m grader batch` first)", file=sys.stderr
        )
        return EXIT_USAGE
    known = [relative for relative, _ in graded]
    if args.manual is None:
        scores = saved_scores(out, known, lab)
        for problem in scores.problems:
            print(f"gradebook: left out: {problem}", file=sys.stderr)
        write_gradebook_rows(out, graded, scores, lab)
        print(f"gradebook: {out / GRADEBOOK}: {len(graded)} rows")
        return 0
    if not args.manual.is_file():
        print(f"gradebook: no such file: {args.manual}", file=sys.stderr)
        return EXIT_USAGE
    try:
        text = args.manual.read_bytes().decode("utf-8")
    except UnicodeDecodeError as error:
        print(
            f"gradebook: {args.manual} line 1: not UTF-8 text ({error.reason} at byte "
            f"{error.start}); save it as CSV UTF-8",
            file=sys.stderr,
        )
        return EXIT_MISFIT
    except OSError as error:
        print(f"gradebook: cannot read {args.manual}: {error}", file=sys.stderr)
        return EXIT_USAGE
    scores = manual.read(text, known, lab, str(args.manual))
    if scores.problems:
        for problem in scores.problems:
            print(f"gradebook: {problem}", file=sys.stderr)
        print(f"gradebook: nothing merged, {out} is unchanged", file=sys.stderr)
        return EXIT_MISFIT
    write_atomically(out / manual.MERGED, manual.merged_text(scores, lab))
    write_gradebook_rows(out, graded, scores, lab)
    scored = sum(1 for row in scores.rows.values() for v in row.scores.values() if v is not None)
    print(
        f"gradebook: {out / GRADEBOOK}: {len(graded)} rows, {scored} written scores merged "
        f"from {len(scores.rows)} rows of {args.manual}; kept in {out / manual.MERGED}"
    )
    return 0
