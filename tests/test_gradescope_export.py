"""A Gradescope "Export Submissions" folder or zip as `batch`'s input: one `submission_<id>/`
folder per submission and `submission_metadata.yml` at its root (Ruby-style symbol keys, groups
of several submitters). The fixture follows the export's documented shape (Gradescope's help
center, "Exporting Submission Data", and its autograder docs' submission metadata: `created_at`,
the submitters' `name`, `sid`, `email`; several for a group). Reports, feedback and gradebook
carry the students; a zip that would write outside its folder is refused."""

from __future__ import annotations

import csv
import json
import zipfile
from pathlib import Path

import pytest
from answer_fakes import run, submission

from grader.batch import discover
from grader.batch.stamp import CourseContext
from grader.cli import batch as batch_cli
from grader.course import CourseError, load_course
from grader.course.gradescope_export import (
    EXTRACTED,
    METADATA,
    extract_zip,
    parse_metadata,
    prepare_input,
)

# As an export writes it: symbol keys, quoted sids, a Ruby time with nanoseconds and an offset,
# a `...` document end between entries (seen in real exports), a group of three.
METADATA_TEXT = """\
---
submission_1001:
  :submitters:
  - :name: Zoë Ångström
    :sid: '20260001'
    :email: zoe@example.edu
  :created_at: 2026-12-12 23:58:10.123456000 +00:00
  :score: 0.0
...
---
submission_1002:
  :submitters:
  - :name: O'Brien, Siobhán
    :sid: '20260002'
    :email: siobhan@example.edu
  - :name: "Jean \\"JJ\\" Dupont-Lefèvre"
    :sid: '20260003'
    :email: jj@example.edu
  - :name: 李小龍
    :sid: '20260004'
    :email: li@example.edu
  :created_at: 2026-12-13 09:30:00.000000000 -05:00
submission_1003:
  :submitters:
  - :name: Núñez, José
    :sid: '20260005'
    :email: jose@example.edu
  :created_at: 2026-12-11 12:00:00.000000000 +00:00
"""


def export(root: Path, metadata: str = METADATA_TEXT) -> Path:
    for folder in ("submission_1001", "submission_1002", "submission_1003"):
        submission(root / folder / "lab3.ipynb", {})
    (root / METADATA).write_text(metadata, encoding="utf-8")
    return root


def zipped(folder: Path, target: Path, extra: dict[str, str] | None = None) -> Path:
    with zipfile.ZipFile(target, "w") as archive:
        for path in sorted(folder.rglob("*")):
            if path.is_file():
                archive.write(path, f"assignment_77_export/{path.relative_to(folder).as_posix()}")
        for name, text in (extra or {}).items():
            archive.writestr(name, text)
    return target


def test_the_metadata_is_read_with_its_symbol_keys_groups_and_times():
    entries = parse_metadata(METADATA_TEXT)
    assert sorted(entries) == ["submission_1001", "submission_1002", "submission_1003"]
    group = entries["submission_1002"]
    assert [p.name for p in group.submitters] == [
        "O'Brien, Siobhán",
        'Jean "JJ" Dupont-Lefèvre',
        "李小龍",
    ]
    assert [p.id for p in group.submitters] == ["20260002", "20260003", "20260004"]
    assert group.created_at.isoformat() == "2026-12-13T09:30:00-05:00"
    assert entries["submission_1001"].created_at.isoformat() == "2026-12-12T23:58:10.123456+00:00"


@pytest.mark.parametrize(
    "text, message",
    [
        ("submission_1: [unclosed\n", "not valid YAML"),
        ("- submission_1\n- submission_2\n", "found a list"),
        ("submission_1:\n  :created_at: 2026-12-12 23:58:00\n", "no :submitters: list"),
        ("submission_1:\n  :submitters:\n  - :score: 1\n", "no :name:, :sid: or :email:"),
        (
            "submission_1:\n  :submitters:\n  - :name: A\n  :created_at: last tuesday\n",
            "is not a time",
        ),
    ],
)
def test_metadata_that_does_not_fit_is_named(text, message):
    with pytest.raises(CourseError, match=message):
        parse_metadata(text, "x/submission_metadata.yml")


def book(out: Path) -> dict[str, dict[str, str]]:
    with (out / "gradebook.csv").open(encoding="utf-8", newline="") as source:
        return {row["file"]: row for row in csv.DictReader(source)}


def reports(out: Path) -> dict[str, dict]:
    found = {}
    for path in out.glob("*-??????????.json"):
        data = json.loads(path.read_text(encoding="utf-8"))
        found[data["submission"]] = (data, path)
    return found


