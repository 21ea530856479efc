"""Q4 in the kernel: call collect_data on freshly made, seeded CartPole envs with a short time limit.

While collect_data runs, it sees the reference simple_policy when the grader sends one (a wrong
simple_policy costs Q2 points, never Q4's); in the self-check it runs with the student's own. The
probe returns the arrays it got back and the env's state before and after the call, as it finds
them: whether the env was used is the grader's to tell.
"""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
import numpy as np

from ..calls import call, lent_callee, seed_everything, timeout_of

NAMES = ("states", "actions", "next_states")


def _as_array(value: Any) -> np.ndarray:
    # Tensors (also on a GPU, or requiring grad) become numpy first; lists of them work as they are.
    if hasattr(value, "detach"):
        value = value.detach().cpu().numpy()
    return np.asarray(value, dtype=np.float64)


def _returned_arrays(value: Any) -> tuple[dict[str, np.ndarray], str]:
    """The three returned arrays as float64, or why the return value cannot be read."""
    if not isinstance(value, tuple | list) or len(value) != 3:
        kind = type(value).__name__
        size = f" of length {len(value)}" if isinstance(value, tuple | list) else ""
        return {}, f"a {kind}{size}"
    arrays = {}
    for name, item in zip(NAMES, value, strict=True):
        try:
            arrays[name] = _as_array(item)
        except Exception as error:  # noqa: BLE001 - ragged lists, strings, None...
            return {}, f"{name} that is not an array of numbers ({type(error).__name__}: {error})"
    return arrays, ""


def _make_env(env_id: str, time_limit: int, seed: int) -> gym.Env:
    # As the caller does: make the env, seed it once, and hand it over.
    env = gym.make(env_id, max_episode_steps=time_limit)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    return env


def _state_of(env: gym.Env) -> list[float]:
    """The env's CartPole state as plain floats ([] when it is not four numbers)."""
    try:
        state = [float(v) for v in env.unwrapped.state]
    except Exception:  # noqa: BLE001 - a state that was replaced by something else
        return []
    return state if len(state) == 4 else []


def probe(namespace: dict[str, Any], inputs: dict[str, Any]) -> dict[str, Any]:
    outputs: dict[str, Any] = {"errors": {}}
    timeout = timeout_of(inputs, "collect_data")
    with lent_callee(namespace, inputs, "simple_policy"):
        for run in inputs["runs"]:
            key, seed = run["key"], int(run["seed"])
            num_episodes, p_random = int(run["num_episodes"]), run["p_random"]
            env = _make_env(inputs["env_id"], int(inputs["time_limit"]), seed)
            outputs[f"{key}_state_before"] = _state_of(env)
            seed_everything(seed)
            with warnings.catch_warnings():
                # gymnasium's "step() after terminated" and the like
                warnings.simplefilter("ignore")
                result = call(
                    namespace,
                    "collect_data",
                    env,
                    num_episodes,
                    p_random,
                    timeout=timeout,
                    shown=f"collect_data(env, {num_episodes}, {p_random})",
                )
            # The env moved iff collect_data stepped or reset it (a new env leaves this one alone).
            outputs[f"{key}_state_after"] = _state_of(env)
            env.close()
            if not result.ok:
                outputs["errors"]["collect_data"] = result.error
                return outputs
            arrays, problem = _returned_arrays(result.value)
            outputs[f"{key}_return_problem"] = problem
            for name, array in arrays.items():
                outputs[f"{key}_{name}"] = array
    return outputs
