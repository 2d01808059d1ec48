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


class RecordWriteError(OSError):
    """A record file (run.json, metrics.json, a checkpoint, ...) could not be written: the run
    must stop, since what it would go on to compute could not be kept. One line: file, errno."""


def write_failed(path: str | os.PathLike, e: BaseException) -> RecordWriteError:
    """The RecordWriteError for a failed write of `path` (torch.save reports a full disk as a
    RuntimeError, not an OSError: the disk's free space then names the cause)."""
    err = getattr(e, "errno", None)
    if err is None:
        try:
            st = os.statvfs(os.path.dirname(os.path.abspath(path)))
            err = 28 if st.f_bavail * st.f_frsize < 1 << 20 else None
        except OSError:
            err = None
    why = os.strerror(err) if err else f"{e.__class__.__name__}: {e}"
    return RecordWriteError(err or 5, f"{path}: not written ([Errno {err or '?'}] {why})")


class RunDirObserver(FileStorageObserver):
    """FileStorageObserver writing into one fixed directory (so a rerun resumes there),
    with atomic JSON writes (a crash never leaves a truncated run.json) and no source copies."""

    def __init__(self, run_dir: str | os.PathLike):
        run_dir = Path(run_dir).resolve()
        super().__init__(str(run_dir.parent), copy_sources=False)
        self.run_dir = run_dir
        self.write_error: RecordWriteError | None = None

    def check(self) -> None:
        """Raise the first failed write since the run started. Sacred catches what an
        observer raises in a heartbeat (a warning on stderr): the loop calls this after each
        flush so that a record missing on disk stops the run instead."""
        if self.write_error is not None:
            raise self.write_error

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
            tmp = None
            try:
                fd, tmp = tempfile.mkstemp(prefix=f".{filename}.", suffix=".tmp", dir=self.dir)
                with os.fdopen(fd, "w") as f:
                    if filename == "metrics.json":  # the big one: compact
                        json.dump(flatten(obj), f, sort_keys=True, separators=(",", ":"))
                    else:
                        json.dump(flatten(obj), f, sort_keys=True, indent=2)
                    f.flush()
                    os.fsync(f.fileno())
                os.chmod(tmp, 0o644)
                os.replace(tmp, path)
            except BaseException as e:
                if tmp is not None:
                    Path(tmp).unlink(missing_ok=True)
                if isinstance(e, OSError):
                    self.write_error = self.write_error or write_failed(path, e)
                    raise self.write_error from None
                raise
