"""Throughput benchmarks (pytest-benchmark), in agent steps per second.

    make bench        # or: pytest tests/benchmarks --benchmark-only

E: AtariVectorEnv alone, random actions. L: the learner alone (t_max forwards of n_envs
observations + one update of t_max*n_envs, synthetic data). P: end-to-end PAAC. On one machine
env and learner share the cores, so 1/(1/E + 1/L) is P's ceiling. MB-PAAC: P with each bonus.
The _env_overlap variants: P and DU with the
envs stepped as two pipelined halves (config env_overlap). DDM: achieved FLOP/s of the DDM's
forward and training work against the best matmul in its dtype measured in the same process,
and the chip's nominal peak. Each benchmark stands alone:
its rate lands in its own extra_info (pytest-benchmark's record), and what several give
together (P's ceiling, each bonus's slowdown against P) is derived from those records at the
end of the session (tests/benchmarks/conftest.py).
"""
import json
import os

import numpy as np
import pytest
import torch

from mbpaac import config as C
from mbpaac.run import metricstore
from mbpaac.run.rates import steady_sps
from mbpaac.agent.envs import AtariVec
from mbpaac.registry import NETWORKS
from mbpaac.agent.paac import PAAC, n_step_returns
from mbpaac.run.runtime import Runtime
from mbpaac.run.train import train

N, T = 32, 5


def _cfg(**kw):
    return C.resolve({"total_steps": 10**9, "device": "cpu", **kw})


def _rate(benchmark, steps_per_s: float) -> float:
    """A benchmark's rate into its record, asserted a rate: finite and positive (a broken
    measurement fails here, not as a number in the table)."""
    assert steps_per_s is not None and np.isfinite(steps_per_s) and steps_per_s > 0, steps_per_s
    benchmark.extra_info["steps_per_s"] = steps_per_s
    return steps_per_s


def test_E_env_alone(benchmark):
    env = AtariVec(_cfg(game="Breakout"))
    env.reset()
    rng = np.random.default_rng(0)
    acts = rng.integers(0, env.n_actions, (64, N))

    def steps():
        for a in acts:
            env.step(a)

    benchmark.pedantic(steps, rounds=5, warmup_rounds=1)
    _rate(benchmark, 64 * N / benchmark.stats["mean"])
    env.close()


def test_L_learner_alone(benchmark):
    torch.set_num_threads(os.cpu_count())
    torch.manual_seed(0)
    net = NETWORKS["nips"](4)
    learner = PAAC(net, _cfg())
    obs = torch.randint(0, 255, (T + 1, N, 4, 84, 84), dtype=torch.uint8)
    rewards = torch.zeros(T, N)
    dones = torch.zeros(T, N, dtype=torch.bool)

    def rollout_and_update():
        acts = torch.stack([learner.act(obs[t])[0] for t in range(T)])
        with torch.no_grad():
            _, boot = net(obs[T])
        learner.update(obs[:T], acts, n_step_returns(rewards, dones, boot, 0.99), 0)

    benchmark.pedantic(rollout_and_update, rounds=20, warmup_rounds=2)
    _rate(benchmark, T * N / benchmark.stats["mean"])


def _run_sps(tmp_path, name, **kw):
    """Steady-state agent steps/s of a real run, by the project's one rule (run.rates:
    start-up and any DDM warm-up windows dropped; the rest combined as steps over time, since
    a DDM round lands in some windows and not others)."""
    cfg = _cfg(game="Breakout", total_steps=kw.pop("total_steps", 24_000), log_every=4_000,
               eval_episodes=0, checkpoint_every=10**8, **kw)
    train(cfg, tmp_path / name, Runtime(progress=False))
    return steady_sps(*metricstore.series(tmp_path / name, "perf/sps"), cfg)


def test_P_end_to_end_paac(benchmark, tmp_path):
    sps = benchmark.pedantic(lambda: _run_sps(tmp_path, "paac"), rounds=1)
    _rate(benchmark, sps)
    print(f"\nP={sps:.0f} steps/s")


def test_P_end_to_end_paac_env_overlap(benchmark, tmp_path):
    """P with env_overlap: each half of the envs steps while the policy acts for the other."""
    sps = benchmark.pedantic(lambda: _run_sps(tmp_path, "paac", env_overlap=True), rounds=1)
    _rate(benchmark, sps)
    print(f"\nP (env_overlap)={sps:.0f} steps/s")


# every registered bonus but "mix" (a sum of the DDM's, priced by its parts)
@pytest.mark.parametrize("bonus", [b for b in C.BONUSES() if b not in ("none", "mix")])
def test_mbpaac_per_bonus(benchmark, tmp_path, bonus):
    kw = {"heads": 10} if bonus == "bdu" else {}
    # DDM rounds from the start, so the measured windows hold the steady 1-round-per-5120 mix
    sps = benchmark.pedantic(lambda: _run_sps(tmp_path, bonus, bonus=bonus, ddm_warmup=0,
                                              total_steps=20_480, **kw), rounds=1)
    _rate(benchmark, sps)
    print(f"\n{bonus}: {sps:.0f} steps/s")


def test_mbpaac_du_env_overlap(benchmark, tmp_path):
    """DU with env_overlap: the halves pipelined, and the next rollout's first step taken
    during each DDM round (against test_mbpaac_per_bonus[du])."""
    sps = benchmark.pedantic(lambda: _run_sps(tmp_path, "du", bonus="du", ddm_warmup=0,
                                              total_steps=20_480, env_overlap=True), rounds=1)
    _rate(benchmark, sps)
    print(f"\ndu (env_overlap): {sps:.0f} steps/s")


def test_ddm_achieved_flops_vs_best_matmul(benchmark):
    """The DDM's GFLOP/s against the best same-dtype matmul and the nominal peak
    (`mbpaac.bench.device_check.ddm_flops`, which the device check prints)."""
    from mbpaac.bench.device_check import ddm_flops

    torch.set_num_threads(os.cpu_count())
    res = benchmark.pedantic(lambda: ddm_flops("cpu"), rounds=1)
    for key in ("matmul_gflops", "bonus_forward_gflops", "ddm_train_gflops"):
        assert np.isfinite(res[key]) and res[key] > 0, (key, res[key])
    benchmark.extra_info.update({k: v for k, v in res.items() if not isinstance(v, dict)})
    benchmark.extra_info["matmul_rates"] = res["matmul_rates"]
    print("\n" + json.dumps({k: (round(v, 3) if isinstance(v, float) else v)
                             for k, v in res.items()}))
