"""DDM pieces against hand-computed values: attention, AEs, TPM/bonuses, replay, alignment."""
import numpy as np
import pytest
import torch

from mbpaac import config as C
from mbpaac.ddm import bonuses as B
from mbpaac.ddm.attention import attention_weights, reconstruction_loss
from mbpaac.ddm.autoencoders import AUTOENCODERS
from mbpaac.ddm.model import CuriosityModel
from mbpaac.ddm.replay import FrameReplay
from mbpaac.ddm.tpm import TPM
from mbpaac.train import Rollout


def test_attention_weights_on_a_4x4_pair():
    prev = torch.zeros(1, 1, 4, 4)
    cur = torch.zeros(1, 1, 4, 4)
    cur[0, 0, 0, 0] = 0.5    # brighter
    cur[0, 0, 1, 1] = -0.25  # darker (signed variant counts it as unchanged)
    w = attention_weights(cur, prev, mu=4.0)
    # text: squared weight 2*mu = 8 where changed, mu = 4 elsewhere
    sq = w.pow(2)[0, 0]
    assert sq[0, 0] == pytest.approx(8.0) and sq[1, 1] == pytest.approx(8.0)
    assert sq[2, 2] == pytest.approx(4.0)
    ws = attention_weights(cur, prev, mu=4.0, signed=True)[0, 0]
    # code: 2 * (ceil(d) + 1): d = .5 -> 4 (squared 16), d = -.25 -> 2, d = 0 -> 2
    assert ws[0, 0] == 4.0 and ws[1, 1] == 2.0 and ws[3, 3] == 2.0
    # eq. 4.1 on a residual of 0.1 everywhere: mean of (2 changed * 8 + 14 * 4) * 0.01 / 16
    x_hat = cur + 0.1
    loss = reconstruction_loss(x_hat, cur, prev, mu=4.0)
    assert loss.item() == pytest.approx((2 * 8 + 14 * 4) * 0.01 / 16)
    assert reconstruction_loss(x_hat, cur, None).item() == pytest.approx(0.01)


@pytest.mark.parametrize("arch", sorted(AUTOENCODERS))
def test_every_autoencoder_maps_84x84_to_256_and_back(arch):
    ae = AUTOENCODERS[arch](256)
    x = torch.rand(5, 1, 84, 84)
    z = ae.encode(x)
    assert z.shape == (5, 256)
    assert ae.decode(z).shape == (5, 1, 84, 84)
    loss, z2 = ae.per_sample_loss(x, torch.rand(5, 1, 84, 84))
    assert loss.shape == (5,) and torch.isfinite(loss).all() and z2.shape == (5, 256)


def _mc_std(dropout, seed=0):
    torch.manual_seed(seed)
    tpm = TPM(16, 3, width=64, dropout=dropout, heads=1)
    z = torch.randn(20, 16)
    a = torch.randint(0, 3, (20,))
    return B.uncertainty_bonus(tpm.mc_predict(z, z, a, passes=50)).mean().item()


def test_du_is_zero_without_dropout_and_grows_with_the_rate():
    assert _mc_std(0.0) == 0.0
    stds = [_mc_std(p) for p in (0.05, 0.2, 0.5)]
    assert 0 < stds[0] < stds[1] < stds[2]


def test_uncertainty_bonus_by_hand():
    # T=2 passes, h=2 heads, B=1, |z|=2: std over passes of (0, 2) is 1, of (1, 1) is 0
    mc = torch.tensor([[[[0.0, 1.0]], [[3.0, 3.0]]], [[[2.0, 1.0]], [[3.0, 5.0]]]])
    # head 0: stds (1, 0) -> mean .5; head 1: stds (0, 1) -> .5; BDU = .5
    assert B.uncertainty_bonus(mc).item() == pytest.approx(0.5)
    assert B.uncertainty_bonus(mc, scale=2.0).item() == pytest.approx(1.0)


