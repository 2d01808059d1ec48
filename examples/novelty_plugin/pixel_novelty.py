"""A new bonus in two methods (docs/extending.md): novelty as the error of a predictor
of a fixed random projection of the newest frame, RND's idea on raw pixels.

Register it with one line in mbpaac/registry.py, or install this folder (`pip install -e
examples/novelty_plugin`) so its pyproject.toml's entry point registers it; then
`mbpaac train with bonus=novelty` runs it, through the same beta schedule and clip as every
bonus. tests/test_examples.py trains it for a few rollouts.
"""
import torch
from torch import nn

from mbpaac.bonus.base import TransitionBonus, frames01


class PixelNovelty(TransitionBonus):
    name = "novelty"

    def __init__(self, cfg, n_actions, device, rng, run_dir=None):
        super().__init__(cfg, n_actions, device, rng, run_dir)
        self.nets = nn.ModuleDict({"target": nn.Linear(84 * 84, 64),     # fixed, random
                                   "predictor": nn.Linear(84 * 84, 64)}).to(device)
        self.nets["target"].requires_grad_(False)                        # checkpointed for you
        self.opt = torch.optim.Adam(self.nets["predictor"].parameters(), lr=1e-4)

    def _error(self, obs_next):
        x = frames01(obs_next[:, -1]).flatten(1)                        # newest frame (B, 7056)
        return (self.nets["predictor"](x) - self.nets["target"](x)).pow(2).mean(1)

    def score(self, obs, actions, obs_next):   # (B, 4, 84, 84) uint8 -> (B,) raw bonus
        return self._error(obs_next)

    def loss(self, obs, actions, obs_next, step, log):   # valid transitions -> scalar loss
        return self._error(obs_next).mean()
