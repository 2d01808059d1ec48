"""A run's metric series: Parquet files under `<run>/metrics/`, appended, never rewritten.

One long table (key, step, value). The loop logs points into memory and, at each log window,
`flush` appends them as one small file, `w<seq>-<step>.parquet` (uncompressed, so its bytes
do not depend on how far the run has gone). Each checkpoint merges the windows since the
previous checkpoint into one zstd segment, `s<seq>-<step>.parquet`; the run's end merges all
of it into one record, `r<seq>-<step>.parquet`: the file kept in git. In a name, seq numbers
the files in the order written (a merge takes the last seq it holds) and step is the log step
of the flush that closed the file ("through").

Every file reaches disk whole (written to a temporary name, fsynced, renamed), so a SIGKILL
leaves whole files only. A resume from the checkpoint taken at step S keeps the files closed
through S and deletes the rest: exactly the points logged before that checkpoint was written
(`truncate`). Readers list the folder, skipping the windows a segment already holds (a kill
between a merge's rename and its deletes), and read it in one call.
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

FOLDER = "metrics"
SCHEMA = pa.schema([("key", pa.string()), ("step", pa.int64()), ("value", pa.float64())])
_NAME = re.compile(r"^([wsr])(\d{8})-(\d{12})\.parquet$")
# a window: plain and uncompressed (its bytes depend on its points only)
WINDOW = dict(compression="none", use_dictionary=False)
# a segment or record: sorted by key then step, keys dictionary-coded, steps delta-coded,
# values byte-stream-split (each byte of the float64s together: zstd finds more in them)
MERGED = dict(compression="zstd", use_dictionary=["key"],
              column_encoding={"step": "DELTA_BINARY_PACKED", "value": "BYTE_STREAM_SPLIT"})


class MetricsDamaged(ValueError):
    """A metrics file that cannot be read or does not hold (key, step, value) rows."""


class _Vanished(Exception):
    """A file listed a moment ago is gone: a live run merged it (read lists again)."""


@dataclass(frozen=True, order=True)
class Part:
    seq: int      # files in the order written; a merge has the seq of its last window
    through: int  # the log step of the flush that closed the file
    kind: str     # w (a window), s (the windows between two checkpoints), r (the whole run)
    path: Path

    @classmethod
    def named(cls, folder: Path, kind: str, seq: int, through: int) -> "Part":
        return cls(seq, through, kind, folder / f"{kind}{seq:08d}-{through:012d}.parquet")


def _scan(run_dir: str | os.PathLike) -> tuple[list[Part], list[Part]]:
    """(live files oldest first, files a merge already holds: what a kill during a merge
    leaves behind). A segment holds the windows up to its seq, a record everything."""
    folder = Path(run_dir) / FOLDER
    found = []
    if folder.is_dir():
        for p in folder.iterdir():
            m = _NAME.match(p.name)
            if m:
                found.append(Part(int(m[2]), int(m[3]), m[1], p))
    merged = max((p.seq for p in found if p.kind != "w"), default=-1)
    records = [p for p in found if p.kind == "r"]
    # the live record: the newest seq (a final merge holds every file before it); of two
    # of one seq, the shorter (a record cut back to a checkpoint, its uncut copy not yet
    # deleted). Any other record is superseded, never read beside it.
    record = min(records, key=lambda p: (-p.seq, p.through)) if records else None
    whole = record.seq if record else -1
    stale = [p for p in found if (p.kind == "w" and p.seq <= merged)
             or (p.kind == "s" and p.seq <= whole) or (p.kind == "r" and p != record)]
    return sorted(p for p in found if p not in stale), stale


def parts(run_dir: str | os.PathLike) -> list[Part]:
    """The live files of a run's metrics folder, in the order written."""
    return _scan(run_dir)[0]


