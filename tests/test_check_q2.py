"""Q2 simple_policy: the solution passes, differently written answers pass, each mistake loses
exactly its own test's points with feedback that names it.

The mistakes live in the function's body: they are graded in this process (tests/in_process.py,
shown to grade as a kernel does by tests/test_in_process.py). The differently written answers are
graded in real kernels: their return values also go through the lab's own cells (env.step), which
only a kernel runs."""

from __future__ import annotations

import numpy as np
import pytest
from corpus import grade, lost, make_submission, mutated, without_body
from in_process import grade_in_process

Q2 = "Q2: "

WRONG = {
    "wrong-sign.ipynb": (
        """
        def simple_policy(state, p_random):
            if random.random() < p_random:
                return random.randint(0, 1)
            return 0 if state[2] > 0 else 1
        """,
        {"sensible action when p_random = 0": "check the sign of the angle"},
    ),
    "reads-angular-velocity.ipynb": (
        """
        def simple_policy(state, p_random):
            if random.random() < p_random:
                return random.randint(0, 1)
            return 1 if state[3] > 0 else 0
        """,
        {"sensible action when p_random = 0": "state[3]"},
    ),
    "never-random.ipynb": (
        """
        def simple_policy(state, p_random):
            return 1 if state[2] > 0 else 0
        """,
        {
            "uniformly random when p_random = 1": "with p_random=1",
            "random with probability p_random": "hidden",
        },
    ),
    "random-means-wrong.ipynb": (
        """
        def simple_policy(state, p_random):
            sensible = 1 if state[2] > 0 else 0
            if random.random() < p_random:
                return 1 - sensible
            return sensible
        """,
        {
            "uniformly random when p_random = 1": "the opposite of the sensible action in all 4000",
            "random with probability p_random": "hidden",
        },
    ),
    # Random at p_random = 0 and never at 1: judged against the contract's sensible action, not
    # against its own (random) choice at p_random = 0, the p_random = 1 test fails it too.
    "branches-swapped.ipynb": (
        mutated("simple_policy", "random.random() < p_random", "random.random() > p_random"),
        {
            "sensible action when p_random = 0": "with no randomness at p_random=0",
            "uniformly random when p_random = 1": "are the two branches swapped? Return the "
            "random action when random.random() < p_random",
            "random with probability p_random": "hidden",
        },
    ),
    # numpy's randint leaves out its upper end: the "random" action is always 0.
    "numpy-randint-always-0.ipynb": (
        mutated("simple_policy", "random.randint(0, 1)", "np.random.randint(0, 1)"),
        {
            "uniformly random when p_random = 1": "returned 0 in all 4000 calls: a random action is "
            "0 or 1 with equal chance. random.randint(0, 1) gives both; np.random.randint(0, 1) is "
            "always 0"
        },
    ),
    # A body that is gone passes no test of the function.
    "no-body.ipynb": (
        without_body("simple_policy"),
        {
            "returns an action, 0 or 1": "simple_policy returned NoneType None",
            "sensible action when p_random = 0": "returned no action (0 or 1) in 400 of 400",
            "uniformly random when p_random = 1": "returned no action (0 or 1) in 4000 of 4000",
            "random with probability p_random": "hidden",
        },
    ),
    "returns-float.ipynb": (
        """
        def simple_policy(state, p_random):
            if random.random() < p_random:
                return float(random.randint(0, 1))
            return 1.0 if state[2] > 0 else 0.0
        """,
        {"returns an action, 0 or 1": "returned float"},
    ),
    # state[2] > 0 on a numpy state is a numpy bool: env.step rejects it, so the lab's cells fail.
    "returns-numpy-bool.ipynb": (
        """
        def simple_policy(state, p_random):
            if random.random() < p_random:
                return random.randint(0, 1)
            return state[2] > 0
        """,
        {"returns an action, 0 or 1": "returned numpy.bool False: env.step rejects numpy booleans"},
    ),
}


