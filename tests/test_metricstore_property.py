"""A property of the metric store under faults: random sequences of kills (at any file
operation: before or after a rename or delete), resumes (from the checkpoint, or from the one
before it, as after a damaged checkpoint.pt), copied and deleted files and rereads, on a tiny
run driven through the loop's own pieces (MetricStore, train.open_metrics, train.EpisodeLog).

Every sequence ends either with the unbroken run's points exactly, or with the run refused or
CORRUPT by a message naming its metrics folder's file; never whole-looking with other points,
also after a hand adds a shorter copy of the finished record or another run's record to it.
A sequence of kills and resumes alone (the folder as the store wrote it) always ends whole."""
import copy
import os
import pathlib
import shutil
import tempfile

import numpy as np
import pyarrow as pa
import pyarrow.compute  # noqa: F401  (pa.compute)
import pytest

from mbpaac.run import metricstore
from mbpaac.run.metricstore import MetricsDamaged, MetricStore
from mbpaac.run.train import EpisodeLog, TrainingError, open_metrics

ROLLOUT, WINDOW, CHECKPOINT, TOTAL = 20, 100, 260, 1200  # agent steps (checkpoints between
# windows: episodes pending at a checkpoint are logged after it)
SEQUENCES = 200
KEY = "0123456789"  # the run's key, in every file its store writes


class Killed(BaseException):
    """SIGKILL: the process is gone mid-operation (no handler runs)."""


class Faults:
    """Counts the file operations of one process lifetime and kills it at the chosen one."""

    def __init__(self):
        self.ops, self.kill_at, self.after = 0, None, False

    def tick(self, do):
        self.ops += 1
        if self.ops == self.kill_at and not self.after:
            raise Killed
        out = do()
        if self.ops == self.kill_at:
            raise Killed
        return out


def _episodes(step: int) -> list[tuple[int, float, int]]:
    """The episodes that end at `step` (a pure function of it: a resumed run sees the same)."""
    out = [(0, float(step % 7), step % 13)] if step % 60 == 0 else []
    return out + [(1, 3.0, 9), (2, 3.0, 9)] if step % 100 == 40 else out  # two at one step


def _life(run: pathlib.Path, disk: dict, faults: Faults, rng, mutate: float) -> str:
    """One process: resume from disk['ckpt'] (or start), train to the end; 'done'."""
    state = copy.deepcopy(disk.get("ckpt"))
    log = EpisodeLog(cap=10**6, rng=np.random.default_rng(0))
    if state is None:  # no checkpoint: the loop starts over (train.restore)
        metricstore.clear(run)
        step, store = 0, MetricStore(run, KEY)
    else:
        log.load(state["episodes"])
        step = state["step"]
        store = open_metrics(run, step, log.pending_points(), state["metrics"], KEY)

    def save():
        store.checkpoint(step)
        new = {"step": step, "episodes": copy.deepcopy(log.state()), "metrics": store.manifest()}
        faults.tick(lambda: disk.update(prev=disk.get("ckpt"), ckpt=new))

    if step < TOTAL:
        while step < TOTAL:
            step += ROLLOUT
            log.add(step, _episodes(step))
            if step % WINDOW == 0:
                store.log("losses/v", step * 0.5, step)
                log.flush(store.log, step)
                store.flush(step)
                if rng.random() < mutate:
                    _mutate(run, rng)
                if rng.random() < 0.2:  # a reader (status, report) in between
                    metricstore.problem(run)
            if step % CHECKPOINT == 0:
                save()
        log.flush(store.log, step)
        save()
    store.finish(step)
    return "done"


MUTATED: set[pathlib.Path] = set()  # the runs a hand has touched


def _mutate(run: pathlib.Path, rng) -> None:
    """A hand at the folder: a file copied under another seq, or deleted."""
    live = metricstore.parts(run)
    if not live:
        return
    MUTATED.add(run)
    part = live[rng.integers(len(live))]
    if rng.random() < 0.5:
        part.path.unlink()
        return
    seq = int(rng.choice([part.seq, max(0, part.seq - 1), part.seq + 1, part.seq + 40]))
    through = part.through + int(rng.choice([0, 1]))
    dest = metricstore.Part.named(part.path.parent, part.kind, seq, through).path
    if dest != part.path:
        shutil.copyfile(part.path, dest)


def _points(run: pathlib.Path) -> pa.Table:
    return metricstore.read(run).sort_by([("key", "ascending"), ("step", "ascending"),
                                          ("value", "ascending")])


