"""The bonus registry, the field's baselines (ICM, RND, disagreement), mixed DDM bonuses and
prioritised DDM replay: behaviour on toys small enough to reason about by hand."""
import numpy as np
import pytest
import torch

from mbpaac import config as C
from mbpaac import registry as R
from mbpaac.bonus.disagreement import Disagreement, EnsembleLinear, disagreement
from mbpaac.bonus.icm import ICM, ICMNets
from mbpaac.bonus.rnd import RND, RunningMeanStd
from mbpaac.bonus.ddm.replay import FrameReplay

CPU = torch.device("cpu")


def _cfg(**kw):
    return C.resolve({"n_envs": 4, "device": "cpu", **kw})


# --- registries ------------------------------------------------------------------------------
def test_config_allowed_values_are_the_registries_names():
    assert C.SCHEMA["bonus"].choices() == ("none",) + R.BONUSES.names()
    assert C.SCHEMA["ae_arch"].choices() == R.AUTOENCODERS.names()
    assert C.SCHEMA["network"].choices() == R.NETWORKS.names()
    assert C.SCHEMA["optimizer"].choices() == R.OPTIMIZERS.names()
    assert {"icm", "rnd", "disagreement", "mix"} <= set(R.BONUSES)
    assert R.BONUSES.tagged("ddm") == ("al", "dl", "du", "bdu")


@pytest.mark.parametrize("registry", [R.NETWORKS, R.AUTOENCODERS, R.OPTIMIZERS, R.BONUSES])
def test_every_registered_entry_point_resolves(registry):
    for name in registry:
        assert callable(registry[name]), name


def test_registry_refuses_duplicates_and_names_the_allowed_values():
    reg = R.Registry("thing")
    reg.register("a", "math:sqrt")
    with pytest.raises(ValueError, match="registered twice"):
        reg.register("a", "math:floor")
    with pytest.raises(ValueError, match="not 'module:attr'"):
        reg.register("b", "math.sqrt")
    with pytest.raises(KeyError, match="allowed: a"):
        reg["nope"]
    with pytest.raises(C.ConfigError, match="allowed: none, al, dl, du, bdu, mix, icm"):
        C.resolve({"bonus": "curious"})


def test_an_installed_plugin_bonus_is_allowed_by_the_config(monkeypatch):
    from importlib import metadata

    ep = metadata.EntryPoint("mine", "math:sqrt", "mbpaac.bonus")
    monkeypatch.setattr(R.metadata, "entry_points",
                        lambda group: [ep] if group == "mbpaac.bonus" else [])
    bonuses = R.Registry("bonus")
    bonuses.register("builtin", "math:floor")
    monkeypatch.setattr(R, "BONUSES", bonuses)
    assert C.SCHEMA["bonus"].choices() == ("none", "builtin", "mine")
    assert C.resolve({"bonus": "mine"})["bonus"] == "mine"
    with pytest.raises(C.ConfigError, match="allowed: none, builtin, mine"):
        C.resolve({"bonus": "theirs"})
    assert bonuses["mine"](4.0) == 2.0      # the plugin's target, imported on first use


# --- ICM -------------------------------------------------------------------------------------
def _shift_toy(n, gen):
    """A deterministic toy: a bright 12x12 square on a black 84x84 4-frame stack; action a in
    0..3 moves it 12 px up / down / left / right. Returns obs, actions, obs_next (uint8)."""
    moves = torch.tensor([[-12, 0], [12, 0], [0, -12], [0, 12]])
    pos = torch.randint(12, 60, (n, 2), generator=gen)
    a = torch.randint(0, 4, (n,), generator=gen)
    nxt = pos + moves[a]

    def draw(p):
        x = torch.zeros(n, 4, 84, 84, dtype=torch.uint8)
        for i, (r, c) in enumerate(p.tolist()):
            x[i, :, r:r + 12, c:c + 12] = 255
        return x
    return draw(pos), a, draw(nxt)


@pytest.mark.slow
def test_icm_inverse_model_learns_a_deterministic_toys_actions():
    torch.manual_seed(0)
    icm = ICM(_cfg(bonus="icm"), 4, CPU, np.random.default_rng(0))
    gen = torch.Generator().manual_seed(0)
    for _ in range(120):
        obs, a, nxt = _shift_toy(64, gen)
        loss = icm.loss(obs, a, nxt, 0, None)
        icm.opt.zero_grad()
        loss.backward()
        icm.opt.step()
    obs, a, nxt = _shift_toy(256, gen)                     # held-out transitions
    with torch.no_grad():
        logits, _, _ = icm.nets(obs, a, nxt)
    accuracy = (logits.argmax(1) == a).float().mean().item()
    assert accuracy > 0.9, accuracy                        # chance: 0.25
    assert ICMNets(4).phi(torch.zeros(2, 4, 84, 84)).shape == (2, 288)  # the paper's size


