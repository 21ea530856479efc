"""A question is judged as soon as its probe has run, while the next probe runs (pipeline.py); its
early verdict counts only if it judged what the grading's end has: the same run, the same skipped
cells. Otherwise (a later probe's rerun skipped another cell, the grading broke off) it is judged
again at the end, as it always was."""

from __future__ import annotations

from concurrent.futures import Future

from grader.model.results import ExecutionResult, QuestionResult, SkippedCell
from grader.model.runs import ProbeRun
from grader.pipeline import Early, _early

RUN = ProbeRun("Q2", "ok", {"answer": 1})
VERDICT = QuestionResult("Q2", ())
SKIPPED = (SkippedCell(3, "it killed the kernel"),)


def _done(value: QuestionResult | None = None, error: Exception | None = None) -> Future:
    future: Future = Future()
    if error is not None:
        future.set_exception(error)
    else:
        future.set_result(value)
    return future


def _execution(skipped: tuple[SkippedCell, ...] = ()) -> ExecutionResult:
    return ExecutionResult("ok", 1.0, (), "", "bwrap", skipped_cells=skipped)


def test_an_early_verdict_of_the_same_run_and_cells_counts():
    assert _early(Early(RUN, (), _done(VERDICT)), RUN, _execution()) is VERDICT
    assert _early(Early(RUN, SKIPPED, _done(VERDICT)), RUN, _execution(SKIPPED)) is VERDICT


def test_a_cell_skipped_after_it_was_judged_means_judging_again():
    assert _early(Early(RUN, (), _done(VERDICT)), RUN, _execution(SKIPPED)) is None


def test_another_run_of_the_question_means_judging_again():
    again = ProbeRun("Q2", "ok", {"answer": 1})  # equal, but not the run the end has
    assert _early(Early(again, (), _done(VERDICT)), RUN, _execution()) is None


def test_no_early_verdict_or_a_failed_one_means_judging_now():
    assert _early(None, RUN, _execution()) is None
    assert _early(Early(RUN, (), _done(error=RuntimeError("x"))), RUN, _execution()) is None
