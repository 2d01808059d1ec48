"""Each config key carries its own constraint (`Key.low/high/above/below/allowed`), checked
by one function for the training config and the Appendix C experiment alike."""
import pytest

from mbpaac import config as C
from mbpaac.appendix_c import experiment as regression


@pytest.mark.parametrize("key,value,why", [
    (C.Key(5, "n", low=1), 0, "must be a positive integer, got 0"),
    (C.Key(5, "n", low=0), -1, "must be >= 0, got -1"),
    (C.Key(0.5, "p", low=0.0, high=1.0, below=True), 1.0, "must be >= 0.0 and < 1.0, got 1.0"),
    (C.Key(0.5, "lr", low=0.0, above=True), 0.0, "must be > 0.0, got 0.0"),
    (C.Key(0.5, "lr", low=0.0, above=True), float("inf"), "must be a finite number, got inf"),
    (C.Key("a", "kind", ("a", "b")), "c", "'c' is not allowed; allowed: a, b"),
])
def test_a_keys_own_constraint_by_hand(key, value, why):
    assert key.problem(value) == why


@pytest.mark.parametrize("key,value", [(C.Key(5, "n", low=1), 1),
                                       (C.Key(0.5, "p", low=0.0, high=1.0, below=True), 0.0),
                                       (C.Key(0.5, "p", low=0.0, high=1.0), 1.0)])
def test_values_at_an_inclusive_bound_pass(key, value):
    assert key.problem(value) is None


def test_every_number_key_of_both_experiments_declares_a_range():
    """A number without a range is a check someone forgot (ratios, rates, counts)."""
    for schema in (C.SCHEMA, regression.SCHEMA):
        for name, key in schema.items():
            if isinstance(key.default, (int, float)) and not isinstance(key.default, bool):
                assert key.allowed is not None or key.low is not None, name


def test_the_regression_experiment_checks_through_the_same_function():
    with pytest.raises(C.ConfigError, match="'steps': must be a positive integer"):
        regression.resolve({"steps": 0})
    with pytest.raises(C.ConfigError, match="'lr': must be > 0.0"):
        regression.resolve({"lr": 0.0})


def test_a_short_run_logs_and_checkpoints_at_a_fraction_of_its_steps_unless_told():
    from mbpaac import config as C

    rollout = 32 * 5
    short = C.resolve({"total_steps": 2000})
    # a tenth and a quarter of 2000, cut to whole rollouts: 200 -> 160, 500 -> 480
    assert (short["log_every"], short["checkpoint_every"]) == (160, 480)
    tiny = C.resolve({"total_steps": rollout})            # never under one rollout
    assert tiny["log_every"] == tiny["checkpoint_every"] == rollout
    told = C.resolve({"total_steps": 2000, "log_every": 1000})
    assert told["log_every"] == 1000 and told["checkpoint_every"] == 480
    with pytest.raises(C.ConfigError, match="log_every"):   # a value given is checked as given
        C.resolve({"total_steps": 2000, "log_every": 5000})
    long = C.resolve({"total_steps": 80_000_000})          # the defaults, and the run key, kept
    assert (long["log_every"], long["checkpoint_every"]) == (10_000, 500_000)
    assert C.run_key(long) == C.run_key(C.resolve({"total_steps": 80_000_000,
                                                    "log_every": 10_000}))


def test_train_print_config_prints_the_resolved_config_and_trains_nothing(tmp_path, capsys,
                                                                          monkeypatch):
    import json

    from mbpaac import config as C
    from mbpaac.cli import main

    monkeypatch.chdir(tmp_path)
    cfg_file = tmp_path / "cfg.json"
    cfg_file.write_text(json.dumps({"bonus": "du", "total_steps": 4000}))
    assert main(["train", "print_config", "with", str(cfg_file), "seed=3"]) == 0
    out = capsys.readouterr().out
    want = C.resolve({"bonus": "du", "total_steps": 4000, "seed": 3})
    assert "* bonus" in out and "* seed" in out and f"run key {C.run_key(want)}" in out
    assert f"  log_every" in out and not (tmp_path / "results").exists()
    for argv, what in ((["train", "-F", "x", "with", "a=1"], "-F: not an option"),
                       (["train", "with", "-m", "foo"], "-m: not an option"),
                       (["train", "with", "nokey"], "expected key=value")):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert what in err and err.count("\n") == 1 and "config key '-" not in err
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.startswith("mbpaac ")


def test_one_per_core_means_the_cores_this_process_may_use(monkeypatch):
    import os

    from mbpaac import config as C

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 3}, raising=False)
    monkeypatch.setattr(os, "cpu_count", lambda: 64)
    assert C.usable_cores() == 2                           # a job confined to 2 of 64
    monkeypatch.delattr(os, "sched_getaffinity")
    assert C.usable_cores() == 64                          # no affinity here: the machine's
