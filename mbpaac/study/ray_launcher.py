"""The `ray` launcher: each run is a Ray task with its CPU/GPU resources.

No shared file system is assumed. The driver alone writes results/: it ships a run's
directory (if an earlier attempt left one) to the task, the task trains in a scratch
directory on its node, sends every checkpoint home to a driver-side actor as it is written,
and returns the finished run directory as a tar archive. A task lost with its node is retried
(max_retries) and resumes from the last checkpoint that reached the driver.
"""
from __future__ import annotations

import io
import os
import signal
import sys
import tarfile
import tempfile
from pathlib import Path

from tqdm import tqdm

from mbpaac.config import usable_cores
from mbpaac.study.plan import TRAIN, plan, to_train
from mbpaac.study.spec import run_dir_of
from mbpaac.study.spec import RunSpec

SKIP = ("cout.txt", "checkpoint.prev.pt", ".lock")
# A custom resource each run holds, one a CPU it asked for: Ray lends a task's CPUs (never its
# custom resources) to queued tasks while it blocks in ray.get (the start-up fetch, each
# checkpoint's hand-off), which let a 1-CPU cluster run two runs at once. A cluster this
# driver starts has it; nodes started by hand give it: `ray start ... --resources='{"mbpaac_cpu": N}'`.
SLOT = "mbpaac_cpu"


def pack(run_dir: Path) -> bytes:
    """The run directory as a gzipped tar, at gzip's fastest level: a 334 MB checkpoint packs
    to 163 MB in 6 s (level 9, tarfile's default: 159 MB in 36 s, a stall at every
    checkpoint of a GPU run)."""
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz", compresslevel=1) as tar:
        for f in sorted(Path(run_dir).rglob("*")):
            if f.is_file() and f.name not in SKIP and not f.name.endswith(".tmp"):
                tar.add(f, arcname=str(f.relative_to(run_dir)))
    return buf.getvalue()


def unpack(blob: bytes, run_dir: Path) -> None:
    """The packed run directory into `run_dir`: extracted whole into a sibling folder first
    (a kill while it extracts leaves `run_dir` as it was; the next unpack sweeps the
    leftover), then moved in by renames: the metrics folder swapped whole (the files a merge
    deleted on the worker's node go here too), each file replaced atomically, and the
    checkpoint it replaces kept as checkpoint.prev.pt (what a damaged newest one falls back
    to). The run's lock file, held by this driver, stays."""
    import shutil

    from mbpaac.run.metricstore import FOLDER
    from mbpaac.run.train import CHECKPOINT, PREVIOUS

    run_dir.mkdir(parents=True, exist_ok=True)
    for stale in run_dir.parent.glob(f".{run_dir.name}.unpack-*"):
        shutil.rmtree(stale, ignore_errors=True)
    aside = run_dir / f".{FOLDER}.old"
    if aside.exists() and not (run_dir / FOLDER).exists():  # a kill inside the swap below
        os.rename(aside, run_dir / FOLDER)
    tmp = Path(tempfile.mkdtemp(prefix=f".{run_dir.name}.unpack-", dir=run_dir.parent))
    try:
        with tarfile.open(fileobj=io.BytesIO(blob), mode="r:gz") as tar:
            tar.extractall(tmp, filter="data")
        if (tmp / CHECKPOINT).exists() and (run_dir / CHECKPOINT).exists():
            os.replace(run_dir / CHECKPOINT, run_dir / PREVIOUS)
        if (tmp / FOLDER).is_dir():
            shutil.rmtree(aside, ignore_errors=True)
            if (run_dir / FOLDER).exists():
                os.rename(run_dir / FOLDER, aside)
            os.rename(tmp / FOLDER, run_dir / FOLDER)
            shutil.rmtree(aside, ignore_errors=True)
        for f in sorted(tmp.rglob("*")):
            if f.is_file():
                dest = run_dir / f.relative_to(tmp)
                dest.parent.mkdir(parents=True, exist_ok=True)
                os.replace(f, dest)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def hide_gpus_unless_asked(gpus: float, environ=os.environ) -> None:
    """A task that asked for no GPU sees none: Ray does not blank CUDA_VISIBLE_DEVICES for
    such tasks, so with device=auto every one of them would land on GPU 0, unaccounted.
    (A task given GPUs keeps the devices Ray assigned it.)"""
    if not gpus:
        environ["CUDA_VISIBLE_DEVICES"] = ""


