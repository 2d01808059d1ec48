"""Replay FIFO of uint8 frames for DDM training (thesis 4.1, Algorithm 1 line 11).

Frames are stored once, step-major: a ring of S = capacity // n_envs rows of n_envs frames
(the newest frame of each env's observation), with the action taken there and whether the
frame starts an episode. A sample is (x_{t-1}, x_t, a_t, x_{t+1}) of one env, never across
an episode start.

Sampling is uniform (the thesis) or prioritised by each transition's last DDM loss (Schaul et
al. 2015, proportional variant; the thesis's 7.3.1 proposal): P(i) = p_i^alpha / sum p^alpha,
new frames at the current maximum priority, importance weights (len * P(i))^-b / max.
"""
from __future__ import annotations

import zlib

import numpy as np
import torch


class FrameReplay:
    def __init__(self, capacity: int, n_envs: int, device: torch.device | str = "cpu"):
        self.rows = max(3, capacity // n_envs)
        self.n_envs = n_envs
        self.frames = torch.zeros((self.rows, n_envs, 84, 84), dtype=torch.uint8, device=device)
        self.actions = torch.zeros((self.rows, n_envs), dtype=torch.long, device=device)
        self.first = torch.ones((self.rows, n_envs), dtype=torch.bool, device=device)
        self.has_action = torch.zeros((self.rows, n_envs), dtype=torch.bool, device=device)
        self.priority = torch.ones((self.rows, n_envs), device=device)
        self.max_priority = 1.0
        self.head = 0      # next row to write
        self.count = 0     # rows written, capped at self.rows

    def __len__(self) -> int:
        return self.count * self.n_envs

    def add(self, frames: torch.Tensor, first: torch.Tensor) -> int:
        """Append one step: frames (N, 84, 84) uint8, first (N,) bool. Returns the row."""
        row = self.head
        self.frames[row] = frames
        self.first[row] = first
        self.has_action[row] = False
        self.priority[row] = self.max_priority
        self.head = (row + 1) % self.rows
        self.count = min(self.count + 1, self.rows)
        return row

    def set_action(self, row: int, actions: torch.Tensor) -> None:
        self.actions[row] = actions
        self.has_action[row] = True

    def valid(self) -> torch.Tensor:
        """(rows, N) bool: row t is the centre of a valid (t-1, t, t+1) sample."""
        r = torch.arange(self.rows, device=self.first.device)
        age = (self.head - 1 - r) % self.rows            # 0 = newest row
        ok = (age >= 1) & (age <= self.count - 2)         # t+1 and t-1 exist in the ring
        nxt = (r + 1) % self.rows
        return ok[:, None] & self.has_action & ~self.first & ~self.first[nxt]

    def valid_index(self) -> torch.Tensor:
        """Flat indices (row * N + env) of every valid sample centre (one device sync)."""
        idx = torch.nonzero(self.valid().flatten()).squeeze(1)
        if len(idx) == 0:
            raise RuntimeError("replay holds no valid transition yet")
        return idx

    def sample(self, batch: int, generator: torch.Generator | None = None,
               idx: torch.Tensor | None = None, alpha: float = 0.0, is_exponent: float = 1.0):
        """(x_prev, x, a, x_next, pick, weight): frames (B, 1, 84, 84) uint8, actions (B,) long,
        the flat indices drawn (B,) and their importance weights (B,) (ones when uniform).
        Uniform over the valid samples when alpha = 0 (`idx` from valid_index(), reused across
        a round's batches), else by priority^alpha. `generator` lives on the replay's device."""
        idx = self.valid_index() if idx is None else idx
        if alpha == 0.0:
            pick = idx[torch.randint(len(idx), (batch,), generator=generator, device=idx.device)]
            weight = torch.ones(batch, device=idx.device)
        else:
            p = self.priority.flatten()[idx].pow(alpha)
            prob = p / p.sum()
            j = torch.multinomial(prob, batch, replacement=True, generator=generator)
            pick = idx[j]
            weight = (len(idx) * prob[j]).pow(-is_exponent)
            weight = weight / (len(idx) * prob.min()).pow(-is_exponent)  # / the largest weight
        t, n = pick // self.n_envs, pick % self.n_envs
        f = self.frames
        return (f[(t - 1) % self.rows, n][:, None], f[t, n][:, None], self.actions[t, n],
                f[(t + 1) % self.rows, n][:, None], pick, weight)

    def update_priority(self, pick: torch.Tensor, loss: torch.Tensor, eps: float = 1e-6) -> None:
        """Priorities of the drawn samples := their loss (+ eps, so none is never drawn)."""
        p = loss.detach().float() + eps
        self.priority.view(-1)[pick] = p
        self.max_priority = max(self.max_priority, float(p.max()))

    def state_dict(self) -> dict:
        """The ring for a checkpoint, its frames zlib-compressed (lossless): Atari frames shrink
        ~25x (a full 16k Breakout replay, 108 MB raw, took 4.4 MB in a paper run), so a DDM
        run's checkpoint is mostly its networks and optimisers (docs/scaling.md)."""
        state = {k: getattr(self, k) for k in ("actions", "first", "has_action", "priority",
                                               "max_priority", "head", "count")}
        state["frames_zlib"] = zlib.compress(self.frames.cpu().numpy().tobytes(), 1)
        return state

    def load_state_dict(self, state: dict) -> None:
        """Either form: compressed frames (the ring's own shape: capacity and n_envs are part of
        the run's config), or the raw `frames` tensor of older checkpoints."""
        state = dict(state)
        state.pop("frames_shape", None)  # written by the first compressed checkpoints, derivable
        if "frames_zlib" in state:
            raw = np.frombuffer(zlib.decompress(state.pop("frames_zlib")), np.uint8)
            state["frames"] = torch.from_numpy(raw.reshape(self.frames.shape).copy())
        device = self.frames.device
        for k, v in state.items():
            setattr(self, k, v.to(device) if torch.is_tensor(v) else v)
