import math

import pytest
import torch

from mbpaac.networks import NETWORKS
from mbpaac.paac import linear_lr, n_step_returns, paac_loss


def test_n_step_returns_across_episode_end():
    # gamma 0.5; env 0 ends its episode at t=1, env 1 never does (worked by hand)
    rewards = torch.tensor([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    dones = torch.tensor([[0, 0], [1, 0], [0, 0]], dtype=torch.bool)
    bootstrap = torch.tensor([2.0, 4.0])
    R = n_step_returns(rewards, dones, bootstrap, gamma=0.5)
    # env0: R2 = 1 + .5*2 = 2; R1 = 0 (done cuts R2); R0 = 1 + .5*0 = 1
    # env1: R2 = 1 + .5*4 = 3; R1 = 1 + .5*3 = 2.5; R0 = 0 + .5*2.5 = 1.25
    assert torch.allclose(R, torch.tensor([[1.0, 1.25], [0.0, 2.5], [2.0, 3.0]]))


def test_done_at_last_step_drops_bootstrap():
    R = n_step_returns(torch.tensor([[1.0]]), torch.tensor([[True]]), torch.tensor([100.0]), 0.99)
    assert R.item() == 1.0


def test_paac_loss_by_hand():
    logits = torch.zeros(2, 2)  # pi = (.5, .5): log pi = -ln 2, H = ln 2
    values = torch.tensor([1.0, 0.0])
    returns = torch.tensor([2.0, -1.0])  # advantages +1, -1
    actions = torch.tensor([0, 1])
    loss, parts = paac_loss(logits, values, actions, returns, n_envs=2, entropy_coef=0.01)
    ln2 = math.log(2)
    # policy: -((-ln2*1 + .01 ln2) + (-ln2*-1 + .01 ln2)) / 2 = -.01 ln2
    assert parts["policy_loss"].item() == pytest.approx(-0.01 * ln2, rel=1e-5)
    # value: .5 * (1 + 1) / 2
    assert parts["value_loss"].item() == pytest.approx(0.5)
    assert loss.item() == pytest.approx(0.5 - 0.01 * ln2, rel=1e-5)
    assert parts["entropy"].item() == pytest.approx(ln2, rel=1e-5)


def test_paac_loss_gradient_does_not_flow_through_advantage_into_policy():
    values = torch.tensor([1.0], requires_grad=True)
    logits = torch.zeros(1, 3, requires_grad=True)
    loss, _ = paac_loss(logits, values, torch.tensor([0]), torch.tensor([3.0]), n_envs=1,
                        entropy_coef=0.0, value_coef=0.5)
    loss.backward()
    # d/dV of .5 (R-V)^2 = -(R - V) = -2; the policy term must add nothing to it
    assert values.grad.item() == pytest.approx(-2.0)


def test_linear_lr_schedule():
    assert linear_lr(0, 0.0224, 1000) == pytest.approx(0.0224)
    assert linear_lr(500, 0.0224, 1000) == pytest.approx(0.0112)
    assert linear_lr(1000, 0.0224, 1000) == 0.0
    assert linear_lr(2000, 0.0224, 1000) == 0.0


@pytest.mark.parametrize("name,params", [("nips", None), ("nature", None)])
def test_networks_shapes_and_init(name, params):
    net = NETWORKS[name](6)
    obs = torch.randint(0, 256, (3, 4, 84, 84), dtype=torch.uint8)
    logits, value = net(obs)
    assert logits.shape == (3, 6) and value.shape == (3,)
    first = net.torso[0]
    bound = 1 / math.sqrt(first.weight[0].numel())
    assert first.weight.abs().max() <= bound and first.bias.abs().max() <= bound
