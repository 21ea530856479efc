"""The small model the Q5/Q6 probes train, built identically in the kernel and in the grader.

Plain functions and one module class, no state: weights cross the boundary as numpy arrays keyed
`"<prefix>/<parameter name>"` (for instance `"init/net.0.weight"`).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn


class ProbeModel(nn.Module):
    """Predicts the next state as the state plus a small network's change: (N, 5) -> (N, 4)."""

    def __init__(self) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(5, 16), nn.Tanh(), nn.Linear(16, 4))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x[..., :4] + self.net(x)


def initial_weights(seed: int, prefix: str) -> dict[str, np.ndarray]:
    """Fresh weights from `seed` (PyTorch's default initialisation), without touching global RNGs."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return weights_of(ProbeModel(), prefix)


def weights_of(model: nn.Module, prefix: str) -> dict[str, np.ndarray]:
    """The model's parameters and buffers as float32 arrays under `prefix/`."""
    return {
        f"{prefix}/{name}": value.detach().cpu().numpy().astype(np.float32).copy()
        for name, value in model.state_dict().items()
    }


def model_from(arrays: dict[str, np.ndarray], prefix: str) -> ProbeModel:
    """A ProbeModel holding the weights stored under `prefix/` in `arrays`."""
    model = ProbeModel()
    state = {
        name: torch.as_tensor(np.asarray(arrays[f"{prefix}/{name}"])) for name in model.state_dict()
    }
    model.load_state_dict(state)
    return model


def gradients_of(model: nn.Module, prefix: str) -> dict[str, np.ndarray]:
    """Each parameter's .grad as an array under `prefix/`; a cleared gradient (None) is all zeros."""
    return {
        f"{prefix}/{name}": (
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
