"""Report metrics against hand-worked values, and reports built from fabricated results."""
import json
import shutil
import textwrap

import numpy as np
import pytest
from scipy import stats

from mbpaac.report import build_report
from mbpaac.report import metrics as M
from mbpaac.study.spec import expand, load_study
import records  # tests/records.py: a run's metric series


def test_auc_and_normalised_auc_by_hand():
    s = np.array([0.0, 1.0, 2.0])
    assert M.auc(s, np.array([0.0, 2.0, 2.0])) == pytest.approx(3.0)  # 1 + 2
    assert M.auc(s, np.array([1.0, 1.0, 1.0]), shift=1.0) == 0.0
    # a curve twice the baseline has ratio 2; shifting by the random score changes it
    base = np.array([1.0, 1.0, 1.0])
    assert M.normalised_auc(s, 2 * base, s, base) == pytest.approx(2.0)
    # Pong-like: baseline -20 flat, ours -10 flat, random -21: (11*2)/(1*2) = 11
    assert M.normalised_auc(s, np.full(3, -10.0), s, np.full(3, -20.0), shift=-21.0) == pytest.approx(11.0)
    # only the common span counts: ours covers [0, 1] -> both integrated over [0, 1]
    assert M.normalised_auc(s[:2], np.array([2.0, 2.0]), s, base) == pytest.approx(2.0)


def test_moving_average_by_hand():
    steps, ys = M.moving_average(np.array([3, 1, 2]), np.array([30.0, 10.0, 20.0]), window=2)
    assert steps.tolist() == [1, 2, 3] and ys.tolist() == [10.0, 15.0, 25.0]


def test_iqm_and_interval_against_scipy():
    x = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 100.0])
    assert M.iqm(x) == pytest.approx(4.5)  # mean of 3, 4, 5, 6
    assert M.iqm(x) == pytest.approx(stats.trim_mean(x, 0.25))
    few = {"a": np.array([1.0, 2.0, 3.0, 4.0]), "b": np.array([5.0, 6.0, 7.0, 8.0])}
    m, lo, hi = M.aggregate_with_ci(few, "iqm", seed=0)
    assert m == pytest.approx(4.5) and np.isnan(lo) and np.isnan(hi)  # 4 runs a task: no CI
    n = M.BOOTSTRAP_MIN_RUNS
    scores = {"a": np.resize([1.0, 2.0, 3.0, 4.0], n), "b": np.resize([5.0, 6.0, 7.0, 8.0], n)}
    m, lo, hi = M.aggregate_with_ci(scores, "iqm", seed=0)
    m2, lo2, hi2 = M.aggregate_with_ci(scores, "iqm", seed=0)
    assert (m, lo, hi) == (m2, lo2, hi2)  # seeded: reproducible
    assert lo < m < hi
    # stratified: every resample keeps n runs of each task (values 1-4 and 5-8), so the
    # pooled IQM stays between the tasks' ranges' inner quartiles
    assert lo >= 2.5 and hi <= 6.5


def test_object_contrast_by_hand():
    frames = np.zeros((2, 84, 84))
    frames[:, 75, 10:18] = 200.0                      # an 8-pixel paddle in both frames
    paddle = M.BREAKOUT_OBJECTS["paddle"]
    assert M.object_contrast(frames, frames, paddle) == pytest.approx(1.0)
    assert M.object_contrast(frames, np.full_like(frames, 30.0), paddle) == pytest.approx(0.0)
    recon = np.where(frames > 0, 110.0, 10.0)         # half the contrast, on a grey floor
    assert M.object_contrast(frames, recon, paddle) == pytest.approx(0.5)
    assert np.isnan(M.object_contrast(frames, frames, M.BREAKOUT_OBJECTS["ball"]))  # no ball


def test_normalised_score():
    assert M.normalised_score(11.0, 1.0, 21.0) == 0.5
    assert np.isnan(M.normalised_score(1.0, 0.0, 0.0))


STUDY = """
title = "fabricated"
thesis_section = "6.4"
experiment = "atari"
[grid]
game = ["Breakout", "Pong"]
bonus = [ { label = "PAAC", bonus = "none" }, { label = "DU", bonus = "du" } ]
seed = [0, 1]
[scales.cpu]
overrides = { total_steps = 1000, log_every = 100 }
[thesis.final_score]
Breakout = { Random = 1.7, PAAC = 464.4, DU = 473.4 }
Pong = { Random = -20.7, PAAC = 20.4, DU = 20.6 }
"""


def fabricate(tmp_path, skip=(), games=None, seeds=None):
    p = tmp_path / "fab.toml"
    study = textwrap.dedent(STUDY)
    if games:
        study = study.replace('game = ["Breakout", "Pong"]', f"game = {json.dumps(games)}")
    if seeds:
        study = study.replace("seed = [0, 1]", f"seed = {json.dumps(seeds)}")
    p.write_text(study)
    st = load_study(str(p))
    res = tmp_path / "results"
    for spec in expand(st, "cpu"):
        if spec.name in skip:
            continue
        d = res / st.name / "cpu" / spec.dirname
        d.mkdir(parents=True)
        level = (2.0 if spec.labels["bonus"] == "DU" else 1.0) * (1 + spec.config["seed"])
        steps = list(range(100, 1001, 100))
        (d / "config.json").write_text(json.dumps(spec.config))
        (d / "run.json").write_text(json.dumps({"status": "COMPLETED", "result": {
            "eval_mean": 10 * level, "steps": 1000, "device": "cpu"}}))
        records.write(d, {"episode/return": {"values": [level] * len(steps), "steps": steps}})
    return st, res


