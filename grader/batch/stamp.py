"""After grading, in the batch's own process: each report named by its path in the class (its
folder too: a Gradescope export has one `lab.ipynb` per folder) and, where the batch knows them,
stamped with its students and time (`student`) and the late policy's verdict (`late`); its
Markdown feedback rendered again and its feedback page's heading restated. The report is
rewritten atomically, and only when something changed: a resumed batch, or a merge of shards,
finds the same values and writes nothing."""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass, replace
from datetime import datetime, timezone
from pathlib import Path

from grader.answers import manual
from grader.atomic import write_atomically
from grader.batch.discovery import Submission, page_of
from grader.course.gradescope_export import GradescopeExport
from grader.course.policy import CoursePolicy, late_verdict
from grader.model.lab import Lab
from grader.model.results import GradingResults, StudentInfo, Submitter, load_report
from grader.reports.html import feedback_html, restated_page
from grader.reports.render import MTIME_NOTE, feedback_markdown


@dataclass(frozen=True)
class CourseContext:
    """What the batch knows beyond the notebooks: the course's policy (`--course`), the
    Gradescope export's metadata, and whether the TA allowed files' modification times
    (`--submitted-from-mtime`). `whole_class`: every submission's path in the class, where the
    batch grades a part of it (`--shard`), so that the export's folders are checked against the
    whole class, not the part."""

    policy: CoursePolicy | None = None
    export: GradescopeExport | None = None
    times_from_mtime: bool = False
    whole_class: tuple[str, ...] = ()


def student_of(submission: Submission, context: CourseContext) -> StudentInfo | None:
    """Who submitted and when: the export's metadata first, then the TA's manifest, then (only
    with the flag) the file's modification time; None when nothing is known."""
    submitters: tuple[Submitter, ...] = ()
    at: datetime | None = None
    source = ""
    entry = context.export.entry_for(submission.relative) if context.export else None
    if entry is not None:
        submitters, at, source = entry.submitters, entry.created_at, "gradescope"
    row = context.policy.manifest.get(submission.relative) if context.policy else None
    if row is not None:
        if not submitters and row.submitter is not None:
            submitters = (row.submitter,)
        if at is None and row.submitted_at is not None:
            at, source = row.submitted_at, "manifest"
    if at is None and context.times_from_mtime:
        zone = context.policy.zone if context.policy else timezone.utc
        at = datetime.fromtimestamp(submission.path.stat().st_mtime, tz=zone).replace(microsecond=0)
        source = "mtime"
    if not submitters and at is None:
        return None
    return StudentInfo(submitters, at.isoformat() if at is not None else None, source if at else "")


def stamped(
    report: GradingResults, submission: Submission, context: CourseContext, written_max: float = 0.0
) -> GradingResults:
    """The report with its name, `student` and `late` as this batch knows them (`written_max`:
    the written answers' points, part of the late penalty's base under `penalty_of = "total"`)."""
    student = student_of(submission, context)
    late = None
    if context.policy is not None:
        at = (
            datetime.fromisoformat(student.submitted_at)
            if student and student.submitted_at
            else None
        )
        note = MTIME_NOTE if student is not None and student.time_source == "mtime" else ""
        late = late_verdict(
            context.policy,
            at,
            report.score,
            report.max_score,
            student.submitters if student else (),
            note,
            written_max,
        )
    return replace(report, submission=submission.relative, student=student, late=late)


def stamp_one(
    submission: Submission, out: Path, lab: Lab, context: CourseContext
) -> GradingResults | None:
    """Stamp one submission's report and feedback in `out` (rewritten only when they change);
    returns the report as stamped, None when it has none that can be read."""
    path = submission.output(out, ".json")
    report = load_report(path, lab.name, lab.title)
    if report is None:
        return None
    new = stamped(report, submission, context, sum(manual.points_of(lab).values()))
    if new == report:
        return report
    write_atomically(path, json.dumps(new.to_dict(), indent=2) + "\n")
    write_atomically(submission.output(out, ".md"), feedback_markdown(new))
    page = page_of(path)
    try:
        old = page.read_text(encoding="utf-8")
    except OSError:
        old = ""
    write_atomically(page, restated_page(old, new) or feedback_html(new))
    return new


def stamp_reports(
    submissions: Iterable[Submission], out: Path, lab: Lab, context: CourseContext | None
) -> list[str]:
    """Stamp every submission's report in `out` (those without one are left to the batch's own
    count); returns what the TA should know: submissions with no known time under a late policy,
    the export's folders and notebooks that do not match."""
    context = context or CourseContext()
    notes: list[str] = []
    untimed, unlisted = [], []
    subs = list(submissions)
    for sub in subs:
        try:
            report = stamp_one(sub, out, lab, context)
        except (OSError, ValueError, KeyError, TypeError) as error:
            notes.append(f"{sub.relative}: its report could not be stamped: {error}")
            continue
        late = report.late if report is not None else None
        if late is not None and late.days is None:
            untimed.append(sub.relative)
        if context.export is not None and context.export.entry_for(sub.relative) is None:
            unlisted.append(sub.relative)
    if untimed:
        notes.append(
            f"no submission time known for {len(untimed)} submission(s), so no late penalty "
            f"was applied to them (give their times in the course's manifest): {', '.join(untimed)}"
        )
    if unlisted:
        notes.append(f"not in the export's metadata (no student known): {', '.join(unlisted)}")
    if context.export is not None:
        used = {relative.split("/")[0] for relative in context.whole_class}
        used |= {sub.relative.split("/")[0] for sub in subs}
        empty = sorted(set(context.export.entries) - used)
        if empty:
            notes.append(f"export folders with no notebook (nothing graded): {', '.join(empty)}")
    return notes
