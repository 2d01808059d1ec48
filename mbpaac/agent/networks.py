"""Policy/value networks NIPS and NATURE (thesis 2.4.3; Mnih et al. 2013, 2015)."""
from __future__ import annotations

import math

import torch
from torch import nn


def _init_uniform_fan_in(module: nn.Module) -> None:
    """Weights and biases ~ U(-1/sqrt(fan_in), 1/sqrt(fan_in)), as the PAAC code."""
    for m in module.modules():
        if isinstance(m, (nn.Conv2d, nn.Linear)):
            fan_in = m.weight[0].numel()
            bound = 1.0 / math.sqrt(fan_in)
            nn.init.uniform_(m.weight, -bound, bound)
            nn.init.uniform_(m.bias, -bound, bound)


def _init_orthogonal(module: nn.Module) -> None:
    """Orthogonal weights (gain sqrt 2 in the torso, 0.01 policy, 1 value), zero biases."""
    for m in module.modules():
        if isinstance(m, (nn.Conv2d, nn.Linear)):
            nn.init.orthogonal_(m.weight, math.sqrt(2))
            nn.init.zeros_(m.bias)
    nn.init.orthogonal_(module.policy.weight, 0.01)
    nn.init.orthogonal_(module.value.weight, 1.0)


INITS = {"torch": _init_uniform_fan_in, "orthogonal": _init_orthogonal}


class PolicyValueNet(nn.Module):
    """uint8 (B,4,84,84) -> (logits (B,A), value (B,))."""

    def __init__(self, torso: nn.Sequential, features: int, n_actions: int,
                 init: str = "torch"):
        super().__init__()
        self.torso = torso
        self.policy = nn.Linear(features, n_actions)
        self.value = nn.Linear(features, 1)
        INITS[init](self)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.torso(obs.float() / 255.0)
        return self.policy(h), self.value(h).squeeze(-1)


def nips(n_actions: int, init: str = "torch") -> PolicyValueNet:
    torso = nn.Sequential(
        nn.Conv2d(4, 16, 8, stride=4), nn.ReLU(),   # 84 -> 20
        nn.Conv2d(16, 32, 4, stride=2), nn.ReLU(),  # 20 -> 9
        nn.Flatten(), nn.Linear(32 * 9 * 9, 256), nn.ReLU(),
    )
    return PolicyValueNet(torso, 256, n_actions, init)


def nature(n_actions: int, init: str = "torch") -> PolicyValueNet:
    torso = nn.Sequential(
        nn.Conv2d(4, 32, 8, stride=4), nn.ReLU(),   # 84 -> 20
        nn.Conv2d(32, 64, 4, stride=2), nn.ReLU(),  # 20 -> 9
        nn.Conv2d(64, 64, 3, stride=1), nn.ReLU(),  # 9 -> 7
        nn.Flatten(), nn.Linear(64 * 7 * 7, 512), nn.ReLU(),
    )
    return PolicyValueNet(torso, 512, n_actions, init)

