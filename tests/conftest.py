import os

import pytest

os.environ.setdefault("MBPAAC_PROGRESS", "0")

# A tiny but real training config: a few hundred steps on Breakout.
TINY = dict(game="Breakout", n_envs=4, total_steps=400, log_every=40, checkpoint_every=200,
            eval_episodes=2, eval_max_frames=2000, device="cpu", torch_threads=1,
            env_threads=1)


@pytest.fixture
def tiny():
    return dict(TINY)