def _remote_run(experiment: str, spec: RunSpec, sink, threads: int,
                gpus: float = 0) -> tuple[str, bytes]:
    """Body of the Ray task: train in scratch space, ship checkpoints and the result home."""
    hide_gpus_unless_asked(gpus)  # before torch first looks for CUDA in this task
    import ray

    from mbpaac.study.launch import execute

    blob = ray.get(sink.latest.remote(spec.key))
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / spec.dirname
        if blob:
            unpack(blob, run_dir)
        hook = lambda d: ray.get(sink.store.remote(spec.key, pack(d)))  # noqa: E731
        _, status, _ = execute(experiment, spec, str(run_dir), threads, on_checkpoint=[hook])
        return status, pack(run_dir)


class CheckpointSink:
    """Driver-side home of each run's newest checkpointed run directory (a Ray actor: see
    launch_ray). It runs on the driver's node and unpacks every checkpoint into results/ as
    it arrives, so a driver that dies mid-study (SIGKILL included) leaves each run's last
    checkpoint behind. It holds no checkpoint in memory (50 paper runs' would be tens of GB):
    `latest` packs the run directory from disk when a (retried) task asks for it."""

    def __init__(self, homes: dict[str, str]):
        self.homes = homes

    def store(self, key: str, blob: bytes) -> None:
        unpack(blob, Path(self.homes[key]))

    def latest(self, key: str) -> bytes | None:
        home = Path(self.homes[key])
        return pack(home) if home.exists() else None


RAY_RECORD = Path(tempfile.gettempdir()) / "ray" / "ray_current_cluster"  # `ray start`'s


def _recorded_cluster(timeout_s: float = 1.0) -> str | None:
    """The address `ray start --head` recorded on this machine, if a GCS answers there
    within `timeout_s` (a record a dead cluster left, or one in another network namespace,
    would have ray.init wait a minute or more before it gives up)."""
    import socket

    try:
        address = RAY_RECORD.read_text().strip()
        host, port = address.rsplit(":", 1)
        with socket.create_connection((host, int(port)), timeout=timeout_s):
            return address
    except (OSError, ValueError):
        return None


def _connect() -> bool:
    """Join RAY_ADDRESS's cluster, or the one `ray start --head` recorded on this machine
    (attached as it is: its resources are its own, so none are passed), or else start one
    on this machine (address "local", stopped by a reaper even if this driver is SIGKILLed).
    True where this driver started Ray (and so shuts it down)."""
    import ray

    if ray.is_initialized():
        return False
    quiet = dict(include_dashboard=False, log_to_driver=False)
    address = os.environ.get("RAY_ADDRESS")
    if address:
        ray.init(address=address, **quiet)
        return True
    recorded = _recorded_cluster()
    if recorded:
        try:
            ray.init(address=recorded, **quiet)
            print(f"ray: attached to the cluster `ray start` recorded in {RAY_RECORD} "
                  f"({recorded})", file=sys.stderr)
            return True
        except ConnectionError as e:
            print(f"ray: {recorded} ({RAY_RECORD}) did not take this driver ({e}); starting "
                  "a cluster here", file=sys.stderr)
    ray.init(address="local", num_cpus=usable_cores(), resources={SLOT: usable_cores()},
             **quiet)
    from mbpaac.study import ray_reaper

    ray_reaper.start(os.getpid())
    return True


def _lease(todo: list[RunSpec], results: Path, share: bool) -> tuple[dict, dict[str, str]]:
    """The driver's lease on each run it sends out: the run directory's lock (and, with
    `share`, its key's, results/.keys/<key>), held by this driver until the run's task is
    done. A second driver, a local `study run` and `study status` see the run owned by this
    driver's PID, as they see a local run (plan: SKIP), and never train it beside it.
    Returns ({key: the locks held}, {name: SKIPPED ... for runs another process holds})."""
    from mbpaac.run.rundir import LockBusy, RunDirError, RunLock, owner
    from mbpaac.study.launch import key_lock
    from mbpaac.study.plan import SKIPPED

    held, skipped = {}, {}
    for s in todo:
        locks = []
        try:
            if share:
                locks.append(key_lock(results, s.key))
            locks.append(RunLock(run_dir_of(s, results)).acquire())
        except LockBusy:
            for lock in locks:
                lock.release()
            pid = owner(run_dir_of(s, results))
            skipped[s.name] = (f"{SKIPPED} (in use by PID {pid})" if pid else
                               f"{SKIPPED} (the same config is training for another study)")
            continue
        except RunDirError as e:  # a symlink on the lock path: refused, and said so
            for lock in locks:
                lock.release()
            skipped[s.name] = f"FAILED ({e})"
            continue
        held[s.key] = locks
    return held, skipped


