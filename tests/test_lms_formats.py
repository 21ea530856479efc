"""`gradebook GRADED_DIR --canvas ROSTER.csv OUT.csv` and `--moodle OUT.csv`: the LMS's grade
import files from a graded class. The Canvas roster is shaped as Canvas exports its gradebook
(Canvas Instructor Guide, "How do I export grades in the Gradebook?" / "How do I import grades in
the Gradebook?": Student, ID, SIS User ID, SIS Login ID, Section, one "Title (id)" column per
assignment, read-only totals, and a second "Points Possible" row); Moodle's as its grade import
reads a CSV (MoodleDocs, "Grade import": users identified by email address or ID number, a column
mapped to the grade item). Every student and submission is accounted for, never dropped, and a
written answer nobody scored never goes to the LMS as 0: the files are refused, naming what is
unscored, unless `--allow-unscored` (then the automatic part only, less the late penalty)."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import pytest
from answer_fakes import run, submission
from lab3 import max_score
from test_course_policy import COURSE  # the contract's course.toml

from grader.batch.stamp import CourseContext
from grader.cli import gradebook as gradebook_cli
from grader.course import CourseError, load_course
from grader.course.gradescope_export import METADATA, prepare_input
from grader.course.lms import read_canvas_roster

METADATA_TEXT = """\
submission_1001:
  :submitters:
  - :name: Zoë Ångström
    :sid: '20260001'
    :email: zoe@example.edu
  :created_at: 2026-12-12 23:00:00.000000000 +00:00
submission_1002:
  :submitters:
  - :name: O'Brien, Siobhán
    :sid: '20260002'
    :email: siobhan@example.edu
  - :name: 'Jean "JJ" Dupont-Lefèvre'
    :sid: '20260003'
    :email: jj@example.edu
  :created_at: 2026-12-14 09:00:00.000000000 +00:00
submission_1003:
  :submitters:
  - :name: José Núñez
    :sid: ''
    :email: jose@example.edu
  :created_at: 2026-12-12 10:00:00.000000000 +00:00
