"""`python -m grader gradebook GRADED_DIR [--manual manual-scores.csv]`: rewrite `gradebook.csv` from
the reports in a batch's output folder, with the TA's scores of the written answers merged in; with `--canvas`/`--moodle`, also the LMS's grade
import file.

With `--manual`, every row of the TA's file must fit (a file among the reports, once; each score a
number from 0 to the question's points, or empty: not scored yet; the header naming `file` and every
scored question), or nothing in GRADED_DIR changes and each problem is printed on a line of its own
(exit 1). A merge that fits rewrites `gradebook.csv` and keeps a copy of the scores in GRADED_DIR
(`manual-scores.merged.csv`), which a later `batch` re-applies. Without `--manual`, the last merged
copy is re-applied. A row's `key`, when given, must be its file's. A score given to an answer
that has changed since (its digest in `answer_digests` is not the answer's now) is merged but
stale: named on stderr and marked in the gradebook's comment, until the row's `stale` cell says
`confirm`.

Written answers not scored yet never reach an LMS file as 0: while some are, `--canvas` and
`--moodle` name each such submission with its answers' pages and write nothing (exit 1), unless
`--allow-unscored`; then every row holds the automatic part only (less the late penalty), and the
message says so.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from grader.answers import manual
from grader.answers.pages import keys_for, page_name
from grader.atomic import write_atomically
from grader.batch import (
    GRADEBOOK,
    graded_folder,
    left_the_class,
    saved_scores,
    write_gradebook_rows,
)
from grader.batch.gradebook import NOT_SCORED
from grader.batch.overview import refresh_overview
from grader.course import CourseError
from grader.course.lms import (
    Unscored,
    canvas_import,
    entry_of,
    moodle_import,
    read_canvas_roster,
    unscored_answers,
)
from grader.model.lab import Lab, load_lab
from grader.model.results import GradingResults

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
    p.add_argument(
        "--canvas",
        nargs=2,
        type=Path,
        metavar=("ROSTER.csv", "OUT.csv"),
        help="also write Canvas's gradebook import CSV to OUT.csv, from the course's Canvas "
        "gradebook export (ROSTER.csv, with this assignment's column)",
    )
    p.add_argument(
        "--moodle",
        type=Path,
        metavar="OUT.csv",
        help="also write Moodle's grade import CSV (email, ID number, grade) to OUT.csv",
    )
    p.add_argument(
        "--allow-unscored",
        action="store_true",
        help="write the LMS files although some written answers are not scored yet: every row "
        "then holds the automatic part only (less the late penalty), no written score",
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
    departed = left_the_class(out)
    for gone in departed:
        print(
            f"gradebook: {gone} left the class at the last batch: not in the gradebook",
            file=sys.stderr,
        )
    known = [relative for relative, _ in graded]
    if args.manual is None:
        scores = saved_scores(out, known, lab)
        for problem in scores.problems:
            print(f"gradebook: left out: {problem}", file=sys.stderr)
        _write_gradebook(out, graded, scores, lab)
        print(f"gradebook: {out / GRADEBOOK}: {len(graded)} rows")
        return lms_files(args, out, lab, graded)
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
    keys = keys_for(known, lab)
    scores = manual.read(text, known, lab, str(args.manual), keys, departed)
    for note in scores.notes:
        print(f"gradebook: {note}", file=sys.stderr)
    if scores.problems:
        for problem in scores.problems:
            print(f"gradebook: {problem}", file=sys.stderr)
        print(f"gradebook: nothing merged, {out} is unchanged", file=sys.stderr)
        return EXIT_MISFIT
    current = {relative: manual.report_digests(report, lab) for relative, report in graded}
    scores, stale = manual.settled(scores, current)
    write_atomically(out / manual.MERGED, manual.merged_text(scores, lab, stale))
    _write_gradebook(out, graded, scores, lab)
    for file, ids in sorted(stale.items()):
        row = scores.rows[file]
        print(
            f"gradebook: stale: {args.manual} line {row.line} ({file}, key {keys[file]}): "
            f"{', '.join(ids)} changed since scored; merged as typed and marked STALE in the "
            f"gradebook's comment: re-read, then write {manual.CONFIRM} in its {manual.STALE} "
            "column and merge again",
            file=sys.stderr,
        )
    scored = sum(1 for row in scores.rows.values() for v in row.scores.values() if v is not None)
    print(
        f"gradebook: {out / GRADEBOOK}: {len(graded)} rows, {scored} written scores merged "
        f"from {len(scores.rows)} rows of {args.manual}; kept in {out / manual.MERGED}"
    )
    return lms_files(args, out, lab, graded)


LISTED = 20  # submissions with unscored answers named one by one; the rest are counted


def _unscored_lines(
    out: Path, unscored: list[Unscored], keys: dict[str, str], total: int
) -> list[str]:
    """What the TA is told of the submissions whose written answers are not all scored: each
    one's file, key and unscored questions, then the pages to read them on."""
    answers = sum(len(u.questions) for u in unscored)
    lines = [
        f"{len(unscored)} of {total} submissions still have written answers not scored "
        f"({answers} answers); an LMS file would count each of them as 0:"
    ]
    for entry in unscored[:LISTED]:
        parts = [
            qid + ("" if status == "answered" else f" ({status.replace('_', ' ')})")
            for qid, status in entry.questions
        ]
        lines.append(f"  {entry.file} (key {keys.get(entry.file, '?')}): {', '.join(parts)}")
    if len(unscored) > LISTED:
        lines.append(
            f"  ... and {len(unscored) - LISTED} more: their rows in {out / GRADEBOOK} say "
            f"{NOT_SCORED!r} in `comment`"
        )
    questions = dict.fromkeys(qid for u in unscored for qid, _ in u.questions)
    pages = ", ".join(str(out / "answers" / page_name(qid)) for qid in questions)
    lines.append(f"read them on {pages} (each answer under its key; PAGE#KEY jumps to it)")
    return lines