def test_icm_forward_error_is_half_the_squared_distance():
    from mbpaac.bonus.icm import forward_error

    phi_hat = torch.tensor([[1.0, 2.0, 0.0]])
    phi_next = torch.tensor([[0.0, 0.0, 3.0]])
    assert forward_error(phi_hat, phi_next).item() == pytest.approx(0.5 * (1 + 4 + 9))


# --- RND -------------------------------------------------------------------------------------
def test_rnd_gives_an_unseen_frame_a_larger_bonus_than_a_trained_one():
    torch.manual_seed(0)
    rnd = RND(_cfg(bonus="rnd", rnd_update_fraction=1.0), 4, CPU, np.random.default_rng(0))
    gen = torch.Generator().manual_seed(1)
    seen, _, unseen = _shift_toy(16, gen)                  # two sets of frames
    rnd.nets.obs_rms.update(torch.cat([seen, unseen])[:, -1:].float())
    before = rnd.nets.error(seen[:, -1]).mean().item()
    for _ in range(60):
        loss = rnd.loss(seen, None, seen, 0, None)         # the bonus of reaching `seen`
        rnd.opt.zero_grad()
        loss.backward()
        rnd.opt.step()
    with torch.no_grad():
        e_seen = rnd.nets.error(seen[:, -1]).mean().item()
        e_unseen = rnd.nets.error(unseen[:, -1]).mean().item()
    assert e_seen < 0.5 * before and e_unseen > 2 * e_seen, (before, e_seen, e_unseen)
    target = [p.clone() for p in rnd.nets.target.parameters()]
    assert all(torch.equal(a, b) for a, b in zip(target, rnd.nets.target.parameters()))


def test_running_mean_std_matches_the_pooled_moments():
    x = torch.tensor([[1.0], [2.0], [3.0], [4.0], [10.0]])
    rms = RunningMeanStd((1,))
    rms.update(x[:2])
    rms.update(x[2:])
    assert rms.mean.item() == pytest.approx(4.0, abs=1e-3)
    assert rms.var.item() == pytest.approx(x.var(correction=0).item(), rel=1e-3)  # 10.0


# --- disagreement ----------------------------------------------------------------------------
def test_ensemble_linear_equals_k_separate_linear_layers():
    torch.manual_seed(0)
    layer = EnsembleLinear(3, 5, 2)
    x = torch.randn(3, 7, 5)
    out = layer(x)
    for k in range(3):  # the plain reference: member k alone
        ref = x[k] @ layer.weight[k] + layer.bias[k]
        torch.testing.assert_close(out[k], ref)


def test_disagreement_is_zero_when_the_models_are_copies_and_positive_otherwise():
    torch.manual_seed(0)
    model = Disagreement(_cfg(bonus="disagreement"), 4, CPU, np.random.default_rng(0))
    obs, a, nxt = _shift_toy(8, torch.Generator().manual_seed(0))
    assert (model.score(obs, a, nxt) > 0).all()
    with torch.no_grad():
        for m in model.nets.models:
            if isinstance(m, EnsembleLinear):
                m.weight[:] = m.weight[0]
                m.bias[:] = m.bias[0]
    assert torch.allclose(model.score(obs, a, nxt), torch.zeros(8))
    preds = torch.tensor([[[0.0, 2.0]], [[2.0, 2.0]]])      # k=2, B=1, d=2
    assert disagreement(preds).item() == pytest.approx((1.0 + 0.0) / 2)


def test_a_baselines_checkpoint_restores_its_bonus_exactly():
    for cls, name in ((ICM, "icm"), (RND, "rnd"), (Disagreement, "disagreement")):
        torch.manual_seed(0)
        a = cls(_cfg(bonus=name), 4, CPU, np.random.default_rng(0))
        obs, act, nxt = _shift_toy(8, torch.Generator().manual_seed(0))
        loss = a.loss(obs, act, nxt, 0, None)
        a.opt.zero_grad()
        loss.backward()
        a.opt.step()
        torch.manual_seed(1)
        b = cls(_cfg(bonus=name), 4, CPU, np.random.default_rng(1))
        b.load_state_dict(a.state_dict())
        with torch.no_grad():
            torch.testing.assert_close(a.score(obs, act, nxt), b.score(obs, act, nxt))


