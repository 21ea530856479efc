"""The honest mistakes issue 29 found the rubric passing, each a one-point change of the solution:
the grader (in this process, tests/in_process.py) fails them, with feedback that names the mistake,
and the self-check (`check("Q4")` in the student's kernel: public tests only, the student's own
functions, no reference) fails the same public tests, so it tells the student what the grade will.

Each case's own corpus test is in its question's file (test_check_q*.py); here the grader and the
self-check are held to each other on them."""

from __future__ import annotations

import pytest
from corpus import make_submission, mutated, without_body
from in_process import grade_in_process
from lab3 import LAB, namespace_of

from grader.labs.lab3.questions import q2, q4, q5, q6
from grader.reference import load_reference
from grader.selfcheck import run_selfcheck

# Submissions that call float(loss) make PyTorch warn; that is theirs to hear, not the test's.
pytestmark = pytest.mark.filterwarnings("ignore:Converting a tensor with requires_grad")

# case -> (question, function, its source, {public test that must fail: words its feedback has})
CASES = {
    "seeded reset": (
        "Q4",
        "collect_data",
        mutated("collect_data", "env.reset()", "env.reset(seed=SEED)"),
        {q4.EPISODES: "env.reset() given a fixed seed?"},
    ),
    "branches swapped": (
        "Q2",
        "simple_policy",
        mutated("simple_policy", "random.random() < p_random", "random.random() > p_random"),
        {q2.SENSIBLE: "with p_random=0", q2.UNIFORM: "are the two branches swapped?"},
    ),
    "summed mse": (
        "Q6",
        "mse_loss",
        mutated("mse_loss", ".mean()", ".sum()"),
        {q6.MSE_VALUE: "yours is the sum", q6.MSE_GRADIENT: "it is the sum's gradient"},
    ),
    "mse without a body": (
        "Q6",
        "mse_loss",
        without_body("mse_loss"),
        {
            q6.MSE_VALUE: "returned None",
            q6.MSE_GRADIENT: "returned None",
            q6.MSE_TENSOR_OPS: "returned None, not a loss",
        },
    ),
    "train_step without a body": (
        "Q5",
        "train_step",
        without_body("train_step"),
        {
            q5.FIRST_STEP: "never called loss_fn",
            q5.SECOND_STEP: "did nothing",
            q5.RETURNS_LOSS: "returned NoneType None",
        },
    ),
}


def public_failures(question: str, function: str, tests) -> dict[str, str]:
    """The failed public tests of `function` (in the self-check the question's other functions
    call the student's own: a cascade the self-check names, not the grader's business)."""
    its = {t.name for t in LAB.question(question).tests if t.function == function}
    return {
        t.name: t.feedback
        for t in tests
        if t.name in its and not t.hidden and t.score < t.max_score
    }


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.kernel
def test_the_grader_and_the_self_check_fail_it_alike(tmp_path, case):
    question, function, source, expected = CASES[case]
    graded = grade_in_process(
        make_submission(tmp_path, "case.ipynb", {function: source}), only=question
    )
    by_grader = public_failures(question, function, graded.question(question).tests)
    # The student's kernel: their functions (here the reference's, one of them the mistake) and
    # the notebook's globals the mistake reads.
    kernel = namespace_of(load_reference(LAB))
    exec("SEED = 0", kernel)
    exec(source, kernel)
    by_self_check = public_failures(question, function, run_selfcheck(question, kernel, LAB))
    assert set(by_grader) == set(by_self_check) == set(expected), (by_grader, by_self_check)
    for name, words in expected.items():
        assert words in by_grader[name] and words in by_self_check[name]
