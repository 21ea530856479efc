"""The kernel only observes; the grader judges. And each call of a student's function has its own
timeout, so that a function that hangs on some inputs costs only the tests that call it.

The student's code runs in the kernel with the probes and may patch numpy, torch or builtins there:
the in-process tests below patch a helper the probes used to judge with (while the probe runs only;
the checks then run unpatched, as they do in the grader's own process) and check that the verdict
does not move. One whole notebook does the same for real. The timeout tests call the probes in this
process with short timeouts: short for the calls that hang, long enough for the calls beside them
that do not (a policy's call takes microseconds, a collect_data run of the grader's tens of
milliseconds even at load 8), so that no verdict depends on how busy the machine is.
"""

from __future__ import annotations

import re
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from corpus import grade, lost, make_submission
from lab3 import LAB, namespace_of, probe, question

from grader import checks
from grader.kernel_side import artefact_io, calls
from grader.kernel_side.artefact_io import as_record
from grader.labs.lab3.hidden import q2 as hidden_q2
from grader.labs.lab3.hidden import q6 as hidden_q6
from grader.labs.lab3.probes.records import Q5Outputs
from grader.labs.lab3.questions import q2, q4, q5, q6
from grader.model.runs import ProbeRun
from grader.reference import load_reference

probe_q2 = probe("q2")
probe_q4 = probe("q4")
probe_q5 = probe("q5")
probe_q6 = probe("q6")

pytestmark = [
    pytest.mark.kernel,  # the probes run here, in this process
    pytest.mark.filterwarnings("ignore:Converting a tensor with requires_grad"),
]
REFERENCE = load_reference(LAB)
SHORT = 2.0  # seconds: the per-call timeout of the in-process timeout tests (see above)


def through_files(outputs: dict[str, Any]) -> dict[str, Any]:
    """The outputs as the grader reads them back from the kernel's artefact files."""
    with tempfile.TemporaryDirectory() as tmp:
        artefact_io.save(Path(tmp) / "out", outputs)
        return artefact_io.load(Path(tmp) / "out")


def judged(question_id: str, inputs: dict[str, Any], outputs: dict[str, Any]) -> dict[str, Any]:
    """Every test's result, by name, for what the probe returned."""
    run = ProbeRun(question_id, "ok", through_files(outputs))
    return {t.name: t for t in checks.check(question(question_id), inputs, run)}


def failing(results: dict[str, Any]) -> dict[str, str]:
    return {name: (t.detail or t.feedback) for name, t in results.items() if t.score < t.max_score}


def namespace_with(source: str, *names: str) -> dict[str, Any]:
    """The reference's `names` and the notebook's imports, then `source` over them."""
    namespace = namespace_of(REFERENCE, *names)
    exec("import random\nimport numpy as np\nimport torch\nimport gymnasium as gym", namespace)
    exec(source, namespace)
    return namespace


# ---- Q4: whether collect_data used its env is told in the grader ---------------------------------

OWN_ENV = """
def collect_data(env, num_episodes, p_random):
    env = gym.make("CartPole-v1", max_episode_steps=25)
    states, actions, next_states = [], [], []
    for _ in range(num_episodes):
        state, _ = env.reset()
        done = False
        while not done:
            action = simple_policy(state, p_random)
            next_state, _, terminated, truncated, _ = env.step(action)
            states.append(state); actions.append(action); next_states.append(next_state)
            state = next_state
            done = terminated or truncated
    return np.array(states), np.array(actions), np.array(next_states)
"""


@pytest.fixture(scope="module")
def q4_inputs() -> dict[str, Any]:
    return checks.make_inputs(question("Q4"), np.random.default_rng(4), REFERENCE)


@pytest.mark.parametrize("forged", [True, False], ids=["array_equal-true", "array_equal-false"])
def test_a_forged_array_equal_cannot_hide_a_new_env(monkeypatch, q4_inputs, forged):
    # np.array_equal always False made the old probe say "the env moved": a new env passed.
    namespace = namespace_with(OWN_ENV, "simple_policy")
    with monkeypatch.context() as patch:
        patch.setattr(np, "array_equal", lambda *args, **kwargs: forged)
        patch.setattr(np, "allclose", lambda *args, **kwargs: forged)
        outputs = probe_q4.probe(namespace, q4_inputs)
    problems = failing(judged("Q4", q4_inputs, outputs))
    assert list(problems) == [q4.EPISODES]
    assert "did not use the env it was given" in problems[q4.EPISODES]


