"""course.toml and the late policy: the due date in its time zone, the grace period, a penalty a
day as a share of the maximum (a started day counts), zero past the last day, per-student
extensions; and `batch --course`: each report gains `student` and `late`, its feedback says the
penalty and why, and the gradebook gains submitted_at, late_days, penalty and final, unchanged by
a resumed batch. Every check of the file fails, with the file and key named, on wrong input."""

from __future__ import annotations

import csv
import json
import os
from dataclasses import replace
from datetime import datetime, timedelta
from pathlib import Path
from zoneinfo import ZoneInfo

import pytest
from answer_fakes import run, submission
from lab3 import max_score

from grader.batch.stamp import CourseContext
from grader.course import CourseError, late_verdict, load_course
from grader.model import results
from grader.model.results import Submitter

LONDON = ZoneInfo("Europe/London")


def written_max() -> float:
    from lab3 import LAB

    from grader.answers import manual

    return sum(manual.points_of(LAB).values())


COURSE = """\
[due]
at = "2026-12-12T23:59:00"
timezone = "Europe/London"
grace_minutes = 15
[late]
penalty_per_day = 0.10
max_days = 5
"""


def course(tmp_path: Path, text: str = COURSE, **files: str) -> Path:
    for name, content in files.items():
        (tmp_path / name.replace("_csv", ".csv")).write_text(content, encoding="utf-8")
    path = tmp_path / "course.toml"
    path.write_text(text, encoding="utf-8")
    return path


def at(text: str) -> datetime:
    return datetime.fromisoformat(text).replace(tzinfo=LONDON)


@pytest.fixture
def policy(tmp_path):
    return load_course(course(tmp_path))


def test_the_course_file_is_read_in_its_time_zone(policy):
    assert policy.due == at("2026-12-12T23:59:00")
    assert policy.due.utcoffset() == timedelta(0)  # London in December
    assert policy.grace == timedelta(minutes=15)
    assert (policy.penalty_per_day, policy.max_days) == (0.10, 5)


@pytest.mark.parametrize(
    "submitted, days, penalty, final",
    [
        ("2026-12-12T23:58:00", 0, 0.0, 9.0),  # on time
        ("2026-12-13T00:14:00", 0, 0.0, 9.0),  # within the grace
        ("2026-12-13T00:14:01", 1, 1.0, 8.0),  # one second past the grace: a started day
        ("2026-12-14T00:14:00", 1, 1.0, 8.0),  # exactly a day past
        ("2026-12-14T00:15:00", 2, 2.0, 7.0),
        ("2026-12-18T00:00:00", 5, 5.0, 4.0),  # the last day with points
        ("2026-12-18T00:15:00", 6, 9.0, 0.0),  # past max_days: 0
    ],
)
def test_days_late_count_after_the_grace_and_a_started_day_counts(
    policy, submitted, days, penalty, final
):
    late = late_verdict(policy, at(submitted), 9.0, 10.0)
    assert (late.days, late.penalty, late.final_score) == (days, penalty, final)
    assert late.zeroed == (days > 5)
    if days:
        assert "a started day counts as a whole day" in late.why


def test_the_penalty_never_takes_the_score_below_zero(policy):
    late = late_verdict(policy, at("2026-12-16T12:00:00"), 2.0, 10.0)  # 4 days: 4 points off
    assert (late.days, late.penalty, late.final_score) == (4, 2.0, 0.0)
    assert "capped at the score" in late.why


def test_the_penalty_is_a_share_of_the_total_by_default_written_answers_included(tmp_path):
    total = load_course(course(tmp_path))
    assert total.penalty_of == "total"
    late = late_verdict(total, at("2026-12-14T09:00:00"), 9.0, 10.0, written_max=4.0)  # 2 days
    assert (late.days, late.penalty, late.final_score) == (2, 2.8, 6.2)
    assert "10% a day of the total 14 (the automatic 10 and the written answers' 4)" in late.why
    # Off the total, not capped at the automatic score: the written scores are still to come
    heavy = late_verdict(total, at("2026-12-16T12:00:00"), 2.0, 10.0, written_max=4.0)  # 4 days
    assert (heavy.penalty, heavy.final_score) == (5.6, 0.0)
    automatic = load_course(course(tmp_path, COURSE + 'penalty_of = "automatic"\n'))
    late = late_verdict(automatic, at("2026-12-14T09:00:00"), 9.0, 10.0, written_max=4.0)
    assert (late.days, late.penalty, late.final_score) == (2, 2.0, 7.0)
    assert "10% a day of the automatic maximum 10" in late.why
    assert "written answers' scores are not penalised" in late.why


