"""Q2, hidden: at p_random = 0.5 the policy is random about half the time."""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from grader.checks.common import Judges, Verdict
from grader.kernel_side.artefact_io import as_data, as_record
from grader.labs.lab3.probes.records import Q2Inputs, Q2Outputs
from grader.labs.lab3.questions.q2 import (
    INVALID,
    NUM_RANDOM_CALLS,
    RANDOM_WITH_P,
    actions_of,
    failed_at,
    own_choices,
    revisited,
)
from grader.labs.lab3.stats import bounds

if TYPE_CHECKING:
    from grader.reference import Reference


# The changed actions a random action half the time allows in NUM_RANDOM_CALLS calls (it differs
# from the policy's own choice a quarter of the time): made as the module is imported (a batch's
# forkserver makes them once for all its workers)
RANDOM_WITH_P_BOUNDS = bounds(NUM_RANDOM_CALLS, 0.25)


def make_inputs(
    rng: np.random.Generator, reference: Reference | None, public: dict[str, Any]
) -> dict[str, Any]:
    asked = as_record(Q2Inputs, public)
    return as_data(replace(asked, p_half_states=revisited(asked.p0_states)))


def random_with_p_verdict(outputs: Q2Outputs) -> Verdict:
    """A random action half the time differs from the policy's own p_random = 0 choice a quarter
    of the time. (Its own choice, not the contract's sensible action: against the sensible action
    the rate at p_random = 0.5 depends on the policy's rule, and a wrong rule is the sensible
    test's mistake. A policy that is random at p_random = 0 is caught by the public tests.)"""
    if failed := failed_at(RANDOM_WITH_P, outputs, ("p0", "p_half")):
        return failed
    n = NUM_RANDOM_CALLS
    actions, own = actions_of(outputs, "p_half"), own_choices(outputs)
    if (invalid := int(np.sum((actions == INVALID) | (own == INVALID)))) > 0:
        return Verdict.failed(
            RANDOM_WITH_P,
            f"with p_random=0 or 0.5 your policy returned no action (0 or 1) in {invalid} of {n} "
            "calls",
        )
    low, high = RANDOM_WITH_P_BOUNDS
    off = int(np.sum(actions != own))
    if low <= off <= high:
        return Verdict.passed(RANDOM_WITH_P)
    return Verdict.failed(
        RANDOM_WITH_P,
        f"with p_random=0.5 your policy differed from its own p_random=0 choice in {off} "
        f"of {n} calls; expected about {n // 4} (a random action half the time, which "
        "differs half of that time)",
    )


def judges(inputs: dict[str, Any]) -> Judges:
    return {"simple_policy": lambda outputs: [random_with_p_verdict(as_record(Q2Outputs, outputs))]}
