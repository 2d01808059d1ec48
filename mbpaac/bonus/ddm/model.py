"""The DDM trained beside PAAC, and the per-rollout intrinsic reward (thesis 4.1-4.2, Alg. 1).

`DDMBonus` is what the training loop sees (the interface of bonus.base, `Bonus`):
    begin(obs0)                         once, with the first observations
    intrinsic_reward(roll, step, log)   (T, N) i_t for the rollout just collected
    observe(roll, step, log)            store the rollout in replay; train the DDM on schedule
The bonus itself (AL, DL, DU, BDU or a weighted mix) is a function of `DDM_SCORES`.
Each frame is encoded once: a rollout encodes obs[1..T] (obs[0] was the last rollout's obs[T])
and its latents z_{T-1}, z_T are carried over as z_{-1}, z_0 of the next rollout.
"""
from __future__ import annotations

import contextlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.nn import functional as F

from mbpaac.bonus.base import Bonus
from mbpaac.bonus.base import check_finite as _finite
from mbpaac.config import mix_parts
from mbpaac.bonus.ddm import bonuses as B
from mbpaac.bonus.ddm import fast
from mbpaac.registry import AUTOENCODERS
from mbpaac.bonus.ddm.autoencoders import keras_init_
from mbpaac.bonus.ddm.replay import FrameReplay
from mbpaac.bonus.ddm.tpm import TPM


def bf16_supported(device: torch.device) -> bool:
    """Native bf16 on the run's own device: on CUDA, not the emulated bf16 of a V100 or T4
    (torch's default `including_emulation=True` says yes there) and not the current device's."""
    if device.type == "cuda":
        with torch.cuda.device(device):
            return torch.cuda.is_bf16_supported(including_emulation=False)
    return bool(getattr(torch.cpu, "_is_avx512_bf16_supported", lambda: False)()
                or getattr(torch.cpu, "_is_amx_tile_supported", lambda: False)())


def resolve_precision(name: str, device: torch.device) -> torch.dtype:
    if name == "fp32":
        return torch.float32
    if name == "bf16" or (name == "auto" and bf16_supported(device)):
        return torch.bfloat16
    return torch.float32


@dataclass
class Transitions:
    """What a DDM bonus reads for the T*N transitions of a rollout (flat, B = T*N)."""
    z_prev: torch.Tensor          # (B, |z|) z_{t-1}
    z: torch.Tensor               # (B, |z|) z_t
    z_next: torch.Tensor          # (B, |z|) z_{t+1}
    actions: torch.Tensor         # (B,)
    ae_loss: torch.Tensor | None  # (B,) L_AE(x_t, x_{t+1}) when a part needs it


def score_al(m: "DDMBonus", b: Transitions) -> torch.Tensor:
    return B.al_bonus(b.ae_loss, m.norm["max_ae"])


def score_dl(m: "DDMBonus", b: Transitions) -> torch.Tensor:
    m.tpm.eval()
    dz = m.tpm.predict_one(b.z_prev, b.z, b.actions, 0).float()
    m.tpm.train()
    return B.dl_bonus((dz - (b.z_next - b.z)).pow(2).mean(1), m.norm["max_tpm"])


def score_uncertainty(m: "DDMBonus", b: Transitions) -> torch.Tensor:
    # T MC passes x h heads in one forward (h = 1: DU, h > 1: BDU)
    mc = m.tpm.mc_predict(b.z_prev, b.z, b.actions, m.cfg["mc_passes"])
    return B.uncertainty_bonus(mc, m.cfg["du_scale"])


# The DDM's bonuses: name -> (model, transitions) -> (B,) bonus. `bonus = "mix"` sums several
# with the weights of `bonus_mix` (7.3.3), each part normalised as it is alone.
DDM_SCORES = {"al": score_al, "dl": score_dl, "du": score_uncertainty, "bdu": score_uncertainty}


