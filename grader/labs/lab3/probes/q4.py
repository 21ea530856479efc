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

from ..artefact_io import as_data, as_record
from ..calls import call, lent_callee, seed_everything
from .models import SEEDERS
from .records import Q4_ARRAYS, Q4Inputs, Q4Outputs, Q4Result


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
    for name, item in zip(Q4_ARRAYS, value, strict=True):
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


def probe(namespace: dict[str, Any], data: dict[str, Any]) -> dict[str, Any]:
    inputs = as_record(Q4Inputs, data)
    outputs = Q4Outputs()
    timeout = inputs.call_timeout.get("collect_data")
    with lent_callee(namespace, data, "simple_policy"):
        for run in inputs.calls():
            seed, num_episodes, p_random = int(run.seed), int(run.num_episodes), run.p_random
            env = _make_env(inputs.env_id, int(inputs.time_limit), seed)
            result = Q4Result(state_before=_state_of(env))
            outputs.set_result(run.key, result)
            seed_everything(seed, *SEEDERS)
            with warnings.catch_warnings():
                # gymnasium's "step() after terminated" and the like
                warnings.simplefilter("ignore")
                called = call(
                    namespace,
                    "collect_data",
                    env,
                    num_episodes,
                    p_random,
                    timeout=timeout,
                    shown=f"collect_data(env, {num_episodes}, {p_random})",
                )
            # The env moved iff collect_data stepped or reset it (a new env leaves this one alone).
            result.state_after = _state_of(env)
            env.close()
            if not called.ok:
                outputs.set_result(run.key, result)
                outputs.errors["collect_data"] = called.error
                return as_data(outputs)
            arrays, result.return_problem = _returned_arrays(called.value)
            result.states = arrays.get("states")
            result.actions = arrays.get("actions")
            result.next_states = arrays.get("next_states")
            outputs.set_result(run.key, result)
    return as_data(outputs)
