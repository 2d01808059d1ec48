"""The training loop: env -> rollout -> learner, with checkpoints and bounded logging.

`train(cfg, run_dir)` knows nothing of sacred; the experiment wraps it. It appends the run's
metric series to `<run>/metrics/` (mbpaac/run/metricstore.py). One
iteration collects t_max steps from n_envs games, computes n-step returns (plus the DDM's
curiosity bonus when `bonus != none`) and makes one PAAC update.
"""
from __future__ import annotations

import contextlib
import math
import os
import shutil
import signal
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import psutil
import torch
from tqdm import tqdm

from mbpaac.config import EVAL_SEED_OFFSET, PHASES, run_key, usable_cores
from mbpaac.run import checkpoint
from mbpaac.run.cpu import tune_allocator
from mbpaac.run.machine import torch_mismatch
from mbpaac.agent.envs import AtariVec, EnvHalves
from mbpaac.registry import BONUSES, NETWORKS
from mbpaac.agent.paac import PAAC, n_step_returns
from mbpaac.run import metricstore
from mbpaac.run.metricstore import MetricStore
from mbpaac.run.runtime import Interrupted, Runtime
from mbpaac.run.tracking import write_failed

CHECKPOINT = "checkpoint.pt"
PREVIOUS = "checkpoint.prev.pt"  # the one before, kept for when the newest cannot be read
POLICY = "policy.pt"  # the policy alone (weights + what rebuilds it): small, committed
LogFn = Callable[[str, float, int], None]