def _release(held: dict, key: str) -> None:
    for lock in held.pop(key, ()):
        lock.release()


def _collect(refs: dict, sink, results: Path, bar, held: dict) -> dict[str, str]:
    """Each task's status as it finishes, its run directory unpacked into results/ and its
    lease let go; a task that failed for good after its retries leaves the last checkpoint
    that reached the sink."""
    import ray

    out, remaining = {}, list(refs)
    while remaining:
        ready, remaining = ray.wait(remaining, num_returns=1)
        spec = refs[ready[0]]
        try:
            status, blob = ray.get(ready[0])
            unpack(blob, run_dir_of(spec, results))
        except Exception as e:
            status = f"FAILED (ray: {e.__class__.__name__}: {e})"
            blob = ray.get(sink.latest.remote(spec.key))
            if blob:  # keep the last checkpoint that reached us, for a later resume
                unpack(blob, run_dir_of(spec, results))
        _release(held, spec.key)
        out[spec.name] = status
        bar.update(int(status != "INTERRUPTED"))  # a stopped run is not one of the runs done
    return out


def launch_ray(experiment: str, runs: list[RunSpec], results: Path, cpus_per_run: int = 1,
               gpus_per_run: float = 0, max_retries: int = 3,
               planned: list | None = None, share: bool = True) -> dict[str, str]:
    """`launch_local`'s contract on a Ray cluster (`planned`: the runs' plan made already;
    `share`: one config trained once across studies, its key's lock held, as locally)."""
    import ray
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    planned = plan(runs, results, reuse=False) if planned is None else planned
    todo, problems = to_train(planned)
    for p in problems:
        print(f"warning: {p}; treated as not done (left in place)", file=sys.stderr)
    out = {p.spec.name: p.outcome for p in planned if p.action != TRAIN}
    held, skipped = _lease(todo, Path(results), share)
    out.update(skipped)
    todo = [s for s in todo if s.key in held]
    if not todo:
        return out
    try:
        started_here = _connect()
    except BaseException:
        for key in list(held):
            _release(held, key)
        raise
    # SIGTERM (a scheduler's stop) becomes KeyboardInterrupt: the finally below shuts the
    # cluster this driver started down on every exit it can catch
    old_term = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        homes = {s.key: str(run_dir_of(s, results).resolve()) for s in todo}
        here = NodeAffinitySchedulingStrategy(ray.get_runtime_context().get_node_id(), soft=False)
        # the sink keeps nothing but `homes`: restarted after a crash, it is whole again
        sink = ray.remote(CheckpointSink).options(num_cpus=0, scheduling_strategy=here,
                                                  max_restarts=3, max_task_retries=3)
        sink = sink.remote(homes)
        slots = {SLOT: cpus_per_run} if ray.cluster_resources().get(SLOT) else {}
        if not slots:
            print(f"warning: the cluster's nodes hold no {SLOT!r} resource, so a run blocked "
                  "handing a checkpoint over lends its CPUs to the next queued run (two runs "
                  f"on one run's cores); start each node with --resources='{{\"{SLOT}\": "
                  "<its cores>}' (docs/scaling.md)", file=sys.stderr)
        task = ray.remote(num_cpus=cpus_per_run, num_gpus=gpus_per_run, resources=slots,
                          max_retries=max_retries, retry_exceptions=False)(_remote_run)
        threads = max(1, int(cpus_per_run))
        refs = {task.remote(experiment, s, sink, threads, gpus_per_run): s for s in todo}
        with tqdm(total=len(runs), initial=len(runs) - len(todo), unit="run",
                  desc="study (ray)") as bar:
            out.update(_collect(refs, sink, results, bar, held))
    finally:
        for key in list(held):   # runs still out (a stop, an error): the lease goes too
            _release(held, key)
        signal.signal(signal.SIGTERM, old_term)
        if started_here:
            ray.shutdown()
    return out


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")
