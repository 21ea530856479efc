"""Q4 collect_data: differently written answers get full marks, and each mistake loses exactly its own
test's points with feedback that names it.

Where each mistake lands (one test each):
- states stored after updating the state (off by one)  -> physics: the order of the rows, the
  episodes and the actions are also read off next_states, so only the physics test sees it;
- ignores truncated, one episode too few, resets only once, makes its own env -> episodes;
- ignores its p_random (always passes 0)                -> policy.
The unit tests at the top call `check` on hand-made probe outputs, without a kernel. The whole
notebooks below are graded in this process (tests/in_process.py, shown to grade as a kernel does
by tests/test_in_process.py, which also grades a differently written answer in a real kernel).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from corpus import lost, make_submission, mutated
from in_process import grade_in_process
from lab3 import LAB, items_of, namespace_of, probe, question

from grader import checks
from grader.labs.lab3 import cartpole
from grader.labs.lab3.questions import q4
from grader.model.runs import ProbeRun
from grader.reference import load_reference

probe_q4 = probe("q4")

Q4 = "Q4: "
SHAPES, PHYSICS, CHAIN, EPISODES, POLICY = q4.SHAPES, q4.PHYSICS, q4.CHAIN, q4.EPISODES, q4.POLICY


# ------------------------------------------------------------------ check() on hand-made outputs


def test_the_replay_is_a_step_of_gymnasium_s_own_cartpole_from_each_row():
    """cartpole.replay steps every row at once (gymnasium's vectorised CartPole): each row's
    observation is, bit for bit, what one step of the single environment gives from that state;
    NaN where no step can be taken (an action other than 0 or 1, a state that is not finite)."""
    rng = np.random.default_rng(5)
    states = np.concatenate([rng.uniform(-0.3, 0.3, (200, 4)), rng.normal(0, 4, (200, 4))])
    states = states.astype(np.float32)
    actions = rng.integers(0, 2, len(states)).astype(np.float64)
    states[3, 1], states[4, 2], actions[5], actions[6] = np.nan, np.inf, 2, 0.5
    env = gym.make(cartpole.ENV_ID).unwrapped
    expected = np.full(states.shape, np.nan)
    for i, (state, action) in enumerate(zip(states, actions, strict=True)):
        if action in (0, 1) and np.isfinite(state).all():
            env.state, env.steps_beyond_terminated = state.astype(np.float64), None
            expected[i] = env.step(int(action))[0]
    replayed = cartpole.replay(states, actions)
    assert replayed.tobytes() == expected.tobytes()
    assert np.isnan(replayed).any(axis=1).sum() == 4


@pytest.fixture(scope="module")
def reference():
    return load_reference(LAB)


@pytest.fixture(scope="module")
def inputs(reference):
    return checks.make_inputs(question("Q4"), np.random.default_rng(4), reference)


def _outputs_of(reference, inputs, source: str | None = None) -> dict:
    """What the probe returns for the solution's collect_data (or for `source`), run in-process."""
    namespace = namespace_of(reference, "simple_policy", "collect_data")
    if source is not None:
        exec(source, namespace)
    return probe_q4.probe(namespace, inputs)


@pytest.fixture(scope="module")
def solution_outputs(reference, inputs):
    return _outputs_of(reference, inputs)


def _lost(inputs, outputs, reference, status="ok") -> dict[str, str]:
    results = checks.check(
        question("Q4"), inputs, ProbeRun("Q4", status, outputs, "stopped after 60 s")
    )
    return {r.name: (r.detail or r.feedback) for r in results if r.score < r.max_score}


def _copy(outputs: dict) -> dict:
    return {k: v.copy() if isinstance(v, np.ndarray) else v for k, v in outputs.items()}


def test_the_checks_name_the_rubric_tests():
    assert [item.name for item in items_of("Q4")] == [SHAPES, PHYSICS, CHAIN, EPISODES, POLICY]


def test_the_solution_passes(inputs, solution_outputs, reference):
    assert _lost(inputs, solution_outputs, reference) == {}


def test_an_extra_axis_costs_the_shapes_test_only(inputs, solution_outputs, reference):
    outputs = _copy(solution_outputs)
    outputs["p0_actions"] = outputs["p0_actions"][:, None]
    assert list(_lost(inputs, outputs, reference)) == [SHAPES]
    assert "actions has shape" in _lost(inputs, outputs, reference)[SHAPES]


def test_an_unreadable_return_value_fails_every_test(inputs, solution_outputs, reference):
    outputs = _copy(solution_outputs)
    outputs["p0_return_problem"] = "a tuple of length 2"
    feedback = _lost(inputs, outputs, reference)
    assert set(feedback) == {SHAPES, PHYSICS, CHAIN, EPISODES, POLICY}
    assert "returned a tuple of length 2" in feedback[SHAPES]


def test_states_after_the_step_cost_the_physics_test_only(inputs, solution_outputs, reference):
    outputs = _copy(solution_outputs)
    outputs["p0_states"] = outputs["p0_next_states"].copy()
    feedback = _lost(inputs, outputs, reference)
    assert list(feedback) == [PHYSICS]
    assert "you stored the state after updating it" in feedback[PHYSICS]


def test_rows_out_of_order_cost_the_chain_test_only(inputs, solution_outputs, reference):
    outputs = _copy(solution_outputs)
    for name in ("states", "actions", "next_states"):
        outputs[f"p0_{name}"][[5, 6]] = outputs[f"p0_{name}"][[6, 5]]  # mid-episode
    feedback = _lost(inputs, outputs, reference)
    assert list(feedback) == [CHAIN]
    assert "does not follow row" in feedback[CHAIN]


def test_a_missing_episode_costs_the_episodes_test_only(inputs, solution_outputs, reference):
    outputs = _copy(solution_outputs)
    states, next_states = outputs["p_half_states"], outputs["p_half_next_states"]
    last_start = np.flatnonzero(np.any(next_states[:-1] != states[1:], axis=1))[-1] + 1
    for name in ("states", "actions", "next_states"):
        outputs[f"p_half_{name}"] = outputs[f"p_half_{name}"][:last_start]
    feedback = _lost(inputs, outputs, reference)
    assert list(feedback) == [EPISODES]
    assert f"not num_episodes = {inputs['runs'][1]['num_episodes']}" in feedback[EPISODES]


def test_an_unused_env_costs_the_episodes_test_only(inputs, solution_outputs, reference):
    # The env's state after the call is the one it was handed over in.
    outputs = _copy(solution_outputs) | {"p0_state_after": solution_outputs["p0_state_before"]}
    feedback = _lost(inputs, outputs, reference)
    assert list(feedback) == [EPISODES]
    assert "did not use the env it was given" in feedback[EPISODES]


def test_no_random_actions_cost_the_policy_test_only(inputs, solution_outputs, reference):
    never_random = _outputs_of(
        reference,
        {**inputs, "runs": [{**run, "p_random": 0.0} for run in inputs["runs"]]},
    )
    outputs = _copy(solution_outputs)
    for name in ("states", "actions", "next_states"):
        outputs[f"p_half_{name}"] = never_random[f"p_half_{name}"]
    feedback = _lost(inputs, outputs, reference)
    assert list(feedback) == [POLICY]
    assert "none of 600 actions was random" in feedback[POLICY]


def test_a_function_that_cannot_run_gets_zero_everywhere(inputs, reference):
    error = {"kind": "NotImplementedError", "message": "", "excerpt": ""}
    feedback = _lost(inputs, {"errors": {"collect_data": error}}, reference)
    assert set(feedback) == {SHAPES, PHYSICS, CHAIN, EPISODES, POLICY}
    assert all("not implemented" in text for text in feedback.values())
    timed_out = _lost(inputs, {}, reference, status="timeout")
    assert all("did not finish in time" in text for text in timed_out.values())


def test_the_runs_are_decisive(inputs):
    # Enough p_random = 0.5 steps for the rate test (and every run asks for several episodes).
    low, high = q4.bounds(q4.MAX_POLICY_ROWS, 0.25)
    assert 0 < low and high < q4.MAX_POLICY_ROWS / 2
    assert all(run["num_episodes"] >= 5 for run in inputs["runs"])


# ---------------------------------------------------------------- whole notebooks, graded for real

LOOP = """
def collect_data(env, num_episodes, p_random):
    states, actions, next_states = [], [], []
    {setup}
    for _ in range({episodes}):
        {reset}
        done = False
        while not done:
            action = simple_policy(state, {p_random})
            next_state, reward, terminated, truncated, info = env.step(action)
            {record}
            done = {done}
    return np.array(states), np.array(actions), np.array(next_states)
"""
RECORD = "states.append(state); actions.append(action); next_states.append(next_state); state = next_state"


def loop(**changes: str) -> str:
    """The solution's loop with some of its pieces changed."""
    pieces = {
        "setup": "",
        "episodes": "num_episodes",
        "reset": "state, info = env.reset()",
        "p_random": "p_random",
        "record": RECORD,
        "done": "terminated or truncated",
    }
    return LOOP.format(**(pieces | changes))


WRONG = {
    "off-by-one-states.ipynb": (
        loop(
            record="state = next_state; states.append(state); actions.append(action); "
            "next_states.append(next_state)"
        ),
        {PHYSICS: "you stored the state after updating it"},
    ),
    "ignores-truncated.ipynb": (
        loop(done="terminated"),
        {EPISODES: "your episodes ran past the time limit: stop when truncated is True too"},
    ),
    "one-episode-too-few.ipynb": (
        loop(episodes="num_episodes - 1"),
        {EPISODES: "episodes, not num_episodes = "},
    ),
    "resets-only-once.ipynb": (
        loop(setup="state, info = env.reset()", reset="pass"),
        {EPISODES: "Call env.reset() at the start of every episode, not only once"},
    ),
    "ignores-p-random.ipynb": (
        loop(p_random="0"),
        {POLICY: "must pass its p_random on to simple_policy"},
    ),
    "makes-its-own-env.ipynb": (
        loop(setup="env = gym.make(ENV_ID)"),
        {EPISODES: "did not use the env it was given"},
    ),
    # Every episode starts from the same state (the notebook says: do not seed the env). The
    # probe's env is seeded by its caller; a seeded reset per episode repeats the first state.
    "seeded-reset.ipynb": (
        mutated("collect_data", "env.reset()", "env.reset(seed=SEED)"),
        {
            EPISODES: (
                "every episode starts from the same state ([",
                "]): env.reset() given a fixed seed? Call env.reset() without a seed",
            )
        },
    ),
    # Seeded once, before the first episode: each call's episodes differ, but two calls on
    # differently seeded envs start alike.
    "seeds-once.ipynb": (
        loop(setup="env.reset(seed=SEED)"),
        {EPISODES: "although their caller seeded their envs differently"},
    ),
    # A few seeds in turn: some episodes of one call start alike (at p_random = 0 every episode
    # has 25 steps, so the seeds are 0, 1, 2, 0, ...).
    "seeds-in-turn.ipynb": (
        loop(reset="state, info = env.reset(seed=len(states) % 3)"),
        {EPISODES: ("episodes 1 and 4 start from the same state", "env.reset() given a seed?")},
    ),
}


@pytest.mark.parametrize("filename", sorted(WRONG))
@pytest.mark.kernel
def test_each_mistake_loses_its_own_points(tmp_path, filename):
    source, expected = WRONG[filename]
    results = grade_in_process(
        make_submission(tmp_path, filename, {"collect_data": source}), only="Q4"
    )
    q4_lost = {k[len(Q4) :]: v for k, v in lost(results).items() if k.startswith(Q4)}
    assert set(q4_lost) == set(expected), q4_lost
    for name, words in expected.items():
        for fragment in (words,) if isinstance(words, str) else words:
            assert fragment in q4_lost[name]


@pytest.mark.kernel
def test_the_solution_gets_full_marks(tmp_path):
    results = grade_in_process(make_submission(tmp_path, "solution.ipynb"), only="Q4")
    assert results.question("Q4").score == results.question("Q4").max_score, lost(results)


RIGHT = {
    "returns-lists.ipynb": """
        def collect_data(env, num_episodes, p_random):
            states, actions, next_states = [], [], []
            for _ in range(num_episodes):
                state, _ = env.reset()
                done = False
                while not done:
                    action = simple_policy(state, p_random)
                    next_state, _, terminated, truncated, _ = env.step(action)
                    states.append(state.tolist())
                    actions.append(int(action))
                    next_states.append(list(next_state))
                    state = next_state
                    done = terminated or truncated
            return states, actions, next_states
        """,
    "returns-tensors.ipynb": """
        def collect_data(env, num_episodes, p_random):
            states, actions, next_states = [], [], []
            for _ in range(num_episodes):
                state, _ = env.reset()
                done = False
                while not done:
                    action = simple_policy(state, p_random)
                    next_state, _, terminated, truncated, _ = env.step(action)
                    states.append(torch.as_tensor(state))
                    actions.append(action)
                    next_states.append(torch.as_tensor(next_state))
                    state = next_state
                    done = terminated or truncated
            return torch.stack(states), torch.tensor(actions), torch.stack(next_states)
        """,
    "preallocated-arrays.ipynb": """
        def collect_data(env, num_episodes, p_random):
            capacity = num_episodes * 500  # CartPole-v1 never runs longer
            states = np.zeros((capacity, 4), dtype=np.float32)
            next_states = np.zeros((capacity, 4), dtype=np.float32)
            actions = np.zeros(capacity, dtype=np.int64)
            n = 0
            for _ in range(num_episodes):
                state, _ = env.reset()
                done = False
                while not done:
                    actions[n] = simple_policy(state, p_random)
                    states[n] = state
                    state, _, terminated, truncated, _ = env.step(actions[n])
                    next_states[n] = state
                    n += 1
                    done = terminated or truncated
            return states[:n], actions[:n], next_states[:n]
        """,
    "vstack-while-true.ipynb": """
        def collect_data(env, num_episodes, p_random):
            states, next_states = np.empty((0, 4)), np.empty((0, 4))
            actions = np.empty(0, dtype=int)
            for episode in range(num_episodes):
                obs, _ = env.reset()
                while True:
                    action = simple_policy(obs, p_random)
                    new_obs, _, terminated, truncated, _ = env.step(action)
                    states = np.vstack([states, obs])
                    next_states = np.vstack([next_states, new_obs])
                    actions = np.append(actions, action)
                    obs = new_obs
                    if terminated or truncated:
                        break
            return states, actions, next_states
        """,
}


@pytest.mark.parametrize("filename", sorted(RIGHT))
@pytest.mark.kernel
def test_differently_written_answers_get_full_marks(tmp_path, filename):
    results = grade_in_process(
        make_submission(tmp_path, filename, {"collect_data": RIGHT[filename]}), only="Q4"
    )
    assert results.question("Q4").score == results.question("Q4").max_score, lost(results)
