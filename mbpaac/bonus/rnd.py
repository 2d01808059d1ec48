"""RND: Random Network Distillation (Burda et al. 2018, "Exploration by Random Network
Distillation").

A predictor learns to match a fixed, randomly initialised target network on the observations
the agent sees; its error is high on frames unlike those seen before. As the paper (its
Appendix A.4-A.6 and code): the newest 84x84 frame, whitened by running per-pixel mean and std
and clipped to [-5, 5]; target conv 8x8/4 32, 4x4/2 64, 3x3/1 64 (leaky ReLU) + linear 512;
the predictor the same torso + two ReLU layers of 512 + linear 512; the bonus divided by a
running std of the discounted intrinsic return; the predictor trained on a random fraction of
each rollout (`rnd_update_fraction`).
"""
from __future__ import annotations

import torch
from torch import nn

from mbpaac.bonus.base import TransitionBonus


class RunningMeanStd(nn.Module):
    """Running mean and variance of batches (Chan et al.'s parallel update), as buffers."""

    def __init__(self, shape=()):
        super().__init__()
        self.register_buffer("mean", torch.zeros(shape))
        self.register_buffer("var", torch.ones(shape))
        self.register_buffer("count", torch.tensor(1e-4))

    def update(self, x: torch.Tensor) -> None:
        """x (B, *shape)."""
        b_mean, b_var, b = x.mean(0), x.var(0, correction=0), x.shape[0]
        delta, total = b_mean - self.mean, self.count + b
        self.mean += delta * b / total
        self.var.copy_((self.var * self.count + b_var * b + delta.pow(2) * self.count * b / total)
                       / total)
        self.count.copy_(total)


def _torso() -> nn.Sequential:
    act = lambda: nn.LeakyReLU()  # noqa: E731
    return nn.Sequential(nn.Conv2d(1, 32, 8, stride=4), act(), nn.Conv2d(32, 64, 4, stride=2),
                         act(), nn.Conv2d(64, 64, 3, stride=1), act(), nn.Flatten())


class RNDNets(nn.Module):
    def __init__(self):
        super().__init__()
        self.target = nn.Sequential(_torso(), nn.Linear(64 * 7 * 7, 512))
        self.predictor = nn.Sequential(_torso(), nn.Linear(64 * 7 * 7, 512), nn.ReLU(),
                                       nn.Linear(512, 512), nn.ReLU(), nn.Linear(512, 512))
        for p in self.target.parameters():
            p.requires_grad_(False)
        self.obs_rms = RunningMeanStd((1, 84, 84))
        self.ret_rms = RunningMeanStd(())

    def whiten(self, frames: torch.Tensor) -> torch.Tensor:
        """(B, 84, 84) uint8 -> (B, 1, 84, 84) whitened, clipped to [-5, 5]."""
        x = frames[:, None].float()
        return ((x - self.obs_rms.mean) / self.obs_rms.var.sqrt().clamp_min(1e-8)).clamp(-5, 5)

    def error(self, frames: torch.Tensor) -> torch.Tensor:
        """(B, 84, 84) uint8 -> (B,): mean squared predictor error against the target."""
        x = self.whiten(frames)
        return (self.predictor(x) - self.target(x)).pow(2).mean(1)


class RND(TransitionBonus):
    name = "rnd"

    def __init__(self, cfg, n_actions, device, rng, run_dir=None):
        super().__init__(cfg, n_actions, device, rng, run_dir)
        self.nets = RNDNets().to(device)
        self.opt = torch.optim.Adam(self.nets.predictor.parameters(), lr=cfg["rnd_lr"])
        # per-env discounted intrinsic return, whose running std normalises the bonus
        self.ret = torch.zeros(cfg["n_envs"], device=device)

    def before_score(self, roll) -> None:
        # the observation statistics see each frame once, before it is scored
        self.nets.obs_rms.update(roll.obs[1:, :, -1].flatten(0, 1)[:, None].float())

    def forward(self, obs, actions, obs_next, log):
        with torch.no_grad():
            err = self.nets.error(obs_next[:, -1])  # the bonus of reaching s_{t+1}
        # the predictor learns from a random fraction of the rollout (RND A.4: fewer envs'
        # worth): only that fraction is run with grad, so the backward pass costs 25%
        keep = torch.rand(len(err), generator=self.gen, device=self.device)
        idx = torch.nonzero(keep < self.cfg["rnd_update_fraction"]).squeeze(1)
        per_sample = torch.zeros(len(err), device=self.device).index_put(
            (idx,), self.nets.error(obs_next[idx, -1])) / self.cfg["rnd_update_fraction"]
        self.last["predictor_loss"] = err.mean()
        return err, per_sample

    def shape_bonus(self, bonus: torch.Tensor) -> torch.Tensor:
        """(T, N): divided by the running std of the discounted intrinsic return (RND A.3)."""
        rets = []
        for r in bonus:                               # T = t_max steps, vectorised over envs
            self.ret = self.ret * self.cfg["rnd_gamma"] + r
            rets.append(self.ret)
        self.nets.ret_rms.update(torch.stack(rets).flatten())
        return bonus / self.nets.ret_rms.var.sqrt().clamp_min(1e-8)

    def extra_state(self) -> dict:
        return {"ret": self.ret}

    def load_extra_state(self, s: dict) -> None:
        self.ret = s["ret"].to(self.device)