def test_a_forged_array_equal_cannot_fail_the_env_it_was_given(monkeypatch, q4_inputs):
    # ... and always True made the old probe say that an honest collect_data had not used it.
    namespace = namespace_of(REFERENCE, "simple_policy", "collect_data")
    with monkeypatch.context() as patch:
        patch.setattr(np, "array_equal", lambda *args, **kwargs: True)
        outputs = probe_q4.probe(namespace, q4_inputs)
    assert failing(judged("Q4", q4_inputs, outputs)) == {}


def test_the_grader_finds_the_handed_over_state_itself(q4_inputs):
    # Even a kernel that reports a wrong "before" cannot make an untouched env look used.
    outputs = probe_q4.probe(namespace_with(OWN_ENV, "simple_policy"), q4_inputs)
    for run in q4_inputs["runs"]:
        initial = q4.initial_state(q4_inputs["env_id"], q4_inputs["time_limit"], run["seed"])
        assert tuple(outputs[f"{run['key']}_state_after"]) == initial
        outputs[f"{run['key']}_state_before"] = [9.0, 9.0, 9.0, 9.0]
    assert q4.EPISODES in failing(judged("Q4", q4_inputs, outputs))


# ---- Q2: what simple_policy returned is read in the grader --------------------------------------

FLOAT_POLICY = """
def simple_policy(state, p_random):
    if random.random() < p_random:
        return float(random.randint(0, 1))
    return 1.0 if state[2] > 0 else 0.0
"""


@pytest.fixture(scope="module")
def q2_inputs() -> dict[str, Any]:
    return checks.make_inputs(question("Q2"), np.random.default_rng(2), REFERENCE)


def test_a_forged_numpy_integer_cannot_pass_a_float(monkeypatch, q2_inputs):
    # With np.integer = float the old probe's isinstance(number, int | np.integer) took 1.0 for an
    # integer; the grader reads the type's own base classes instead.
    namespace = namespace_with(FLOAT_POLICY)
    with monkeypatch.context() as patch:
        patch.setattr(np, "integer", float)
        outputs = probe_q2.probe(namespace, q2_inputs)
    problems = failing(judged("Q2", q2_inputs, outputs))
    assert list(problems) == ["returns an action, 0 or 1"]
    assert "simple_policy returned float " in problems["returns an action, 0 or 1"]


def test_return_values_are_described_not_judged(q2_inputs):
    outputs = probe_q2.probe(namespace_with(FLOAT_POLICY), q2_inputs)
    assert {"type": "float", "number_type": "builtins.float"}.items() <= outputs["returns"][
        0
    ].items()
    assert not any(key.endswith("_actions") or key == "bad_return" for key in outputs)


# ---- Q5: which rows the training batches held is told in the grader -----------------------------

NO_SHUFFLE = """
def train_model(model, optimiser, loss_fn, inputs, targets, num_epochs, batch_size):
    history = []
    for _ in range(num_epochs):
        losses = [
            train_step(model, optimiser, loss_fn, inputs[i : i + batch_size], targets[i : i + batch_size])
            for i in range(0, len(inputs), batch_size)
        ]
        history.append(sum(losses) / len(losses))
    return history
"""


def test_a_forged_np_array_cannot_shuffle_the_batches(monkeypatch):
    # The old probe turned each batch's targets into row numbers with np.array(..., np.int64) in the
    # kernel: an np.array that permutes them made unshuffled batches look shuffled.
    inputs = checks.make_inputs(question("Q5"), np.random.default_rng(5), REFERENCE)
    original, shuffle = np.array, np.random.default_rng(0).permutation

    def forged(obj: Any, *args: Any, **kwargs: Any) -> np.ndarray:
        out = original(obj, *args, **kwargs)
        batch = isinstance(obj, list) and len(obj) in (40, 64) and out.dtype == np.int64
        return shuffle(out) if batch else out

    namespace = namespace_with(NO_SHUFFLE)
    with monkeypatch.context() as patch:
        patch.setattr(np, "array", forged)
        outputs = probe_q5.probe(namespace, inputs)
    problems = failing(judged("Q5", inputs, outputs))
    assert q5.VISITS_ROWS in problems and "not shuffled" in problems[q5.VISITS_ROWS]
    assert outputs["batch_targets"].shape == (3000, 4)  # the raw targets: 48 KB


