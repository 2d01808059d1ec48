"""PAAC: parallel advantage actor-critic (Clemente et al. 2017; thesis 2.4.3, Algorithm 1).

Pure numerics (`n_step_returns`, `paac_loss`, `linear_lr`) and the `PAAC` learner, which
owns the network and optimiser and performs one update per rollout of t_max x n_envs steps.
"""
from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from mbpaac.registry import OPTIMIZERS


def n_step_returns(rewards: torch.Tensor, dones: torch.Tensor, bootstrap: torch.Tensor,
                   gamma: float) -> torch.Tensor:
    """Discounted n-step returns with done masks.

    rewards, dones: (T, N) -- reward r_t and done_t observed after acting at step t.
    bootstrap: (N,) V(s_{T}). Returns R: (T, N).
    """
    # Algorithm 1, line 17 (without the bonus): R_t = r_t + gamma * R_{t+1} * (1 - done_t)
    returns = torch.empty_like(rewards)
    running = bootstrap
    notdone = 1.0 - dones.float()
    for t in range(rewards.shape[0] - 1, -1, -1):
        running = rewards[t] + gamma * running * notdone[t]
        returns[t] = running
    return returns


def paac_loss(logits: torch.Tensor, values: torch.Tensor, actions: torch.Tensor,
              returns: torch.Tensor, n_envs: int, entropy_coef: float = 0.01,
              value_coef: float = 0.25) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The PAAC loss on a flattened batch of B = t_max * n_envs transitions.

    logits (B, A), values (B,), actions (B,) long, returns (B,).
    loss = (-sum(log pi(a|s) * A + c_H * H(pi(.|s))) + c_V * sum((R - V)^2)) / n_e
    c_V = 0.25 is the thesis code's critic term 0.5 * tf.nn.l2_loss(R - V) (l2_loss halves).
    """
    log_probs = F.log_softmax(logits, dim=-1)
    entropy = -(log_probs.exp() * log_probs).sum(-1)
    advantage = (returns - values).detach()
    log_pi_a = log_probs.gather(1, actions[:, None]).squeeze(1)
    policy_loss = -(log_pi_a * advantage + entropy_coef * entropy).sum() / n_envs
    value_loss = value_coef * (returns - values).pow(2).sum() / n_envs
    parts = {"policy_loss": policy_loss.detach(), "value_loss": value_loss.detach(),
             "entropy": entropy.mean().detach()}
    return policy_loss + value_loss, parts


def linear_lr(step: int, lr0: float, horizon: int) -> float:
    """Learning rate annealed linearly from lr0 at step 0 to 0 at `horizon` agent steps."""
    return lr0 * max(0.0, 1.0 - step / horizon)


class PAAC:
    """Network + RMSProp (cfg['optimizer']). `act` samples actions; `update` does one step."""

    def __init__(self, net: nn.Module, cfg: dict):
        self.net = net
        self.cfg = cfg
        self.optimizer = OPTIMIZERS[cfg["optimizer"]](net.parameters(), cfg)

    @torch.no_grad()
    def act(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """obs (N,4,84,84) uint8 -> sampled actions (N,) long, values (N,)."""
        logits, values = self.net(obs)
        actions = torch.multinomial(F.softmax(logits, -1), 1).squeeze(1)
        return actions, values

    def update(self, obs: torch.Tensor, actions: torch.Tensor, returns: torch.Tensor,
               step: int) -> dict[str, float]:
        """obs (T,N,4,84,84) uint8, actions (T,N), returns (T,N) -> logged scalars."""
        T, N = actions.shape
        lr = linear_lr(step, self.cfg["lr"],
                       self.cfg["lr_annealing_steps"] or self.cfg["total_steps"])
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        logits, values = self.net(obs.reshape(T * N, *obs.shape[2:]))
        loss, parts = paac_loss(logits, values, actions.reshape(-1), returns.reshape(-1), N,
                                self.cfg["entropy_coef"], self.cfg["value_coef"])
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = nn.utils.clip_grad_norm_(self.net.parameters(), self.cfg["clip_norm"])
        self.optimizer.step()
        # one device read-back per update (the env's action copies sync every step anyway)
        names = [*parts, "loss", "grad_norm"]
        values = torch.stack([*parts.values(), loss.detach(), grad_norm]).tolist()
        return {**dict(zip(names, values)), "lr": lr}
