"""Difference-based attention loss (thesis 4.1.2, eq. 4.1): L_MSE*(x_t, x_{t+1}).

The reconstruction of x_t is weighted per pixel by the change from x_t to the NEXT frame
x_{t+1} (text and the thesis code, `mask = 2*(ceil(x_next - x) + 1)` on the reconstruction
of x): the model is pushed to get right the pixels that are about to change.
"""
from __future__ import annotations

import torch


def attention_weights(x_t: torch.Tensor, x_next: torch.Tensor, mu: float = 4.0,
                      signed: bool = False) -> torch.Tensor:
    """Per-pixel factor applied to the residual of x_t's reconstruction before squaring.

    Text (default): squared-error weight mu where x_{t+1} == x_t, 2*mu where it changed
    (|x_{t+1} - x_t| > 0); returned as sqrt(weight) so (factor * residual)^2 = weight * residual^2.
    signed (thesis code): factor (mu/2) * (ceil(x_{t+1} - x_t) + 1), i.e. for mu = 4 the code's
    2*(ceil(d)+1): squared weight 16 where a pixel gets brighter (an object moves into it),
    4 elsewhere (pixels that get darker count as unchanged; one going from 1.0 to 0 gets
    ceil(-1) + 1 = 0, as in the code).
    """
    d = x_next - x_t
    if signed:
        return (mu / 2.0) * (torch.ceil(d) + 1.0)
    changed = (d != 0).to(x_t.dtype)
    # eq. 4.1: L* = mu * (1 + changed), multiplied into the squared residual
    return torch.sqrt(mu * (1.0 + changed))


def reconstruction_loss(x_hat: torch.Tensor, x_t: torch.Tensor, x_next: torch.Tensor | None,
                        mu: float = 4.0, signed: bool = False) -> torch.Tensor:
    """Per-sample loss (B,): mean over pixels of (L* x (x' - x)^2) (eq. 4.1), or plain MSE
    when x_next is None (the ablation without attention)."""
    residual = x_hat.float() - x_t.float()
    if x_next is not None:
        residual = residual * attention_weights(x_t.float(), x_next.float(), mu, signed)
    return residual.pow(2).flatten(1).mean(1)
