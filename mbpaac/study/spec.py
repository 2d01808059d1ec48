"""Study files: parse, check and expand to an ordered list of runs (pure; no training).

A study file (TOML) holds:
    title, thesis_section, experiment ("atari" or "regression")
    [base]            overrides of the experiment's defaults
    [grid]            axes, expanded in file order as a cartesian product; an axis value that
                      is a table sets several keys together (its `label`, if any, names it)
    [[cells]]         per-cell overrides: match = {key = value, ...}, set = {...}
    [scales.<name>]   per scale (smoke, cpu, paper): `overrides` of the config, `seeds`
                      (replaces the seed axis), `grid` (narrows other axes)
    [report], [thesis]  read by the report layer only
"""
from __future__ import annotations

import itertools
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from mbpaac import config as C

STUDIES_DIR = Path(__file__).resolve().parents[2] / "studies"
TOP_KEYS = {"title", "thesis_section", "experiment", "description", "base", "grid", "cells",
            "scales", "report", "thesis"}
SCALE_KEYS = {"seeds", "description", "overrides", "grid"}


class StudyError(ValueError):
    """A bad study file: names the file, the key and what is allowed."""

    def __init__(self, path, key: str, message: str):
        super().__init__(f"{path}: key '{key}': {message}")
        self.path, self.key = path, key


def experiments():
    """experiment name -> (resolve(updates) -> cfg, run function(updates, run_dir))."""
    from mbpaac.uncertainty import experiment as regression

    def atari_run(updates, run_dir):
        from mbpaac.experiment import run_training

        return run_training(updates, run_dir)

    return {"atari": (C.resolve, atari_run), "regression": (regression.resolve,
                                                            regression.run_regression)}


@dataclass(frozen=True)
class RunSpec:
    """One run of a study: its readable name, stable key and full override dict."""
    study: str
    scale: str
    name: str
    key: str
    updates: dict = field(hash=False)
    config: dict = field(hash=False, repr=False)
    labels: dict = field(hash=False, default_factory=dict)  # grid axis -> this run's label

    @property
    def dirname(self) -> str:
        return f"{self.name}-{self.key}"


@dataclass
class Study:
    name: str
    path: Path
    data: dict

    @property
    def title(self) -> str:
        return self.data.get("title", self.name)

    @property
    def experiment(self) -> str:
        return self.data.get("experiment", "atari")

    @property
    def scales(self) -> list[str]:
        return list(self.data.get("scales", {}))


def find_study(name_or_path: str) -> Path:
    """A study name under studies/ (dashes or underscores) or a path to a study file."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.exists():
            raise StudyError(p, "path", "no such study file")
        return p
    candidate = STUDIES_DIR / f"{name_or_path.replace('-', '_')}.toml"
    if not candidate.exists():
        raise StudyError(candidate, "name", f"unknown study {name_or_path!r}; allowed: "
                         f"{', '.join(list_studies())} or a path to a .toml file")
    return candidate


def list_studies() -> list[str]:
    return sorted(p.stem for p in STUDIES_DIR.glob("*.toml"))


def load_study(name_or_path: str) -> Study:
    path = find_study(name_or_path)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise StudyError(path, "toml", f"not valid TOML: {e}") from None
    for key in data:
        if key not in TOP_KEYS:
            raise StudyError(path, key, f"unknown top-level key; allowed: {', '.join(sorted(TOP_KEYS))}")
    study = Study(path.stem, path, data)
    if study.experiment not in experiments():
        raise StudyError(path, "experiment", f"{study.experiment!r}; allowed: "
                         f"{', '.join(experiments())}")
    if not study.scales:
        raise StudyError(path, "scales", "a study needs at least one scale (smoke, cpu, paper)")
    return study


def _axis_values(path, axis: str, values) -> list[tuple[str, dict]]:
    """An axis -> [(label, {key: value, ...}), ...]."""
    if not isinstance(values, list) or not values:
        raise StudyError(path, f"grid.{axis}", "an axis must be a non-empty list")
    out = []
    for v in values:
        if isinstance(v, dict):
            v = dict(v)
            label = str(v.pop("label", "-".join(str(x) for x in v.values())))
            out.append((label, v))
        else:
            out.append((f"s{v}" if axis == "seed" else str(v), {axis: v}))
    return out


def expand(study: Study, scale: str) -> list[RunSpec]:
    """The ordered runs of `study` at `scale`; every key checked against the experiment."""
    path, data = study.path, study.data
    if scale not in study.scales:
        raise StudyError(path, "scale", f"unknown scale {scale!r}; allowed: {', '.join(study.scales)}")
    resolve, _ = experiments()[study.experiment]
    sc = data["scales"][scale]
    for key in sc:
        if key not in SCALE_KEYS:
            raise StudyError(path, f"scales.{scale}.{key}", "unknown key; allowed: "
                             f"{', '.join(sorted(SCALE_KEYS))} (config overrides go in "
                             f"[scales.{scale}.overrides])")
    grid = dict(data.get("grid", {}))
    for axis, values in sc.get("grid", {}).items():  # a scale may narrow an axis
        if axis not in grid:
            raise StudyError(path, f"scales.{scale}.grid.{axis}", f"no such axis; axes: "
                             f"{', '.join(grid) or 'none'}")
        grid[axis] = values
    if "seeds" in sc:
        grid["seed"] = sc["seeds"]
    if not grid:
        raise StudyError(path, "grid", "empty grid: give at least one axis (e.g. seed = [0])")
    axes = [_axis_values(path, axis, values) for axis, values in grid.items()]
    base = dict(data.get("base", {}))
    scale_over = dict(sc.get("overrides", {}))
    cells = data.get("cells", [])
    runs = []
    for combo in itertools.product(*axes):
        updates = dict(base)
        for _, kv in combo:
            updates.update(kv)
        # order: base < grid < matching cells' `set` < the scale < matching cells' scale
        matched = [c for c in cells if all(updates.get(k) == v
                                           for k, v in c.get("match", {}).items())]
        for cell in matched:
            updates.update(cell.get("set", {}))
        updates.update(scale_over)
        for cell in matched:
            updates.update(cell.get("scales", {}).get(scale, {}))
        try:
            cfg = resolve(updates)
        except C.ConfigError as e:
            raise StudyError(path, e.key, str(e)) from None
        name = "-".join(label for label, _ in combo)
        labels = {axis: label for axis, (label, _) in zip(grid, combo)}
        runs.append(RunSpec(study.name, scale, name, C.run_key(cfg), updates, cfg, labels))
    keys = [r.key for r in runs]
    if len(set(keys)) != len(keys):
        dup = sorted({r.name for r in runs if keys.count(r.key) > 1})
        raise StudyError(path, "grid", f"runs with identical configs: {', '.join(dup)}")
    return runs
