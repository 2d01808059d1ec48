import math

import pytest
import torch

from mbpaac.registry import NETWORKS
from mbpaac import config as C
from mbpaac.agent.optim import TFRMSprop
from mbpaac.agent.paac import PAAC, linear_lr, n_step_returns, paac_loss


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
    # value, default c_V = 0.25 (the code's 0.5 * l2_loss = 0.25 * sum): .25 * (1 + 1) / 2
    assert parts["value_loss"].item() == pytest.approx(0.25)
    assert loss.item() == pytest.approx(0.25 - 0.01 * ln2, rel=1e-5)
    _, a2c = paac_loss(logits, values, actions, returns, n_envs=2, value_coef=0.5)
    assert a2c["value_loss"].item() == pytest.approx(0.5)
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


@pytest.mark.parametrize("horizon, expected", [(0, 0.0224 * 0.5), (2000, 0.0224 * 0.75),
                                               (80_000_000, 0.0224 * (1 - 500 / 80e6))])
def test_lr_anneals_over_lr_annealing_steps_or_the_run(horizon, expected):
    # a 1000-step run at step 500: over its own length lr is halved; over 2000 steps (or the
    # code's 80M) it has fallen by a quarter (or by 500 / 80M)
    cfg = C.resolve(dict(total_steps=1000, log_every=100, lr_annealing_steps=horizon,
                         device="cpu"))
    net = NETWORKS["nips"](3)
    learner = PAAC(net, cfg)
    obs = torch.zeros(1, 2, 4, 84, 84, dtype=torch.uint8)
    out = learner.update(obs, torch.zeros(1, 2, dtype=torch.long), torch.zeros(1, 2), 500)
    assert out["lr"] == pytest.approx(expected)
    assert learner.optimizer.param_groups[0]["lr"] == pytest.approx(expected)


def test_lr_annealing_steps_keeps_old_run_keys_at_its_neutral_value():
    base = C.resolve(dict(total_steps=1000, log_every=100))
    assert C.run_key(base) == C.run_key({**base, "lr_annealing_steps": 0})
    assert C.run_key(base) != C.run_key({**base, "lr_annealing_steps": 80_000_000})


@pytest.mark.parametrize("name,params", [("nips", None), ("nature", None)])
def test_networks_shapes_and_init(name, params):
    net = NETWORKS[name](6)
    obs = torch.randint(0, 256, (3, 4, 84, 84), dtype=torch.uint8)
    logits, value = net(obs)
    assert logits.shape == (3, 6) and value.shape == (3,)
    first = net.torso[0]
    bound = 1 / math.sqrt(first.weight[0].numel())
    assert first.weight.abs().max() <= bound and first.bias.abs().max() <= bound


def _three_steps(opt_cls, **kw):
    p = torch.nn.Parameter(torch.tensor([1.0]))
    opt = opt_cls([p], **kw)
    out = []
    for g in (1.0, 2.0, -1.0):  # fixed gradients, so every step can be worked by hand
        p.grad = torch.tensor([g])
        opt.step()
        out.append(p.item())
    return out


def test_tf_rmsprop_three_steps_by_hand():
    # lr .1, alpha .9, eps .1; ms_0 = 1; theta <- theta - lr g / sqrt(ms + eps)
    # ms_1 = .9*1 + .1*1 = 1.0;   theta_1 = 1 - .1*1/sqrt(1.1)
    # ms_2 = .9*1.0 + .1*4 = 1.3; theta_2 = theta_1 - .1*2/sqrt(1.4)
    # ms_3 = .9*1.3 + .1*1 = 1.27; theta_3 = theta_2 + .1*1/sqrt(1.37)
    t1 = 1 - 0.1 / math.sqrt(1.1)
    t2 = t1 - 0.2 / math.sqrt(1.4)
    t3 = t2 + 0.1 / math.sqrt(1.37)
    got = _three_steps(TFRMSprop, lr=0.1, alpha=0.9, eps=0.1)
    assert got == pytest.approx([t1, t2, t3], rel=1e-6)
    # torch's RMSprop (ms_0 = 0, eps outside the sqrt): first step .1/(sqrt(.1)+.1) = 2.5x larger
    torch_steps = _three_steps(torch.optim.RMSprop, lr=0.1, alpha=0.9, eps=0.1)
    assert 1 - torch_steps[0] == pytest.approx(0.1 / (math.sqrt(0.1) + 0.1), rel=1e-6)
    assert (1 - torch_steps[0]) > 2 * (1 - t1)


def test_tf_rmsprop_state_survives_a_checkpoint():
    a = torch.nn.Parameter(torch.tensor([1.0, -2.0]))
    opt = TFRMSprop([a], lr=0.01)
    a.grad = torch.tensor([0.3, 0.1])
    opt.step()
    b = torch.nn.Parameter(a.detach().clone())
    opt2 = TFRMSprop([b], lr=0.01)
    opt2.load_state_dict(opt.state_dict())
    for p, o in ((a, opt), (b, opt2)):
        p.grad = torch.tensor([-0.2, 0.5])
        o.step()
    assert torch.allclose(a, b)


def test_the_thesis_recipe_is_the_default_optimiser():
    cfg = C.resolve({})
    assert cfg["optimizer"] == "rmsprop_tf" and cfg["value_coef"] == 0.25
    learner = PAAC(NETWORKS["nips"](4), cfg)
    assert isinstance(learner.optimizer, TFRMSprop)
    torch_learner = PAAC(NETWORKS["nips"](4), C.resolve({"optimizer": "rmsprop_torch"}))
    assert isinstance(torch_learner.optimizer, torch.optim.RMSprop)
