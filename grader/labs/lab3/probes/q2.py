"""Q2 in the kernel: call simple_policy on the grader's states at several p_random.

What each call returned is recorded as observed, never judged: its type, the type of the number it
holds (after `.item()`, as a Python scalar) with that type's base classes, its value as a float
(NaN when float() refuses it) and how it prints. Calls that returned alike share one description
(`returns`), and each call keeps the index of its own. A call that fails (raises, or runs past its
timeout) ends the calls at that p_random only: its error is kept under that key, and the other
p_random are still asked.
"""

from __future__ import annotations

import math
import random
from typing import Any

import numpy as np

from ..artefact_io import as_data, as_record
from ..calls import call
from .records import Q2_P_RANDOM, Q2Inputs, Q2Outputs

SHOWN_LENGTH = 60  # characters of a return value's text kept for the feedback


def _type_name(kind: type) -> str:
    return f"{getattr(kind, '__module__', '?')}.{getattr(kind, '__qualname__', kind.__name__)}"


def observe(value: Any) -> dict[str, Any]:
    """What a return value is, as plain data (no judgement of whether it is an action)."""
    number: Any = value
    try:
        number = value.item() if hasattr(value, "item") else value
        as_float = float(number)
    except Exception:  # noqa: BLE001 - anything that cannot be read as a number: no float
        as_float = math.nan
    return {
        "type": type(value).__name__,
        "value_type": _type_name(type(value)),
        "number_type": _type_name(type(number)),
        "number_bases": [_type_name(base) for base in type(number).__mro__],
        "value": None if math.isnan(as_float) else as_float,
    }


def shown(value: Any) -> str:
    """How a return value prints (the start of it, with "..." where it was cut)."""
    try:
        text = str(value)
        return text if len(text) <= SHOWN_LENGTH else text[: SHOWN_LENGTH - 3] + "..."
    except Exception:  # noqa: BLE001 - a value whose __str__ fails
        return "?"


def probe(namespace: dict[str, Any], data: dict[str, Any]) -> dict[str, Any]:
    inputs = as_record(Q2Inputs, data)
    random.seed(int(inputs.seed))
    np.random.seed(int(inputs.seed))
    outputs = Q2Outputs()
    seen: dict[tuple[str, str, str], int] = {}  # (type, number type, value) -> index in returns
    timeout = inputs.call_timeout.get("simple_policy")
    for key, p_random in Q2_P_RANDOM.items():
        states = inputs.states_at(key)
        if states is None:  # the self-check asks for the public tests' calls only
            continue
        indices = np.zeros(len(states), dtype=np.int64)
        for i, state in enumerate(states):
            written = f"simple_policy(state, {p_random})"
            result = call(
                namespace, "simple_policy", state, p_random, timeout=timeout, shown=written
            )
            if not result.ok:
                if result.error["kind"] == "missing":  # no function at all: nothing else to ask
                    outputs.errors["simple_policy"] = result.error
                    return as_data(outputs)
                outputs.key_errors[key] = result.error
                break
            observed = observe(result.value)
            signature = (observed["type"], observed["number_type"], repr(observed["value"]))
            if signature not in seen:
                seen[signature] = len(outputs.returns)
                outputs.returns.append({**observed, "shown": shown(result.value)})
            indices[i] = seen[signature]
        else:
            outputs.set_returns(key, indices)
    return as_data(outputs)
