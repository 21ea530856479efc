"""What the grader knows of CartPole, in one place for every question: the state's variables, the
sensible action, and a step of gymnasium's own physics from any state."""

from __future__ import annotations

import functools
from typing import Any

import gymnasium as gym
import numpy as np

ENV_ID = "CartPole-v1"
# state[0..3], as the lab names them, and their units
VARIABLES = ("cart position", "cart velocity", "pole angle", "angular velocity")
UNITS = ("m", "m/s", "rad", "rad/s")
ANGLE = 2  # state[2], the pole's angle: positive when it leans right
PUSH_RIGHT = 1  # the action that pushes the cart right (0 pushes it left)


def labelled_variables() -> tuple[str, ...]:
    """Each variable's name with its unit: "pole angle (rad)"."""
    return tuple(f"{name} ({unit})" for name, unit in zip(VARIABLES, UNITS, strict=True))


def sensible_actions(states: np.ndarray) -> np.ndarray:
    """The hand-made policy's action in each state: push right when the pole leans right."""
    return np.where(np.asarray(states)[..., ANGLE] > 0, PUSH_RIGHT, 1 - PUSH_RIGHT).astype(np.int64)


@functools.cache
def _physics(env_id: str) -> Any:
    return gym.make(env_id).unwrapped


def replay(states: np.ndarray, actions: np.ndarray, env_id: str = ENV_ID) -> np.ndarray:
    """The observation CartPole returns after actions[i] from states[i], each row a step of its own
    (NaN where it cannot step: an action other than 0 or 1, a state that is not finite). All rows
    step at once in gymnasium's vectorised CartPole (its physics line for line, on arrays: the
    same observations, bit for bit, as a step of the single environment from each row; a loop
    over the rows took 60 ms of every grading's Q4)."""
    states, actions = np.asarray(states), np.asarray(actions)
    if len(states) != len(actions):
        raise ValueError(f"{len(states)} states but {len(actions)} actions")
    after = np.full(np.shape(states), np.nan)
    rows = np.isin(actions, (0, 1)) & np.isfinite(states).all(axis=-1)
    if rows.any():
        env = gym.make_vec(env_id, int(rows.sum()), vectorization_mode="vector_entry_point")
        env.unwrapped.state = states[rows].astype(np.float64).T.copy()
        after[rows] = env.step(actions[rows].astype(np.int64))[0]
    return after


def past_limits(states: np.ndarray, margin: float, env_id: str = ENV_ID) -> np.ndarray:
    """Row by row: is the state beyond a termination threshold (the cart's position, the pole's
    angle) by more than `margin`?"""
    env = _physics(env_id)
    return (np.abs(states[:, 0]) > env.x_threshold + margin) | (
        np.abs(states[:, ANGLE]) > env.theta_threshold_radians + margin
    )


def episode(rng: np.random.Generator, max_steps: int, p_random: float) -> tuple[np.ndarray, ...]:
    """One episode (up to `max_steps` steps) of the hand-made policy, a random action with
    probability `p_random`, as in the lab's data: its states (T + 1, 4) and actions (T,)."""
    env = gym.make(ENV_ID).unwrapped
    state, _ = env.reset(seed=int(rng.integers(2**31)))
    states, actions = [state], []
    for _ in range(max_steps):
        random_action = rng.random() < p_random
        action = int(rng.integers(2)) if random_action else int(sensible_actions(state))
        state, _, terminated, _, _ = env.step(action)
        states.append(state)
        actions.append(action)
        if terminated:
            break
    return np.array(states, np.float32), np.array(actions, np.int64)


def transitions(
    rng: np.random.Generator, n: int, state_range: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """n transitions through CartPole's own physics from random states (each variable within
    +-state_range) and actions, as the model's
    float32 inputs concat(state, action) (n, 5) and targets next_state (n, 4); no two targets alike."""
    rng.integers(2**31)  # a draw once spent on seeding the env: a seed's inputs stay as they were
    states = rng.uniform(-state_range, state_range, size=(n, 4))
    actions = rng.integers(0, 2, size=n)
    next_states = replay(states, actions).astype(np.float32)
    inputs = np.concatenate([states, actions[:, None]], axis=1).astype(np.float32)
    # Rows are told apart by their target values, so keep each target once (in the drawn order).
    _, first = np.unique(next_states, axis=0, return_index=True)
    keep = np.sort(first)
    return inputs[keep], next_states[keep]
