"""Where runs execute: the `local` process pool, or a Ray cluster (`ray`).

What to run comes from `spec.expand`; a launcher only executes RunSpecs. Runs whose directory
holds a COMPLETED record are skipped; any other existing run resumes from its checkpoint.
"""
from __future__ import annotations

import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from tqdm import tqdm

from mbpaac.study.spec import RunSpec, experiments
from mbpaac.study.status import run_status

RESULTS = Path("results")


def run_dir_of(spec: RunSpec, results: Path = RESULTS) -> Path:
    return Path(results) / spec.study / spec.scale / spec.dirname


def execute(experiment: str, spec: RunSpec, run_dir: str, threads: int) -> tuple[str, str, float]:
    """Run one spec in this process (a pool worker): returns (name, status, seconds)."""
    os.environ["MBPAAC_PROGRESS"] = "0"
    os.environ["MBPAAC_THREADS"] = str(threads)
    import logging

    import torch

    logging.getLogger("mbpaac").setLevel(logging.WARNING)
    logging.getLogger("appendix_c").setLevel(logging.WARNING)
    torch.set_num_threads(threads)
    updates = dict(spec.updates)
    if experiment == "atari":
        updates.setdefault("torch_threads", threads)
        updates.setdefault("env_threads", threads)
    t0 = time.perf_counter()
    _, run = experiments()[experiment]
    try:
        result = run(updates, run_dir)
        status = result.status
    except Exception as e:  # the run's own directory records FAILED and the trace
        status = f"FAILED ({e.__class__.__name__}: {e})"
    return spec.name, status, time.perf_counter() - t0


def pending(runs: list[RunSpec], results: Path = RESULTS) -> tuple[list[RunSpec], list[str]]:
    """Runs still to do, and the corrupt run directories found (reported, kept, redone)."""
    todo, problems = [], []
    for spec in runs:
        status, problem = run_status(run_dir_of(spec, results))
        if problem:
            problems.append(problem)
        if status != "COMPLETED":
            todo.append(spec)
    return todo, problems


def launch_local(experiment: str, runs: list[RunSpec], results: Path = RESULTS,
                 workers: int | None = None) -> dict[str, str]:
    """Run every pending spec in a process pool sized to the cores; one tqdm bar for all."""
    todo, problems = pending(runs, results)
    for p in problems:
        print(f"warning: {p}; treated as not done (left in place)", file=sys.stderr)
    cores = os.cpu_count() or 1
    workers = max(1, min(workers or cores, len(todo) or 1, cores))
    threads = max(1, cores // workers)
    out = {r.name: "COMPLETED (skipped)" for r in runs if r not in todo}
    if not todo:
        return out
    bar = tqdm(total=len(runs), initial=len(runs) - len(todo), unit="run", desc="study",
               dynamic_ncols=True)
    if workers == 1:
        for spec in todo:
            name, status, _ = execute(experiment, spec, str(run_dir_of(spec, results)), threads)
            out[name] = status
            bar.update(1)
    else:
        import multiprocessing as mp

        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
            futures = [pool.submit(execute, experiment, s, str(run_dir_of(s, results)), threads)
                       for s in todo]
            for fut in as_completed(futures):
                name, status, _ = fut.result()
                out[name] = status
                bar.update(1)
    bar.close()
    return out
