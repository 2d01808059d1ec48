"""Replay FIFO of uint8 frames for DDM training (thesis 4.1, Algorithm 1 line 11).

Frames are stored once, step-major: a ring of S = capacity // n_envs rows of n_envs frames
(the newest frame of each env's observation), with the action taken there and whether the
frame starts an episode. A sample is (x_{t-1}, x_t, a_t, x_{t+1}) of one env, never across
an episode start.
"""
from __future__ import annotations

import torch


class FrameReplay:
    def __init__(self, capacity: int, n_envs: int, device: torch.device | str = "cpu"):
        self.rows = max(3, capacity // n_envs)
        self.n_envs = n_envs
        self.frames = torch.zeros((self.rows, n_envs, 84, 84), dtype=torch.uint8, device=device)
        self.actions = torch.zeros((self.rows, n_envs), dtype=torch.long, device=device)
        self.first = torch.ones((self.rows, n_envs), dtype=torch.bool, device=device)
        self.has_action = torch.zeros((self.rows, n_envs), dtype=torch.bool, device=device)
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
               idx: torch.Tensor | None = None):
        """(x_prev, x, a, x_next): frames (B, 1, 84, 84) uint8 and actions (B,) long, uniform
        over the valid samples (`idx` from valid_index(), reused across a round's batches).
        `generator` lives on the replay's device."""
        idx = self.valid_index() if idx is None else idx
        pick = idx[torch.randint(len(idx), (batch,), generator=generator, device=idx.device)]
        t, n = pick // self.n_envs, pick % self.n_envs
        f = self.frames
        return (f[(t - 1) % self.rows, n][:, None], f[t, n][:, None], self.actions[t, n],
                f[(t + 1) % self.rows, n][:, None])

    def state_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("frames", "actions", "first", "has_action",
                                              "head", "count")}

    def load_state_dict(self, state: dict) -> None:
        for k, v in state.items():
            setattr(self, k, v.to(self.frames.device) if torch.is_tensor(v) else v)
