"""The HTML feedback page: every question, student text escaped, hidden tests pass/fail only."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import replace
from html.parser import HTMLParser

import numpy as np
from lab3 import QUESTIONS, items_of

from grader.model import results as report
from grader.reports.html import PAD, PANEL_WIDTH, feedback_html, rollout_svg
from grader.reports.render import feedback_markdown

ATTACK = '<script>alert("x")</script><img src=x onerror=alert(1)>'
SECRET = "the hidden inputs were 0.123 and 0.456"
HIDDEN_KIND = "simple_policy raised ValueError at line 3 on a hidden input"


class Tags(HTMLParser):
    """The tags and the text of a page, as a browser would parse them."""

    def __init__(self) -> None:
        super().__init__()
        self.tags: list[str] = []
        self.text: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)

    def handle_data(self, data):
        self.text.append(data)


def parsed(page: str) -> Tags:
    tags = Tags()
    tags.feed(page)
    return tags


def results(feedback: str = ATTACK, status: str = "failed") -> report.GradingResults:
    """Every rubric question; every test failed with `feedback`, hidden ones too."""
    questions = tuple(
        report.QuestionResult(
            q,
            tuple(
                report.TestResult(
                    i.name,
                    0.0,
                    i.points,
                    status,
                    feedback if not i.hidden else HIDDEN_KIND,
                    i.hidden,
                    SECRET if i.hidden else "",
                )
                for i in items_of(q)
            ),
        )
        for q in QUESTIONS
    )
    errors = (report.ExecutionError(3, "NameError<b>", f"name {ATTACK} is not defined"),)
    execution = report.ExecutionResult("cell_errors", 4.2, errors, "1 cell raised an error.")
    return report.GradingResults(f"{ATTACK}.ipynb", questions, execution, "test")


def test_student_text_is_escaped_everywhere():
    page = feedback_html(results())
    tags = parsed(page)
    assert "script" not in tags.tags and "img" not in tags.tags and "b" not in tags.tags
    assert "<script>" not in page and "onerror=alert(1)>" not in page
    assert "&lt;script&gt;" in page
    # the text still reads as the student wrote it
    assert ATTACK in "".join(tags.text)


def test_every_question_and_test_is_on_the_page():
    page = feedback_html(results())
    text = "".join(parsed(page).text)
    for question in QUESTIONS:
        assert f'id="{question}"' in page
        for item in items_of(question):
            assert item.name in text
    assert "Score: 0 / " in text and "cell_errors" in text and "cell 3" in text


def test_hidden_tests_show_pass_or_fail_and_the_kind_of_failure_only():
    # (a hidden test's full text is the TA's, in the JSON report's `ta_detail`)
    failed = "".join(parsed(feedback_html(results())).text)
    assert SECRET not in failed and f"hidden test: not passed: {HIDDEN_KIND}" in failed
    passed = "".join(parsed(feedback_html(results(status="passed"))).text)
    assert SECRET not in passed and "hidden test: passed" in passed
    assert HIDDEN_KIND not in passed
    markdown = feedback_markdown(results())
    assert SECRET not in markdown and HIDDEN_KIND in markdown


def test_passed_tests_carry_no_feedback_box():
    page = feedback_html(results(feedback="well done", status="passed"))
    assert "<pre>" not in page


def test_the_page_is_self_contained():
    page = feedback_html(results())
    assert page.startswith("<!DOCTYPE html>") and '<meta charset="utf-8">' in page
    tags = parsed(page).tags
    assert "link" not in tags and "script" not in tags
    assert "http://" not in page and "https://" not in page


def with_rollout(page_results: report.GradingResults) -> report.GradingResults:
    t = np.linspace(0, 1, 31)[:, None]
    true = np.hstack([np.sin(3 * t), np.cos(3 * t), 0.1 * t, -t]).astype(np.float32)
    predicted = true + np.float32(0.05) * t
    predicted[15, 0] = np.inf  # a prediction that blew up: the line stops there
    rollout = report.Rollout(true, predicted, f"caption {ATTACK}", ("position (m)", "speed"))
    questions = tuple(
        replace(q, rollout=rollout) if q.id == "Q5" else q for q in page_results.questions
    )
    return replace(page_results, questions=questions)


def test_q5_shows_the_rollout_plot_when_there_is_one():
    page = feedback_html(with_rollout(results(feedback="plain text")))
    q5 = page.split('<section id="Q5">')[1].split("</section>")[0]
    assert page.count("<svg ") == 1 and "<svg " in q5
    svg = ET.fromstring(q5[q5.index("<svg ") : q5.index("</svg>") + len("</svg>")])
    lines = svg.findall(".//{http://www.w3.org/2000/svg}polyline")
    # per state variable a true and a predicted line; the predicted x stops at its infinity,
    # marked there with a cross at the panel's edge
    points = [len(line.get("points").split()) for line in lines]
    assert points == [31, 15] + [31] * 6
    names = [t.text for t in svg.findall(".//{http://www.w3.org/2000/svg}text")]
    # each panel titled with the lab's name of its variable, state[i] where it gave none
    assert [n for n in names if n.startswith(("pos", "speed", "state["))] == [
        "position (m)",
        "speed",
        "state[2]",
        "state[3]",
    ]
    assert "- - predicted" in names
    assert names.count("×") == 1
    assert "caption &lt;script&gt;" in q5  # the caption is escaped like all else
    assert "<svg " not in feedback_html(results(feedback="plain text"))  # no rollout, no plot


def test_a_prediction_that_leaves_the_true_range_stops_at_the_edge_with_a_mark():
    t = np.linspace(0, 1, 61)[:, None]
    true = np.hstack([np.sin(3 * t), np.cos(3 * t), 0.1 * t, -t])
    predicted = true.copy()
    predicted[:, 2] = 0.1 * t[:, 0] + t[:, 0] ** 3 * 50  # drifts away: leaves the range
    svg = ET.fromstring(rollout_svg(report.Rollout(true, predicted, "")))
    ns = "{http://www.w3.org/2000/svg}"
    lines = svg.findall(f".//{ns}polyline")
    drifting = [float(p.split(",")[1]) for p in lines[5].get("points").split()]
    assert len(drifting) < 61  # it stops where it leaves, not at the end
    assert min(drifting) >= PAD  # pinned inside the panel: no curve runs off the axes
    crosses = [t for t in svg.findall(f".//{ns}text") if t.text == "×"]
    assert len(crosses) == 1 and float(crosses[0].get("x")) > 2 * PANEL_WIDTH
