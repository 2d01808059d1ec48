"""Every shipped study runs end to end at smoke scale, and its report builds."""
import json

import pytest

from mbpaac.report import build_report
from mbpaac.study.spec import list_studies


def trained_copies(results, key):
    """Run directories of this key under results/ that trained (were not copied by reuse)."""
    def reused(d):
        info = d / "info.json"
        return info.exists() and "reused_from" in json.loads(info.read_text())
    return [d for d in results.glob(f"*/*/*-{key}") if d.is_dir() and not reused(d)]


@pytest.mark.slow
@pytest.mark.parametrize("name", list_studies())
def test_study_runs_at_smoke_scale_and_reports(tmp_path, smoke_study, name):
    s = smoke_study(name)
    assert all(v.startswith("COMPLETED") for v in s.statuses.values()), s.statuses
    for spec in s.runs:  # a config an earlier study of the session ran is reused, not retrained
        assert len(trained_copies(s.results, spec.key)) == 1, spec.name
    out = build_report(s.study, "smoke", s.results, tmp_path / "reports")
    text = out.read_text()
    assert f"runs found / expected: {len(s.runs)} / {len(s.runs)}" in text
    assert "SMOKE SCALE" in text
    assert list(out.parent.glob("*.png")), "a report without a single figure"
