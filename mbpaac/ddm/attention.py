"""Difference-based attention loss (thesis 4.1.2, eq. 4.1)."""
from __future__ import annotations

import torch


def attention_weights(x_t: torch.Tensor, x_prev: torch.Tensor, mu: float = 4.0,
                      signed: bool = False) -> torch.Tensor:
    """Per-pixel factor applied to the residual before squaring, shape of x_t.

    Text (default): squared-error weight mu where x_t == x_{t-1}, 2*mu where it changed
    (|x_t - x_{t-1}| > 0); returned as sqrt(weight) so (factor * residual)^2 = weight * residual^2.
    signed (thesis code): factor (mu/2) * (ceil(x_t - x_{t-1}) + 1), i.e. for mu = 4 the code's
    2*(ceil(d)+1): squared weights 16 where a pixel got brighter, 4 elsewhere.
    """
    d = x_t - x_prev
    if signed:
        return (mu / 2.0) * (torch.ceil(d) + 1.0)
    changed = (d != 0).to(x_t.dtype)
    # eq. 4.1: L* = mu * (1 + changed), multiplied into the squared residual
    return torch.sqrt(mu * (1.0 + changed))


def reconstruction_loss(x_hat: torch.Tensor, x_t: torch.Tensor, x_prev: torch.Tensor | None,
                        mu: float = 4.0, signed: bool = False) -> torch.Tensor:
    """Per-sample loss (B,): mean over pixels of (L* x (x' - x)^2) (eq. 4.1), or plain MSE
    when x_prev is None (the ablation without attention)."""
    residual = x_hat.float() - x_t.float()
    if x_prev is not None:
        residual = residual * attention_weights(x_t.float(), x_prev.float(), mu, signed)
    return residual.pow(2).flatten(1).mean(1)
