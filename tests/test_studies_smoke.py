"""Every shipped study runs end to end at smoke scale, and its report builds."""
import pytest

from mbpaac.report import build_report
from mbpaac.study.launch import launch_local
from mbpaac.study.spec import expand, list_studies, load_study


@pytest.mark.slow
@pytest.mark.parametrize("name", list_studies())
def test_study_runs_at_smoke_scale_and_reports(tmp_path, name):
    st = load_study(name)
    runs = expand(st, "smoke")
    statuses = launch_local(st.experiment, runs, tmp_path / "results")
    assert all(s == "COMPLETED" for s in statuses.values()), statuses
    out = build_report(st, "smoke", tmp_path / "results", tmp_path / "reports")
    text = out.read_text()
    assert f"runs found / expected: {len(runs)} / {len(runs)}" in text
    assert "SMOKE SCALE" in text
    assert list(out.parent.glob("*.png")), "a report without a single figure"
