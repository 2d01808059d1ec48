"""DDM pieces against hand-computed values: attention, AEs, TPM/bonuses, replay, alignment."""
import numpy as np
import pytest
import torch

from mbpaac.bonus import schedule as S
from mbpaac import config as C
from mbpaac.bonus.ddm import bonuses as B
from mbpaac.bonus.ddm.attention import attention_weights, reconstruction_loss
from mbpaac.bonus.ddm.autoencoders import AutoEncoder, keras_init_
from mbpaac.registry import AUTOENCODERS
from mbpaac.bonus.ddm.model import DDMBonus, Transitions
from mbpaac.bonus.ddm.replay import FrameReplay
from mbpaac.bonus.ddm.tpm import TPM
from mbpaac.run.train import Rollout


def test_attention_weights_on_a_4x4_pair():
    cur = torch.zeros(1, 1, 4, 4)
    nxt = torch.zeros(1, 1, 4, 4)
    nxt[0, 0, 0, 0] = 0.5    # the next frame is brighter here (an object moves in)
    nxt[0, 0, 1, 1] = -0.25  # darker (the signed variant counts it as unchanged)
    w = attention_weights(cur, nxt, mu=4.0)
    # text: squared weight 2*mu = 8 where x_{t+1} differs from x_t, mu = 4 elsewhere
    sq = w.pow(2)[0, 0]
    assert sq[0, 0] == pytest.approx(8.0) and sq[1, 1] == pytest.approx(8.0)
    assert sq[2, 2] == pytest.approx(4.0)
    ws = attention_weights(cur, nxt, mu=4.0, signed=True)[0, 0]
    # code: 2 * (ceil(x_next - x) + 1): d = .5 -> 4 (squared 16), d = -.25 -> 2, d = 0 -> 2
    assert ws[0, 0] == pytest.approx(4.0) and ws[1, 1] == pytest.approx(2.0)
    assert ws[3, 3] == pytest.approx(2.0)
    # eq. 4.1 on a residual of 0.1 everywhere: mean of (2 changed * 8 + 14 * 4) * 0.01 / 16
    x_hat = cur + 0.1
    loss = reconstruction_loss(x_hat, cur, nxt, mu=4.0)
    assert loss.item() == pytest.approx((2 * 8 + 14 * 4) * 0.01 / 16)
    assert reconstruction_loss(x_hat, cur, None).item() == pytest.approx(0.01)


def test_signed_attention_upweights_the_pixels_an_object_moves_into():
    # a 1-pixel "ball" moves from column 0 (x_t) to column 1 (x_{t+1})
    x_t = torch.zeros(1, 1, 1, 3)
    x_t[..., 0] = 0.6
    x_next = torch.zeros(1, 1, 1, 3)
    x_next[..., 1] = 0.6
    w = attention_weights(x_t, x_next, mu=4.0, signed=True).pow(2)[0, 0, 0]
    # moves into column 1: squared weight 16; leaves column 0 (darker): 4; column 2: 4
    assert w.tolist() == pytest.approx([4.0, 16.0, 4.0])
    # the code's formula as it is: a pixel going from 1.0 to 0 gets ceil(-1) + 1 = 0
    assert attention_weights(torch.ones(1), torch.zeros(1), signed=True).item() == 0.0


@pytest.mark.parametrize("arch", sorted(AUTOENCODERS))
def test_every_autoencoder_maps_84x84_to_256_and_back(arch):
    ae = AUTOENCODERS[arch](256)
    x = torch.rand(5, 1, 84, 84)
    z = ae.encode(x)
    assert z.shape == (5, 256)
    assert ae.decode(z).shape == (5, 1, 84, 84)
    loss, bonus_loss, z2 = ae.per_sample_loss(x, torch.rand(5, 1, 84, 84))
    assert loss.shape == (5,) and torch.isfinite(loss).all() and z2.shape == (5, 256)
    assert bonus_loss.shape == (5,) and torch.isfinite(bonus_loss).all()