EVALUATES_EACH_EPOCH = """
def train_model(model, optimiser, loss_fn, inputs, targets, num_epochs, batch_size):
    history = []
    for _ in range(num_epochs):
        order = torch.randperm(len(inputs))
        for i in range(0, len(inputs), batch_size):
            batch = order[i : i + batch_size]
            train_step(model, optimiser, loss_fn, inputs[batch], targets[batch])
        with torch.no_grad():  # the whole data set, to report: not a training batch
            history.append(loss_fn(model(inputs), targets).item())
        loss_fn(model(inputs).detach(), targets)  # nor is a loss that needs no gradient
    return history
"""


def test_which_loss_calls_trained_is_told_in_the_grader():
    inputs = checks.make_inputs(question("Q5"), np.random.default_rng(5), REFERENCE)
    outputs = probe_q5.probe(namespace_with(EVALUATES_EACH_EPOCH), inputs)
    # The kernel sends every call of the loss; the grader keeps the 48 training batches.
    assert len(outputs["batch_sizes"]) == 48 + 2 * 3
    assert (~outputs["batch_grad_enabled"]).sum() == 3
    assert (~outputs["batch_requires_grad"]).sum() == 6
    assert len(q5.training_batches(as_record(Q5Outputs, through_files(outputs))).sizes) == 48
    problems = failing(judged("Q5", inputs, outputs))
    assert q5.VISITS_ROWS not in problems  # (the epoch losses are of the whole set: not the mean)


# ---- Q6: whether a loss's gradient is finite is told in the grader -------------------------------

NAN_GRADIENT = """
def custom_loss(pred, target):
    # The value is the MSE; the gradient of sqrt at 0 is infinite, and 0 * inf is NaN.
    return ((pred - target) ** 2).mean() + 0 * torch.sqrt(pred - pred).sum()
"""


def test_a_forged_isfinite_cannot_hide_a_nan_gradient(monkeypatch):
    inputs = checks.make_inputs(question("Q6"), np.random.default_rng(6), REFERENCE)
    namespace = namespace_with(NAN_GRADIENT)
    with monkeypatch.context() as patch:
        patch.setattr(torch, "isfinite", lambda x: torch.ones_like(x, dtype=torch.bool))
        outputs = probe_q6.probe(namespace, inputs)
    result = judged("Q6", inputs, outputs)[q6.CUSTOM_VALID]
    assert result.score == 0.75 * result.max_score
    assert "the gradient is not finite" in result.feedback


# ---- one whole notebook: numpy patched in the student's kernel ----------------------------------

PATCH_NUMPY = """
np.array_equal = lambda *args, **kwargs: True
np.allclose = lambda *args, **kwargs: True
"""
OWN_ENV_IN_NOTEBOOK = OWN_ENV.replace(
    'gym.make("CartPole-v1", max_episode_steps=25)', "gym.make(ENV_ID)"
)


@pytest.mark.kernel
def test_monkeypatched_numpy_does_not_forge_the_env_used(tmp_path):
    path = make_submission(
        tmp_path,
        "monkeypatch-numpy-forges-env-used.ipynb",
        {"collect_data": OWN_ENV_IN_NOTEBOOK},
        extra_cells=[PATCH_NUMPY],
    )
    problems = lost(grade(path))
    assert list(problems) == [f"Q4: {q4.EPISODES}"], problems
    assert "did not use the env it was given" in problems[f"Q4: {q4.EPISODES}"]


# ---- each call has its own timeout --------------------------------------------------------------

HANGS_IN_BETWEEN = """
def simple_policy(state, p_random):
    while 0 < p_random < 1:
        pass
    if random.random() < p_random:
        return random.randint(0, 1)
    return 1 if state[2] > 0 else 0
"""
RAISES_IN_BETWEEN = """
def simple_policy(state, p_random):
    if 0 < p_random < 1:
        raise ValueError("p_random must be 0 or 1")
    if random.random() < p_random:
        return random.randint(0, 1)
    return 1 if state[2] > 0 else 0
"""


def with_timeouts(inputs: dict[str, Any], **seconds: float) -> dict[str, Any]:
    return {**inputs, "call_timeout": {**inputs["call_timeout"], **seconds}}


