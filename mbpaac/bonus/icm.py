"""ICM: the Intrinsic Curiosity Module (Pathak et al. 2017, "Curiosity-driven Exploration by
Self-supervised Prediction"), the DDM the thesis proposes in 7.3.2.

Features phi come from an inverse-dynamics model (predict a_t from phi(s_t), phi(s_{t+1}));
a forward model predicts phi(s_{t+1}) from phi(s_t) and a_t, and its error is the bonus.
Architecture as the paper (its Sec. 3 and the noreward-rl code): the 4-frame stack at 42x42
(the 84x84 observation average-pooled by 2), four 3x3 stride-2 convolutions of 32 filters with
ELU -> a 288-dimensional phi; inverse and forward models one hidden layer of 256.
"""
from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from mbpaac.bonus.base import TransitionBonus, frames01


def icm_features() -> nn.Sequential:
    """(B, 4, 84, 84) float -> (B, 288): the paper's 42x42 input, 4 x (conv 3x3/2, ELU)."""
    layers: list[nn.Module] = [nn.AvgPool2d(2)]                 # 84 -> 42
    for i in range(4):                                           # 42 -> 21 -> 11 -> 6 -> 3
        layers += [nn.Conv2d(4 if i == 0 else 32, 32, 3, stride=2, padding=1), nn.ELU()]
    return nn.Sequential(*layers, nn.Flatten())


FEATURES = 32 * 3 * 3  # 288, as the paper


class ICMNets(nn.Module):
    def __init__(self, n_actions: int):
        super().__init__()
        self.n_actions = n_actions
        self.phi = icm_features()
        self.inverse = nn.Sequential(nn.Linear(2 * FEATURES, 256), nn.ReLU(),
                                     nn.Linear(256, n_actions))
        self.forward_model = nn.Sequential(nn.Linear(FEATURES + n_actions, 256), nn.ReLU(),
                                           nn.Linear(256, FEATURES))

    def forward(self, obs, actions, obs_next):
        """-> (action logits (B, A), phi_hat (B, 288), phi_next (B, 288))."""
        phi, phi_next = self.phi(frames01(torch.cat([obs, obs_next]))).chunk(2)
        logits = self.inverse(torch.cat([phi, phi_next], 1))
        one_hot = F.one_hot(actions, self.n_actions).float()
        phi_hat = self.forward_model(torch.cat([phi, one_hot], 1))
        return logits, phi_hat, phi_next


def forward_error(phi_hat: torch.Tensor, phi_next: torch.Tensor) -> torch.Tensor:
    """(B, d) -> (B,): 1/2 ||phi_hat - phi(s_{t+1})||^2 (ICM eq. 5; eta is the schedule's beta)."""
    return 0.5 * (phi_hat - phi_next).pow(2).sum(1)


class ICM(TransitionBonus):
    name = "icm"

    def __init__(self, cfg, n_actions, device, rng, run_dir=None):
        super().__init__(cfg, n_actions, device, rng, run_dir)
        self.nets = ICMNets(n_actions).to(device)
        self.opt = torch.optim.Adam(self.nets.parameters(), lr=cfg["icm_lr"])

    def forward(self, obs, actions, obs_next, log):
        logits, phi_hat, phi_next = self.nets(obs, actions, obs_next)
        fwd = forward_error(phi_hat, phi_next)
        inverse = F.cross_entropy(logits, actions, reduction="none")
        w = self.cfg["icm_forward_weight"]
        self.last.update(inverse_loss=inverse.detach().mean(), forward_loss=fwd.detach().mean(),
                         inverse_accuracy=(logits.argmax(1) == actions).float().mean())
        # ICM eq. 7: (1 - beta) L_I + beta L_F; the features learn from both (as the code)
        return fwd.detach(), (1 - w) * inverse + w * fwd