def test_vcd_loss_has_no_attention_and_its_al_term_is_the_reconstruction():
    torch.manual_seed(0)
    ae = AUTOENCODERS["vcd"](16)
    x = torch.rand(3, 1, 84, 84)
    x_next = torch.rand(3, 1, 84, 84)
    ae.norm_with_kl = False      # the normaliser's quantity is then the BCE alone
    torch.manual_seed(1)
    with_next, bce, _ = ae.per_sample_loss(x, x_next)
    torch.manual_seed(1)
    without, bce2, _ = ae.per_sample_loss(x, None)
    assert torch.allclose(with_next, without) and torch.allclose(bce, bce2)  # x_next unused
    assert (with_next > bce).all()  # the training loss adds the KL term; the AL term does not
    # bonus_loss = BCE summed over pixels of decode(z_mean), worked through torch's formula
    x_hat = ae.reconstruct(x)
    manual = -(x * x_hat.log() + (1 - x) * (1 - x_hat).log()).flatten(1).sum(1)
    assert torch.allclose(ae.bonus_loss(x_hat, x, x_next), manual, rtol=1e-4)


def test_vcd_al_scores_the_reconstruction_of_a_sampled_z():
    torch.manual_seed(0)
    ae = AUTOENCODERS["vcd"](16)
    x = torch.rand(3, 1, 84, 84)
    torch.manual_seed(5)
    z, x_hat = ae.encode_for_bonus(x)
    torch.manual_seed(5)
    h = ae.fc(ae.conv(x))
    mean, logvar = ae.mean(h), ae.logvar(h)
    eps = torch.randn_like(mean)   # the same draw: z = z_mean + exp(logvar / 2) * eps
    assert torch.allclose(z, mean)                       # the TPM and DL/DU/BDU get z_mean
    assert torch.allclose(x_hat, ae.decode(mean + torch.exp(0.5 * logvar) * eps), atol=1e-6)
    assert not torch.allclose(x_hat, ae.reconstruct(x))  # not decode(z_mean)
    # a deterministic AE scores decode(encode(x))
    cd = AUTOENCODERS["cd"](16)
    z_cd, xh_cd = cd.encode_for_bonus(x)
    assert torch.equal(z_cd, cd.encode(x)) and torch.equal(xh_cd, cd.reconstruct(x))


def test_keras_init_by_hand():
    torch.manual_seed(0)
    cd = keras_init_(AUTOENCODERS["cd"](256))
    # glorot_uniform: sqrt(6 / (fan_in + fan_out)), fans = channels x 6 x 6
    first, last = cd.conv[0], cd.deconv[-1]
    for layer, fans in ((first, 36 + 64 * 36), (last, 64 * 36 + 36), (cd.fc[0], 6400 + 256),
                        (cd.deconv[0], 2 * 64 * 36)):
        bound = (6 / fans) ** 0.5
        w = layer.weight.abs().max().item()
        assert 0.9 * bound < w <= bound, (layer, w, bound)
        assert layer.bias.abs().max().item() == 0.0
    assert (6 / 2340) ** 0.5 == pytest.approx(0.0506, abs=1e-4)   # CD's first conv, as the author's code initialises it
    # torch's default for the same conv: U(+-1/sqrt(36)) = U(+-0.167), biases too
    torch.manual_seed(0)
    plain = AUTOENCODERS["cd"](256).conv[0]
    assert 0.15 < plain.weight.abs().max().item() <= 1 / 6 and plain.bias.abs().max() > 0


@pytest.mark.parametrize("init", ["keras", "torch"])
def test_ddm_init_reaches_every_ae_layer_and_leaves_the_tpm_as_the_code(init):
    cfg = C.resolve(dict(bonus="du", ae_arch="vcd", latent_dim=16, device="cpu",
                         ddm_init=init, tpm_width=64))
    torch.manual_seed(0)
    model = DDMBonus(cfg, 4, torch.device("cpu"), np.random.default_rng(0))
    layers = [m for m in model.ae.modules()
              if isinstance(m, (torch.nn.Linear, torch.nn.Conv2d, torch.nn.ConvTranspose2d))]
    assert len(layers) == 10  # 3 convs, fc 512, mean, logvar, decoder fc, 3 deconvs
    zero_bias = [bool((m.bias == 0).all()) for m in layers]
    assert all(zero_bias) if init == "keras" else not any(zero_bias)
    # the TPM: the code's `fc` init U(+-1/sqrt(fan_in)) on weights and biases, either way
    first = model.tpm.body[0]
    bound = 1 / (2 * 16 + 4) ** 0.5
    assert first.weight.abs().max() <= bound and first.bias.abs().max() > 0.5 * bound


