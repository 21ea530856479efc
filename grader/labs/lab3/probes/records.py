"""What Lab 3's probes and judges exchange, one typed record per direction and question, defined
here once. Plain dataclasses of plain data (numpy arrays, numbers, lists and dicts), importing
nothing of the grader: the probes import them as `.records` in the kernel, the judges as
`grader.labs.lab3.probes.records`; `kernel_side.artefact_io.as_data` and `as_record` carry them
through the files. What only the judges use (`Q5Judging`, `Q6Judging`) is never sent."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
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
        return getattr(self, f"{key}_states")


@dataclass
class Q2Outputs:
    """Flat as the files hold them: the batch at each key's p_random is `<key>_returns`."""

    errors: dict[str, Error] = field(default_factory=dict)  # simple_policy: missing altogether
    key_errors: dict[str, Error] = field(default_factory=dict)  # the call that ended a batch
    returns: list[dict[str, Any]] = field(default_factory=list)  # each kind of value returned
    p0_returns: np.ndarray | None = None  # per call at p_random = 0: its index in `returns`
    p1_returns: np.ndarray | None = None
    p_half_returns: np.ndarray | None = None

    def returns_at(self, key: str) -> np.ndarray | None:
        """The batch at `key`'s p_random (None when it did not complete)."""
        return getattr(self, f"{key}_returns")

    def completed(self, key: str) -> bool:
        return self.returns_at(key) is not None

    def set_returns(self, key: str, indices: np.ndarray) -> None:
        setattr(self, f"{key}_returns", indices)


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
        return Q4Result(**{f.name: getattr(self, f"{key}_{f.name}") for f in fields(Q4Result)})

    def set_result(self, key: str, result: Q4Result) -> None:
        for f in fields(Q4Result):
            setattr(self, f"{key}_{f.name}", getattr(result, f.name))


# ---- Q5 train_step and train_model -----------------------------------------------------------

Weights = dict[str, np.ndarray]  # parameter name -> array (sent as `<field>/<name>`)


@dataclass
class Q5Inputs:
    seed: int
    call_timeout: dict[str, float]
    # train_step: two calls with plain SGD, from step_init, on two batches
    step_init: Weights
    step_lr: float
    step_x1: np.ndarray
    step_y1: np.ndarray
    step_x2: np.ndarray
    step_y2: np.ndarray
    # train_model: Adam from model_init on the training rows
    model_init: Weights
    model_lr: float
    train_x: np.ndarray
    train_y: np.ndarray
    num_epochs: int
    batch_size: int
    max_recorded_rows: int  # the loss records at most this many target rows
    lent: dict[str, str] | None = None  # the reference train_step's source, when lent


@dataclass
class Q5Judging:
    """What only Q5's judges use: it stays in the grader's process (the inputs' `judging`)."""

    rollout_states: np.ndarray  # an episode for the feedback page's picture
    rollout_actions: np.ndarray
    test_x: np.ndarray | None = None  # held-out rows (hidden test)
    test_y: np.ndarray | None = None


@dataclass
class Q5Outputs:
    """Each function's probe fills its part; `errors` (set by probe_each) names a function that
    could not be probed at all."""

    errors: dict[str, Error] | None = None
    # train_step: each call's return value (described), the weights after it and its gradients
    returned1: dict[str, Any] | None = None
    returned2: dict[str, Any] | None = None
    step1: Weights | None = None
    step2: Weights | None = None
    grad1: Weights | None = None
    grad2: Weights | None = None
    # ... and in each call, how many losses loss_fn computed and how many were back-propagated
    loss_calls1: int | None = None
    loss_calls2: int | None = None
    backwards1: int | None = None
    backwards2: int | None = None
    # train_model: what it returned, what its loss function saw, the weights it left
    returned_type: str | None = None
    losses: np.ndarray | None = None
    losses_readable: bool | None = None
    batch_sizes: np.ndarray | None = None
    batch_targets: np.ndarray | None = None
    batch_losses: np.ndarray | None = None
    batch_grad_enabled: np.ndarray | None = None
    batch_requires_grad: np.ndarray | None = None
    trained: Weights | None = None


# ---- Q6 mse_loss and custom_loss -------------------------------------------------------------

Cases = dict[str, np.ndarray]  # case number ("0", "1", ...) -> array (sent as `<field>/<number>`)


def in_order(cases: Cases | None) -> list[np.ndarray]:
    """The cases' arrays by their numbers, 0 first."""
    return [cases[str(i)] for i in range(len(cases or {}))]


@dataclass
class Q6Inputs:
    seed: int
    call_timeout: dict[str, float]
    mse_preds: Cases  # mse_loss(pred, target) on each pair, shapes of every kind
    mse_targets: Cases
    custom_targets: Cases  # custom_loss(target + scale * error, target) for each scale
    custom_errors: Cases
    custom_scales: list[float]
    # custom_loss(target + error, target) with errors as large as a diverging model's (|e| to 1e3)
    custom_large_target: np.ndarray | None = None
    custom_large_error: np.ndarray | None = None
    # the hidden test: a short training with the reference train_model and custom_loss
    train_model_source: str | None = None
    model_init: Weights | None = None
    model_lr: float | None = None
    num_epochs: int | None = None
    batch_size: int | None = None
    train_x: np.ndarray | None = None
    train_y: np.ndarray | None = None


@dataclass
class Q6Judging:
    """What only Q6's judges use: it stays in the grader's process (the inputs' `judging`)."""

    test_x: np.ndarray  # held-out rows for the hidden training test
    test_y: np.ndarray


@dataclass
class Q6Outputs:
    """Each function's probe fills its part; `errors` (set by probe_each) names a function that
    could not be probed at all."""

    errors: dict[str, Error] | None = None
    mse_returned: list[dict[str, Any]] | None = None  # each case's return value, described
    mse_grads: Cases | None = None  # each case's gradient of pred after backward()
    mse_library_calls: int | None = None  # PyTorch's own MSE (aten::mse_loss) computed, times
    custom_values: np.ndarray | None = None  # (case, scale) -> the loss as a number (NaN: none)
    custom_returned: dict[str, Any] | None = None  # one return value with pred requiring grad
    custom_grad: np.ndarray | None = None  # ... and pred's gradient after backward()
    custom_large_value: float | None = None  # the loss on the large errors (NaN: not a number)
    custom_large_grad: np.ndarray | None = None  # ... and pred's gradient there
    training_error: Error | None = None  # the hidden test's training failed so
    trained: Weights | None = None  # ... or the weights it left
