"""What is on disk for a run directory: COMPLETED, RUNNING/INTERRUPTED/FAILED, corrupt, or none."""
from __future__ import annotations

import json
from pathlib import Path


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
    if status == "COMPLETED" and Path(run_dir, "metrics.json").exists():
        try:
            if not isinstance(json.loads(Path(run_dir, "metrics.json").read_text()), dict):
                raise ValueError("not a table of series")
        except (OSError, ValueError) as e:
            return "CORRUPT", (f"{run_dir}/metrics.json: unreadable ({e.__class__.__name__}); "
                               "the run's curves are lost: delete the run directory to redo it")
    return status, None


def run_progress(run_dir: Path) -> tuple[int, float | None]:
    """(step reached, recent agent steps/s) from a run's metrics record (0, None if none)."""
    try:
        sps = json.loads((Path(run_dir) / "metrics.json").read_text())["perf/sps"]
    except (OSError, ValueError, KeyError, TypeError):
        return 0, None
    if not sps.get("steps"):
        return 0, None
    recent = sps["values"][-3:]
    return int(sps["steps"][-1]), len(recent) / sum(1.0 / v for v in recent)