def test_compute_table_sums_the_log_windows_and_says_who_had_the_machine(tmp_path):
    st, res = fabricate(tmp_path)
    steps = list(range(100, 1001, 100))
    dirs = sorted((res / st.name / "cpu").iterdir())
    for i, d in enumerate(dirs):
        log = lambda vals: {"values": vals, "steps": steps}  # noqa: E731
        m = records.load(d)
        m["perf/sps"] = log([50.0] * 5 + [25.0] * 5)         # 5 windows of 2 s, 5 of 4 s: 30 s
        m["perf/cpu_percent"] = log([180.0] * 10)
        # run 0 logs no others' load at all (the compute table says "not logged")
        if i == 2:  # others' load logged in its last 4 windows only, all quiet
            m["perf/others_cpu_percent"] = {"values": [0.0] * 4, "steps": steps[6:]}
        elif i != 0:  # one window with another process on 0.5 of 2 cores in run 1, none elsewhere
            m["perf/others_cpu_percent"] = log([100.0 if (i == 1 and k == 3) else 0.0 for k in range(10)])
        shutil.rmtree(d / "metrics")
        records.write(d, m)
        (d / "info.json").write_text(json.dumps({"provenance": {"cpu_count": 2, "gpu": None}}))
        run = json.loads((d / "run.json").read_text())
        dtype = {"ddm_dtype": "bfloat16" if i % 2 else None}  # None: a run with no DDM
        (d / "run.json").write_text(json.dumps({**run, "result": {**run["result"], **dtype},
                                                "host": {"cpu": "Some CPU"}}))
    out = build_report(st, "cpu", res, tmp_path / "reports")
    import pandas as pd
    c = pd.read_csv(out.parent / "compute.csv", index_col=0)
    assert len(c) == 8 and set(c["machine"]) == {"Some CPU, 2 CPUs"}
    assert c["train_wall_min"].tolist() == pytest.approx([0.5] * 8)      # 30 s
    assert c["steps_per_s"].tolist() == pytest.approx([1000 / 30] * 8, rel=1e-3)  # not mean(50, 25)
    assert c["own_cpu_%"].tolist() == pytest.approx([90.0] * 8)          # 180% of 200%
    quiet = [c.loc[d.name.rsplit("-", 1)[0], "quiet"] for d in dirs]  # dir = run name-key
    assert quiet[0].startswith("not logged") and "90%" in quiet[0]
    assert quiet[1] == "no: 1 of 10 windows, others up to 50% of all cores"
    assert quiet[2] == "yes (others logged in 4 of 10 windows)"
    assert quiet[3:] == ["yes"] * 5
    assert c.loc[dirs[1].name.rsplit("-", 1)[0], "others_cpu_%"] == pytest.approx(5.0)  # 1 core, 1 in 10
    assert [c.loc[d.name.rsplit("-", 1)[0], "ddm_dtype"] for d in dirs[:2]] == ["-", "bfloat16"]
    assert "| run | machine | device | ddm_dtype | train_wall_min |" in out.read_text()


def test_report_from_a_fabricated_tree_has_the_expected_cells(tmp_path):
    st, res = fabricate(tmp_path)
    out = build_report(st, "cpu", res, tmp_path / "reports")
    text = out.read_text()
    assert "runs found / expected: 8 / 8" in text and "Warning" in text  # cpu scale warned
    import pandas as pd
    scores = pd.read_csv(out.parent / "table_6_2_scores.csv", index_col=0)
    # DU runs score 20 (seed 0) and 40 (seed 1): best 40; PAAC best 20
    assert scores.loc["Breakout", "DU best"] == 40 and scores.loc["Pong", "PAAC best"] == 20
    assert scores.loc["Breakout", "DU (thesis)"] == 473.4
    auc = pd.read_csv(out.parent / "auc_ratio_per_game.csv", index_col=0)
    # Breakout, random 1.7: PAAC seed 0 returns 1.0, below random: the ratio would divide by
    # a denominator at (here below) random level, so the game's ratio is undefined
    assert auc.loc["Breakout", "DU"] == "undefined (PAAC at random level)"
    per_run = pd.read_csv(out.parent / "auc_per_run.csv")
    b1 = (4 - 1.7) / (2 - 1.7)  # seed 1's PAAC (2.0) is above random: its ratio is kept
    row = per_run[(per_run.game == "Breakout") & (per_run.seed == 1)]
    assert row["auc_ratio_random_shifted"].iloc[0] == pytest.approx(b1, rel=1e-3)
    p0, p1 = (2 + 20.7) / (1 + 20.7), (4 + 20.7) / (2 + 20.7)
    assert float(auc.loc["Pong", "DU"]) == pytest.approx((p0 + p1) / 2, rel=1e-3)
    # seed noise: PAAC seed 1 (2.0) over seed 0 (1.0) on Pong, shifted by random -20.7;
    # Breakout's first PAAC seed is below random, so it has no yardstick either
    seeds = pd.read_csv(out.parent / "auc_paac_seeds.csv")
    assert seeds["game"].tolist() == ["Pong"] and seeds["vs_seed"].tolist() == [0]
    assert seeds["auc_ratio_random_shifted"].iloc[0] == pytest.approx(22.7 / 21.7, rel=1e-3)
    assert "Pong seed 1 / seed 0 1.046" in text
    # an average "across games" over the one game that has a ratio is no average
    summary = pd.read_csv(out.parent / "table_6_1_auc.csv", index_col=0)
    assert summary.loc["all games", "DU (ours)"] == "n/a (1 game)"
    assert "undefined (PAAC at random level)" in text
    # idempotent: byte-identical tables on a rebuild
    before = {f.name: f.read_bytes() for f in out.parent.glob("*.csv")}
    build_report(st, "cpu", res, tmp_path / "reports")
    assert before == {f.name: f.read_bytes() for f in out.parent.glob("*.csv")}


def test_an_average_over_fewer_games_than_the_thesis_says_how_many(tmp_path):
    # three games; Breakout's PAAC seed 0 (1.0) is below random (1.7): its ratio is undefined,
    # so "all games" averages Pong and Montezuma (random 0) only, and must say so
    (tmp_path / "s").mkdir()
    st, res = fabricate(tmp_path / "s", games=["Breakout", "Pong", "MontezumaRevenge"])
    out = build_report(st, "cpu", res, tmp_path / "reports")
    import pandas as pd
    summary = pd.read_csv(out.parent / "table_6_1_auc.csv", index_col=0)
    # per game the ratio of the mean AUCs: Pong (DU 22.7, 24.7 over PAAC 21.7, 22.7 above
    # random -20.7), Montezuma 3 / 1.5 = 2; the delta method's terms (r / k)^2 s^2 / (n m^2)
    d, lo, hi = _delta_by_hand({"Pong": ([22.7, 24.7], [21.7, 22.7]), "MR": ([2, 4], [1, 2])})
    assert summary.loc["all games", "DU (ours)"] == f"{d:.3g} [{lo:.3g}, {hi:.3g}] (2 of 3 games)"
    assert summary.loc["without MontezumaRevenge", "DU (ours)"] == "n/a (1 game)"
    assert f"{d:.3g} [{lo:.3g}, {hi:.3g}] (2 of 3 games)" in out.read_text()


