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


def test_env_halves_step_the_same_envs_as_one_vector_env():
    # env_overlap's two half vector envs: each env seeded as in the single one, so the same
    # actions give the same frames, rewards, dones and finished episodes (global indices)
    from mbpaac.agent.envs import EnvHalves

    cfg = {**C.DEFAULTS, "game": "Pong", "n_envs": 4, "seed": 3, "max_episode_frames": 300,
           "env_threads": 2}
    one, two = AtariVec(cfg), EnvHalves(cfg)
    assert [two.rows(h) for h in (0, 1)] == [slice(0, 2), slice(2, 4)]
    assert np.array_equal(one.reset(seed=7), two.reset(seed=7))
    rng = np.random.default_rng(0)
    for _ in range(90):  # 300 frames = 75 steps: every env is truncated once
        a = rng.integers(0, one.n_actions, 4)
        want = one.step(a)
        for h in (0, 1):  # both halves in flight at once, received in either order
            two.send(h, a[two.rows(h)])
        got = [two.recv(h) for h in (1, 0)][::-1]
        for w, g in zip(want, zip(*got)):
            assert np.array_equal(w, np.concatenate(g))
    ended = one.pop_finished()
    assert len(ended) >= 4 and two.pop_finished() == ended
    two.send(0, np.zeros(2, np.int64))  # a step in flight at close is waited out
    one.close()
    two.close()


def test_env_overlap_needs_an_even_number_of_envs():
    with pytest.raises(C.ConfigError, match="env_overlap.*even n_envs"):
        C.resolve({"env_overlap": True, "n_envs": 5})
    assert not C.counts_in_key(C.resolve({}), "env_overlap")  # off: the runs recorded before it
    on = C.resolve({"env_overlap": True})  # on: another run, with its own key
    assert C.counts_in_key(on, "env_overlap") and C.run_key(on) != C.run_key(C.resolve({}))


def test_pipelined_rollout_holds_what_the_plain_rollout_holds(tmp_path, monkeypatch):
    # with a policy that is a fixed function of the frames (so no random draw can differ),
    # collect_halves + update's early send fill the rollout exactly as collect does: the same
    # observations, actions, rewards, dones, steps and episodes, rollout after rollout
    import torch
    from mbpaac.agent.paac import PAAC
    from mbpaac.run import train as T

    def act(self, obs):
        actions = obs.flatten(1).long().sum(1) % 4
        return actions, torch.zeros(len(obs))

    monkeypatch.setattr(PAAC, "act", act)
    runs = []
    for overlap in (False, True):
        cfg = C.resolve({"game": "Breakout", "n_envs": 4, "total_steps": 400, "device": "cpu",
                         "torch_threads": 1, "env_threads": 2, "max_episode_frames": 200,
                         "env_overlap": overlap})
        run = T.build(cfg, tmp_path / str(overlap))
        roll, up = T.start_episodes(run)
        clock, seen = T.PhaseClock(), []
        while run.step < cfg["total_steps"]:
            T.collect(run, roll, up, clock)
            seen.append([x.clone() for x in (roll.obs, roll.actions, roll.rewards, roll.dones)])
            T.update(run, roll, clock)
        run.envs.close()
        runs.append((seen, run.step, run.episodes.pending))
    (plain, steps, episodes), (piped, steps2, episodes2) = runs
    assert steps == steps2 == 400 and len(plain) == len(piped) == 20
    for a, b in zip(plain, piped):
        for x, y in zip(a, b):
            assert torch.equal(x, y)
    assert len(episodes) >= 4 and episodes == episodes2
