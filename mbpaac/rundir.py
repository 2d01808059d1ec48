"""Who owns a run directory, and whether a config may (re)start in it.

A run directory is written by one live process at a time: `RunLock` holds an OS file lock
(`fcntl.flock` on `<run>/.lock`) for the run's lifetime. The kernel drops it when the process
dies, SIGKILL included, so a stale lock never blocks a rerun. A second writer is refused with
the owner's PID. A run directory's identity is its config: a different config (runtime keys
aside) is refused before anything is written.
"""
from __future__ import annotations

import fcntl
import json
import os
from pathlib import Path

LOCK = ".lock"


class RunDirError(RuntimeError):
    """A run directory that this process may not (or need not) train in; one line why."""


class RunLock:
    def __init__(self, run_dir: str | os.PathLike):
        self.path = Path(run_dir) / LOCK
        self.fd: int | None = None

    def acquire(self) -> "RunLock":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise RunDirError(f"{self.path.parent}: in use by another process (PID {owner}); "
                              "wait for it or stop it") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        self.fd = fd
        return self

    def release(self) -> None:
        if self.fd is not None:
            os.close(self.fd)  # closing drops the flock
            self.fd = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()


def owner(run_dir: str | os.PathLike) -> int | None:
    """PID of the live process that holds the run's lock, or None (free, or no lock file)."""
    path = Path(run_dir) / LOCK
    if not path.exists():
        return None
    fd = os.open(path, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            text = os.pread(fd, 32, 0).decode(errors="replace").strip()
            return int(text) if text.isdigit() else -1
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def stored_status(run_dir: str | os.PathLike) -> str | None:
    try:
        return json.loads((Path(run_dir) / "run.json").read_text()).get("status")
    except (OSError, json.JSONDecodeError, AttributeError):
        return None


def config_differences(run_dir: str | os.PathLike, cfg: dict, ignore=()) -> list[str]:
    """Keys whose stored value (config.json of an earlier start) differs from `cfg`."""
    path = Path(run_dir) / "config.json"
    if not path.exists():
        return []
    try:
        stored = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise RunDirError(f"{path}: unreadable ({e.__class__.__name__}); delete the run "
                          "directory to start it afresh") from None
    if not isinstance(stored, dict):
        raise RunDirError(f"{path}: not a config record; delete the run directory to start "
                          "it afresh")
    return sorted(k for k in cfg if k not in ignore and k in stored and stored[k] != cfg[k])