def _delta_by_hand(games: dict) -> tuple[float, float, float]:
    """The average over games of mean(DU) / mean(PAAC), and its delta-method t interval, from
    the formula: V = sum over games and sides of (r_g / k)^2 s^2 / (n m^2), Satterthwaite df."""
    from scipy import stats

    k, terms, ratios = len(games), [], []
    for du, paac in games.values():
        du, paac = np.asarray(du, float), np.asarray(paac, float)
        r = du.mean() / paac.mean()
        ratios.append(r)
        for x in (du, paac):
            terms.append(((r / k) ** 2 * x.var(ddof=1) / (len(x) * x.mean() ** 2), len(x)))
    v = sum(t for t, _ in terms)
    df = v ** 2 / sum(t ** 2 / (n - 1) for t, n in terms)
    d, half = float(np.mean(ratios)), stats.t.ppf(0.975, df) * v ** 0.5
    return d, d - half, d + half


def test_an_average_row_has_a_t_interval_over_seeds(tmp_path):
    # Pong's DU/PAAC ratio differs by seed, Montezuma's (random 0) is 2 on every seed: the
    # average row's interval is the delta method's over both games' runs
    (tmp_path / "s").mkdir()
    st, res = fabricate(tmp_path / "s", games=["Pong", "MontezumaRevenge"], seeds=[0, 1, 2])
    out = build_report(st, "cpu", res, tmp_path / "reports")
    import pandas as pd
    cell = pd.read_csv(out.parent / "table_6_1_auc.csv", index_col=0).loc["all games", "DU (ours)"]
    levels = np.array([1.0, 2.0, 3.0])                                 # a seed's level
    d, lo, hi = _delta_by_hand({"Pong": (2 * levels + 20.7, levels + 20.7),
                                "MR": (2 * levels, levels)})
    assert cell == f"{d:.3g} [{lo:.3g}, {hi:.3g}]"
    # one game down to one seed: the row names it and gives no interval
    (tmp_path / "t").mkdir()
    st, res = fabricate(tmp_path / "t", games=["Pong", "MontezumaRevenge"], seeds=[0, 1, 2],
                        skip={"MontezumaRevenge-DU-s1", "MontezumaRevenge-DU-s2"})
    out = build_report(st, "cpu", res, tmp_path / "reports2")
    cell = pd.read_csv(out.parent / "table_6_1_auc.csv", index_col=0).loc["all games", "DU (ours)"]
    assert cell.endswith(" (1 run on MontezumaRevenge: no interval)")


def test_missing_and_broken_runs_show_as_marked_gaps(tmp_path):
    st, res = fabricate(tmp_path, skip={"Pong-DU-s0", "Pong-DU-s1"})
    bad = next((res / st.name / "cpu").glob("Breakout-PAAC-s1-*"))
    (record,) = (bad / "metrics").iterdir()
    record.write_bytes(b"")  # an empty record file
    other = next((res / st.name / "cpu").glob("Breakout-DU-s1-*"))
    cfg = json.loads((other / "config.json").read_text())
    (other / "config.json").write_text(json.dumps({**cfg, "lr": 0.5}))  # another config
    paused = next((res / st.name / "cpu").glob("Pong-PAAC-s1-*"))
    run = json.loads((paused / "run.json").read_text())
    (paused / "run.json").write_text(json.dumps({**run, "status": "INTERRUPTED"}))
    shutil.rmtree(paused / "metrics")  # its record ends at the window it stopped in
    records.write(paused, {"perf/sps": {"values": [900.0] * 6, "steps": [100, 200, 300, 400,
                                                                         500, 600]},
                           "episode/return": {"values": list(range(150)),  # last 100: 50..149
                                              "steps": [4 * k for k in range(150)]}})
    out = build_report(st, "cpu", res, tmp_path / "reports")
    text = out.read_text()
    assert "runs found / expected: 7 / 8" not in text  # the mismatched one is not counted
    # a run stopped part-way says how far it got (its last log window, its last 100 episodes'
    # mean return) and is not counted
    assert (f"{paused}: status INTERRUPTED at 600 of 1,000 steps (last-100 return +99.5 over "
            "150 episodes so far), not counted") in text
    assert "Pong-DU-s0" in text and "missing" in text
    assert "stored config differs" in text and str(other) in text
    # a COMPLETED run whose metrics are unreadable is CORRUPT: listed, not counted
    assert f"{record}: unreadable" in text
    assert "runs found / expected: 3 / 8" in text  # 2 missing, 1 mismatched, 1 corrupt, 1 stopped
    import pandas as pd
    scores = pd.read_csv(out.parent / "table_6_2_scores.csv", index_col=0)
    assert pd.isna(scores.loc["Pong", "DU best"])           # a gap, not a zero
    assert scores.loc["Pong", "DU mean [95% CI]"].startswith("missing")


def test_report_of_a_study_with_no_results(tmp_path):
    p = tmp_path / "fab.toml"
    p.write_text(textwrap.dedent(STUDY))
    from mbpaac.report import ReportError

    with pytest.raises(ReportError, match="no such folder"):
        build_report(load_study(str(p)), "cpu", tmp_path / "nothing", tmp_path / "reports")
    (tmp_path / "nothing").mkdir()
    with pytest.raises(ReportError, match="no run of fab at scale cpu"):
        build_report(load_study(str(p)), "cpu", tmp_path / "nothing", tmp_path / "reports")
    assert not (tmp_path / "reports").exists()
    out = build_report(load_study(str(p)), "cpu", tmp_path / "nothing", tmp_path / "reports",
                       allow_empty=True)
    assert "runs found / expected: 0 / 8" in out.read_text()


