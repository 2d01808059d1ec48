"""`mbpaac study rehearse`: every run of a study at its config for a few thousand steps."""
import json
import subprocess
import sys

import pytest

from mbpaac import config as C
from mbpaac.study.rehearse import ROUND_BATCHES, rehearsal_config


def test_a_rehearsal_config_keeps_the_run_but_its_length_and_cadence():
    cfg = C.resolve({"bonus": "du", "replay_capacity": 64_000, "ddm_warmup": 20_640})
    r = rehearsal_config(cfg, 3200)
    assert (r["total_steps"], r["log_every"], r["checkpoint_every"]) == (3200, 800, 1600)
    assert r["eval_episodes"] == 0 and r["ddm_warmup"] == 800 and r["ddm_every"] == 800
    assert r["ddm_batches"] == ROUND_BATCHES
    changed = {k for k in cfg if cfg[k] != r[k]}
    assert changed == {"total_steps", "log_every", "checkpoint_every", "eval_episodes",
                       "ddm_warmup", "ddm_every", "ddm_batches"}
    assert r["replay_capacity"] == 64_000  # the paper's memory is what is rehearsed
    paac = rehearsal_config(C.resolve({}), 3000)  # whole rollouts of 160 steps
    assert paac["total_steps"] == 2880 and paac["log_every"] == 640 and "ddm_every" not in {
        k for k in paac if paac[k] != C.resolve({})[k]}


@pytest.mark.slow
def test_rehearsing_a_study_runs_each_config_kills_and_resumes_one_and_prices_it(tmp_path):
    cli = [sys.executable, "-m", "mbpaac.cli", "study"]
    out = subprocess.run([*cli, "rehearse", "thesis_code", "--scale", "smoke", "--steps", "800",
                          "--results", str(tmp_path)], capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    stored = json.loads((tmp_path / "rehearsal" / "thesis_code" / "smoke.json").read_text())
    runs = stored["runs"]
    assert [r["run"] for r in runs] == ["text-s0", "code-s0"]
    assert [r["resumed"] for r in runs] == ["ok", ""]  # the first DU run was killed, resumed
    for r in runs:
        assert r["sps"] > 0 and r["ddm_round_s"] > 0 and r["peak_rss_mb"] > 100
        assert r["checkpoint_mb"] > 0 and r["full_disk_gb"] > 0 and r["full_hours"] > 0
        assert r["threads"] >= 1 and r["quiet"] in ("yes", "no")  # what it was measured beside
    show = subprocess.run([*cli, "show", "thesis_code", "--scale", "smoke", "--results",
                           str(tmp_path)], capture_output=True, text=True, timeout=60)
    rows = {line.split()[0]: line.split() for line in show.stdout.splitlines()
            if line.split()[:1] in (["text-s0"], ["code-s0"])}
    for r in runs:  # each run's row: its stored steps/s (column 1), the hours from it (column 6)
        assert float(rows[r["run"]][1]) == pytest.approx(r["sps"], abs=0.5)
        assert float(rows[r["run"]][6]) == pytest.approx(r["full_hours"], abs=0.05 + 1e-9)


def test_a_partial_rehearsal_keeps_the_other_rows_only_of_a_table_measured_alike():
    from mbpaac.study.rehearse import merged

    meta = {"steps": 2000, "device": "cpu A"}
    earlier = {"steps": 2000, "device": "cpu A", "runs": [{"run": "a", "h": 1}, {"run": "b", "h": 2}]}
    assert merged([{"run": "b", "h": 3}], earlier, meta, ["a", "b", "c"]) == \
        [{"run": "a", "h": 1}, {"run": "b", "h": 3}]
    for other in ({**earlier, "steps": 4000}, {**earlier, "device": "cpu B"}, None):
        assert merged([{"run": "b", "h": 3}], other, meta, ["a", "b"]) == [{"run": "b", "h": 3}]


def test_a_run_is_priced_on_each_gpu_a_device_check_measured_its_bonus_on(tmp_path):
    from mbpaac.study.rehearse import Cost, price_on_devices

    checks = tmp_path / "device_check"
    checks.mkdir()
    (checks / "cuda-h100.json").write_text(json.dumps({"rows": [
        {"bonus": "du", "steps_per_s": 2000.0}, {"bonus": "none", "steps_per_s": 8000.0}]}))
    (checks / "cuda-broken.json").write_text("{not json")
    (checks / "cpu-5120steps.json").write_text(json.dumps({"rows": [
        {"bonus": "du", "steps_per_s": 1.0}]}))  # a CPU check prices nothing
    du, bdu = (Cost(name, bonus, 72_000_000, 1.0, 0, 0, 0, 0, 0, 0, 0)
               for name, bonus in (("du-s0", "du"), ("bdu-s0", "bdu")))
    price_on_devices([du, bdu], tmp_path)
    assert du.device_hours == {"cuda-h100": pytest.approx(10.0)}  # 72M / 2000 / 3600
    assert bdu.device_hours == {}                                  # not measured there
    assert du.row()["hours on cuda-h100"] == pytest.approx(10.0)


def test_a_rehearsal_row_says_whether_the_machine_was_quiet_and_show_flags_busy_ones(tmp_path):
    """Rehearsed beside other work a run's rate is several times too low: each row records its
    threads and the rest of the machine's load (perf/others_cpu_percent), and `study show`
    warns about the rows measured on a busy machine."""
    import os

    import pyarrow as pa

    from mbpaac.run import metricstore
    from mbpaac.study.rehearse import _load_of
    from mbpaac.cli.study import _rehearsal_table

    cores = os.cpu_count() or 1
    cfg = {"torch_threads": 1}
    steps = [100, 200, 300]
    for name, others in [("quiet", [250.0, 5.0, 10.0]), ("busy", [5.0, 10.0, 100.0 * cores])]:
        metricstore.write_record(tmp_path / name, pa.table({
            "key": ["perf/others_cpu_percent"] * 3, "step": steps, "value": others}))
    # the first window holds the start-up and is not a steady one (its load is not counted)
    assert _load_of(tmp_path / "quiet", cfg, steps[1:]) == (1, 10.0, "yes")
    assert _load_of(tmp_path / "busy", cfg, steps[1:]) == (1, 100.0 * cores, "no")
    assert _load_of(tmp_path / "quiet", cfg, [])[2] == "not logged"
    row = dict(bonus="none", total_steps=1, sps=10.0, ddm_round_s=0.0, peak_rss_mb=1.0,
               checkpoint_mb=1.0, record_mb=1.0, full_hours=1.0, full_memory_gb=1.0,
               full_disk_gb=1.0, resumed="", threads=1, others_cpu_max=0.0)
    path = tmp_path / "rehearsal.json"
    path.write_text(json.dumps({"steps": 800, "device": "cpu", "when": "today", "runs": [
        {**row, "run": "a-s0", "quiet": "yes"}, {**row, "run": "b-s0", "quiet": "no"}]}))
    text = _rehearsal_table(path)
    assert "1 of 2 runs rehearsed on a busy machine" in text and "(b-s0)" in text
