"""manual-scores.csv and `python -m grader gradebook`: the TA's scores of written answers merged into
gradebook.csv; every row that does not fit is a one-line error naming it, and changes nothing."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import pytest
from answer_fakes import run, submission
from lab3 import LAB, max_score

from grader.answers import manual
from grader.answers.pages import answer_key
from grader.batch import gradebook_columns
from grader.cli import gradebook as gradebook_cli
from grader.cli import main as grader_main

SCORED = ("Q5.believable", "Q5.p_random", "Q5.uses", "Q6.best_loss")
FILES = ("alice/lab3.ipynb", "bob/lab3.ipynb", "carol.ipynb")


@pytest.fixture
def graded(tmp_path) -> Path:
    folder, out = tmp_path / "in", tmp_path / "graded"
    for name in FILES:
        submission(folder / name, {"Q5.believable": f"{name} says yes"})
    assert run(folder, out, jobs=2).count("graded") == 3
    return out


def rows_of(path: Path) -> list[dict[str, str]]:
    with path.open(encoding="utf-8", newline="") as source:
        return list(csv.DictReader(source))


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def fill(path: Path, scores: dict[str, dict[str, str]]) -> None:
    """Type scores into manual-scores.csv as a TA would: file -> {column: value}."""
    rows = rows_of(path)
    for row in rows:
        row.update(scores.get(row["file"], {}))
    sink = io.StringIO()
    writer = csv.DictWriter(sink, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    path.write_text(sink.getvalue(), encoding="utf-8")


def gradebook(graded: Path, *args: str) -> int:
    return gradebook_cli.main([str(graded), *args])


def test_batch_writes_manual_scores_with_the_pages_keys(graded):
    path = graded / manual.MANUAL
    rows = rows_of(path)
    # Ext.* are not scored; the last two columns are the batch's (what a score is for, and stale)
    assert list(rows[0]) == ["key", "file", *SCORED, "comment", "answer_digests", "stale"]
    assert sorted(r["file"] for r in rows) == sorted(FILES)
    assert [r["key"] for r in rows] == sorted(r["key"] for r in rows)  # found by key
    for row in rows:
        assert row["key"] == answer_key(row["file"], LAB)
        assert all(row[q] == "" for q in SCORED) and row["comment"] == row["stale"] == ""
        assert [d.split(":")[0] for d in row["answer_digests"].split()] == list(SCORED)
        page = (graded / "answers" / "Q5.believable.html").read_text(encoding="utf-8")
        assert f'<span class="key">{row["key"]}</span>' in page
    book = rows_of(graded / "gradebook.csv")
    assert list(book[0]) == list(gradebook_columns(LAB))
    assert all(r["written"] == "" and r["written_max"] == "4" for r in book)


def test_a_ta_s_scores_survive_a_rerun_and_new_submissions_get_rows(graded, tmp_path):
    path = graded / manual.MANUAL
    fill(path, {"bob/lab3.ipynb": {"Q5.believable": "1", "comment": "good"}})
    typed = path.read_bytes()
    submission(tmp_path / "in" / "dave.ipynb", {})
    run(tmp_path / "in", graded, force=True)
    after = path.read_bytes()
    assert after.startswith(typed)  # byte for byte, then one row more
    (new,) = [r for r in rows_of(path) if r["file"] == "dave.ipynb"]
    assert new["key"] == answer_key("dave.ipynb", LAB) and new["Q5.believable"] == ""
    run(tmp_path / "in", graded)
    assert path.read_bytes() == after  # nothing new: untouched


def test_a_merge_fills_the_gradebook_and_a_regrade_keeps_it(graded, tmp_path, capsys):
    path = graded / manual.MANUAL
    fill(
        path,
        {
            "alice/lab3.ipynb": {s: "1" for s in SCORED} | {"comment": "all good"},
            "bob/lab3.ipynb": {"Q5.believable": "0.5", "Q6.best_loss": "0"},
        },
    )
    assert gradebook(graded, "--manual", str(path)) == 0
    assert "merged" in capsys.readouterr().out
    expected = {
        "alice/lab3.ipynb": ("1", "1", "1", "1", "4", "all good"),
        # what is still to score is said in the comment (the TA guide's "not scored yet")
        "bob/lab3.ipynb": ("0.5", "", "", "0", "0.5", "not scored yet: Q5.p_random, Q5.uses"),
        "carol.ipynb": ("", "", "", "", "", "not scored yet"),
    }

    def book() -> dict[str, tuple[str, ...]]:
        rows = rows_of(graded / "gradebook.csv")
        assert all(r["total"] == r["max"] == f"{max_score():g}" for r in rows)  # automatic
        assert all(r["written_max"] == "4" for r in rows)
        return {r["file"]: (*(r[q] for q in SCORED), r["written"], r["comment"]) for r in rows}

    assert book() == expected
    assert (graded / manual.MERGED).is_file()
    # a re-grade rewrites gradebook.csv, with the merged scores
    run(tmp_path / "in", graded, force=True)
    assert book() == expected
    # and so does the verb without --manual
    (graded / "gradebook.csv").unlink()
    assert gradebook(graded) == 0 and book() == expected
    assert grader_main(["gradebook", str(graded)]) == 0 and book() == expected


def test_a_spreadsheet_s_csv_is_read_too(graded):
    """Semicolons, a decimal comma, a BOM and CRLF line ends, as a European spreadsheet saves."""
    path = graded / "from-excel.csv"
    key = answer_key("carol.ipynb", LAB)
    text = f"\ufeffkey;file;{';'.join(SCORED)};comment\r\n{key};carol.ipynb;0,5;;;1;ok\r\n"
    path.write_bytes(text.encode("utf-8"))
    assert gradebook(graded, "--manual", str(path)) == 0
    (row,) = [r for r in rows_of(graded / "gradebook.csv") if r["file"] == "carol.ipynb"]
    assert (row["Q5.believable"], row["Q6.best_loss"], row["written"]) == ("0.5", "1", "1.5")


def _row(file: str, **scores: str) -> str:
    return ",".join([answer_key(file, LAB), file, *(scores.get(q, "") for q in SCORED), ""])


HEADER = ",".join(["key", "file", *SCORED, "comment"])
MISFITS = {
    "unknown row": (
        [HEADER, _row("alice/lab3.ipynb"), _row("mallory.ipynb", **{"Q5.uses": "1"})],
        "line 3 (mallory.ipynb): no report for this file",
    ),
    "negative": (
        [HEADER, _row("bob/lab3.ipynb", **{"Q5.uses": "-1"})],
        "line 2 (bob/lab3.ipynb): Q5.uses: -1 is negative",
    ),
    "above the points": (
        [HEADER, _row("alice/lab3.ipynb"), _row("bob/lab3.ipynb", **{"Q6.best_loss": "2"})],
        "line 3 (bob/lab3.ipynb): Q6.best_loss: 2 is above its 1 point",
    ),
    "not a number": (
        [HEADER, _row("carol.ipynb", **{"Q5.p_random": "half"})],
        "line 2 (carol.ipynb): Q5.p_random: 'half' is not a number",
    ),
    "not a finite number": (
        [HEADER, _row("carol.ipynb", **{"Q5.p_random": "nan"})],
        "line 2 (carol.ipynb): Q5.p_random: 'nan' is not a number",
    ),
    "duplicate rows": (
        [HEADER, _row("bob/lab3.ipynb"), _row("carol.ipynb"), _row("bob/lab3.ipynb")],
        "line 4 (bob/lab3.ipynb): a second row for this file (the first is line 2)",
    ),
    "missing column": (
        [HEADER.replace(",Q5.uses", ""), "x,bob/lab3.ipynb,1,1,1,"],
        "line 1: missing column Q5.uses (the header must name "
        "file, Q5.believable, Q5.p_random, Q5.uses, Q6.best_loss; "
        "key, comment, answer_digests, stale may be left out)",
    ),
    "a mistyped key": (
        [HEADER, _row("alice/lab3.ipynb").replace(answer_key("alice/lab3.ipynb", LAB), "83tbtd")],
        f"line 2 (alice/lab3.ipynb): key 83tbtd is not this file's (its key is "
        f"{answer_key('alice/lab3.ipynb', LAB)}; no submission has that key)",
    ),
    "another file's key": (
        [
            HEADER,
            _row("carol.ipynb"),
            _row("alice/lab3.ipynb", **{"Q5.uses": "1"}).replace(
                answer_key("alice/lab3.ipynb", LAB), answer_key("bob/lab3.ipynb", LAB)
            ),
        ],
        f"line 3 (alice/lab3.ipynb): key {answer_key('bob/lab3.ipynb', LAB)} is not this "
        f"file's (its key is {answer_key('alice/lab3.ipynb', LAB)}; "
        f"{answer_key('bob/lab3.ipynb', LAB)} is bob/lab3.ipynb's)",
    ),
    "no file column": (
        [HEADER.replace(",file", ",name"), _row("bob/lab3.ipynb")],
        "line 1: missing column file",
    ),
    "empty file cell": (
        [HEADER, ",".join(["abc", "", "1", "", "", "", ""])],
        "line 2 (no file): the file column is empty",
    ),
    "too many cells": (
        [HEADER, _row("carol.ipynb") + ",extra"],
        "line 2 (carol.ipynb): 8 cells, the header has 7",
    ),
}


@pytest.mark.parametrize("case", sorted(MISFITS))
def test_a_row_that_does_not_fit_is_named_and_changes_nothing(graded, tmp_path, capsys, case):
    lines, message = MISFITS[case]
    # a first, good merge: the later failed one must keep it too
    good = tmp_path / "good.csv"
    good.write_text(f"{HEADER}\n{_row('alice/lab3.ipynb', **{'Q5.uses': '1'})}\n")
    assert gradebook(graded, "--manual", str(good)) == 0
    capsys.readouterr()
    path = tmp_path / "manual-scores.csv"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    before = snapshot(graded)
    assert gradebook(graded, "--manual", str(path)) == 1
    err = capsys.readouterr().err
    assert f"{path} {message}" in err, err
    assert "Traceback" not in err
    assert snapshot(graded) == before


def test_a_manual_file_inside_the_graded_folder_is_left_as_typed(graded, capsys):
    path = graded / manual.MANUAL
    fill(path, {"bob/lab3.ipynb": {"Q5.uses": "7"}})
    before = snapshot(graded)
    assert gradebook(graded, "--manual", str(path)) == 1
    assert "(bob/lab3.ipynb): Q5.uses: 7 is above its 1 point" in capsys.readouterr().err
    assert snapshot(graded) == before


def test_a_file_that_is_not_utf8_is_a_clear_error(graded, tmp_path, capsys):
    path = tmp_path / "latin1.csv"
    path.write_bytes(f"{HEADER}\n{_row('carol.ipynb')},Zoë\n".encode("latin-1"))
    before = snapshot(graded)
    assert gradebook(graded, "--manual", str(path)) == 1
    assert "not UTF-8" in capsys.readouterr().err and snapshot(graded) == before


def test_usage_errors(graded, tmp_path, capsys):
    assert gradebook_cli.main([str(tmp_path / "nowhere")]) == 2
    assert "no such folder" in capsys.readouterr().err
    assert gradebook(graded, "--manual", str(tmp_path / "missing.csv")) == 2
    assert "no such file" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert gradebook_cli.main([str(tmp_path / "empty")]) == 2
    assert "no reports" in capsys.readouterr().err
    assert gradebook_cli.main([]) == 2


def test_saved_scores_that_no_longer_fit_are_left_out_not_fatal(graded, tmp_path, capsys):
    """A submission taken out of the class after its scores were merged: the batch goes on."""
    good = tmp_path / "good.csv"
    good.write_text(
        f"{HEADER}\n{_row('alice/lab3.ipynb', **{'Q5.uses': '1'})}\n"
        f"{_row('carol.ipynb', **{'Q5.uses': '0.5'})}\n"
    )
    assert gradebook(graded, "--manual", str(good)) == 0
    (tmp_path / "in" / "carol.ipynb").unlink()
    summary = run(tmp_path / "in", graded)
    assert any("carol.ipynb" in note for note in summary.notes)
    rows = {r["file"]: r for r in rows_of(graded / "gradebook.csv")}
    assert set(rows) == {"alice/lab3.ipynb", "bob/lab3.ipynb"}
    assert rows["alice/lab3.ipynb"]["written"] == "1"


def test_only_file_and_the_scored_columns_are_required(graded):
    """As the guide says: `key` and `comment` may go, and the error never asks for them."""
    path = graded / "no-key-no-comment.csv"
    path.write_text(f"file,{','.join(SCORED)}\ncarol.ipynb,1,,,0.5\n", encoding="utf-8")
    assert gradebook(graded, "--manual", str(path)) == 0
    (row,) = [r for r in rows_of(graded / "gradebook.csv") if r["file"] == "carol.ipynb"]
    assert row["written"] == "1.5"


def test_an_empty_key_is_not_a_mistyped_one(graded):
    path = graded / "keys-left-empty.csv"
    path.write_text(f"{HEADER}\n{_row('bob/lab3.ipynb', **{'Q5.uses': '1'})[6:]}\n")
    assert path.read_text().splitlines()[1].startswith(",bob/lab3.ipynb")
    assert gradebook(graded, "--manual", str(path)) == 0


def stale_cell(graded: Path, file: str) -> str:
    (row,) = [r for r in rows_of(graded / manual.MANUAL) if r["file"] == file]
    return row["stale"]


def article(graded: Path, answer_id: str, file: str) -> str:
    page = (graded / "answers" / f"{answer_id}.html").read_text(encoding="utf-8")
    return page.split(f'<article id="{answer_key(file, LAB)}">')[1].split("</article>")[0]


def book_row(graded: Path, file: str) -> dict[str, str]:
    (row,) = [r for r in rows_of(graded / "gradebook.csv") if r["file"] == file]
    return row


def test_a_resubmission_s_changed_answer_makes_its_score_stale_until_confirmed(
    graded, tmp_path, capsys
):
    path, folder = graded / manual.MANUAL, tmp_path / "in"
    fill(path, {"bob/lab3.ipynb": {"Q5.believable": "1", "comment": "good"}})
    assert gradebook(graded, "--manual", str(path)) == 0
    assert "stale" not in capsys.readouterr().err
    # bob resubmits: his scored answer changes, and so does one nobody scored yet
    submission(
        folder / "bob/lab3.ipynb", {"Q5.believable": "bob changed his mind", "Q5.uses": "MPC"}
    )
    submission(folder / "carol.ipynb", {"Q5.believable": "carol.ipynb says yes, again"})
    summary = run(folder, graded)
    assert summary.count("graded") == 2
    assert any("stale" in n and "bob/lab3.ipynb Q5.believable" in n for n in summary.notes)
    # in manual-scores.csv, on the answer page and in the gradebook
    assert "Q5.believable" in stale_cell(graded, "bob/lab3.ipynb")
    assert "confirm" in stale_cell(graded, "bob/lab3.ipynb")
    assert stale_cell(graded, "carol.ipynb") == ""  # changed, but never scored
    assert stale_cell(graded, "alice/lab3.ipynb") == ""
    assert 'class="stale"' in article(graded, "Q5.believable", "bob/lab3.ipynb")
    assert 'class="stale"' not in article(graded, "Q5.believable", "carol.ipynb")
    assert 'class="stale"' not in article(graded, "Q5.uses", "bob/lab3.ipynb")
    row = book_row(graded, "bob/lab3.ipynb")
    assert row["written"] == "1"  # kept, but said
    assert (
        row["comment"].startswith("STALE written score Q5.believable") and "good" in row["comment"]
    )
    # merging the sheet as it is keeps saying so
    assert gradebook(graded, "--manual", str(path)) == 0
    err = capsys.readouterr().err
    assert "stale" in err and "(bob/lab3.ipynb, key" in err and "Q5.believable" in err
    assert "STALE" in book_row(graded, "bob/lab3.ipynb")["comment"]
    # the TA re-reads, keeps the score and confirms it
    fill(path, {"bob/lab3.ipynb": {"stale": "confirm"}})
    assert gradebook(graded, "--manual", str(path)) == 0
    assert "stale" not in capsys.readouterr().err
    assert book_row(graded, "bob/lab3.ipynb")["comment"] == (
        "not scored yet: Q5.p_random, Q5.uses, Q6.best_loss; good"  # no longer stale
    )
    # the next batch takes the confirm in: the sheet and the page are clean again
    run(folder, graded)
    assert stale_cell(graded, "bob/lab3.ipynb") == ""
    assert 'class="stale"' not in article(graded, "Q5.believable", "bob/lab3.ipynb")
    assert book_row(graded, "bob/lab3.ipynb")["comment"] == (
        "not scored yet: Q5.p_random, Q5.uses, Q6.best_loss; good"  # no longer stale
    )
    # and a second resubmission after the confirm is stale again
    submission(folder / "bob/lab3.ipynb", {"Q5.believable": "third try"})
    run(folder, graded)
    assert "Q5.believable" in stale_cell(graded, "bob/lab3.ipynb")
    assert "STALE" in book_row(graded, "bob/lab3.ipynb")["comment"]


def test_a_sheet_scored_from_old_pages_is_stale_at_the_merge(graded, tmp_path, capsys):
    """The TA scored a copy of the sheet kept elsewhere; the student resubmitted meanwhile."""
    copy = tmp_path / "my-scores.csv"
    copy.write_bytes((graded / manual.MANUAL).read_bytes())
    fill(copy, {"alice/lab3.ipynb": {"Q5.believable": "1", "Q5.uses": "1"}})
    submission(tmp_path / "in" / "alice/lab3.ipynb", {"Q5.believable": "something else"})
    run(tmp_path / "in", graded)
    assert gradebook(graded, "--manual", str(copy)) == 0
    err = capsys.readouterr().err
    assert f"stale: {copy} line" in err and "Q5.believable changed" in err
    assert "Q5.uses" not in err  # its text did not change (still empty)
    row = book_row(graded, "alice/lab3.ipynb")
    assert row["written"] == "2" and "STALE written score Q5.believable:" in row["comment"]