class DDMBonus(Bonus):
    def __init__(self, cfg: dict, n_actions: int, device: torch.device,
                 rng: np.random.Generator, run_dir: Path | None = None):
        super().__init__(cfg, n_actions, device, rng, run_dir)
        self.name = cfg["bonus"].upper()
        self.parts = mix_parts(cfg)
        self.ae = AUTOENCODERS[cfg["ae_arch"]](cfg["latent_dim"])
        if cfg["ddm_init"] == "keras":
            keras_init_(self.ae)
        if hasattr(self.ae, "norm_with_kl"):  # VCD: normalise by BCE + KL (the code) or BCE
            self.ae.norm_with_kl = cfg["vcd_norm"] == "bce_kl"
        self.ae = fast.to_device(self.ae, device)
        self.tpm = TPM(cfg["latent_dim"], n_actions, cfg["tpm_width"], cfg["tpm_dropout"],
                       cfg["heads"], cfg["tpm_head_tanh"]).to(device)
        self.opt_ae = fast.adam(self.ae.parameters(), cfg["ddm_lr"])
        self.opt_tpm = fast.adam(self.tpm.parameters(), cfg["ddm_lr"])
        self.replay = FrameReplay(cfg["replay_capacity"], cfg["n_envs"], device)
        self.dtype = resolve_precision(cfg["ddm_precision"], device)
        # self.gen (the base's): replay sampling and head choice, on the replay's device
        # loss normalisers: max / mean of the last round's minibatch losses, 1.0 before it
        self.norm = {"max_ae": 1.0, "mean_ae": 1.0, "max_tpm": 1.0}
        self.next_train = cfg["ddm_warmup"]
        self.next_sample = 0
        self.cache: dict[str, torch.Tensor] = {}
        # prev_done (the base's) is all True at begin() and never restored from a checkpoint
        self.need_ae_loss = "al" in self.parts or cfg["stochastic_adjust"]
        # a round interrupted by a stop request (SIGTERM, Ctrl-C; `stop_requested`, see
        # attach) between minibatches: its losses and heads so far, checkpointed, so the
        # resumed run finishes the same round
        self.round: dict | None = None

    # --- helpers --------------------------------------------------------------------------
    def autocast(self):
        if self.dtype == torch.float32:
            return contextlib.nullcontext()
        return torch.autocast(self.device.type, dtype=self.dtype)

    @staticmethod
    def _frames(x: torch.Tensor) -> torch.Tensor:
        """uint8 (..., 84, 84) -> float (B, 1, 84, 84) in [0, 1]."""
        return x.reshape(-1, 1, 84, 84).float().div_(255.0)

    def _encode(self, frames: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """frames (B, 84, 84) uint8 -> z (B, |z|) fp32 and, if a bonus needs L_AE, the
        reconstruction x_hat (B, 1, 84, 84): scored by `_ae_loss` once x_{t+1} is known."""
        x = self._frames(frames)
        with torch.no_grad(), self.autocast():
            if self.need_ae_loss:
                z, x_hat = self.ae.encode_for_bonus(x)
            else:
                z, x_hat = self.ae.encode(x), None
        return z.float(), x_hat

    def _ae_loss(self, x_hat: torch.Tensor, frames: torch.Tensor,
                 frames_next: torch.Tensor) -> torch.Tensor:
        """L_AE(x_t) (B,) fp32 with the attention weights against x_{t+1} (eq. 4.1)."""
        cfg = self.cfg
        x_next = self._frames(frames_next) if cfg["attention_loss"] else None
        with torch.no_grad():
            return self.ae.bonus_loss(x_hat, self._frames(frames), x_next, cfg["attention_mu"],
                                      cfg["attention_signed"]).float()

    @torch.no_grad()
    def score(self, batch: Transitions) -> dict[str, torch.Tensor]:
        """Each bonus part's (B,) raw score. No autocast: the TPM runs in fp32, as the AE's
        latent projection does (`autoencoders.fp32`), because DL's target z_{t+1} - z_t is a
        small difference of latents that bf16 rounding swamps (docs/performance.md, "bf16 vs fp32 bonuses")."""
        return {name: DDM_SCORES[name](self, batch).float() for name in self.parts}

    def _remember(self, frame_prev: torch.Tensor, frame: torch.Tensor) -> None:
        """Cache z_{-1}, z_0 (and x_0's reconstruction) of the next rollout, encoded by the
        current AE: called at the start and after every DDM round (no stale encoder)."""
        z, x_hat = self._encode(torch.stack([frame_prev, frame]).flatten(0, 1))
        z_prev, z0 = z.chunk(2)
        self.cache = {"z_prev": z_prev, "z": z0}
        if x_hat is not None:
            self.cache["x_hat"] = x_hat.chunk(2)[1]

    # --- the loop's interface -------------------------------------------------------------
    def begin(self, obs0: torch.Tensor) -> None:
        """Start (or restart after a resume, whose envs were reset): every env begins an
        episode, so no replay row or bonus straddles the restart."""
        super().begin(obs0)
        self._remember(obs0[:, -1], obs0[:, -1])

    def intrinsic_reward(self, roll, step: int, log) -> torch.Tensor:
        """(T, N) i_t = clip(beta * bonus_t) for the rollout, one batched pass for all T*N."""
        if self.round is not None:  # a round a stop request cut: finish it at its own step
            self._finish_round(roll.obs[0, :, -1], log)
        cfg, T, N = self.cfg, roll.actions.shape[0], roll.actions.shape[1]
        frames = roll.obs[:, :, -1]                               # (T+1, N, 84, 84): x_0..x_T
        z_new, xh_new = self._encode(frames[1:].reshape(T * N, 84, 84))
        z = torch.cat([self.cache["z_prev"][None], self.cache["z"][None],
                       z_new.view(T, N, -1)])                     # z[t+1] = z_t, t = -1..T
        z_prev, z_t, z_next = z[:T], z[1:T + 1], z[2:]            # (T, N, |z|)
        first = self.first_flags(roll)
        ae_loss = None
        if self.need_ae_loss:  # L_AE(x_t, x_{t+1}) for t = 0..T-1 (eq. 4.1)
            x_hat = torch.cat([self.cache["x_hat"], xh_new[:(T - 1) * N]])
            ae_loss = self._ae_loss(x_hat, frames[:T].reshape(T * N, 84, 84),
                                    frames[1:].reshape(T * N, 84, 84))
        flat = lambda t: t.reshape(T * N, *t.shape[2:])  # noqa: E731
        batch = Transitions(flat(z_prev), flat(z_t), flat(z_next), flat(roll.actions), ae_loss)
        # DL/DU/BDU need x_{t-1}, x_t, x_{t+1} of one episode; AL needs x_t, x_{t+1}
        valid_al, valid = ~roll.dones, ~first & ~roll.dones
        adjust = (B.stochastic_adjustment(ae_loss, self.norm["mean_ae"]).view(T, N)
                  if cfg["stochastic_adjust"] else 1.0)  # 4.2.1, for DL/DU/BDU
        bonus = torch.zeros(T, N, device=self.device)
        for name, part in self.score(batch).items():   # one part unless bonus = "mix"
            part = part.view(T, N)
            part = part * valid_al if name == "al" else part * adjust * valid
            bonus = bonus + self.parts[name] * part
        intrinsic = self.finish(bonus, torch.ones_like(valid), step)
        self.cache = {"z_prev": z[T], "z": z[T + 1]}
        if self.need_ae_loss:
            self.cache["x_hat"] = xh_new[(T - 1) * N:]
        return intrinsic

    def _finish_round(self, frame: torch.Tensor, log) -> None:
        """The rest of an interrupted round, logged at the step it began, and the cache
        re-encoded by the new AE (frame: every env's first frame after the resume)."""
        step = self.round["step"]
        if self.train_round(step, log):
            self.next_train = max(self.next_train + self.cfg["ddm_every"], step)
        self._remember(frame, frame)

    def observe(self, roll, step: int, log) -> None:
        """Store the rollout's frames (each once), train on schedule, log and sample."""
        T = roll.actions.shape[0]
        first = self.first_flags(roll)
        for t in range(T):  # T = t_max rows of N frames: a copy per step, not per env
            row = self.replay.add(roll.obs[t, :, -1], first[t])
            self.replay.set_action(row, roll.actions[t])
        if step >= self.next_train:
            if self.train_round(step, log):
                self.next_train = max(self.next_train + self.cfg["ddm_every"], step)
            self._remember(roll.obs[T - 1, :, -1], roll.obs[T, :, -1])  # re-encode: new AE
        self.end_observe(roll, step, log, prefix="ddm")
        if self.run_dir is not None and step >= self.next_sample:
            self.save_sample(roll, step)
            self.next_sample += self.cfg["sample_every"]

    # --- DDM training (Algorithm 1, lines 20-25) ------------------------------------------
    def train_round(self, step: int, log) -> bool:
        """One round of ddm_batches minibatches; False if a stop request cut it short (the
        rest of the round then runs first thing after the resume)."""
        cfg = self.cfg
        r = self.round or {"ae": [], "bonus": [], "tpm": [], "heads": []}
        idx = self.replay.valid_index()
        # each minibatch trains one random bootstrap head (drawn for the round at once)
        heads = torch.randint(self.tpm.heads.heads, (cfg["ddm_batches"] - len(r["heads"]),),
                              generator=self.gen, device=self.device).tolist()
        ae_losses, bonus_losses, tpm_losses = r["ae"], r["bonus"], r["tpm"]
        prioritised = cfg["ddm_replay"] == "prioritised"
        alpha = cfg["replay_alpha"] if prioritised else 0.0
        # importance-weight exponent annealed 0.4 -> 1 over the run (Schaul et al. 2015, 3.4)
        b = 0.4 + 0.6 * min(1.0, step / cfg["total_steps"])
        for head in heads:
            if self.stop_requested():  # stop between minibatches, not after the whole round
                self.round = {"ae": ae_losses, "bonus": bonus_losses, "tpm": tpm_losses,
                              "heads": r["heads"], "step": step}
                return False
            r["heads"].append(head)
            xp, x, a, xn, pick, w = self.replay.sample(cfg["ddm_batch_size"], self.gen, idx,
                                                       alpha, b)
            xp, x, xn = self._frames(xp), self._frames(x), self._frames(xn)
            with self.autocast():  # AE first: L_MSE*(x_t, x_{t+1}) (eq. 4.1) ...
                loss, bonus_loss, _ = self.ae.per_sample_loss(
                    x, xn if cfg["attention_loss"] else None, cfg["attention_mu"],
                    cfg["attention_signed"])
                ae_loss = (loss.float() * w).mean() if prioritised else loss.float().mean()
            self.opt_ae.zero_grad(set_to_none=True)
            ae_loss.backward()
            self.opt_ae.step()
            with torch.no_grad(), self.autocast():  # ... then the TPM on re-encoded latents
                zs = self.ae.encode(torch.cat([xp, x, xn])).float().chunk(3)
            # the TPM in fp32 (a small MLP; its target is a small difference of latents)
            dz = self.tpm.predict_one(zs[0], zs[1], a, head)
            if prioritised:  # priority = this sample's TPM loss, the DL bonus's quantity
                per_sample = (dz - (zs[2] - zs[1])).pow(2).mean(1)
                tpm_loss = (per_sample * w).mean()
                self.replay.update_priority(pick, per_sample)
            else:
                tpm_loss = F.mse_loss(dz, zs[2] - zs[1])
            self.opt_tpm.zero_grad(set_to_none=True)
            tpm_loss.backward()
            self.opt_tpm.step()
            ae_losses.append(ae_loss.detach())
            # normalisers: per minibatch mean of L_AE, or per sample (VCD: BCE + KL)
            bonus_losses.append(bonus_loss.detach().float() if self.ae.per_sample_norm
                                else bonus_loss.float().mean()[None])
            tpm_losses.append(tpm_loss.detach())
        self.round, heads = None, r["heads"]
        # one read-back per round; a non-finite loss fails the run naming the quantity
        _finite("AE loss", torch.stack(ae_losses), step)
        _finite("TPM loss", torch.stack(tpm_losses), step)
        ae_l = torch.stack(ae_losses).cpu().numpy()
        bonus_l = torch.cat(bonus_losses).cpu().numpy()
        tpm_l = torch.stack(tpm_losses).cpu().numpy()
        self.norm = {"max_ae": float(bonus_l.max()), "mean_ae": float(bonus_l.mean()),
                     "max_tpm": float(tpm_l.max())}
        log("ddm/ae_loss", float(ae_l.mean()), step)
        log("ddm/tpm_loss", float(tpm_l.mean()), step)
        if self.tpm.heads.heads > 1:
            heads = np.array(heads)
            for k in np.unique(heads):
                log(f"ddm/tpm_loss_head{k}", float(tpm_l[heads == k].mean()), step)
        return True

    # --- samples for the report's Figs. 6.1-6.5 -------------------------------------------
    @torch.no_grad()
    def save_sample(self, roll, step: int, n: int = 8) -> None:
        obs = roll.obs[-1][:n]                          # (n, 4, 84, 84) newest observations
        x = self._frames(obs[:, -1])
        with self.autocast():
            recon = self.ae.reconstruct(x).float()
            z_prev = self.ae.encode(self._frames(obs[:1, -2])).float()
            z = self.ae.encode(x[:1]).float()
            acts = torch.arange(self.n_actions, device=self.device)
            self.tpm.eval()
            dz = self.tpm.predict_all(z_prev.expand(self.n_actions, -1),
                                      z.expand(self.n_actions, -1), acts).float().mean(0)
            self.tpm.train()
            pred = self.ae.decode(z + dz).float()
        to8 = lambda t: (t.clamp(0, 1) * 255).round().to(torch.uint8).squeeze(1).cpu().numpy()  # noqa: E731
        out = self.run_dir / "samples"
        out.mkdir(parents=True, exist_ok=True)
        if self.on_sample is not None:
            self.on_sample("ddm/frames", to8(x), step)
            self.on_sample("ddm/reconstructions", to8(recon), step)
            self.on_sample("ddm/predicted_next_per_action", to8(pred), step)
        np.savez_compressed(out / f"step_{step:010d}.npz", step=step, frames=to8(x),
                            recon=to8(recon), pred_frame=to8(x[:1]), pred_prev=obs[:1, -2].cpu().numpy(),
                            pred_next=to8(pred), actions=acts.cpu().numpy())

    # --- checkpoints ------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {"ae": self.ae.state_dict(), "tpm": self.tpm.state_dict(),
                "opt_ae": self.opt_ae.state_dict(), "opt_tpm": self.opt_tpm.state_dict(),
                "replay": self.replay.state_dict(), "norm": self.norm, "gen": self.gen.get_state(),
                "next": (self.next_train, self.next_sample, self.next_log), "round": self.round}

    def load_state_dict(self, s: dict) -> None:
        self.ae.load_state_dict(s["ae"])
        self.tpm.load_state_dict(s["tpm"])
        self.opt_ae.load_state_dict(s["opt_ae"])
        self.opt_tpm.load_state_dict(s["opt_tpm"])
        self.replay.load_state_dict(s["replay"])
        self.norm = s["norm"]
        self.gen.set_state(s["gen"])
        self.next_train, self.next_sample, self.next_log = s["next"]
        self.round = s.get("round")