def test_an_export_folder_gives_names_ids_and_each_page_names_its_folder(tmp_path):
    root, out = export(tmp_path / "export"), tmp_path / "out"
    prepared = prepare_input(str(root), out)
    assert prepared.export is not None
    run(Path(prepared.target), out, course=CourseContext(export=prepared.export))
    rows = book(out)
    assert sorted(rows) == [f"submission_100{i}/lab3.ipynb" for i in (1, 2, 3)]
    group = rows["submission_1002/lab3.ipynb"]
    assert group["student"] == 'O\'Brien, Siobhán; Jean "JJ" Dupont-Lefèvre; 李小龍'
    assert group["student_id"] == "20260002; 20260003; 20260004"
    assert rows["submission_1001/lab3.ipynb"]["submitted_at"] == "2026-12-12T23:58:10.123456+00:00"
    assert "late_days" not in group  # no course file: no late policy
    data, path = reports(out)["submission_1003/lab3.ipynb"]
    assert data["student"]["name"] == "Núñez, José"
    assert data["student"]["time_source"] == "gradescope"
    page = path.with_suffix(".html").read_text(encoding="utf-8")
    assert "<title>Lab 3 feedback: submission_1003/lab3.ipynb (Núñez, José)</title>" in page
    markdown = path.with_suffix(".md").read_text(encoding="utf-8")
    assert markdown.startswith("# Lab 3 feedback: submission_1003/lab3.ipynb (Núñez, José)")
    quoted = reports(out)["submission_1002/lab3.ipynb"][1].with_suffix(".html")
    assert "Jean &quot;JJ&quot; Dupont-Lefèvre" in quoted.read_text(encoding="utf-8")


def test_the_export_s_times_meet_the_late_policy(tmp_path):
    root, out = export(tmp_path / "export"), tmp_path / "out"
    course = tmp_path / "course.toml"
    course.write_text(
        '[due]\nat = "2026-12-12T23:59:00"\ntimezone = "Europe/London"\ngrace_minutes = 15\n'
        "[late]\npenalty_per_day = 0.1\nmax_days = 5\n",
        encoding="utf-8",
    )
    prepared = prepare_input(str(root), out)
    run(Path(prepared.target), out, course=CourseContext(load_course(course), prepared.export))
    rows = book(out)
    assert rows["submission_1001/lab3.ipynb"]["late_days"] == "0"  # 23:58:10, before the due
    assert rows["submission_1003/lab3.ipynb"]["late_days"] == "0"
    # 09:30 in New York is 14:30 in London: 14 h 16 min past the grace, a started day.
    group = rows["submission_1002/lab3.ipynb"]
    assert group["late_days"] == "1"
    # 10% of the total (the automatic maximum plus the written answers', 4) for the day
    total = float(group["max"]) + float(group["written_max"])
    assert float(group["final"]) == pytest.approx(float(group["total"]) - 0.1 * total)


def test_a_zip_export_is_extracted_under_the_output_and_graded_alike(tmp_path):
    root, out = export(tmp_path / "export"), tmp_path / "out"
    archive = zipped(root, tmp_path / "export.zip")
    prepared = prepare_input(str(archive), out)
    assert Path(prepared.target).is_relative_to(out / EXTRACTED)
    assert prepared.export is not None and len(prepared.export.entries) == 3
    found = [s.relative for s in discover(prepared.target)]
    assert found == [f"submission_100{i}/lab3.ipynb" for i in (1, 2, 3)]
    again = prepare_input(str(archive), out)  # a resumed batch: the same folder, not re-extracted
    assert again.target == prepared.target


@pytest.mark.parametrize(
    "member",
    ["../escaped.txt", "assignment_77_export/../../escaped.txt", "/tmp/absolute.txt"],
)
def test_a_zip_whose_members_would_land_outside_is_refused(tmp_path, member):
    root = export(tmp_path / "export")
    archive = zipped(root, tmp_path / "export.zip", {member: "gotcha"})
    with pytest.raises(CourseError, match="would be written outside"):
        extract_zip(archive, tmp_path / "out")
    assert not (tmp_path / "escaped.txt").exists()
    assert not (tmp_path / "out" / EXTRACTED).exists()


def test_a_zip_with_a_link_is_refused(tmp_path):
    archive = tmp_path / "export.zip"
    with zipfile.ZipFile(archive, "w") as target:
        info = zipfile.ZipInfo("submission_1/lab3.ipynb")
        info.external_attr = 0o120777 << 16  # a symbolic link
        target.writestr(info, "/etc/passwd")
        target.writestr(METADATA, METADATA_TEXT)
    with pytest.raises(CourseError, match="links"):
        extract_zip(archive, tmp_path / "out")


