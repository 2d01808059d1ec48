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
        json.loads((Path(run_dir) / "config.json").read_text())
    except (OSError, json.JSONDecodeError) as e:
        return "CORRUPT", f"{run_json.parent}: unreadable run record ({e.__class__.__name__}: {e})"
    status = run.get("status", "CORRUPT")
    if status == "COMPLETED" and run.get("result") is None:
        return "CORRUPT", f"{run_json}: COMPLETED without a result"
    return status, None
