"""Where runs execute: the `local` process pool, or a Ray cluster (`ray`).

What to run comes from `spec.expand`; a launcher only executes RunSpecs. Runs whose directory
holds a COMPLETED record are skipped, and so are runs another live process owns (the run
directory's lock); any other existing run resumes from its checkpoint.

Interrupts: Ctrl-C or SIGTERM stops the runs in flight at their next update (each
checkpoints and records INTERRUPTED), starts no queued run, and exits 130. Pool workers
watch their parent and stop the same way if it dies (SIGKILL included): no orphans.
"""
from __future__ import annotations

import os
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from pathlib import Path

from tqdm import tqdm

from mbpaac.config import usable_cores
from mbpaac.run.rundir import LockBusy, RunDirError, RunLock
from mbpaac.run.runtime import Runtime, StopRequest
from mbpaac.study.spec import RunSpec, experiments, run_dir_of
from mbpaac.run.status import steps_reached
from mbpaac.study.plan import SKIPPED, TRAIN, plan, to_train

RESULTS = Path("results")
NOT_STARTED = "NOT STARTED (interrupted)"
_stopping = threading.Event()  # in a pool worker: the study is being stopped
_STOP = StopRequest()          # in a pool worker: the stop request of the run it trains
_busy = threading.Event()      # in a pool worker: a run is in flight


_FROM_ENV = object()


def gpu_slots(gpus: list[str], runs_per_gpu: int, visible=_FROM_ENV) -> list[str]:
    """One CUDA_VISIBLE_DEVICES value per worker: ['0', '1'] x 2 -> ['0', '0', '1', '1'].
    `--gpus` indexes the GPUs this process may see: under a scheduler that set
    CUDA_VISIBLE_DEVICES=4,5 (`visible`, the environment's by default; None: unset, every GPU
    by its own index), 0,1 are 4 and 5."""
    if runs_per_gpu < 1:
        raise ValueError(f"--runs-per-gpu must be >= 1, got {runs_per_gpu}")
    if not gpus or any(not g.strip().isdigit() for g in gpus):
        raise ValueError(f"--gpus takes GPU indices like 0,1; got {','.join(gpus)!r}")
    visible = os.environ.get("CUDA_VISIBLE_DEVICES") if visible is _FROM_ENV else visible
    seen = None if visible is None else [v.strip() for v in visible.split(",") if v.strip()]
    picked = []
    for g in gpus:
        i = int(g.strip())
        if seen is not None and i >= len(seen):
            raise ValueError(f"--gpus {','.join(gpus)}: GPU {i} is not among the "
                             f"{len(seen)} this process sees (CUDA_VISIBLE_DEVICES={visible})")
        picked.append(seen[i] if seen is not None else g.strip())
    return [g for g in picked for _ in range(runs_per_gpu)]


SLOT_WAIT_S = 120.0


def _draw_slot(slots) -> str:
    """The next free slot. The pool starts one worker per slot, so one is always there; the
    wait is for the queue's lock, which a worker starting beside this one may hold (a
    non-blocking get raised Empty then, and broke the pool)."""
    import queue

    try:
        return slots.get(timeout=SLOT_WAIT_S)
    except queue.Empty:
        raise RuntimeError(f"pool worker {os.getpid()}: no GPU slot within {SLOT_WAIT_S:.0f} s "
                           "(more workers than --gpus x --runs-per-gpu slots)") from None


def _take_slot(slots) -> None:
    """Pool worker, before torch is imported: see only the GPU of the slot it drew."""
    if slots is not None:
        os.environ["CUDA_VISIBLE_DEVICES"] = _draw_slot(slots)


def _request_stop(signum, frame=None) -> None:
    """Stop the study: no further run starts, and a run starting up stops as soon as it can
    (the run's StopRequest, handed to it in its Runtime, holds the request until its
    start-up is done)."""
    _stopping.set()
    _STOP.request(signum)


def _worker_init(parent: int, slots=None) -> None:
    """Pool worker: SIGTERM / a dead parent stop it; Ctrl-C reaches the run in flight only."""
    _take_slot(slots)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the run's own handler takes it while training

    signal.signal(signal.SIGTERM, _request_stop)

    def watch():
        while os.getppid() == parent:
            time.sleep(0.5)
        _stopping.set()
        os.kill(os.getpid(), signal.SIGTERM)  # a run in flight checkpoints and stops ...
        while _busy.is_set():
            time.sleep(0.2)
        os._exit(0)                           # ... then the orphaned worker goes too

    threading.Thread(target=watch, daemon=True, name="parent-watch").start()


