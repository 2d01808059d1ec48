"""End-to-end MB-PAAC at smoke scale: every bonus trains, DDM losses fall, samples are logged."""
import json

import numpy as np
import pytest

from mbpaac.bonus.base import BonusError
from mbpaac.run.experiment import run_training
import records  # tests/records.py: a run's metric series

SMOKE = dict(game="Breakout", n_envs=4, total_steps=960, ddm_warmup=320, ddm_every=320,
             ddm_batches=12, ddm_batch_size=8, replay_capacity=2048, mc_passes=4,
             log_every=160, checkpoint_every=800, eval_episodes=1, eval_max_frames=500,
             sample_every=800, device="cpu", torch_threads=1, env_threads=1)


@pytest.mark.slow
@pytest.mark.parametrize("bonus,extra", [("al", {}), ("dl", {}), ("du", {}),
                                         ("bdu", {"heads": 3}),
                                         ("du", {"extrinsic": False, "stochastic_adjust": True})])
def test_mbpaac_trains_and_ddm_losses_fall(tmp_path, bonus, extra):
    d = tmp_path / "run"
    run = run_training({**SMOKE, "bonus": bonus, **extra}, d)
    assert run.status == "COMPLETED"
    m = records.load(d)
    ae = m["ddm/ae_loss"]["values"]
    tpm = m["ddm/tpm_loss"]["values"]
    assert len(ae) >= 3 and all(np.isfinite(ae)) and all(np.isfinite(tpm))
    assert ae[-1] < ae[0], f"AE loss did not fall: {ae}"
    assert min(tpm[1:]) < tpm[0], f"TPM loss did not fall: {tpm}"
    assert "ddm/bonus_mean" in m and "ddm/beta" in m
    assert m["ddm/beta"]["values"][0] > m["ddm/beta"]["values"][-1]
    if bonus == "bdu":
        assert any(k.startswith("ddm/tpm_loss_head") for k in m)
    frac = {k[len("perf/frac_"):]: np.array(v["values"]) for k, v in m.items()
            if k.startswith("perf/frac_")}
    assert set(frac) == {"act", "env", "bonus", "learn", "ddm", "other"}
    total = sum(frac.values())
    assert np.all(total <= 1.0 + 1e-6) and np.all(total[1:] > 0.8), total  # the phases cover the loop
    assert frac["bonus"].mean() > 0 and frac["ddm"].max() > 0  # the DDM's time is counted
    samples = sorted((d / "samples").glob("step_*.npz"))
    assert samples
    s = np.load(samples[-1])
    assert s["frames"].shape[1:] == (84, 84) and s["recon"].shape == s["frames"].shape
    assert s["pred_next"].shape == (4, 84, 84)  # Breakout: one predicted frame per action


def test_nan_in_a_ddm_loss_fails_the_run_naming_step_and_quantity(tmp_path, monkeypatch):
    from mbpaac.bonus.ddm.autoencoders import CD
    from mbpaac.agent.paac import PAAC

    real = CD.per_sample_loss
    updates = []
    monkeypatch.setattr(PAAC, "update", lambda self, *a: updates.append(a[-1]) or {
        "loss": 0.0, "policy_loss": 0.0, "value_loss": 0.0, "entropy": 0.0, "lr": 0.0,
        "grad_norm": 0.0})
    def nan_loss(self, *a, **k):
        loss, bonus_loss, z = real(self, *a, **k)
        return loss * float("nan"), bonus_loss, z

    monkeypatch.setattr(CD, "per_sample_loss", nan_loss)
    with pytest.raises(BonusError, match="non-finite AE loss at step 320"):
        run_training({**SMOKE, "bonus": "du"}, tmp_path / "nan")
    run = json.loads((tmp_path / "nan" / "run.json").read_text())
    assert run["status"] == "FAILED" and "AE loss at step 320" in "".join(run["fail_trace"])
    assert max(updates) <= 320  # no policy update after the failing round


def test_nan_bonus_never_reaches_the_policy_update(tmp_path, monkeypatch):
    from mbpaac.bonus.ddm import bonuses
    from mbpaac.agent.paac import PAAC

    updates = []
    real_update = PAAC.update
    monkeypatch.setattr(PAAC, "update", lambda self, *a: updates.append(a[-1]) or real_update(self, *a))
    monkeypatch.setattr(bonuses, "uncertainty_bonus", lambda mc, scale=1.0: mc.float().std(0).mean((0, 2)) * float("inf"))
    with pytest.raises(BonusError, match="non-finite DU bonus at step 20"):
        run_training({**SMOKE, "bonus": "du"}, tmp_path / "inf")
    assert updates == []  # failed on the first rollout, before any policy update


def test_the_baselines_study_runs_every_bonus_at_smoke_scale_and_reports(tmp_path, smoke_study):
    """The five bonuses of studies/baselines.toml train on one learner, and the report sees
    each: the one shipped study `make test` trains for real (the others: `make test-studies`).
    The study runs once per test session (`smoke_study`)."""
    from mbpaac.report import build_report

    s = smoke_study("baselines")
    assert sorted(r.config["bonus"] for r in s.runs) == sorted(
        ["none", "du", "icm", "rnd", "disagreement"])
    assert all(v.startswith("COMPLETED") for v in s.statuses.values()), s.statuses
    for r in s.runs:
        name = r.config["bonus"]
        if name in ("none", "du"):
            continue
        m = records.load(s.results / "baselines" / "smoke" / r.dirname)
        assert f"{name}/bonus_mean" in m and f"{name}/loss" in m, sorted(m)
        assert all(np.isfinite(m[f"{name}/loss"]["values"]))
        assert max(m[f"{name}/bonus_mean"]["values"]) > 0     # a bonus that says something
    out = build_report(s.study, "smoke", s.results, tmp_path / "reports")
    text = out.read_text()  # build_report returns the README it wrote
    for label in ("PAAC", "DU", "ICM", "RND", "Disagreement"):
        assert label in text


@pytest.mark.slow
@pytest.mark.parametrize("extra", [{"bonus": "mix", "bonus_mix": "dl=1.0,du=0.5"},
                                   {"bonus": "du", "ddm_replay": "prioritised"}])
def test_mixed_bonus_and_prioritised_replay_train(tmp_path, extra):
    d = tmp_path / "run"
    run = run_training({**SMOKE, **extra}, d)
    assert run.status == "COMPLETED"
    m = records.load(d)
    assert all(np.isfinite(m["ddm/tpm_loss"]["values"])) and max(m["ddm/bonus_mean"]["values"]) > 0