def test_the_gradebook_s_final_takes_the_penalty_off_the_automatic_and_written_scores():
    from grader.course.columns import course_cells

    two = (results.QuestionResult("Q2", (results.TestResult("t", 2.0, 2.0, "passed"),)),)
    graded = results.GradingResults("a.ipynb", two, results.ExecutionResult("ok", 1.0))
    late = results.LateInfo(4, 5.6, 0.0, "")
    assert course_cells(replace(graded, late=late), 4.0)["final"] == "0.4"  # 6 - 5.6
    capped = results.LateInfo(4, 2.0, 0.0, "")  # "automatic"
    assert course_cells(replace(graded, late=capped), 4.0)["final"] == "4"


def test_a_time_with_another_offset_is_compared_as_the_same_instant(policy):
    new_york = datetime(2026, 12, 12, 19, 10, tzinfo=ZoneInfo("America/New_York"))  # 00:10 UK
    assert late_verdict(policy, new_york, 9.0, 10.0).days == 0


def test_no_known_time_is_said_plainly_not_taken_as_on_time(policy):
    late = late_verdict(policy, None, 9.0, 10.0)
    assert late.days is None and late.penalty == 0.0
    assert "no submission time is known" in late.why


def test_an_extension_moves_the_due_date_for_that_student_and_a_group_gets_the_latest(tmp_path):
    extensions = "student,due\n20260001,2026-12-15T23:59:00\nbob@example.edu,2026-12-14T12:00:00\n"
    policy = load_course(course(tmp_path, COURSE + 'extensions = "ext.csv"\n', ext_csv=extensions))
    ana = Submitter("Ana", "20260001", "ana@example.edu")
    bob = Submitter("Bob", "20260002", "BOB@example.edu")
    other = Submitter("Carl", "20260003", "carl@example.edu")
    when = at("2026-12-14T20:00:00")
    assert late_verdict(policy, when, 9.0, 10.0, (ana,)).days == 0
    assert "extended for Ana" in late_verdict(policy, when, 9.0, 10.0, (ana,)).why
    assert late_verdict(policy, when, 9.0, 10.0, (bob,)).days == 1  # his ends 12:00
    assert late_verdict(policy, when, 9.0, 10.0, (other,)).days == 2
    assert late_verdict(policy, when, 9.0, 10.0, (other, ana)).days == 0


@pytest.mark.parametrize(
    "text, files, message",
    [
        ("[due\nat = 1", {}, "not valid TOML"),
        (COURSE.replace("Europe/London", "Europe/Lundon"), {}, "'Europe/Lundon' is not a known"),
        (COURSE.replace("2026-12-12T23:59:00", "12/12/2026 23:59"), {}, "not an ISO 8601"),
        (COURSE.replace("0.10", "10"), {}, "penalty_per_day must be from 0 to 1"),
        (COURSE.replace('"2026-12-12T23:59:00"', "2026-12-12T23:59:00"), {}, None),  # TOML time
        (COURSE.replace("max_days = 5", "max_days = 2.5"), {}, "max_days must be a whole number"),
        (COURSE.replace("grace_minutes = 15", "grace_minutes = -1"), {}, "grace_minutes must be"),
        (COURSE.replace("grace_minutes", "grace_minute"), {}, "unknown key(s) grace_minute"),
        (COURSE.replace("[late]", "[lates]"), {}, "unknown table(s) lates"),
        (COURSE + 'penalty_of = "written"\n', {}, 'penalty_of must be "total"'),
        (COURSE + "penalty_of = 1\n", {}, "not 1"),
        ('[due]\nat = "2026-12-12T23:59:00"\ntimezone = "UTC"\n', {}, "missing the [late]"),
        (COURSE + 'extensions = "missing.csv"\n', {}, "missing.csv does not exist"),
        (
            COURSE + 'extensions = "ext.csv"\n',
            {"ext_csv": "student,due\nana,next friday\n"},
            "ext.csv line 2 (due): 'next friday' is not an ISO 8601 time",
        ),
        (
            COURSE + 'extensions = "ext.csv"\n',
            {"ext_csv": "name,until\nana,2026-12-13T00:00:00\n"},
            "the header must name student, due",
        ),
        (
            COURSE + 'extensions = "ext.csv"\n',
            {"ext_csv": "student,due\nana,2026-12-13T00:00\nAna,2026-12-14T00:00\n"},
            "line 3: Ana has a second extension",
        ),
        (
            COURSE + '[submissions]\nmanifest = "m.csv"\n',
            {"m_csv": "file,submitted_at\na.ipynb,yesterday\n"},
            "m.csv line 2 (submitted_at)",
        ),
    ],
)
def test_a_course_file_that_does_not_fit_is_named_with_its_key(tmp_path, text, files, message):
    path = course(tmp_path, text, **files)
    if message is None:
        assert load_course(path).due == at("2026-12-12T23:59:00")
        return
    with pytest.raises(CourseError) as error:
        load_course(path)
    assert message in str(error.value)
    assert str(tmp_path) in str(error.value)


