import numpy as np
import pytest

from mbpaac import config as C
from mbpaac.agent.envs import AtariVec, env_settings


@pytest.mark.parametrize("game,n_actions", [("Pong", 6), ("Breakout", 4), ("Seaquest", 18),
                                            ("Qbert", 6), ("MontezumaRevenge", 18)])
def test_thesis_games_minimal_action_sets(game, n_actions):
    env = AtariVec({**C.DEFAULTS, "game": game}, n_envs=2)
    obs = env.reset()
    assert obs.shape == (2, 4, 84, 84) and obs.dtype == np.uint8
    assert env.n_actions == n_actions
    obs, reward, done = env.step(np.zeros(2, np.int64))
    assert obs.shape == (2, 4, 84, 84) and obs.dtype == np.uint8
    assert reward.dtype == np.float32 and done.dtype == np.bool_
    env.close()


def test_env_settings_are_the_thesis_setup():
    s = env_settings(C.DEFAULTS)
    assert s["repeat_action_probability"] == 0.0 and s["frameskip"] == 4 and s["maxpool"]
    assert s["noop_max"] == 30 and not s["episodic_life"] and not s["use_fire_reset"]
    assert not s["reward_clipping"]  # raw rewards out of the env; clipped for learning only


def test_same_seed_same_frames_and_raw_returns():
    def play(seed):
        env = AtariVec({**C.DEFAULTS, "game": "Pong", "seed": seed}, n_envs=2)
        rng = np.random.default_rng(0)
        frames = [env.reset()]
        for _ in range(50):
            frames.append(env.step(rng.integers(0, env.n_actions, 2))[0])
        env.close()
        return np.stack(frames)

    a, b, c = play(1), play(1), play(2)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_raw_returns_unclipped_and_learning_reward_clipped():
    # Seaquest pays 20 per kill: raw episode returns are multiples of 20 or 0, the
    # learning reward never leaves [-1, 1]
    env = AtariVec({**C.DEFAULTS, "game": "Seaquest", "max_episode_frames": 4000}, n_envs=4)
    env.reset()
    rng = np.random.default_rng(0)
    clipped = []
    for _ in range(1100):
        _, r, _ = env.step(rng.integers(0, env.n_actions, 4))
        clipped.append(r)
    finished = env.pop_finished()
    env.close()
    assert finished, "every env is truncated at 4000 frames"
    assert np.abs(np.concatenate(clipped)).max() <= 1.0
    raw = [ret for _, ret, _ in finished]
    assert all(ret % 20 == 0 for ret in raw)
    assert max(raw) > 1.0 or sum(np.concatenate(clipped)) == 0


def test_unknown_game_names_allowed_values():
    with pytest.raises(C.ConfigError, match="game.*Pong, Breakout"):
        C.rom_id("Breakut")
    assert C.rom_id("space_invaders") == "space_invaders"
