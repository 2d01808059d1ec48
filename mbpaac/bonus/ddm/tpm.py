"""Transition prediction model (thesis 4.1.3): (z_{t-1}, z_t, one-hot a_t) -> dz = z_{t+1} - z_t.

Two tanh layers with dropout and h output heads (BootstrapHeads: one batched matmul).
MC dropout evaluates T stochastic passes as one forward of T*B rows.
"""
from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from mbpaac.agent.heads import BootstrapHeads


class TPM(nn.Module):
    def __init__(self, latent: int, n_actions: int, width: int = 512, dropout: float = 0.05,
                 heads: int = 1, head_tanh: bool = True):
        super().__init__()
        self.n_actions, self.head_tanh = n_actions, head_tanh
        self.body = nn.Sequential(
            nn.Linear(2 * latent + n_actions, width), nn.Tanh(), nn.Dropout(dropout),
            nn.Linear(width, width), nn.Tanh(), nn.Dropout(dropout))
        self.heads = BootstrapHeads(width, latent, heads)

    def inputs(self, z_prev: torch.Tensor, z: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return torch.cat([z_prev, z, F.one_hot(a, self.n_actions).to(z.dtype)], -1)

    def _out(self, y: torch.Tensor) -> torch.Tensor:
        return torch.tanh(y) if self.head_tanh else y

    def predict_one(self, z_prev, z, a, head: int = 0) -> torch.Tensor:
        """dz (B, |z|) from one head (training; dropout as the module's mode says)."""
        return self._out(self.heads.one(self.body(self.inputs(z_prev, z, a)), head))

    def predict_all(self, z_prev, z, a) -> torch.Tensor:
        """dz from every head: (h, B, |z|)."""
        return self._out(self.heads.all(self.body(self.inputs(z_prev, z, a))))

    def mc_predict(self, z_prev, z, a, passes: int) -> torch.Tensor:
        """(passes, h, B, |z|): T MC-dropout passes of every head in one batched forward."""
        x = self.inputs(z_prev, z, a)
        B = x.shape[0]
        was_training = self.training
        self.train(True)  # dropout on at inference (MC dropout)
        # the first layer sees the same input in every pass: compute it once, then draw
        # T dropout masks over its repeated output (same distribution as T full passes)
        h1 = self.body[1](self.body[0](x)).repeat(passes, 1)          # (T*B, width)
        out = self._out(self.heads.all(self.body[2:](h1)))             # (h, T*B, |z|)
        self.train(was_training)
        return out.view(self.heads.heads, passes, B, -1).transpose(0, 1)