def test_ddm_init_is_left_out_of_the_key_of_a_run_without_the_ddm():
    for bonus, same in (("none", True), ("icm", True), ("du", False), ("al", False)):
        cfg = C.resolve(dict(bonus=bonus))
        other = {**cfg, "ddm_init": "torch"}
        assert (C.run_key(cfg) == C.run_key(other)) is same, bonus


def test_vcd_normalisers_run_over_samples_and_cd_over_minibatch_means():
    seen = {}
    for arch in ("vcd", "cd"):
        cfg = C.resolve(dict(bonus="al", ae_arch=arch, n_envs=1, latent_dim=8, device="cpu",
                             ddm_batch_size=4, ddm_batches=3, ddm_precision="fp32"))
        model = DDMBonus(cfg, 3, torch.device("cpu"), np.random.default_rng(0))
        for t in range(10):
            row = model.replay.add(torch.randint(0, 255, (1, 84, 84), dtype=torch.uint8),
                                   torch.tensor([t == 0]))
            model.replay.set_action(row, torch.tensor([0]))
        got = seen[arch] = []
        real = model.ae.per_sample_loss

        def spy(*a, real=real, got=got, **k):
            out = real(*a, **k)
            got.append(out[1].detach().clone())
            return out

        model.ae.per_sample_loss = spy
        model.train_round(5120, lambda *a: None)
        per_sample = torch.cat(got)                           # 3 minibatches x 4 samples
        means = torch.stack([g.mean() for g in got])
        if arch == "vcd":
            assert model.norm["max_ae"] == pytest.approx(per_sample.max().item())
            assert model.norm["max_ae"] > means.max().item()
        else:
            assert model.norm["max_ae"] == pytest.approx(means.max().item())
        assert model.norm["mean_ae"] == pytest.approx(per_sample.mean().item(), rel=1e-5)


def test_vcd_normalisers_are_bce_plus_kl_as_the_code_or_bce_alone():
    """The author's code for VCD: AL = BCE / max(BCE + KL), the adjustment BCE / mean(BCE + KL)."""
    torch.manual_seed(0)
    ae = AUTOENCODERS["vcd"](16)
    x = torch.rand(4, 1, 84, 84)
    torch.manual_seed(3)
    loss, norm_q, z_mean = ae.per_sample_loss(x, None)
    # by hand, with the same draw of eps: BCE summed per frame, KL of N(mean, exp(logvar))
    torch.manual_seed(3)
    h = ae.fc(ae.conv(x))
    mean, logvar = ae.mean(h), ae.logvar(h)
    z = mean + torch.exp(0.5 * logvar) * torch.randn_like(mean)
    p = torch.sigmoid(ae.deconv(ae.dec_fc(z).view(-1, 64, 10, 10)))
    bce = -(x * p.log() + (1 - x) * (1 - p).log()).flatten(1).sum(1)
    kl = 0.5 * (mean.pow(2) + logvar.exp() - 1 - logvar).sum(1)
    assert (kl > 0).all()
    assert torch.allclose(loss, bce + kl, rtol=1e-4)
    assert torch.allclose(norm_q, bce + kl, rtol=1e-4)         # default: the code's
    ae.norm_with_kl = False
    torch.manual_seed(3)
    _, norm_bce, _ = ae.per_sample_loss(x, None)
    assert torch.allclose(norm_bce, bce, rtol=1e-4)
    # the config key reaches the model
    for choice, with_kl in (("bce_kl", True), ("bce", False)):
        cfg = C.resolve(dict(bonus="al", ae_arch="vcd", latent_dim=8, device="cpu",
                             vcd_norm=choice, tpm_width=16))
        model = DDMBonus(cfg, 3, torch.device("cpu"), np.random.default_rng(0))
        assert model.ae.norm_with_kl is with_kl


