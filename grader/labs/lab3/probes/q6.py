"""Q6 in the kernel: mse_loss's values and gradients (and whether PyTorch's own MSE was computed
during its calls), then custom_loss on growing errors, and (when the grader sends the reference
train_model) a short training run with it."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch.utils._python_dispatch import TorchDispatchMode

from ..artefact_io import as_data, as_record
from ..calls import call, defined_from_source, probe_each, run_timed, seed_everything
from . import models
from .q5 import describe_value
from .records import Q6Inputs, Q6Outputs, in_order


class LibraryMse(TorchDispatchMode):
    """Counts PyTorch's own MSE computed while it is active (`aten::mse_loss`, however it was
    reached: F.mse_loss, nn.MSELoss, an alias of either, a helper that calls them)."""

    def __init__(self) -> None:
        super().__init__()
        self.count = 0

    def __torch_dispatch__(self, func: Any, types: Any, args: Any = (), kwargs: Any = None) -> Any:
        if func.overloadpacket is torch.ops.aten.mse_loss:
            self.count += 1
        return func(*args, **(kwargs or {}))


def describe_loss(value: Any, pred: torch.Tensor) -> dict[str, Any]:
    """A returned loss as plain data, and what happened when it was back-propagated to `pred`: the
    error backward() raised ("" if none) and whether pred then had a gradient (the gradient itself
    is the caller's to send, `gradient_of`)."""
    described = describe_value(value)
    described["shape"] = list(value.shape) if isinstance(value, torch.Tensor) else None
    described["backward_error"] = ""
    if isinstance(value, torch.Tensor):
        try:
            value.sum().backward()
        except Exception as error:  # noqa: BLE001 - e.g. a result cut off from the graph
            described["backward_error"] = f"{type(error).__name__}: {str(error).strip()[:200]}"
    described["has_grad"] = pred.grad is not None
    return described


def gradient_of(pred: torch.Tensor) -> np.ndarray:
    """pred's gradient as an array (zeros when it has none)."""
    grad = pred.grad if pred.grad is not None else torch.zeros_like(pred)
    return grad.detach().cpu().numpy().copy()


def probe_mse(namespace: dict[str, Any], data: dict[str, Any]) -> dict[str, Any]:
    inputs = as_record(Q6Inputs, data)
    outputs = Q6Outputs(mse_returned=[])
    grads = []
    library = LibraryMse()
    cases = zip(in_order(inputs.mse_preds), in_order(inputs.mse_targets), strict=True)
    for pred_values, target_values in cases:
        pred = torch.tensor(pred_values, requires_grad=True)
        target = torch.as_tensor(target_values)
        with library:  # (the call only: the backward pass below is the probe's)
            result = call(
                namespace, "mse_loss", pred, target, timeout=inputs.call_timeout.get("mse_loss")
            )
        if not result.ok:
            return {"error": result.error}
        outputs.mse_returned.append(describe_loss(result.value, pred))
        grads.append(gradient_of(pred))
    outputs.mse_grads = {str(i): grad for i, grad in enumerate(grads)}
    outputs.mse_library_calls = library.count
    return as_data(outputs)


def _loss_value(value: Any) -> float:
    """The loss as a number; NaN when it is not a single number."""
    number = describe_value(value)["value"]
    return float("nan") if number is None else number


def probe_custom(namespace: dict[str, Any], data: dict[str, Any]) -> dict[str, Any]:
    inputs = as_record(Q6Inputs, data)
    timeout = inputs.call_timeout.get("custom_loss")
    scales = [float(k) for k in inputs.custom_scales]
    targets, errors = in_order(inputs.custom_targets), in_order(inputs.custom_errors)
    values = np.full((len(targets), len(scales)), np.nan)
    for j in range(len(values)):
        target = torch.as_tensor(targets[j])
        error = torch.as_tensor(errors[j])
        for k, scale in enumerate(scales):
            result = call(namespace, "custom_loss", target + scale * error, target, timeout=timeout)
            if not result.ok:
                return {"error": result.error}
            values[j, k] = _loss_value(result.value)
    # Differentiable? One call with a prediction that requires its gradient.
    pred = torch.as_tensor(targets[0]) + torch.as_tensor(errors[0])
    pred.requires_grad_(True)
    target = torch.as_tensor(targets[0])
    result = call(namespace, "custom_loss", pred, target, timeout=timeout)
    if not result.ok:
        return {"error": result.error}
    outputs = Q6Outputs(
        custom_values=values,
        custom_returned=describe_loss(result.value, pred),
        custom_grad=gradient_of(pred),
    )
    if inputs.custom_large_error is not None:  # errors as large as a diverging model's
        target = torch.as_tensor(inputs.custom_large_target)
        pred = (target + torch.as_tensor(inputs.custom_large_error)).requires_grad_(True)
        result = call(namespace, "custom_loss", pred, target, timeout=timeout)
        if not result.ok:
            return {"error": result.error}
        outputs.custom_large_value = _loss_value(result.value)
        describe_loss(result.value, pred)  # (back-propagates it)
        outputs.custom_large_grad = gradient_of(pred)
    if inputs.train_model_source is not None:  # the hidden test; the self-check does not ask
        train_with(namespace["custom_loss"], inputs, outputs)
    return as_data(outputs)


def train_with(loss_fn: Any, inputs: Q6Inputs, outputs: Q6Outputs) -> None:
    """Train the grader's model with the reference train_model and `loss_fn`; its weights after."""
    reference = defined_from_source(inputs.train_model_source or "")
    model = models.model_of(inputs.model_init or {})
    optimiser = torch.optim.Adam(model.parameters(), lr=float(inputs.model_lr or 0.0))
    x, y = torch.as_tensor(inputs.train_x), torch.as_tensor(inputs.train_y)
    seed_everything(int(inputs.seed), *models.SEEDERS)
    arguments = (model, optimiser, loss_fn, x, y, int(inputs.num_epochs), int(inputs.batch_size))
    result = run_timed(
        reference["train_model"],
        arguments,
        inputs.call_timeout.get("training"),
        "a short training with custom_loss",
        "custom_loss",
    )
    if not result.ok:  # a loss that cannot be trained with
        outputs.training_error = result.error
    else:
        outputs.trained = models.parameters(model)


def probe(namespace: dict[str, Any], inputs: dict[str, Any]) -> dict[str, Any]:
    return probe_each(
        namespace, inputs, {"mse_loss": probe_mse, "custom_loss": probe_custom}, models.SEEDERS
    )
