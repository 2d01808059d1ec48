"""Run tracking: a sacred FileStorageObserver that writes into one named directory.

Sacred keeps the run's record (config.json, run.json with status and result, info.json); the
metric series go to the run's metrics folder (mbpaac/run/metricstore.py), not through sacred,
whose observer would rewrite every series in one metrics.json at every window."""
from __future__ import annotations

import json
import os
import tempfile
import threading
import warnings
from pathlib import Path

warnings.filterwarnings("ignore", message="pkg_resources is deprecated")
from sacred.observers import FileStorageObserver  # noqa: E402

RESERVE, RESERVE_BYTES = ".reserve", 64 * 1024  # disk space held back for the final record


class RecordWriteError(OSError):
    """A record file (run.json, a metrics file, a checkpoint, ...) could not be written: the run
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
    out = RecordWriteError(f"{path}: not written ([Errno {err or '?'}] {why})")
    out.errno = err
    return out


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
        observer raises in a heartbeat (a warning on stderr) and goes on: the run calls this
        at its start and after each flush, so a record missing on disk stops it instead."""
        if self.write_error is not None:
            raise self.write_error

    def _make_run_dir(self, _id):
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.dir = str(self.run_dir)
        try:  # room for the final run.json should the disk fill up (freed on the first failure)
            with open(self.run_dir / RESERVE, "wb") as f:
                f.write(b"\0" * RESERVE_BYTES)
                os.fsync(f.fileno())
        except OSError:
            (self.run_dir / RESERVE).unlink(missing_ok=True)

    def release_reserve(self) -> None:
        (self.run_dir / RESERVE).unlink(missing_ok=True)

    _write_lock = threading.RLock()  # one writer at a time, whichever thread calls

    def log_metrics(self, metrics_by_name, info):
        """Nothing: the series are the metric store's (a `_run.log_scalar` is a bug)."""
        if metrics_by_name:
            raise RuntimeError("metrics go to mbpaac.run.metricstore, not sacred's log_scalar")

    def save_json(self, obj, filename):
        from sacred.serializer import flatten

        path = os.path.join(self.dir, filename)
        with self._write_lock:
            tmp = None
            try:
                fd, tmp = tempfile.mkstemp(prefix=f".{filename}.", suffix=".tmp", dir=self.dir)
                with os.fdopen(fd, "w") as f:
                    json.dump(flatten(obj), f, sort_keys=True, indent=2)
                    f.flush()
                    os.fsync(f.fileno())
                os.chmod(tmp, 0o644)
                os.replace(tmp, path)
            except BaseException as e:
                if tmp is not None:
                    Path(tmp).unlink(missing_ok=True)
                if not isinstance(e, OSError):
                    raise
                # kept for `check`, not raised: sacred would log it as a warning and go on
                self.write_error = self.write_error or write_failed(path, e)
                if (self.run_dir / RESERVE).exists():  # free the reserve, write the record
                    self.release_reserve()
                    self.save_json(obj, filename)
