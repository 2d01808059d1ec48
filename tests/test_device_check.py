"""The prepared device check, reduced to seconds on the CPU, so `make device-check` cannot rot.
Every setting's training is tested in tests/test_mbpaac_smoke.py and the baselines study; here
the check's own path: rows against PAAC, the killed DU run resumed, the FLOP rates."""
import json

import pytest

from mbpaac.bench.device_check import main


@pytest.mark.slow
def test_reduced_device_check_times_the_settings_asked_for_and_resumes_a_killed_run(tmp_path,
                                                                                    capsys):
    out = tmp_path / "check.json"
    assert main(["--reduced", "--steps", "320", "--device", "cpu", "--settings", "BDU",
                 "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    assert [r["setting"] for r in report["rows"]] == ["PAAC", "BDU"]  # PAAC always, first
    assert report["settings"] == ["PAAC", "BDU"]
    assert all(r["steps"] == 320 and r["steps_per_s"] > 0 for r in report["rows"])
    assert report["rows"][0]["slowdown_vs_paac"] == pytest.approx(1.0)
    assert report["kill_resume"]["ok"]
    assert report["flops"]["matmul_gflops"] > 0 and report["flops"]["ddm_train_gflops"] > 0
    assert "DU SIGKILL after checkpoint + resume: ok" in capsys.readouterr().out


def test_an_unknown_device_check_setting_exits_2_naming_the_choices(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--reduced", "--settings", "PAAC,Bogus"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "unknown setting(s) Bogus" in err and "Disagreement" in err


def test_a_gpu_this_torch_cannot_use_is_said_at_setup_and_at_a_run(monkeypatch, capsys):
    """A CPU wheel on a GPU machine: `make setup`'s check and a device=auto run each warn
    (with the TORCH_INDEX fix) instead of training on the CPU silently."""
    import torch

    from mbpaac.run import machine, train

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    monkeypatch.setattr(machine, "nvidia_gpu_present", lambda: "/dev/nvidia0")
    why = machine.torch_mismatch()
    assert why and "/dev/nvidia0" in why and "TORCH_INDEX=" in why
    if torch.version.cuda is None:
        assert "a CPU build" in why
    assert train.pick_device("auto").type == "cpu"
    assert "warning: an NVIDIA GPU is present" in capsys.readouterr().out
    monkeypatch.setattr(machine, "nvidia_gpu_present", lambda: None)   # no GPU: no word
    assert machine.torch_mismatch() is None
    train.pick_device("auto")
    assert capsys.readouterr().out == ""


@pytest.mark.slow
def test_the_prepared_gpu_check_runs_its_plumbing_on_a_cpu(tmp_path):
    """`gpu_check --cpu`: the precision and placement checks run (no CUDA here) and write
    their pass/fail JSON; without --cpu on a machine with no CUDA it refuses (exit 2)."""
    import json
    import subprocess
    import sys

    import torch

    if torch.cuda.is_available():
        pytest.skip("a CUDA machine runs the real check (make gpu-check)")
    base = [sys.executable, "-m", "mbpaac.bench.gpu_check", "--out", str(tmp_path)]
    refused = subprocess.run(base, capture_output=True, text=True, timeout=120)
    assert refused.returncode == 2 and "no CUDA device" in refused.stderr
    out = subprocess.run(base + ["--cpu", "--only", "precision,placement"], capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    report = json.loads((tmp_path / "gpu_check.json").read_text())
    assert set(report["checks"]) == {"precision", "placement"}
    assert report["checks"]["precision"]["fp32"]["ddm_dtype"] == "float32"
    # no CUDA here: the GPU placement is said to be skipped, not passed off as checked
    assert report["checks"]["placement"]["gpus_0"] == "skipped (no CUDA)"


@pytest.mark.slow
def test_the_gpu_checks_overlap_row_times_both_loops_of_paac_and_du(tmp_path):
    """gpu_check's overlap row, shortened: PAAC and DU each trained with env_overlap off and
    on, each rate a positive steps/s and the ratio theirs (the GPU's answer, here a CPU's)."""
    from mbpaac.bench.gpu_check import _overlap

    got = _overlap("cpu", tmp_path, steps=1280)
    assert got["ok"]
    for bonus in ("none", "du"):
        row = got[bonus]
        assert row["overlap_false"] > 0 and row["overlap_true"] > 0
        assert row["ratio"] == pytest.approx(row["overlap_true"] / row["overlap_false"])
    for overlap in (False, True):  # each pair's runs really ran the loop they are named for
        cfg = json.loads((tmp_path / f"du-{overlap}" / "config.json").read_text())
        assert cfg["env_overlap"] is overlap
