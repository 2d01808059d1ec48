"""Load a study's runs from results/ into pandas. The report layer reads nothing else."""
from __future__ import annotations

import functools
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
                if run_metrics(run_dir).empty:  # parsed once, reused by every section
                    problems.append(f"{run_dir / 'metrics.json'}: empty, missing or unreadable "
                                    "(no curves from this run)")
                result = json.loads((run_dir / "run.json").read_text()).get("result") or {}
                row.update({f"res.{k}": v for k, v in result.items()
                            if not isinstance(v, (list, dict))})
                row["info"] = str(run_dir / "info.json")
        rows.append(row)
    return pd.DataFrame(rows), problems


def _stamp(path: Path) -> tuple[int, int]:
    try:
        st = path.stat()
        return st.st_mtime_ns, st.st_size
    except OSError:
        return 0, -1


@functools.lru_cache(maxsize=256)
def _run_metrics(path: str, stamp: tuple[int, int]) -> pd.DataFrame:
    """A run's metrics.json parsed once (per file version) into the long table
    (key, step, value), sorted by key then step."""
    try:
        m = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError):
        m = {}
    parts = [pd.DataFrame({"key": k, "step": v["steps"], "value": v["values"]})
             for k, v in m.items() if v.get("steps")]
    if not parts:
        return pd.DataFrame({"key": pd.Series(dtype=str), "step": pd.Series(dtype="int64"),
                             "value": pd.Series(dtype=float)})
    long = pd.concat(parts, ignore_index=True)
    long["value"] = pd.to_numeric(long["value"], errors="coerce")
    return long.sort_values(["key", "step"], kind="stable").set_index("key")


def run_metrics(run_dir: str | Path) -> pd.DataFrame:
    """The long metrics table (key index; step, value) of one run, read from disk only when
    its metrics.json changed since the last read."""
    path = Path(run_dir) / "metrics.json"
    return _run_metrics(str(path), _stamp(path))


def metrics_long(runs: pd.DataFrame) -> pd.DataFrame:
    """One long table (run, key, step, value) for every run of a load_runs frame."""
    parts = [run_metrics(d).reset_index().assign(run=name)
             for name, d in zip(runs["run"], runs["dir"])]
    if not parts:
        return pd.DataFrame(columns=["run", "key", "step", "value"])
    return pd.concat(parts, ignore_index=True)[["run", "key", "step", "value"]]


def metric_names(run_dir: str | Path) -> list[str]:
    return sorted(set(run_metrics(run_dir).index))


def load_metric(run_dir: str | Path, name: str) -> pd.Series:
    """One logged scalar of a run as a Series indexed by step (empty if absent)."""
    m = run_metrics(run_dir)
    if name not in m.index:
        return pd.Series(dtype=float, name=name)
    rows = m.loc[[name]]
    return pd.Series(rows["value"].to_numpy(float), index=pd.Index(rows["step"].to_numpy(),
                                                                     name="step"), name=name)


AGENT_FILMSTRIP = "agent.png"  # in a run dir: 8 screens of one episode of its policy (play)


def best_runs(runs: pd.DataFrame) -> dict[str, pd.Series]:
    """game -> the COMPLETED run with the highest final evaluation (a load_runs frame)."""
    done = runs[runs["status"] == "COMPLETED"]
    if "res.eval_mean" not in done or done.empty:
        return {}
    done = done.dropna(subset=["res.eval_mean"])
    return {game: g.loc[g["res.eval_mean"].idxmax()] for game, g in done.groupby("cfg.game")}