def test_vcd_norm_is_in_the_key_only_where_a_vcd_run_reads_the_normalisers():
    for updates, counts in ((dict(bonus="al", ae_arch="vcd"), True),
                            (dict(bonus="du", ae_arch="vcd", stochastic_adjust=True), True),
                            (dict(bonus="du", ae_arch="vcd"), False),   # DU reads no AL norm
                            (dict(bonus="al", ae_arch="cd"), False),
                            (dict(bonus="none"), False)):
        cfg = C.resolve(updates)
        assert (C.run_key(cfg) != C.run_key({**cfg, "vcd_norm": "bce"})) is counts, updates


def _mc_std(dropout, seed=0):
    torch.manual_seed(seed)
    tpm = TPM(16, 3, width=64, dropout=dropout, heads=1)
    z = torch.randn(20, 16)
    a = torch.randint(0, 3, (20,))
    return B.uncertainty_bonus(tpm.mc_predict(z, z, a, passes=50)).mean().item()


def test_du_is_zero_without_dropout_and_grows_with_the_rate():
    assert _mc_std(0.0) == pytest.approx(0.0, abs=1e-6)  # no dropout: passes agree to rounding
    stds = [_mc_std(p) for p in (0.05, 0.2, 0.5)]
    assert 0 < stds[0] < stds[1] < stds[2]


def test_the_fused_mc_pass_is_t_plain_passes_with_the_same_masks():
    """mc_predict's one forward of T*B rows (the first layer once, T masks over its repeats,
    every head at once) equals T plain passes through the TPM, pass by pass and head by head,
    with the masks it drew (read back from each dropout's output)."""
    torch.manual_seed(0)
    T, B_, h = 4, 6, 3
    tpm = TPM(8, 3, width=32, dropout=0.3, heads=h)
    z_prev, z, a = torch.randn(B_, 8), torch.randn(B_, 8), torch.randint(0, 3, (B_,))
    masks = []
    hooks = [tpm.body[i].register_forward_hook(        # kept units, scaled by 1 / (1 - p)
        lambda mod, inp, out: masks.append((out != 0) / 0.7)) for i in (2, 5)]
    mc = tpm.mc_predict(z_prev, z, a, passes=T)                   # (T, h, B, |z|)
    for hk in hooks:
        hk.remove()
    m1, m2 = (m.view(T, B_, -1) for m in masks)                   # (T, B, width) each
    assert mc.shape == (T, h, B_, 8) and 0.5 < (m1 > 0).float().mean() < 0.9
    x = tpm.inputs(z_prev, z, a)
    for t in range(T):                                             # the plain passes
        h1 = torch.tanh(tpm.body[0](x)) * m1[t]
        h2 = torch.tanh(tpm.body[3](h1)) * m2[t]
        for k in range(h):
            want = torch.tanh(h2 @ tpm.heads.weight[k] + tpm.heads.bias[k])
            assert torch.allclose(mc[t, k], want, atol=1e-6), (t, k)
    assert not torch.allclose(mc[0], mc[1])                        # the passes differ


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
    assert B.al_bonus(torch.tensor([1.0, 4.0]), 4.0).tolist() == pytest.approx([0.25, 1.0])
    assert B.dl_bonus(torch.tensor([2.0]), 8.0).item() == pytest.approx(0.25)
    adj = B.stochastic_adjustment(torch.tensor([0.1, 1.0, 1.5, 10.0]), mean_ae_loss=1.0)
    assert adj.tolist() == pytest.approx([0.5, 1.0, 1.5, 2.0])
    i = S.scaled_bonus(torch.tensor([0.5, 2.0, -3.0]), beta=0.1, clip=0.1)
    assert torch.allclose(i, torch.tensor([0.05, 0.1, -0.1]))


