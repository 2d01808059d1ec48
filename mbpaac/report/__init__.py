"""The report layer: results/ -> reports/<study>/<scale>/ (README.md, PNG figures, CSV tables).

Reads run directories only; imports the study layer for the list of expected runs."""
from __future__ import annotations

from pathlib import Path


def build_report(study, scale: str, results: Path = Path("results"),
                 reports: Path = Path("reports")) -> Path:
    from mbpaac.report import appendix_c, atari
    from mbpaac.report.checks import check_study
    from mbpaac.report.load import load_runs

    check_study(study)

    runs, problems, points = load_runs(study, scale, results)  # every record read once
    out = Path(reports) / study.name / scale
    out.mkdir(parents=True, exist_ok=True)
    for old in (*out.glob("*.png"), *out.glob("*.csv"), out / "README.md"):
        old.unlink(missing_ok=True)  # a report is rebuilt whole: no figure outlives its data
    builder = appendix_c if study.experiment == "appendix_c" else atari
    return builder.build(study, scale, runs, problems, out, points)


def write_index(reports: Path = Path("reports")) -> Path:
    """reports/README.md: every report on disk with its scale, thesis section, runs COMPLETED
    (its runs.csv) and verdicts (its claims.csv), read from the reports themselves."""
    import pandas as pd

    from mbpaac.report.claims import verdict_counts
    from mbpaac.study.spec import list_studies, load_study

    rows = ["# Reports", "", "Every report under this folder, rebuilt by `mbpaac report all` "
            "from the runs under `results/` (smoke scale is plumbing and reproduces nothing; "
            "cpu scale runs budgets far below the thesis's; paper scale is the thesis's).", "",
            "| study | thesis | scale | runs COMPLETED | verdicts |", "|---|---|---|---|---|"]
    for name in list_studies():
        st = load_study(name)
        for scale in st.scales:
            folder = Path(reports) / st.name / scale
            if not (folder / "README.md").exists():
                continue
            runs = folder / "runs.csv"
            done = "-"
            if runs.exists():
                t = pd.read_csv(runs)
                if "status" in t:
                    done = f"{int((t['status'] == 'COMPLETED').sum())}/{len(t)}"
            claims = folder / "claims.csv"
            verdicts = verdict_counts(pd.read_csv(claims)) if claims.exists() else "-"
            rows.append(f"| [{st.title}]({st.name}/{scale}/README.md) | "
                        f"{st.data.get('thesis_section', '')} | {scale} | {done} | "
                        f"{verdicts or '-'} |")
    out = Path(reports) / "README.md"
    out.write_text("\n".join(rows) + "\n")
    return out
