"""The prepared device check, reduced to seconds on the CPU, so `make device-check` cannot rot."""
import json

import pytest

from mbpaac.bench.device_check import main


@pytest.mark.slow
def test_reduced_device_check_trains_every_setting_and_resumes_a_killed_run(tmp_path, capsys):
    out = tmp_path / "check.json"
    assert main(["--reduced", "--steps", "320", "--device", "cpu", "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    assert [r["setting"] for r in report["rows"]] == ["PAAC", "AL", "DL", "DU", "BDU", "ICM",
                                                           "RND", "Disagreement"]
    assert all(r["steps"] == 320 and r["steps_per_s"] > 0 for r in report["rows"])
    assert report["rows"][0]["slowdown_vs_paac"] == pytest.approx(1.0)
    assert report["kill_resume"]["ok"]
    assert report["flops"]["matmul_gflops"] > 0 and report["flops"]["ddm_train_gflops"] > 0
    assert "DU SIGKILL after checkpoint + resume: ok" in capsys.readouterr().out