def test_beta_schedule_start_middle_end():
    assert S.beta_schedule(0, 0.1, 1e-4, 1000) == pytest.approx(0.1)
    assert S.beta_schedule(500, 0.1, 1e-4, 1000) == pytest.approx((0.1 + 1e-4) / 2)
    assert S.beta_schedule(1000, 0.1, 1e-4, 1000) == pytest.approx(1e-4)
    assert S.beta_schedule(5000, 0.1, 1e-4, 1000) == pytest.approx(1e-4)
    # the thesis code: max(1e-4, 0.1 - step / 40e6) = a linear fall to 1e-4 over 3.996M steps
    # (0.05 at 2M, the floor from ~4M on), not over 40M
    for step in (0, 1_000_000, 2_000_000, 3_996_000, 4_000_000, 20_000_000, 80_000_000):
        code = max(1e-4, 0.1 - step / 40e6)
        assert S.beta_schedule(step, 0.1, 1e-4, 3_996_000) == pytest.approx(code, rel=1e-9)
    assert S.beta_schedule(2_000_000, 0.1, 1e-4, 3_996_000) == pytest.approx(0.05)
    assert S.beta_schedule(20_000_000, 0.1, 1e-4, 3_996_000) == pytest.approx(1e-4)


def test_the_thesis_code_preset_uses_the_codes_beta():
    from mbpaac.study.spec import expand, load_study

    runs = {r.name: r.config for r in expand(load_study("thesis_code"), "paper")}
    code = runs["code-s0"]
    for step in (1_000_000, 3_000_000, 40_000_000):
        beta = S.beta_schedule(step, code["beta_start"], code["beta_end"], code["beta_horizon"])
        assert beta == pytest.approx(max(1e-4, 0.1 - step / 40e6))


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
    xp, x, a, xn, *_ = rb.sample(500, torch.Generator().manual_seed(0))
    assert torch.equal(xp[:, 0, 0, 0], x[:, 0, 0, 0]) and torch.equal(xn[:, 0, 0, 0], x[:, 0, 0, 0])
    assert len(rb) == rows * N


def test_replay_stores_each_frame_once_and_aligns_actions():
    rb = FrameReplay(capacity=30, n_envs=1)
    for t in range(10):
        row = rb.add(_frame(t)[None], torch.tensor([t == 0]))
        rb.set_action(row, torch.tensor([t]))
    xp, x, a, xn, *_ = rb.sample(200, torch.Generator().manual_seed(1))
    t = x[:, 0, 0, 0].long()
    assert torch.equal(a, t)  # the action stored with x_t is a_t
    assert torch.equal(xp[:, 0, 0, 0].long(), t - 1) and torch.equal(xn[:, 0, 0, 0].long(), t + 1)
    assert t.min() >= 1 and t.max() <= 8  # t-1 and t+1 exist, x_0 has no predecessor


def _filled_replay(rows=12, n=3):
    rb = FrameReplay(capacity=rows * n, n_envs=n)
    for t in range(rows + 5):  # wraps
        row = rb.add(torch.stack([_frame((7 * t + e) % 256) for e in range(n)]),
                     torch.tensor([t % 6 == 0] * n))
        rb.set_action(row, torch.tensor([t % 4] * n))
    rb.update_priority(torch.tensor([4, 5]), torch.tensor([2.0, 3.0]))
    return rb


def test_a_replay_checkpoint_holds_its_frames_compressed_and_restores_them_exactly(tmp_path):
    rb = _filled_replay()
    torch.save(rb.state_dict(), tmp_path / "r.pt")
    state = torch.load(tmp_path / "r.pt", weights_only=False)
    assert "frames" not in state and len(state["frames_zlib"]) < rb.frames.numel() / 10
    back = FrameReplay(capacity=36, n_envs=3)
    back.load_state_dict(state)
    for k in ("frames", "actions", "first", "has_action", "priority"):
        assert torch.equal(getattr(back, k), getattr(rb, k)), k
    assert (back.head, back.count, back.max_priority) == (rb.head, rb.count, rb.max_priority)
    g = lambda: torch.Generator().manual_seed(3)  # noqa: E731
    for a, b in zip(rb.sample(64, g(), alpha=0.6), back.sample(64, g(), alpha=0.6)):
        assert torch.equal(a, b)