# --- mixed DDM bonuses (7.3.3) -----------------------------------------------------------------
def test_a_mix_is_the_weighted_sum_of_its_parts_each_normalised_alone():
    from mbpaac.bonus.ddm.model import DDMBonus
    from mbpaac.run.train import Rollout

    common = dict(n_envs=4, device="cpu", beta_start=1.0, beta_end=1.0, bonus_clip=1e9,
                  mc_passes=4)

    def bonus_of(**kw):
        torch.manual_seed(0)
        m = DDMBonus(C.resolve({**common, **kw}), 4, CPU, np.random.default_rng(0))
        m.norm = {"max_ae": 2.0, "mean_ae": 1.0, "max_tpm": 0.5}
        roll = Rollout(5, 4, CPU)
        roll.obs.random_(0, 255, generator=torch.Generator().manual_seed(3))
        roll.actions.random_(0, 4, generator=torch.Generator().manual_seed(4))
        m.begin(roll.obs[0])
        torch.manual_seed(7)                              # the same dropout masks each time
        return m.intrinsic_reward(roll, 0, None)

    dl, du = bonus_of(bonus="dl"), bonus_of(bonus="du")
    mix = bonus_of(bonus="mix", bonus_mix="dl=1.0,du=0.5")
    torch.testing.assert_close(mix, dl + 0.5 * du)
    assert dl.abs().sum() > 0 and du.abs().sum() > 0


@pytest.mark.parametrize("updates,match", [
    ({"bonus": "mix"}, "needs at least one part"),
    ({"bonus": "mix", "bonus_mix": "dl=1,icm=1"}, "unknown part 'icm'; allowed: al, dl, du, bdu"),
    ({"bonus": "mix", "bonus_mix": "dl=0"}, "weight > 0"),
    ({"bonus": "mix", "bonus_mix": "dl"}, "not part=weight"),
    ({"bonus": "mix", "bonus_mix": "du=1,bdu=1", "heads": 3}, "at most one of them"),
    ({"bonus": "mix", "bonus_mix": "dl=1,dl=2"}, "listed twice"),
    ({"bonus": "dl", "bonus_mix": "dl=1"}, "set bonus='mix'"),
    ({"bonus": "mix", "bonus_mix": "dl=1,bdu=1"}, "heads >= 2"),
])
def test_bad_mixes_name_the_key(updates, match):
    with pytest.raises(C.ConfigError, match=match) as e:
        C.resolve(updates)
    assert e.value.key in ("bonus_mix", "heads")


def test_new_keys_at_their_defaults_leave_every_run_key_unchanged():
    cfg = C.resolve({"bonus": "du"})
    stripped = {k: v for k, v in cfg.items() if k not in (
        "bonus_mix", "ddm_replay", "replay_alpha", "icm_lr", "icm_forward_weight", "rnd_lr",
        "rnd_update_fraction", "rnd_gamma", "ensemble_size", "disagreement_lr")}
    assert C.run_key(cfg) == C.run_key(stripped)
    assert C.run_key(C.resolve({"bonus": "du", "ddm_replay": "prioritised"})) != C.run_key(cfg)


# --- prioritised DDM replay (Schaul et al. 2015; thesis 7.3.1) ----------------------------------
def _replay_with_three_valid_samples():
    rb = FrameReplay(5, 1)                   # 5 rows of 1 env
    for t in range(5):
        row = rb.add(torch.full((1, 84, 84), t, dtype=torch.uint8), torch.tensor([t == 0]))
        rb.set_action(row, torch.tensor([t]))
    return rb                                 # centres t = 1, 2, 3 are valid


def test_prioritised_sampling_follows_priority_to_the_alpha():
    rb = _replay_with_three_valid_samples()
    idx = rb.valid_index()
    assert idx.tolist() == [1, 2, 3]
    rb.priority.view(-1)[idx] = torch.tensor([1.0, 2.0, 4.0])
    gen = torch.Generator().manual_seed(0)
    _, x, _, _, pick, w = rb.sample(20_000, gen, idx, alpha=1.0, is_exponent=1.0)
    freq = torch.bincount(pick, minlength=4)[1:].float() / len(pick)
    torch.testing.assert_close(freq, torch.tensor([1, 2, 4]) / 7, atol=0.012, rtol=0)
    # importance weights (3 P(i))^-1 / max: P_min / P(i) = 1, 1/2, 1/4
    by_item = {int(p): float(v) for p, v in zip(pick[:200], w[:200])}
    assert by_item == pytest.approx({1: 1.0, 2: 0.5, 3: 0.25})
    assert torch.equal(x[:, 0, 0, 0].long(), pick)   # the frame drawn is the frame indexed
    _, _, _, _, pick_u, w_u = rb.sample(20_000, gen, idx)            # alpha 0: uniform
    assert torch.equal(w_u, torch.ones(20_000))
    assert (torch.bincount(pick_u, minlength=4)[1:].float() / 20_000 - 1 / 3).abs().max() < 0.015


