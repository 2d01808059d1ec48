"""Ensemble disagreement (Pathak, Gandhi & Gupta 2019, "Self-Supervised Exploration via
Disagreement"): the closest relative of the thesis's BDU.

k forward models predict the features of s_{t+1} from those of s_t and a_t; the bonus is the
variance of their predictions, averaged over feature dimensions. As the paper: fixed random
features (here the ICM torso, randomly initialised and frozen: 288 dims), k = 5 models of two
hidden layers of 512, all trained on the same transitions from different initialisations. The
k models are one batched module (weights (k, in, out)): one forward for all heads.
"""
from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

from mbpaac.bonus.base import TransitionBonus, frames01
from mbpaac.bonus.icm import FEATURES, icm_features


class EnsembleLinear(nn.Module):
    """k independent linear layers applied at once: (k, B, in) -> (k, B, out)."""

    def __init__(self, k: int, n_in: int, n_out: int):
        super().__init__()
        bound = 1 / math.sqrt(n_in)                 # nn.Linear's default range, per member
        self.weight = nn.Parameter(torch.empty(k, n_in, n_out).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(k, 1, n_out).uniform_(-bound, bound))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


class DisagreementNets(nn.Module):
    def __init__(self, n_actions: int, k: int, hidden: int = 512):
        super().__init__()
        self.n_actions, self.k = n_actions, k
        self.phi = icm_features()
        for p in self.phi.parameters():
            p.requires_grad_(False)
        self.models = nn.Sequential(EnsembleLinear(k, FEATURES + n_actions, hidden), nn.ReLU(),
                                    EnsembleLinear(k, hidden, hidden), nn.ReLU(),
                                    EnsembleLinear(k, hidden, FEATURES))

    def forward(self, obs, actions, obs_next):
        """-> (predictions (k, B, 288), phi(s_{t+1}) (B, 288))."""
        with torch.no_grad():
            phi, phi_next = self.phi(frames01(torch.cat([obs, obs_next]))).chunk(2)
        x = torch.cat([phi, F.one_hot(actions, self.n_actions).float()], 1)
        return self.models(x.expand(self.k, -1, -1)), phi_next


def disagreement(preds: torch.Tensor) -> torch.Tensor:
    """(k, B, d) -> (B,): variance over the k models, averaged over d (Pathak 2019, eq. 3)."""
    return preds.var(0, correction=0).mean(1)


class Disagreement(TransitionBonus):
    name = "disagreement"

    def __init__(self, cfg, n_actions, device, rng, run_dir=None):
        super().__init__(cfg, n_actions, device, rng, run_dir)
        self.nets = DisagreementNets(n_actions, cfg["ensemble_size"]).to(device)
        self.opt = torch.optim.Adam(self.nets.models.parameters(), lr=cfg["disagreement_lr"])

    def forward(self, obs, actions, obs_next, log):
        preds, phi_next = self.nets(obs, actions, obs_next)
        # each model's own MSE, summed over the k models (their gradients do not mix)
        return disagreement(preds.detach()), (preds - phi_next).pow(2).mean(2).sum(0)
