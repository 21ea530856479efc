"""What one call of train_step should do, worked out here by definition (autograd, then one plain
SGD step), for Q5's checks: they ship to students without the solution.

torch (and the probes' model, which is torch's) is imported where a step is worked out, not
with the module: the lab's declarations import it, and the commands that only read them (the
gradebook, similarity, merge, a batch's own process) need no torch, two seconds to import."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Weights = dict[str, np.ndarray]  # parameter name -> array
PARAM_TOL = {"rtol": 1e-4, "atol": 1e-6}


@dataclass(frozen=True)
class Step:
    """What one call of train_step should do: the weights after it, its gradients, the loss before."""

    weights: Weights
    grads: Weights
    loss: float


def expected_step(weights: Weights, x: np.ndarray, y: np.ndarray, lr: float) -> Step:
    """One plain SGD step from `weights` on the batch's mean squared error, as the contract defines
    train_step (fresh gradients, then the step): the gradients by autograd, then w - lr * grad."""
    import torch

    from grader.labs.lab3.probes import models  # torch, when first used (see above)

    model = models.model_of(weights)
    names = [name for name, _ in model.named_parameters()]
    loss = torch.nn.functional.mse_loss(model(torch.as_tensor(x)), torch.as_tensor(y))
    grads = torch.autograd.grad(loss, list(model.parameters()))
    grad_of = {n: g.numpy().astype(np.float32) for n, g in zip(names, grads, strict=True)}
    after = {k: (v - lr * grad_of[k] if k in grad_of else v) for k, v in weights.items()}
    return Step(after, grad_of, loss.item())


def batch_loss(weights: Weights, x: np.ndarray, y: np.ndarray) -> float:
    from grader.labs.lab3.probes import models  # torch, when first used (see above)

    return models.mse(models.model_of(weights), x, y)


def close(a: Weights, b: Weights) -> bool:
    return all(np.allclose(a[k], b[k], **PARAM_TOL) for k in b)


def largest_difference(a: Weights, b: Weights) -> float:
    return max(float(np.max(np.abs(a[k] - b[k]))) for k in b)


def cleared(grads: Weights) -> bool:
    return all(not np.any(g) for g in grads.values())


def plus(a: Weights, b: Weights) -> Weights:
    return {k: a[k] + b[k] for k in b}
