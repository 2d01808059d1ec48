"""Run tracking: a sacred FileStorageObserver that writes into one named directory."""
from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

warnings.filterwarnings("ignore", message="pkg_resources is deprecated")
from sacred.observers import FileStorageObserver  # noqa: E402

RUN_FILES = ("run.json", "config.json", "metrics.json", "info.json")


class RunDirObserver(FileStorageObserver):
    """FileStorageObserver writing into one fixed directory (so a rerun resumes there),
    with atomic JSON writes (a crash never leaves a truncated run.json) and no source copies."""

    def __init__(self, run_dir: str | os.PathLike):
        run_dir = Path(run_dir).resolve()
        super().__init__(str(run_dir.parent), copy_sources=False)
        self.run_dir = run_dir

    def _make_run_dir(self, _id):
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.dir = str(self.run_dir)

    def save_json(self, obj, filename):
        from sacred.serializer import flatten

        path = os.path.join(self.dir, filename)
        with open(path + ".tmp", "w") as f:
            if filename == "metrics.json":  # the big one: compact
                json.dump(flatten(obj), f, sort_keys=True, separators=(",", ":"))
            else:
                json.dump(flatten(obj), f, sort_keys=True, indent=2)
            f.flush()
            os.fsync(f.fileno())
        os.replace(path + ".tmp", path)
