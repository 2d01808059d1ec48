"""The four autoencoders of thesis 4.1.1 / 5.3.1: FC, CMP, CD, VCD.

Every AE maps frames (B, 1, 84, 84) float in [0, 1] to latents z (B, |z|) and back to
(B, 1, 84, 84). `per_sample_loss` is the training loss per frame (eq. 4.1 with attention)
and L_AE as the bonuses see it (AL, the stochastic adjustment); `bonus_loss` is that L_AE
from a reconstruction made earlier (the rollout reconstructs each frame once, when it is
encoded, and scores it when the next frame x_{t+1} arrives).
"""
from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from mbpaac.bonus.ddm.attention import reconstruction_loss
from mbpaac.bonus.ddm.fast import ConvTranspose2d


def fp32(layer, h: torch.Tensor) -> torch.Tensor:
    """`layer(h)` in fp32 even under bf16 autocast: the latent projection. DL's target is
    z_{t+1} - z_t, a small difference of two latents of size ~1; bf16's 8-bit mantissa rounds
    each latent by ~0.4%, which swamped that difference (docs/performance.md, "bf16 vs fp32 bonuses")."""
    with torch.autocast(h.device.type, enabled=False):
        return layer(h.float())


def keras_init_(ae: nn.Module) -> nn.Module:
    """The code's Keras-1 init on every layer of an AE: glorot_uniform weights, bound
    sqrt(6 / (fan_in + fan_out)) with fans counting the kernel's receptive field (CD's first
    conv: sqrt(6 / (36 + 36 * 64)) = 0.0506), and zero biases. The sum of the fans is the same
    for a transposed conv's (in, out) order, so Deconvolution2D gets the same bound."""
    for m in ae.modules():
        if isinstance(m, (nn.Linear, nn.Conv2d, nn.ConvTranspose2d)):
            nn.init.xavier_uniform_(m.weight)
            nn.init.zeros_(m.bias)
    return ae


def same_pad(k: int) -> nn.ZeroPad2d:
    """TensorFlow 'same' padding for stride 1 and an even or odd kernel k."""
    left = (k - 1) // 2
    return nn.ZeroPad2d((left, k - 1 - left, left, k - 1 - left))


class AutoEncoder(nn.Module):
    sigmoid_output = False

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def per_sample_loss(self, x: torch.Tensor, x_next: torch.Tensor | None, mu: float = 4.0,
                        signed: bool = False) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(training loss (B,) fp32, the loss the AL normalisers run over (B,) fp32,
        z (B, |z|)). x_next None = plain MSE (no attention)."""
        z = self.encode(x)
        loss = reconstruction_loss(self.decode(z), x, x_next, mu, signed)
        return loss, loss.detach(), z

    def bonus_loss(self, x_hat: torch.Tensor, x: torch.Tensor, x_next: torch.Tensor | None,
                   mu: float = 4.0, signed: bool = False) -> torch.Tensor:
        """L_AE(x_t) (B,) of a reconstruction x_hat of x, weighted against x_next (eq. 4.1)."""
        return reconstruction_loss(x_hat, x, x_next, mu, signed)

    def reconstruct(self, x: torch.Tensor) -> torch.Tensor:
        return self.decode(self.encode(x))

    # The AL normalisers run over the round's per-minibatch mean L_AE (the code's CD, CMP and
    # FC losses are a mean per minibatch) or over every sample's L_AE (the code's VCD loss).
    per_sample_norm = False

    def encode_for_bonus(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(z (B, |z|) the TPM and the bonuses see, x_hat (B, 1, 84, 84) that AL scores)."""
        z = self.encode(x)
        return z, self.decode(z)


class CD(AutoEncoder):
    """Convolutional-deconvolutional (the thesis's choice): 84 -> 40 -> 20 -> 10, fc |z|."""

    def __init__(self, latent: int = 256, sigmoid_output: bool = False):
        super().__init__()
        self.sigmoid_output = sigmoid_output
        self.conv = nn.Sequential(
            nn.Conv2d(1, 64, 6, stride=2), nn.ReLU(),              # 84 -> 40 (valid)
            nn.Conv2d(64, 64, 6, stride=2, padding=2), nn.ReLU(),  # 40 -> 20 (same)
            nn.Conv2d(64, 64, 6, stride=2, padding=2), nn.ReLU(),  # 20 -> 10 (same)
            nn.Flatten())
        self.fc = nn.Sequential(nn.Linear(6400, latent), nn.ReLU())
        self.dec_fc = nn.Sequential(nn.Linear(latent, 6400), nn.ReLU())
        self.deconv = nn.Sequential(
            ConvTranspose2d(64, 64, 6, stride=2, padding=2), nn.ReLU(),  # 10 -> 20
            ConvTranspose2d(64, 64, 6, stride=2, padding=2), nn.ReLU(),  # 20 -> 40
            ConvTranspose2d(64, 1, 6, stride=2))                         # 40 -> 84 (valid)

    def encode(self, x):
        return fp32(self.fc, self.conv(x))

    def decode(self, z):
        out = self.deconv(self.dec_fc(z).view(-1, 64, 10, 10))
        return torch.sigmoid(out) if self.sigmoid_output else out


