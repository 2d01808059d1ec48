"""SYNTHETIC paper-length run records, for the report benchmark and the record-size test.

`fabricate_study(study, scale, results)` writes, for every run the study expects, a COMPLETED
run directory whose metrics hold what a real run of that length logs: each scalar of the
training loop once per log window (full-precision floats, the worst case for compression),
the DDM's series for a DDM bonus, and `max_episodes_per_log` episode ends per window with
returns on the game's score grid along a learning curve. Every run's info.json says
"synthetic": these records never go under results/ (tests write them to a temporary folder).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa

import pyarrow.compute as pc

from mbpaac.run import metricstore
from mbpaac.config import PHASES, is_ddm_bonus
from mbpaac.study.spec import expand

# (score grid, final mean return) of a learning curve per game; random level from 0
GAMES = {"Pong": (1, 20.0), "Breakout": (1, 400.0), "Seaquest": (20, 2000.0),
         "Qbert": (25, 10000.0), "MontezumaRevenge": (100, 100.0)}
SCALARS = ["charts/entropy", "charts/grad_norm", "charts/lr", "losses/policy_loss",
           "losses/value_loss", "perf/sps", "perf/cpu_percent", "perf/others_cpu_percent",
           *(f"perf/frac_{p}" for p in PHASES)]
DDM = ["ddm/beta", "ddm/bonus_max", "ddm/bonus_mean", "ddm/intrinsic_mean"]


def run_points(cfg: dict, rng: np.random.Generator) -> pa.Table:
    """The (key, step, value) points a run of `cfg` logs over its whole length."""
    every, total = cfg["log_every"], cfg["total_steps"]
    windows = np.arange(1, total // every + 1, dtype=np.int64) * every
    n = len(windows)
    keys, steps, values = [], [], []

    def add(key, s, v):
        keys.append(np.full(len(s), key, dtype=object))
        steps.append(np.asarray(s, np.int64))
        values.append(np.asarray(v, np.float64))

    ddm = is_ddm_bonus(cfg["bonus"])
    for key in SCALARS + (DDM if ddm else []):
        add(key, windows, np.abs(1.0 + rng.normal(0, 0.01, n).cumsum()))
    if ddm:  # one point per DDM training round: the losses, and each bootstrap head's
        rounds = np.arange(cfg["ddm_warmup"], total + 1, cfg["ddm_every"], dtype=np.int64)
        heads = [f"ddm/tpm_loss_head{k}" for k in range(cfg["heads"])] if cfg["heads"] > 1 else []
        for key in ["ddm/ae_loss", "ddm/tpm_loss", *heads]:
            add(key, rounds, np.abs(1.0 + rng.normal(0, 0.01, len(rounds)).cumsum()))
    add("episode/count", windows, np.arange(1, n + 1) * 80.0)
    k = cfg["max_episodes_per_log"]
    ends = (windows[:, None] - rng.integers(0, every, (n, k))).ravel()
    ends.sort()
    grid, final = GAMES.get(cfg["game"], (1, 100.0))
    level = final * (ends / total) ** 0.5
    ret = np.maximum(0, np.round(rng.normal(level, 0.2 * final + grid) / grid) * grid)
    add("episode/return", ends, ret)
    add("episode/length", ends, np.round(rng.normal(2000 + 3 * level, 300)).clip(100))
    return pa.table({"key": np.concatenate(keys).astype(str), "step": np.concatenate(steps),
                     "value": np.concatenate(values)}, schema=metricstore.SCHEMA)


def fabricate_study(study, scale: str, results: Path, seed: int = 0,
                    names: set[str] | None = None) -> list[Path]:
    """One COMPLETED synthetic run directory per expected run (those in `names` only, where
    given); returns their paths."""
    rng = np.random.default_rng(seed)
    dirs = []
    for spec in expand(study, scale):
        if names is not None and spec.name not in names:
            continue
        d = Path(results) / study.name / scale / spec.dirname
        d.mkdir(parents=True)
        points = run_points(spec.config, rng)
        ret = pc.equal(points["key"], "episode/return")
        ret = points.filter(ret)["value"].to_numpy()
        (d / "config.json").write_text(json.dumps(spec.config))
        (d / "run.json").write_text(json.dumps({"status": "COMPLETED", "result": {
            "steps": spec.config["total_steps"], "eval_mean": float(ret[-30:].mean()),
            "mean_return_last_100": float(ret[-100:].mean()), "device": "cuda"}}))
        (d / "info.json").write_text(json.dumps({"synthetic": True, "provenance": {
            "cpu_count": 16, "gpu": "synthetic"}}))
        metricstore.write_record(d, points)
        dirs.append(d)
    return dirs