def test_report_and_study_list_show_import_neither_torch_nor_the_ale(tmp_path):
    """The light layers stay light: with torch and ale_py made unimportable, `study list`,
    `study show`, `study status` and `report` still work (on committed results and on none)."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in ('torch', 'ale_py'):\n"
        "            raise ImportError(f'blocked: {name}')\n"
        "sys.meta_path.insert(0, Block())\n"
        "from mbpaac.cli import main\n"
        f"assert main(['study', 'list']) == 0\n"
        f"assert main(['study', 'show', 'bonus_comparison', '--scale', 'paper']) == 0\n"
        f"assert main(['study', 'status', 'appendix_c', '--scale', 'cpu']) == 0\n"
        f"assert main(['report', 'appendix_c', '--scale', 'cpu', '--reports', {str(tmp_path)!r}]) == 0\n"
        f"assert main(['report', 'foundation', '--scale', 'smoke', '--results', {str(tmp_path)!r},"
        f" '--reports', {str(tmp_path)!r}, '--allow-empty']) == 0\n"
        "assert not {m.split('.')[0] for m in sys.modules} & {'torch', 'ale_py'}\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]


def _paac_vs_du_study(tmp_path, seeds, curve):
    """A one-game PAAC-vs-DU study with fake COMPLETED runs under tmp_path/results:
    curve(label, seed) -> the 10 episode returns at steps 100..1000 (the last is also the
    final evaluation). -> (study, results dir)."""
    study = f"""
    title = "paac vs du"
    experiment = "atari"
    [grid]
    bonus = [ {{ label = "PAAC", bonus = "none" }}, {{ label = "DU", bonus = "du" }} ]
    seed = {list(seeds)}
    [scales.cpu]
    overrides = {{ total_steps = 1000, log_every = 100 }}
    """
    p = tmp_path / "paac_vs_du.toml"
    p.write_text(textwrap.dedent(study))
    st = load_study(str(p))
    res = tmp_path / "results"
    for spec in expand(st, "cpu"):
        d = res / st.name / "cpu" / spec.dirname
        d.mkdir(parents=True)
        vals = curve(spec.labels["bonus"], spec.config["seed"])
        (d / "config.json").write_text(json.dumps(spec.config))
        (d / "run.json").write_text(json.dumps({"status": "COMPLETED", "result": {
            "eval_mean": vals[-1], "eval_returns": [vals[-1] - 1, vals[-1], vals[-1] + 1],
            "steps": 1000, "device": "cpu"}}))
        records.write(d, {"episode/return": {"values": vals, "steps": list(range(100, 1001, 100))}})
    return st, res


def test_guards_near_zero_denominator_one_game_one_run(tmp_path):
    """PAAC noisy around the random score: no AUC ratio; one game and one run: no IQM."""
    import pandas as pd

    # PAAC: 1.7 +- 1 (random level, within noise); DU: 5
    st, res = _paac_vs_du_study(tmp_path, [0], lambda label, seed: (
        [1.7 + (-1) ** i for i in range(10)] if label == "PAAC" else [5.0] * 10))
    out = build_report(st, "cpu", res, tmp_path / "reports")
    auc = pd.read_csv(out.parent / "auc_ratio_per_game.csv", index_col=0)
    assert auc.loc["Breakout", "DU"] == "undefined (PAAC at random level)"
    agg = pd.read_csv(out.parent / "aggregate.csv", index_col=0)
    assert "DU" not in agg.index  # PAAC's final evaluation 0.7 +- 1 vs random 1.7: no game
    assert "Left out (a PAAC run's final evaluation within noise of random): Breakout." in (
        out.read_text())
    poi = pd.read_csv(out.parent / "probability_of_improvement.csv", index_col=0)
    assert poi.loc["DU", "P(bonus > PAAC)"] == "n/a (1 vs 1 runs)"
    scores = pd.read_csv(out.parent / "table_6_2_scores.csv", index_col=0)
    assert scores.loc["Breakout", "DU mean [95% CI]"] == "5.0 (1 run)"  # no CI, and why
    (out.parent / "fig_timing.png").write_bytes(b"from an older build")
    build_report(st, "cpu", res, tmp_path / "reports")  # rebuilt whole: no stale figure
    assert not (out.parent / "fig_timing.png").exists()


def test_a_game_whose_paac_final_evaluation_is_at_random_level_leaves_the_aggregates(tmp_path):
    """PAAC-normalised scores divide by PAAC - random: Pong's PAAC seed 1 ends at the random
    -20.7, so Pong leaves IQM / median / mean (and is named); the probability of improvement
    compares raw scores, so Pong stays in it."""
    import pandas as pd

    st, res = fabricate(tmp_path, games=["Breakout", "Pong", "Seaquest"])
    final = {("Breakout", "PAAC"): (10, 20), ("Breakout", "DU"): (20, 40),
             ("Seaquest", "PAAC"): (100, 120), ("Seaquest", "DU"): (110, 151.6),
             ("Pong", "PAAC"): (-18, -20.7), ("Pong", "DU"): (-10, -15)}
    for d in (res / st.name / "cpu").iterdir():
        cfg = json.loads((d / "config.json").read_text())
        label = "DU" if cfg["bonus"] == "du" else "PAAC"
        m = final[cfg["game"], label][cfg["seed"]]
        (d / "run.json").write_text(json.dumps({"status": "COMPLETED", "result": {
            "eval_mean": m, "eval_returns": [m - 1, m, m + 1], "steps": 1000, "device": "cpu"}}))
    out = build_report(st, "cpu", res, tmp_path / "reports")
    agg = pd.read_csv(out.parent / "aggregate.csv", index_col=0)
    assert (agg.loc["DU", "games"], agg.loc["DU", "runs"]) == (2, 4)
    # by hand: Breakout (20 - 1.7) / (15 - 1.7) = 1.376, (40 - 1.7) / 13.3 = 2.880;
    # Seaquest (110 - 68.4) / (110 - 68.4) = 1, 2; mean 1.814, median (1.376 + 2) / 2 = 1.688
    assert float(agg.loc["DU", "mean"].split()[0]) == pytest.approx(1.814, abs=1e-3)
    assert float(agg.loc["DU", "median"].split()[0]) == pytest.approx(1.688, abs=1e-3)
    assert "Left out (a PAAC run's final evaluation within noise of random): Pong." in (
        out.read_text())
    poi = pd.read_csv(out.parent / "probability_of_improvement.csv", index_col=0)
    assert poi.loc["DU", "games"] == 3


def test_mean_with_ci_is_students_interval_and_quiet_without_spread():
    import warnings

    m, lo, hi = M.mean_with_ci(np.array([1.0, 2.0, 3.0]))
    # sem 1/sqrt(3) = 0.5774, t(0.975, 2) = 4.303 (tables): 2 -+ 2.484
    assert (m, lo, hi) == pytest.approx((2.0, 2.0 - 2.484, 2.0 + 2.484), abs=2e-3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # scipy warns at scale 0; no spread is nan, silently
        m, lo, hi = M.mean_with_ci(np.array([5.0, 5.0, 5.0]))
    assert m == 5.0 and np.isnan(lo) and np.isnan(hi)
    assert np.isnan(M.mean_with_ci(np.array([4.0]))[1])


def test_clearly_above_by_hand():
    assert M.clearly_above(np.array([3.0, 3.0, 3.0]), 1.7)          # no spread, above
    assert not M.clearly_above(np.array([0.7, 2.7, 0.7, 2.7]), 1.7)  # mean at the level
    assert not M.clearly_above(np.array([9.0]), 1.7)                 # one value: no error bar
    x = np.array([2.0, 3.0, 4.0])  # mean 3, sem 1/sqrt(3) = .577: 1.3 above 1.7 > 2 sem
    assert M.clearly_above(x, 1.7) and not M.clearly_above(x, 2.0)


def test_a_one_run_task_enters_each_bootstrap_resample_once(monkeypatch):
    monkeypatch.setattr(M, "BOOTSTRAP_MIN_RUNS", 1)   # the resampling itself, below its gate
    seen = {}
    real = stats.bootstrap

    def spy(data, statistic, **kw):
        seen["value"] = statistic(*data)  # the statistic on the original data
        return real(data, statistic, **kw)

    monkeypatch.setattr(M.stats, "bootstrap", spy)
    scores = {"a": np.array([1.0, 2.0, 3.0, 4.0]), "b": np.array([10.0])}
    point, lo, hi = M.aggregate_with_ci(scores, "iqm", seed=0)
    assert seen["value"] == pytest.approx(point)  # b weighs the same as in the point estimate
    assert point == pytest.approx(stats.trim_mean([1, 2, 3, 4, 10], 0.25))


def test_a_report_has_the_sections_its_study_asks_for_and_no_others(tmp_path):
    st, res = fabricate(tmp_path)
    st.data["report"] = {"sections": ["runs", "scores"]}
    text = build_report(st, "cpu", res, tmp_path / "reports").read_text()
    assert "## Table 6.2" in text and "## Runs" in text
    assert "## Table 6.1" not in text and "Learning curves" not in text and "IQM" not in text


@pytest.mark.parametrize("extra,key", [("[report]\nfigures = ['6.1']", "report.figures"),
                                       ("[report]\nsections = ['tables']", "report.sections"),
                                       ("[thesis]\nclaims = ['x']", "thesis.claims"),
                                       ("[report]\nsample_steps = ['2M']", "report.sample_steps")])
def test_unknown_report_and_thesis_keys_are_refused(tmp_path, extra, key):
    from mbpaac.study.spec import StudyError

    p = tmp_path / "bad.toml"
    p.write_text(textwrap.dedent(STUDY).replace("[thesis.final_score]", extra + "\n[thesis.final_score]"))
    from mbpaac.report.checks import check_study

    st = load_study(str(p))  # the study layer knows only that the tables exist
    with pytest.raises(StudyError) as e:
        check_study(st)
    assert e.value.key == key


def test_reconstruction_figure_shows_the_samples_nearest_the_thesis_steps():
    from mbpaac.report.atari.figures import _pick_samples

    paper = [160] + list(range(100_000, 2_500_001, 100_000))  # attention_loss at paper scale
    # without figure steps: 4 evenly spaced (160, 800k, 1.6M, 2.5M)
    assert [paper[i] for i in _pick_samples(paper)] == [160, 800_000, 1_600_000, 2_500_000]
    # Fig. 6.2's 205k and ~2M, then the last and the first sample
    assert ([paper[i] for i in _pick_samples(paper, at=[205_000, 2_000_000])]
            == [160, 200_000, 2_000_000, 2_500_000])
    # a run that stops at 600k shows 200k, then the last, the first and an even one
    cpu = [160] + list(range(50_000, 600_001, 50_000))
    assert ([cpu[i] for i in _pick_samples(cpu, at=[205_000, 2_000_000])]
            == [160, 200_000, 400_000, 600_000])
    assert _pick_samples([960], at=[205_000]) == [0]


def test_probability_of_improvement_of_two_runs_a_side_has_no_interval(tmp_path):
    """Two runs against two: P(DU > PAAC) = 1 by hand, but its bootstrap 'interval' would be
    [1, 1] (resampling two values): the report gives the point alone and says why."""
    import pandas as pd

    finals = {"PAAC": 5.0, "DU": 8.0}
    st, res = _paac_vs_du_study(tmp_path, [0, 1], lambda label, seed: [
        (finals[label] + seed) * (i + 1) / 10 for i in range(10)])
    out = build_report(st, "cpu", res, tmp_path / "reports")
    poi = pd.read_csv(out.parent / "probability_of_improvement.csv", index_col=0)
    assert poi.loc["DU", "P(bonus > PAAC)"] == (
        "1.00 (no interval: 2 runs of DU and PAAC on every game; the bootstrap covers from 30)")
    assert poi.loc["DU", "runs"] == "2 vs 2"


def test_probability_of_improvement_by_hand(monkeypatch):
    assert M.prob_greater([1.0, 3.0], [2.0, 2.0]) == 0.5      # 2 of 4 pairs
    assert M.prob_greater([2.0], [2.0]) == 0.5                # a tie counts half
    assert M.prob_greater([5.0, 6.0], [1.0, 7.0]) == 0.5
    x = {"a": np.array([1.0, 3.0, 4.0]), "b": np.array([5.0, 6.0])}
    y = {"a": np.array([2.0, 2.0]), "b": np.array([1.0, 7.0])}
    p, lo, hi = M.probability_of_improvement(x, y, seed=0)
    assert p == pytest.approx((4 / 6 + 0.5) / 2)              # task a: 4 of 6 pairs, b: 2 of 4
    assert np.isnan(lo) and np.isnan(hi)                      # 2-3 runs a cell: under the gate
    monkeypatch.setattr(M, "BOOTSTRAP_MIN_RUNS", 2)
    p, lo, hi = M.probability_of_improvement(x, y, seed=0)
    assert 0.0 <= lo <= p <= hi <= 1.0
    y_only_a = {"a": y["a"]}                                  # tasks both have: a only
    assert M.probability_of_improvement(x, y_only_a)[0] == pytest.approx(4 / 6)


def test_performance_profile_and_aggregates_by_hand(monkeypatch):
    scores = {"a": np.array([0.1, 0.5]), "b": np.array([0.9, 1.2])}
    frac, lo, hi = M.performance_profile(scores, np.array([0.0, 0.5, 1.0]))
    assert frac.tolist() == [1.0, 0.5, 0.25] and np.isnan(lo).all()  # no band under the gate
    monkeypatch.setattr(M, "BOOTSTRAP_MIN_RUNS", 2)
    frac, lo, hi = M.performance_profile(scores, np.array([0.0, 0.5, 1.0]))
    assert frac.tolist() == [1.0, 0.5, 0.25]                  # strictly above tau
    assert lo[1] == hi[1] == 0.5                              # a's runs never > .5, b's always
    assert lo[2] == 0.0 and hi[2] == 0.5                      # b resampled: 0, 1 or 2 of 4 runs
    assert M.aggregate_with_ci(scores, "median")[0] == pytest.approx(0.7)
    assert M.aggregate_with_ci(scores, "mean")[0] == pytest.approx(2.7 / 4)
    assert M.aggregate_with_ci(scores, "iqm")[0] == pytest.approx(0.7)  # middle two: .5, .9


def test_curve_band_is_min_max_for_two_seeds_and_a_t_interval_for_more():
    lo, hi, what = M.curve_band(np.array([[0.0, 1.0], [2.0, 3.0]]))
    assert lo.tolist() == [0.0, 1.0] and hi.tolist() == [2.0, 3.0] and "min..max" in what
    ys = np.array([[0.0, 0.0], [1.0, 10.0], [2.0, 20.0], [3.0, 30.0]])
    lo, hi, what = M.curve_band(ys)
    # 4 seeds: mean 1.5 and 15, s = 1.291 and 12.91, t(0.975, 3) = 3.182446
    half = 3.182446 * np.array([1.290994, 12.90994]) / 2
    assert what == "95% t interval"
    assert lo == pytest.approx([1.5, 15] - half, rel=1e-5)
    assert hi == pytest.approx([1.5, 15] + half, rel=1e-5)


def test_study_metrics_is_one_tidy_table_of_every_completed_runs_points(tmp_path):
    from mbpaac.report.load import study_metrics

    st, res = fabricate(tmp_path, skip={"Pong-DU-s0"})
    df = study_metrics(st, "cpu", res)
    assert list(df.columns) == ["run", "game", "bonus", "seed", "key", "step", "value"]
    assert sorted(set(df["run"])) == sorted({"Breakout-PAAC-s0", "Breakout-PAAC-s1",
                                             "Breakout-DU-s0", "Breakout-DU-s1",
                                             "Pong-PAAC-s0", "Pong-PAAC-s1", "Pong-DU-s1"})
    assert len(df) == 7 * 10  # ten episode/return points a run
    du = df[(df["run"] == "Breakout-DU-s1")]
    assert du["step"].tolist() == list(range(100, 1001, 100)) and set(du["value"]) == {4.0}


class _Points:
    """What the report's tables read: a run's series by (dir, key), indexed by step."""

    def __init__(self, series: dict):
        self._s = series

    def series(self, run_dir, key):
        import pandas as pd

        steps, values = self._s.get((run_dir, key), ([], []))
        return pd.Series(values, index=steps, dtype=float)


def test_timing_table_by_hand_without_a_results_tree():
    import pandas as pd

    from mbpaac.config import PHASES
    from mbpaac.report.atari.tables import timing_table

    done = pd.DataFrame({"variant": ["P", "D"], "dir": ["p", "d"], "cfg.bonus": ["none", "du"],
                         "cfg.log_every": [100, 100], "cfg.ddm_warmup": [0, 200],
                         "res.ddm_dtype": [None, "bfloat16"]})
    s = {("p", "perf/sps"): ([100, 200, 300], [1.0, 1000.0, 1000.0]),   # first window: start-up
         # D: start-up, then two windows before its first DDM round (step 100 + warm-up 200)
         ("d", "perf/sps"): ([100, 200, 300, 400, 500], [1.0, 999.0, 999.0, 200.0, 600.0]),
         ("p", "perf/cpu_percent"): ([100, 200, 300], [50.0, 190.0, 170.0])}
    for p in PHASES:   # D's phases: all of it in one phase, equal steps in both windows
        s[("d", f"perf/frac_{p}")] = ([400, 500], [1.0, 1.0] if p == PHASES[0] else [0.0, 0.0])
    t = timing_table(_Points(s), done, ["P", "D"])
    assert t.loc["P", "steps_per_s"] == pytest.approx(1000.0)
    # D: the windows after its warm-up (400, 500): harmonic mean of 200 and 600 = 300
    assert t.loc["D", "steps_per_s"] == pytest.approx(300.0)
    assert t.loc["D", "slowdown_vs_PAAC"] == pytest.approx(1000 / 300)
    assert t.loc["P", "cpu_percent"] == pytest.approx(180.0) and t.loc["P", "cpu_percent_min"] == 170
    assert t.loc["D", f"{PHASES[0]}_%"] == pytest.approx(100.0)
    assert t.loc["D", "ddm_dtype"] == "bfloat16" and t.loc["P", "ddm_dtype"] == "-"


def test_timing_table_gives_no_slowdown_across_machines(tmp_path):
    """A ratio of steps/s from two CPUs is no slowdown: only runs on PAAC's machine get one."""
    import json

    import pandas as pd

    from mbpaac.report.atari.tables import timing_table

    for d, cpu in (("p", "AMD EPYC"), ("d", "Intel Xeon"), ("e", "AMD EPYC")):
        (tmp_path / d).mkdir()
        (tmp_path / d / "run.json").write_text(json.dumps({"host": {"cpu": cpu}}))
        (tmp_path / d / "info.json").write_text(json.dumps({"provenance": {"cpu_count": 2}}))
    dirs = [str(tmp_path / d) for d in "pde"]
    done = pd.DataFrame({"variant": ["P", "D", "E"], "dir": dirs,
                         "info": [f"{d}/info.json" for d in dirs],
                         "cfg.bonus": ["none", "du", "dl"], "cfg.log_every": [100] * 3,
                         "cfg.ddm_warmup": [0] * 3, "res.ddm_dtype": [None] * 3})
    s = {(d, "perf/sps"): ([100, 200], [1.0, x]) for d, x in zip(dirs, (900.0, 300.0, 450.0))}
    t = timing_table(_Points(s), done, ["P", "D", "E"])
    assert t.loc["D", "machine"] == "Intel Xeon, 2 CPUs"
    assert t.loc["D", "steps_per_s"] == pytest.approx(300.0)   # its rate stays in the table
    assert pd.isna(t.loc["D", "slowdown_vs_PAAC"])
    assert t.loc["E", "slowdown_vs_PAAC"] == pytest.approx(2.0)


