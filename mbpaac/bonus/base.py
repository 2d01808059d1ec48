"""A bonus (intrinsic reward): what the training loop sees of one (`Bonus`, its abstract
methods), and the parts every bonus shares.

The loop knows five calls (Dopamine's small agent interface):
    model = cls(cfg, n_actions, device, rng, run_dir)
    model.begin(obs0)                        once, and again after a resume (envs were reset)
    model.intrinsic_reward(roll, step, log)  (T, N) i_t for the rollout just collected
    model.observe(roll, step, log)           learn from the rollout (train, log, sample)
    model.state_dict() / load_state_dict(s)  everything a checkpoint needs
`model.attach(on_sample, stop_requested)` (an image sink for TensorBoard; whether the run is
asked to stop) and one attribute, `dtype` (the compute precision, recorded in the result). `roll` holds obs (T+1, N, 4, 84, 84)
uint8, actions (T, N) long and dones (T, N) bool; done at t means obs[t+1] is a reset frame.

Every bonus goes through the same beta schedule and clip (`finish`), so bonuses compare like
for like. `TransitionBonus` is the base of the field's baselines (ICM, RND, disagreement): a
bonus of each transition (s_t, a_t, s_{t+1}) and one optimiser step per rollout, on-policy,
both from one forward pass over the rollout.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from pathlib import Path

import numpy as np
import torch

from mbpaac.bonus import schedule as B


class BonusError(RuntimeError):
    """A non-finite loss or bonus; the message names the quantity and the step."""


def check_finite(name: str, value: torch.Tensor, step: int) -> None:
    if not torch.isfinite(value).all():
        raise BonusError(f"non-finite {name} at step {step}")


class Bonus(ABC):
    """The interface the loop calls (above); a bonus defines the four abstract methods, and
    inherits the schedule, the clip and the logging."""
    name = "bonus"

    def __init__(self, cfg: dict, n_actions: int, device: torch.device,
                 rng: np.random.Generator, run_dir: Path | None = None):
        self.cfg, self.device, self.n_actions = cfg, device, n_actions
        self.run_dir = Path(run_dir) if run_dir is not None else None
        self.gen = torch.Generator(device=device).manual_seed(int(rng.integers(2**62)))
        self.dtype = torch.float32
        # done flags of the previous rollout's last step: obs[0] of this one starts an episode
        self.prev_done = torch.ones(cfg["n_envs"], dtype=torch.bool, device=device)
        self.last: dict[str, torch.Tensor | float] = {}
        self.next_log = 0
        self.on_sample = None  # optional (tag, frames (n, 84, 84) uint8, step)
        self.stop_requested = lambda: False  # a long training step may stop between parts

    def attach(self, on_sample=None, stop_requested=None) -> None:
        """What the loop offers a bonus: an image sink `on_sample(tag, frames, step)` for
        TensorBoard, and `stop_requested()`, true once the run is asked to stop."""
        self.on_sample = on_sample
        self.stop_requested = stop_requested or (lambda: False)

    def begin(self, obs0: torch.Tensor) -> None:
        self.prev_done = torch.ones(self.cfg["n_envs"], dtype=torch.bool, device=self.device)

    def first_flags(self, roll) -> torch.Tensor:
        """(T, N): obs[t] is the first observation of an episode (done at t-1)."""
        return torch.cat([self.prev_done[None], roll.dones[:-1]])

    def beta(self, step: int) -> float:
        horizon = self.cfg["beta_horizon"] or self.cfg["total_steps"]
        return B.beta_schedule(step, self.cfg["beta_start"], self.cfg["beta_end"], horizon)

    def finish(self, bonus: torch.Tensor, valid: torch.Tensor, step: int) -> torch.Tensor:
        """(T, N) raw bonus and validity -> i_t = clip(beta * bonus) (Algorithm 1, line 17)."""
        bonus = bonus.float() * valid.float()
        check_finite(f"{self.name} bonus", bonus, step)
        beta = self.beta(step)
        intrinsic = B.scaled_bonus(bonus, beta, self.cfg["bonus_clip"])
        # tensors: read back (a device sync) only when logged, not every rollout
        self.last.update(bonus_mean=bonus.mean(), bonus_max=bonus.max(),
                         intrinsic_mean=intrinsic.mean(), beta=beta)
        return intrinsic

    @abstractmethod
    def intrinsic_reward(self, roll, step: int, log) -> torch.Tensor:
        """(T, N) i_t for the rollout just collected (through `finish`)."""

    @abstractmethod
    def observe(self, roll, step: int, log) -> None:
        """Learn from the rollout (train, log, sample); call `end_observe` last."""

    @abstractmethod
    def state_dict(self) -> dict:
        """Everything a checkpoint needs to resume the bonus."""

    @abstractmethod
    def load_state_dict(self, s: dict) -> None:
        """Restore what `state_dict` returned."""

    def end_observe(self, roll, step: int, log, prefix: str = "ddm") -> None:
        self.prev_done = roll.dones[-1].clone()
        if step >= self.next_log:
            for k, v in self.last.items():
                log(f"{prefix}/{k}", float(v), step)
            self.next_log += self.cfg["log_every"]


class TransitionBonus(Bonus):
    """Bonus of (s_t, a_t, s_{t+1}) from torch modules in `self.nets`, trained by `self.opt`
    once per rollout on its valid transitions (s_{t+1} of the same episode).

    A subclass defines two methods (docs/extending.md, `examples/novelty_plugin/`):
        score(obs, actions, obs_next) -> (B,) raw bonus        (called under no_grad)
        loss(obs, actions, obs_next, step, log) -> scalar      (valid transitions, with grad)
    `intrinsic_reward` scores the rollout and `observe` trains on it, each from the rollout
    alone. A subclass whose bonus and loss come from one pass defines `forward` instead (the
    field's baselines do); `intrinsic_reward` then hands that pass's loss to the `observe` of
    the same rollout and step, and any other `observe` computes it afresh."""

    _fused_loss: tuple[int, torch.Tensor] | None = None  # (step, loss) of the fused pass

    def forward(self, obs: torch.Tensor, actions: torch.Tensor, obs_next: torch.Tensor,
                log) -> tuple[torch.Tensor, torch.Tensor]:
        """obs, obs_next (B, 4, 84, 84) uint8, actions (B,) -> ((B,) raw bonus, (B,) training
        loss per transition, with grad). Optional: the fused form of score + loss."""
        raise NotImplementedError(f"{type(self).__name__} defines neither score and loss "
                                  "nor forward")

    def score(self, obs, actions, obs_next) -> torch.Tensor:
        """(B,) raw bonus, no grad."""
        return self.forward(obs, actions, obs_next, None)[0]

    def loss(self, obs, actions, obs_next, step, log) -> torch.Tensor:
        """The mean training loss over a batch of valid transitions (scalar, with grad)."""
        return self.forward(obs, actions, obs_next, log)[1].mean()

    @property
    def fused(self) -> bool:
        return type(self).forward is not TransitionBonus.forward

    def before_score(self, roll) -> None:
        """Hook: update running statistics from the rollout before it is scored."""

    def shape_bonus(self, bonus: torch.Tensor) -> torch.Tensor:
        """Hook: the paper's normalisation of the (T, N) raw bonus (identity by default)."""
        return bonus

    @staticmethod
    def _transitions(roll):
        """(obs, actions, obs_next) of the rollout's T*N transitions, flat."""
        T = roll.actions.shape[0]
        return roll.obs[:T].flatten(0, 1), roll.actions.flatten(), roll.obs[1:].flatten(0, 1)

    def intrinsic_reward(self, roll, step: int, log) -> torch.Tensor:
        T, N = roll.actions.shape
        self.before_score(roll)
        valid = ~roll.dones                  # s_{t+1} of the same episode
        if self.fused:
            bonus, per_sample = self.forward(*self._transitions(roll), log)
            keep = valid.flatten().float()
            self._fused_loss = (step, (per_sample * keep).sum() / keep.sum().clamp_min(1))
        else:
            with torch.no_grad():
                bonus = self.score(*self._transitions(roll))
        return self.finish(self.shape_bonus(bonus.detach().view(T, N)), valid, step)

    def observe(self, roll, step: int, log) -> None:
        fused, self._fused_loss = self._fused_loss, None
        if fused is not None and fused[0] == step:   # this rollout's pass, from intrinsic_reward
            loss = fused[1]
        else:
            keep = ~roll.dones.flatten()
            obs, actions, obs_next = self._transitions(roll)
            if not keep.any():
                self.end_observe(roll, step, log, prefix=self.name)
                return
            loss = self.loss(obs[keep], actions[keep], obs_next[keep], step, log)
        check_finite(f"{self.name} loss", loss.detach(), step)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        self.last["loss"] = loss.detach()
        self.end_observe(roll, step, log, prefix=self.name)

    def state_dict(self) -> dict:
        return {"nets": self.nets.state_dict(), "opt": self.opt.state_dict(),
                "gen": self.gen.get_state(), "next_log": self.next_log, "extra": self.extra_state()}

    def load_state_dict(self, s: dict) -> None:
        self.nets.load_state_dict(s["nets"])
        self.opt.load_state_dict(s["opt"])
        self.gen.set_state(s["gen"])
        self.next_log = s["next_log"]
        self.load_extra_state(s["extra"])

    def extra_state(self) -> dict:
        return {}

    def load_extra_state(self, s: dict) -> None:
        pass


def frames01(obs: torch.Tensor) -> torch.Tensor:
    """uint8 (B, C, 84, 84) -> float in [0, 1]."""
    return obs.float().div_(255.0)