@pytest.mark.parametrize("filename", sorted(WRONG))
@pytest.mark.kernel
def test_each_mistake_loses_its_own_points(tmp_path, filename):
    source, expected = WRONG[filename]
    results = grade_in_process(make_submission(tmp_path, filename, {"simple_policy": source}))
    q2_lost = {k[len(Q2) :]: v for k, v in lost(results).items() if k.startswith(Q2)}
    assert set(q2_lost) == set(expected)
    for name, words in expected.items():
        if words != "hidden":
            assert words in q2_lost[name]
    # the other questions are graded as usual: nothing else lost
    assert not {k for k in lost(results) if not k.startswith(Q2)}


@pytest.mark.kernel
def test_the_solution_gets_full_marks(tmp_path):
    results = grade_in_process(make_submission(tmp_path, "solution.ipynb"), only="Q2")
    assert results.question("Q2").score == results.question("Q2").max_score, lost(results)


RIGHT = {
    "numpy-random.ipynb": """
        def simple_policy(state, p_random):
            if np.random.rand() < p_random:
                return np.random.randint(2)
            return int(state[2] > 0)
        """,
    "action-space-sample.ipynb": """
        def simple_policy(state, p_random):
            if np.random.random() < p_random:
                return env.action_space.sample()
            x, x_dot, theta, theta_dot = state
            return 1 if theta > 0 else 0
        """,
    # True and False are the ints 1 and 0: env.step takes them, and so do the lab's own cells.
    "returns-python-bool.ipynb": """
        def simple_policy(state, p_random):
            if random.random() < p_random:
                return random.random() < 0.5
            return bool(state[2] > 0)
        """,
    "numpy-integer.ipynb": """
        def simple_policy(state, p_random):
            sensible = np.int64(state[2] > 0)
            return np.random.choice([0, 1]) if random.random() < p_random else sensible
        """,
}


@pytest.mark.parametrize("filename", sorted(RIGHT))
@pytest.mark.kernel
def test_differently_written_answers_get_full_marks(tmp_path, filename):
    results = grade(make_submission(tmp_path, filename, {"simple_policy": RIGHT[filename]}))
    assert results.question("Q2").score == results.question("Q2").max_score, lost(results)
    # and the lab's own cells work with it (a bool's actions replay through env.step as ints)
    assert not results.execution.errors, results.execution.errors


def _returned(value, value_type, bases, shown):
    return {
        "type": value_type.rsplit(".", 1)[-1],
        "value_type": value_type,
        "number_bases": bases,
        "value": value,
        "shown": shown,
    }


def test_the_first_wrong_return_value_is_the_one_named_whichever_kind_it_is():
    """bad_return looks at each kind of value once (`returns` holds each once) but names the one
    that came back first, in the order of the calls, at each p_random in turn."""
    from grader.labs.lab3.probes.records import Q2Outputs
    from grader.labs.lab3.questions.q2 import bad_return

    ok = _returned(1.0, "builtins.int", ["builtins.int", "builtins.object"], "1")
    numpy_bool = _returned(0.0, "numpy.bool", ["numpy.bool", "numpy.generic"], "False")
    a_float = _returned(0.0, "builtins.float", ["builtins.float", "builtins.object"], "0.0")
    outputs = Q2Outputs(returns=[ok, numpy_bool, a_float])
    outputs.set_returns("p0", np.array([0, 0, 2, 1, 0, 2]))
    outputs.set_returns("p1", np.array([1, 1]))
    outputs.set_returns("p_half", np.array([0]))
    assert bad_return(outputs).startswith("simple_policy returned float 0.0")
    outputs.set_returns("p0", np.array([0, 1, 2]))
    assert "env.step rejects numpy booleans" in bad_return(outputs)
    outputs.set_returns("p0", np.array([0, 0]))
    assert "numpy.bool False" in bad_return(outputs)  # at the next p_random
    outputs.set_returns("p1", np.array([0, 7]))  # an index past the kinds: no value at all
    assert bad_return(outputs) == "simple_policy returned ? ?: return 0 or 1"
    outputs.set_returns("p1", np.array([0]))
    assert bad_return(outputs) == ""