def test_table_numbers_by_hand():
    from mbpaac.report.common import number

    assert [number(x) for x in (1760.0, 1121.4, -20.56, 0.012345, 464.0, 15000.0)] == \
        ["1,760", "1,121", "-20.6", "0.0123", "464", "15,000"]


def test_a_completed_run_without_its_metrics_record_is_corrupt_in_status_and_report(
        tmp_path, tiny_regression_study):
    """One status for one run: a COMPLETED run whose metrics folder is gone is CORRUPT for
    `study status` (run_status) and for the report alike, in one line, not an IndexError."""
    import shutil

    from mbpaac.report import build_report
    from mbpaac.study.launch import launch_local
    from mbpaac.study.spec import expand, load_study, run_dir_of
    from mbpaac.run.status import run_status

    res = tmp_path / "results"
    st = load_study(str(tiny_regression_study))
    runs = expand(st, "smoke")
    launch_local("appendix_c", runs, res, workers=1)
    d = run_dir_of(runs[0], res)
    shutil.rmtree(d / "metrics")
    status, why = run_status(d)
    assert status == "CORRUPT" and "no metrics record" in why
    out = build_report(st, "smoke", res, tmp_path / "reports")
    assert "no metrics record" in out.read_text()


def test_one_paper_cell_shows_beside_the_thesis_with_how_few_cells_it_is(tmp_path,
                                                                         monkeypatch):
    """The paper grid's first COMPLETED cell (Pong PAAC, seed 0; issue: Table 6.2's 20.4) is
    one of 60 runs: the report says so and puts its final evaluation beside the thesis's. The
    learning curves draw no empty panel: the title names the games with no curve, and why."""
    import pandas as pd

    import pyarrow as pa
    import pyarrow.compute as pc

    from mbpaac.report.atari import figures
    from mbpaac.run import metricstore
    from synthetic import fabricate_study

    said, save = {}, figures._save

    def spy(fig, path, **kw):  # the panels of the learning curves, and what the title says
        if path.name == "fig_learning_curves.png":
            said.clear()
            said.update({ax.get_title(): ax.get_visible() for ax in fig.axes if ax.get_title()})
            said["title"] = fig._suptitle.get_text()
        save(fig, path, **kw)

    monkeypatch.setattr(figures, "_save", spy)
    st = load_study("bonus_comparison")
    (d,) = fabricate_study(st, "paper", tmp_path / "results", names={"Pong-PAAC-s0"})
    final = round(json.loads((d / "run.json").read_text())["result"]["eval_mean"], 1)
    out = build_report(st, "paper", tmp_path / "results", tmp_path / "reports")
    assert "runs found / expected: 1 / 60" in out.read_text()
    scores = pd.read_csv(out.parent / "table_6_2_scores.csv", index_col="game")
    assert scores.loc["Pong", "PAAC best"] == final and scores.loc["Pong", "PAAC (thesis)"] == 20.4
    assert scores.loc["Pong", "PAAC mean [95% CI]"] == f"{final:g} (1/2 runs)"
    assert scores.loc["Breakout", "PAAC mean [95% CI]"] == "missing (0/2 runs)"
    assert (out.parent / "fig_learning_curves.png").exists()
    # a panel for the game with a curve only; the title names the others and why
    assert {k for k in said if k != "title"} == {"Pong"}
    assert "(no COMPLETED run yet: Breakout, Seaquest, Qbert, MontezumaRevenge)" in said["title"]
    # a COMPLETED run in which no episode ended (a 960-step smoke run of Pong) has no curve
    (b,) = fabricate_study(st, "paper", tmp_path / "results", names={"Breakout-PAAC-s0"})
    table = metricstore.read(b)
    shutil.rmtree(b / "metrics")
    metricstore.write_record(b, table.filter(pc.invert(pc.is_in(
        table["key"], pa.array(["episode/return", "episode/length"])))))
    build_report(st, "paper", tmp_path / "results", tmp_path / "reports")
    assert "no episode ended in its runs: Breakout" in said["title"] and "Breakout" not in {
        k for k in said if k != "title"}


