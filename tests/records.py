"""Test helpers for run records: a run's metric series as {key: {"steps", "values"}} (read
from, or written to, its metrics folder through mbpaac.run.metricstore)."""
from __future__ import annotations

from pathlib import Path

import pyarrow as pa

from mbpaac.run import metricstore


def load(run_dir: Path) -> dict[str, dict[str, list]]:
    """Every series of a run, points in the order logged."""
    out: dict[str, dict[str, list]] = {}
    for row in metricstore.read(run_dir).to_pylist():
        s = out.setdefault(row["key"], {"steps": [], "values": []})
        s["steps"].append(row["step"])
        s["values"].append(row["value"])
    return out


def steps(run_dir: Path, key: str) -> list[int]:
    return metricstore.series(run_dir, key)[0]


def write(run_dir: Path, series: dict[str, dict[str, list]]) -> Path:
    """A run's record file holding `series` (as a finished run leaves it)."""
    keys, st, vals = [], [], []
    for k, s in series.items():
        keys += [k] * len(s["steps"])
        st += list(s["steps"])
        vals += [float(v) for v in s["values"]]
    table = pa.table({"key": keys, "step": st, "value": vals}, schema=metricstore.SCHEMA)
    return metricstore.write_record(run_dir, table)
