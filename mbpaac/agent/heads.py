"""Bootstrap heads: h linear output layers evaluated as one batched matmul.

Each head's weight is its own parameter tensor, so an optimiser step that trains one head
(the others get no gradient, grad None) leaves the other heads and their Adam state exactly
untouched; all heads are evaluated together by stacking them into one (h, in, out) tensor
and one `torch.baddbmm`/matmul -- no Python loop over heads on the hot path.
"""
from __future__ import annotations

import math

import torch
from torch import nn


class BootstrapHeads(nn.Module):
    def __init__(self, in_features: int, out_features: int, heads: int):
        super().__init__()
        if heads < 1:
            raise ValueError(f"heads must be >= 1, got {heads}")
        bound = 1.0 / math.sqrt(in_features)
        self.weight = nn.ParameterList(
            nn.Parameter(torch.empty(in_features, out_features).uniform_(-bound, bound))
            for _ in range(heads))
        self.bias = nn.ParameterList(
            nn.Parameter(torch.empty(out_features).uniform_(-bound, bound)) for _ in range(heads))

    @property
    def heads(self) -> int:
        return len(self.weight)

    def one(self, x: torch.Tensor, head: int) -> torch.Tensor:
        """x (..., in) -> (..., out) through head `head` alone (for training that head)."""
        return torch.addmm(self.bias[head], x.reshape(-1, x.shape[-1]),
                           self.weight[head]).reshape(*x.shape[:-1], -1)

    def all(self, x: torch.Tensor) -> torch.Tensor:
        """x (B, in) -> (h, B, out): every head, one batched matmul."""
        w = torch.stack(list(self.weight))             # (h, in, out)
        b = torch.stack(list(self.bias))[:, None, :]   # (h, 1, out)
        return torch.baddbmm(b, x.expand(self.heads, *x.shape), w)