KEYS = ".keys"  # results/.keys/<run key>/.lock: held by whichever process trains that config


def key_lock(results: Path, key: str) -> RunLock:
    """Take the lock of one config across studies (results/.keys/<key>), held by whichever
    process trains it: a local `study run` (execute) and a Ray driver (its lease) alike.
    Raises LockBusy when another process holds it, RunDirError on a symlinked lock path."""
    return RunLock(Path(results) / KEYS / key, root=Path(results)).acquire()


def execute(experiment: str, spec: RunSpec, run_dir: str, threads: int,
            shared: Path | None = None, on_checkpoint=()) -> tuple[str, str, float]:
    """Run one spec in this process (a pool worker): returns (name, status, seconds).

    shared: the results/ whose studies share runs. One config is then trained once (its
    key's lock, taken before the run's own): a study that meets the key locked by another
    process skips the run, one that takes the lock and finds the config COMPLETED elsewhere
    meanwhile copies it in. None (`--no-reuse`, a Ray task's scratch dir) trains regardless."""
    # no bar per run (the study has its own), and a study redoes what it cannot trust
    runtime = Runtime(progress=False, threads=threads, redo_corrupt=True,
                      on_checkpoint=tuple(on_checkpoint), stop=_STOP)
    import logging

    import torch

    logging.getLogger("mbpaac").setLevel(logging.WARNING)
    logging.getLogger("appendix_c").setLevel(logging.WARNING)
    torch.set_num_threads(threads)
    cfg = dict(spec.config)  # resolved once, by the study's expand; handed down as it is
    kind = experiments()[experiment]
    if kind.agents:  # the launcher's threads, unless the study sets its own
        cfg.update({k: threads for k in ("torch_threads", "env_threads") if k not in spec.updates})
    t0 = time.perf_counter()
    if _stopping.is_set():
        return spec.name, NOT_STARTED, 0.0
    run = kind.run
    lock = None
    if shared is not None:
        results = Path(shared)
        try:
            lock = key_lock(results, spec.key)
        except LockBusy:
            return spec.name, f"{SKIPPED} (the same config is training for another study)", 0.0
        except RunDirError as e:  # a symlink on the lock path: refused, and said so
            return spec.name, f"FAILED ({e})", 0.0
        if not Path(run_dir).exists():
            from mbpaac.study.reuse import reuse_completed

            if reuse_completed([spec], results):  # COMPLETED by another study meanwhile
                lock.release()
                return spec.name, "COMPLETED", 0.0
    _busy.set()
    try:
        result = run(cfg, run_dir, runtime)
        status = result.status
    except KeyboardInterrupt:  # SIGTERM / Ctrl-C: checkpointed, INTERRUPTED on disk
        _stopping.set()
        status = "INTERRUPTED"
    except Exception as e:  # the run's own directory records FAILED and the trace
        status = f"FAILED ({e.__class__.__name__}: {e})"
    finally:
        _busy.clear()
        if lock is not None:
            lock.release()
    return spec.name, status, time.perf_counter() - t0


def pending(runs: list[RunSpec], results: Path = RESULTS) -> tuple[list[RunSpec], list[str]]:
    """Runs still to do here, and the warnings about the others (`plan.to_train`)."""
    return to_train(plan(runs, results, reuse=False))