def test_a_missing_course_file_is_a_usage_error_not_a_traceback(tmp_path, capsys):
    from grader.cli import batch as batch_cli

    (tmp_path / "in").mkdir()
    submission(tmp_path / "in" / "a.ipynb", {})
    code = batch_cli.main(
        [
            str(tmp_path / "in"),
            "--out",
            str(tmp_path / "out"),
            "--course",
            str(tmp_path / "no.toml"),
        ]
    )
    assert code == 2
    assert "no such course file" in capsys.readouterr().err


# ---- batch --course, on reports the fake worker writes ----------------------------------------


def rows(out: Path) -> dict[str, dict[str, str]]:
    with (out / "gradebook.csv").open(encoding="utf-8", newline="") as source:
        return {row["file"]: row for row in csv.DictReader(source)}


def report(out: Path, name: str) -> dict:
    (path,) = [p for p in out.glob(f"{name}-*.json") if p.name.count(".") == 1]
    return json.loads(path.read_text(encoding="utf-8"))


def page(out: Path, name: str, suffix: str) -> str:
    (path,) = out.glob(f"{name}-*{suffix}")
    return path.read_text(encoding="utf-8")


@pytest.fixture
def late_class(tmp_path):
    """Three submissions: on time, two days late (from the manifest), and one with no time."""
    folder = tmp_path / "in"
    for name in ("ontime", "late", "untimed"):
        submission(folder / f"{name}.ipynb", {})
    manifest = (
        "file,submitted_at,name,id,email\n"
        'ontime.ipynb,2026-12-12T22:00:00,"O\'Brien, Siobhán",20260001,sio@example.edu\n'
        "late.ipynb,2026-12-14T09:00:00,Zoë Ångström,20260002,zoe@example.edu\n"
    )
    path = course(
        tmp_path, COURSE + '[submissions]\nmanifest = "manifest.csv"\n', manifest_csv=manifest
    )
    return folder, CourseContext(load_course(path)), tmp_path / "out"


def test_batch_with_a_course_stamps_reports_feedback_and_gradebook(late_class):
    folder, context, out = late_class
    summary = run(folder, out, course=context)
    top = max_score()
    late = report(out, "late")
    assert late["student"]["name"] == "Zoë Ångström"
    assert late["student"]["submitted_at"] == "2026-12-14T09:00:00+00:00"
    assert late["student"]["time_source"] == "manifest"
    assert late["late"]["days"] == 2
    total = top + written_max()  # the default base: the total, written answers included
    assert late["late"]["penalty"] == pytest.approx(0.2 * total)
    assert late["late"]["final_score"] == pytest.approx(late["score"] - 0.2 * total)
    assert "2 days late" in late["late"]["why"]
    assert f"10% a day of the total {total:g}" in late["late"]["why"]
    assert report(out, "ontime")["late"]["days"] == 0
    book = rows(out)
    assert book["late.ipynb"]["late_days"] == "2"
    assert float(book["late.ipynb"]["final"]) == pytest.approx(top - 0.2 * total)
    assert book["ontime.ipynb"]["student"] == "O'Brien, Siobhán"
    assert book["untimed.ipynb"]["late_days"] == "unknown"
    assert book["untimed.ipynb"]["final"] == ""
    assert any("no submission time known" in n and "untimed.ipynb" in n for n in summary.notes)
    for suffix in (".md", ".html"):
        text = page(out, "late", suffix)
        assert "Late penalty" in text and "2 days late" in text
        assert f"of the total {total:g}" in text  # the feedback states the base
        assert "Zoë Ångström" in text
    assert "No submission time is known" in page(out, "untimed", ".html")


