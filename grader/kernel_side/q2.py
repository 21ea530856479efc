"""Q2 in the kernel: call simple_policy on the grader's states at several p_random."""

from __future__ import annotations

import random
from typing import Any

import numpy as np

from .calls import call

INVALID = -1  # recorded when the policy returns something that is not 0 or 1


def _read(value: Any) -> tuple[int, bool]:
    """The action a return value stands for (INVALID if none), and whether it is an integer type."""
    try:
        number = value.item() if hasattr(value, "item") else value
        action = int(number) if float(number) in (0.0, 1.0) else INVALID
    except Exception:  # noqa: BLE001 - anything that cannot be read as a number is no action
        return INVALID, False
    integer = isinstance(number, int | np.integer) and not isinstance(number, bool)
    return action, integer


def probe(namespace: dict[str, Any], inputs: dict[str, Any]) -> dict[str, Any]:
    random.seed(int(inputs["seed"]))
    np.random.seed(int(inputs["seed"]))
    outputs: dict[str, Any] = {"errors": {}, "bad_return": ""}
    for key, p_random in (("p0", 0.0), ("p1", 1.0), ("p_half", 0.5)):
        if f"{key}_states" not in inputs:  # the self-check asks for the public tests' calls only
            continue
        states = inputs[f"{key}_states"]
        actions = np.full(len(states), INVALID, dtype=np.int64)
        for i, state in enumerate(states):
            result = call(namespace, "simple_policy", state, p_random)
            if not result.ok:
                outputs["errors"]["simple_policy"] = result.error
                return outputs
            actions[i], integer = _read(result.value)
            if not (integer and actions[i] != INVALID) and not outputs["bad_return"]:
                outputs["bad_return"] = f"{type(result.value).__name__} {str(result.value)[:60]}"
        outputs[f"{key}_actions"] = actions
    return outputs