def launch_local(experiment: str, runs: list[RunSpec], results: Path = RESULTS,
                 workers: int | None = None, gpus: list[str] | None = None,
                 runs_per_gpu: int = 1, share: bool = True,
                 threads: int | None = None, planned: list | None = None) -> dict[str, str]:
    """Run every pending spec in a process pool sized to the cores (or, with `gpus`, one
    worker per GPU slot: each sees its GPU alone through CUDA_VISIBLE_DEVICES); a runs bar
    over an agent-steps bar (`steps_bar`).
    threads: torch and env threads a run (default: the cores shared among the workers; give
    fewer where other work holds cores, or runs oversubscribe them).
    planned: the runs' plan made already (`plan.plan`, as the study command makes it once);
    without it the launcher plans them itself."""
    planned = plan(runs, results, reuse=False) if planned is None else planned
    todo, problems = to_train(planned)
    for p in problems:
        print(f"warning: {p}" + ("" if "skipped" in p else "; treated as not done (left in place)"),
              file=sys.stderr)
    cores = usable_cores()
    slots = gpu_slots(gpus, runs_per_gpu) if gpus else None
    if slots:
        workers = len(slots)
    else:
        workers = max(1, min(workers or cores, len(todo) or 1, cores))
    threads = threads or max(1, cores // workers)
    out = {p.spec.name: p.outcome for p in planned if p.action != TRAIN}
    if not todo:
        return out
    bar = tqdm(total=len(runs), initial=len(runs) - len(todo), unit="run", desc="study",
               dynamic_ncols=True)
    try:
        with steps_bar(todo, results):
            if workers == 1 and not slots:
                _run_inline(experiment, todo, results, threads, out, bar,
                            results if share else None)
            else:
                _run_pool(experiment, todo, results, workers, threads, out, bar, slots,
                          results if share else None)
    finally:
        bar.close()
    return out


@contextmanager
def steps_bar(todo: list[RunSpec], results: Path, every: float = 5.0):
    """The agent steps of every run to do, as one bar under the runs bar, read from the names
    of the runs' metrics files every `every` s and once more at the end (inline runs and pool
    workers alike: a run's own bar is off under a study). The bar starts at the steps already
    done by runs it resumes, so its rate and time left count only the steps this launch
    trains."""
    dirs = [run_dir_of(s, results) for s in todo]
    total = sum(s.config.get("total_steps", s.config.get("steps", 0)) for s in todo)
    bar = tqdm(total=total, initial=sum(map(steps_reached, dirs)), unit="step",
               unit_scale=True, desc="agent steps", dynamic_ncols=True, position=1, leave=False)
    done = threading.Event()

    def update():
        bar.update(sum(map(steps_reached, dirs)) - bar.n)  # not bar.n = : the rate sees these
        bar.refresh()  # drawn each time (update draws only past its mininterval)

    def watch():
        while not done.wait(every):
            update()

    watcher = threading.Thread(target=watch, daemon=True, name="steps-bar")
    watcher.start()
    try:
        yield bar
    finally:
        done.set()
        watcher.join()
        update()
        bar.close()


def _run_inline(experiment, todo, results, threads, out, bar, shared=None) -> None:
    """One run at a time in this process: the run's own SIGINT/SIGTERM handler stops it."""
    old = signal.signal(signal.SIGTERM, _request_stop)
    try:
        for spec in todo:
            name, status, _ = execute(experiment, spec, str(run_dir_of(spec, results)), threads,
                                      shared)
            out[name] = status
            bar.update(int(status != "INTERRUPTED"))  # a stopped run is not one of the runs done
            if status == "INTERRUPTED" or _stopping.is_set():
                break
    finally:
        signal.signal(signal.SIGTERM, old)
    for spec in todo:
        out.setdefault(spec.name, NOT_STARTED)
    if _stopping.is_set():
        raise KeyboardInterrupt("study interrupted")


def _run_pool(experiment, todo, results, workers, threads, out, bar, slots=None,
              shared=None) -> None:
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    queue = None
    if slots:
        queue = ctx.Queue()
        for slot in slots:
            queue.put(slot)
    pool = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_worker_init,
                               initargs=(os.getpid(), queue))
    interrupted = False

    def stop(signum=None, frame=None):
        nonlocal interrupted
        interrupted = True
        for fut in futures:
            fut.cancel()  # queued runs never start
        for proc in list(pool._processes.values()):  # runs in flight checkpoint and stop
            if proc.is_alive():
                os.kill(proc.pid, signal.SIGTERM)

    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    futures = []
    try:
        futures = [pool.submit(execute, experiment, s, str(run_dir_of(s, results)), threads,
                               shared) for s in todo]
        for fut in as_completed(futures):
            if fut.cancelled():
                continue
            name, status, _ = fut.result()
            out[name] = status
            bar.update(int(status != "INTERRUPTED"))
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        pool.shutdown(wait=True, cancel_futures=True)
    for spec in todo:
        out.setdefault(spec.name, NOT_STARTED)
    if interrupted:
        raise KeyboardInterrupt("study interrupted")