def test_a_zip_that_is_not_an_export_or_not_a_zip_is_a_usage_error(tmp_path, capsys):
    plain = tmp_path / "plain.zip"
    with zipfile.ZipFile(plain, "w") as target:
        target.writestr("a/lab3.ipynb", "{}")
    broken = tmp_path / "broken.zip"
    broken.write_bytes(b"PK not really")
    for path, message in ((plain, "not a Gradescope export"), (broken, "not a zip file")):
        code = batch_cli.main([str(path), "--out", str(tmp_path / "out")])
        assert code == 2
        assert message in capsys.readouterr().err


def test_folders_and_notebooks_the_metadata_does_not_match_are_named(tmp_path):
    root = export(tmp_path / "export")
    submission(root / "submission_9999" / "lab3.ipynb", {})  # not in the metadata
    (root / METADATA).write_text(
        METADATA_TEXT + "submission_2000:\n  :submitters:\n  - :name: Nobody\n", encoding="utf-8"
    )
    out = tmp_path / "out"
    prepared = prepare_input(str(root), out)
    summary = run(Path(prepared.target), out, course=CourseContext(export=prepared.export))
    notes = "\n".join(summary.notes)
    assert "not in the export's metadata (no student known): submission_9999/lab3.ipynb" in notes
    assert "export folders with no notebook (nothing graded): submission_2000" in notes
    assert book(out)["submission_9999/lab3.ipynb"]["student"] == ""


@pytest.mark.kernel
def test_from_a_gradescope_zip_to_a_canvas_upload_with_real_kernels(tmp_path):
    """The guide's three commands, on a zip of two solution notebooks (one a group's, late)."""
    import shutil
    import subprocess
    import sys

    repo = Path(__file__).resolve().parents[1]
    root = tmp_path / "export"
    for folder in ("submission_1001", "submission_1002"):
        (root / folder).mkdir(parents=True)
        shutil.copy(repo / "solutions" / "lab3_solution.ipynb", root / folder / "lab3.ipynb")
    (root / METADATA).write_text(
        METADATA_TEXT[: METADATA_TEXT.index("submission_1003:")], encoding="utf-8"
    )
    archive = zipped(root, tmp_path / "gradescope-export.zip")
    (tmp_path / "course.toml").write_text(
        '[due]\nat = "2026-12-12T23:59:00"\ntimezone = "Europe/London"\ngrace_minutes = 15\n'
        "[late]\npenalty_per_day = 0.1\nmax_days = 5\n",
        encoding="utf-8",
    )
    roster = tmp_path / "canvas.csv"
    roster.write_text(
        "Student,ID,SIS User ID,SIS Login ID,Section,Lab 3 (9),Current Score\n"
        "    Points Possible,,,,,10,(read only)\n"
        '"Ångström, Zoë",1,20260001,zoe,A,,\n"O\'Brien, Siobhán",2,20260002,siobhan,A,,\n'
        '"Dupont-Lefèvre, Jean ""JJ""",3,20260003,jj,B,,\n"李, 小龍",4,20260004,li,B,,\n',
        encoding="utf-8",
    )

    def grader(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-m", "grader", *args],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=900,
        )

    done = grader("batch", archive.name, "--out", "graded", "--course", "course.toml", "-j", "2")
    assert done.returncode == 0, done.stderr
    rows = book(tmp_path / "graded")
    group = rows["submission_1002/lab3.ipynb"]
    assert group["late_days"] == "1" and float(group["penalty"]) > 0
    assert rows["submission_1001/lab3.ipynb"]["late_days"] == "0"
    data, path = reports(tmp_path / "graded")["submission_1002/lab3.ipynb"]
    assert "1 day late" in data["late"]["why"]
    page = path.with_suffix(".html").read_text(encoding="utf-8")
    assert "Late penalty" in page and "<figure>" in page  # the rollout figure kept
    done = grader("gradebook", "graded", "--canvas", "canvas.csv", "canvas-import.csv")
    assert done.returncode == 1, done.stderr  # the written answers are not scored yet
    assert "written answers not scored" in done.stderr
    assert not (tmp_path / "canvas-import.csv").exists()
    done = grader(
        "gradebook", "graded", "--canvas", "canvas.csv", "canvas-import.csv", "--allow-unscored"
    )
    assert done.returncode == 0, done.stderr
    assert "holds the automatic part only" in done.stderr
    upload = csv_rows_of(tmp_path / "canvas-import.csv")
    assert upload[1][0] == "Points Possible"
    assert {row[0]: row[-1] for row in upload[2:]}["李, 小龍"] == group["final"]


def csv_rows_of(path: Path) -> list[list[str]]:
    with path.open(encoding="utf-8", newline="") as source:
        return list(csv.reader(source))
