"""Q2 simple_policy: sensible at p_random = 0, uniform at p_random = 1 (in between: hidden/q2.py)."""

from __future__ import annotations

import re
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from grader.checks.common import Judges, Verdict, failed_call
from grader.kernel_side.artefact_io import as_data, as_record
from grader.labs.lab3.cartpole import VARIABLES, sensible_actions
from grader.labs.lab3.probes.records import Q2_P_RANDOM, Q2Inputs, Q2Outputs
from grader.labs.lab3.stats import bounds
from grader.model.lab import Declared, Mistake, Question, Test

if TYPE_CHECKING:
    from grader.reference import Reference

NUM_SENSIBLE_STATES = 400
NUM_RANDOM_CALLS = 4000
# The counts of 1s and of changed actions a uniform random action allows in NUM_RANDOM_CALLS calls:
# made as the module is imported (a batch's forkserver makes them once for all its workers)
UNIFORM_BOUNDS = bounds(NUM_RANDOM_CALLS, 0.5)
CALL_TIMEOUT = 10.0  # seconds for one call of simple_policy: a correct one takes microseconds
KEYS = tuple(Q2_P_RANDOM)  # the calls at p_random = 0, 1 and (hidden) 0.5, in the probe's order
INVALID = -1  # the action of a return value that is not 0 or 1
# A Python int (True and False are ints too) or a numpy integer. Not a numpy bool: env.step rejects
# it (CartPole's action space holds integers), so the lab's own cells would fail with it.
INTEGER_BASES = ("builtins.int", "numpy.integer")
NUMPY_BOOL = "numpy.bool"  # numpy.bool_'s name since numpy 2 ("numpy.bool_" before)

RETURNS_ACTION = "returns an action, 0 or 1"
SENSIBLE = "sensible action when p_random = 0"
UNIFORM = "uniformly random when p_random = 1"
RANDOM_WITH_P = "random with probability p_random"  # hidden


def random_states(rng: np.random.Generator, n: int) -> np.ndarray:
    """States with every variable's sign independent of the angle's, and angles from 1e-4 to 0.2 rad
    (so a policy that reads the wrong variable, or gets the sign wrong, is caught)."""
    states = rng.uniform(-2.0, 2.0, size=(n, 4))
    magnitude = 10 ** rng.uniform(-4, np.log10(0.2), size=n)
    states[:, 2] = np.where(np.arange(n) % 2 == 0, 1.0, -1.0) * magnitude
    return rng.permutation(states).astype(np.float32)


def make_inputs(rng: np.random.Generator, reference: Reference | None) -> dict[str, Any]:
    sensible_states = random_states(rng, NUM_SENSIBLE_STATES)
    inputs = Q2Inputs(
        seed=int(rng.integers(2**31)),
        call_timeout={"simple_policy": CALL_TIMEOUT},
        p0_states=sensible_states,
        # The random calls revisit the same states: the hidden test compares each call at
        # p_random = 0.5 with what the policy itself does there at p_random = 0, so that a wrong
        # rule costs only the rule's test.
        p1_states=revisited(sensible_states),
    )
    return as_data(inputs)


