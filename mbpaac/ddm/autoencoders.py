"""The four autoencoders of thesis 4.1.1 / 5.3.1 (SPEC "Deep dynamics model"): FC, CMP, CD, VCD.

Every AE maps frames (B, 1, 84, 84) float in [0, 1] to latents z (B, |z|) and back to
(B, 1, 84, 84). `per_sample_loss` is the training loss per frame (eq. 4.1 with attention),
which is also the AL bonus's L_AE.
"""
from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from mbpaac.ddm.attention import attention_weights, reconstruction_loss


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

    def per_sample_loss(self, x: torch.Tensor, x_prev: torch.Tensor | None, mu: float = 4.0,
                        signed: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """(loss (B,) fp32, z (B, |z|)). x_prev None = plain MSE (no attention)."""
        z = self.encode(x)
        x_hat = self.decode(z)
        return reconstruction_loss(x_hat, x, x_prev, mu, signed), z

    def reconstruct(self, x: torch.Tensor) -> torch.Tensor:
        return self.decode(self.encode(x))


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
            nn.ConvTranspose2d(64, 64, 6, stride=2, padding=2), nn.ReLU(),  # 10 -> 20
            nn.ConvTranspose2d(64, 64, 6, stride=2, padding=2), nn.ReLU(),  # 20 -> 40
            nn.ConvTranspose2d(64, 1, 6, stride=2))                         # 40 -> 84 (valid)

    def encode(self, x):
        return self.fc(self.conv(x))

    def decode(self, z):
        out = self.deconv(self.dec_fc(z).view(-1, 64, 10, 10))
        return torch.sigmoid(out) if self.sigmoid_output else out


class VCD(CD):
    """Variational CD: encoder -> fc 512 -> (z_mean, z_logvar); sigmoid decoder; BCE + KL.
    The TPM and the bonuses get z_mean."""

    sigmoid_output = True

    def __init__(self, latent: int = 256):
        super().__init__(latent, sigmoid_output=True)
        self.fc = nn.Sequential(nn.Linear(6400, 512), nn.ReLU())
        self.mean = nn.Linear(512, latent)
        self.logvar = nn.Linear(512, latent)

    def encode(self, x):
        return self.mean(self.fc(self.conv(x)))

    def per_sample_loss(self, x, x_prev, mu=4.0, signed=False):
        h = self.fc(self.conv(x))
        z_mean, z_logvar = self.mean(h), self.logvar(h)
        z = z_mean + torch.exp(0.5 * z_logvar) * torch.randn_like(z_mean)
        logits = self.deconv(self.dec_fc(z).view(-1, 64, 10, 10)).float()
        bce = F.binary_cross_entropy_with_logits(logits, x.float(), reduction="none")
        if x_prev is not None:  # attention weights on the per-pixel BCE (weight, not factor^2)
            bce = bce * attention_weights(x.float(), x_prev.float(), mu, signed).pow(2)
        kl = -0.5 * (1 + z_logvar - z_mean.pow(2) - z_logvar.exp()).float().sum(1)
        return bce.flatten(1).sum(1) + kl, z_mean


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
        return self.enc(x)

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
        return self.enc(x)

    def decode(self, z):
        return self.dec(z).view(-1, 1, 84, 84)


AUTOENCODERS = {"fc": FC, "cmp": CMP, "cd": CD, "vcd": VCD}