def _tree(folder) -> dict:
    from pathlib import Path

    return {p.relative_to(folder).as_posix(): p.read_bytes()
            for p in sorted(Path(folder).rglob("*")) if p.is_file()}


def test_a_report_is_never_replaced_by_one_of_no_runs_and_a_killed_build_leaves_it_whole(
        tmp_path, capsys):
    import os
    import subprocess
    import sys

    from mbpaac.cli import main
    from mbpaac.report import ReportError

    st, res = fabricate(tmp_path)
    reports = tmp_path / "reports"
    build_report(st, "cpu", res, reports)
    before = _tree(reports)
    assert "README.md" in "".join(before)
    # a results folder that does not exist, or holds no run of the study: refused, untouched
    for where in (tmp_path / "no" / "such", tmp_path / "empty"):
        (tmp_path / "empty").mkdir(exist_ok=True)
        with pytest.raises(ReportError, match="left as it is|no such folder"):
            build_report(st, "cpu", where, reports)
        assert main(["report", str(st.path), "--scale", "cpu", "--results", str(where),
                     "--reports", str(reports)]) == 2
        assert _tree(reports) == before
    assert "mbpaac: error:" in capsys.readouterr().err
    # asked for, the empty report replaces it
    build_report(st, "cpu", tmp_path / "empty", tmp_path / "reports2", allow_empty=True)
    # a build killed midway (SIGKILL in the claims section, after the figures) leaves the
    # old report whole, and the next build replaces it
    code = ("import os, sys; from pathlib import Path; sys.path.insert(0, 'tests');"
            "import mbpaac.report.atari.text as T; from mbpaac.report import build_report;"
            "from mbpaac.study.spec import load_study;"
            "T._claims_section = lambda *a: os.kill(os.getpid(), 9);"
            f"build_report(load_study({str(st.path)!r}), 'cpu', Path({str(res)!r}), "
            f"Path({str(reports)!r}))")
    proc = subprocess.run([sys.executable, "-c", code], cwd=os.getcwd(), capture_output=True)
    assert proc.returncode == -9
    after = _tree(reports)
    kept = {k: v for k, v in after.items() if "/.cpu.building-" not in f"/{k}"}
    assert kept == before                          # the old report, byte for byte
    build_report(st, "cpu", res, reports)
    assert _tree(reports) == before                # and sweeps what the killed build left


