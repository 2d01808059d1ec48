"""End-to-end MB-PAAC at smoke scale: every bonus trains, DDM losses fall, samples are logged."""
import json

import numpy as np
import pytest

from mbpaac.experiment import run_training

SMOKE = dict(game="Breakout", n_envs=4, total_steps=1600, ddm_warmup=320, ddm_every=320,
             ddm_batches=12, ddm_batch_size=8, replay_capacity=2048, mc_passes=4,
             log_every=160, checkpoint_every=800, eval_episodes=1, eval_max_frames=500,
             sample_every=800, device="cpu", torch_threads=1, env_threads=1)


@pytest.mark.parametrize("bonus,extra", [("al", {}), ("dl", {}), ("du", {}),
                                         ("bdu", {"heads": 3}),
                                         ("du", {"extrinsic": False, "stochastic_adjust": True})])
def test_mbpaac_trains_and_ddm_losses_fall(tmp_path, bonus, extra):
    d = tmp_path / "run"
    run = run_training({**SMOKE, "bonus": bonus, **extra}, d)
    assert run.status == "COMPLETED"
    m = json.loads((d / "metrics.json").read_text())
    ae = m["ddm/ae_loss"]["values"]
    tpm = m["ddm/tpm_loss"]["values"]
    assert len(ae) >= 3 and all(np.isfinite(ae)) and all(np.isfinite(tpm))
    assert ae[-1] < ae[0], f"AE loss did not fall: {ae}"
    assert min(tpm[1:]) < tpm[0], f"TPM loss did not fall: {tpm}"
    assert "ddm/bonus_mean" in m and "ddm/beta" in m
    assert m["ddm/beta"]["values"][0] > m["ddm/beta"]["values"][-1]
    if bonus == "bdu":
        assert any(k.startswith("ddm/tpm_loss_head") for k in m)
    samples = sorted((d / "samples").glob("step_*.npz"))
    assert samples
    s = np.load(samples[-1])
    assert s["frames"].shape[1:] == (84, 84) and s["recon"].shape == s["frames"].shape
    assert s["pred_next"].shape == (4, 84, 84)  # Breakout: one predicted frame per action