def _write(path: Path, table: pa.Table, options: dict) -> int:
    """Write `table` to `path` whole (temporary file, fsync, rename); returns its bytes."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "wb") as f:
            pq.write_table(table, f, **options)
            f.flush()
            os.fsync(f.fileno())
            size = f.tell()
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        from mbpaac.tracking import write_failed

        raise write_failed(path, e) from None
    return size


def _columns_ok(schema: pa.Schema) -> bool:
    key = schema.field("key").type if "key" in schema.names else None
    return (schema.names == SCHEMA.names and schema.field("step").type == pa.int64()
            and schema.field("value").type == pa.float64()
            and (key == pa.string() or (pa.types.is_dictionary(key)
                                        and key.value_type == pa.string())))


def _read(part: Part, dictionary: bool = False) -> pa.Table:
    """One file's points (with `dictionary`, keys dictionary-coded as stored: no string per
    row is made, which is most of the cost of reading a long record)."""
    try:
        table = pq.read_table(part.path, read_dictionary=["key"] if dictionary else None)
    except FileNotFoundError:
        raise _Vanished(part.path) from None
    except (OSError, pa.ArrowException) as e:
        raise MetricsDamaged(f"{part.path}: unreadable ({e.__class__.__name__})") from None
    if not _columns_ok(table.schema):
        raise MetricsDamaged(f"{part.path}: columns {table.schema.names} of types "
                             f"{[str(t) for t in table.schema.types]}, not (key: string, "
                             "step: int64, value: double)")
    if dictionary and not pa.types.is_dictionary(table.schema.field("key").type):
        table = table.set_column(0, "key", pc.dictionary_encode(table["key"]))
    return table.combine_chunks() if dictionary else table


def _load(run_dir: str | os.PathLike, dictionary: bool = False
          ) -> list[tuple[Part, pa.Table | MetricsDamaged]]:
    """Each live file and its points (or why they cannot be read), in the order written. A
    live run's merge may delete a file between the listing and its read: then list again."""
    for _ in range(10):
        loaded = []
        try:
            for part in parts(run_dir):
                try:
                    loaded.append((part, _read(part, dictionary)))
                except MetricsDamaged as e:
                    loaded.append((part, e))
            return loaded
        except _Vanished:
            continue
    raise MetricsDamaged(f"{Path(run_dir) / FOLDER}: files keep vanishing while read")


def read(run_dir: str | os.PathLike, keys: list[str] | None = None,
         dictionary: bool = False) -> pa.Table:
    """All points of a run (or of `keys` only) as one table, files in the order written;
    an empty table when there are none. `dictionary`: keys dictionary-coded, one chunk (for
    a reader of many long records). Raises MetricsDamaged."""
    loaded = _load(run_dir, dictionary and len(parts(run_dir)) == 1)
    for _, t in loaded:
        if isinstance(t, MetricsDamaged):
            raise t
    tables = [t for _, t in loaded]
    if len(tables) == 1:  # a finished run: its record file as stored
        table = tables[0]
    else:
        table = pa.concat_tables(tables) if tables else SCHEMA.empty_table()
    if dictionary and not pa.types.is_dictionary(table.schema.field("key").type):
        table = table.set_column(0, "key", pc.dictionary_encode(table["key"]))
    if dictionary:
        table = table.combine_chunks()
    if keys is not None:
        table = table.filter(pc.is_in(table["key"], pa.array(keys, pa.string())))
    return table


def table_problem(table: pa.Table, where: object = "metrics") -> str | None:
    """What is wrong with a run's points, or None: steps >= 0, no empty cells and finite
    values (a run stops on a non-finite loss, so an inf or NaN in a record is damage)."""
    if table.num_rows and pc.min(table["step"]).as_py() < 0:
        return f"{where}: a negative step"
    if table.num_rows and any(table[c].null_count for c in SCHEMA.names):
        return f"{where}: an empty (null) cell"
    bad = pc.invert(pc.is_finite(table["value"]))
    if table.num_rows and pc.any(bad).as_py():
        row = pc.index(bad, True).as_py()
        return (f"{where}: series {table['key'][row].as_py()!r} holds "
                f"{table['value'][row].as_py()!r}, not a finite number")
    return None


def problem(run_dir: str | os.PathLike) -> str | None:
    """What is wrong with a run's metrics record (a file unreadable or of other columns, or
    table_problem of its points), or None."""
    for part, t in _load(run_dir):
        why = str(t) if isinstance(t, MetricsDamaged) else table_problem(t, part.path)
        if why:
            return why
    return None


def series(run_dir: str | os.PathLike, key: str) -> tuple[list[int], list[float]]:
    """(steps, values) of one series of a run, in the order logged ([] when absent)."""
    t = read(run_dir, [key])
    return t["step"].to_pylist(), t["value"].to_pylist()


def last_step(run_dir: str | os.PathLike) -> int:
    """The largest logged step (0 when there is none or the record is unreadable)."""
    try:
        t = read(run_dir)
    except MetricsDamaged:
        return 0
    return int(pc.max(t["step"]).as_py() or 0) if t.num_rows else 0