def test_a_replay_loads_the_raw_frames_of_an_older_checkpoint():
    rb = _filled_replay()
    old = {**rb.state_dict(), "frames": rb.frames}  # the raw form, as before compression
    del old["frames_zlib"]
    back = FrameReplay(capacity=36, n_envs=3)
    back.load_state_dict(old)
    assert torch.equal(back.frames, rb.frames) and back.head == rb.head


class _ValueAE(AutoEncoder):
    """An 'autoencoder' whose latent is the frame's pixel value, to trace alignment."""

    def __init__(self):
        super().__init__()
        self.p = torch.nn.Parameter(torch.zeros(1))

    def encode(self, x):
        return x.mean((1, 2, 3))[:, None].expand(-1, 4) * 255

    def decode(self, z):
        return z[:, :1, None, None].expand(-1, 1, 84, 84) / 255

    def per_sample_loss(self, x, x_next, mu=4.0, signed=False):
        z = self.encode(x)
        return z[:, 0], z[:, 0], z

    def bonus_loss(self, x_hat, x, x_next, mu=4.0, signed=False):
        """Traceable L_AE: 1000 * value(x_hat) + value(x_next), values in 0..255."""
        return 1000 * x_hat.mean((1, 2, 3)) * 255 + x_next.mean((1, 2, 3)) * 255

    reconstruct = lambda self, x: x  # noqa: E731