def lms_files(
    args: argparse.Namespace, out: Path, lab: Lab, graded: list[tuple[str, GradingResults]]
) -> int:
    """The LMS's import files asked for, from the gradebook just written: every problem (a
    submission with no student, a student the roster lacks) printed and nothing written (exit 1);
    students with no submission listed. Written answers not all scored: named, and nothing
    written (exit 1) unless `--allow-unscored` (then the automatic part only, said so)."""
    if args.canvas is None and args.moodle is None:
        return 0
    reports = dict(graded)
    with (out / GRADEBOOK).open(encoding="utf-8", newline="") as source:
        rows = list(csv.DictReader(source))
    unscored = unscored_answers(rows, reports, manual.scored_ids(lab))
    if unscored:
        keys = keys_for(reports, lab)
        for line in _unscored_lines(out, unscored, keys, len(rows)):
            print(f"gradebook: {line}", file=sys.stderr)
        if not args.allow_unscored:
            targets = [t for t in (args.canvas[1] if args.canvas else None, args.moodle) if t]
            print(
                f"gradebook: {' and '.join(map(str, targets))} not written: score those answers "
                f"in {out / manual.MANUAL} and merge them (`python -m grader gradebook {out} "
                f"--manual {out / manual.MANUAL}`), or give --allow-unscored to upload the "
                "automatic part only",
                file=sys.stderr,
            )
            return EXIT_MISFIT
    automatic_only = bool(unscored)
    entries = [entry_of(row["file"], row, reports.get(row["file"]), automatic_only) for row in rows]
    columns = ("max",) if automatic_only else ("max", "written_max")
    points = sum(float(rows[0].get(k) or 0.0) for k in columns) if rows else 0.0
    results = []
    try:
        if args.canvas is not None:
            roster_path, target = args.canvas
            roster = read_canvas_roster(
                roster_path.read_text(encoding="utf-8-sig"), str(roster_path)
            )
            results.append((target, canvas_import(roster, entries, points)))
        if args.moodle is not None:
            results.append((args.moodle, moodle_import(entries, lab.title)))
    except (OSError, UnicodeDecodeError) as error:
        print(f"gradebook: cannot read the roster: {error}", file=sys.stderr)
        return EXIT_USAGE
    except CourseError as error:
        print(f"gradebook: {error}", file=sys.stderr)
        return EXIT_USAGE
    status = 0
    late = any(report.late is not None for report in reports.values())
    for target, result in results:
        for problem in result.problems:
            print(f"gradebook: {target}: {problem}", file=sys.stderr)
        for note in result.notes:
            print(f"gradebook: {target}: {note}", file=sys.stderr)
        if result.problems:
            print(
                f"gradebook: {target} not written ({len(result.problems)} problems)",
                file=sys.stderr,
            )
            status = EXIT_MISFIT
            continue
        write_atomically(target, result.text)
        print(f"gradebook: {target}: {len(result.text.splitlines()) - 1} rows")
        if automatic_only:
            less = ", less the late penalty" if late else ""
            print(
                f"gradebook: --allow-unscored: {target} holds the automatic part only, for "
                f"every student (the automatic score{less}, out of {points:g}); no written "
                "answer's score is in it, scored or not: add them in the LMS once all are scored",
                file=sys.stderr,
            )
    return status


def _write_gradebook(
    out: Path, graded: list[tuple[str, GradingResults]], scores: manual.ManualScores, lab: Lab
) -> None:
    """gradebook.csv from the reports and the TA's `scores`, and the class overview rewritten
    with its finals (the overview's finals are the gradebook's)."""
    write_gradebook_rows(out, graded, scores, lab)
    for note in refresh_overview(out, graded, lab):
        print(f"gradebook: {note}", file=sys.stderr)
