"""The thesis's Atari setup on ale-py's C++ vector env (thesis 5.2, Appendix A).

84x84 grayscale, 4-frame stack, action repeat 4 with a max over the last 2 frames, 0-30
no-op starts, no sticky actions, the minimal action set, no episode end on life loss.
`AtariVectorEnv` is built directly: `gymnasium.make_vec("ALE/...-v5")` would bring sticky
actions (0.25). Rewards come back raw; `AtariVec` clips them for learning and keeps the raw
episode returns for reporting. `EnvHalves` steps the same envs as two vector envs of n_envs/2,
so that one half steps while the policy acts for the other (config `env_overlap`).
"""
from __future__ import annotations

import os

import numpy as np
from ale_py.vector_env import AtariVectorEnv

from mbpaac.config import rom_id, usable_cores


def env_settings(cfg: dict) -> dict:
    """The keyword arguments given to AtariVectorEnv (recorded in each run's info)."""
    return dict(
        game=rom_id(cfg["game"]),
        frameskip=cfg["frame_skip"],
        maxpool=True,
        stack_num=4,
        img_height=84,
        img_width=84,
        grayscale=True,
        noop_max=cfg["noop_max"],
        repeat_action_probability=float(cfg["repeat_action_probability"]),
        use_fire_reset=cfg["fire_reset"],
        episodic_life=False,
        reward_clipping=False,  # raw rewards out; clipped in AtariVec for learning
        full_action_space=False,
        max_num_frames_per_episode=cfg["max_episode_frames"],
        autoreset_mode="SameStep",  # a done env returns its reset observation at once
    )


class AtariVec:
    """n_envs Atari games stepped in C++ threads.

    step(actions (N,)) -> obs (N,4,84,84) uint8, clipped reward (N,) float32, done (N,) bool,
    and appends each finished episode's raw return to `self.finished` as (env, return).
    """

    def __init__(self, cfg: dict, n_envs: int | None = None, seed: int | None = None,
                 max_frames: int | None = None, threads: int | None = None):
        self.n_envs = n_envs or cfg["n_envs"]
        settings = env_settings(cfg)
        if max_frames is not None:
            settings["max_num_frames_per_episode"] = max_frames
        threads = threads or cfg["env_threads"] or min(usable_cores(), self.n_envs)
        game = settings.pop("game")
        self.env = AtariVectorEnv(game, self.n_envs, num_threads=threads, **settings)
        self.n_actions = int(self.env.single_action_space.n)
        self.seed = cfg["seed"] if seed is None else seed
        self.returns = np.zeros(self.n_envs, np.float64)
        self.lengths = np.zeros(self.n_envs, np.int64)
        self.finished: list[tuple[int, float, int]] = []
        self._ids = np.arange(self.n_envs)

    def reset(self, seed: int | None = None) -> np.ndarray:
        obs, _ = self.env.reset(seed=self.seed if seed is None else seed)
        self.returns[:] = 0.0
        self.lengths[:] = 0
        return obs

    def step(self, actions: np.ndarray):
        self.send(actions)
        return self.recv()

    def send(self, actions: np.ndarray) -> None:
        """Start every env's step (C++ threads); `recv` waits for them."""
        self.env.send(actions.astype(np.int32, copy=False))

    def recv(self):
        obs, reward, term, trunc, info = self.env.recv()
        if not np.array_equal(info["env_id"], self._ids):  # rows must be env 0..N-1 in order
            order = np.argsort(info["env_id"])
            obs, reward, term, trunc = obs[order], reward[order], term[order], trunc[order]
        done = term | trunc
        self.returns += reward
        self.lengths += 1
        if done.any():
            for i in np.flatnonzero(done):
                self.finished.append((int(i), float(self.returns[i]), int(self.lengths[i])))
            self.returns[done] = 0.0
            self.lengths[done] = 0
        return obs, np.clip(reward, -1.0, 1.0).astype(np.float32), done

    def pop_finished(self) -> list[tuple[int, float, int]]:
        out, self.finished = self.finished, []
        return out

    def close(self) -> None:
        self.env.close()


class EnvHalves:
    """The n_envs of `AtariVec(cfg)` as two vector envs of n_envs/2 (envs 0..h-1 and h..n-1),
    for a pipelined rollout: `send(half, actions)` starts a half's step and returns at once,
    `recv(half)` waits for it, so the policy acts for one half while the other steps. Each env
    gets the seed it gets in the single vector env (reset seed + its index), so the same
    actions give the same frames, rewards and episodes; finished episodes carry the global
    env index. Each half has the env threads a single vector env would have: the half that
    steps while the other waits on the policy gets every core (half the threads each gave PAAC
    0.85x in one bench run on 2 cores; docs/performance.md). ale-py's own send/recv with batch_size cannot do this:
    its send acts on the batch last received, and a recv of half the envs may mix both halves."""

    def __init__(self, cfg: dict):
        self.h = cfg["n_envs"] // 2  # even: config's rule for env_overlap
        threads = cfg["env_threads"] or min(usable_cores(), self.h)
        self.halves = (AtariVec(cfg, self.h, threads=threads), AtariVec(cfg, self.h, threads=threads))
        self.n_actions = self.halves[0].n_actions
        self.in_flight = [False, False]

    def rows(self, half: int) -> slice:
        """The rows of a (n_envs, ...) batch that belong to `half` (0 or 1)."""
        return slice(half * self.h, (half + 1) * self.h)

    def reset(self, seed: int) -> np.ndarray:
        self.drain()
        return np.concatenate([self.halves[0].reset(seed), self.halves[1].reset(seed + self.h)])

    def send(self, half: int, actions: np.ndarray) -> None:
        self.halves[half].send(actions)
        self.in_flight[half] = True

    def recv(self, half: int):
        self.in_flight[half] = False
        return self.halves[half].recv()

    def drain(self) -> None:
        """Wait out any step in flight (before a reset or close: its result is dropped)."""
        for half in (0, 1):
            if self.in_flight[half]:
                self.recv(half)
                self.halves[half].pop_finished()

    def pop_finished(self) -> list[tuple[int, float, int]]:
        first, second = (half.pop_finished() for half in self.halves)
        return first + [(i + self.h, ret, length) for i, ret, length in second]

    def close(self) -> None:
        self.drain()
        for half in self.halves:
            half.close()
