"""The student's feedback shows their written answers (inert), flags the missing ones, and ends with
the environment the grading ran in; the score table counts the answers; the JSON keeps both."""

from __future__ import annotations

import json
from html.parser import HTMLParser

import pytest

from grader.model import results as report
from grader.reports.html import feedback_html
from grader.reports.render import feedback_markdown, score_table

ATTACK = (
    "I think so. <script>alert(1)</script> and <img src=x onerror=alert(1)> and "
    "[see here](javascript:alert(1)) and $x < y$."
)
ENVIRONMENT = {
    "python": "3.11.7",
    "torch": "2.13.0",
    "gymnasium": "1.4.0",
    "numpy": "2.1.0",
    "nbclient": "0.10.0",
    "ipykernel": "6.29.0",
    "grader": "0.1.0",
    "seed": 20261212,
    "isolation": "bwrap",
}
ANSWERS = (
    report.WrittenAnswer(
        "Q5.believable", "**Question.** Does the video look believable?", ATTACK, "answered"
    ),
    report.WrittenAnswer(
        "Q5.p_random",
        "**Question.** Does changing `P_RANDOM` change the model?",
        "Yes.",
        "answered",
    ),
    report.WrittenAnswer(
        "Q5.uses", "**Question.** Where could such a model be used?", "", "unanswered"
    ),
    report.WrittenAnswer("Q6.best_loss", "**Question.** Which loss wins?", "", "not_found"),
)


def graded(answers=ANSWERS, environment=ENVIRONMENT) -> report.GradingResults:
    question = report.QuestionResult(
        "Q2", (report.TestResult("sensible action", 1.0, 1.0, "passed"),)
    )
    execution = report.ExecutionResult("ok", 3.0, isolation="bwrap")
    return report.GradingResults(
        "alice.ipynb", (question,), execution, "0.1.0", answers, environment
    )


class Tags(HTMLParser):
    """Every start tag with its attributes, as a browser would parse the page."""

    def __init__(self) -> None:
        super().__init__()
        self.tags: list[tuple[str, dict[str, str | None]]] = []
        self.text: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))

    def handle_startendtag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))

    def handle_data(self, data):
        self.text.append(data)


def parsed(page: str) -> Tags:
    tags = Tags()
    tags.feed(page)
    return tags


def answer_block(page: str, answer_id: str) -> str:
    return page.split(f'id="answer-{answer_id}"')[1].split("</div>\n</div>")[0]


# ---- HTML ------------------------------------------------------------------------------------


def test_an_attack_in_an_answer_is_inert_on_the_feedback_page():
    page = feedback_html(graded())
    tags = parsed(page)
    assert "<script" not in page.lower()
    assert not [t for t, _ in tags.tags if t in ("script", "img", "iframe", "object")]
    for tag, attrs in tags.tags:
        assert not [a for a in attrs if a.lower().startswith("on")], (tag, attrs)
        assert not (attrs.get("href") or "").strip().lower().startswith("javascript:"), attrs
    assert 'href="javascript:' not in page.lower()
    # ... and the student reads what they wrote, as text
    text = "".join(tags.text)
    assert "<script>alert(1)</script>" in text and "<img src=x onerror=alert(1)>" in text
    assert "$x < y$" in text  # math as typed


def test_the_page_shows_each_question_and_then_its_answer():
    page = feedback_html(graded())
    block = answer_block(page, "Q5.p_random")
    assert block.index("<code>P_RANDOM</code>") < block.index("Yes.")  # the question's Markdown too
    assert '<div class="answer-text"><p>Yes.</p>' in block
    assert "4 answers" not in page and "2 answered, 1 unanswered, 1 not found" in page


def test_unanswered_and_not_found_are_flagged_on_the_page():
    page = feedback_html(graded())
    assert "unanswered: still the placeholder" in answer_block(page, "Q5.uses")
    assert "not found: the answer cell was deleted or moved" in answer_block(page, "Q6.best_loss")
    for answered in ("Q5.believable", "Q5.p_random"):
        block = answer_block(page, answered)
        assert "unanswered" not in block and "not found" not in block


def test_the_page_ends_with_the_environment_in_one_line():
    page = feedback_html(graded())
    line = (
        "Graded with Python 3.11.7, torch 2.13.0, gymnasium 1.4.0, numpy 2.1.0, nbclient 0.10.0, "
        "ipykernel 6.29.0, grader 0.1.0, seed 20261212, isolation bwrap."
    )
    assert line in page
    assert page.index(line) > page.index('id="written-answers"')


def test_without_answers_or_environment_the_page_has_neither_section():
    page = feedback_html(graded(answers=(), environment={}))
    assert "Written answers" not in page and "Graded with" not in page


# ---- Markdown and the terminal --------------------------------------------------------------


def test_the_markdown_feedback_shows_answers_inert_and_flags_the_missing():
    text = feedback_markdown(graded())
    section = text.split("## Written answers")[1]
    assert section.index("### Q5.believable") < section.index("### Q6.best_loss")
    believable = section.split("### Q5.believable")[1].split("###")[0]
    assert "> **Question.** Does the video look believable?" in believable
    # The student's text sits in a fenced code block: no Markdown viewer runs HTML or links in it.
    fenced = believable.split("```text\n")[1].split("\n```")[0]
    assert fenced == ATTACK
    assert "**unanswered: still the placeholder**" in section.split("### Q5.uses")[1]
    assert (
        "**not found: the answer cell was deleted or moved" in section.split("### Q6.best_loss")[1]
    )
    assert text.rstrip().endswith(
        "Graded with Python 3.11.7, torch 2.13.0, gymnasium 1.4.0, numpy 2.1.0, "
        "nbclient 0.10.0, ipykernel 6.29.0, grader 0.1.0, seed 20261212, isolation bwrap."
    )


def test_an_answer_with_backticks_cannot_close_its_code_block():
    sneaky = "```\n<script>alert(1)</script>\n```"
    answers = (report.WrittenAnswer("Q5.uses", "Where?", sneaky, "answered"),)
    text = feedback_markdown(graded(answers=answers))
    assert "````text\n" + sneaky + "\n````" in text


def test_the_score_table_counts_the_written_answers():
    table = score_table(graded())
    assert "written answers: 2 answered, 1 unanswered, 1 not found (Q5.uses, Q6.best_loss)" in table
    all_done = tuple(a for a in ANSWERS if a.status == "answered")
    assert table.count("written answers") == 1
    assert score_table(graded(answers=all_done)).splitlines()[-1] == "written answers: 2 answered"
    assert "written answers" not in score_table(graded(answers=()))


# ---- the JSON report ------------------------------------------------------------------------


@pytest.mark.parametrize("answers", [ANSWERS, ()])
def test_the_json_round_trip_keeps_answers_and_environment(answers):
    results = graded(answers=answers)
    data = json.loads(json.dumps(results.to_dict()))
    assert data["answers"] == [a.to_dict() for a in answers]
    assert data["environment"] == ENVIRONMENT
    again = report.GradingResults.from_dict(data)
    assert again.answers == answers
    assert again.environment == ENVIRONMENT
    assert again.to_dict() == results.to_dict()
