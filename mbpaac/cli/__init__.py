"""`mbpaac` command line: a thin wrapper over importable functions.

    mbpaac train [--run-dir DIR] with game=Breakout total_steps=200000
    mbpaac config                       # every key, its default and description
"""
from __future__ import annotations

import argparse
import ast
import json
import os
import sys
from pathlib import Path

from mbpaac import config as C


SACRED_FLAGS_SUPPORTED = "print_config, with key=value ..., with path/to/config.json"


def parse_with(pairs: list[str]) -> dict:
    """sacred-style `key=value` pairs; values are Python literals, else strings. A bare
    `path.json` (sacred's config file) contributes its keys, in order with the pairs."""
    updates = {}
    for pair in pairs:
        if "=" not in pair and pair.endswith(".json"):
            try:
                loaded = json.loads(Path(pair).read_text())
            except (OSError, ValueError) as e:
                raise C.ConfigError(pair, f"config file unreadable ({e.__class__.__name__}: "
                                    f"{e})") from None
            if not isinstance(loaded, dict):
                raise C.ConfigError(pair, "a config file holds one JSON object of key: value")
            updates.update(loaded)
            continue
        if "=" not in pair:
            raise C.ConfigError(pair, "expected key=value (or a config.json) after 'with'")
        key, raw = pair.split("=", 1)
        try:
            value = ast.literal_eval(raw)
        except (ValueError, SyntaxError):
            value = raw
        updates[key.strip()] = value
    return updates


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("mbpaac")
    except PackageNotFoundError:
        return "(not installed)"


def _fail(msg: str, code: int = 2) -> int:
    print(f"mbpaac: error: {msg}", file=sys.stderr)
    return code


def cmd_train(args: argparse.Namespace) -> int:
    rest = list(args.rest)
    show = bool(rest) and rest[0] in ("print_config", "--print-config")
    if show:  # sacred's command: the resolved config of this command line, nothing trained
        rest = rest[1:]
    if rest and rest[0] == "with":
        rest = rest[1:]
    flags = [t for t in rest if t.startswith("-")]
    if flags:
        return _fail(f"{' '.join(flags)}: not an option of `mbpaac train` (sacred's flags are "
                     f"not supported); supported: {SACRED_FLAGS_SUPPORTED}")
    try:
        updates = parse_with(rest)
        cfg = C.resolve(updates)
    except C.ConfigError as e:
        return _fail(str(e))
    if show:
        width = max(map(len, cfg))
        for key in sorted(cfg):
            mark = "*" if key in updates else " "
            print(f"{mark} {key:{width}s} = {cfg[key]!r}")
        print(f"(* set on this command line; run key {C.run_key(cfg)})")
        return 0
    run_dir = args.run_dir or Path("results/adhoc") / (
        f"{cfg['game']}-{cfg['bonus']}-s{cfg['seed']}-{C.run_key(cfg)}")
    from mbpaac.bonus.base import BonusError
    from mbpaac.run.experiment import run_training
    from mbpaac.run.runtime import Runtime
    from mbpaac.run.rundir import RunDirError
    from mbpaac.run.train import TrainingError

    if Path(run_dir).exists() and not Path(run_dir).is_dir():
        return _fail(f"--run-dir {run_dir}: a file, not a directory (name a new or an existing "
                     "run directory)")
    print(f"run directory: {run_dir}", file=sys.stderr)
    try:
        run = run_training(updates, run_dir, Runtime(redo_corrupt=args.redo_corrupt))
    except (C.ConfigError, RunDirError) as e:
        return _fail(str(e))
    except KeyboardInterrupt as e:  # SIGTERM / Ctrl-C: checkpointed, INTERRUPTED
        return _fail(f"interrupted ({e}); rerun the same command to resume", 130)
    except (TrainingError, BonusError) as e:  # the run is FAILED; its trace is in run.json
        return _fail(f"{e} (run FAILED; trace in {Path(run_dir) / 'run.json'})", 1)
    except OSError as e:  # a record that could not be written (full disk, read-only dir)
        return _fail(f"{e}; the run stopped (free space or fix the directory, then rerun "
                     "the same command to resume)", 1)
    print(f"status {run.status}; result: {run.result}")
    return 0 if run.status == "COMPLETED" else 1


def cmd_play(args: argparse.Namespace) -> int:
    from mbpaac.run.play import PlayError, play

    try:
        play(args.run_dir, args.episodes, args.video, args.greedy, args.seed, args.filmstrip)
    except PlayError as e:
        return _fail(str(e))
    if args.video:
        print(f"video: {args.video}")
    if args.filmstrip:
        print(f"filmstrip: {args.filmstrip}")
    return 0


def cmd_config(args: argparse.Namespace) -> int:
    for key, spec in C.SCHEMA.items():
        allowed = f"  [{', '.join(map(str, spec.choices()))}]" if spec.allowed else ""
        print(f"{key:28s} {spec.default!r:>14}  {spec.doc}{allowed}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mbpaac", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"mbpaac {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("train", help="train one run (sacred 'with key=value' overrides)")
    p.add_argument("--run-dir", type=Path, help="run directory (default results/adhoc/...)")
    p.add_argument("--redo-corrupt", action="store_true", help="an unreadable newest "
                   "checkpoint: resume from the one before (or restart) with a warning")
    p.add_argument("rest", nargs=argparse.REMAINDER, help="[print_config] with key=value "
                   "... (or a config.json): print_config prints the resolved config and "
                   "trains nothing")
    p.set_defaults(func=cmd_train)
    p = sub.add_parser("play", help="watch a trained run's agent play (and record an MP4)")
    p.add_argument("run_dir", type=Path, help="a run directory holding a policy.pt")
    p.add_argument("--episodes", type=int, default=1, help="episodes to play (default 1)")
    p.add_argument("--video", type=Path, default=None, help="write an MP4 here")
    p.add_argument("--filmstrip", type=Path, default=None,
                   help="write a PNG of 8 screens of the first episode here")
    p.add_argument("--greedy", action="store_true", help="argmax actions (default: sampled)")
    p.add_argument("--seed", type=int, default=0, help="the environments' seed (default 0)")
    p.set_defaults(func=cmd_play)
    p = sub.add_parser("config", help="list every config key with default and description")
    p.set_defaults(func=cmd_config)
    from mbpaac.cli.study import add_study_parser  # a missing import fails loudly here

    add_study_parser(sub)
    args, unknown = parser.parse_known_args(argv)
    if unknown and args.command == "train":  # sacred's -F, -m, -p ...: one line, not usage
        return _fail(f"{' '.join(unknown)}: not an option of `mbpaac train` (sacred's flags "
                     f"are not supported); supported: --run-dir, --redo-corrupt, "
                     f"{SACRED_FLAGS_SUPPORTED}")
    if unknown:
        parser.parse_args(argv)  # argparse's own error for the other commands
    try:
        return args.func(args)
    except BrokenPipeError:  # `mbpaac study status ... | head`: the reader left, not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as e:  # a full disk, a read-only results/ or reports/: one line
        return _fail(str(e), 1)


if __name__ == "__main__":
    sys.exit(main())
