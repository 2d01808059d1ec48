"""The DDM's fast path (mbpaac/bonus/ddm/fast.py) computes what torch's plain layers and Adam do.

A model as the run builds it and a copy rebuilt from torch's own ConvTranspose2d, NCHW
layout and the default Adam train one fp32 round from the same state and the same random
draws; their losses, weights and next bonuses agree to float reassociation (1e-5)."""
import copy

import numpy as np
import pytest
import torch
from torch import nn

from mbpaac import config as C
from mbpaac.bonus.ddm import bonuses as B
from mbpaac.bonus.ddm import fast
from mbpaac.bonus.ddm.model import DDMBonus
from mbpaac.run.train import Rollout

CPU = torch.device("cpu")


def _plain(model: DDMBonus) -> DDMBonus:
    """A copy of `model` on torch's plain layers, layout and optimiser (state carried over)."""
    ref = copy.deepcopy(model)
    for parent in ref.ae.modules():
        for name, child in parent.named_children():
            if isinstance(child, fast.ConvTranspose2d):
                plain = nn.ConvTranspose2d(child.in_channels, child.out_channels,
                                           child.kernel_size, child.stride, child.padding)
                plain.load_state_dict(child.state_dict())
                setattr(parent, name, plain)
    ref.ae = ref.ae.to(memory_format=torch.contiguous_format)
    assert not any(isinstance(m, fast.ConvTranspose2d) for m in ref.ae.modules())
    for opt in ("opt_ae", "opt_tpm"):
        net = ref.ae if opt == "opt_ae" else ref.tpm
        plain = torch.optim.Adam(net.parameters(), lr=model.cfg["ddm_lr"], foreach=False)
        plain.load_state_dict(getattr(ref, opt).state_dict())   # Adam's moments and steps
        for group in plain.param_groups:                        # (the state dict says fused)
            group.update(fused=False, foreach=False)
        setattr(ref, opt, plain)
    return ref


@pytest.mark.parametrize("bonus", ["du", "al"])
def test_a_fp32_round_and_its_bonus_match_torch_plain_layers(bonus):
    cfg = C.resolve(dict(bonus=bonus, device="cpu", n_envs=8, ddm_batches=3, ddm_batch_size=8,
                         replay_capacity=512, ddm_warmup=0, mc_passes=5,
                         ddm_precision="fp32", ddm_init="keras"))
    torch.manual_seed(0)
    model = DDMBonus(cfg, 4, CPU, np.random.default_rng(0))
    assert isinstance(model.opt_ae, torch.optim.Adam) and model.opt_ae.defaults["fused"]
    roll = Rollout(cfg["t_max"], cfg["n_envs"], CPU)
    g = torch.Generator().manual_seed(1)
    roll.obs.copy_(torch.randint(0, 255, roll.obs.shape, generator=g, dtype=torch.uint8))
    model.begin(roll.obs[0])
    for _ in range(6):   # fills the replay; the first trains a round, so Adam has state
        model.observe(roll, 0, lambda *a: None)
    assert model.opt_ae.state
    ref = _plain(model)

    def round_and_bonus(m):
        logs = {}
        torch.manual_seed(2)                          # the TPM's dropout draws
        for _ in range(2):                            # a second round: Adam's state is used
            assert m.train_round(0, lambda k, v, s: logs.setdefault(k, []).append(v))
        torch.manual_seed(3)
        m._remember(roll.obs[-2, :, -1], roll.obs[-1, :, -1])
        return logs, m.intrinsic_reward(roll, 10**6, None)

    logs_fast, bonus_fast = round_and_bonus(model)
    logs_ref, bonus_ref = round_and_bonus(ref)
    assert logs_fast.keys() == logs_ref.keys()
    for k in logs_fast:
        assert logs_fast[k] == pytest.approx(logs_ref[k], rel=1e-5), k
    # weights to 1e-6 absolute: 0.2% of one Adam step (lr 5e-4), float rounding's scale
    for net, other in ((model.ae, ref.ae), (model.tpm, ref.tpm)):
        for (name, p), q in zip(net.state_dict().items(), other.state_dict().values()):
            assert torch.allclose(p, q, rtol=1e-5, atol=1e-6), (name, (p - q).abs().max())
    assert bonus_fast.abs().sum() > 0
    assert torch.allclose(bonus_fast, bonus_ref, rtol=1e-5, atol=1e-7)


def test_the_two_pass_std_is_torchs_std():
    g = torch.Generator().manual_seed(0)
    mc = torch.randn(30, 10, 64, 16, generator=g) * 0.01 + 0.5   # small spread, large mean
    want = mc.double().std(dim=0, correction=0).mean(dim=(0, 2))
    assert torch.allclose(B.uncertainty_bonus(mc).double(), want, rtol=1e-5, atol=0)


def test_the_bias_outside_the_kernel_is_the_fused_bias():
    torch.manual_seed(0)
    layer = fast.ConvTranspose2d(3, 2, 6, stride=2, padding=2)
    plain = nn.ConvTranspose2d(3, 2, 6, stride=2, padding=2)
    plain.load_state_dict(layer.state_dict())
    x = torch.randn(4, 3, 5, 5, requires_grad=True)
    y, y_ref = layer(x), plain(x)
    assert y.shape == y_ref.shape == (4, 2, 10, 10)
    assert torch.allclose(y, y_ref, atol=1e-6)
    y.square().sum().backward()
    grads = (x.grad.clone(), layer.weight.grad, layer.bias.grad)
    x.grad = None
    y_ref.square().sum().backward()
    for a, b in zip(grads, (x.grad, plain.weight.grad, plain.bias.grad)):
        assert torch.allclose(a, b, rtol=1e-5, atol=1e-6)


def test_the_sub_pixel_form_of_a_one_channel_deconv_is_the_deconv():
    torch.manual_seed(0)
    layer = fast.ConvTranspose2d(5, 1, 6, stride=2).double()
    plain = nn.ConvTranspose2d(5, 1, 6, stride=2).double()
    plain.load_state_dict(layer.state_dict())
    x = torch.randn(3, 5, 7, 7, dtype=torch.float64, requires_grad=True)
    y, y_ref = layer(x), plain(x)
    assert y.shape == y_ref.shape == (3, 1, 18, 18)           # (7 - 1) * 2 + 6
    assert torch.allclose(y, y_ref, rtol=1e-12, atol=1e-12)   # the same sum, regrouped
    y.square().sum().backward()
    gx, gw = x.grad.clone(), layer.weight.grad
    x.grad = None
    y_ref.square().sum().backward()
    assert torch.allclose(gx, x.grad, rtol=1e-12) and torch.allclose(gw, plain.weight.grad, rtol=1e-12)


def test_fused_adam_steps_a_channels_last_weight_from_a_contiguous_gradient():
    torch.manual_seed(0)
    w = torch.randn(8, 4, 3, 3).to(memory_format=torch.channels_last)
    fused, plain = nn.Parameter(w.clone()), nn.Parameter(w.clone())
    opts = fast.adam([fused], 1e-2), torch.optim.Adam([plain], lr=1e-2, foreach=False)
    g = torch.randn(8, 4, 3, 3)                 # contiguous: other strides than the weight's
    assert fused.stride() != g.stride()
    for _ in range(3):
        for p, opt in zip((fused, plain), opts):
            p.grad = g.clone()
            opt.step()
    assert torch.allclose(fused, plain, rtol=1e-6, atol=1e-7)
    assert (fused - w).abs().max() > 1e-3     # it did move
