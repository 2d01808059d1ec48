"""A run's steady agent steps/s, one definition for the report, the cost estimates and the
device check: the log windows after start-up (the first window) and, for a DDM bonus, after
its warm-up (windows with no training round yet run at PAAC's speed). Windows hold equal
steps, so their rates combine as a harmonic mean (total steps / total time)."""
from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

from mbpaac.config import is_ddm_bonus


def steady_start(cfg: dict) -> int:
    """The last step that is not steady: the first window's end, plus a DDM's warm-up."""
    warmup = cfg.get("ddm_warmup", 0) if is_ddm_bonus(cfg.get("bonus", "none")) else 0
    return cfg["log_every"] + warmup


def steady(series: pd.Series, cfg: dict) -> pd.Series:
    """The points of a per-window series (indexed by step) in the steady windows."""
    return series[series.index > steady_start(cfg)]


def steady_sps(steps, sps, cfg: dict) -> float | None:
    """The steady steps/s of windows ending at `steps` with rates `sps` (None: none steady)."""
    s = steady(pd.Series(np.asarray(sps, float), index=np.asarray(steps)), cfg)
    s = s[s > 0]
    return float(stats.hmean(s)) if len(s) else None