def test_a_resumed_batch_rewrites_nothing_and_gives_the_same_gradebook(late_class):
    folder, context, out = late_class
    run(folder, out, course=context)
    before = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in out.glob("*-??????????.json")}
    book = (out / "gradebook.csv").read_bytes()
    summary = run(folder, out, course=context)
    assert summary.count("skipped") == 3
    after = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in out.glob("*-??????????.json")}
    assert after == before
    assert (out / "gradebook.csv").read_bytes() == book


def test_a_file_s_time_is_used_only_with_the_flag_and_then_said_in_every_report(late_class):
    folder, context, out = late_class
    stamp = at("2026-12-13T10:00:00").timestamp()
    os.utime(folder / "untimed.ipynb", (stamp, stamp))
    run(folder, out, course=context)
    assert report(out, "untimed")["late"]["days"] is None  # no flag: mtime never used
    flagged = CourseContext(context.policy, None, times_from_mtime=True)
    run(folder, out, course=flagged)
    untimed = report(out, "untimed")
    assert untimed["student"]["time_source"] == "mtime"
    assert untimed["late"]["days"] == 1
    assert "modification time" in untimed["late"]["why"]
    assert "--submitted-from-mtime" in page(out, "untimed", ".html")
    assert report(out, "late")["student"]["time_source"] == "manifest"  # the manifest comes first


def test_rewriting_the_gradebook_from_the_reports_keeps_the_late_columns(late_class):
    from grader.cli import gradebook as gradebook_cli

    folder, context, out = late_class
    run(folder, out, course=context)
    before = rows(out)
    (out / "gradebook.csv").unlink()
    assert gradebook_cli.main([str(out)]) == 0  # what `merge` does too: the rows from reports
    assert rows(out) == before
    assert before["late.ipynb"]["penalty"] != ""


def test_restating_a_page_keeps_its_body_and_names_the_student():
    from answer_fakes import results

    from grader.model.results import StudentInfo
    from grader.reports.html import feedback_html, restated_page

    plain = results("submission_7/lab3.ipynb", {})
    page = feedback_html(plain).replace("</body>", "<figure>the rollout</figure></body>")
    student = StudentInfo((Submitter("Zoë <b>Ångström</b>", "1", ""),), "2026-12-12T10:00:00+00:00")
    restated = restated_page(page, replace(plain, student=student))
    assert "<figure>the rollout</figure>" in restated
    assert "feedback: submission_7/lab3.ipynb (Zoë &lt;b&gt;Ångström&lt;/b&gt;)</title>" in restated
    assert "Submitted at: 2026-12-12T10:00:00+00:00." in restated
    assert restated_page("<html>no marks</html>", plain) is None


def test_a_class_graded_in_shards_and_merged_keeps_the_late_columns(late_class):
    from answer_fakes import fake_command

    from grader.batch import BatchConfig, discover, run_batch
    from grader.batch.shards import Shard, write_record
    from grader.cli import merge as merge_cli

    folder, context, out = late_class
    run(folder, out / "single", course=context)
    merged = out / "sharded"
    subs = discover(str(folder))
    for k in range(2):
        shard = Shard(k, 2)
        owned = [s for s in subs if shard.owns(s)]
        config = BatchConfig(
            out=shard.folder(merged), command=fake_command, progress=False, course=context
        )
        shard.folder(merged).mkdir(parents=True)
        run_batch(owned, config)
        write_record(shard, merged, owned, finished=True)
    assert merge_cli.main([str(merged)]) == 0
    late_columns = ("student", "submitted_at", "late_days", "penalty", "final")
    single, joined = rows(out / "single"), rows(merged)
    assert sorted(joined) == sorted(single)
    for file, row in single.items():
        assert {c: joined[file][c] for c in late_columns} == {c: row[c] for c in late_columns}
    assert report(merged, "late")["late"]["days"] == 2