def _sequence(root: pathlib.Path, seed: int, monkeypatch) -> tuple[str, str]:
    """(outcome, message): 'whole', 'corrupt' or 'refused'."""
    rng = np.random.default_rng(seed)
    run, disk = root / f"run{seed}", {}
    faults = Faults()
    real_replace, real_unlink = os.replace, pathlib.Path.unlink
    monkeypatch.setattr(os, "replace", lambda a, b: faults.tick(lambda: real_replace(a, b)))
    monkeypatch.setattr(pathlib.Path, "unlink",
                        lambda self, missing_ok=False: faults.tick(
                            lambda: real_unlink(self, missing_ok=missing_ok)))
    mutate = 0.04 if rng.random() < 0.5 else 0.0
    failures = 0
    try:
        for life in range(30):
            faults.ops = 0
            faults.kill_at = int(rng.integers(1, 60)) if life < 5 and rng.random() < 0.7 else None
            faults.after = bool(rng.random() < 0.5)
            if disk.get("prev") is not None and rng.random() < 0.15:
                disk["ckpt"] = disk["prev"]   # checkpoint.pt unreadable: the one before it
            try:
                _life(run, disk, faults, rng, mutate if life < 5 else 0.0)
                break
            except Killed:
                continue
            except TrainingError as e:   # the resume refuses the folder
                return "refused", str(e)
            except MetricsDamaged as e:  # the live run stops (FAILED); a rerun resumes it
                failures += 1
                if failures > 3:
                    return "refused", str(e)
        else:
            raise AssertionError(f"seed {seed}: never finished")
    finally:
        monkeypatch.setattr(os, "replace", real_replace)
        monkeypatch.setattr(pathlib.Path, "unlink", real_unlink)
    if rng.random() < 0.3:
        _hand_after(run, rng)
    why = (metricstore.problem(run) or metricstore.completed_problem(run, TOTAL, KEY)
           or (None if metricstore.parts(run) else "no metrics record"))
    return ("corrupt", why) if why else ("whole", "")


def _hand_after(run: pathlib.Path, rng) -> None:
    """A hand at a finished run (as status and the report read it): a shorter copy of its
    record, or another run's record (its values other), under a newer, the same or an older
    seq."""
    live = metricstore.parts(run)
    if not live:
        return
    MUTATED.add(run)
    mine = metricstore.read(run)
    seq = max(p.seq for p in live) + int(rng.choice([-1, 0, 1, 5]))
    if rng.random() < 0.5:   # a shorter copy of its own record
        upto = int(rng.integers(1, TOTAL // WINDOW)) * WINDOW
        table, key = mine.filter(pa.compute.less_equal(mine["step"], upto)), KEY
    else:                     # another run's record (the same steps, other values, its key)
        table, key = mine.set_column(2, "value", pa.compute.add(mine["value"], 1.0)), "other0000"
    metricstore.write_record(run, table, seq=max(seq, 0), key=key)


@pytest.fixture
def fast_root(tmp_path):
    shm = pathlib.Path("/dev/shm")
    root = pathlib.Path(tempfile.mkdtemp(dir=shm)) if shm.is_dir() else tmp_path
    yield root
    if root != tmp_path:
        shutil.rmtree(root, ignore_errors=True)


def test_kills_resumes_copies_and_deletes_end_whole_or_named_never_wrong(fast_root,
                                                                        monkeypatch):
    reference = fast_root / "reference"
    _life(reference, {}, Faults(), np.random.default_rng(0), 0.0)
    want = _points(reference)
    assert want.num_rows > 0 and metricstore.problem(reference) is None
    outcomes = {"whole": 0, "corrupt": 0, "refused": 0}
    for seed in range(SEQUENCES):
        outcome, why = _sequence(fast_root, seed, monkeypatch)
        outcomes[outcome] += 1
        run = fast_root / f"run{seed}"
        if outcome == "whole":
            assert _points(run).equals(want), f"seed {seed}: whole-looking, other points"
        else:
            assert str(run / metricstore.FOLDER) in why, f"seed {seed}: {why}"
            assert run in MUTATED, f"seed {seed}: kills and resumes alone ended {outcome}: {why}"
        shutil.rmtree(run)
    # not a vacuous property: faults of both kinds happened and both endings were reached
    assert outcomes["whole"] >= SEQUENCES // 2, outcomes
    assert outcomes["corrupt"] + outcomes["refused"] >= 5, outcomes
