"""Every shipped study's report builds at smoke scale from synthetic records (tests/synthetic.py),
and the studies that are trained for real end to end: `baselines` (every bonus on one learner,
tests/test_mbpaac_smoke.py, in `make test`) and `appendix_c` (its own experiment, in
`make test-slow`). `make test-studies` trains every other shipped study at smoke scale."""
import json

import pytest

from mbpaac.report import build_report
from mbpaac.study.spec import list_studies, load_study
from synthetic import fabricate_study

ATARI = [n for n in list_studies() if load_study(n).experiment == "atari"]
TRAINED_ELSEWHERE = ("baselines", "appendix_c")  # by `make test` / `make test-slow`


def trained_copies(results, key):
    """Run directories of this key under results/ that trained (were not copied by reuse)."""
    def reused(d):
        info = d / "info.json"
        return info.exists() and "reused_from" in json.loads(info.read_text())
    return [d for d in results.glob(f"*/*/*-{key}") if d.is_dir() and not reused(d)]


def assert_report_of_every_run(study, results, reports, n):
    out = build_report(study, "smoke", results, reports)
    text = out.read_text()
    assert f"runs found / expected: {n} / {n}" in text
    assert "SMOKE SCALE" in text
    assert list(out.parent.glob("*.png")), "a report without a single figure"


@pytest.mark.parametrize("name", ATARI)
def test_every_atari_studys_report_builds_from_a_record_of_each_run(tmp_path, name):
    st = load_study(name)
    runs = fabricate_study(st, "smoke", tmp_path / "results")  # one record per expected run
    assert_report_of_every_run(st, tmp_path / "results", tmp_path / "reports", len(runs))


@pytest.mark.slow
def test_the_appendix_c_study_runs_at_smoke_scale_and_reports(tmp_path, smoke_study):
    s = smoke_study("appendix_c")
    assert all(v.startswith("COMPLETED") for v in s.statuses.values()), s.statuses
    assert_report_of_every_run(s.study, s.results, tmp_path / "reports", len(s.runs))


@pytest.mark.e2e
@pytest.mark.parametrize("name", [n for n in list_studies() if n not in TRAINED_ELSEWHERE])
def test_study_runs_at_smoke_scale_and_reports(tmp_path, smoke_study, name):
    """`make test-studies`: the shipped study trains every run at smoke scale, and its report
    builds from them."""
    s = smoke_study(name)
    assert all(v.startswith("COMPLETED") for v in s.statuses.values()), s.statuses
    for spec in s.runs:  # a config an earlier study of the session ran is reused, not retrained
        assert len(trained_copies(s.results, spec.key)) == 1, spec.name
    assert_report_of_every_run(s.study, s.results, tmp_path / "reports", len(s.runs))
