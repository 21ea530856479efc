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
