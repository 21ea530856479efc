"""Q2 in the kernel: call simple_policy on the grader's states at several p_random."""

from __future__ import annotations

import random
from typing import Any

import numpy as np

from grader.execution.probes.calls import call

INVALID = -1  # recorded when the policy returns something that is not 0 or 1


def _as_action(value: Any) -> int:
    # Only genuine integers count (a Python int, a numpy integer, a 0-dim integer array or tensor).
    try:
        action = int(value.item()) if hasattr(value, "item") else value
    except Exception:  # noqa: BLE001 - anything that cannot be read is not an action
        return INVALID
    if isinstance(action, bool) or not isinstance(action, int | np.integer):
        return INVALID
    return int(action) if int(action) in (0, 1) else INVALID


def probe(namespace: dict[str, Any], inputs: dict[str, Any]) -> dict[str, Any]:
    random.seed(int(inputs["seed"]))
    np.random.seed(int(inputs["seed"]))
    outputs: dict[str, Any] = {"errors": {}, "bad_return": ""}
    for key, p_random in (("p0", 0.0), ("p1", 1.0), ("p_half", 0.5)):
        states = inputs[f"{key}_states"]
        actions = np.full(len(states), INVALID, dtype=np.int64)
        for i, state in enumerate(states):
            result = call(namespace, "simple_policy", state, p_random)
            if not result.ok:
                outputs["errors"]["simple_policy"] = result.error
                return outputs
            actions[i] = _as_action(result.value)
            if actions[i] == INVALID and not outputs["bad_return"]:
                outputs["bad_return"] = f"{type(result.value).__name__} {str(result.value)[:60]}"
        outputs[f"{key}_actions"] = actions
    return outputs
