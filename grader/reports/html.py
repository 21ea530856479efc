"""The student's feedback as one self-contained HTML page, from the same `GradingResults` as the
Markdown. Everything that comes from a submission (names, feedback, error messages) is escaped;
hidden tests show pass/fail only, never their feedback. A question's section shows the student's
model's rollout against the true trajectory when its grading produced one (Lab 3's Q5)."""

from __future__ import annotations

from html import escape

import numpy as np

from grader.model.results import (
    GradingResults,
    QuestionResult,
    Rollout,
    TestResult,
    WrittenAnswer,
)
from grader.reports.render import (
    ANSWER_FLAGS,
    NO_ISOLATION,
    answers_count,
    course_lines,
    environment_text,
    submission_title,
)
from grader.reports.safe_markdown import markdown_as_safe_html

STYLE = """
body { font-family: system-ui, sans-serif; max-width: 52rem; margin: 2rem auto; padding: 0 1rem;
       color: #1b1b1b; line-height: 1.45; }
table { border-collapse: collapse; margin: 1rem 0; }
th, td { border: 1px solid #ccc; padding: .3rem .7rem; text-align: left; }
.score { font-size: 1.3rem; font-weight: bold; }
.passed { color: #176b2c; } .failed, .error, .timeout { color: #a1260d; }
.hidden { color: #555; font-style: italic; }
pre { white-space: pre-wrap; background: #f5f5f5; padding: .5rem .7rem; margin: .3rem 0 .8rem; }
li { margin: .3rem 0; }
figure { margin: 1rem 0; } figure svg { max-width: 100%; height: auto; }
figcaption { color: #444; font-size: .9rem; }
.warning { border: 2px solid #a1260d; padding: .5rem .7rem; font-weight: bold; }
.answer { margin: 1rem 0 1.5rem; }
.question { color: #333; }
.answer-text { border-left: 4px solid #1f77b4; padding: .1rem .8rem; background: #f8fafc; }
.flag { color: #a1260d; font-weight: bold; }
.math { font-family: ui-monospace, monospace; }
.course { border-left: 4px solid #a1260d; padding: .1rem .8rem; }
.environment { color: #555; font-size: .85rem; margin-top: 2rem; border-top: 1px solid #ccc;
               padding-top: .5rem; }
"""


def _text(value: object) -> str:
    return escape(str(value), quote=True)


def _points(score: float, max_score: float) -> str:
    return f"{score:g} / {max_score:g}"


def _test_item(test: TestResult) -> str:
    mark = "passed" if test.status == "passed" else test.status
    head = (
        f'<li><span class="{mark}"><strong>{_text(test.name)}</strong> '
        f"({_points(test.score, test.max_score)}, {mark})</span>"
    )
    if test.hidden:  # (its feedback is the kind of failure only: checks/common.py)
        verdict = "passed" if test.status == "passed" else "not passed"
        if test.feedback and test.status != "passed":
            verdict += f": {_text(test.feedback)}"
        return f'{head}<div class="hidden">hidden test: {verdict}</div></li>'
    if test.feedback and test.status != "passed":
        return f"{head}<pre>{_text(test.feedback)}</pre></li>"
    return f"{head}</li>"


PANEL_WIDTH, PANEL_HEIGHT, PAD = 230, 150, 34  # one panel per state variable, in SVG pixels
TRUE_COLOUR, PREDICTED_COLOUR = "#1f77b4", "#ff7f0e"


def _polyline(values: np.ndarray, x0: float, low: float, high: float, style: str) -> str:
    """One series as an SVG polyline in the panel at x0; non-finite values break the line, and
    values outside [low, high] are pinned to the panel's edge (its clip path hides the rest)."""
    steps = max(len(values) - 1, 1)
    width, height = PANEL_WIDTH - 2 * PAD, PANEL_HEIGHT - 2 * PAD
    finite = np.isfinite(values).tolist()
    # (the same operations as one value at a time, in the same order: the same numbers)
    ys = (PAD + height * (high - np.clip(values, low, high)) / (high - low)).tolist()
    runs, run = [], []
    for i, (ok, y) in enumerate(zip(finite, ys, strict=True)):
        if not ok:
            runs, run = runs + [run], []
            continue
        run.append(f"{x0 + PAD + width * i / steps:.1f},{y:.1f}")
    lines = [r for r in runs + [run] if len(r) > 1]
    return "".join(f'<polyline points="{" ".join(r)}" {style}/>' for r in lines)


def leaves_range(values: np.ndarray, low: float, high: float) -> int | None:
    """The first step at which a prediction leaves [low, high] (or stops being a number)."""
    outside = ~np.isfinite(values) | (values < low) | (values > high)
    return int(np.argmax(outside)) if outside.any() else None


