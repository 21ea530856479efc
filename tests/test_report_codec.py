"""The report's JSON codec, derived from the data classes (grader/model/codec.py), writes what the
hand-written one wrote, byte for byte: the fixtures under tests/fixtures/reports/ were written by
it (tests/report_scenarios.py) before it was replaced. Also read back: what the old codec read
back from each text (an int score becomes a float), an older report's shape, and a dict that is
not a report (None from `report_of`, never an exception)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from report_scenarios import report_text, scenarios

from grader.gradescope.results import gradescope_results
from grader.model.results import GradingResults, load_report, report_of

FIXTURES = Path(__file__).parent / "fixtures" / "reports"
NAMES = sorted(scenarios())


@pytest.mark.parametrize("name", NAMES)
def test_the_report_is_written_as_the_hand_written_codec_wrote_it(name):
    assert report_text(scenarios()[name]) == (FIXTURES / f"{name}.json").read_text()


@pytest.mark.parametrize("name", NAMES)
def test_a_report_read_back_is_written_as_the_old_codec_read_it_back(name):
    back = GradingResults.from_dict(json.loads((FIXTURES / f"{name}.json").read_text()))
    assert report_text(back) == (FIXTURES / f"{name}.read-back.json").read_text()
    again = GradingResults.from_dict(json.loads(report_text(back)))
    assert again == back and report_text(again) == report_text(back)


@pytest.mark.parametrize("name", NAMES)
def test_gradescopes_results_are_as_they_were(name):
    text = json.dumps(gradescope_results(scenarios()[name]), indent=2) + "\n"
    assert text == (FIXTURES / f"{name}.gradescope.json").read_text()


def test_an_older_report_is_read_as_before():
    """A student without `submitters`, limits without `held_by`, no answers, no grader version."""
    older = json.loads((FIXTURES / "older.json").read_text())
    back = GradingResults.from_dict(older)
    assert report_text(back) == (FIXTURES / "older.read-back.json").read_text()
    assert back.student.submitters[0].name == "Ann Lee"
    assert back.execution.limits.held_by == "rlimit" and back.execution.limits.processes is None


def test_the_lab_is_given_by_the_reader_not_the_json(tmp_path):
    path = tmp_path / "r.json"
    path.write_text(report_text(scenarios()["ok"]))
    results = load_report(path, "lab3", "Lab 3")
    assert (results.lab, results.lab_title, results.score) == ("lab3", "Lab 3", 3.5)
    assert "lab" not in json.loads(report_text(results))


@pytest.mark.parametrize(
    "data",
    [
        None,
        [],
        {},
        {"submission": "x.ipynb"},
        {
            "submission": "x",
            "questions": [{"id": "Q2"}],
            "execution": {"status": "ok", "seconds": 1},
        },
        {"submission": "x", "questions": [], "execution": {"status": "ok", "seconds": "soon"}},
        {"submission": "x", "questions": 3, "execution": {"status": "ok", "seconds": 1}},
    ],
)
def test_what_is_not_a_report_reads_as_none(data):
    assert report_of(data) is None


def test_a_file_that_is_not_a_report_reads_as_none(tmp_path):
    (tmp_path / "cut.json").write_text('{"schema": 1, "submiss')
    assert load_report(tmp_path / "cut.json") is None
    assert load_report(tmp_path / "absent.json") is None
