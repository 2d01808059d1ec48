"""The report layer: results/ -> reports/<study>/<scale>/ (README.md, PNG figures, CSV tables).

Reads run directories only; imports the study layer for the list of expected runs."""
from __future__ import annotations

from pathlib import Path


def build_report(study, scale: str, results: Path = Path("results"),
                 reports: Path = Path("reports")) -> Path:
    from mbpaac.report import appendix_c, atari
    from mbpaac.report.load import load_runs

    runs, problems, points = load_runs(study, scale, results)  # every record read once
    out = Path(reports) / study.name / scale
    out.mkdir(parents=True, exist_ok=True)
    for old in (*out.glob("*.png"), *out.glob("*.csv"), out / "README.md"):
        old.unlink(missing_ok=True)  # a report is rebuilt whole: no figure outlives its data
    builder = appendix_c if study.experiment == "regression" else atari
    return builder.build(study, scale, runs, problems, out, points)