def test_study_status_refuses_a_results_folder_that_is_not_there(tmp_path, capsys):
    from mbpaac.cli import main

    assert main(["study", "status", "foundation", "--scale", "cpu", "--results",
                 str(tmp_path / "no" / "such")]) == 2
    assert "no such folder" in capsys.readouterr().err
    assert main(["study", "status", "foundation", "--scale", "cpu", "--results",
                 str(tmp_path)]) == 2
    assert "no run of foundation at scale cpu" in capsys.readouterr().err


def test_a_report_opens_with_its_findings_and_groups_its_missing_runs(tmp_path):
    import pandas as pd

    from mbpaac.report.common import header

    st, res = fabricate(tmp_path, skip={"Pong-DU-s0", "Pong-DU-s1"})
    st.data["claims"] = [{"id": "6.4.2-a", "check": "best_final", "source": "6.4.2, Table 6.2",
                          "quote": "q", "quantity": "m", "leader": "du"}]
    text = build_report(st, "cpu", res, tmp_path / "reports").read_text()
    head = text[:text.index("## Runs\n")]
    assert "- **6.4.2-a** (6.4.2, Table 6.2): 1 not testable (no final evaluation); 1 not testable (not run yet)" in head
    assert "## Findings" in head                    # before the tables: the first screen
    for c in st.data["claims"]:
        assert f"- **{c['id']}** ({c['source']}): " in head
    assert "- 2 missing, not run yet (run the study to fill them): Pong-DU-s0-" in head
    assert head.count("missing (run the study to fill this cell)") == 0
    # many missing: a count and where, not a line each
    runs = pd.DataFrame({"status": ["MISSING"] * 12})
    many = [f"results/s/cpu/r{i}-abc{MISSING}" for i in range(12)
            for MISSING in [": missing (run the study to fill this cell)"]]
    text = header(st, "cpu", runs, many, "1 step")
    assert "- 12 missing, not run yet (run the study to fill them) under results/s/cpu; " \
           "runs.csv lists each" in text and text.count("\n- ") < 10