def _left_mark(values: np.ndarray, x0: float, low: float, high: float, step: int) -> str:
    """A cross where the predicted series leaves the panel: its curve stops at the edge there."""
    steps = max(len(values) - 1, 1)
    width, height = PANEL_WIDTH - 2 * PAD, PANEL_HEIGHT - 2 * PAD
    value = values[step]
    edge = high if not np.isfinite(value) or value > high else low
    x, y = x0 + PAD + width * step / steps, PAD + height * (high - edge) / (high - low)
    return (
        f'<text x="{x:.1f}" y="{y + 4:.1f}" text-anchor="middle" fill="{PREDICTED_COLOUR}" '
        f'font-weight="bold">×</text>'
    )


def rollout_svg(rollout: Rollout) -> str:
    """Each state variable, true (solid) against predicted (dashed), a panel each, as inline SVG:
    a few kilobytes, and no plotting library in every grading process. The y range is the true curve's
    with a margin, so the truth stays readable; a prediction stops at the panel's edge where it
    leaves that range, marked with a cross, instead of running off the axes."""
    true = np.asarray(rollout.true_states, np.float64)
    predicted = np.asarray(rollout.predicted_states, np.float64)
    parts = []
    for i, name in enumerate(variable_names(rollout)):
        x0 = i * PANEL_WIDTH
        low, high = float(true[:, i].min()), float(true[:, i].max())
        margin = max(high - low, 0.05)
        low, high = low - margin, high + margin
        left = leaves_range(predicted[:, i], low, high)
        shown = predicted[: left + 1, i] if left is not None else predicted[:, i]
        mark = _left_mark(predicted[:, i], x0, low, high, left) if left is not None else ""
        parts.append(
            f'<clipPath id="panel{i}"><rect x="{x0 + PAD}" y="{PAD}" '
            f'width="{PANEL_WIDTH - 2 * PAD}" height="{PANEL_HEIGHT - 2 * PAD}"/></clipPath>'
            f'<rect x="{x0 + PAD}" y="{PAD}" width="{PANEL_WIDTH - 2 * PAD}" '
            f'height="{PANEL_HEIGHT - 2 * PAD}" fill="none" stroke="#999"/>'
            f'<text x="{x0 + PANEL_WIDTH / 2}" y="16" text-anchor="middle">{_text(name)}</text>'
            f'<text x="{x0 + PAD - 3}" y="{PAD + 4}" text-anchor="end">{high:.2g}</text>'
            f'<text x="{x0 + PAD - 3}" y="{PANEL_HEIGHT - PAD}" text-anchor="end">{low:.2g}</text>'
            f'<g clip-path="url(#panel{i})">'
            + _polyline(true[:, i], x0, low, high, f'fill="none" stroke="{TRUE_COLOUR}"')
            + _polyline(
                np.concatenate([shown, np.full(len(predicted) - len(shown), np.nan)]),
                x0,
                low,
                high,
                f'fill="none" stroke="{PREDICTED_COLOUR}" stroke-dasharray="5 3"',
            )
            + "</g>"
            + mark
        )
    legend = (
        f'<text x="{PAD}" y="{PANEL_HEIGHT - 6}" fill="{TRUE_COLOUR}">— true</text>'
        f'<text x="{PAD + 60}" y="{PANEL_HEIGHT - 6}" fill="{PREDICTED_COLOUR}">- - predicted</text>'
        f'<text x="{len(parts) * PANEL_WIDTH / 2:g}" y="{PANEL_HEIGHT - 6}" '
        'text-anchor="middle">'
        f"step 0 to {len(true) - 1}; × where the prediction leaves the true curve's range</text>"
    )
    width = len(parts) * PANEL_WIDTH
    return (
        f'<svg role="img" aria-label="true and predicted trajectories of the state variables" '
        f'viewBox="0 0 {width} {PANEL_HEIGHT}" width="{width}" font-size="11" '
        f'xmlns="http://www.w3.org/2000/svg">{"".join(parts)}{legend}</svg>'
    )


def variable_names(rollout: Rollout) -> list[str]:
    """A panel's title for each state variable: the lab's name for it, else state[i]."""
    columns = np.asarray(rollout.true_states).shape[1]
    given = list(rollout.variables)[:columns]
    return given + [f"state[{i}]" for i in range(len(given), columns)]


def _rollout_figure(rollout: Rollout) -> str:
    return (
        f"<figure>{rollout_svg(rollout)}<figcaption>{_text(rollout.caption)}</figcaption></figure>"
    )


