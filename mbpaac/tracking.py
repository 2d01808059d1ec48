"""Run tracking: a sacred FileStorageObserver that writes into one named directory."""
from __future__ import annotations

import json
import os
import tempfile
import threading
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

    _write_lock = threading.RLock()  # one writer at a time, whichever thread calls

    def log_metrics(self, metrics_by_name, info):
        with self._write_lock:  # read-append-write of metrics.json is one step
            super().log_metrics(metrics_by_name, info)

    def save_json(self, obj, filename):
        from sacred.serializer import flatten

        path = os.path.join(self.dir, filename)
        with self._write_lock:
            fd, tmp = tempfile.mkstemp(prefix=f".{filename}.", suffix=".tmp", dir=self.dir)
            try:
                with os.fdopen(fd, "w") as f:
                    if filename == "metrics.json":  # the big one: compact
                        json.dump(flatten(obj), f, sort_keys=True, separators=(",", ":"))
                    else:
                        json.dump(flatten(obj), f, sort_keys=True, indent=2)
                    f.flush()
                    os.fsync(f.fileno())
                os.chmod(tmp, 0o644)
                os.replace(tmp, path)
            except BaseException:
                Path(tmp).unlink(missing_ok=True)
                raise
