"""Q2 simple_policy: sensible at p_random = 0, uniform at p_random = 1 (in between: hidden/q2.py)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from grader.checks.common import Checks, Verdict
from grader.checks.stats import binomial_bounds

if TYPE_CHECKING:
    from grader.reference import Reference

NUM_SENSIBLE_STATES = 400
NUM_RANDOM_CALLS = 4000
STATE_NAMES = ("cart position", "cart velocity", "pole angle", "angular velocity")


def random_states(rng: np.random.Generator, n: int) -> np.ndarray:
    """States with every variable's sign independent of the angle's, and angles from 1e-4 to 0.2 rad
    (so a policy that reads the wrong variable, or gets the sign wrong, is caught)."""
    states = rng.uniform(-2.0, 2.0, size=(n, 4))
    magnitude = 10 ** rng.uniform(-4, np.log10(0.2), size=n)
    states[:, 2] = np.where(np.arange(n) % 2 == 0, 1.0, -1.0) * magnitude
    return rng.permutation(states).astype(np.float32)


def make_inputs(rng: np.random.Generator, reference: Reference | None) -> dict[str, Any]:
    sensible_states = random_states(rng, NUM_SENSIBLE_STATES)
    return {
        "seed": int(rng.integers(2**31)),
        "p0_states": sensible_states,
        # The random checks revisit the same states, so each call can be compared with what the
        # policy itself does there at p_random = 0: a wrong rule then costs only the rule's test.
        "p1_states": revisited(sensible_states),
    }


def revisited(states: np.ndarray) -> np.ndarray:
    """The p_random = 0 states, each visited NUM_RANDOM_CALLS // NUM_SENSIBLE_STATES times."""
    return np.tile(states, (NUM_RANDOM_CALLS // NUM_SENSIBLE_STATES, 1))


def own_choices(outputs: dict[str, Any]) -> np.ndarray:
    """The policy's own p_random = 0 choice for every state of the random checks."""
    return np.tile(outputs["p0_actions"], NUM_RANDOM_CALLS // NUM_SENSIBLE_STATES)


def sensible(states: np.ndarray) -> np.ndarray:
    return (states[:, 2] > 0).astype(np.int64)


def _sensible_feedback(states: np.ndarray, actions: np.ndarray) -> str:
    right = states[:, 2] > 0
    wrong_right = int(np.sum(right & (actions != 1)))
    wrong_left = int(np.sum(~right & (actions != 0)))
    parts = []
    if wrong_right:
        parts.append(
            f"pushed left when the pole leaned right in {wrong_right} of {right.sum()} states"
        )
    if wrong_left:
        parts.append(
            f"pushed right when the pole leaned left in {wrong_left} of {(~right).sum()} states"
        )
    text = "with p_random=0 your policy " + " and ".join(parts)
    # Which variable does the policy actually follow? Agreement with each variable's sign.
    agreement = [np.mean(actions == (states[:, i] > 0)) for i in range(4)]
    best = int(np.argmax(agreement))
    if best != 2 and agreement[best] > 0.95:
        return text + f": it seems to read state[{best}] ({STATE_NAMES[best]}), not state[2]"
    if np.mean(actions == 1 - sensible(states)) > 0.95:
        return text + ": check the sign of the angle (action 1 pushes right)"
    return (
        text + ": it should be 1 if theta = state[2] > 0 else 0, with no randomness at p_random=0"
    )


def check_policy(inputs: dict[str, Any], outputs: dict[str, Any]) -> list[Verdict]:
    actions = {key: outputs[f"{key}_actions"] for key in ("p0", "p1")}
    verdicts = []
    name = "returns an action, 0 or 1"
    if outputs["bad_return"]:
        verdicts.append(
            Verdict.failed(name, f"simple_policy returned {outputs['bad_return']}: return 0 or 1")
        )
    else:
        verdicts.append(Verdict.passed(name))

    states = inputs["p0_states"]
    name = "sensible action when p_random = 0"
    if np.array_equal(actions["p0"], sensible(states)):
        verdicts.append(Verdict.passed(name))
    else:
        verdicts.append(Verdict.failed(name, _sensible_feedback(states, actions["p0"])))

    own = own_choices(outputs)
    n = NUM_RANDOM_CALLS
    low, high = binomial_bounds(n, 0.5)
    ones = int(np.sum(actions["p1"] == 1))
    off = int(np.sum(actions["p1"] != own))
    name = "uniformly random when p_random = 1"
    if low <= ones <= high and low <= off <= high:
        verdicts.append(Verdict.passed(name))
    else:
        verdicts.append(
            Verdict.failed(
                name,
                f"with p_random=1 your policy returned 1 in {ones} of {n} calls and differed from "
                f"its own p_random=0 choice in {off}; a uniform random action gives about "
                f"{n // 2} of each",
            )
        )
    return verdicts


def checks(inputs: dict[str, Any]) -> Checks:
    return {"simple_policy": lambda outputs: check_policy(inputs, outputs)}
