"""Q6 in the kernel: mse_loss's values and gradients (and whether it calls PyTorch's MSE), then
custom_loss on growing errors, and (when the grader sends the reference train_model) a short
training run with it."""

from __future__ import annotations

import contextlib
import inspect
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from ..calls import call, load_reference, probe_each, run_timed, seed_everything, timeout_of
from . import models
from .q5 import describe_value


@contextlib.contextmanager
def counting_library_mse() -> Iterator[list[int]]:
    """Count the calls of torch.nn.functional.mse_loss (nn.MSELoss goes through it too)."""
    original, count = F.mse_loss, [0]

    def counted(*args: Any, **kwargs: Any) -> torch.Tensor:
        count[0] += 1
        return original(*args, **kwargs)

    F.mse_loss = counted
    try:
        yield count
    finally:
        F.mse_loss = original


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


def source_of(function: Any) -> str:
    try:
        return inspect.getsource(function)
    except (OSError, TypeError):  # defined where no source is kept
        return ""


def probe_mse(namespace: dict[str, Any], inputs: dict[str, Any]) -> dict[str, Any]:
    outputs: dict[str, Any] = {"mse_source": source_of(namespace.get("mse_loss"))}
    with counting_library_mse() as library_calls:
        for i in range(int(inputs["num_mse_cases"])):
            pred = torch.tensor(inputs[f"mse_pred{i}"], requires_grad=True)
            target = torch.as_tensor(inputs[f"mse_target{i}"])
            result = call(
                namespace, "mse_loss", pred, target, timeout=timeout_of(inputs, "mse_loss")
            )
            if not result.ok:
                return {"error": result.error}
            outputs[f"mse_returned{i}"] = describe_loss(result.value, pred)
            outputs[f"mse_grad{i}"] = gradient_of(pred)
    outputs["mse_library_calls"] = library_calls[0]
    return outputs


def _loss_value(value: Any) -> float:
    """The loss as a number; NaN when it is not a single number."""
    number = describe_value(value)["value"]
    return float("nan") if number is None else number


def probe_custom(namespace: dict[str, Any], inputs: dict[str, Any]) -> dict[str, Any]:
    timeout = timeout_of(inputs, "custom_loss")
    scales = [float(k) for k in inputs["custom_scales"]]
    values = np.full((int(inputs["num_custom_cases"]), len(scales)), np.nan)
    for j in range(len(values)):
        target = torch.as_tensor(inputs[f"custom_target{j}"])
        error = torch.as_tensor(inputs[f"custom_error{j}"])
        for k, scale in enumerate(scales):
            result = call(namespace, "custom_loss", target + scale * error, target, timeout=timeout)
            if not result.ok:
                return {"error": result.error}
            values[j, k] = _loss_value(result.value)
    # Differentiable? One call with a prediction that requires its gradient.
    pred = torch.as_tensor(inputs["custom_target0"]) + torch.as_tensor(inputs["custom_error0"])
    pred.requires_grad_(True)
    target = torch.as_tensor(inputs["custom_target0"])
    result = call(namespace, "custom_loss", pred, target, timeout=timeout)
    if not result.ok:
        return {"error": result.error}
    outputs = {
        "custom_values": values,
        "custom_returned": describe_loss(result.value, pred),
        "custom_grad": gradient_of(pred),
    }
    if "train_model_source" in inputs:  # the grader's hidden test; the self-check does not ask
        outputs.update(train_with(namespace["custom_loss"], inputs))
    return outputs


def train_with(loss_fn: Any, inputs: dict[str, Any]) -> dict[str, Any]:
    """Train the grader's model with the reference train_model and `loss_fn`; its weights after."""
    reference = load_reference(inputs["train_model_source"])
    model = models.model_from(inputs, "model_init")
    optimiser = torch.optim.Adam(model.parameters(), lr=float(inputs["model_lr"]))
    x, y = torch.as_tensor(inputs["train_x"]), torch.as_tensor(inputs["train_y"])
    seed_everything(int(inputs["seed"]))
    arguments = (
        model,
        optimiser,
        loss_fn,
        x,
        y,
        int(inputs["num_epochs"]),
        int(inputs["batch_size"]),
    )
    result = run_timed(
        reference["train_model"],
        arguments,
        timeout_of(inputs, "training"),
        "a short training with custom_loss",
    )
    if not result.ok:  # a loss that cannot be trained with
        return {"training_error": result.error}
    return models.weights_of(model, "trained")


def probe(namespace: dict[str, Any], inputs: dict[str, Any]) -> dict[str, Any]:
    return probe_each(namespace, inputs, {"mse_loss": probe_mse, "custom_loss": probe_custom})