def _drop_once(table: pa.Table, points) -> pa.Table:
    """`table` less one row per (key, step, value) of `points` (where there is one)."""
    if not len(points):
        return table
    want: dict[tuple, int] = {}
    for key, step, value in points:
        k = (key, int(step), float(value))
        want[k] = want.get(k, 0) + 1
    keep = []
    for key, step, value in zip(*(table[c].to_pylist() for c in SCHEMA.names)):
        k = (key, step, value)
        if want.get(k, 0) > 0:
            want[k] -= 1
            keep.append(False)
        else:
            keep.append(True)
    return table.filter(pa.array(keep))


def _sorted(table: pa.Table) -> pa.Table:
    return table.sort_by([("key", "ascending"), ("step", "ascending")])  # a stable sort


def write_record(run_dir: str | os.PathLike, table: pa.Table, seq: int = 0) -> Path:
    """A whole run's points as its one record file (a finished run, or a migrated one)."""
    through = int(pc.max(table["step"]).as_py() or 0) if table.num_rows else 0
    part = Part.named(Path(run_dir) / FOLDER, "r", seq, through)
    _write(part.path, _sorted(table.cast(SCHEMA)), MERGED)
    return part.path


class MetricStore:
    """The writer of one run's metrics folder (the training loop's only one)."""

    def __init__(self, run_dir: str | os.PathLike):
        self.run_dir = Path(run_dir)
        self.folder = self.run_dir / FOLDER
        self._rows: tuple[list, list, list] = ([], [], [])
        live, stale = _scan(self.run_dir)
        self._seq = max((p.seq for p in live + stale), default=-1) + 1

    def log(self, key: str, value: float, step: int) -> None:
        keys, steps, values = self._rows
        keys.append(key)
        steps.append(int(step))
        values.append(float(value))

    def flush(self, step: int) -> int:
        """Append the points logged since the last flush as one window file closed at `step`;
        returns the bytes written (0 when there was nothing to write)."""
        if not self._rows[0]:
            return 0
        table = pa.table(dict(zip(SCHEMA.names, self._rows)), schema=SCHEMA)
        size = _write(Part.named(self.folder, "w", self._seq, step).path, table, WINDOW)
        self._seq += 1
        self._rows = ([], [], [])
        return size

    def _merge(self, kind: str, merge: list[Part]) -> Path:
        """One file of `kind` holding the points of `merge`, which are then deleted (a kill
        in between leaves them superseded: the merge has the seq of the last of them)."""
        out = Part.named(self.folder, kind, max(p.seq for p in merge),
                         max(p.through for p in merge))
        _write(out.path, _sorted(pa.concat_tables([_read(p) for p in merge])), MERGED)
        for p in merge:
            if p.path != out.path:
                p.path.unlink(missing_ok=True)
        return out.path

    def _sweep(self) -> list[Part]:
        """Delete what a kill left behind (superseded windows, temporary files); the live
        parts."""
        live, stale = _scan(self.run_dir)
        for p in stale:
            p.path.unlink(missing_ok=True)
        for p in (self.folder.glob(".*.tmp") if self.folder.is_dir() else ()):
            p.unlink(missing_ok=True)
        return live

    def checkpoint(self, step: int) -> int:
        """Merge the windows since the last checkpoint into one segment (call right before
        the checkpoint at `step` is written); returns the number of windows merged."""
        self.flush(step)
        windows = [p for p in self._sweep() if p.kind == "w"]
        if windows:
            self._merge("s", windows)
        return len(windows)

    def finish(self, step: int) -> Path | None:
        """Merge the whole run into its one record file (the run is complete)."""
        self.flush(step)
        live = self._sweep()
        if not live:
            return None
        if len(live) == 1 and live[0].kind == "r":
            return live[0].path
        return self._merge("r", live)

    def truncate(self, step: int, pending: list[tuple[str, int, float]] = ()) -> None:
        """Keep exactly the points logged before the checkpoint taken at `step`: the files
        closed through `step`. A record (the merged run) closed later is cut to the points
        at steps <= `step` (a resume from an earlier checkpoint than the run's last one),
        less `pending`: (key, step, value) points at steps <= `step` that the checkpoint had
        not logged yet (episodes finished before it, logged at a later window), which the
        resumed run logs again. One occurrence is dropped per pending point."""
        self._rows = ([], [], [])
        live = self._sweep()
        cut = any(p.kind == "r" and p.through <= step for p in live)  # a cut done already
        for p in live:
            if p.through <= step:
                continue
            if p.kind == "r" and not cut:
                t = _read(p)
                t = _drop_once(t.filter(pc.less_equal(t["step"], step)), pending)
                write_record(self.run_dir, t, p.seq)
                cut = True
            p.path.unlink()
