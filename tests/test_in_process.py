"""The in-process harness (tests/in_process.py) grades as a kernel does: notebooks with a mistake in
every question, and one with differently written answers, graded both ways, give the same score,
status and feedback for every test, and the same feedback-page picture.

The corpus tests (test_check_q*.py) grade their mutations in-process on the strength of this test;
each function here is one of theirs, chosen to exercise what the harness must reproduce: feedback
that counts what the function did, tracebacks' excerpts with their cell's line numbers, source read
with inspect.getsource, notebook globals a function reads (ENV_ID, env), the lent callee. The
differently written answers are also each question's whole grading in a real kernel, full marks."""

from __future__ import annotations

import numpy as np
import pytest
import test_check_q2
import test_check_q4
import test_check_q5
import test_check_q6
import test_no_verdict_in_kernel
from corpus import grade, make_submission
from in_process import NeedsKernel, grade_in_process
from lab3 import QUESTIONS

# The torch warning of float(loss) on a tensor that requires grad: the submission's to hear.
pytestmark = pytest.mark.filterwarnings("ignore:Converting a tensor with requires_grad")

COMBINED = {
    "mistakes-a.ipynb": {
        "simple_policy": test_check_q2.WRONG["reads-angular-velocity.ipynb"][0],
        "collect_data": test_check_q4.WRONG["makes-its-own-env.ipynb"][0],  # reads ENV_ID
        "train_step": test_check_q5.NO_ZERO_GRAD,
        "mse_loss": test_check_q6.MSE_ITEM,
    },
    "mistakes-b.ipynb": {
        # raises at p_random = 0.5: the feedback quotes the cell's line
        "simple_policy": test_no_verdict_in_kernel.RAISES_IN_BETWEEN,
        "collect_data": test_check_q4.WRONG["one-episode-too-few.ipynb"][0],
        "train_model": test_check_q5.DROPS_LAST_BATCH,
        "mse_loss": test_check_q6.MSE_LIBRARY,  # found in its source
        "custom_loss": test_check_q6.CUSTOM_FLOAT,  # training with it fails: an error's message
    },
    "written-differently.ipynb": {
        "simple_policy": test_check_q2.RIGHT["action-space-sample.ipynb"],  # reads the global env
        "collect_data": test_check_q4.RIGHT["returns-tensors.ipynb"],
        **test_check_q5.RIGHT["set-to-none-and-weighted-mean.ipynb"],
        **test_check_q6.RIGHT["mse-torch-mean-and-huber.ipynb"],
    },
}


def described(results) -> dict[str, list[tuple]]:
    return {
        q.id: [
            (t.name, t.score, t.max_score, t.status, t.feedback, t.detail, t.hidden)
            for t in q.tests
        ]
        for q in results.questions
    }


@pytest.mark.parametrize("filename", sorted(COMBINED))
@pytest.mark.kernel
def test_in_process_grading_is_the_kernel_s(tmp_path, filename):
    path = make_submission(tmp_path, filename, COMBINED[filename])
    in_kernel, in_process = grade(path), grade_in_process(path)
    assert [q.id for q in in_process.questions] == list(QUESTIONS)
    assert described(in_process) == described(in_kernel)
    for ours, theirs in zip(in_process.questions, in_kernel.questions, strict=True):
        assert (ours.rollout is None) == (theirs.rollout is None), ours.id
        if ours.rollout is not None:
            assert np.array_equal(ours.rollout.predicted_states, theirs.rollout.predicted_states)
    if filename.startswith("mistakes"):  # the notebooks do lose points in every question
        assert all(q.score < q.max_score for q in in_kernel.questions), described(in_kernel)
    else:  # each question's one whole grading in a kernel: a right answer, full marks, no errors
        assert in_kernel.score == in_kernel.max_score, described(in_kernel)
        assert not in_kernel.execution.errors, in_kernel.execution.errors


def test_what_only_a_kernel_decides_is_not_graded_here(tmp_path):
    # A name a graded function reads that the notebook binds only in a loop: the kernel's business.
    loop = "for SCALE in (1.0, 2.0):\n    pass"
    policy = """
        def simple_policy(state, p_random):
            return int(state[2] * SCALE > 0)
        """
    path = make_submission(tmp_path, "loop.ipynb", {"simple_policy": policy}, extra_cells=[loop])
    with pytest.raises(NeedsKernel, match="SCALE is bound by a For statement"):
        grade_in_process(path)
    broken = make_submission(tmp_path, "broken.ipynb", extra_cells=["def oops(:\n    pass"])
    with pytest.raises(NeedsKernel, match="does not parse"):
        grade_in_process(broken)
