"""The LMS's grade import files, from a graded class: Canvas's gradebook import CSV (built on the
course's own Canvas gradebook export, its roster) and Moodle's grade import CSV.

Canvas (Instructor Guide, "How do I import grades in the Gradebook?" and "How do I export grades
in the Gradebook?", community.canvaslms.com): the export's columns are `Student` (sortable name,
"Last, First"), `ID`, `SIS User ID`, `SIS Login ID`, `Section` (some instances add
`Integration ID`), then one column per assignment named "Title (assignment id)", then read-only
totals ("Current Score", "Final Grade", ...); its second row is "Points Possible". An import keeps
the identity columns as exported and gives the scores in the assignment's column; a blank cell
changes nothing. Moodle (MoodleDocs, "Grade import", https://docs.moodle.org/en/Grade_import): a
CSV with a header row, one user per row, identified at import by "Email address" (useremail) or
"ID number" (useridnumber), and a column for the grade item, mapped when uploading.

Every student and submission is accounted for: a submission with no student, or with a student
the roster does not have, is a problem (nothing is written); a roster student with no submission
is listed, their cell left blank."""

from __future__ import annotations

import csv
import io
import re
import unicodedata
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from grader.course.columns import late_final
from grader.course.policy import CourseError
from grader.model.results import GradingResults, Submitter

CANVAS_REQUIRED = ("Student", "ID", "SIS User ID", "Section")
CANVAS_IDENTITY = ("Student", "ID", "SIS User ID", "SIS Login ID", "Integration ID", "Section")
POINTS_POSSIBLE = "Points Possible"
_ASSIGNMENT = re.compile(r"^.+\(\d+\)$")  # "Lab 3: CartPole (123456)"
_READ_ONLY = re.compile(r"^(.+ )?(Unposted )?(Current|Final|Override) (Score|Grade|Points)$")


@dataclass(frozen=True)
class GradedEntry:
    """One graded submission as the LMS sees it: its file, its students, and the score to upload
    (None, with `why`, when there is none to give)."""

    file: str
    submitters: tuple[Submitter, ...]
    score: float | None
    why: str = ""


@dataclass(frozen=True)
class CanvasStudent:
    line: int
    cells: dict[str, str]


@dataclass(frozen=True)
class CanvasRoster:
    columns: tuple[str, ...]  # the identity columns the export has, in its order
    assignment: str  # the assignment's column
    points_possible: str  # from the "Points Possible" row ("" if none)
    students: tuple[CanvasStudent, ...]


@dataclass
class LmsResult:
    """An import file's text, the problems that stop it from being written, and what the TA
    should know besides (students with no submission)."""

    text: str = ""
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def _fold(text: str) -> str:
    return " ".join(unicodedata.normalize("NFC", text).casefold().split())


def _names(sortable: str) -> set[str]:
    """A Canvas name as it may be written: "Last, First" and "First Last"."""
    folded = _fold(sortable)
    last, comma, first = folded.partition(", ")
    return {folded, f"{first} {last}"} if comma else {folded}


def read_canvas_roster(text: str, where: str = "roster") -> CanvasRoster:
    """A Canvas gradebook export; CourseError for one whose columns are not Canvas's, or that
    has not exactly one assignment column."""
    rows = list(csv.reader(io.StringIO(text.lstrip("\ufeff"))))
    if not rows:
        raise CourseError(f"{where}: empty; export the gradebook from Canvas (Gradebook > Export)")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in CANVAS_REQUIRED if c not in header]
    if missing:
        raise CourseError(
            f"{where} line 1: not a Canvas gradebook export: no {', '.join(missing)} column "
            f"(found {', '.join(header)})"
        )
    assignments = [h for h in header if _ASSIGNMENT.match(h) and h not in CANVAS_IDENTITY]
    unknown = [
        h
        for h in header
        if h not in CANVAS_IDENTITY and h not in assignments and not _READ_ONLY.match(h)
    ]
    if unknown:
        raise CourseError(
            f"{where} line 1: unknown column(s) {', '.join(map(repr, unknown))}: a Canvas "
            'export names assignments "Title (id)"; export it again rather than editing it'
        )
    if len(assignments) != 1:
        found = ", ".join(assignments) or "none"
        raise CourseError(
            f"{where}: needs exactly one assignment column (found {found}); in Canvas, filter "
            "the gradebook to this assignment, or delete the other assignments' columns"
        )
    assignment = assignments[0]
    at = {h: i for i, h in enumerate(header)}
    points, students = "", []
    for number, row in enumerate(rows[1:], start=2):
        cells = {h: (row[i].strip() if i < len(row) else "") for h, i in at.items()}
        if not any(cells.values()):
            continue
        if cells["Student"] == POINTS_POSSIBLE:
            points = cells[assignment]
            continue
        if not cells["Student"] and not cells["ID"]:
            continue  # a muted-assignment or other note row
        students.append(CanvasStudent(number, cells))
    columns = tuple(h for h in header if h in CANVAS_IDENTITY)
    return CanvasRoster(columns, assignment, points, tuple(students))


def _canvas_match(roster: CanvasRoster, person: Submitter) -> list[CanvasStudent]:
    """The roster's students this submitter may be: by SIS User ID, then login or email, then
    Canvas ID, then name."""
    tests = []
    if person.id:
        tests.append(lambda s: s.cells.get("SIS User ID") == person.id)
    if person.email:
        email = person.email.casefold()
        tests.append(
            lambda s: s.cells.get("SIS Login ID", "").casefold() in (email, email.split("@")[0])
        )
    if person.id:
        tests.append(lambda s: s.cells.get("ID") == person.id)
    if person.name:
        tests.append(lambda s: _fold(person.name) in _names(s.cells["Student"]))
    for test in tests:
        found = [s for s in roster.students if test(s)]
        if found:
            return found
    return []