def test_bonus_of_step_t_uses_x_prev_x_t_a_t_and_x_next():
    cfg = C.resolve(dict(bonus="dl", n_envs=2, t_max=3, latent_dim=4, device="cpu"))
    model = DDMBonus(cfg, n_actions=3, device=torch.device("cpu"),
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
    model = DDMBonus(cfg, 3, torch.device("cpu"), np.random.default_rng(0))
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


def _traced_rollout(roll, base):
    """obs[t] of env n: every pixel of every stacked frame = base + 10 t + n."""
    for t in range(roll.obs.shape[0]):
        for n in range(roll.obs.shape[1]):
            roll.obs[t, n] = base + 10 * t + n


def test_al_bonus_of_step_t_is_l_ae_of_x_t_weighted_against_x_next():
    cfg = C.resolve(dict(bonus="al", n_envs=2, t_max=3, latent_dim=4, device="cpu",
                         bonus_clip=1e9, beta_start=1.0, beta_end=1.0))
    model = DDMBonus(cfg, 3, torch.device("cpu"), np.random.default_rng(0))
    model.ae = _ValueAE()
    roll = Rollout(3, 2, torch.device("cpu"))
    _traced_rollout(roll, 0)
    model.begin(roll.obs[0])
    model.intrinsic_reward(roll, 160, None)
    model.observe(roll, 160, lambda *a: None)
    _traced_rollout(roll, 30)   # obs[0] = 30 + n = the last rollout's obs[T]
    bonus = model.intrinsic_reward(roll, 320, None)
    # _ValueAE's L_AE = 1000 * x_hat(x_t) + x_next: step t of env 0 has x_t = 30 + 10t and
    # x_{t+1} = 40 + 10t (a pairing of x_t with x_{t-1} = 20 + 10t would give 1000 * x_t + 20 + 10t)
    t = torch.arange(3.0)
    assert torch.allclose(bonus[:, 0], 1000 * (30 + 10 * t) + (40 + 10 * t))
    assert torch.allclose(bonus[:, 1], 1000 * (31 + 10 * t) + (41 + 10 * t))


def test_ddm_training_weights_x_t_against_x_next():
    cfg = C.resolve(dict(bonus="du", n_envs=1, t_max=3, latent_dim=4, device="cpu",
                         ddm_batch_size=16, ddm_batches=1, mc_passes=2))
    model = DDMBonus(cfg, 3, torch.device("cpu"), np.random.default_rng(0))
    for t in range(10):
        row = model.replay.add(_frame(t)[None], torch.tensor([t == 0]))
        model.replay.set_action(row, torch.tensor([0]))
    seen = {}
    real = model.ae.per_sample_loss

    def spy(x, x_next, *a, **k):
        seen.update(x=x[:, 0, 0, 0] * 255, x_next=x_next[:, 0, 0, 0] * 255)
        return real(x, x_next, *a, **k)

    model.ae.per_sample_loss = spy
    model.train_round(5120, lambda *a: None)
    assert torch.allclose(seen["x_next"], seen["x"] + 1)  # x_{t+1}, not x_{t-1}


def test_cache_is_reencoded_after_a_ddm_round():
    cfg = C.resolve(dict(bonus="du", n_envs=2, t_max=3, latent_dim=8, device="cpu",
                         ddm_warmup=0, ddm_every=10_000, ddm_batch_size=4, ddm_batches=3,
                         mc_passes=2, ddm_precision="fp32", replay_capacity=64))
    model = DDMBonus(cfg, 3, torch.device("cpu"), np.random.default_rng(0))
    roll = Rollout(3, 2, torch.device("cpu"))
    gen = torch.Generator().manual_seed(0)
    roll.obs[:] = torch.randint(0, 255, roll.obs.shape, generator=gen, dtype=torch.uint8)
    model.begin(roll.obs[0])
    for step in (6, 12, 18):  # fill the replay; the first round trains at step 6
        model.intrinsic_reward(roll, step, None)
        model.observe(roll, step, lambda *a: None)
    # a round at step 24 changes the AE (Adam steps): the cache must hold its encoding
    model.next_train = 0
    model.observe(roll, 24, lambda *a: None)
    with torch.no_grad():
        expected = model.ae.encode(roll.obs[3, :, -1].reshape(-1, 1, 84, 84).float() / 255)
        expected_prev = model.ae.encode(roll.obs[2, :, -1].reshape(-1, 1, 84, 84).float() / 255)
    assert torch.allclose(model.cache["z"], expected, atol=1e-5)
    assert torch.allclose(model.cache["z_prev"], expected_prev, atol=1e-5)


def test_resume_restarts_episodes_in_the_ddm():
    cfg = C.resolve(dict(bonus="dl", n_envs=2, t_max=3, latent_dim=4, device="cpu"))
    model = DDMBonus(cfg, 3, torch.device("cpu"), np.random.default_rng(0))
    roll = Rollout(3, 2, torch.device("cpu"))
    model.begin(roll.obs[0])
    model.observe(roll, 6, lambda *a: None)     # no done: prev_done is now all False
    assert not model.prev_done.any()
    state = model.state_dict()
    resumed = DDMBonus(cfg, 3, torch.device("cpu"), np.random.default_rng(1))
    resumed.load_state_dict(state)
    resumed.begin(roll.obs[0])                  # train() resets the envs, then calls begin
    assert resumed.first_flags(roll)[0].all()   # obs[0] starts an episode in every env
    head = resumed.replay.head
    resumed.observe(roll, 12, lambda *a: None)
    assert resumed.replay.first[head].all()     # so no replay sample straddles the resume


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
@pytest.mark.parametrize("bonus", ["al", "dl", "du"])
def test_ddm_runs_in_either_precision_on_any_cpu(precision, bonus):
    """bf16 must work whether or not this CPU has native bf16 (autocast emulates it)."""
    cfg = C.resolve(dict(bonus=bonus, n_envs=2, t_max=3, device="cpu", ddm_precision=precision,
                         ddm_batch_size=4, ddm_batches=2, mc_passes=3, replay_capacity=64,
                         ddm_warmup=0))
    model = DDMBonus(cfg, 3, torch.device("cpu"), np.random.default_rng(0))
    assert model.dtype == (torch.bfloat16 if precision == "bf16" else torch.float32)
    roll = Rollout(3, 2, torch.device("cpu"))
    roll.obs[:] = torch.randint(0, 255, roll.obs.shape, generator=torch.Generator().manual_seed(0),
                                dtype=torch.uint8)
    model.begin(roll.obs[0])
    for step in (6, 12, 18):
        bonus_t = model.intrinsic_reward(roll, step, None)
        model.observe(roll, step, lambda *a: None)
    assert bonus_t.dtype == torch.float32 and torch.isfinite(bonus_t).all()
    assert np.isfinite(model.norm["max_ae"]) and np.isfinite(model.norm["max_tpm"])


def _moving_patch_frames(n=16, seed=0):
    """Frames x_t and x_{t+1}: a noisy background with a 2x4 'ball' moved by one pixel, so the
    latent change z_{t+1} - z_t is small against the latents themselves (Breakout's case)."""
    gen = torch.Generator().manual_seed(seed)
    x = torch.randint(0, 60, (n, 84, 84), generator=gen, dtype=torch.uint8)
    x_next = x.clone()
    x[:, 40:42, 30:34] = 255
    x_next[:, 41:43, 30:34] = 255
    return x, x_next


@pytest.mark.parametrize("arch", ["cd", "vcd", "cmp", "fc"])
def test_bf16_keeps_the_latents_fp32_so_a_small_latent_change_survives(arch):
    """DL's target z_{t+1} - z_t: in bf16 latents (8-bit mantissa) its error was ~70% of it on
    a trained DDM (docs/performance.md, "bf16 vs fp32 bonuses"); the latent projection now runs in fp32."""
    cfg = C.resolve(dict(bonus="dl", ae_arch=arch, n_envs=2, device="cpu", ddm_precision="bf16"))
    model = DDMBonus(cfg, 3, torch.device("cpu"), np.random.default_rng(0))
    x, x_next = _moving_patch_frames()
    z16, zn16 = (model._encode(f)[0] for f in (x, x_next))
    model.dtype = torch.float32
    z32, zn32 = (model._encode(f)[0] for f in (x, x_next))
    # fp32 latents, not bf16 ones widened: most nonzero latents are not bf16 numbers
    nz = z16[z16 != 0]
    assert z16.dtype == torch.float32 and len(nz) > 0
    assert (nz.bfloat16().float() == nz).float().mean() < 0.5
    target32, target16 = zn32 - z32, zn16 - z16
    assert target32.norm() > 0
    assert (target16 - target32).norm() / target32.norm() < 0.05


def test_the_tpm_scores_in_fp32_whatever_the_ddm_precision():
    cfg = C.resolve(dict(bonus="mix", bonus_mix="dl=1.0,du=1.0", n_envs=2, latent_dim=32,
                         device="cpu", ddm_precision="bf16", mc_passes=4))
    model = DDMBonus(cfg, 3, torch.device("cpu"), np.random.default_rng(0))
    gen = torch.Generator().manual_seed(0)
    z_prev, z = torch.rand(2, 64, 32, generator=gen)
    a = torch.randint(0, 3, (64,), generator=gen)
    with torch.no_grad():
        model.tpm.eval()
        pred = model.tpm.predict_one(z_prev, z, a, 0)
    # the TPM nearly right: DL is a small residual, which bf16 inputs and outputs would swamp
    z_next = z + pred + 1e-3 * torch.randn(64, 32, generator=gen)
    batch = Transitions(z_prev, z, z_next, a, None)
    torch.manual_seed(1)
    in_bf16 = model.score(batch)
    model.dtype = torch.float32
    torch.manual_seed(1)
    in_fp32 = model.score(batch)
    for name in ("dl", "du"):
        assert torch.allclose(in_bf16[name], in_fp32[name], rtol=1e-6, atol=0), name


def test_the_cpu_allocator_setting_is_taken_where_glibc_runs():
    import platform

    from mbpaac.run.cpu import tune_allocator

    if platform.libc_ver()[0] != "glibc":
        pytest.skip("mallopt is glibc's")
    assert tune_allocator() is True  # both mallopt calls accepted (a value out of range is not)


def test_bf16_on_cuda_is_native_bf16_on_the_runs_own_device(monkeypatch):
    import contextlib

    from mbpaac.bonus.ddm import model

    asked = {}

    @contextlib.contextmanager
    def on(device):
        asked["device"] = device
        yield

    def supported(including_emulation=True):   # a V100/T4: bf16 only when emulation counts
        asked["emulation"] = including_emulation
        return including_emulation

    monkeypatch.setattr(torch.cuda, "device", on)
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", supported)
    dev = torch.device("cuda:1")
    assert model.bf16_supported(dev) is False                # emulated bf16: fp32 instead
    assert asked == {"device": dev, "emulation": False}
    assert model.resolve_precision("auto", dev) == torch.float32
