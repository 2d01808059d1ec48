"""Appendix C of the thesis: MC dropout vs bootstrap heads on a 1-D regression toy.

Model code only: data generator, the 1 -> 60 -> 60 -> h network, its training loop and its
predictive mean/std. The study runner and the figures live above this module.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

from mbpaac.appendix_c.data import (ACTIVATION_NAMES, NOISE_STD, RANGES, ModelSpec,  # noqa: F401
                                     OptionError,
                                     check_options, check_ranges, draw_inputs, make_data,
                                     region_masks, true_function)

ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh}
assert set(ACTIVATIONS) == set(ACTIVATION_NAMES)


class RegressionNet(nn.Module):
    """1 -> 60 -> 60 -> h: dropout after both hidden layers, h linear heads.

    The heads are h separate parameter tensors (so Adam keeps per-head state and a step that
    trains one head leaves the others exactly untouched) evaluated together as one matmul."""

    def __init__(self, activation: str = "relu", dropout: float = 0.03, heads: int = 1,
                 hidden: int = 60):
        super().__init__()
        check_options(activation, dropout, heads)
        act = ACTIVATIONS[activation]
        self.body = nn.Sequential(nn.Linear(1, hidden), act(), nn.Dropout(dropout),
                                  nn.Linear(hidden, hidden), act(), nn.Dropout(dropout))
        bound = 1.0 / math.sqrt(hidden)
        self.head_w = nn.ParameterList(
            nn.Parameter(torch.empty(hidden).uniform_(-bound, bound)) for _ in range(heads))
        self.head_b = nn.ParameterList(
            nn.Parameter(torch.empty(()).uniform_(-bound, bound)) for _ in range(heads))

    @property
    def heads(self) -> int:
        return len(self.head_w)

    def forward(self, x: torch.Tensor, head: int | None = None) -> torch.Tensor:
        """x (B, 1) -> (B, h) for all heads, or (B,) for one head."""
        h = self.body(x)
        if head is not None:
            return h @ self.head_w[head] + self.head_b[head]
        return h @ torch.stack(list(self.head_w), 1) + torch.stack(list(self.head_b))


def train(net: RegressionNet, x: np.ndarray, y: np.ndarray, steps: int = 4000,
          batch_size: int = 32, lr: float = 1e-3, seed: int = 0) -> list[float]:
    """Adam on MSE; each step trains one randomly chosen head on a random minibatch."""
    gen = torch.Generator().manual_seed(seed)
    X = torch.as_tensor(x, dtype=torch.float32)[:, None]
    Y = torch.as_tensor(y, dtype=torch.float32)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    losses = []
    net.train()
    for _ in range(steps):
        idx = torch.randint(len(X), (min(batch_size, len(X)),), generator=gen)
        head = int(torch.randint(net.heads, (1,), generator=gen))
        loss = (net(X[idx], head=head) - Y[idx]).pow(2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        losses.append(loss.detach().item())
    return losses


@torch.no_grad()
def predict_samples(net: RegressionNet, x: np.ndarray, passes: int = 1) -> torch.Tensor:
    """Predictive samples (passes, B, h). passes = 1: dropout off; passes >= 2: MC dropout,
    all passes in one batched forward of passes*B rows with dropout active."""
    if passes < 1:
        raise OptionError("passes", f"must be >= 1 (>= 2 for MC dropout), got {passes}")
    X = torch.as_tensor(x, dtype=torch.float32)[:, None]
    net.train(passes > 1)
    out = net(X.repeat(passes, 1)).reshape(passes, len(X), net.heads)
    net.eval()
    return out


def predictive(net: RegressionNet, x: np.ndarray, passes: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std over every sample: passes x heads (the mixture's total std)."""
    s = predict_samples(net, x, passes).permute(1, 0, 2).reshape(len(x), -1).double()
    return s.mean(1).numpy(), s.std(1, correction=0).numpy()


def gaussian_nll(y: np.ndarray, mean: np.ndarray, std: np.ndarray,
                 noise_std: float = NOISE_STD) -> float:
    """Mean NLL of y under N(mean, std^2 + noise_std^2): epistemic plus aleatoric variance."""
    var = std**2 + noise_std**2
    return float(np.mean(0.5 * np.log(2 * np.pi * var) + (y - mean) ** 2 / (2 * var)))


@dataclass
class Result:
    spec: ModelSpec
    seed: int
    grid: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    x: np.ndarray
    y: np.ndarray
    metrics: dict = field(default_factory=dict)
    losses: list = field(default_factory=list)


def run_model(spec: ModelSpec, seed: int, n_train: int = 100, n_test: int = 500,
              ranges="text", steps: int = 4000, lr: float = 1e-3, grid_points: int = 400,
              grid_margin: float = 1.0) -> Result:
    """Train one model on fresh data and measure its uncertainty on a grid beyond the data."""
    spec.check()
    ranges = check_ranges(ranges)
    rng = np.random.default_rng(seed)
    x, y = make_data(n_train, rng, ranges)
    x_test, y_test = make_data(n_test, rng, ranges)
    torch.manual_seed(seed)
    net = RegressionNet(spec.activation, spec.dropout, spec.heads)
    losses = train(net, x, y, steps=steps, lr=lr, seed=seed)
    lo, hi = min(r[0] for r in ranges), max(r[1] for r in ranges)
    span = hi - lo
    grid = np.linspace(lo - grid_margin * span, hi + grid_margin * span, grid_points)
    mean, std = predictive(net, grid, spec.passes)
    t_mean, t_std = predictive(net, x_test, spec.passes)
    # aleatoric noise for the NLL: the training residual of the predictive mean (w enters
    # inside the sines, so the noise on y is far wider than w's 0.03)
    tr_mean, _ = predictive(net, x, spec.passes)
    noise_std = float(np.sqrt(np.mean((y - tr_mean) ** 2)))
    masks = region_masks(grid, ranges)
    t0 = time.perf_counter()
    for _ in range(5):
        predictive(net, grid, spec.passes)
    metrics = {f"std_{k}": float(std[m].mean()) if m.any() else float("nan")
               for k, m in masks.items()}
    metrics.update(nll=gaussian_nll(y_test, t_mean, t_std, noise_std), noise_std=noise_std,
                   rmse=float(np.sqrt(np.mean((y_test - t_mean) ** 2))),
                   predict_ms=(time.perf_counter() - t0) / 5 * 1e3,
                   final_train_loss=float(np.mean(losses[-100:])))
    return Result(spec, seed, grid, mean, std, x, y, metrics, losses)
