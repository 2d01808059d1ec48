"""Load a study's runs from results/ into pandas. The report layer reads nothing else."""
from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from mbpaac.config import RUNTIME_KEYS
from mbpaac.rundir import config_differences
from mbpaac.study.spec import Study, expand
from mbpaac.study.status import run_status


def load_runs(study: Study, scale: str, results: Path) -> tuple[pd.DataFrame, list[str]]:
    """One row per expected run: name, key, dir, status, config columns, result columns.

    Returns (frame, problems): problems are messages naming runs that are missing, corrupt,
    not COMPLETED, or whose stored config differs from the study's (another code version)."""
    rows, problems = [], []
    for spec in expand(study, scale):
        run_dir = Path(results) / study.name / scale / spec.dirname
        status, problem = run_status(run_dir)
        row = {"run": spec.name, "key": spec.key, "dir": str(run_dir), "status": status,
               **{f"cfg.{k}": v for k, v in spec.config.items()},
               **{f"axis.{k}": v for k, v in spec.labels.items()}}
        if problem:
            problems.append(problem)
        elif status == "MISSING":
            problems.append(f"{run_dir}: missing (run the study to fill this cell)")
        elif status != "COMPLETED":
            problems.append(f"{run_dir}: status {status}, not counted")
        else:
            diff = config_differences(run_dir, spec.config, ignore=RUNTIME_KEYS)
            if diff:
                problems.append(f"{run_dir}: stored config differs from the study's in "
                                f"{', '.join(diff)}; not counted")
                row["status"] = "MISMATCH"
            else:
                metrics = run_dir / "metrics.json"
                try:
                    if not json.loads(metrics.read_text() or "{}"):
                        problems.append(f"{metrics}: empty metrics file (no curves from this run)")
                except (OSError, json.JSONDecodeError):
                    problems.append(f"{metrics}: missing or unreadable (no curves from this run)")
                result = json.loads((run_dir / "run.json").read_text()).get("result") or {}
                row.update({f"res.{k}": v for k, v in result.items()
                            if not isinstance(v, (list, dict))})
                row["info"] = str(run_dir / "info.json")
        rows.append(row)
    return pd.DataFrame(rows), problems


def load_metric(run_dir: str | Path, name: str) -> pd.Series:
    """One logged scalar of a run as a Series indexed by step (empty if absent)."""
    path = Path(run_dir) / "metrics.json"
    try:
        m = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return pd.Series(dtype=float, name=name)
    if name not in m:
        return pd.Series(dtype=float, name=name)
    return pd.Series(m[name]["values"], index=pd.Index(m[name]["steps"], name="step"),
                     name=name, dtype=float)
