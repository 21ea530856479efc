"""The class overview, `OUT/index.html` (grader/reports/overview.py), for a batch's or a merge's
graded submissions: each entry links to the feedback page beside its report and, where a course
file gives one, carries its `final` score as the gradebook has it (`gradebook_row`, with the TA's
last merged scores of the written answers)."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from grader.answers import manual
from grader.atomic import write_atomically
from grader.batch.discovery import output_stem
from grader.batch.gradebook import gradebook_row, saved_scores
from grader.course.lms import unscored_answers
from grader.model.lab import Lab
from grader.model.results import GradingResults
from grader.reports.overview import ClassEntry, overview_html

OVERVIEW = "index.html"


def class_entries(
    out: Path, graded: Iterable[tuple[str, GradingResults]], lab: Lab
) -> tuple[list[ClassEntry], float | None]:
    """The overview's entries for (relative path, report) pairs, and the final score's maximum
    (None when no report carries a late policy's verdict: no course file, no `final`)."""
    graded = list(graded)
    entries = [ClassEntry(relative, f"{output_stem(relative)}.html", r) for relative, r in graded]
    if not any(report.late is not None for _, report in graded):
        return entries, None
    scores = saved_scores(out, [relative for relative, _ in graded], lab)
    scored = manual.scored_ids(lab)
    final_max = None
    with_finals = []
    for entry in entries:
        given = scores.rows.get(entry.file)
        row = gradebook_row(entry.file, entry.report, lab, given)
        final = row.get("final", "")
        unscored = sum(
            len(u.questions) for u in unscored_answers([row], {entry.file: entry.report}, scored)
        )
        with_finals.append(
            ClassEntry(
                entry.file, entry.page, entry.report, float(final) if final else None, unscored
            )
        )
        final_max = final_max or float(row["max"]) + float(row["written_max"])
    return with_finals, final_max


def write_overview(out: Path, graded: Iterable[tuple[str, GradingResults]], lab: Lab) -> Path:
    """`OUT/index.html` for (relative path, report) pairs; returns its path."""
    entries, final_max = class_entries(out, graded, lab)
    path = out / OVERVIEW
    write_atomically(path, overview_html(entries, lab, final_max))
    return path


def refresh_overview(
    out: Path, graded: Iterable[tuple[str, GradingResults]], lab: Lab
) -> list[str]:
    """Rewrite `OUT/index.html` (as `gradebook` does once the TA's scores are merged, so that
    its finals are the gradebook's); what went wrong, as notes for the TA (never an exception)."""
    try:
        write_overview(out, graded, lab)
    except OSError as error:
        return [f"cannot write the class overview: {error}"]
    return []