def test_priorities_take_the_last_loss_and_new_frames_the_maximum():
    rb = _replay_with_three_valid_samples()
    rb.update_priority(torch.tensor([1, 3]), torch.tensor([0.5, 3.0]))
    assert rb.priority.view(-1)[[1, 3]].tolist() == pytest.approx([0.5, 3.0], abs=1e-5)
    row = rb.add(torch.zeros(1, 84, 84, dtype=torch.uint8), torch.tensor([False]))
    assert rb.priority[row].item() == pytest.approx(3.0, abs=1e-5)


def _ddm_and_rollout(**updates):
    """A CPU DDM on 4 envs and one random rollout it has begun with."""
    from mbpaac.bonus.ddm.model import DDMBonus
    from mbpaac.run.train import Rollout

    cfg = C.resolve({"n_envs": 4, "device": "cpu", **updates})
    m = DDMBonus(cfg, 4, CPU, np.random.default_rng(0))
    roll = Rollout(5, 4, CPU)
    roll.obs.random_(0, 255, generator=torch.Generator().manual_seed(0))
    m.begin(roll.obs[0])
    return m, roll, cfg


def test_a_prioritised_ddm_round_updates_the_sampled_priorities():
    m, roll, _ = _ddm_and_rollout(bonus="dl", ddm_replay="prioritised", ddm_batches=3,
                                  ddm_batch_size=8, replay_capacity=64)
    for _ in range(3):
        m.observe(roll, 0, lambda *a: None)
    before = m.replay.priority.clone()
    m.train_round(0, lambda *a: None)
    changed = m.replay.priority != before
    assert changed.any() and (m.replay.priority[changed] != 1.0).all()


def _count_steps(opt) -> list:
    """A list that grows by one at each step of `opt` (a spy on the optimiser)."""
    calls, real = [], opt.step
    opt.step = lambda *a, **k: calls.append(1) or real(*a, **k)
    return calls


def test_a_stop_request_cuts_a_ddm_round_between_minibatches_and_the_resume_finishes_it():
    """SIGTERM mid-round (a round is ~70 s on an AVX2 CPU): the run stops after the current
    minibatch, and the resumed run trains only the round's remaining minibatches."""
    from mbpaac.bonus.ddm.model import DDMBonus

    m, roll, cfg = _ddm_and_rollout(bonus="du", ddm_batches=10, ddm_batch_size=4,
                                    replay_capacity=64, mc_passes=2)
    for _ in range(3):
        m.replay.add(roll.obs[0, :, -1], torch.zeros(4, dtype=torch.bool))
        m.replay.set_action(m.replay.head - 1, roll.actions[0])
    calls = _count_steps(m.opt_ae)
    m.stop_requested = lambda: len(calls) >= 3                # a signal after 3 minibatches
    logged = []
    assert m.train_round(0, lambda k, v, s: logged.append(k)) is False
    assert len(calls) == 3 and logged == []                   # no round logged, norm untouched
    assert m.norm == {"max_ae": 1.0, "mean_ae": 1.0, "max_tpm": 1.0}

    resumed = DDMBonus(cfg, 4, CPU, np.random.default_rng(1))
    resumed.load_state_dict(m.state_dict())
    more = _count_steps(resumed.opt_ae)
    assert resumed.train_round(0, lambda k, v, s: logged.append(k)) is True
    assert len(more) == 7                                     # 3 + 7 = ddm_batches
    assert "ddm/ae_loss" in logged and resumed.round is None
    assert resumed.norm["max_ae"] != 1.0                      # normalisers from all 10 batches


def test_a_bonus_missing_a_method_the_loop_calls_cannot_be_built():
    """Bonus's abstract methods are the loop's calls: a class without one fails at once,
    naming it, instead of at the first rollout that calls it."""
    import torch

    from mbpaac.bonus.base import Bonus

    class Half(Bonus):
        def intrinsic_reward(self, roll, step, log):
            return torch.zeros(1)

    cfg = C.resolve({"device": "cpu"})
    with pytest.raises(TypeError, match="observe"):
        Half(cfg, 4, torch.device("cpu"), np.random.default_rng(0))
