"""The numbers `make bench` derives from several benchmarks' records (tests/benchmarks/conftest.py)."""
import pytest

from benchmarks.conftest import derived


def test_the_ceiling_and_slowdowns_come_from_the_benchmarks_own_records():
    rec = lambda name, sps: {"name": name, "extra_info": {"steps_per_s": sps}}  # noqa: E731
    out = derived([rec("test_E_env_alone", 3000.0), rec("test_L_learner_alone", 1500.0),
                   rec("test_P_end_to_end_paac", 800.0), rec("test_mbpaac_per_bonus[du]", 200.0),
                   rec("test_mbpaac_per_bonus[bdu]", 160.0)])
    assert out["ceiling_steps_per_s"] == pytest.approx(1000.0)
    assert out["paac_share_of_ceiling"] == pytest.approx(0.8)
    assert out["slowdown_vs_paac"] == pytest.approx({"du": 4.0, "bdu": 5.0})
    # a benchmark run alone derives what it can and nothing else
    assert derived([rec("test_mbpaac_per_bonus[du]", 200.0)]) == {}
