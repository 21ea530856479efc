"""Q5 in the kernel: two calls of train_step on the grader's model, then train_model (with the
reference train_step lent to it when the grader sends one), recording the targets every training
batch held (which rows of the grader's targets they are is the grader's to tell)."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from ..artefact_io import as_data, as_record
from ..calls import call, lent_callee, probe_each
from . import models
from .records import Q5Inputs, Q5Outputs


def describe_value(value: Any) -> dict[str, Any]:
    """What a function returned, as plain data: its type, and its value if float() accepts it."""
    described: dict[str, Any] = {
        "type": type(value).__name__,
        "is_tensor": isinstance(value, torch.Tensor),
        "value": None,
    }
    try:
        described["value"] = float(value.detach() if isinstance(value, torch.Tensor) else value)
    except Exception:  # noqa: BLE001 - anything float() refuses is reported as such
        described["repr"] = repr(value)[:80]
    return described


class LossCounter:
    """The MSE as a loss function that counts its calls, and how many of the losses it returned
    were back-propagated (a hook on each: it runs when backward() reaches that loss)."""

    def __init__(self) -> None:
        self.calls = 0
        self.backwards = 0

    def __call__(self, *args: Any, **kwargs: Any) -> torch.Tensor:
        loss = F.mse_loss(*args, **kwargs)
        self.calls += 1
        if loss.requires_grad:
            loss.register_hook(self._back_propagated)
        return loss

    def _back_propagated(self, grad: torch.Tensor) -> None:
        self.backwards += 1


def probe_train_step(namespace: dict[str, Any], data: dict[str, Any]) -> dict[str, Any]:
    """Two calls on one model and one SGD optimiser: the parameters, gradients and returned values,
    and how many losses each call computed with loss_fn and back-propagated."""
    inputs = as_record(Q5Inputs, data)
    model = models.model_of(inputs.step_init)
    optimiser = torch.optim.SGD(model.parameters(), lr=float(inputs.step_lr))
    outputs = Q5Outputs()
    batches = ((inputs.step_x1, inputs.step_y1), (inputs.step_x2, inputs.step_y2))
    for step, (x, y) in enumerate(batches, start=1):
        counter = LossCounter()
        result = call(
            namespace,
            "train_step",
            model,
            optimiser,
            counter,
            torch.as_tensor(x),
            torch.as_tensor(y),
            timeout=inputs.call_timeout.get("train_step"),
            shown=f"train_step(...) (call {step})",
        )
        if not result.ok:
            return {"error": result.error}
        observed = describe_value(result.value), models.parameters(model), models.gradients(model)
        if step == 1:
            outputs.returned1, outputs.step1, outputs.grad1 = observed
            outputs.loss_calls1, outputs.backwards1 = counter.calls, counter.backwards
        else:
            outputs.returned2, outputs.step2, outputs.grad2 = observed
            outputs.loss_calls2, outputs.backwards2 = counter.calls, counter.backwards
    return as_data(outputs)


class BatchRecorder:
    """A loss function (the MSE) that records every call: the targets it was given (up to
    `max_rows` rows in all), their number, its loss, and whether gradients were on and the loss
    required one (which calls were training is the grader's to tell)."""

    def __init__(self, max_rows: int) -> None:
        self.max_rows = max_rows
        self.targets: list[np.ndarray] = []
        self.recorded = 0  # rows in self.targets
        self.sizes: list[int] = []
        self.losses: list[float] = []
        self.grad_enabled: list[bool] = []
        self.requires_grad: list[bool] = []

    def __call__(self, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        loss = F.mse_loss(pred, target)
        values = target.detach().cpu().numpy().astype(np.float32).reshape(-1, 4)
        self.sizes.append(len(values))
        if self.recorded + len(values) > self.max_rows:
            self.max_rows = self.recorded  # full: no more targets, only what else is recorded
        else:
            self.targets.append(values)
            self.recorded += len(values)
        self.losses.append(loss.item())
        self.grad_enabled.append(torch.is_grad_enabled())
        self.requires_grad.append(loss.requires_grad)
        return loss


def _as_floats(value: Any) -> np.ndarray | None:
    """The returned losses as a float array, or None when they are not a sequence of numbers."""
    if isinstance(value, torch.Tensor):
        value = value.detach().cpu().numpy()
    if isinstance(value, str | bytes | dict) or not hasattr(value, "__len__"):
        return None
    try:
        return np.array([float(v) for v in value], dtype=np.float64)
    except Exception:  # noqa: BLE001 - an entry float() refuses
        return None


def probe_train_model(namespace: dict[str, Any], data: dict[str, Any]) -> dict[str, Any]:
    """Train the grader's model with Adam; the reference train_step, if sent, stands in for the
    student's."""
    inputs = as_record(Q5Inputs, data)
    model = models.model_of(inputs.model_init)
    optimiser = torch.optim.Adam(model.parameters(), lr=float(inputs.model_lr))
    recorder = BatchRecorder(int(inputs.max_recorded_rows))
    x, y = torch.as_tensor(inputs.train_x), torch.as_tensor(inputs.train_y)
    with lent_callee(namespace, data, "train_step"):
        result = call(
            namespace,
            "train_model",
            model,
            optimiser,
            recorder,
            x,
            y,
            int(inputs.num_epochs),
            int(inputs.batch_size),
            timeout=inputs.call_timeout.get("train_model"),
            shown="train_model(...)",
        )
    if not result.ok:
        return {"error": result.error}
    losses = _as_floats(result.value)
    targets = recorder.targets
    outputs = Q5Outputs(
        returned_type=type(result.value).__name__,
        losses=np.zeros(0) if losses is None else losses,
        losses_readable=losses is not None,
        batch_sizes=np.array(recorder.sizes, np.int64),
        batch_targets=np.concatenate(targets) if targets else np.zeros((0, 4), np.float32),
        batch_losses=np.array(recorder.losses, np.float64),
        batch_grad_enabled=np.array(recorder.grad_enabled, np.bool_),
        batch_requires_grad=np.array(recorder.requires_grad, np.bool_),
        trained=models.parameters(model),
    )
    return as_data(outputs)


def probe(namespace: dict[str, Any], inputs: dict[str, Any]) -> dict[str, Any]:
    return probe_each(
        namespace,
        inputs,
        {"train_step": probe_train_step, "train_model": probe_train_model},
        models.SEEDERS,
    )
