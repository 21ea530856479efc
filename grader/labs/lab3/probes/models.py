"""The small model the Q5/Q6 probes train, built identically in the kernel and in the grader.

Plain functions and one module class, no state: weights cross the boundary as numpy arrays keyed
`"<prefix>/<parameter name>"` (for instance `"init/net.0.weight"`).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

SEEDERS = (torch.manual_seed,)  # the lab's library with a global RNG, seeded with numpy's


class ProbeModel(nn.Module):
    """Predicts the next state as the state plus a small network's change: (N, 5) -> (N, 4)."""

    def __init__(self) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(5, 16), nn.Tanh(), nn.Linear(16, 4))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x[..., :4] + self.net(x)


def initial_weights(seed: int) -> dict[str, np.ndarray]:
    """Fresh weights from `seed` (PyTorch's default initialisation), without touching global RNGs."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return parameters(ProbeModel())


def parameters(model: nn.Module) -> dict[str, np.ndarray]:
    """The model's parameters and buffers as float32 arrays, by name."""
    return {
        name: value.detach().cpu().numpy().astype(np.float32).copy()
        for name, value in model.state_dict().items()
    }


def model_of(weights: dict[str, np.ndarray]) -> ProbeModel:
    """A ProbeModel holding `weights` (parameter name -> array)."""
    model = ProbeModel()
    model.load_state_dict(
        {name: torch.as_tensor(np.asarray(weights[name])) for name in model.state_dict()}
    )
    return model


def gradients(model: nn.Module) -> dict[str, np.ndarray]:
    """Each parameter's .grad as an array, by name; a cleared gradient (None) is all zeros."""
    return {
        name: (
            np.zeros(tuple(p.shape), np.float32)
            if p.grad is None
            else p.grad.detach().cpu().numpy().astype(np.float32).copy()
        )
        for name, p in model.named_parameters()
    }


def mse(model: nn.Module, inputs: np.ndarray, targets: np.ndarray) -> float:
    """The model's mean squared error on (inputs, targets)."""
    with torch.no_grad():
        return F.mse_loss(model(torch.as_tensor(inputs)), torch.as_tensor(targets)).item()


def rollout(model: ProbeModel, start: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """The model predicting an episode open-loop from `start`: each prediction, with the next
    action, is the next input; (len(actions) + 1, 4), `start` first. ProbeModel.forward's own
    operations (nn.Linear's F.linear, nn.Tanh's torch.tanh, on its parameters), so the same numbers
    bit for bit, without three module calls a step (1.4 ms a 68-step episode instead of 5)."""
    first, last = model.net[0], model.net[2]
    predicted = [torch.as_tensor(np.asarray(start, np.float32))]
    with torch.inference_mode():
        for action in torch.as_tensor(np.asarray(actions, np.float32)):
            x = torch.cat([predicted[-1], action[None]])[None]
            hidden = torch.tanh(F.linear(x, first.weight, first.bias))
            predicted.append((x[..., :4] + F.linear(hidden, last.weight, last.bias))[0])
    return torch.stack(predicted).numpy()
