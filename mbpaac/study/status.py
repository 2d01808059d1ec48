"""What is on disk for a run directory: COMPLETED, RUNNING/INTERRUPTED/FAILED, corrupt, or none."""
from __future__ import annotations

import json
from pathlib import Path

from mbpaac.rundir import metrics_problem


def run_status(run_dir: Path) -> tuple[str, str | None]:
    """(status, problem). status is a sacred status, 'MISSING' or 'CORRUPT' (problem says why).

    A corrupt run (unreadable run.json/config.json) is never counted as done, and never deleted.
    """
    run_json = Path(run_dir) / "run.json"
    if not Path(run_dir).exists():
        return "MISSING", None
    if not run_json.exists():
        return "CORRUPT", f"{run_json} is missing"
    try:
        run = json.loads(run_json.read_text())
        cfg = json.loads((Path(run_dir) / "config.json").read_text())
    except (OSError, json.JSONDecodeError) as e:
        return "CORRUPT", (f"{run_json.parent}: unreadable run record ({e.__class__.__name__}: "
                           f"{e}); delete the run directory to redo the run")
    if not isinstance(run, dict) or not isinstance(cfg, dict):
        return "CORRUPT", (f"{run_json.parent}: run.json or config.json is not a record "
                           "(wrong JSON shape); delete the run directory to redo the run")
    status = run.get("status", "CORRUPT")
    if status == "COMPLETED" and run.get("result") is None:
        return "CORRUPT", f"{run_json}: COMPLETED without a result"
    if status == "COMPLETED" and not isinstance(run["result"], dict):
        return "CORRUPT", (f"{run_json}: its result is {type(run['result']).__name__}, not a "
                           "table; delete the run directory to redo the run")
    if status == "COMPLETED" and Path(run_dir, "metrics.json").exists():
        try:
            why = metrics_problem(json.loads(Path(run_dir, "metrics.json").read_text()))
        except (OSError, ValueError) as e:
            why = f"unreadable ({e.__class__.__name__})"
        if why:
            return "CORRUPT", (f"{run_dir}/metrics.json: {why}; the run's curves cannot be "
                               "trusted: delete the run directory to redo it")
    info = Path(run_dir, "info.json")
    if status == "COMPLETED" and info.exists():
        try:
            facts = json.loads(info.read_text())
            ok = isinstance(facts, dict) and isinstance(facts.get("provenance", {}), dict)
        except (OSError, ValueError):
            ok = False
        if not ok:
            return "CORRUPT", (f"{info}: not a table of run facts (the compute table reads "
                               "it); delete the run directory to redo the run")
    return status, None


def run_progress(run_dir: Path) -> tuple[int, float | None]:
    """(step reached, recent agent steps/s) from a run's metrics record (0, None if none)."""
    try:
        sps = json.loads((Path(run_dir) / "metrics.json").read_text())["perf/sps"]
    except (OSError, ValueError, KeyError, TypeError):
        return 0, None
    if not isinstance(sps, dict) or metrics_problem({"perf/sps": sps}) or not sps["steps"]:
        return 0, None
    recent = [v for v in sps["values"][-3:] if v > 0]
    rate = len(recent) / sum(1.0 / v for v in recent) if recent else None
    return int(sps["steps"][-1]), rate
