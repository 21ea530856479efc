"""The gradebook's columns (`gradebook_columns`: the automatic scores, the TA's of the written
answers, the status, the resources used, a comment), and those a course adds: the students'
names, ids and emails (after `file`), and the late policy's `submitted_at`, `late_days`,
`penalty` and `final` (at the end). They appear when some report has a `student` or a `late`; a
group's submission names its students in one cell, separated by "; ". The gradebook is written
by grader/batch/gradebook.py; the docs show its columns (grader/authoring/lists.py)."""

from __future__ import annotations

from collections.abc import Iterable

from grader.answers import manual
from grader.model.lab import Lab
from grader.model.results import GradingResults, LateInfo

NOT_SCORED = "not scored yet"  # the comment of a row whose written answers are not all scored
# What each grading used, from its cgroup's counters (empty where the machine keeps none).
RESOURCES = ("peak_memory_mib", "peak_processes", "cpu_seconds")

STUDENT_COLUMNS = ("student", "student_id", "email")
LATE_COLUMNS = ("submitted_at", "late_days", "penalty", "final")
UNKNOWN_TIME = "unknown"  # late_days when no submission time is known (no penalty applied)


def gradebook_columns(lab: Lab) -> tuple[str, ...]:
    """The automatic scores and total (`total`/`max`: the automatic score alone), then the TA's
    scores of the written answers and their total (empty until merged), the status, a comment."""
    written = manual.scored_ids(lab)
    automatic = ("file", *lab.question_ids, "total", "max")
    return (*automatic, *written, "written", "written_max", "status", *RESOURCES, "comment")


def course_header(columns: tuple[str, ...], reports: Iterable[GradingResults]) -> tuple[str, ...]:
    """The gradebook's columns, with the course's where some report carries them."""
    reports = list(reports)
    students = any(r.student is not None for r in reports)
    late = any(r.late is not None for r in reports)
    out = list(columns)
    if students:
        at = out.index("file") + 1 if "file" in out else 0
        out[at:at] = STUDENT_COLUMNS
    if late or students:
        out += [c for c in LATE_COLUMNS if late or c == "submitted_at"]
    return tuple(out)


def course_cells(report: GradingResults, written: float | None) -> dict[str, str]:
    """A report's course cells. `final` is the automatic score plus the TA's written scores
    (`written`, None until merged), less the late penalty; 0 past the policy's last day; empty
    when no submission time is known (the TA decides)."""
    cells: dict[str, str] = {}
    student = report.student
    if student is not None:
        cells["student"] = student.names
        cells["student_id"] = student.ids
        cells["email"] = student.emails
        cells["submitted_at"] = student.submitted_at or ""
    late = report.late
    if late is not None:
        cells["submitted_at"] = cells.get("submitted_at", "")
        if late.days is None:
            cells.update(late_days=UNKNOWN_TIME, penalty="", final="")
        else:
            cells["late_days"] = str(late.days)
            cells["penalty"] = f"{late.penalty:g}"
            cells["final"] = f"{late_final(report.score + (written or 0.0), late):g}"
    return cells


def late_final(score: float, late: LateInfo) -> float:
    """`score` after the late policy's verdict: 0 when zeroed, else less the penalty, never
    below 0."""
    return 0.0 if late.zeroed else round(max(0.0, score - late.penalty), 6)
