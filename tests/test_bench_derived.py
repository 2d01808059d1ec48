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
    assert "env_overlap_speedup" not in out  # no overlap benchmark ran
    both = derived([rec("test_P_end_to_end_paac", 800.0), rec("test_mbpaac_per_bonus[du]", 200.0),
                    rec("test_P_end_to_end_paac_env_overlap", 880.0),
                    rec("test_mbpaac_du_env_overlap", 190.0)])
    assert both["env_overlap_speedup"] == pytest.approx({"paac": 1.1, "du": 0.95})
    # a benchmark run alone derives what it can and nothing else
    assert derived([rec("test_mbpaac_per_bonus[du]", 200.0)]) == {}


def test_bench_compare_fails_on_a_slowdown_past_its_threshold(tmp_path):
    """`make bench-compare` against a saved `make bench`: a benchmark twice as slow exits
    non-zero (BENCH_FAIL, mean:25%), one as fast exits 0. A tiny benchmark of a sleep stands
    in for the suite (BENCH_TESTS), its records in a scratch store (BENCH_STORAGE)."""
    import os
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    (tmp_path / "test_tiny.py").write_text(
        "import os, time\n\n"
        "def test_tiny(benchmark):\n"
        "    pause = float(os.environ['TINY_PAUSE'])\n"
        "    benchmark.pedantic(time.sleep, args=(pause,), rounds=5)\n")

    def make(target, pause):
        return subprocess.run(
            ["make", "-s", "-C", str(root), target, f"BENCH_TESTS={tmp_path / 'test_tiny.py'}",
             f"BENCH_STORAGE={tmp_path / 'store'}"],
            env={**os.environ, "TINY_PAUSE": str(pause)}, capture_output=True, text=True,
            timeout=300)

    saved = make("bench", 0.05)
    assert saved.returncode == 0, saved.stdout + saved.stderr
    same = make("bench-compare", 0.05)
    assert same.returncode == 0, same.stdout + same.stderr
    slower = make("bench-compare", 0.10)
    assert slower.returncode != 0, slower.stdout + slower.stderr
    assert "Performance has regressed" in slower.stdout + slower.stderr
