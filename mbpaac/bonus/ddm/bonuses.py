"""Curiosity bonuses (thesis 4.2, eqs. 4.2-4.5) and the stochastic-environment adjustment
(4.2.1); beta's schedule and the clip every bonus shares are in `mbpaac.bonus.schedule`.

Pure functions on (B,) or (T, h, B, |z|) tensors; the DDM wrapper calls them once per rollout.
"""
from __future__ import annotations

import torch


def al_bonus(ae_loss: torch.Tensor, max_ae_loss: float) -> torch.Tensor:
    """(B,) -> (B,)."""
    # eq. 4.2: R+_AL = L_AE(s_t) / max L_AE
    return ae_loss / max_ae_loss


def dl_bonus(tpm_loss: torch.Tensor, max_tpm_loss: float) -> torch.Tensor:
    """(B,) -> (B,)."""
    # eq. 4.3: R+_DL = L_TPM(z_{t-1}, z_t, a_t) / max L_TPM
    return tpm_loss / max_tpm_loss


def uncertainty_bonus(mc_dz: torch.Tensor, scale: float = 1.0) -> torch.Tensor:
    """mc_dz (T, h, B, |z|): T MC-dropout passes of h heads -> (B,).

    h = 1 is DU, h > 1 is BDU: the std over the T passes, averaged over |z| and the heads."""
    # eq. 4.4 / 4.5: R+ = 1/(h|z|) sum_k sum_i sigma(z_{t-1}, z_t, a_t)_{i,k}
    mc_dz = mc_dz.float()
    # std over the passes in two passes (mean, then mean squared deviation): torch.std's
    # one-pass Welford is 10x slower on a CPU; the two agree to float rounding
    std = (mc_dz - mc_dz.mean(0)).pow_(2).mean(0).sqrt_()  # (h, B, |z|)
    return scale * std.mean(dim=(0, 2))


def stochastic_adjustment(ae_loss: torch.Tensor, mean_ae_loss: float, low: float = 0.5,
                          high: float = 2.0) -> torch.Tensor:
    """(B,) factor clip(L_AE(x_t) / mean L_AE, 0.5, 2.0) for DL/DU/BDU (4.2.1, thesis code)."""
    return (ae_loss / mean_ae_loss).clamp(low, high)