def _question_section(question: QuestionResult) -> str:
    items = "\n".join(_test_item(t) for t in question.tests)
    title = f"{_text(question.id)}: {_points(question.score, question.max_score)}"
    figure = _rollout_figure(question.rollout) if question.rollout is not None else ""
    return (
        f'<section id="{_text(question.id)}">\n<h2>{title}</h2>\n<ul>\n{items}\n</ul>\n'
        f"{figure}</section>"
    )


def _answer_item(answer: WrittenAnswer) -> str:
    """One written answer: its question, then the student's text rendered inert (raw HTML shown
    as text, unsafe links dropped), or a flag saying why there is none."""
    question = markdown_as_safe_html(answer.question)
    if answer.status == "answered":
        body = f'<div class="answer-text">{markdown_as_safe_html(answer.text)}</div>'
    else:
        body = f'<p class="flag">{_text(ANSWER_FLAGS.get(answer.status, answer.status))}</p>'
    return (
        f'<div class="answer {_text(answer.status)}" id="answer-{_text(answer.id)}">\n'
        f"<h3>{_text(answer.id)}</h3>\n"
        f'<div class="question">{question}</div>\n{body}\n</div>'
    )


def _answers_section(answers: tuple[WrittenAnswer, ...]) -> str:
    if not answers:
        return ""
    items = "\n".join(_answer_item(a) for a in answers)
    return (
        f'<section id="written-answers">\n<h2>Written answers</h2>\n'
        f"<p>Your answers as the grader found them ({_text(answers_count(answers))}); "
        f"a TA reads and scores them.</p>\n{items}\n</section>"
    )


# The page's heading (title, score, who submitted, the late policy's verdict) sits between these
# marks, so that a batch that learns the students and times after grading can restate it without
# rendering the rest again (grader/batch/stamp.py).
HEADING_START, HEADING_END = "<!-- heading -->", "<!-- /heading -->"


def page_title(results: GradingResults) -> str:
    return f"{_text(results.lab_title)} feedback: {_text(submission_title(results))}"


def heading_html(results: GradingResults) -> str:
    """The heading: the title, the score, and the course's lines (who, when, late penalty)."""
    course = "".join(f'<p class="course">{_text(line)}</p>\n' for line in course_lines(results))
    return (
        f"{HEADING_START}\n<h1>{page_title(results)}</h1>\n"
        f'<p class="score">Score: {_points(results.score, results.max_score)}</p>\n'
        f"{course}{HEADING_END}"
    )


def restated_page(page: str, results: GradingResults) -> str | None:
    """A feedback page with its title and heading restated from `results`; None when the page
    has no heading marks (then render it anew)."""
    start, end = page.find(HEADING_START), page.find(HEADING_END)
    title_start, title_end = page.find("<title>"), page.find("</title>")
    if min(start, end, title_start, title_end) < 0 or end < start:
        return None
    page = page[:start] + heading_html(results) + page[end + len(HEADING_END) :]
    title_start, title_end = page.find("<title>"), page.find("</title>")
    return page[: title_start + len("<title>")] + page_title(results) + page[title_end:]


def feedback_html(results: GradingResults) -> str:
    """One page per submission: the score, how the notebook ran, a question table, every test."""
    execution = results.execution
    errors = "\n".join(
        [
            *(
                f"<li>cell {e.cell}: <code>{_text(e.kind)}</code> {_text(e.message)}</li>"
                for e in execution.errors[:10]
            ),
            *(
                f"<li>cell {c.cell} {_text(c.why)} and was skipped</li>"
                for c in execution.skipped_cells
            ),
        ]
    )
    warning = f'<p class="warning">{_text(NO_ISOLATION)}</p>' if execution.unisolated else ""
    rows = "\n".join(
        f'<tr><td><a href="#{_text(q.id)}">{_text(q.id)}</a></td>'
        f"<td>{_points(q.score, q.max_score)}</td></tr>"
        for q in results.questions
    )
    sections = "\n".join(_question_section(q) for q in results.questions)
    answers = _answers_section(results.answers)
    environment = (
        f'<p class="environment">Graded with {_text(environment_text(results.environment))}.</p>'
        if results.environment
        else ""
    )
    title = page_title(results)
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{title}</title>
<style>{STYLE}</style>
</head>
<body>
{heading_html(results)}
<p>Notebook run: <code>{_text(execution.status)}</code>. {_text(execution.message)}</p>
{f"<ul>{errors}</ul>" if errors else ""}
{warning}
<table>
<thead><tr><th>question</th><th>score</th></tr></thead>
<tbody>
{rows}
</tbody>
</table>
{sections}
{answers}
{environment}
</body>
</html>
"""
