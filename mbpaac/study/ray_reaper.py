"""Stops the local Ray cluster a `study run --launcher ray` driver started, once the driver is
gone, however it went (SIGKILL included, which no `finally` sees).

    python -m mbpaac.study.ray_reaper DRIVER_PID PID:CREATE_TIME ...

The driver starts this in its own session right after `ray.init()`, naming the processes the
init started (GCS, raylet, ...). It polls the driver; when the driver has died it terminates
those processes and everything below them (Ray's workers), then kills what is left after a
grace period. A process is matched by PID and creation time, so a recycled PID is never hit.
"""
from __future__ import annotations

import subprocess
import sys
import time

import psutil

POLL_S, GRACE_S = 0.5, 5.0


def watch(driver: int, pids: list[tuple[int, float]]) -> list[int]:
    try:
        drv = psutil.Process(driver)
        while drv.is_running() and drv.status() != psutil.STATUS_ZOMBIE:
            time.sleep(POLL_S)
    except psutil.NoSuchProcess:
        pass
    procs = []
    for pid, created in pids:
        try:
            p = psutil.Process(pid)
            if abs(p.create_time() - created) < 1e-3:
                procs += [p, *p.children(recursive=True)]
        except psutil.NoSuchProcess:
            continue
    for p in procs:
        try:
            p.terminate()
        except psutil.NoSuchProcess:
            pass
    _, alive = psutil.wait_procs(procs, timeout=GRACE_S)
    for p in alive:
        try:
            p.kill()
        except psutil.NoSuchProcess:
            pass
    return [p.pid for p in procs]


def start(driver: int) -> subprocess.Popen | None:
    """Start a reaper for the processes below `driver` now (call right after ray.init)."""
    kids = psutil.Process(driver).children(recursive=True)
    if not kids:
        return None
    args = [f"{p.pid}:{p.create_time()!r}" for p in kids]
    return subprocess.Popen([sys.executable, "-m", "mbpaac.study.ray_reaper", str(driver), *args],
                            start_new_session=True, stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


if __name__ == "__main__":
    watch(int(sys.argv[1]), [(int(a.split(":")[0]), float(a.split(":")[1])) for a in sys.argv[2:]])
