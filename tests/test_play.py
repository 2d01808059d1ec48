"""`mbpaac play`: rebuilds a run's agent from policy.pt, plays, records an MP4."""
import json
import subprocess
import sys

import imageio.v2 as imageio
import pytest

from mbpaac.run.experiment import run_training
from mbpaac.run.play import play

CLI = [sys.executable, "-m", "mbpaac.cli", "play"]
pytestmark = pytest.mark.slow  # trains a run first and films it in fresh interpreters


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("play") / "run"
    cfg = dict(game="Breakout", n_envs=4, total_steps=400, log_every=200, eval_episodes=1,
               eval_max_frames=800, device="cpu", torch_threads=1, env_threads=1)
    assert run_training(cfg, d).status == "COMPLETED"
    return d


def test_policy_artefact_is_small_and_self_describing(finished_run):
    import torch

    blob = torch.load(finished_run / "policy.pt", weights_only=False)
    assert (finished_run / "policy.pt").stat().st_size < 5 * 2**20
    assert blob["config"]["game"] == "Breakout" and blob["n_actions"] == 4 and blob["step"] == 400
    assert "replay" not in blob and "optimizer" not in blob


def test_play_writes_a_video_with_one_frame_per_agent_step(finished_run, tmp_path):
    video = tmp_path / "out.mp4"
    res = play(finished_run, episodes=2, video=video, seed=3)
    assert len(res["returns"]) == 2 and res["frames"] == res["steps"] > 0
    reader = imageio.get_reader(str(video))
    assert sum(1 for _ in reader) == res["steps"]  # the file decodes, every step is a frame
    h, w = reader.get_meta_data()["size"][::-1]
    assert (h, w) == (630, 660)  # 210x160 x3 plus the 180 px strip
    again = play(finished_run, episodes=2, seed=3)
    assert again["returns"] == res["returns"]  # same seed, same games


@pytest.mark.parametrize("damage", ["running", "no_policy", "corrupt_policy", "not_a_run"])
def test_unplayable_run_dirs_are_one_line_and_exit_2(finished_run, tmp_path, damage):
    import shutil

    d = tmp_path / "r"
    shutil.copytree(finished_run, d)
    if damage == "running":
        run = json.loads((d / "run.json").read_text())
        (d / "run.json").write_text(json.dumps({**run, "status": "RUNNING"}))
    elif damage == "no_policy":
        (d / "policy.pt").unlink()
    elif damage == "corrupt_policy":
        (d / "policy.pt").write_bytes(b"\0" * 100)
    else:
        (d / "run.json").unlink()
    out = subprocess.run([*CLI, str(d)], capture_output=True, text=True, timeout=120)
    lines = [ln for ln in out.stderr.splitlines() if ln.strip()]
    assert out.returncode == 2 and len(lines) == 1 and "Traceback" not in out.stderr, out.stderr


def test_filmstrip_shows_one_episode_start_to_end(finished_run, tmp_path):
    png = tmp_path / "agent.png"
    res = play(finished_run, episodes=1, seed=0, strip=png)
    img = imageio.imread(png)
    assert img.shape == (210 + 24, 8 * 160, 3)        # 8 captioned screens side by side
    assert img[:210].std() > 0                        # screens, not an empty canvas
    assert len(res["returns"]) == 1


def test_make_report_films_the_best_run_and_the_report_shows_it(tmp_path):
    import textwrap

    from mbpaac.report import build_report
    from mbpaac.study.spec import load_study

    study = tmp_path / "agent_study.toml"
    study.write_text(textwrap.dedent("""
        title = "agent"
        experiment = "atari"
        [base]
        game = "Breakout"
        [grid]
        seed = [0, 1]
        [scales.smoke]
        overrides = { total_steps = 320, n_envs = 4, log_every = 160, eval_episodes = 1, eval_max_frames = 800, torch_threads = 1, env_threads = 1 }
        [report]
        sections = ["runs", "agent"]
        """))
    res, rep = tmp_path / "results", tmp_path / "reports"
    base = ["--scale", "smoke", "--results", str(res)]
    subprocess.run(CLI[:-1] + ["study", "run", str(study), "--workers", "1", "--no-report", *base],
                   check=True, capture_output=True)
    out = subprocess.run(CLI[:-1] + ["study", "agent", str(study), *base], check=True,
                         capture_output=True, text=True)
    assert "Breakout:" in out.stdout and "agent.png" in out.stdout
    strips = list(res.glob("agent_study/smoke/*/agent.png"))
    assert len(strips) == 1                            # the best run only
    text = build_report(load_study(str(study)), "smoke", res, rep).read_text()
    assert "![Breakout agent](agent_Breakout.png)" in text
    assert (rep / "agent_study" / "smoke" / "agent_Breakout.png").exists()
