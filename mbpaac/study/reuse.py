"""One config, one run: a study reuses a COMPLETED run of the same key from another study.

Studies overlap (bonus_comparison's cpu PAAC and DU seed 0 are baselines' and foundation's
runs too). A run key is the hash of the whole resolved config (`config.run_key`), so a
COMPLETED run under results/<other study>/<scale>/<name>-<key> is the run this study would
make: its compact record (config, run, metrics, info, samples, policy) is copied in instead
of training again, and its info.json says where from (`reused_from`). Only a run directory
that does not exist yet is filled this way; checkpoints, TensorBoard logs and sacred's
console copy stay behind.
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

from mbpaac import config as C
from mbpaac.run.rundir import owner
from mbpaac.study.spec import RunSpec, run_dir_of
from mbpaac.run.status import run_status

LEFT_BEHIND = ("checkpoint.pt", "checkpoint.prev.pt", "cout.txt", "tb", "_sources", ".lock",
               ".reserve", "*.tmp", "*.corrupt")


def same_config(run_dir: Path, spec: RunSpec) -> bool:
    """Does run_dir's config.json hash to spec.key? (Keys added since it ran take their value
    from spec: a key added later is neutral, or it would have changed every run key.)"""
    try:
        cfg = json.loads((run_dir / "config.json").read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return C.run_key({k: cfg.get(k, v) for k, v in spec.config.items()}) == spec.key


def _others(spec: RunSpec, results: Path):
    here = run_dir_of(spec, results).resolve()
    for cand in sorted(Path(results).glob(f"*/*/*-{spec.key}")):
        if cand.is_dir() and cand.resolve() != here and same_config(cand, spec):
            yield cand


def source_of(spec: RunSpec, results: Path) -> Path | None:
    """A COMPLETED, idle run of spec's config elsewhere under results/, or None."""
    for cand in _others(spec, results):
        status, problem = run_status(cand)
        if status == "COMPLETED" and problem is None and owner(cand) is None:
            return cand
    return None


def trained_elsewhere(spec: RunSpec, results: Path) -> tuple[Path, int] | None:
    """(run dir, PID) where a live process is training spec's config for another study."""
    for cand in _others(spec, results):
        pid = owner(cand)
        if pid is not None:
            return cand, pid
    return None


_copytree = shutil.copytree  # (a test makes it fail half-way)


def copy_in(spec: RunSpec, src: Path, results: Path) -> bool:
    """Copy the COMPLETED run `src` in as spec's missing run directory (its compact record,
    `reused_from` in its info.json); False when another process made the directory first."""
    target = run_dir_of(spec, results)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{spec.dirname}.", dir=target.parent))
    try:
        _copytree(src, tmp, ignore=shutil.ignore_patterns(*LEFT_BEHIND), dirs_exist_ok=True)
        info_path = tmp / "info.json"
        info = json.loads(info_path.read_text()) if info_path.exists() else {}
        info["reused_from"] = str(src.relative_to(results))
        info_path.write_text(json.dumps(info, indent=2))
        tmp.chmod(0o755)        # mkdtemp's 0700 is not a run directory's mode
    except shutil.Error as e:   # copytree's list of every file it failed on: one line
        shutil.rmtree(tmp, ignore_errors=True)
        failed = e.args[0] if e.args and isinstance(e.args[0], list) else []
        first = failed[0][2] if failed and len(failed[0]) == 3 else str(e)[:200]
        raise OSError(f"{target}: copying the COMPLETED run {src} in failed ({first}"
                      + (f"; {len(failed)} files in all" if len(failed) > 1 else "")
                      + "); nothing was left behind") from None
    except BaseException:       # a full disk, a signal: no half copy is left behind
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    try:
        os.rename(tmp, target)  # atomic: a reader sees no half-copied run
    except OSError:             # another process made the directory meanwhile
        shutil.rmtree(tmp, ignore_errors=True)
        return False
    return True


def reuse_completed(runs: list[RunSpec], results: Path) -> list[tuple[RunSpec, Path]]:
    """Fill each missing run directory of `runs` from a COMPLETED run of the same key;
    returns (spec, source) for each one filled."""
    filled = []
    for spec in runs:
        if run_dir_of(spec, results).exists():
            continue
        src = source_of(spec, results)
        if src is not None and copy_in(spec, src, results):
            filled.append((spec, src))
    return filled