class PhaseClock:
    """Wall time of each named phase of the loop, logged as a fraction of the log window
    (`perf/frac_<phase>`): where the time goes, per run. `with clock.phase("env"):` charges
    what runs inside the block to that phase (Sample Factory's Timing); `other` is the rest of
    the window (logging, checkpoints, evaluations). On CUDA these are host times; the loss and
    bonus read-backs synchronise every rollout, so they stay close to device time."""

    PHASES = PHASES

    def __init__(self):
        self.spent = dict.fromkeys(self.PHASES, 0.0)

    @contextlib.contextmanager
    def phase(self, name: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.spent[name] += time.perf_counter() - t0

    def flush(self, log: LogFn, step: int, window_s: float) -> None:
        """Log the window of `window_s` seconds that ends now (the window of its sps)."""
        self.spent["other"] = max(0.0, window_s - sum(v for k, v in self.spent.items()
                                                      if k != "other"))
        for phase, spent in self.spent.items():
            log(f"perf/frac_{phase}", spent / window_s, step)
        self.spent = dict.fromkeys(self.PHASES, 0.0)


class TrainingError(RuntimeError):
    """The run cannot go on (e.g. a non-finite loss); the message names step and quantity."""




def pick_device(name: str) -> torch.device:
    if name == "auto":
        if torch.cuda.is_available():
            return torch.device("cuda")
        why = torch_mismatch()  # a GPU this torch cannot use: said, not silent
        if why:
            print(f"warning: {why}", flush=True)
        return torch.device("cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise TrainingError(f"device={name!r} asked for, but torch sees no CUDA device")
    return torch.device(name)


def seed_everything(seed: int) -> np.random.Generator:
    torch.manual_seed(seed)
    return np.random.default_rng(seed)


def _save(obj, tmp: Path) -> None:
    """torch.save to `tmp`; on any failure (a full disk) the partial file goes and the run
    stops with one line naming it (RecordWriteError)."""
    try:
        torch.save(obj, tmp)
    except Exception as e:
        tmp.unlink(missing_ok=True)
        raise write_failed(tmp, e) from None


def save_checkpoint(path: Path, state: dict) -> None:
    """Atomic: a crash mid-write leaves the previous checkpoint intact; the one before is
    kept as checkpoint.prev.pt. A kill between the two renames leaves the complete .tmp,
    which `load_checkpoint` takes as the newest."""
    tmp = path.with_suffix(".tmp")
    _save(state, tmp)
    if path.exists():
        os.replace(path, path.with_name(PREVIOUS))
    os.replace(tmp, path)


def save_policy(path: Path, net: torch.nn.Module, cfg: dict, n_actions: int, step: int) -> None:
    """policy.pt: the network's weights and the config that rebuilds it (no optimiser, no
    replay; the NIPS net is ~2.7 MB), written atomically beside every checkpoint."""
    from mbpaac.config import rom_id

    tmp = path.with_suffix(".tmp")
    _save({"net": {k: v.detach().cpu() for k, v in net.state_dict().items()},
           "config": dict(cfg), "n_actions": n_actions, "rom": rom_id(cfg["game"]),
           "step": step}, tmp)
    os.replace(tmp, path)


def load_checkpoint(run_dir: Path, device: torch.device,
                    redo_corrupt: bool = False) -> dict | None:
    """The newest readable checkpoint of run_dir, or None if there is none. An unreadable
    newest one is one clear error naming the file and what to do (redo_corrupt, as `study
    run` and `train --redo-corrupt` set it: fall back to checkpoint.prev.pt, or start over,
    with a warning)."""
    path, prev = run_dir / CHECKPOINT, run_dir / PREVIOUS
    if not path.exists():
        return _load_fallback(run_dir, device)
    try:
        return _load(path, device)
    except Exception as e:  # truncated, zeroed, or not a checkpoint at all
        what = f"{path}: unreadable checkpoint ({e.__class__.__name__})"
        fix = (f"delete it to resume from the previous checkpoint {prev.name}" if prev.exists()
               else "delete it (and the metrics folder) to restart the run from step 0")
        if not redo_corrupt:
            raise TrainingError(f"{what}; {fix} (or rerun with --redo-corrupt)") from None
        print(f"warning: {what}; " + ("resuming from " + prev.name if prev.exists()
                                      else "restarting from step 0"), flush=True)
        os.replace(path, path.with_suffix(".corrupt"))
        if prev.exists():
            os.replace(prev, path)
            return load_checkpoint(run_dir, device, redo_corrupt)
        folder = run_dir / metricstore.FOLDER
        if folder.exists():  # set aside, not deleted: the run restarts from step 0
            aside = folder.with_name(folder.name + ".corrupt")
            shutil.rmtree(aside, ignore_errors=True)
            os.replace(folder, aside)
        return None


RNG_STATES = frozenset({"torch_rng", "cuda_rng", "gen"})  # checkpoint entries that stay on CPU


def _load(path: Path, device: torch.device) -> dict:
    """A checkpoint read onto the CPU, then every tensor moved to `device` but the RNG
    states (RNG_STATES, at any depth): torch.set_rng_state, torch.cuda.set_rng_state_all and
    Generator.set_state take CPU byte tensors only, so a map_location of cuda made every
    resume on a GPU fail ("RNG state must be a torch.ByteTensor")."""
    def move(x, key=None):
        if key in RNG_STATES:
            return x
        if torch.is_tensor(x):
            return x.to(device)
        if isinstance(x, dict):
            return {k: move(v, k) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return type(x)(move(v) for v in x)
        return x

    state = torch.load(path, map_location="cpu", weights_only=False)
    return state if device.type == "cpu" else move(state)


def _load_fallback(run_dir: Path, device: torch.device) -> dict | None:
    """No checkpoint.pt: a kill between save_checkpoint's renames leaves the newest one
    complete as checkpoint.tmp, and checkpoint.prev.pt the one before (also what is left if
    checkpoint.pt was deleted). The newest that loads, with a line saying which; else None."""
    path = run_dir / CHECKPOINT
    for cand in (path.with_suffix(".tmp"), run_dir / PREVIOUS):
        if not cand.exists():
            continue
        try:
            state = _load(cand, device)
        except Exception:  # a .tmp cut short by the kill: not a checkpoint
            continue
        print(f"warning: {path} is missing; resuming from {cand.name} (step "
              f"{state['step']:,})", flush=True)
        if cand.suffix == ".tmp":
            os.replace(cand, path)
        return state
    return None


def open_metrics(run_dir: Path, step: int, pending=(), counted: dict | None = None,
                 key: str | None = None) -> MetricStore:
    """The run's metric store, cut to the points logged before the checkpoint at `step`
    (`pending`: points at steps <= `step` it had not logged yet, MetricStore.truncate), and
    checked against the folder that checkpoint counted (`counted`, MetricStore.manifest).
    A folder that breaks the store's rule, or differs from what the checkpoint counted, is
    refused: resuming it would end COMPLETED with a curve that is not the run's."""
    redo = "delete the run directory to redo the run (its curve cannot be made whole)"
    why = metricstore.problem(run_dir)
    if why:
        raise TrainingError(f"damaged metrics record ({why}); {redo}")
    store = MetricStore(run_dir, key)
    try:
        store.truncate(step, pending)
    except OSError as e:
        raise write_failed(run_dir / metricstore.FOLDER, e) from None
    why = metricstore.resume_problem(run_dir, counted, step)
    if why:
        raise TrainingError(f"metrics not those of the checkpoint ({why}); {redo}")
    return store


class HostToDevice:
    """numpy (N, ...) -> a device tensor: on CUDA through one pinned buffer with a
    non_blocking copy. Safe to reuse the buffer: the next env step waits for the action copy,
    which synchronises the stream after this copy was consumed. A half's rows (`rows`, the
    pipelined rollout) go through their own rows of the buffer, so one half's upload never
    overwrites the other's copy still in flight."""

    def __init__(self, shape: tuple, dtype: torch.dtype, device: torch.device):
        self.device = device
        self.pinned = (torch.empty(shape, dtype=dtype, pin_memory=True)
                       if device.type == "cuda" else None)

    def __call__(self, array: np.ndarray, out: torch.Tensor, rows: slice = slice(None)) -> None:
        src = torch.from_numpy(array)
        if self.pinned is None:
            out.copy_(src)
            return
        self.pinned[rows].copy_(src)
        out.copy_(self.pinned[rows], non_blocking=True)


@dataclass
class Uploads:
    """The env step's arrays on their way to the device, each through its own pinned buffer
    on CUDA (observations, rewards, dones: one non_blocking copy each, none from pageable
    memory); plain copies on a CPU."""
    obs: HostToDevice
    rewards: HostToDevice
    dones: HostToDevice

    @classmethod
    def for_run(cls, n_envs: int, device: torch.device) -> "Uploads":
        return cls(HostToDevice((n_envs, 4, 84, 84), torch.uint8, device),
                   HostToDevice((n_envs,), torch.float32, device),
                   HostToDevice((n_envs,), torch.bool, device))


class Rollout:
    """Preallocated storage for one rollout: obs (T+1, N, 4, 84, 84) uint8 and (T, N) rest."""

    def __init__(self, t_max: int, n_envs: int, device: torch.device):
        self.obs = torch.zeros((t_max + 1, n_envs, 4, 84, 84), dtype=torch.uint8, device=device)
        self.actions = torch.zeros((t_max, n_envs), dtype=torch.long, device=device)
        self.rewards = torch.zeros((t_max, n_envs), device=device)
        self.dones = torch.zeros((t_max, n_envs), dtype=torch.bool, device=device)
        # env_overlap: the next rollout's first actions, sent to the envs before the bonus
        # model's round (they become actions[0] when the next rollout starts)
        self.sent = torch.zeros(n_envs, dtype=torch.long, device=device)


def _gpu_stats(device: torch.device) -> dict[str, float]:
    if device.type != "cuda":
        return {}
    out = {"perf/gpu_mem_mb": torch.cuda.memory_allocated(device) / 2**20}
    try:
        out["perf/gpu_util"] = float(torch.cuda.utilization(device))
    except Exception:  # needs pynvml; memory alone is still logged
        pass
    return out


class EpisodeLog:
    """Buffers finished episodes and logs at most `cap` of them per window (uniform subsample)."""

    def __init__(self, cap: int, rng: np.random.Generator):
        self.cap, self.rng = cap, rng
        self.pending: list[tuple[int, float, int]] = []  # (step, return, length)
        self.recent = deque(maxlen=100)
        self.count = 0
        self.flushed_at: int | None = None  # the step of the last flush (each step once)

    def add(self, step: int, episodes: list[tuple[int, float, int]]) -> None:
        for _, ret, length in episodes:
            self.pending.append((step, ret, length))
            self.recent.append(ret)
            self.count += 1

    def flush(self, log: LogFn, step: int) -> None:
        if step == self.flushed_at and not self.pending:
            return  # the final flush right after the last window's: episode/count once a step
        chosen = self.pending
        if len(chosen) > self.cap:
            idx = np.sort(self.rng.choice(len(chosen), self.cap, replace=False))
            chosen = [chosen[i] for i in idx]
        for s, ret, length in chosen:
            log("episode/return", ret, s)
            log("episode/length", length, s)
        log("episode/count", self.count, step)
        self.pending, self.flushed_at = [], step

    def pending_points(self) -> list[tuple[str, int, float]]:
        """The (key, step, value) points the pending episodes will log."""
        return [(k, s, v) for s, ret, length in self.pending
                for k, v in (("episode/return", ret), ("episode/length", length))]

    def state(self) -> dict:
        return {"pending": self.pending, "recent": list(self.recent), "count": self.count,
                "flushed_at": self.flushed_at}

    def load(self, state: dict) -> None:
        self.pending = [tuple(p) for p in state["pending"]]
        self.recent.extend(state["recent"])
        self.count = state["count"]
        self.flushed_at = state.get("flushed_at")


@torch.no_grad()
def evaluate(net: torch.nn.Module, cfg: dict, device: torch.device, seed: int,
             stop=None, progress: bool | None = False) -> list[float]:
    """Raw returns of cfg['eval_episodes'] episodes, one per env, stochastic policy. With
    `stop` (the run's StopRequest), a SIGTERM or Ctrl-C ends it at the next step of the
    envs (Interrupted): the final evaluation is redone whole by the rerun. `progress`: a bar
    of the episodes done (None: only on a terminal, as the training bar)."""
    n = cfg["eval_episodes"]
    if n == 0:
        return []
    env = AtariVec(cfg, n_envs=n, seed=seed, max_frames=cfg["eval_max_frames"])
    obs = env.reset()
    returns: dict[int, float] = {}
    net.eval()
    bar = tqdm(total=n, disable=None if progress is None else not progress,
               desc="final evaluation", unit="episode", mininterval=2.0)
    try:
        while len(returns) < n:
            if stop is not None and stop.signal is not None:
                name = signal.Signals(stop.signal).name
                print(f"{name} during the final evaluation ({len(returns)}/{n} episodes): "
                      "stopped; rerun to redo the evaluation", flush=True)
                raise Interrupted(f"{name} during the final evaluation")
            logits, _ = net(torch.from_numpy(obs).to(device))
            actions = torch.multinomial(torch.softmax(logits, -1), 1).squeeze(1)
            obs, _, _ = env.step(actions.cpu().numpy())
            for i, ret, _ in env.pop_finished():
                if i not in returns:
                    returns[i] = ret
                    bar.update(1)
    finally:
        bar.close()
        env.close()
        net.train()
    return [returns[i] for i in range(n)]


TENSORBOARD = "tb"  # <run>/tb/: TensorBoard event files (live view; sacred's record is the truth)


class LiveScalars:
    """Every logged scalar also goes to TensorBoard (`<run>/tb`), and the DDM's samples as
    images. On resume from step S the writer purges the points after S that a killed run had
    written, so TensorBoard shows each step once."""

    def __init__(self, run_dir: Path, resumed_at: int | None):
        from torch.utils.tensorboard import SummaryWriter

        if resumed_at is None and (run_dir / TENSORBOARD).exists():  # a start from step 0
            shutil.rmtree(run_dir / TENSORBOARD)
        self.writer = SummaryWriter(str(run_dir / TENSORBOARD),
                                    purge_step=None if resumed_at is None else resumed_at + 1)

    def wrap(self, log: LogFn) -> LogFn:
        def both(key: str, value: float, step: int) -> None:
            log(key, value, step)
            self.writer.add_scalar(key, value, step)
        return both

    def images(self, tag: str, frames: np.ndarray, step: int) -> None:
        """frames (n, 84, 84) uint8."""
        self.writer.add_images(tag, frames[:, None], step, dataformats="NCHW")

    def flush(self) -> None:
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()


def train(cfg: dict, run_dir: Path, runtime: Runtime | None = None,
          flush: Callable[[], None] | None = None) -> dict:
    """Train one run to cfg['total_steps'], resuming from run_dir/checkpoint.pt if present.

    The metrics reach run_dir/metrics/ at every log window and before every checkpoint, so a
    checkpoint never runs ahead of them on disk; `flush` (the run record's heartbeat) is
    called right after."""
    flush = flush or (lambda: None)
    runtime = runtime or Runtime()
    with runtime.stop.installed() as stop:
        stop.check("during start-up")
        return _train(cfg, Path(run_dir), runtime, flush, stop)


def _train(cfg: dict, run_dir: Path, runtime: Runtime, record_flush, stop) -> dict:
    """build -> restore -> (collect -> update -> log window / evaluate / checkpoint)* ->
    finish -> final evaluation."""
    run = build(cfg, run_dir)
    restore(run, runtime, stop)
    # a run killed during its final evaluation resumes at total_steps: its last window and
    # checkpoint are on disk already, only the evaluation is left to do
    finished_before = run.resumed and run.step >= cfg["total_steps"]
    if run.resumed and not finished_before:  # the envs restart from a reset: each env's
        run.episodes_cut += cfg["n_envs"]      # episode in progress at the checkpoint is cut
        print(f"{cfg['n_envs']} episodes in progress at the checkpoint are cut (restarted "
              f"from a reset); {run.episodes_cut} cut in all", flush=True)
    stop.check("during start-up")
    roll, to_device = start_episodes(run)
    clock, window, due = PhaseClock(), Window(run.step), Schedule(cfg, run.step)
    off = None if runtime.progress is None else not runtime.progress  # None: a terminal's
    bar = tqdm(total=cfg["total_steps"], initial=run.step, disable=off, unit="step",
               unit_scale=True, dynamic_ncols=True, mininterval=2.0)
    # no terminal for the bar (train piped to a file): one line a log window instead
    lines = runtime.progress is None and bool(bar.disable)
    try:
        while run.step < cfg["total_steps"]:
            collect(run, roll, to_device, clock)
            stats = update(run, roll, clock)
            bar.update(cfg["t_max"] * cfg["n_envs"])
            if due("log", run.step):
                sps = window.log(run, stats, clock)
                flush(run, record_flush)
                recent = np.mean(run.episodes.recent) if run.episodes.recent else float("nan")
                bar.set_postfix(sps=f"{sps:,.0f}", ret100=f"{recent:.1f}", refresh=False)
                if lines:
                    ret = f"{recent:.1f}" if run.episodes.recent else "- (no episode ended)"
                    print(f"step {run.step:,}/{cfg['total_steps']:,}: {sps:,.0f} steps/s, "
                          f"last-100 return {ret}", flush=True)
            if due("eval", run.step):
                periodic_evaluation(run)
            if due("checkpoint", run.step):
                save(run, runtime, record_flush)
            if stop.signal is not None:
                save(run, runtime, record_flush)
                name = signal.Signals(stop.signal).name
                print(f"{name}: checkpointed at step {run.step:,} in {run_dir}; rerun to resume")
                raise Interrupted(f"{name} at step {run.step}")
        if not finished_before:
            run.episodes.flush(run.log, run.step)
            save(run, runtime, record_flush)
        run.store.finish(run.step)  # the whole run's series as one record file
    finally:
        bar.close()
        run.envs.close()
        run.live.close()
    return result(run, evaluate(run.net, cfg, run.device, seed=cfg["seed"] + 1_000_000,
                                stop=stop, progress=runtime.progress))


@dataclass
class Run:
    """One run's training state: what `build` makes and `restore` resumes."""
    cfg: dict
    run_dir: Path
    device: torch.device
    rng: np.random.Generator
    envs: AtariVec | EnvHalves    # EnvHalves: cfg env_overlap (the pipelined rollout)
    net: torch.nn.Module
    learner: PAAC
    bonus: object | None          # a Bonus (mbpaac/bonus/base.py), or None
    episodes: EpisodeLog
    step: int = 0
    resumed: bool = False
    key: str = ""                 # the run key (config.run_key): in every checkpoint and file
    episodes_cut: int = 0         # episodes in progress at a resume's checkpoint, never ended
    cuda_flags: dict | None = None  # the precision flags set on CUDA (cuda_flags)
    store: MetricStore | None = None
    live: LiveScalars | None = None
    log: LogFn | None = None      # into the metric store and TensorBoard


def cuda_flags(cfg: dict, device: torch.device) -> dict | None:
    """On CUDA, the precision flags set explicitly for the run (and kept in its result):
    ddm_precision = fp32 means fp32, so TF32 is off for convolutions (torch's own default
    turns it on there, on Ampere and newer) and for matmuls; otherwise TF32 is allowed for
    both. cudnn.benchmark is on: every shape of a run is fixed. None on a CPU."""
    if device.type != "cuda":
        return None
    tf32 = cfg["ddm_precision"] != "fp32"
    torch.backends.cudnn.allow_tf32 = tf32
    torch.backends.cuda.matmul.allow_tf32 = tf32
    torch.backends.cudnn.benchmark = True
    return {"tf32_conv": tf32, "tf32_matmul": tf32, "cudnn_benchmark": True}


def build(cfg: dict, run_dir: Path) -> Run:
    """The device, envs, network, learner and bonus of a run, from step 0."""
    run_dir.mkdir(parents=True, exist_ok=True)
    device = pick_device(cfg["device"])
    flags = cuda_flags(cfg, device)
    if device.type == "cpu":
        tune_allocator()  # large tensors from the heap, not fresh pages (mbpaac/run/cpu.py)
        torch.set_num_threads(cfg["torch_threads"] or usable_cores())
    rng = seed_everything(cfg["seed"])
    envs = EnvHalves(cfg) if cfg["env_overlap"] else AtariVec(cfg)
    net = NETWORKS[cfg["network"]](envs.n_actions, cfg["init"]).to(device)
    learner = PAAC(net, cfg)
    bonus = None
    if cfg["bonus"] != "none":  # the registry imports the bonus's module: PAAC pays nothing
        bonus = BONUSES[cfg["bonus"]](cfg, envs.n_actions, device, rng, run_dir)
    return Run(cfg, run_dir, device, rng, envs, net, learner, bonus,
               EpisodeLog(cfg["max_episodes_per_log"], rng), key=run_key(cfg), cuda_flags=flags)


def restore(run: Run, runtime: Runtime, stop) -> None:
    """Resume from the newest checkpoint (or start at step 0, dropping the points of a run
    that never checkpointed); open the metric store and TensorBoard at that step."""
    ckpt_path = run.run_dir / CHECKPOINT
    state = load_checkpoint(run.run_dir, run.device, runtime.redo_corrupt)
    if state is not None:
        try:  # the schema (run/checkpoint.py): an older version upgraded, a newer refused
            state = checkpoint.read(state, ckpt_path)
        except checkpoint.CheckpointVersionError as e:
            raise TrainingError(str(e)) from None
        _check_owner(state, run, ckpt_path)
        run.net.load_state_dict(state["net"])
        run.learner.optimizer.load_state_dict(state["optimizer"])
        torch.set_rng_state(state["torch_rng"])
        if run.device.type == "cuda" and state.get("cuda_rng") is not None:
            torch.cuda.set_rng_state_all(state["cuda_rng"])
        run.rng.bit_generator.state = state["np_rng"]
        run.episodes.load(state["episodes"])
        if run.bonus is not None:
            run.bonus.load_state_dict(state["bonus"])
        run.step, run.resumed = state["step"], True
        run.episodes_cut = int(state["episodes_cut"])
        # the episodes the checkpoint held pending are logged again: a record cut back to
        # this step must not keep the copy a later window logged (each point once)
        run.store = open_metrics(run.run_dir, run.step, run.episodes.pending_points(),
                                 state["metrics"], run.key)
        print(f"resumed from {ckpt_path} at step {run.step:,}")
    else:
        logged = metricstore.last_step(run.run_dir)
        if logged:
            print(f"warning: {run.run_dir} has no checkpoint; restarting from step 0 (its "
                  f"metrics up to step {logged:,} are dropped)", flush=True)
        metricstore.clear(run.run_dir)  # nothing is kept behind no checkpoint
        run.store = MetricStore(run.run_dir, run.key)
    run.live = LiveScalars(run.run_dir, run.step if run.resumed else None)
    run.log = run.live.wrap(run.store.log)
    if run.bonus is not None:  # TensorBoard's images; a stop cuts a DDM round short
        run.bonus.attach(on_sample=run.live.images,
                         stop_requested=lambda: stop.signal is not None)


def _check_owner(state: dict, run: Run, path: Path) -> None:
    """A checkpoint names the run it was written by (its run key): a resume from another
    run's (a copied checkpoint) is refused. One written before checkpoints named their run is
    accepted on the run directory's config.json, which the start compared already, once."""
    mine, theirs = run.key, state.get("run_key")
    if theirs is None:
        print(f"note: {path} was written before checkpoints named their run; resumed as "
              f"{mine}, the run its directory's config.json names", flush=True)
    elif theirs != mine:
        raise TrainingError(f"{path}: the checkpoint of run {theirs}, not of this run ({mine}): "
                            f"copied from another run? Delete it, {PREVIOUS} and the metrics "
                            "folder to restart this run from step 0")


def start_episodes(run: Run) -> tuple[Rollout, Uploads]:
    """A rollout buffer holding the first observations, and the observations' way to the
    device (a resumed run restarts its episodes from a seed derived from the step reached)."""
    cfg = run.cfg
    roll = Rollout(cfg["t_max"], cfg["n_envs"], run.device)
    to_device = Uploads.for_run(cfg["n_envs"], run.device)
    to_device.obs(run.envs.reset(seed=cfg["seed"] + run.step), roll.obs[0])
    if run.bonus is not None:
        run.bonus.begin(roll.obs[0])
    if cfg["env_overlap"] and run.step < cfg["total_steps"]:
        send_first(run, roll, roll.obs[0])
    return roll, to_device


def send_first(run: Run, roll: Rollout, obs: torch.Tensor) -> None:
    """env_overlap: act for a rollout's first step and start it, half by half, into
    `roll.sent`; the envs step while the caller goes on (the bonus model's round)."""
    for half in (0, 1):
        rows = run.envs.rows(half)
        actions, _ = run.learner.act(obs[rows])
        roll.sent[rows] = actions
        run.envs.send(half, actions.cpu().numpy())


def collect(run: Run, roll: Rollout, to_device: Uploads, clock: PhaseClock) -> None:
    """t_max steps of every env into `roll` (phases act, env)."""
    if run.cfg["env_overlap"]:
        return collect_halves(run, roll, to_device, clock)
    for t in range(run.cfg["t_max"]):
        with clock.phase("act"):
            actions, _ = run.learner.act(roll.obs[t])
        with clock.phase("env"):
            obs, reward, done = run.envs.step(actions.cpu().numpy())
            roll.actions[t] = actions
            to_device.obs(obs, roll.obs[t + 1])
            to_device.rewards(reward, roll.rewards[t])
            to_device.dones(done, roll.dones[t])
            run.step += run.cfg["n_envs"]
            run.episodes.add(run.step, run.envs.pop_finished())


def collect_halves(run: Run, roll: Rollout, to_device: Uploads, clock: PhaseClock) -> None:
    """`collect` pipelined over the two halves of EnvHalves (env_overlap): each half's step is
    received, then acted on and sent again, while the other half steps. The first step's
    actions were sent by `send_first`; the last step's observations wait for the update."""
    envs, T = run.envs, run.cfg["t_max"]
    roll.actions[0] = roll.sent
    for t in range(T):
        for half in (0, 1):
            rows = envs.rows(half)
            with clock.phase("env"):
                obs, reward, done = envs.recv(half)
                to_device.obs(obs, roll.obs[t + 1, rows], rows)
                to_device.rewards(reward, roll.rewards[t, rows], rows)
                to_device.dones(done, roll.dones[t, rows], rows)
            if t + 1 < T:
                with clock.phase("act"):
                    actions, _ = run.learner.act(roll.obs[t + 1, rows])
                    roll.actions[t + 1, rows] = actions
                    envs.send(half, actions.cpu().numpy())
        run.step += run.cfg["n_envs"]
        run.episodes.add(run.step, envs.pop_finished())


def update(run: Run, roll: Rollout, clock: PhaseClock) -> dict[str, float]:
    """The rollout's rewards (extrinsic and/or the bonus), n-step returns and one PAAC
    update (phases bonus, learn); then the bonus model's replay and training (phase ddm)."""
    cfg, T = run.cfg, run.cfg["t_max"]
    rewards = roll.rewards if cfg["extrinsic"] else torch.zeros_like(roll.rewards)
    if run.bonus is not None:
        with clock.phase("bonus"):
            rewards = rewards + run.bonus.intrinsic_reward(roll, run.step, run.log)
    with clock.phase("learn"):
        with torch.no_grad():
            _, bootstrap = run.net(roll.obs[T])
        returns = n_step_returns(rewards, roll.dones, bootstrap, cfg["gamma"])
        stats = run.learner.update(roll.obs[:T], roll.actions, returns, run.step)
    if not math.isfinite(stats["loss"]):
        raise TrainingError(f"non-finite PAAC loss ({stats['loss']}) at step {run.step}")
    if cfg["env_overlap"] and run.step < cfg["total_steps"]:
        with clock.phase("act"):  # the next rollout's first step runs during the DDM round
            send_first(run, roll, roll.obs[T])
    if run.bonus is not None:
        with clock.phase("ddm"):  # replay + the DDM's training rounds
            run.bonus.observe(roll, run.step, run.log)
    roll.obs[0] = roll.obs[T]
    return stats


class Schedule:
    """`due(what, step)`: whether the next log window, periodic evaluation or checkpoint is
    due at `step` (each then moves one interval on); an interval of 0 is never due."""

    def __init__(self, cfg: dict, step: int):
        self.every = {"log": cfg["log_every"], "checkpoint": cfg["checkpoint_every"],
                      "eval": cfg["eval_every"] if cfg["eval_episodes"] else 0}
        self.next = {k: (step // e + 1) * e for k, e in self.every.items() if e}

    def __call__(self, what: str, step: int) -> bool:
        if what not in self.next or step < self.next[what]:
            return False
        self.next[what] += self.every[what]
        return True


class Window:
    """The scalars of one log window: losses, steps/s, CPU use (this run's, everyone else's
    and, on a VM, the host's steal), GPU memory, the phases' shares and the window's episodes."""

    def __init__(self, step: int):
        self.t, self.step = time.perf_counter(), step
        self.proc = psutil.Process()
        # prime all three: each measures since its last call
        self.proc.cpu_percent(), psutil.cpu_percent(), psutil.cpu_times_percent()
        self.all_cores = 100.0 * (psutil.cpu_count() or 1)

    def log(self, run: Run, stats: dict[str, float], clock: PhaseClock) -> float:
        """Log the window that ends now; returns its steps/s."""
        log, step, now = run.log, run.step, time.perf_counter()
        sps = (step - self.step) / (now - self.t)
        clock.flush(log, step, now - self.t)
        self.t, self.step = now, step
        for k in ("policy_loss", "value_loss", "entropy", "lr", "grad_norm"):
            log(f"losses/{k}" if "loss" in k else f"charts/{k}", stats[k], step)
        log("perf/sps", sps, step)
        own = self.proc.cpu_percent()  # this process, all its threads; 100 = one core
        log("perf/cpu_percent", own, step)
        # everything else on the machine in the same window (same units): > 0 = not quiet
        others = psutil.cpu_percent() / 100 * self.all_cores - own
        log("perf/others_cpu_percent", max(0.0, others), step)
        # of which the VM's host took (steal: its vCPUs ready but not run); psutil counts it
        # as busy, so it is inside `others` too; 0 on bare metal and where the kernel has none
        steal = getattr(psutil.cpu_times_percent(), "steal", 0.0)
        log("perf/steal_percent", steal / 100 * self.all_cores, step)
        for k, v in _gpu_stats(run.device).items():
            log(k, v, step)
        run.episodes.flush(log, step)
        return sps


def flush(run: Run, record_flush) -> None:
    """The window's points to the metric store, then the run record and TensorBoard."""
    run.store.flush(run.step)
    record_flush()
    run.live.flush()


def save(run: Run, runtime: Runtime, record_flush) -> None:
    """A checkpoint of the run at its step, and its policy. The metrics go first (the
    windows since the last checkpoint merged into one segment): a kill after the checkpoint
    leaves no gap in the record."""
    run.store.checkpoint(run.step)
    record_flush()
    run.live.flush()
    bonus, device = run.bonus, run.device
    save_checkpoint(run.run_dir / CHECKPOINT, checkpoint.pack(
        step=run.step, net=run.net.state_dict(),
        optimizer=run.learner.optimizer.state_dict(),
        torch_rng=torch.get_rng_state(), np_rng=run.rng.bit_generator.state,
        cuda_rng=torch.cuda.get_rng_state_all() if device.type == "cuda" else None,
        episodes=run.episodes.state(),
        bonus=bonus.state_dict() if bonus is not None else None,
        metrics=run.store.manifest(),  # the folder a resume holds the metrics to
        run_key=run.key,               # whose checkpoint it is (restore refuses another's)
        episodes_cut=run.episodes_cut,
    ))
    save_policy(run.run_dir / POLICY, run.net, run.cfg, run.envs.n_actions, run.step)
    for hook in runtime.on_checkpoint:
        hook(run.run_dir)


def periodic_evaluation(run: Run) -> None:
    """The final evaluation's protocol at this step, logged as eval/return(_mean)."""
    cuda = [run.device] if run.device.type == "cuda" else []
    with torch.random.fork_rng(devices=cuda):  # training's RNG stream untouched
        ev = evaluate(run.net, run.cfg, run.device,
                      seed=run.cfg["seed"] + EVAL_SEED_OFFSET + run.step)
    for ret in ev:
        run.log("eval/return", ret, run.step)
    run.log("eval/return_mean", float(np.mean(ev)), run.step)


def result(run: Run, eval_returns: list[float]) -> dict:
    """What run.json keeps of a finished run."""
    recent = list(run.episodes.recent)
    device = run.device
    return {
        "steps": run.step,
        "episodes": run.episodes.count,
        "episodes_cut": run.episodes_cut,  # by resumes: not in `episodes`, never ended
        "mean_return_last_100": float(np.mean(recent)) if recent else None,
        "eval_returns": eval_returns,
        "eval_mean": float(np.mean(eval_returns)) if eval_returns else None,
        "device": str(device),
        "device_name": (torch.cuda.get_device_name(device) if device.type == "cuda"
                        else "cpu"),
        "ddm_dtype": str(run.bonus.dtype).replace("torch.", "") if run.bonus else None,
        **({"cuda_flags": run.cuda_flags} if run.cuda_flags else {}),
    }
