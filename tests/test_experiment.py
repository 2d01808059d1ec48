import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch

from mbpaac import config as C
from mbpaac.run.experiment import run_training
from mbpaac.run.train import CHECKPOINT, PAAC, TrainingError
import records  # tests/records.py: a run's metric series


def _metrics(run_dir: Path) -> dict:
    m = records.load(run_dir)
    return {k: (v["steps"], v["values"]) for k, v in m.items() if not k.startswith("perf/")}


@pytest.mark.slow
def test_same_seed_same_first_1000_steps(tmp_path, tiny):
    cfg = {**tiny, "total_steps": 1000, "log_every": 20, "eval_episodes": 0}
    a = run_training(cfg, tmp_path / "a")
    b = run_training(cfg, tmp_path / "b")
    run_training({**cfg, "seed": 1}, tmp_path / "c")
    assert a.status == b.status == "COMPLETED"
    ma, mb, mc = (_metrics(tmp_path / x) for x in "abc")
    assert ma["losses/policy_loss"][0][-1] >= 1000
    assert ma == mb
    assert ma["losses/policy_loss"] != mc["losses/policy_loss"]


def test_run_directory_is_a_sacred_run(tmp_path, tiny):
    run = run_training(tiny, tmp_path / "r")
    d = tmp_path / "r"
    info = json.loads((d / "run.json").read_text())
    assert info["status"] == "COMPLETED"
    assert info["result"]["steps"] >= tiny["total_steps"]
    assert len(info["result"]["eval_returns"]) == tiny["eval_episodes"]
    cfg = json.loads((d / "config.json").read_text())
    assert cfg["game"] == "Breakout" and cfg["n_envs"] == 4 and cfg["lr"] == 0.0224
    extra = json.loads((d / "info.json").read_text())
    assert extra["env"]["repeat_action_probability"] == 0.0
    assert "torch" in extra["provenance"]["packages"]
    assert (d / CHECKPOINT).exists()
    assert run.result["device"] == "cpu"
    m = records.load(d)
    assert m["perf/frac_bonus"]["values"][0] == m["perf/frac_ddm"]["values"][0] == 0.0  # PAAC
    assert m["perf/frac_env"]["values"][0] > 0 and m["perf/frac_learn"]["values"][0] > 0
    # the machine's other load beside the run, per window, in the units of its own CPU use
    assert len(m["perf/others_cpu_percent"]["values"]) == len(m["perf/cpu_percent"]["values"])
    assert all(v >= 0 for v in m["perf/others_cpu_percent"]["values"])
    assert len(m["perf/steal_percent"]["values"]) == len(m["perf/cpu_percent"]["values"])


@pytest.mark.parametrize("times, steal", [(SimpleNamespace(steal=12.5), 50.0),
                                          (SimpleNamespace(), 0.0)])  # no steal field
def test_a_log_window_gives_the_hosts_steal_in_percent_of_one_core(monkeypatch, times, steal):
    """A VM's host can take CPU time from the run (steal); psutil counts it as busy, so it
    sits inside perf/others_cpu_percent, and perf/steal_percent says how much of that it is,
    in the same units (100 = one core; psutil gives % of all cores)."""
    import psutil
    from mbpaac.run.train import Window

    monkeypatch.setattr(psutil, "cpu_count", lambda *a, **k: 4)
    monkeypatch.setattr(psutil, "cpu_percent", lambda *a, **k: 50.0)  # 2 of 4 cores busy
    monkeypatch.setattr(psutil, "cpu_times_percent", lambda *a, **k: times)
    window = Window(step=0)
    monkeypatch.setattr(window.proc, "cpu_percent", lambda *a, **k: 80.0)
    logged: dict[str, float] = {}
    run = SimpleNamespace(step=100, device=torch.device("cpu"),
                          log=lambda k, v, step: logged.__setitem__(k, v),
                          episodes=SimpleNamespace(flush=lambda log, step: None))
    stats = dict.fromkeys(("policy_loss", "value_loss", "entropy", "lr", "grad_norm"), 0.0)
    window.log(run, stats, SimpleNamespace(flush=lambda *a: None))
    assert logged["perf/others_cpu_percent"] == pytest.approx(120.0)  # 200 busy - the run's 80
    assert logged["perf/steal_percent"] == pytest.approx(steal)       # 12.5% of 4 cores


@pytest.mark.slow
def test_checkpoint_then_resume_restores_state(tmp_path, tiny):
    d = tmp_path / "r"
    run_training(tiny, d)
    state = torch.load(d / CHECKPOINT, weights_only=False)
    assert state["step"] == 400
    # resuming a finished run does no further training and restores the same weights
    run2 = run_training(tiny, d)
    state2 = torch.load(d / CHECKPOINT, weights_only=False)
    for k, v in state["net"].items():
        assert torch.equal(v, state2["net"][k])
    assert torch.equal(state["torch_rng"], state2["torch_rng"])
    assert state["np_rng"] == state2["np_rng"]
    assert run2.result["steps"] == 400
    assert getattr(run2, "skipped", False)  # COMPLETED: nothing redone
    # another budget is another run (the lr anneals over total_steps): refused, naming it
    with pytest.raises(C.ConfigError, match="'total_steps'"):
        run_training({**tiny, "total_steps": 600}, d)


