"""The student's feedback as one self-contained HTML page, from the same `GradingResults` as the
Markdown. Everything that comes from a submission (names, feedback, error messages) is escaped;
hidden tests show pass/fail only, never their feedback. Q5's section shows the student's model's
rollout against the true trajectory when the grading produced one."""

from __future__ import annotations

import base64
import io
from html import escape

import numpy as np
from matplotlib.figure import Figure

from grader.reports.results import GradingResults, QuestionResult, Rollout, TestResult

STATE_NAMES = (
    "cart position x (m)",
    "cart velocity (m/s)",
    "pole angle (rad)",
    "angular velocity (rad/s)",
)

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
figure { margin: 1rem 0; } figure img { max-width: 100%; }
figcaption { color: #444; font-size: .9rem; }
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
    if test.hidden:
        verdict = "passed" if test.status == "passed" else "not passed"
        return f'{head}<div class="hidden">hidden test: {verdict}</div></li>'
    if test.feedback and test.status != "passed":
        return f"{head}<pre>{_text(test.feedback)}</pre></li>"
    return f"{head}</li>"


def rollout_png(rollout: Rollout) -> bytes:
    """The four state variables, true against predicted, as a PNG (matplotlib, no pyplot state)."""
    true = np.asarray(rollout.true_states, np.float64)
    predicted = np.asarray(rollout.predicted_states, np.float64)
    predicted = np.where(np.isfinite(predicted), predicted, np.nan)
    figure = Figure(figsize=(12, 2.6), layout="constrained")
    for i, ax in enumerate(figure.subplots(1, 4)):
        ax.plot(true[:, i], label="true")
        ax.plot(predicted[:, i], "--", label="predicted")
        low, high = float(true[:, i].min()), float(true[:, i].max())
        margin = max(high - low, 0.05)  # a prediction far off leaves the plot, the truth stays read
        ax.set_ylim(low - margin, high + margin)
        ax.set_title(STATE_NAMES[i], fontsize=9)
        ax.set_xlabel("step", fontsize=8)
    figure.axes[0].legend(fontsize=8)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=80)
    return buffer.getvalue()


def _rollout_figure(rollout: Rollout) -> str:
    data = base64.b64encode(rollout_png(rollout)).decode("ascii")
    alt = "true and predicted trajectories of the four state variables"
    return (
        f'<figure><img alt="{alt}" src="data:image/png;base64,{data}">'
        f"<figcaption>{_text(rollout.caption)}</figcaption></figure>"
    )


def _question_section(question: QuestionResult) -> str:
    items = "\n".join(_test_item(t) for t in question.tests)
    title = f"{_text(question.id)}: {_points(question.score, question.max_score)}"
    figure = _rollout_figure(question.rollout) if question.rollout is not None else ""
    return (
        f'<section id="{_text(question.id)}">\n<h2>{title}</h2>\n<ul>\n{items}\n</ul>\n'
        f"{figure}</section>"
    )


def feedback_html(results: GradingResults) -> str:
    """One page per submission: the score, how the notebook ran, a question table, every test."""
    execution = results.execution
    errors = "\n".join(
        f"<li>cell {e.cell}: <code>{_text(e.kind)}</code> {_text(e.message)}</li>"
        for e in execution.errors[:10]
    )
    rows = "\n".join(
        f'<tr><td><a href="#{_text(q.id)}">{_text(q.id)}</a></td>'
        f"<td>{_points(q.score, q.max_score)}</td></tr>"
        for q in results.questions
    )
    sections = "\n".join(_question_section(q) for q in results.questions)
    title = f"Lab 3 feedback: {_text(results.submission)}"
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{title}</title>
<style>{STYLE}</style>
</head>
<body>
<h1>{title}</h1>
<p class="score">Score: {_points(results.score, results.max_score)}</p>
<p>Notebook run: <code>{_text(execution.status)}</code>. {_text(execution.message)}</p>
{f"<ul>{errors}</ul>" if errors else ""}
<table>
<thead><tr><th>question</th><th>score</th></tr></thead>
<tbody>
{rows}
</tbody>
</table>
{sections}
</body>
</html>
"""
