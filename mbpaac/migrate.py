"""One-off: rewrite the metrics.json of runs recorded before the metric store (sacred's
FileStorageObserver format) as the run's one record file, metrics/r<step>.parquet.

    python -m mbpaac.migrate results/            # every run directory below results/

Every point is kept (key, step, value, in the order logged); the per-point timestamps are
dropped (no reader used them). A run directory that has a metrics folder already is left as
it is. Nothing else in mbpaac reads metrics.json.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import pyarrow as pa

from mbpaac import metricstore


def migrate(run_dir: Path) -> int:
    """Convert run_dir/metrics.json (removed afterwards); returns the points written."""
    src = run_dir / "metrics.json"
    series = json.loads(src.read_text())
    keys, steps, values = [], [], []
    for key, s in series.items():
        if len(s["steps"]) != len(s["values"]):
            raise ValueError(f"{src}: series {key!r} has steps and values of unequal lengths")
        keys += [key] * len(s["steps"])
        steps += [int(x) for x in s["steps"]]
        values += [float(x) for x in s["values"]]
    table = pa.table({"key": keys, "step": steps, "value": values}, schema=metricstore.SCHEMA)
    why = metricstore.table_problem(table, src)
    if why:
        raise ValueError(why)
    metricstore.write_record(run_dir, table)
    src.unlink()
    return table.num_rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mbpaac.migrate", description=__doc__.split("\n\n")[0])
    ap.add_argument("roots", nargs="+", type=Path, help="folders searched for run directories")
    args = ap.parse_args(argv)
    failed = 0
    for root in args.roots:
        for src in sorted(root.rglob("metrics.json")):
            if (src.parent / metricstore.FOLDER).exists():
                print(f"{src.parent}: has {metricstore.FOLDER}/ already; left as it is")
                continue
            try:
                print(f"{src.parent}: {migrate(src.parent):,} points")
            except (OSError, ValueError, KeyError, TypeError) as e:
                failed += 1
                print(f"{src}: not migrated ({e})", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
