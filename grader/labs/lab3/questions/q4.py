"""Q4 collect_data: the rows are real CartPole steps, in time order, from num_episodes whole episodes
run on the env it is given, with actions from simple_policy at the given p_random.

The kernel calls collect_data twice on seeded envs with a short time limit (so that most episodes are
truncated): once with p_random = 0, where every action must be the sensible one, and once with
p_random = 0.5, with enough steps to tell the rate of random actions apart. The grader replays every
row through gymnasium's own CartPole, then reads the episodes off the data.

Each mistake is judged once, by the test it belongs to. The other tests look past it: a states
column that holds the state after the step fails the physics test only, because the rows' order and
the episodes are also read off next_states and the actions, and the actions are judged against the
state they were chosen in.

The caller seeds env once; collect_data must not (the notebook says so). Its resets then start every
episode from a new random state, so episodes that start alike (every one, two of one call, or the
first of two calls on differently seeded envs) show an env.reset() given a seed: the episodes test.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from grader.checks.common import Judges, Verdict
from grader.kernel_side.artefact_io import as_data, as_record
from grader.labs.lab3.cartpole import ENV_ID, past_limits, replay, sensible_actions
from grader.labs.lab3.probes.records import Q4_ARRAYS, Q4Call, Q4Inputs, Q4Outputs
from grader.labs.lab3.stats import bounds
from grader.model.lab import Lend, Mistake, Question, Test

if TYPE_CHECKING:
    from grader.reference import Reference

TIME_LIMIT = 25  # steps; the sensible policy lasts longer, so most episodes end by truncation
RESET_BOUND = 0.05  # env.reset() draws every variable uniformly from [-0.05, 0.05]
TOLERANCE = {"rtol": 1e-5, "atol": 1e-5}  # float32 observations replayed in float64
THRESHOLD_MARGIN = 1e-5  # float32 rounding at the termination thresholds
MAX_POLICY_ROWS = 600  # the p_random = 0.5 rate is counted on this many rows
MIN_POLICY_ROWS = 100
P_HALF = 0.5  # the second call's p_random: enough random actions to count their rate
# Seconds for one call of collect_data: a correct one (at most a thousand steps) takes well under one.
# The probe stops at the first call that fails, so one hang (after at most one correct call) must
# end within the question's probe budget (60 s) to be reported as the call's own timeout.
CALL_TIMEOUT = 30.0

SHAPES = "returns arrays of the right shapes"
PHYSICS = "each next state follows from its state and action"
CHAIN = "rows chain within an episode"
EPISODES = "runs num_episodes episodes on env, from reset to end"
POLICY = "actions follow simple_policy at the given p_random"
UNSEEDED_RESET = (
    "Call env.reset() without a seed: the caller seeds env once, and each reset then starts the "
    "next episode from a new random state"
)
# collect_data calls simple_policy: the grader lends it the reference's (the self-check cannot).
LENT = Lend("collect_data", "simple_policy")

# The bounds of the policy's test on a whole MAX_POLICY_ROWS at P_HALF (half its actions random,
# half of those not the sensible one), made as the module is imported: `bounds` keeps them, and a
# batch's forkserver makes them once for all its workers
bounds(MAX_POLICY_ROWS, P_HALF / 2)


def make_inputs(rng: np.random.Generator, reference: Reference | None) -> dict[str, Any]:
    # Two calls: p_random = 0 (few episodes) and p_random = 0.5 (enough steps for the rate).
    episodes = {"p0": int(rng.integers(6, 10)), "p_half": int(rng.integers(36, 44))}
    calls = [
        Q4Call(key, p_random, episodes[key], int(rng.integers(2**31)))
        for key, p_random in (("p0", 0.0), ("p_half", P_HALF))
    ]
    inputs = Q4Inputs(
        env_id=ENV_ID,
        time_limit=TIME_LIMIT,
        runs=[as_data(call) for call in calls],
        call_timeout={"collect_data": CALL_TIMEOUT},
    )
    return as_data(inputs)


# ---------------------------------------------------------------- reading what the kernel returned


@dataclass(frozen=True)
class Run:
    """One call of collect_data and its rows, as (N, 4), (N,) and (N, 4) float arrays."""

    call: str  # how the student would write the call, for the feedback
    p_random: float
    num_episodes: int
    env_used: bool
    states: np.ndarray
    actions: np.ndarray
    next_states: np.ndarray


def _shape_problem(states: np.ndarray, actions: np.ndarray, next_states: np.ndarray) -> str:
    if states.size == 0:
        return "collect_data returned no rows: it should record one row per step"
    n = len(states) if states.ndim else 0
    if states.ndim != 2 or states.shape[1:] != (4,) or next_states.shape != states.shape:
        return (
            f"states has shape {states.shape}, actions {actions.shape} and next_states "
            f"{next_states.shape}: expected (N, 4), (N,) and (N, 4), one row per step"
        )
    if actions.shape != (n,):
        return f"actions has shape {actions.shape}: expected ({n},), one action per row of states"
    bad = actions[~np.isin(actions, (0, 1))]
    if bad.size:
        return f"actions holds {bad[0]:g}: every action is 0 or 1 (the action passed to env.step)"
    return ""


def _usable(states: np.ndarray, actions: np.ndarray, next_states: np.ndarray) -> tuple | None:
    """The arrays reshaped to (N, 4), (N,), (N, 4) when their sizes allow it (else None), so that a
    shape mistake (an extra axis, a transposed array) costs the shapes test only."""
    if states.ndim == 2 and states.shape[0] == 4 and states.shape[1] != 4:
        states, next_states = states.T, next_states.T
    n = states.size // 4
    if n == 0 or states.size != 4 * n or next_states.size != 4 * n or actions.size != n:
        return None
    return states.reshape(n, 4), actions.reshape(n), next_states.reshape(n, 4)


def read_runs(inputs: Q4Inputs, outputs: Q4Outputs) -> tuple[list[Run], str]:
    """The runs the other tests can judge, and the first shape problem (\"\" when there is none)."""
    runs, problem = [], ""
    for spec in inputs.calls():
        result = outputs.result(spec.key)
        call = f"collect_data(env, {spec.num_episodes}, {spec.p_random})"
        returned = "nothing" if result.return_problem is None else result.return_problem
        if returned:
            message = (
                f"collect_data should return three arrays (states, actions, next_states); "
                f"it returned {returned}"
            )
            return [], problem or f"{call}: {message}"
        arrays = [np.asarray(getattr(result, name)) for name in Q4_ARRAYS]
        problem = problem or (f"{call}: {p}" if (p := _shape_problem(*arrays)) else "")
        usable = _usable(*arrays)
        if usable is None:
            return [], problem
        used = env_used(inputs, spec, outputs)
        runs.append(Run(call, float(spec.p_random), int(spec.num_episodes), used, *usable))
    return runs, problem


@functools.cache
def initial_state(env_id: str, time_limit: int, seed: int) -> tuple[float, ...]:
    """The state of an env made and seeded as the probe makes the one it hands to collect_data."""
    env = gym.make(env_id, max_episode_steps=time_limit)
    env.reset(seed=seed)
    state = tuple(float(v) for v in env.unwrapped.state)
    env.close()
    return state


def env_used(inputs: Q4Inputs, spec: Q4Call, outputs: Q4Outputs) -> bool:
    """Did collect_data step or reset the env it was given? Not if the env's state after the call is
    still the one it was handed over in: the state the grader's own env has after the same seeded
    reset, or the state the kernel saw before the call (the same, unless gymnasium differs there)."""
    result = outputs.result(spec.key)
    if result.state_after is None:  # not observed: give the benefit of the doubt
        return True
    after = tuple(float(v) for v in result.state_after)
    before = tuple(float(v) for v in result.state_before or ())
    initial = initial_state(inputs.env_id, int(inputs.time_limit), int(spec.seed))
    return after not in (initial, before)


# ---------------------------------------------------------------------- replaying and reading rows


def same(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row by row: are the two states equal (to float32 precision)?"""
    return np.isclose(a, b, **TOLERANCE).all(axis=-1)


def reset_like(state: np.ndarray) -> bool:
    return bool(np.all(np.abs(state) <= RESET_BOUND + 1e-6))


@dataclass(frozen=True)
class Reading:
    """What the replay says about one run's rows."""

    predicted: np.ndarray  # CartPole's next state from each (states[i], actions[i])
    physics_ok: np.ndarray  # (N,) next_states[i] is that state
    next_follows: np.ndarray  # (N-1,) row i+1 is the step after row i, judged from next_states
    ended: np.ndarray  # (N,) next_states[i] is past a termination threshold (or just at it)
    terminated: np.ndarray  # (N,) ... clearly past it
    episodes: list[tuple[int, int]]  # first and last row of each episode
    early: list[int]  # rows after which an episode stopped early and a new one was reset
    disorder: list[int]  # rows after which the next row of the same episode does not follow


def read(run: Run, env_id: str, time_limit: int) -> Reading:
    s, a, s2 = run.states, run.actions, run.next_states
    predicted = replay(s, a, env_id)
    physics_ok = same(predicted, s2)
    # Row i+1 follows row i if it starts where row i ended, or if either column alone is a
    # trajectory (so that one wrong column does not also break the order of the rows).
    next_follows = same(replay(s2[:-1], a[1:], env_id), s2[1:])
    follows = same(s2[:-1], s[1:]) | next_follows | same(predicted[:-1], s[1:])
    # An episode's end shows in next_states, or in the replay when next_states is the wrong column.
    ended = past_limits(s2, -THRESHOLD_MARGIN, env_id) | past_limits(
        predicted, -THRESHOLD_MARGIN, env_id
    )
    episodes, early, disorder = [], [], []
    start = 0
    for i in np.flatnonzero(~follows):
        if ended[i] or i - start + 1 >= time_limit:
            episodes.append((start, int(i)))  # an episode ended here and the env was reset
            start = int(i) + 1
        elif reset_like(s[i + 1]):
            early.append(int(i))  # the episode stopped too soon, then the env was reset
            episodes.append((start, int(i)))
            start = int(i) + 1
        else:
            disorder.append(int(i))  # still the same episode, but the rows do not follow
    episodes.append((start, len(s) - 1))
    terminated = past_limits(s2, THRESHOLD_MARGIN, env_id)
    return Reading(
        predicted, physics_ok, next_follows, ended, terminated, episodes, early, disorder
    )


def show(state: np.ndarray) -> str:
    return np.array2string(np.asarray(state, dtype=float), precision=4, suppress_small=True)


# -------------------------------------------------------------------------------------- the checks


def physics_problem(run: Run, reading: Reading) -> str:
    wrong = np.flatnonzero(~reading.physics_ok)
    if not wrong.size:
        return ""
    n, total = wrong.size, len(run.states)
    equal = same(run.states, run.next_states)
    if np.mean(equal) > 0.5:
        # Which column holds the real trajectory tells which of the two was stored at the wrong time.
        states_move_on = np.sum(same(reading.predicted[:-1], run.states[1:])) > np.sum(
            reading.next_follows
        )
        fix = (
            "next_states[i] is the state before the step: append the state env.step returns"
            if states_move_on
            else "you stored the state after updating it. Append the state you step from to "
            "states before you update it, and the state env.step returns to next_states"
        )
        return f"states[i] equals next_states[i] in {np.sum(equal)} of {total} rows: {fix}"
    first_states = np.concatenate(
        [np.repeat(run.states[a : a + 1], b - a + 1, axis=0) for a, b in reading.episodes]
    )
    if len(run.states) > len(reading.episodes) and same(run.states, first_states).all():
        return (
            "states[i] is the episode's first state in every row: after each step, the next "
            "state becomes the current one (state = next_state)"
        )
    i = wrong[0]
    return (
        f"in {n} of {total} rows next_states[i] is not the state env.step(actions[i]) leads to "
        f"from states[i]; e.g. row {i}: from {show(run.states[i])} action {run.actions[i]:g} leads "
        f"to {show(reading.predicted[i])}, but next_states[{i}] is {show(run.next_states[i])}"
    )


def chain_problem(run: Run, reading: Reading) -> str:
    if not reading.disorder:
        return ""
    i = reading.disorder[0]
    return (
        f"row {i + 1} does not follow row {i} although the episode had not ended: "
        f"next_states[{i}] is {show(run.next_states[i])} but states[{i + 1}] is "
        f"{show(run.states[i + 1])}. Record the rows in time order, one per step (within an "
        "episode, next_states[i] is states[i + 1])"
    )


def episodes_problem(run: Run, reading: Reading, time_limit: int) -> str:
    if not run.env_used:
        return (
            "collect_data did not use the env it was given (the env had not moved after the call): "
            "run the episodes on env itself; do not make a new environment with gym.make (the "
            "caller seeds env and sets its time limit)"
        )
    episodes, k = reading.episodes, run.num_episodes
    lengths = [b - a + 1 for a, b in episodes]
    # Episodes that went on past their end: after terminating, or after the time limit.
    after_end = [j for j, (a, b) in enumerate(episodes) if reading.terminated[a:b].any()]
    too_long = [j for j, length in enumerate(lengths) if length > time_limit]
    if (after_end or too_long) and len(episodes) < k:
        return (
            f"your data holds {len(episodes)} episode(s), not {k}: after an episode ended, the next "
            "one went on from where it stopped. Call env.reset() at the start of every episode, "
            "not only once"
        )
    if after_end:
        return (
            f"episode {after_end[0] + 1} went on after it terminated (the pole fell or the cart "
            "left the track): stop each episode when terminated is True"
        )
    if too_long:
        return (
            "your episodes ran past the time limit: stop when truncated is True too (episode "
            f"{too_long[0] + 1} has {lengths[too_long[0]]} steps; env truncates its episodes "
            f"after {time_limit})"
        )
    if len(episodes) != k:
        return (
            f"your data holds {len(episodes)} episodes, not num_episodes = {k}: run exactly "
            "num_episodes episodes"
        )
    last = len(run.states) - 1
    unfinished = list(reading.early) + (
        [last] if not reading.ended[last] and lengths[-1] < time_limit else []
    )
    if unfinished:
        j = next(j for j, (a, b) in enumerate(episodes) if b == unfinished[0])
        return (
            f"episode {j + 1} stopped after {lengths[j]} steps although it had neither terminated "
            "nor been truncated: run each episode until terminated or truncated is True"
        )
    # A start is judged only where the row's physics holds (else the physics test has it).
    for j, (a, _) in enumerate(episodes):
        if reading.physics_ok[a] and not reset_like(run.states[a]):
            return (
                f"episode {j + 1} starts from {show(run.states[a])}, not from a state env.reset() "
                "returns (all four values within ±0.05): start every episode with env.reset()"
            )
    return ""


def episode_starts(run: Run, reading: Reading) -> np.ndarray:
    """The first state of each episode that starts as env.reset() starts one (where the row's
    physics holds: else the states column is the physics test's mistake)."""
    firsts = [a for a, _ in reading.episodes]
    return np.array(
        [run.states[a] for a in firsts if reading.physics_ok[a] and reset_like(run.states[a])]
    ).reshape(-1, 4)


def seeded_reset_problem(readings: list[tuple[Run, Reading]]) -> str:
    """Why the episodes' first states show that collect_data seeds the env itself ("" when they
    do not): an env seeded once by its caller starts every episode from a new random state, so two
    episodes that start alike, within a call or across calls on differently seeded envs, were
    reset with a seed of collect_data's own (the notebook asks for env.reset() without one)."""
    starts = [(run, episode_starts(run, reading)) for run, reading in readings]
    for run, first in starts:
        if len(first) > 1 and same(first[1:], first[0]).all():
            return (
                f"{run.call}: every episode starts from the same state ({show(first[0])}): "
                f"env.reset() given a fixed seed? {UNSEEDED_RESET}"
            )
        for j in range(1, len(first)):
            if (earlier := np.flatnonzero(same(first[:j], first[j]))).size:
                return (
                    f"{run.call}: episodes {earlier[0] + 1} and {j + 1} start from the same "
                    f"state ({show(first[j])}): env.reset() given a seed? {UNSEEDED_RESET}"
                )
    for (run, first), (other, other_first) in zip(starts, starts[1:], strict=False):
        if len(first) and len(other_first) and same(first[0], other_first[0]):
            return (
                f"{run.call} and {other.call} start from the same state ({show(first[0])}) "
                "although their caller seeded their envs differently: does collect_data seed env "
                f"itself (env.reset(seed=...))? {UNSEEDED_RESET}"
            )
    return ""


def _pre_step_states(run: Run, reading: Reading) -> np.ndarray:
    """The state each action was chosen in: states[i] where the row's physics holds, else the
    previous row's next state where that one leads on; NaN where neither is known."""
    known = np.full(run.states.shape, np.nan)
    known[reading.physics_ok] = run.states[reading.physics_ok]
    from_previous = np.concatenate([[False], reading.next_follows]) & ~reading.physics_ok
    known[from_previous] = run.next_states[np.flatnonzero(from_previous) - 1]
    return known


def _policy_against(run: Run, chosen_in: np.ndarray) -> str | None:
    """What is wrong with the actions if each was chosen in chosen_in[i] ("" nothing; None when
    too few of those states are known to tell)."""
    judged = np.isfinite(chosen_in[:, 2]) & (chosen_in[:, 2] != 0)
    if judged.sum() < min(MIN_POLICY_ROWS, len(run.states) // 2):
        return None
    sensible = sensible_actions(chosen_in[judged])
    actions = run.actions[judged]
    if run.p_random == 0:
        wrong = int(np.sum(actions != sensible))
        if not wrong:
            return ""
        hint = (
            "collect_data must pass its own p_random on to simple_policy"
            if wrong > 0.1 * len(actions)
            else "choose each action with simple_policy(state, p_random) from the current state"
        )
        return (
            f"with p_random=0 simple_policy always gives the sensible action, but {wrong} of "
            f"{len(actions)} actions were not: {hint}"
        )
    # With p_random > 0 the rate of non-sensible actions, on a fixed number of rows.
    n = min(MAX_POLICY_ROWS, len(actions))
    off = int(np.sum(actions[:n] != sensible[:n]))
    expected = run.p_random / 2  # a random action, which is wrong half of the time
    low, high = bounds(n, expected)
    if low <= off <= high:
        return ""
    if off == 0:
        return (
            f"with p_random={run.p_random} none of {n} actions was random: collect_data must "
            "pass its p_random on to simple_policy (simple_policy(state, p_random))"
        )
    return (
        f"with p_random={run.p_random}, {off} of {n} actions differed from the sensible action; "
        f"simple_policy(state, {run.p_random}) gives about {round(expected * n)}: collect_data "
        "must pass its p_random on to simple_policy"
    )


def policy_problem(run: Run, reading: Reading) -> str:
    # Judge each action against the state it was stepped from or, when the states column is wrong
    # (the physics test's mistake), against the row's own states[i]: either one may pass.
    answers = [
        answer
        for chosen_in in (_pre_step_states(run, reading), run.states)
        if (answer := _policy_against(run, chosen_in)) is not None
    ]
    if "" in answers:
        return ""
    if answers:
        return answers[0]
    return (
        "could not tell which state each action was chosen in (see the physics test): "
        "choose each action with simple_policy(state, p_random) from the state you step from"
    )


def _first(problems: list[tuple[Run, str]]) -> str:
    return next((f"{run.call}: {problem}" for run, problem in problems if problem), "")


def _verdict(name: str, problem: str) -> Verdict:
    return Verdict.failed(name, problem) if problem else Verdict.passed(name)


def check_collect_data(inputs: Q4Inputs, outputs: Q4Outputs) -> list[Verdict]:
    runs, shape_problem = read_runs(inputs, outputs)
    verdicts = [_verdict(SHAPES, shape_problem)]
    others = (PHYSICS, CHAIN, EPISODES, POLICY)
    if not runs:
        unreadable = (
            "not checked: collect_data's return value could not be read (see the shapes test)"
        )
        return verdicts + [Verdict.failed(name, unreadable) for name in others]
    env_id, time_limit = inputs.env_id, int(inputs.time_limit)
    readings = [(run, read(run, env_id, time_limit)) for run in runs]
    problems = {
        PHYSICS: [(run, physics_problem(run, reading)) for run, reading in readings],
        CHAIN: [(run, chain_problem(run, reading)) for run, reading in readings],
        EPISODES: [(run, episodes_problem(run, reading, time_limit)) for run, reading in readings],
        POLICY: [(run, policy_problem(run, reading)) for run, reading in readings],
    }
    found = {name: _first(problems[name]) for name in others}
    found[EPISODES] = found[EPISODES] or seeded_reset_problem(readings)
    return verdicts + [_verdict(name, found[name]) for name in others]


def judges(inputs: dict[str, Any]) -> Judges:
    asked = as_record(Q4Inputs, inputs)
    return {
        "collect_data": lambda outputs: check_collect_data(asked, as_record(Q4Outputs, outputs))
    }


# ---- For the lab's author: `python -m grader mutants` (docs/lab-authors.md) ----
# The mistakes students make in collect_data, for `python -m grader mutants`. This module ships in
# the student kit: a rewrite never spells a line of the solution (a short fragment, or a function
# that finds the line by its shape).


def _state_stored_after_step(source: str) -> str:
    """The row's state appended at the end of the step's loop, after the state moved on: each
    row's state is its next state."""
    lines = source.splitlines(keepends=True)
    stored = next(i for i, line in enumerate(lines) if line.strip().startswith("states.append"))
    line = lines.pop(stored)
    depth = len(line) - len(line.lstrip())
    last = max(i for i, x in enumerate(lines) if x.strip() and len(x) - len(x.lstrip()) == depth)
    lines.insert(last + 1, line)
    return "".join(lines)


def _state_not_moved_on(source: str) -> str:
    """The assignment of the next state to the state removed."""
    return re.sub(r"\n[ \t]*state = \w+[ \t]*(?=\n)", "", source, count=1)


MISTAKES = (
    Mistake(
        "every episode reset with a fixed seed",
        "collect_data",
        ("reset()", "reset(seed=0)"),
        about=(EPISODES,),
    ),
    Mistake(
        "every episode reset with the notebook's SEED",
        "collect_data",
        ("reset()", "reset(seed=SEED)"),
        about=(EPISODES,),
    ),
    Mistake(
        "the state stored after the step",
        "collect_data",
        _state_stored_after_step,
        about=(PHYSICS,),
    ),
    Mistake("state = next_state removed", "collect_data", _state_not_moved_on, about=(PHYSICS,)),
    Mistake(
        "truncation ignored: terminated or truncated -> terminated",
        "collect_data",
        ("terminated or truncated", "terminated"),
        about=(EPISODES,),
    ),
    Mistake(
        "one episode too many",
        "collect_data",
        ("(num_episodes)", "(num_episodes + 1)"),
        about=(EPISODES,),
    ),
)
# ---- (end of the mutants declarations) ----

QUESTION = Question(
    id="Q4",
    tests=(
        Test(SHAPES, "collect_data", 0.25),
        Test(PHYSICS, "collect_data", 0.5),
        Test(CHAIN, "collect_data", 0.25),
        Test(EPISODES, "collect_data", 0.5),
        Test(POLICY, "collect_data", 0.5),
    ),
    make_inputs=make_inputs,
    judges=judges,
    probe="q4",
    lends=(LENT,),
    mistakes=MISTAKES,
)
