"""The schedule and clip every intrinsic bonus goes through, whatever computes it (the DDM's
AL/DL/DU/BDU or the field's ICM, RND, disagreement), so bonuses compare like for like.

Pure functions; below both `mbpaac.bonus` (the loop's bonus interface) and `mbpaac.bonus.ddm`.
"""
from __future__ import annotations

import torch


def beta_schedule(step: int, start: float, end: float, horizon: int) -> float:
    """Linear from `start` at step 0 to `end` at `horizon`, then held (text: horizon = the run;
    thesis code: max(1e-4, 0.1 - step / 40e6), i.e. horizon 40M with end 1e-4)."""
    frac = min(1.0, step / horizon)
    return start + (end - start) * frac


def scaled_bonus(bonus: torch.Tensor, beta: float, clip: float) -> torch.Tensor:
    """i_t = clip(beta * bonus, -c, c) (thesis code; Algorithm 1, line 17, has no clip)."""
    return (beta * bonus).clamp(-clip, clip)
