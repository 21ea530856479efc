"""What Lab 3's probes and judges exchange, one typed record per direction and question, defined
here once. Plain dataclasses of plain data (numpy arrays, numbers, lists and dicts), importing
nothing of the grader: the probes import them as `.records` in the kernel, the judges as
`grader.labs.lab3.probes.records`; `kernel_side.artefact_io.as_data` and `as_record` carry them
through the files."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

Error = dict[str, str]  # a failed call as the kernel describes it: kind, message, excerpt

# ---- Q2 simple_policy ------------------------------------------------------------------------

Q2_P_RANDOM = {"p0": 0.0, "p1": 1.0, "p_half": 0.5}  # each batch of calls, by its p_random


@dataclass
class Q2Inputs:
    seed: int
    call_timeout: dict[str, float]
    p0_states: np.ndarray  # the states to call simple_policy on at p_random = 0
    p1_states: np.ndarray  # ... at p_random = 1 (the p0 states revisited)
    p_half_states: np.ndarray | None = None  # ... at p_random = 0.5 (hidden; not in the self-check)

    def states_at(self, key: str) -> np.ndarray | None:
        return {"p0": self.p0_states, "p1": self.p1_states, "p_half": self.p_half_states}[key]


@dataclass
class Q2Outputs:
    errors: dict[str, Error] = field(default_factory=dict)  # simple_policy: missing altogether
    key_errors: dict[str, Error] = field(default_factory=dict)  # the call that ended a batch
    returns: list[dict[str, Any]] = field(default_factory=list)  # each kind of value returned
    p0_returns: np.ndarray | None = None  # per call at p_random = 0: its index in `returns`
    p1_returns: np.ndarray | None = None
    p_half_returns: np.ndarray | None = None

    def returns_at(self, key: str) -> np.ndarray | None:
        """The batch at `key`'s p_random (None when it did not complete)."""
        return {"p0": self.p0_returns, "p1": self.p1_returns, "p_half": self.p_half_returns}[key]

    def completed(self, key: str) -> bool:
        return self.returns_at(key) is not None

    def set_returns(self, key: str, indices: np.ndarray) -> None:
        if key == "p0":
            self.p0_returns = indices
        elif key == "p1":
            self.p1_returns = indices
        else:
            self.p_half_returns = indices


# ---- Q4 collect_data -------------------------------------------------------------------------

Q4_ARRAYS = ("states", "actions", "next_states")  # what collect_data returns, in order


@dataclass
class Q4Call:
    """One call of collect_data: on a fresh env seeded with `seed`, for its batch `key`."""

    key: str  # "p0" or "p_half"
    p_random: float
    num_episodes: int
    seed: int


@dataclass
class Q4Inputs:
    env_id: str
    time_limit: int  # steps per episode of the env handed to collect_data
    runs: list[dict[str, Any]]  # each a Q4Call's fields
    call_timeout: dict[str, float]
    lent: dict[str, str] | None = None  # the reference simple_policy's source, when lent

    def calls(self) -> list[Q4Call]:
        return [Q4Call(**run) for run in self.runs]


@dataclass
class Q4Result:
    """What one call of collect_data did: the env's state before and after, and what it returned
    (`return_problem` "" when it was three arrays; then the arrays, as float64)."""

    state_before: list[float] | None = None
    state_after: list[float] | None = None
    return_problem: str | None = None
    states: np.ndarray | None = None
    actions: np.ndarray | None = None
    next_states: np.ndarray | None = None


@dataclass
class Q4Outputs:
    """The results of the calls, flat as the files hold them: `<key>_<Q4Result field>`."""

    errors: dict[str, Error] = field(default_factory=dict)
    p0_state_before: list[float] | None = None
    p0_state_after: list[float] | None = None
    p0_return_problem: str | None = None
    p0_states: np.ndarray | None = None
    p0_actions: np.ndarray | None = None
    p0_next_states: np.ndarray | None = None
    p_half_state_before: list[float] | None = None
    p_half_state_after: list[float] | None = None
    p_half_return_problem: str | None = None
    p_half_states: np.ndarray | None = None
    p_half_actions: np.ndarray | None = None
    p_half_next_states: np.ndarray | None = None

    def result(self, key: str) -> Q4Result:
        names = [f.name for f in Q4Result.__dataclass_fields__.values()]
        return Q4Result(**{name: getattr(self, f"{key}_{name}") for name in names})

    def set_result(self, key: str, result: Q4Result) -> None:
        for name in Q4Result.__dataclass_fields__:
            setattr(self, f"{key}_{name}", getattr(result, name))