def revisited(states: np.ndarray) -> np.ndarray:
    """The p_random = 0 states, each visited NUM_RANDOM_CALLS // NUM_SENSIBLE_STATES times."""
    return np.tile(states, (NUM_RANDOM_CALLS // NUM_SENSIBLE_STATES, 1))


def own_choices(outputs: Q2Outputs) -> np.ndarray:
    """The policy's own p_random = 0 choice for every state of the random checks."""
    return np.tile(actions_of(outputs, "p0"), NUM_RANDOM_CALLS // NUM_SENSIBLE_STATES)


# ---- reading what the kernel observed --------------------------------------------------------


def action_of(returned: dict[str, Any]) -> int:
    """The action a return value stands for: its number if that is 0 or 1, else INVALID."""
    value = returned.get("value")
    return int(value) if value in (0.0, 1.0) else INVALID


def is_numpy_bool(returned: dict[str, Any]) -> bool:
    return str(returned.get("value_type", "")).startswith(NUMPY_BOOL)


def is_integer(returned: dict[str, Any]) -> bool:
    """Whether the value returned is an integer that env.step takes: a Python int or bool, or a
    numpy integer (not a numpy bool)."""
    bases = returned.get("number_bases", [])
    return any(base in bases for base in INTEGER_BASES) and not is_numpy_bool(returned)


def actions_of(outputs: Q2Outputs, key: str) -> np.ndarray:
    """The action of every call at `key`'s p_random (INVALID where none)."""
    actions = np.array([action_of(r) for r in outputs.returns] + [INVALID], np.int64)
    indices = np.asarray(outputs.returns_at(key), np.int64)
    return actions[np.where((indices >= 0) & (indices < len(actions) - 1), indices, -1)]


def bad_return(outputs: Q2Outputs) -> str:
    """What is wrong with the first return value that is not an integer 0 or 1 ("" when there is
    none), over the calls at every p_random that completed, in the order they were made."""
    returns = outputs.returns
    for key in KEYS:
        if not outputs.completed(key):
            continue
        # `returns` holds each kind of value once: each is looked at where it first came back
        indices = np.asarray(outputs.returns_at(key), np.int64)
        kinds, first = np.unique(indices, return_index=True)
        for index in kinds[np.argsort(first)].tolist():
            returned = returns[index] if 0 <= index < len(returns) else {}
            if problem := _return_problem(returned):
                return problem
    return ""


def _return_problem(returned: dict[str, Any]) -> str:
    """What is wrong with one return value as an action ("" when it is an integer 0 or 1). Said
    only when something is."""
    valid = action_of(returned) != INVALID
    if valid and is_integer(returned):  # (not a numpy bool)
        return ""
    if valid and is_numpy_bool(returned):
        shown = f"simple_policy returned {returned['value_type']} {returned.get('shown')}"
        return (
            f"{shown}: env.step rejects numpy booleans (CartPole's actions are the "
            "integers 0 and 1), so the lab's own cells would fail; return int(...) of it"
        )
    shown = f"simple_policy returned {returned.get('type', '?')} {returned.get('shown', '?')}"
    return f"{shown}: return 0 or 1"


def failed_at(name: str, outputs: Q2Outputs, keys: tuple[str, ...]) -> Verdict | None:
    """Test `name` needs the calls at `keys`: a failed verdict if one of them failed (raised or ran
    past its timeout), naming the p_random it failed at; None when all of them completed. When no
    call at any p_random completed, the function failed as a whole: the first failure is said as
    it is, like a function that cannot run."""
    errors = outputs.key_errors
    whole = not any(outputs.completed(key) for key in KEYS)
    for key in keys:
        if outputs.completed(key):
            continue
        error = errors.get(key) or {"kind": "error", "message": "it was not called"}
        if whole:
            error = next(iter(errors.values()), error)
            return failed_call(name, "simple_policy", error)
        verdict = failed_call(name, "simple_policy", error)
        return replace(verdict, feedback=f"with p_random={Q2_P_RANDOM[key]}: {verdict.feedback}")
    return None


def _no_action(actions: np.ndarray) -> str:
    """What to say of calls that returned no action, 0 or 1 ("" when every call returned one)."""
    invalid = int(np.sum(actions == INVALID))
    if not invalid:
        return ""
    return (
        f'returned no action (0 or 1) in {invalid} of {len(actions)} calls (see "{RETURNS_ACTION}")'
    )


def _sensible_feedback(states: np.ndarray, actions: np.ndarray) -> str:
    if no_action := _no_action(actions):
        return f"with p_random=0 your policy {no_action}"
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
        return text + f": it seems to read state[{best}] ({VARIABLES[best]}), not state[2]"
    if np.mean(actions == 1 - sensible_actions(states)) > 0.95:
        return text + ": check the sign of the angle (action 1 pushes right)"
    return (
        text + ": it should be 1 if theta = state[2] > 0 else 0, with no randomness at p_random=0"
    )


def check_policy(inputs: Q2Inputs, outputs: Q2Outputs) -> list[Verdict]:
    verdicts = []
    name = RETURNS_ACTION
    if not any(outputs.completed(key) for key in KEYS):  # no call returned at all
        verdicts.append(failed_at(name, outputs, KEYS) or Verdict.failed(name, "no call returned"))
    elif problem := bad_return(outputs):
        verdicts.append(Verdict.failed(name, problem))
    else:
        verdicts.append(Verdict.passed(name))

    states = inputs.p0_states
    name = SENSIBLE
    if failed := failed_at(name, outputs, ("p0",)):
        verdicts.append(failed)
    elif np.array_equal(actions := actions_of(outputs, "p0"), sensible_actions(states)):
        verdicts.append(Verdict.passed(name))
    else:
        verdicts.append(Verdict.failed(name, _sensible_feedback(states, actions)))

    verdicts.append(uniform_verdict(inputs, outputs))
    return verdicts


def uniform_verdict(inputs: Q2Inputs, outputs: Q2Outputs) -> Verdict:
    """At p_random = 1 every action is random: 1 half the time, and the contract's sensible action
    half the time, whatever the policy does at p_random = 0 (a uniform action differs from any rule
    half the time, so a wrong rule costs this test nothing; and the policy's own p_random = 0 choice
    is no yardstick: a policy with its branches swapped is random there)."""
    name = UNIFORM
    if failed := failed_at(name, outputs, ("p1",)):
        return failed
    p1 = actions_of(outputs, "p1")
    low, high = UNIFORM_BOUNDS
    ones = int(np.sum(p1 == 1))
    off = int(np.sum(p1 != sensible_actions(inputs.p1_states)))
    if low <= ones <= high and low <= off <= high:
        return Verdict.passed(name)
    return Verdict.failed(
        name, f"with p_random=1 your policy {_uniform_feedback(inputs, outputs, ones, off)}"
    )


def _uniform_feedback(inputs: Q2Inputs, outputs: Q2Outputs, ones: int, off: int) -> str:
    n = NUM_RANDOM_CALLS
    if no_action := _no_action(actions_of(outputs, "p1")):
        return no_action
    if off == 0:
        text = (
            f"returned the sensible action (1 if theta > 0 else 0) in all {n} calls: with "
            "p_random=1 every action should be random"
        )
        own = actions_of(outputs, "p0") if outputs.completed("p0") else None
        if own is not None and not np.array_equal(own, sensible_actions(inputs.p0_states)):
            text += (
                ", and with p_random=0 it was not sensible: are the two branches swapped? "
                "Return the random action when random.random() < p_random"
            )
        return text
    if outputs.completed("p0") and np.array_equal(actions_of(outputs, "p1"), own_choices(outputs)):
        return (
            f"returned its own p_random=0 choice in all {n} calls: it is never random. With "
            "probability p_random return random.randint(0, 1)"
        )
    if ones in (0, n):
        return (
            f"returned {1 if ones else 0} in all {n} calls: a random action is 0 or 1 with equal "
            "chance. random.randint(0, 1) gives both; np.random.randint(0, 1) is always 0 (numpy "
            "leaves out the upper end: np.random.randint(2))"
        )
    if off == n:
        return (
            f"returned the opposite of the sensible action in all {n} calls: a random action is "
            "0 or 1 with equal chance (random.randint(0, 1)), whatever the sensible one is"
        )
    return (
        f"returned 1 in {ones} of {n} calls and differed from the sensible action (1 if theta > 0 "
        f"else 0) in {off}; a uniform random action gives about {n // 2} of each"
    )


def judges(inputs: dict[str, Any]) -> Judges:
    asked = as_record(Q2Inputs, inputs)
    return {"simple_policy": lambda outputs: check_policy(asked, as_record(Q2Outputs, outputs))}


# ---- For the lab's author: `python -m grader mutants` (docs/lab-authors.md) ----
# The mistakes students make in simple_policy, and the mutants that rightly lose no points, for
# `python -m grader mutants`. This module ships in the student kit: a rewrite never spells a line
# of the solution (a short fragment, or a function that finds the line by its shape).


def _never_random(source: str) -> str:
    """The random branch's action replaced by 0: randint(0, 1) -> 0."""
    return re.sub(r"return .*rand.*", "return 0", source, count=1)


MISTAKES = (
    Mistake("never random: randint(0, 1) -> 0", "simple_policy", _never_random, about=(UNIFORM,)),
    Mistake(
        "branches swapped: random with probability 1 - p_random",
        "simple_policy",
        ("<", ">"),
        about=(SENSIBLE, UNIFORM),
    ),
    Mistake(
        "the angle's velocity read for the angle",
        "simple_policy",
        ("[2]", "[3]"),
        about=(SENSIBLE,),
    ),
)
EQUIVALENT = (
    Declared(
        "simple_policy",
        ("theta > 0", "theta >= 0"),
        "at theta == 0 either action is accepted (the contract); no state asked has theta == 0",
    ),
    Declared(
        "simple_policy",
        ("<", "<="),
        "random.random() returns exactly p_random with probability 2**-53: the same choices",
    ),
)
# ---- (end of the mutants declarations) ----

QUESTION = Question(
    id="Q2",
    tests=(
        Test(RETURNS_ACTION, "simple_policy", 0.25),
        Test(SENSIBLE, "simple_policy", 1.0),
        Test(UNIFORM, "simple_policy", 0.5),
        Test(RANDOM_WITH_P, "simple_policy", 0.25, hidden=True),
    ),
    make_inputs=make_inputs,
    judges=judges,
    probe="q2",
    hidden_checks="grader.labs.lab3.hidden.q2",
    mistakes=MISTAKES,
    equivalent=EQUIVALENT,
)