def _who(person: Submitter) -> str:
    parts = [p for p in (person.name, person.id, person.email) if p]
    return ", ".join(parts)


def _score_text(score: float) -> str:
    return f"{round(score, 6):g}"


def _write(header: list[str], rows: Iterable[list[str]]) -> str:
    sink = io.StringIO()
    writer = csv.writer(sink, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    return sink.getvalue()


def _uploadable(entry: GradedEntry, result: LmsResult) -> bool:
    """Whether `entry` has a student and a score to upload; what it lacks goes to `result`."""
    if not entry.submitters:
        result.problems.append(f"{entry.file}: no student known for this submission")
        return False
    if entry.score is None:
        result.problems.append(f"{entry.file}: no score to upload: {entry.why}")
        return False
    return True


def canvas_import(roster: CanvasRoster, entries: Iterable[GradedEntry], points: float) -> LmsResult:
    """Canvas's import CSV: the roster's students, each with their submission's score."""
    result = LmsResult()
    scores: dict[int, tuple[str, str]] = {}  # roster line -> (score, file)
    for entry in entries:
        if not _uploadable(entry, result):
            continue
        for person in entry.submitters:
            found = _canvas_match(roster, person)
            if len(found) != 1:
                how = "is not on the Canvas roster" if not found else "matches several students"
                result.problems.append(f"{entry.file}: {_who(person)} {how}")
                continue
            student = found[0]
            if student.line in scores:
                other = scores[student.line][1]
                result.problems.append(
                    f"{entry.file}: {student.cells['Student']} also submitted {other}: keep one"
                )
                continue
            scores[student.line] = (_score_text(entry.score), entry.file)
    missing = [s.cells["Student"] for s in roster.students if s.line not in scores]
    if missing:
        result.notes.append(
            f"{len(missing)} student(s) on the roster with no submission (left blank): "
            + "; ".join(missing)
        )
    if roster.points_possible and roster.points_possible != _score_text(points):
        result.notes.append(
            f"Canvas's {roster.assignment} is worth {roster.points_possible} points, the lab "
            f"{_score_text(points)}: scores are uploaded as points, unscaled"
        )
    header = [*roster.columns, roster.assignment]
    rows = [
        [POINTS_POSSIBLE if c == "Student" else "" for c in roster.columns]
        + [roster.points_possible or _score_text(points)]
    ]
    for student in roster.students:
        score = scores.get(student.line, ("", ""))[0]
        rows.append([student.cells.get(c, "") for c in roster.columns] + [score])
    result.text = _write(header, rows)
    return result


MOODLE_HEADER = ("Email address", "ID number", "Full name")


def moodle_import(entries: Iterable[GradedEntry], item: str) -> LmsResult:
    """Moodle's grade import CSV: one row per student, identified by email and ID number, the
    grade in the column `item` (mapped to the grade item when uploading)."""
    result = LmsResult()
    rows, seen = [], {}
    for entry in entries:
        if not _uploadable(entry, result):
            continue
        for person in entry.submitters:
            if not person.email and not person.id:
                result.problems.append(
                    f"{entry.file}: {_who(person)} has no email or ID number to identify them"
                )
                continue
            key = person.email.casefold() or person.id
            if key in seen:
                result.problems.append(f"{entry.file}: {_who(person)} also submitted {seen[key]}")
                continue
            seen[key] = entry.file
            rows.append([person.email, person.id, person.name, _score_text(entry.score)])
    result.text = _write([*MOODLE_HEADER, item], rows)
    return result


@dataclass(frozen=True)
class Unscored:
    """A submission whose written answers are not all scored: its file, and each unscored
    question with its answer's status (answered, unanswered, not_found)."""

    file: str
    questions: tuple[tuple[str, str], ...]


def unscored_answers(
    rows: Iterable[dict[str, str]], reports: Mapping[str, GradingResults], scored: Iterable[str]
) -> list[Unscored]:
    """The gradebook's rows (file -> their reports) with a scored written question left empty."""
    scored = tuple(scored)
    found = []
    for row in rows:
        missing = [q for q in scored if not (row.get(q) or "").strip()]
        if not missing:
            continue
        report = reports.get(row["file"])
        status = {a.id: a.status for a in (report.answers if report is not None else ())}
        found.append(Unscored(row["file"], tuple((q, status.get(q, "not_found")) for q in missing)))
    return found


def entry_of(
    file: str, row: dict[str, str], report: GradingResults | None, automatic_only: bool = False
) -> GradedEntry:
    """A gradebook row (and its report's students) as the LMS files use it: `final` where the
    late policy applied, else the automatic total plus the TA's written scores. `automatic_only`
    (written answers not all scored, `--allow-unscored`): the automatic total less the late
    penalty, no written score in it."""
    student = report.student if report is not None else None
    people: tuple[Submitter, ...] = student.submitters if student is not None else ()
    if "final" in row and "late_days" in row:
        if not row["final"]:
            return GradedEntry(file, people, None, "its submission time is unknown (late_days)")
        late = report.late if report is not None else None
        if not automatic_only:
            return GradedEntry(file, people, float(row["final"]))
        if late is None:
            return GradedEntry(file, people, float(row.get("total") or 0.0))
        return GradedEntry(file, people, late_final(float(row.get("total") or 0.0), late))
    total = float(row.get("total") or 0.0)
    if not automatic_only:
        total += float(row.get("written") or 0.0)
    return GradedEntry(file, people, total)
