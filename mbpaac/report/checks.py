"""What a study file's [report] and [thesis] tables may hold: the report layer's vocabulary,
checked here (the study layer only knows that the two tables exist)."""
from __future__ import annotations

from mbpaac.study.spec import StudyError

# What a study's [report] may ask for, per experiment (the report builds these and no others)
REPORT_SECTIONS = {
    "atari": ("runs", "curves", "auc", "scores", "aggregate", "ddm", "reconstructions",
              "timing", "agent", "claims"),
    "appendix_c": ("uncertainty", "claims", "figures"),
}
REPORT_KEYS = {"sections", "smoothing_episodes", "claims", "sample_steps"}
THESIS_KEYS = {"atari": {"auc_ratio", "final_score", "slowdown_mean", "du_vs_dl"},
               "appendix_c": set()}


def check_study(study) -> None:
    """[report] and [thesis] are checked like every other table: unknown keys, sections and
    claims are refused with a StudyError naming the key."""
    from mbpaac.report.claims import ATARI_CLAIMS

    path = study.path
    report, thesis = study.data.get("report", {}), study.data.get("thesis", {})
    for key in report:
        if key not in REPORT_KEYS:
            raise StudyError(path, f"report.{key}", f"unknown key; allowed: "
                             f"{', '.join(sorted(REPORT_KEYS))}")
    allowed = REPORT_SECTIONS[study.experiment]
    for name in report.get("sections", []):
        if name not in allowed:
            raise StudyError(path, "report.sections", f"unknown section {name!r}; allowed: "
                             f"{', '.join(allowed)}")
    claims = report.get("claims", [])
    if claims and (study.experiment != "atari" or not isinstance(claims, list)):
        raise StudyError(path, "report.claims", "a list of claim names, for atari studies")
    for name in claims:
        if name not in ATARI_CLAIMS:
            raise StudyError(path, "report.claims", f"unknown claim {name!r}; allowed: "
                             f"{', '.join(ATARI_CLAIMS)}")
    steps = report.get("sample_steps", [])
    if not (isinstance(steps, list) and all(isinstance(x, int) and x > 0 for x in steps)):
        raise StudyError(path, "report.sample_steps", "a list of agent steps (positive "
                         "integers) whose reconstruction samples the figure shows")
    for key in thesis:
        if key not in THESIS_KEYS[study.experiment]:
            raise StudyError(path, f"thesis.{key}", "unknown key; allowed: "
                             f"{', '.join(sorted(THESIS_KEYS[study.experiment])) or 'none'}")