@pytest.mark.slow
def test_sigkill_loses_at_most_the_steps_since_the_checkpoint(tmp_path):
    d = tmp_path / "killed"
    args = [sys.executable, "-m", "mbpaac.cli", "train", "--run-dir", str(d), "with",
            "n_envs=4", "total_steps=2400", "checkpoint_every=400", "log_every=80",
            "eval_episodes=1", "eval_max_frames=1000", "device='cpu'", "torch_threads=1"]
    env = dict(os.environ)
    proc = subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline:
        if (d / CHECKPOINT).exists() and torch.load(d / CHECKPOINT, weights_only=False)["step"] >= 800:
            break
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    killed_at = torch.load(d / CHECKPOINT, weights_only=False)["step"]
    assert 800 <= killed_at < 2400
    out = subprocess.run(args, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "resumed from" in out.stdout + out.stderr
    run = json.loads((d / "run.json").read_text())
    assert run["status"] == "COMPLETED" and run["result"]["steps"] == 2400
    steps = records.load(d)["losses/policy_loss"]["steps"]
    assert steps == sorted(steps) and len(steps) == len(set(steps))  # no duplicated window


def test_nan_loss_fails_the_run_naming_the_step(tmp_path, tiny, monkeypatch):
    real_update = PAAC.update

    def poisoned(self, obs, actions, returns, step):
        out = real_update(self, obs, actions, returns, step)
        if step >= 160:
            out["loss"] = float("nan")
        return out

    monkeypatch.setattr(PAAC, "update", poisoned)
    with pytest.raises(TrainingError, match="non-finite PAAC loss .* at step 160"):
        run_training(tiny, tmp_path / "nan")
    run = json.loads((tmp_path / "nan" / "run.json").read_text())
    assert run["status"] == "FAILED"
    assert "at step 160" in "".join(run["fail_trace"])


@pytest.mark.parametrize("pair,key", [("game='Pongg'", "game"), ("network='resnet'", "network"),
                                      ("total_steps=0", "total_steps"), ("n_envs=0", "n_envs"),
                                      ("total_steps=-5", "total_steps"), ("lrr=0.1", "lrr")])
def test_bad_input_is_one_clear_error_and_no_run_dir(tmp_path, pair, key):
    d = tmp_path / "bad"
    out = subprocess.run([sys.executable, "-m", "mbpaac.cli", "train", "--run-dir", str(d),
                          "with", pair], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    lines = [l for l in out.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and f"'{key}'" in lines[0] and "Traceback" not in out.stderr
    assert not d.exists()


def test_config_errors_name_allowed_values():
    with pytest.raises(C.ConfigError, match="allowed: nips, nature"):
        C.resolve({"network": "resnet"})
    with pytest.raises(C.ConfigError, match="expected int"):
        C.resolve({"n_envs": "32"})


@pytest.mark.slow
def test_periodic_evaluation_logs_with_the_final_protocol_and_leaves_training_alone(tmp_path, tiny):
    cfg = {**tiny, "eval_episodes": 2, "eval_max_frames": 400}
    run_training({**cfg, "eval_every": 200}, tmp_path / "with")
    run_training(cfg, tmp_path / "without")
    m = records.load(tmp_path / "with")
    assert m["eval/return_mean"]["steps"] == [200, 400]
    assert len(m["eval/return"]["values"]) == 4  # 2 episodes per evaluation
    ref = records.load(tmp_path / "without")
    # the evaluations draw from their own RNG stream: training is step-for-step the same
    assert m["losses/policy_loss"]["values"] == ref["losses/policy_loss"]["values"]
    assert C.run_key(C.resolve(cfg)) == C.run_key(C.resolve({**cfg, "eval_every": 0}))


def test_the_phase_clock_charges_each_block_to_its_phase_and_the_rest_to_other(monkeypatch):
    from mbpaac.run import train as T

    now = iter([0.0, 2.0, 2.0, 5.0])         # act 0 -> 2 s, env 2 -> 5 s
    monkeypatch.setattr(T.time, "perf_counter", lambda: next(now))
    clock, logged = T.PhaseClock(), {}
    with clock.phase("act"):
        pass
    with clock.phase("env"):
        pass
    clock.flush(lambda k, v, s: logged.__setitem__(k, v), 100, window_s=10.0)
    assert logged["perf/frac_act"] == 0.2 and logged["perf/frac_env"] == 0.3
    assert logged["perf/frac_other"] == 0.5 and logged["perf/frac_ddm"] == 0.0
    assert sum(logged.values()) == 1.0 and clock.spent["act"] == 0.0  # the next window afresh


def test_the_schedule_says_when_windows_evaluations_and_checkpoints_are_due():
    from mbpaac.run.train import Schedule

    cfg = {"log_every": 100, "checkpoint_every": 250, "eval_every": 0, "eval_episodes": 5}
    due = Schedule(cfg, step=0)
    seen = [(s, w) for s in range(40, 601, 40) for w in ("log", "eval", "checkpoint")
            if due(w, s)]
    assert seen == [(120, "log"), (200, "log"), (280, "checkpoint"), (320, "log"),
                    (400, "log"), (520, "log"), (520, "checkpoint"), (600, "log")]
    resumed = Schedule({**cfg, "eval_every": 300}, step=500)  # from a checkpoint at 500
    assert [w for w in ("log", "eval", "checkpoint") if resumed(w, 600)] == ["log", "eval"]
    assert not resumed("eval", 600) and resumed("checkpoint", 760)