def test_a_run_whose_resumes_cut_over_1_percent_of_its_episodes_is_flagged(tmp_path):
    st, res = fabricate(tmp_path)
    for d in (res / st.name / "cpu").iterdir():
        run = json.loads((d / "run.json").read_text())
        cut = 5 if d.name.startswith("Breakout-DU-s0") else 0
        run["result"].update({"episodes": 100, "episodes_cut": cut})
        (d / "run.json").write_text(json.dumps(run))
    text = build_report(st, "cpu", res, tmp_path / "reports").read_text()
    assert "resumes cut more than 1% of their episodes" in text
    assert "Breakout-DU-s0 (5 of 105 episodes cut)." in text and "(0 of 100" not in text


def test_a_run_not_completed_yet_is_drawn_dashed_as_provisional(tmp_path, monkeypatch):
    from mbpaac.report.atari import figures
    from synthetic import fabricate_study

    seen, save = {}, figures._save

    def spy(fig, path, **kw):
        if path.name == "fig_learning_curves.png":
            seen.clear()
            for ax in fig.axes:
                if ax.get_title():
                    seen[ax.get_title()] = ([ln.get_linestyle() for ln in ax.lines],
                                            [t.get_text() for t in ax.texts])
        save(fig, path, **kw)

    monkeypatch.setattr(figures, "_save", spy)
    st = load_study("bonus_comparison")
    fabricate_study(st, "paper", tmp_path / "results", names={"Pong-PAAC-s0"})
    (b,) = fabricate_study(st, "paper", tmp_path / "results", names={"Breakout-PAAC-s0"})
    run = json.loads((b / "run.json").read_text())
    (b / "run.json").write_text(json.dumps({**run, "status": "INTERRUPTED"}))
    text = build_report(st, "paper", tmp_path / "results", tmp_path / "reports").read_text()
    styles, notes = seen["Breakout"]
    assert "--" in styles and any(n.startswith("INTERRUPTED at ") for n in notes)
    assert "--" not in seen["Pong"][0]
    assert "runs found / expected: 1 / 60" in text          # provisional: counted nowhere


def test_one_quiet_rule_for_the_compute_table_the_estimates_and_rehearsal():
    """A window is busy where others used more than the cores the run's threads left free
    plus a fifth of one core (run.rates): the report's `quiet` and the windows the cost
    estimates and rehearsal drop agree, window by window."""
    import pandas as pd

    from mbpaac.report.atari.tables import quiet
    from mbpaac.run.rates import busy_windows

    steps, others = [100, 200, 300], [110.0, 121.0, 15.0]   # % of one core, 2 cores
    w = pd.DataFrame({"others": others, "own": [100.0] * 3}, index=steps)
    # one thread: a core left free, and 20% more: 110 is quiet, 121 is not
    assert busy_windows(steps, others, 2, 1) == {200}
    assert quiet(w, 2, 1).startswith("no: 1 of 3 windows")
    # both cores its own: only 20% of one core for the rest
    assert busy_windows(steps, others, 2, 2) == {100, 200}
    assert quiet(w, 2, 2).startswith("no: 2 of 3 windows")
    calm = w.assign(others=[15.0, 19.0, 0.0])
    assert quiet(calm, 2, 2) == "yes" and busy_windows(steps, calm["others"], 2, 2) == set()


def test_a_claim_under_planned_looks_shows_the_designs_verdict_not_a_fresh_95_one(tmp_path):
    """ae_architectures cpu (committed runs and decide.json, look 1 taken): the report's
    claims give the look's verdict at its level; with no look taken, 'open', whatever a 95%
    interval on the runs there are would say."""
    from pathlib import Path

    import pandas as pd

    from mbpaac.report import build_report
    from mbpaac.study.spec import load_study

    here = Path(__file__).parents[1] / "results" / "ae_architectures" / "cpu"
    shutil.copytree(here, tmp_path / "results" / "ae_architectures" / "cpu",
                    ignore=shutil.ignore_patterns("checkpoint*", "tb"))
    study = load_study("ae_architectures")
    build_report(study, "cpu", tmp_path / "results", tmp_path / "reports")
    claims = pd.read_csv(tmp_path / "reports" / "ae_architectures" / "cpu" / "claims.csv")
    design = json.loads((here / "decide.json").read_text())
    for _, row in claims.iterrows():
        c = design["claims"][row["claim"]]
        h = c["history"][-1]
        assert row["verdict"].startswith(h["verdict"])
        assert f"(look {max(h['looks']) + 1} of {len(c['looks'])}" in row["verdict"]
    # the planned looks' table gives the last look's own evidence (its interval at the look's
    # level, not the claims table's 95%)
    text = (tmp_path / "reports" / "ae_architectures" / "cpu" / "README.md").read_text()
    looks_table = text.split("Planned looks (`mbpaac study decide`")[1].split("\n\n")[1]
    assert "last look's evidence" in looks_table.splitlines()[0]
    for c in design["claims"].values():
        assert c["history"][-1]["evidence"] in looks_table
    design_path = tmp_path / "results" / "ae_architectures" / "cpu" / "decide.json"
    for c in design["claims"].values():
        c["history"], c["state"] = [], "open"
    design_path.write_text(json.dumps(design))
    build_report(study, "cpu", tmp_path / "results", tmp_path / "reports")
    claims = pd.read_csv(tmp_path / "reports" / "ae_architectures" / "cpu" / "claims.csv")
    assert all(v == "open: planned looks at 2, 3 a side, none taken yet"
               for v in claims["verdict"]), claims["verdict"].tolist()
    text = (tmp_path / "reports" / "ae_architectures" / "cpu" / "README.md").read_text()
    assert "open: planned looks at 2, 3 a side, none taken yet" in text.split("## Runs")[0]