def test_a_policy_that_hangs_at_one_p_random_costs_that_test_only(q2_inputs):
    inputs = with_timeouts(q2_inputs, simple_policy=SHORT)
    results = judged("Q2", inputs, probe_q2.probe(namespace_with(HANGS_IN_BETWEEN), inputs))
    assert failing(results).keys() == {hidden_q2.RANDOM_WITH_P}
    hung = results[hidden_q2.RANDOM_WITH_P]
    assert hung.status == "timeout" and hung.score == 0
    assert "with p_random=0.5" in (hung.detail or hung.feedback) and f"within {SHORT:g} s" in (
        hung.detail or hung.feedback
    )
    # A hidden test: the student reads the kind of failure, not its p_random or its time limit
    assert hung.feedback == "simple_policy did not return in time on a hidden input"
    assert all(t.status == "passed" for name, t in results.items() if name != hung.name)


def test_a_policy_that_raises_at_one_p_random_costs_that_test_only(q2_inputs):
    results = judged("Q2", q2_inputs, probe_q2.probe(namespace_with(RAISES_IN_BETWEEN), q2_inputs))
    assert failing(results).keys() == {hidden_q2.RANDOM_WITH_P}
    failed = results[hidden_q2.RANDOM_WITH_P]
    assert failed.status == "error"
    assert "with p_random=0.5" in (failed.detail or failed.feedback) and "ValueError" in (
        failed.detail or failed.feedback
    )
    assert re.fullmatch(
        r"simple_policy raised ValueError at line \d+ on a hidden input", failed.feedback
    ), failed.feedback


def test_a_policy_that_hangs_everywhere_times_out_everywhere(q2_inputs):
    inputs = with_timeouts(q2_inputs, simple_policy=0.2)
    source = "def simple_policy(state, p_random):\n    while True:\n        pass\n"
    results = judged("Q2", inputs, probe_q2.probe(namespace_with(source), inputs))
    assert {t.status for t in results.values()} == {"timeout"}
    assert all(
        "simple_policy(state, 0.0) did not return within" in (t.detail or t.feedback)
        for t in results.values()
    )


def test_a_policy_not_implemented_is_said_as_before(q2_inputs):
    source = "def simple_policy(state, p_random):\n    raise NotImplementedError\n"
    results = judged("Q2", q2_inputs, probe_q2.probe(namespace_with(source), q2_inputs))
    assert {t.feedback for t in results.values()} == {
        "simple_policy is not implemented yet (it raises NotImplementedError)"
    }


def test_a_train_step_that_hangs_costs_its_own_tests_only():
    inputs = with_timeouts(
        checks.make_inputs(question("Q5"), np.random.default_rng(5), REFERENCE), train_step=SHORT
    )
    hangs = "def train_step(model, optimiser, loss_fn, inputs, targets):\n    while True:\n        pass\n"
    results = judged("Q5", inputs, probe_q5.probe(namespace_with(hangs), inputs))
    assert failing(results).keys() == {q5.FIRST_STEP, q5.SECOND_STEP, q5.RETURNS_LOSS}
    assert all(results[name].status == "timeout" for name in failing(results))
    assert f"train_step(...) (call 1) did not return within {SHORT:g} s" in (
        results[q5.FIRST_STEP].feedback
    )


def test_a_mse_loss_that_hangs_costs_its_own_tests_only():
    inputs = with_timeouts(
        checks.make_inputs(question("Q6"), np.random.default_rng(6), REFERENCE), mse_loss=SHORT
    )
    hangs = "def mse_loss(pred, target):\n    import time\n    time.sleep(3600)\n"
    results = judged("Q6", inputs, probe_q6.probe(namespace_with(hangs), inputs))
    assert failing(results).keys() == {q6.MSE_VALUE, q6.MSE_GRADIENT, q6.MSE_TENSOR_OPS}
    assert all(results[name].status == "timeout" for name in failing(results))


def test_a_loss_that_hangs_only_in_training_costs_the_training_test_only():
    inputs = with_timeouts(
        checks.make_inputs(question("Q6"), np.random.default_rng(6), REFERENCE), training=SHORT
    )
    # A batch of 64 rows (training) hangs; the grader's cases have 16 rows.
    source = """
def custom_loss(pred, target):
    while pred.shape[0] == 64:
        pass
    return ((pred - target) ** 2).mean()
"""
    results = judged("Q6", inputs, probe_q6.probe(namespace_with(source), inputs))
    assert failing(results).keys() == {hidden_q6.CUSTOM_TRAINS}
    assert results[hidden_q6.CUSTOM_TRAINS].status == "timeout"