def test_bdu_heads_disagree_after_training_on_different_batches():
    torch.manual_seed(0)
    tpm = TPM(8, 2, width=32, dropout=0.0, heads=2)
    with torch.no_grad():  # start the heads identical, so any disagreement comes from training
        tpm.heads.weight[1].copy_(tpm.heads.weight[0])
        tpm.heads.bias[1].copy_(tpm.heads.bias[0])
    opt = torch.optim.Adam(tpm.parameters(), lr=1e-2)
    za, zb = torch.randn(64, 8), torch.randn(64, 8)
    a = torch.zeros(64, dtype=torch.long)
    for i in range(50):  # head 0 learns target +1, head 1 target -1 on other batches
        head, z = (0, za) if i % 2 == 0 else (1, zb)
        target = torch.full((64, 8), 0.5 if head == 0 else -0.5)
        loss = (tpm.predict_one(z, z, a, head) - target).pow(2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    out = tpm.predict_all(za, za, a)
    assert (out[0] - out[1]).abs().mean() > 0.3


def test_normalisers_adjustment_and_clip():
    assert B.al_bonus(torch.tensor([1.0, 4.0]), 4.0).tolist() == [0.25, 1.0]
    assert B.dl_bonus(torch.tensor([2.0]), 8.0).item() == 0.25
    adj = B.stochastic_adjustment(torch.tensor([0.1, 1.0, 1.5, 10.0]), mean_ae_loss=1.0)
    assert adj.tolist() == [0.5, 1.0, 1.5, 2.0]
    i = B.scaled_bonus(torch.tensor([0.5, 2.0, -3.0]), beta=0.1, clip=0.1)
    assert torch.allclose(i, torch.tensor([0.05, 0.1, -0.1]))


def test_beta_schedule_start_middle_end():
    assert B.beta_schedule(0, 0.1, 1e-4, 1000) == pytest.approx(0.1)
    assert B.beta_schedule(500, 0.1, 1e-4, 1000) == pytest.approx((0.1 + 1e-4) / 2)
    assert B.beta_schedule(1000, 0.1, 1e-4, 1000) == pytest.approx(1e-4)
    assert B.beta_schedule(5000, 0.1, 1e-4, 1000) == pytest.approx(1e-4)
    # the thesis code: max(1e-4, 0.1 - step / 40e6) at 20M steps
    assert B.beta_schedule(20_000_000, 0.1, 1e-4, 40_000_000) == pytest.approx(0.05, abs=1e-4)


def _frame(value):
    return torch.full((84, 84), value, dtype=torch.uint8)


def test_replay_never_straddles_an_episode_start():
    N, rows = 2, 40
    rb = FrameReplay(capacity=rows * N, n_envs=N)
    ep = torch.zeros(N, dtype=torch.long)
    for t in range(100):  # ring wraps; episodes of random length
        first = torch.tensor([t == 0 or t % 7 == 0, t == 0 or t % 5 == 0])
        ep += first.long() * (t > 0)
        frames = torch.stack([_frame(int(ep[n] % 200)) for n in range(N)])
        row = rb.add(frames, first)
        rb.set_action(row, torch.tensor([t % 3, (t + 1) % 3]))
    xp, x, a, xn = rb.sample(500, torch.Generator().manual_seed(0))
    assert torch.equal(xp[:, 0, 0, 0], x[:, 0, 0, 0]) and torch.equal(xn[:, 0, 0, 0], x[:, 0, 0, 0])
    assert len(rb) == rows * N


def test_replay_stores_each_frame_once_and_aligns_actions():
    rb = FrameReplay(capacity=30, n_envs=1)
    for t in range(10):
        row = rb.add(_frame(t)[None], torch.tensor([t == 0]))
        rb.set_action(row, torch.tensor([t]))
    xp, x, a, xn = rb.sample(200, torch.Generator().manual_seed(1))
    t = x[:, 0, 0, 0].long()
    assert torch.equal(a, t)  # the action stored with x_t is a_t
    assert torch.equal(xp[:, 0, 0, 0].long(), t - 1) and torch.equal(xn[:, 0, 0, 0].long(), t + 1)
    assert t.min() >= 1 and t.max() <= 8  # t-1 and t+1 exist, x_0 has no predecessor


class _ValueAE(torch.nn.Module):
    """An 'autoencoder' whose latent is the frame's pixel value, to trace alignment."""

    def __init__(self):
        super().__init__()
        self.p = torch.nn.Parameter(torch.zeros(1))

    def encode(self, x):
        return x.mean((1, 2, 3))[:, None].expand(-1, 4) * 255

    def decode(self, z):
        return z[:, :1, None, None].expand(-1, 1, 84, 84) / 255

    def per_sample_loss(self, x, x_prev, mu=4.0, signed=False):
        z = self.encode(x)
        return z[:, 0], z

    reconstruct = lambda self, x: x  # noqa: E731


def test_bonus_of_step_t_uses_x_prev_x_t_a_t_and_x_next():
    cfg = C.resolve(dict(bonus="dl", n_envs=2, t_max=3, latent_dim=4, device="cpu"))
    model = CuriosityModel(cfg, n_actions=3, device=torch.device("cpu"),
                           rng=np.random.default_rng(0))
    model.ae = _ValueAE()
    seen = {}

    def spy(z_prev, z, a, head=0):
        seen.update(z_prev=z_prev[:, 0].clone(), z=z[:, 0].clone(), a=a.clone())
        return torch.zeros_like(z)

    model.tpm.predict_one = spy
    roll = Rollout(3, 2, torch.device("cpu"))

    def fill(base):  # obs[t] of env n has pixel value base + 10 t + n
        for t in range(4):
            for n in range(2):
                roll.obs[t, n] = base + 10 * t + n
        roll.actions[:] = torch.tensor([[0, 1], [2, 0], [1, 2]])
        roll.dones.zero_()

    fill(0)
    model.begin(roll.obs[0])
    model.intrinsic_reward(roll, 160, None)
    model.observe(roll, 160, lambda *a: None)
    fill(30)  # the next rollout starts where this one ended: obs[0] = 30 + n
    bonus = model.intrinsic_reward(roll, 320, None)
    z_t = seen["z"].view(3, 2)
    assert torch.allclose(z_t[:, 0], torch.tensor([30.0, 40.0, 50.0]))     # x_t
    assert torch.allclose(seen["z_prev"].view(3, 2)[:, 0], torch.tensor([20.0, 30.0, 40.0]))
    assert torch.equal(seen["a"].view(3, 2), roll.actions)                 # a_t, not a_{t-1}
    # DL with a zero prediction is |dz|^2 = (x_{t+1} - x_t)^2 = 100, normaliser 1 before training
    assert torch.allclose(bonus, torch.full((3, 2), min(0.1 * 100.0, 0.1)))


def test_bonus_is_zero_across_an_episode_end():
    cfg = C.resolve(dict(bonus="dl", n_envs=2, t_max=3, latent_dim=4, device="cpu",
                         bonus_clip=1e9, beta_start=1.0, beta_end=1.0))
    model = CuriosityModel(cfg, 3, torch.device("cpu"), np.random.default_rng(0))
    model.ae = _ValueAE()
    model.tpm.predict_one = lambda zp, z, a, head=0: torch.zeros_like(z)
    roll = Rollout(3, 2, torch.device("cpu"))
    for t in range(4):
        roll.obs[t] = 10 * t
    roll.dones[1, 0] = True  # env 0's episode ends at t=1: x_2 is a reset frame
    model.begin(roll.obs[0])
    bonus = model.intrinsic_reward(roll, 160, None)
    assert bonus[0, 0] == 0  # t=0: x_{-1} unknown (first observation)
    assert bonus[1, 0] == 0 and bonus[2, 0] == 0  # done at t=1; t=2 starts a new episode
    assert bonus[1, 1] == pytest.approx(100.0)


@pytest.mark.parametrize("updates,key", [
    (dict(ae_arch="resnet"), "ae_arch"), (dict(bonus="xyz"), "bonus"),
    (dict(bonus="bdu", heads=0), "heads"), (dict(bonus="du", mc_passes=1), "mc_passes"),
    (dict(bonus="du", tpm_dropout=1.0), "tpm_dropout"), (dict(bonus="du", tpm_dropout=-0.1), "tpm_dropout"),
    (dict(bonus="dl", heads=4), "heads")])
def test_bad_ddm_config_names_the_key(updates, key):
    with pytest.raises(C.ConfigError, match=f"'{key}'"):
        C.resolve(updates)