"""

ASSIGNMENT = "Lab 3: CartPole (4242)"
READ_ONLY = [
    "Current Score",
    "Unposted Current Score",
    "Final Score",
    "Unposted Final Score",
    "Final Grade",
]
STUDENTS = [  # as Canvas writes them: "Last, First", quotes doubled by the CSV
    ["Ångström, Zoë", "101", "20260001", "zoe", "Section A, Tuesday"],
    ["O'Brien, Siobhán", "102", "20260002", "siobhan", "Section A, Tuesday"],
    ['Dupont-Lefèvre, Jean "JJ"', "103", "20260003", "jj", "Section B"],
    ["Núñez, José", "105", "20260005", "jose", "Section B"],
    ["Absent, Ada", "106", "20260006", "ada", "Section B"],
]


def canvas_export(points: str, students: list[list[str]] = STUDENTS) -> str:
    sink = io.StringIO()
    writer = csv.writer(sink, lineterminator="\n")
    writer.writerow(
        ["Student", "ID", "SIS User ID", "SIS Login ID", "Section", ASSIGNMENT, *READ_ONLY]
    )
    writer.writerow(
        ["    Points Possible", "", "", "", "", points, *["(read only)"] * len(READ_ONLY)]
    )
    writer.writerows(row + [""] * (1 + len(READ_ONLY)) for row in students)
    return sink.getvalue()


def graded_class(
    tmp_path: Path, *, late: bool = False, stray: bool = False, scored: bool = True
) -> Path:
    """The export's class graded by the fake worker; `scored`: every written answer then scored
    full marks by the TA and merged (`gradebook --manual`)."""
    root, out = tmp_path / "export", tmp_path / "graded"
    for folder in ("submission_1001", "submission_1002", "submission_1003"):
        submission(root / folder / "lab3.ipynb", {})
    if stray:
        submission(root / "submission_5555" / "lab3.ipynb", {})
    (root / METADATA).write_text(METADATA_TEXT, encoding="utf-8")
    policy = None
    if late:
        (tmp_path / "course.toml").write_text(COURSE, encoding="utf-8")
        policy = load_course(tmp_path / "course.toml")
    prepared = prepare_input(str(root), out)
    run(Path(prepared.target), out, course=CourseContext(policy, prepared.export))
    if scored:
        score_answers(out, lambda file, qid: "1")
    return out


def score_answers(out: Path, score) -> None:
    """The TA's scores typed into manual-scores.csv (`score(file, question)`: the cell's text)
    and merged."""
    from lab3 import LAB

    from grader.answers import manual

    path = out / manual.MANUAL
    with path.open(encoding="utf-8", newline="") as source:
        reader = csv.DictReader(source)
        header, rows = list(reader.fieldnames or []), list(reader)
    for row in rows:
        row.update({qid: score(row["file"], qid) for qid in manual.scored_ids(LAB)})
    with path.open("w", encoding="utf-8", newline="") as sink:
        writer = csv.DictWriter(sink, fieldnames=header)
        writer.writeheader()
        writer.writerows(rows)
    assert gradebook_cli.main([str(out), "--manual", str(path)]) == 0


def roster(tmp_path: Path, text: str | None = None) -> Path:
    path = tmp_path / "canvas-export.csv"
    path.write_text(text or canvas_export(f"{full():g}"), encoding="utf-8")
    return path


def full() -> float:
    from lab3 import LAB

    from grader.answers import manual

    return max_score() + sum(manual.points_of(LAB).values())


def csv_rows(path: Path) -> list[list[str]]:
    return list(csv.reader(io.StringIO(path.read_text(encoding="utf-8"))))


def test_a_canvas_import_keeps_the_roster_and_fills_the_assignment(tmp_path, capsys):
    out = graded_class(tmp_path)
    target = tmp_path / "canvas-import.csv"
    assert gradebook_cli.main([str(out), "--canvas", str(roster(tmp_path)), str(target)]) == 0
    rows = csv_rows(target)
    assert rows[0] == ["Student", "ID", "SIS User ID", "SIS Login ID", "Section", ASSIGNMENT]
    assert rows[1][0] == "Points Possible" and rows[1][-1] == f"{full():g}"
    by_name = {row[0]: row for row in rows[2:]}
    score = f"{full():g}"  # the fake worker's full marks and the TA's for every written answer
    assert by_name["Ångström, Zoë"][-1] == score
    assert by_name["O'Brien, Siobhán"][-1] == score  # a group: every member
    assert by_name['Dupont-Lefèvre, Jean "JJ"'][-1] == score
    assert by_name["Núñez, José"][-1] == score  # no sid: matched by login (email)
    assert by_name["Núñez, José"][4] == "Section B"
    assert by_name["Ångström, Zoë"][4] == "Section A, Tuesday"
    assert by_name["Absent, Ada"][-1] == ""  # no submission: left blank, and listed
    assert "no submission (left blank): Absent, Ada" in capsys.readouterr().err


def test_with_a_late_policy_the_import_carries_the_final_score(tmp_path):
    out = graded_class(tmp_path, late=True)
    target = tmp_path / "canvas-import.csv"
    assert gradebook_cli.main([str(out), "--canvas", str(roster(tmp_path)), str(target)]) == 0
    by_name = {row[0]: row for row in csv_rows(target)[2:]}
    # 2 days late: 10% a day of the total (the automatic maximum plus the written answers')
    assert float(by_name["O'Brien, Siobhán"][-1]) == pytest.approx(0.8 * full())
    assert float(by_name["Ångström, Zoë"][-1]) == pytest.approx(full())


def test_a_student_the_roster_lacks_stops_the_import_and_is_named(tmp_path, capsys):
    out = graded_class(tmp_path)
    text = canvas_export("10", [row for row in STUDENTS if "Núñez" not in row[0]])
    target = tmp_path / "canvas-import.csv"
    code = gradebook_cli.main([str(out), "--canvas", str(roster(tmp_path, text)), str(target)])
    assert code == 1
    err = capsys.readouterr().err
    assert (
        "submission_1003/lab3.ipynb: José Núñez, jose@example.edu is not on the Canvas roster"
        in err
    )
    assert not target.exists()


def test_a_submission_with_no_student_stops_both_imports(tmp_path, capsys):
    out = graded_class(tmp_path, stray=True)
    canvas, moodle = tmp_path / "canvas.csv", tmp_path / "moodle.csv"
    code = gradebook_cli.main(
        [str(out), "--canvas", str(roster(tmp_path)), str(canvas), "--moodle", str(moodle)]
    )
    assert code == 1
    err = capsys.readouterr().err
    assert err.count("submission_5555/lab3.ipynb: no student known for this submission") == 2
    assert not canvas.exists() and not moodle.exists()


def test_the_moodle_import_has_a_row_per_student_with_email_and_id_number(tmp_path):
    out = graded_class(tmp_path)
    target = tmp_path / "moodle.csv"
    assert gradebook_cli.main([str(out), "--moodle", str(target)]) == 0
    rows = csv_rows(target)
    assert rows[0] == ["Email address", "ID number", "Full name", "Lab 3"]
    by_email = {row[0]: row for row in rows[1:]}
    assert sorted(by_email) == [
        "jj@example.edu",
        "jose@example.edu",
        "siobhan@example.edu",
        "zoe@example.edu",
    ]
    assert by_email["siobhan@example.edu"][1:] == [
        "20260002",
        "O'Brien, Siobhán",
        f"{full():g}",
    ]
    assert by_email["jose@example.edu"][1] == ""


@pytest.mark.parametrize(
    "text, message",
    [
        ("", "empty"),
        ("Name,ID,SIS User ID,Section,Lab 3 (1)\n", "no Student column"),
        (
            f"Student,ID,SIS User ID,SIS Login ID,Section,{ASSIGNMENT},Bonus\n",
            "unknown column(s) 'Bonus'",
        ),
        (
            "Student,ID,SIS User ID,Section,Current Score\n",
            "exactly one assignment column (found none)",
        ),
        (
            f"Student,ID,SIS User ID,Section,{ASSIGNMENT},Lab 4 (4243)\n",
            "found Lab 3: CartPole (4242), Lab 4 (4243)",
        ),
    ],
)
def test_a_roster_that_is_not_a_canvas_export_is_named(text, message):
    with pytest.raises(CourseError) as error:
        read_canvas_roster(text, "canvas-export.csv")
    assert message in str(error.value)


def test_a_bad_roster_is_a_usage_error_through_the_command(tmp_path, capsys):
    out = graded_class(tmp_path)
    bad = roster(tmp_path, f"Student,ID,SIS User ID,Section,{ASSIGNMENT},Bonus\n")
    assert gradebook_cli.main([str(out), "--canvas", str(bad), str(tmp_path / "x.csv")]) == 2
    assert "unknown column(s) 'Bonus'" in capsys.readouterr().err
    assert not (tmp_path / "x.csv").exists()


def test_moodle_needs_an_email_or_id_number_for_each_student():
    from grader.course.lms import GradedEntry, moodle_import
    from grader.model.results import Submitter

    entries = [
        GradedEntry("a/lab3.ipynb", (Submitter("Ana", "", ""),), 7.0),
        GradedEntry("b/lab3.ipynb", (Submitter("Bo", "2", "bo@example.edu"),), 8.0),
        GradedEntry("c/lab3.ipynb", (Submitter("Bo", "2", "BO@example.edu"),), 9.0),
    ]
    result = moodle_import(entries, "Lab 3")
    assert result.problems == [
        "a/lab3.ipynb: Ana has no email or ID number to identify them",
        "c/lab3.ipynb: Bo, 2, BO@example.edu also submitted b/lab3.ipynb",
    ]


def test_canvas_matches_a_name_in_either_order_but_not_an_ambiguous_one():
    from grader.course.lms import GradedEntry, canvas_import
    from grader.model.results import Submitter

    roster_ = read_canvas_roster(
        canvas_export(
            "10",
            [
                ["Núñez, José", "1", "", "", "A"],
                ["Smith, Sam", "2", "", "", "A"],
                ["Smith, Sam", "3", "", "", "B"],
            ],
        )
    )
    result = canvas_import(
        roster_,
        [
            GradedEntry("x.ipynb", (Submitter("josé  NÚÑEZ"),), 5.0),
            GradedEntry("y.ipynb", (Submitter("Sam Smith"),), 6.0),
        ],
        10.0,
    )
    assert result.problems == ["y.ipynb: Sam Smith matches several students"]
    assert '"Núñez, José",1,,,A,5' in result.text


# ---- written answers not scored yet ----------------------------------------------------------


def partly_scored(tmp_path: Path, late: bool = False) -> Path:
    """The class with submission_1001 fully scored, submission_1002 scored but for Q5.uses, and
    submission_1003 not scored at all."""
    out = graded_class(tmp_path, late=late, scored=False)

    def score(file: str, qid: str) -> str:
        if file.startswith("submission_1001"):
            return "1"
        return "1" if file.startswith("submission_1002") and qid != "Q5.uses" else ""

    score_answers(out, score)
    return out


def test_unscored_written_answers_stop_both_lms_files_and_are_named_with_their_pages(
    tmp_path, capsys
):
    from lab3 import LAB

    from grader.answers import manual
    from grader.answers.pages import answer_key

    out = partly_scored(tmp_path)
    capsys.readouterr()
    canvas, moodle = tmp_path / "canvas.csv", tmp_path / "moodle.csv"
    code = gradebook_cli.main(
        [str(out), "--canvas", str(roster(tmp_path)), str(canvas), "--moodle", str(moodle)]
    )
    assert code == 1
    assert not canvas.exists() and not moodle.exists()  # nothing written
    err = capsys.readouterr().err
    assert "2 of 3 submissions still have written answers not scored (5 answers)" in err
    key = answer_key("submission_1002/lab3.ipynb", LAB)
    assert f"submission_1002/lab3.ipynb (key {key}): Q5.uses (not found)\n" in err
    every = ", ".join(f"{q} (not found)" for q in manual.scored_ids(LAB))
    assert (
        f"submission_1003/lab3.ipynb (key {answer_key('submission_1003/lab3.ipynb', LAB)}): {every}"
        in err
    )
    assert "submission_1001" not in err  # fully scored: not named
    assert str(out / "answers" / "Q5.uses.html") in err  # the page to read it on
    assert "--allow-unscored" in err and "not written" in err


def test_allow_unscored_uploads_the_automatic_part_only_and_says_so(tmp_path, capsys):
    out = partly_scored(tmp_path, late=True)
    capsys.readouterr()
    canvas, moodle = tmp_path / "canvas.csv", tmp_path / "moodle.csv"
    argv = [str(out), "--canvas", str(roster(tmp_path)), str(canvas), "--moodle", str(moodle)]
    assert gradebook_cli.main([*argv, "--allow-unscored"]) == 0
    err = capsys.readouterr().err
    assert "2 of 3 submissions still have written answers not scored" in err  # still told
    assert f"--allow-unscored: {canvas} holds the automatic part only" in err
    assert "less the late penalty" in err
    by_name = {row[0]: row for row in csv_rows(canvas)[2:]}
    # Every row the automatic part, the fully scored submission's too (one rule for the file)
    assert float(by_name["Ångström, Zoë"][-1]) == pytest.approx(max_score())
    assert float(by_name["Núñez, José"][-1]) == pytest.approx(max_score())
    # two days late: the penalty is the total's (automatic plus written maximum), as in `final`
    assert float(by_name["O'Brien, Siobhán"][-1]) == pytest.approx(max_score() - 0.2 * full())
    by_email = {row[0]: row for row in csv_rows(moodle)[1:]}
    assert float(by_email["zoe@example.edu"][-1]) == pytest.approx(max_score())


def test_once_every_answer_is_scored_the_files_carry_the_final_score_again(tmp_path, capsys):
    out = partly_scored(tmp_path)
    score_answers(out, lambda file, qid: "0.5")
    capsys.readouterr()
    target = tmp_path / "moodle.csv"
    assert gradebook_cli.main([str(out), "--moodle", str(target)]) == 0
    assert "not scored" not in capsys.readouterr().err
    by_email = {row[0]: row for row in csv_rows(target)[1:]}
    assert float(by_email["zoe@example.edu"][-1]) == pytest.approx(max_score() + 2.0)


def test_the_gradebook_says_which_written_answers_are_not_scored_yet(tmp_path):
    out = partly_scored(tmp_path)
    with (out / "gradebook.csv").open(encoding="utf-8", newline="") as source:
        comment = {row["file"]: row["comment"] for row in csv.DictReader(source)}
    assert comment["submission_1001/lab3.ipynb"] == ""
    assert comment["submission_1002/lab3.ipynb"] == "not scored yet: Q5.uses"
    assert comment["submission_1003/lab3.ipynb"] == "not scored yet"
