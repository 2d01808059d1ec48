from types import SimpleNamespace

import pytest


# A tiny but real training config: a few hundred steps on Breakout.
TINY = dict(game="Breakout", n_envs=4, total_steps=400, log_every=40, checkpoint_every=200,
            eval_episodes=2, eval_max_frames=500, device="cpu", torch_threads=1,
            env_threads=1)


# A two-run Appendix C study small enough to run in seconds (local and Ray launcher tests).
TINY_REGRESSION = """
title = "tiny regression"
thesis_section = "Appendix C"
experiment = "appendix_c"
[grid]
model = [ { label = "relu", name = "relu_mc", passes = 4 }, { label = "boot", name = "boot2", heads = 2, passes = 1, dropout = 0.0 } ]
seed = [0]
[scales.smoke]
overrides = { steps = 30, n_train = 20, n_test = 20, grid_points = 20 }
"""


@pytest.fixture
def tiny_regression_study(tmp_path):
    path = tmp_path / "tiny_regression.toml"
    path.write_text(TINY_REGRESSION)
    return path


@pytest.fixture
def tiny():
    return dict(TINY)


@pytest.fixture(scope="session")
def smoke_study(tmp_path_factory):
    """Run a shipped study at smoke scale the way `mbpaac study run` does, into one results/
    shared by the whole test session: a run another study already made (same key) is copied
    in, not trained again. Returns the study, its runs, their statuses and that results/."""
    from mbpaac.study.launch import launch_local
    from mbpaac.study.reuse import reuse_completed
    from mbpaac.study.spec import expand, load_study

    results = tmp_path_factory.mktemp("results")

    def run(name):
        st = load_study(name)
        runs = expand(st, "smoke")
        reuse_completed(runs, results)
        statuses = launch_local(st.experiment, runs, results)
        return SimpleNamespace(study=st, runs=runs, statuses=statuses, results=results)

    return run