class VCD(CD):
    """Variational CD: encoder -> fc 512 -> (z_mean, z_logvar); sigmoid decoder.
    Loss: plain BCE summed per frame + KL, no attention weighting (5.3.1: "except for the
    VCD"); the AL bonus is the reconstruction term alone, the BCE of the reconstruction from
    a sampled z. Its normalisers run over per-sample values of the whole loss, BCE + KL, as
    the code's per-sample VCD loss did (AL = BCE / max(BCE + KL), the stochastic adjustment
    BCE / mean(BCE + KL)); `norm_with_kl = False` (config `vcd_norm = "bce"`) normalises by
    the BCE alone. The TPM and the DL/DU/BDU bonuses get z_mean."""

    sigmoid_output = True
    per_sample_norm = True
    norm_with_kl = True

    def __init__(self, latent: int = 256):
        super().__init__(latent, sigmoid_output=True)
        self.fc = nn.Sequential(nn.Linear(6400, 512), nn.ReLU())
        self.mean = nn.Linear(512, latent)
        self.logvar = nn.Linear(512, latent)

    def encode(self, x):
        return fp32(lambda h: self.mean(self.fc(h)), self.conv(x))

    def _sample(self, x):
        """(z_mean, z_logvar, z = z_mean + exp(z_logvar / 2) * eps), eps ~ N(0, 1)."""
        h = fp32(self.fc, self.conv(x))
        z_mean, z_logvar = fp32(self.mean, h), fp32(self.logvar, h)
        return z_mean, z_logvar, z_mean + torch.exp(0.5 * z_logvar) * torch.randn_like(z_mean)

    def encode_for_bonus(self, x):
        z_mean, _, z = self._sample(x)
        return z_mean, self.decode(z)

    def per_sample_loss(self, x, x_next, mu=4.0, signed=False):
        z_mean, z_logvar, z = self._sample(x)
        logits = self.deconv(self.dec_fc(z).view(-1, 64, 10, 10)).float()
        bce = F.binary_cross_entropy_with_logits(logits, x.float(), reduction="none")
        bce = bce.flatten(1).sum(1)          # x_next unused: no attention for the VCD (5.3.1)
        kl = -0.5 * (1 + z_logvar - z_mean.pow(2) - z_logvar.exp()).float().sum(1)
        loss = bce + kl
        return loss, (loss if self.norm_with_kl else bce).detach(), z_mean

    def bonus_loss(self, x_hat, x, x_next, mu=4.0, signed=False):
        p = x_hat.float().clamp(1e-7, 1 - 1e-7)  # decode() already applied the sigmoid
        return F.binary_cross_entropy(p, x.float(), reduction="none").flatten(1).sum(1)


class CMP(AutoEncoder):
    """Convolutional with max pooling: 84 -> 42 -> 14, fc |z|; upsampling decoder, sigmoid."""

    sigmoid_output = True

    def __init__(self, latent: int = 256):
        super().__init__()
        self.enc = nn.Sequential(
            same_pad(4), nn.Conv2d(1, 48, 4), nn.ReLU(), nn.MaxPool2d(2),   # 84 -> 42
            same_pad(2), nn.Conv2d(48, 64, 2), nn.ReLU(), nn.MaxPool2d(3),  # 42 -> 14
            nn.Flatten(), nn.Linear(14 * 14 * 64, latent), nn.ReLU())
        self.dec_fc = nn.Sequential(nn.Linear(latent, 3136), nn.ReLU())
        self.dec = nn.Sequential(
            same_pad(2), nn.Conv2d(16, 64, 2), nn.ReLU(), nn.Upsample(scale_factor=3),  # -> 42
            same_pad(4), nn.Conv2d(64, 48, 4), nn.ReLU(), nn.Upsample(scale_factor=2),  # -> 84
            same_pad(4), nn.Conv2d(48, 1, 4), nn.Sigmoid())

    def encode(self, x):
        return fp32(self.enc[-2:], self.enc[:-2](x))  # the last Linear + ReLU in fp32

    def decode(self, z):
        return self.dec(self.dec_fc(z).view(-1, 16, 14, 14))


class FC(AutoEncoder):
    """Fully connected: 7056 -> 2048 -> 1024 -> 512 -> |z|; |z| -> 512 -> 1024 -> 1024 -> 7056."""

    sigmoid_output = True

    def __init__(self, latent: int = 256):
        super().__init__()
        sizes = [7056, 2048, 1024, 512, latent]
        enc = [nn.Flatten()]
        for a, b in zip(sizes, sizes[1:]):
            enc += [nn.Linear(a, b), nn.ReLU()]
        self.enc = nn.Sequential(*enc)
        self.dec = nn.Sequential(nn.Linear(latent, 512), nn.ReLU(), nn.Linear(512, 1024), nn.ReLU(),
                                 nn.Linear(1024, 1024), nn.ReLU(), nn.Linear(1024, 7056),
                                 nn.Sigmoid())

    def encode(self, x):
        return fp32(self.enc[-2:], self.enc[:-2](x))  # the last Linear + ReLU in fp32

    def decode(self, z):
        return self.dec(z).view(-1, 1, 84, 84)