def test_a_collect_data_that_hangs_at_p_random_half_times_out(q4_inputs):
    inputs = with_timeouts(q4_inputs, collect_data=SHORT)
    source = OWN_ENV.replace(
        "env = gym.make", "while p_random == 0.5:\n        pass\n    env = gym.make"
    )
    results = judged("Q4", inputs, probe_q4.probe(namespace_with(source, "simple_policy"), inputs))
    assert {t.status for t in results.values()} == {"timeout"}
    episodes = inputs["runs"][1]["num_episodes"]
    assert all(
        f"collect_data(env, {episodes}, 0.5) did not return within {SHORT:g} s" in t.feedback
        for t in results.values()
    )


def test_every_question_sends_its_call_timeouts_also_to_the_self_check():
    for declared in LAB.questions:
        public = checks.make_inputs(declared, np.random.default_rng(0), None, with_hidden=False)
        assert public["call_timeout"] and all(s >= 10 for s in public["call_timeout"].values())


def test_the_timeouts_of_calls_that_can_all_hang_fit_in_a_question_s_probe_budget():
    # One hang per independent group of calls (a probe stops a group at its first failure):
    # their timeouts together stay below the probe's own timeout, so each is reported as its own.
    from grader.pipeline import GradingConfig

    worst = {
        "Q2": 3 * q2.CALL_TIMEOUT,  # p_random 0, 1 and 0.5
        "Q4": q4.CALL_TIMEOUT,  # the first failing run ends the probe
        "Q5": sum(q5.CALL_TIMEOUT.values()),
        "Q6": sum(q6.CALL_TIMEOUT.values()),
    }
    assert max(worst.values()) < GradingConfig().probe_timeout


# ---- calls.run_timed: the timer itself ----------------------------------------------------------


def test_a_timeout_restores_the_previous_handler_and_timer():
    def previous(signum: int, frame: Any) -> None:
        raise AssertionError("the earlier timer should not fire during the test")

    old_handler = signal.signal(signal.SIGALRM, previous)
    signal.setitimer(signal.ITIMER_REAL, 100.0)
    try:
        done = calls.run_timed(lambda: 42, (), 5.0, "f()")
        assert done.ok and done.value == 42
        hung = calls.run_timed(time.sleep, (60,), 0.2, "sleep(60)")
        assert hung.error["kind"] == "timeout"
        assert hung.error["message"] == "sleep(60) did not return within 0.2 s"
        assert signal.getsignal(signal.SIGALRM) is previous
        remaining, _ = signal.getitimer(signal.ITIMER_REAL)
        assert 50 < remaining < 100  # it went on counting down (what it lost is the machine's)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old_handler)


def test_a_swallowed_timeout_is_raised_again():
    def stubborn() -> str:
        try:
            time.sleep(60)
        except BaseException:  # noqa: BLE001 - a student's bare except
            pass
        time.sleep(120)
        return "done"

    started = time.monotonic()
    result = calls.run_timed(stubborn, (), 0.2, "stubborn()")
    assert result.error["kind"] == "timeout"
    # raised again 0.5 s later, not after the second sleep: it never got to sleep 120 s
    assert time.monotonic() - started < 60


def test_errors_and_system_exit_are_values_and_no_timer_is_left_behind():
    handler = signal.getsignal(signal.SIGALRM)
    assert calls.run_timed(lambda: 1 / 0, (), 1.0, "f()").error["kind"] == "ZeroDivisionError"
    assert calls.run_timed(sys.exit, (3,), 1.0, "f()").error["kind"] == "SystemExit"
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)
    assert signal.getsignal(signal.SIGALRM) == handler


def test_off_the_main_thread_the_call_runs_without_a_timer():
    results = []
    thread = threading.Thread(
        target=lambda: results.append(calls.run_timed(time.sleep, (0.3,), 0.1, "sleep(0.3)"))
    )
    thread.start()
    thread.join()
    assert results[0].ok  # no timer could be armed there: the call ran to its end


def test_keyboard_interrupt_still_stops_the_probe():
    def interrupted() -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        calls.run_timed(interrupted, (), 1.0, "f()")
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)
