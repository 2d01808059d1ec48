"""The thesis's Atari claims as checks, on fabricated tables small enough to read: each
check's verdicts in the register's vocabulary, and the intervals they rest on, by hand."""
import numpy as np
import pandas as pd
import pytest
from scipy import stats

from mbpaac.report import claims as C
from mbpaac.report import metrics as M


def spec(check, **settings):
    return {"id": "x", "check": check, "source": "s", "quote": "q", "quantity": "m", **settings}


FINAL = spec("best_final", leader="du")
PADDLE, CD = spec("paddle_by", step=200_000), spec("cd_best")
BALL, SHARP = spec("ball_earlier_with_attention"), spec("sharper_with_attention")
WITHOUT = spec("raises_average", comparator="without_montezuma", bonuses=["du", "dl", "al"])
ALL5 = spec("raises_average", comparator="all_games", bonuses=["du"])
LEADS = spec("leads_on_auc", comparator="without_montezuma", leaders=["du"],
             rivals=["al", "dl"])
MIXED = spec("mixed_per_game", bonuses=["du", "dl"])
THESIS = {"auc_ratio": {"all_games": {"DU": 1.111, "DL": 1.032, "AL": 1.021},
                        "without_montezuma": {"DU": 1.14, "DL": 1.074, "AL": 1.018}}}
ONE_SIDE = " (one run a side)"


def test_every_check_is_registered_by_a_shipped_study_and_every_registered_check_exists():
    """No check without a claim of the thesis that uses it, and no claim naming a check that
    is not there (report.checks refuses those at load; this covers every shipped study)."""
    from mbpaac.report.appendix_c import CHECKS as APPENDIX_C
    from mbpaac.study.spec import list_studies, load_study

    used = {st.experiment: set() for st in map(load_study, list_studies())}
    for st in map(load_study, list_studies()):
        used[st.experiment] |= {c["check"] for c in st.data.get("claims", [])}
    assert used["atari"] == set(C.CHECKS), set(C.CHECKS) ^ used["atari"]
    assert used["appendix_c"] == set(APPENDIX_C)


def _ev(aucs: dict, undefined=(), pending=None, paired=False, thesis=THESIS):
    """aucs: (variant, game) -> each seed's AUC above random; PAAC's label is PAAC (bonus
    none), the others' bonus their label in lower case; `undefined` games have PAAC at
    random level."""
    rows = [(g, v, s, x) for (v, g), xs in aucs.items() for s, x in enumerate(xs)]
    run_auc = pd.DataFrame(rows, columns=["game", "variant", "seed", "auc"])
    run_auc["defined"] = ~run_auc["game"].isin(list(undefined))
    done = run_auc.assign(name=[f"{g}-{v}-s{s}" for g, v, s, _ in rows],
                          **{"cfg.bonus": [{"PAAC": "none"}.get(v, v.lower())
                                           for _, v, _, _ in rows]})
    return C.Evidence(done, run_auc, pending=pending, thesis=thesis, paired=paired)


def _verdicts(df):
    return dict(zip(df["claim"], df["verdict"]))


GAMES4 = ["Pong", "Breakout", "Seaquest", "Qbert"]


def test_ratio_gap_with_ci_by_hand():
    # two games, b None: ratios 3 / 1.5 = 2 and 2 / 1 = 2, d = 1; squared CVs a 2/9, 1/2,
    # PAAC 1/4.5, 0, each weighted by its game's ratio over k = 1: terms (2/9)/2, (1/2)/2,
    # (2/9)/2, 0 -> V = 0.472222, df = V^2 / sum(term^2 / 1) = 2.557522
    a = {"x": np.array([2.0, 4.0]), "y": np.array([1.0, 3.0])}
    base = {"x": np.array([1.0, 2.0]), "y": np.array([1.0, 1.0])}
    d, lo, hi, n = M.ratio_gap_with_ci(a, base)
    v, df = 0.472222, 0.472222 ** 2 / ((1 / 9) ** 2 + 0.25 ** 2 + (1 / 9) ** 2)
    half = stats.t.ppf(0.975, df) * v ** 0.5
    assert (d, n) == (1.0, 2) and (lo, hi) == pytest.approx((1 - half, 1 + half), rel=1e-5)
    # one game: Welch on the runs' logs (1, 2, 3 against 0, 1, 2: a gap of 1, each variance
    # 1): V = 2/3, df = 4, exp(1 +- 2.776445 * 0.816497); the point is the ratio of means, e
    a = {"g": np.exp([1.0, 2.0, 3.0])}
    base = {"g": np.exp([0.0, 1.0, 2.0])}
    d, lo, hi, n = M.ratio_gap_with_ci(a, base)
    assert d == pytest.approx(np.e - 1) and n == 3
    assert (lo, hi) == pytest.approx((np.exp(1 - 2.267) - 1, np.exp(1 + 2.267) - 1), rel=1e-3)
    # the gap of two sides over one baseline: (4 - 2) / 2 = 1 with the baseline's CV weighted
    # by the gap between the ratios (2 - 1)
    d, lo, hi, n = M.ratio_gap_with_ci({"g": np.array([3.0, 5.0])}, {"g": np.array([2.0, 2.0])},
                                       {"g": np.array([1.0, 3.0])})
    terms = np.array([2 ** 2 * (2 / 16) / 2, 0.0, 1 ** 2 * (2 / 4) / 2])
    v = terms.sum()
    half = stats.t.ppf(0.975, v ** 2 / (terms ** 2).sum()) * v ** 0.5
    assert d == 1.0 and (lo, hi) == pytest.approx((1 - half, 1 + half))
    # a side at or below random on average: no ratio; one run: no interval
    assert np.isnan(M.ratio_gap_with_ci({"g": np.array([-1.0, 0.5])}, base)[0])
    d, lo, hi, n = M.ratio_gap_with_ci({"g": np.array([2.0])}, {"g": np.array([1.0])})
    assert (d, n) == (1.0, 1) and np.isnan(lo)
    # seed-paired: every seed's ratio is e, so the paired interval has zero width at e - 1
    d, lo, hi, n = M.paired_log_ratio_with_ci(a, base)
    assert d == lo == hi == pytest.approx(np.e - 1) and n == 3


def test_difference_with_ci_by_hand():
    from scipy import stats

    # one task, three runs: mean 2, s = 1, SE 1/sqrt(3); t(0.975, 2) = 4.302653
    d, lo, hi, n = M.difference_with_ci({"g": np.array([1.0, 2.0, 3.0])})
    assert (d, n) == (2.0, 3)
    assert (lo, hi) == pytest.approx((2 - 4.302653 / 3 ** 0.5, 2 + 4.302653 / 3 ** 0.5))
    # Welch with one side constant: the other side's variance alone, df = 2
    d, lo, hi, n = M.difference_with_ci({"g": np.array([5.0, 6.0, 7.0])},
                                        {"g": np.array([1.0, 1.0, 1.0])})
    assert (d, n) == (5.0, 3) and (lo, hi) == pytest.approx((2.515862, 7.484138))
    # two tasks of unequal spread (s^2 = 1 and 4, three runs each): d = (2 + 4) / 2,
    # V = (1/3 + 4/3) / 4 = 0.416667, df = V^2 / (((1/3)/4)^2/2 + ((4/3)/4)^2/2) = 2.941176
    a = {"x": np.array([1.0, 2, 3]), "y": np.array([2.0, 4, 6])}
    v, df = M.satterthwaite([1.0, 4.0], [3, 3], [0.5, 0.5])
    assert (v, df) == pytest.approx((0.416667, 2.941176), rel=1e-5)
    d, lo, hi, n = M.difference_with_ci(a)
    half = stats.t.ppf(0.975, 2.941176) * 0.416667 ** 0.5
    assert d == 3.0 and (lo, hi) == pytest.approx((3 - half, 3 + half), rel=1e-5)
    assert M.standard_error(a) == pytest.approx(0.416667 ** 0.5, rel=1e-5)
    # two tasks: the mean over tasks of the per-task gaps (3 and 1); no spread: zero width
    d, lo, hi, _ = M.difference_with_ci({"a": np.array([4.0, 4, 4]), "b": np.array([2.0, 2, 2])},
                                        {"a": np.array([1.0, 1, 1]), "b": np.array([1.0, 1, 1])})
    assert d == lo == hi == 2.0
    # two runs: t on one degree of freedom, 12.7062 standard errors each way
    d, lo, hi, n = M.difference_with_ci({"g": np.array([1.0, 3.0])})
    assert (d, n) == (2.0, 2) and (lo, hi) == pytest.approx((-10.7062, 14.7062), rel=1e-4)
    d, lo, hi, n = M.difference_with_ci({"g": np.array([1.0])})        # one run: no interval
    assert (d, n) == (1.0, 1) and np.isnan(lo) and np.isnan(hi)


def test_runs_per_task_counts_the_fewer_side_on_the_tasks_both_have():
    a = {"x": np.ones(3), "y": np.ones(1), "z": np.array([])}
    assert M.runs_per_task(a) == {"x": 3, "y": 1}
    assert M.runs_per_task(a, {"x": np.ones(2), "w": np.ones(4)}) == {"x": 2}


def test_difference_interval_does_not_hang_on_the_order_of_the_games():
    # Table 6.1's average row (games in the study's order) and the claim (games sorted) must
    # print one interval for one quantity
    a = {"Pong": np.array([0.7, 2.1, 1.2]), "Breakout": np.array([0.9, 1.0, 0.95]),
         "Qbert": np.array([0.96, 1.0, 0.98])}
    assert M.difference_with_ci(a) == M.difference_with_ci(dict(reversed(a.items())))



def test_a_row_is_held_to_its_own_thesis_number_over_all_its_games():
    aucs = {("PAAC", g): [1.0, 1.1, 0.9] for g in GAMES4}
    aucs.update({("DU", g): [1.5, 1.6, 1.4] for g in GAMES4})         # 1.5x on every game
    aucs.update({("DL", g): [0.5, 0.55, 0.45] for g in GAMES4})       # half on every game
    aucs.update({("AL", g): [1.2, 0.6, 1.3] for g in GAMES4})         # ~1.03, wide
    rows = C.check([WITHOUT], _ev(aucs)).set_index("claim")
    name = "x: {} raises the AUC ratio averaged over All, except Montezuma's Revenge"
    assert rows.loc[name.format("DU"), "verdict"] == C.SUPPORTED
    assert rows.loc[name.format("DL"), "verdict"] == C.CONTRADICTED
    assert rows.loc[name.format("AL"), "verdict"] == C.UNTESTABLE + " (the interval spans 0)"
    du = rows.loc[name.format("DU")]
    assert du["comparator"] == "Table 6.1 'All, except Montezuma's Revenge': DU 1.14"
    assert du["test"] == C.T_RATIO and du["n"] == "3"
    assert "ratio 1.500 over 4 games (thesis 1.14)" in du["evidence"]
    # the five-game row averages Montezuma too: its PAAC at random level leaves it untestable,
    # however clear the other four games are, and never held to the four-game number
    aucs.update({("PAAC", "MontezumaRevenge"): [0.0, 0.0, 0.0],
                 ("DU", "MontezumaRevenge"): [0.0, 0.0, 0.0]})
    ev = _ev(aucs, undefined=["MontezumaRevenge"])
    row = C.check([ALL5], ev).iloc[0]
    assert row["verdict"] == (C.UNTESTABLE + " (ratio undefined on MontezumaRevenge: PAAC at "
                              "random level)")
    assert row["comparator"] == "Table 6.1 'All 5 games': DU 1.111"
    assert C.check([WITHOUT], ev).set_index("claim").loc[name.format("DU"), "verdict"] == C.SUPPORTED


def test_an_interval_that_spans_0_below_the_thesis_effect_excludes_its_size_not_parity():
    aucs = {("PAAC", g): [1.0, 1.02, 0.98] for g in GAMES4}
    aucs.update({("DU", g): [0.99, 1.0, 1.03] for g in GAMES4})   # seeds in no shared order
    row = C.check([spec("raises_average", comparator="without_montezuma", bonuses=["du"])],
                  _ev(aucs)).iloc[0]
    assert row["verdict"] == C.SIZE_EXCLUDED
    assert "lies below the thesis's +0.140" in row["evidence"]


def test_one_run_a_side_is_not_testable_and_pairing_is_printed_beside():
    aucs = {("PAAC", g): [1.0, 1.1, 0.9] for g in GAMES4}
    aucs.update({("DL", g): [3.0] for g in GAMES4})
    row = C.check([spec("raises_average", comparator="without_montezuma", bonuses=["dl"])],
                  _ev(aucs)).iloc[0]
    assert row["verdict"] == C.UNTESTABLE + ONE_SIDE and "no interval from so few runs" in row["evidence"]
    aucs.update({("DU", g): [1.5, 1.6, 1.4] for g in GAMES4})
    row = C.check([spec("raises_average", comparator="without_montezuma", bonuses=["du"])],
                  _ev(aucs)).iloc[0]
    assert "unpaired (primary)" in row["evidence"]
    assert "paired (t on seed-paired log AUC ratios)" in row["evidence"]
    assert C.check([spec("raises_average", comparator="without_montezuma", bonuses=["du"])],
                   _ev(aucs, paired=True)).iloc[0]["evidence"].count("paired (primary)") == 1


def test_paired_and_unpaired_intervals_that_disagree_decide_nothing():
    # seed k of DU sits just above seed k of PAAC, but the seeds spread widely: the paired
    # interval lies above 0, the unpaired one spans it
    aucs = {("PAAC", g): [1.0, 2.0, 4.0] for g in GAMES4}
    aucs.update({("DU", g): [1.1, 2.2, 4.4] for g in GAMES4})
    spec_du = spec("raises_average", comparator="without_montezuma", bonuses=["du"])
    for paired in (False, True):
        row = C.check([spec_du], _ev(aucs, paired=paired)).iloc[0]
        assert row["verdict"] == C.UNTESTABLE + " (the paired and unpaired intervals disagree)"
    assert "supported paired" in row["evidence"]


def test_leads_on_auc_needs_every_gap_and_a_rival_clearly_ahead_contradicts():
    aucs = {("PAAC", g): [1.0, 1.1, 0.9] for g in GAMES4}
    aucs.update({("DU", g): [1.5, 1.6, 1.4] for g in GAMES4})
    aucs.update({("DL", g): [1.0, 1.05, 0.95] for g in GAMES4})
    aucs.update({("AL", g): [0.8, 0.85, 0.75] for g in GAMES4})
    claim = "x: DU has a higher AUC ratio than AL, DL (All, except Montezuma's Revenge)"
    row = C.check([LEADS], _ev(aucs)).set_index("claim").loc[claim]
    assert row["verdict"] == C.SUPPORTED and "DU - DL = +0.5" in row["evidence"]
    aucs.update({("DL", g): [2.0, 2.1, 1.9] for g in GAMES4})
    row = C.check([LEADS], _ev(aucs)).iloc[0]
    assert row["verdict"] == C.CONTRADICTED + " (DL clearly ahead)"
    # a rival with no run yet: not testable, naming it
    del aucs[("AL", "Pong")], aucs[("AL", "Breakout")], aucs[("AL", "Seaquest")], aucs[("AL", "Qbert")]
    aucs.update({("DL", g): [1.0, 1.05, 0.95] for g in GAMES4})
    row = C.check([LEADS], _ev(aucs)).iloc[0]
    assert row["verdict"] == C.UNTESTABLE + " (AL not run yet)"


def test_claims_find_du_by_its_config_not_its_label():
    aucs = {("PAAC", g): [1.0, 1.1, 0.9] for g in GAMES4}
    aucs.update({("MC dropout", g): [1.5, 1.6, 1.4] for g in GAMES4})
    ev = _ev(aucs)
    ev.done.loc[ev.done["variant"] == "MC dropout", "cfg.bonus"] = "du"
    row = C.check([spec("raises_average", comparator="without_montezuma", bonuses=["du"])], ev).iloc[0]
    assert row["claim"].startswith("x: MC dropout raises") and row["verdict"] == C.SUPPORTED
    ev.done.loc[ev.done["variant"] == "MC dropout", "cfg.bonus"] = "al"
    row = C.check([spec("raises_average", comparator="without_montezuma", bonuses=["du"])], ev).iloc[0]
    assert row["verdict"] == C.UNTESTABLE + " (DU not run yet)"


def test_per_game_ratios_are_measurements_and_the_mixed_claim_is_bonferroni_corrected():
    aucs = {("PAAC", g): [1.0, 1.1, 0.9] for g in GAMES4}
    aucs.update({("DU", "Pong"): [2.0, 2.1, 1.9], ("DU", "Breakout"): [0.5, 0.55, 0.45],
                 ("DU", "Seaquest"): [1.0, 1.1, 0.9], ("DU", "Qbert"): [1.0, 1.1, 0.9]})
    ev = _ev(aucs)
    m = C.measurements(ev, ["du"]).set_index("game")
    assert m.loc["Pong", "ratio"] == pytest.approx(2.0) and m.loc["Pong", "unpaired_low"] > 1
    assert m.loc["Breakout", "unpaired_high"] < 1 and m.loc["Qbert", "runs_a_side"] == 3
    row = C.check([spec("mixed_per_game", bonuses=["du"])], ev).iloc[0]
    assert row["verdict"] == C.SUPPORTED and "Bonferroni over 4" in row["evidence"]
    assert "above 1: DU on Pong" in row["evidence"] and "below 1: DU on Breakout" in row["evidence"]
    # no per-game verdict: the thesis gives no per-game number
    assert not any("on Pong" in c for c in C.check([WITHOUT], ev)["claim"])
    aucs.update({("DU", "Breakout"): [1.0, 1.1, 0.9]})
    assert C.check([spec("mixed_per_game", bonuses=["du"])], _ev(aucs)).iloc[0]["verdict"].startswith(
        C.UNTESTABLE)


def test_beats_random_rests_on_runs_not_on_one_runs_episodes():
    done = pd.DataFrame({"name": ["a", "b", "c"], "variant": ["DU", "DL", "DL"],
                         "game": ["Breakout"] * 3, "seed": [0, 0, 1]})
    returns = {"a": [30.0, 40.0, 50.0, 40.0], "b": [5.0, 6.0], "c": [7.0, 8.0]}
    rows = C.check([spec("beats_random")], C.Evidence(done, eval_returns=returns)).set_index("claim")
    # one run far above random is still one run
    du = rows.loc["x: DU without game reward beats random on Breakout"]
    assert du["verdict"] == C.UNTESTABLE + " (one run)"
    assert "its episodes' 95% CI" in du["evidence"] and du["comparator"] == "random 1.7 (the thesis's)"
    # two runs: their means 5.5 and 7.5, a one-sample t over runs: 6.5 - 1.7 = 4.8 +- 12.71
    dl = rows.loc["x: DL without game reward beats random on Breakout"]
    assert dl["verdict"] == C.UNTESTABLE + " (the interval spans 0)" and "= +4.80" in dl["evidence"]


def _finals(means: dict[str, list[float]]):
    """variant -> each run's mean evaluation: a done table and two episodes per run."""
    names = [(f"{v}{i}", v) for v, m in means.items() for i in range(len(m))]
    done = pd.DataFrame({"name": [n for n, _ in names], "variant": [v for _, v in names],
                         "game": ["Breakout"] * len(names),
                         "cfg.bonus": [{"PAAC": "none"}.get(v, v.lower()) for _, v in names]})
    returns = {f"{v}{i}": [x - 1, x + 1] for v, m in means.items() for i, x in enumerate(m)}
    return C.Evidence(done, eval_returns=returns)


def test_du_best_final_compares_the_methods_over_seeds():
    claim = "x: DU's final score is the best of all methods on Breakout"
    row = C.check([FINAL], _finals({"DU": [10, 11, 12], "PAAC": [5, 6, 5.5],
                                              "AL": [3, 4, 3.5]})).iloc[0]
    assert (row["claim"], row["verdict"]) == (claim, C.SUPPORTED)
    assert "best runs: DU 12.00, PAAC 6.00, AL 4.00" in row["evidence"]
    assert "DU - PAAC = +5.500" in row["evidence"]
    row = C.check([FINAL], _finals({"DU": [4, 8, 6], "PAAC": [5, 7, 6]})).iloc[0]
    assert row["verdict"] == C.UNTESTABLE + " (an interval spans 0)"
    row = C.check([FINAL], _finals({"DU": [1, 2, 1.5], "PAAC": [9, 10, 11]})).iloc[0]
    assert row["verdict"] == C.CONTRADICTED and "PAAC clearly ahead" in row["evidence"]
    row = C.check([FINAL], _finals({"DU": [10, 11], "AL": [3]})).iloc[0]
    assert row["verdict"] == C.UNTESTABLE + " (one run of AL)"         # DU has two
    # a rival with no game in common with DU (possible midway through a grid): no verdict,
    # no crash
    row = C._lead({}, "c", "DU", {"DU": {"Pong": np.ones(3)}, "AL": {"Qbert": np.ones(1)}},
                  "{:.2f}", "")
    assert row["verdict"].startswith(C.UNTESTABLE)
    # midway through a grid: DU has two games, DL one; the means listed are over the game
    # both have (Pong: DU 1.5, DL 3.0), as the gap is, not DU's over its own two (2.5)
    row = C._lead({}, "c", "DU", {"DU": {"Pong": np.array([1.0, 2.0]), "Qbert": np.array([3.5])},
                              "DL": {"Pong": np.array([3.0])}}, "{:.2f}", "")
    assert row["evidence"].startswith("DL 3.00, DU 1.50 (means on Pong, the games every "
                                      "method has run); DU - DL = -1.500")
    row = C.check([FINAL], _finals({"DU": [3], "AL": [4]})).iloc[0]
    assert row["verdict"] == C.UNTESTABLE + ONE_SIDE
    # PAAC clearly ahead over three seeds a side refutes "best of all", though AL has one run
    row = C.check([FINAL], _finals({"DU": [1, 2, 1.5], "PAAC": [9, 10, 11],
                                              "AL": [3]})).iloc[0]
    assert row["verdict"] == C.CONTRADICTED and "PAAC clearly ahead" in row["evidence"]
    assert "DU - PAAC = -8.500 [95% CI" in row["evidence"]
    # the closest rival has three seeds, DL one: the gap to PAAC keeps its interval (the DL run
    # hides nothing about PAAC), and the verdict still names the thin side
    row = C.check([FINAL], _finals({"DU": [4, 8, 6], "PAAC": [5, 8, 7],
                                              "DL": [1]})).iloc[0]
    assert row["verdict"] == C.UNTESTABLE + " (one run of DL)"
    assert "DU - PAAC = -0.667 [95% CI" in row["evidence"]
    assert row["evidence"].endswith("the interval spans 0; no interval against DL from so few "
                                    "runs")
    row = C.check([FINAL], _finals({"DU": [10, 11]})).iloc[0]
    assert row["verdict"] == C.UNTESTABLE + " (no rival run yet)"
    assert "needs DU and another" in row["evidence"]
    # every run of every method scores 0 (Montezuma at 1M): the zero-width interval at 0 is
    # not an interval that "spans 0"; the evidence says what it is
    row = C.check([FINAL], _finals({"DU": [0, 0, 0], "PAAC": [0, 0, 0]})).iloc[0]
    assert row["verdict"] == C.UNTESTABLE + " (all tie)"
    assert "every run of every method scores 0.00, nothing tells them apart" in row["evidence"]
    assert "spans 0" not in row["evidence"]
    row = C.check([FINAL], _finals({"DU": [0, 0, 0], "AL": [0]})).iloc[0]
    assert row["verdict"] == C.UNTESTABLE + " (one run of AL)"
    assert "nothing tells them apart" in row["evidence"]


def _objects(series):
    rows = [(run, step, p, b) for run, pts in series.items() for step, p, b in pts]
    return pd.DataFrame(rows, columns=["run", "step", "paddle", "ball"]).set_index(["run", "step"])


def test_paddle_by_200k_is_per_run_and_cd_best_needs_seeds():
    done = pd.DataFrame({"name": ["cd-s0", "fc-s0"], "cfg.ae_arch": ["cd", "fc"]})
    objects = _objects({"cd-s0": [(100_000, 0.2, 0.0), (200_000, 0.7, 0.1), (300_000, 0.8, 0.3)],
                        "fc-s0": [(100_000, 0.1, 0.0), (200_000, 0.2, 0.0), (300_000, 0.3, 0.1)]})
    v = C.check([PADDLE, CD], C.Evidence(done, objects=objects))
    # one run shows what it shows, and is one run: never a verdict
    assert v["verdict"].tolist() == [C.UNTESTABLE + " (one run)", C.UNTESTABLE + ONE_SIDE]
    assert "first at 200,000" in v["evidence"][0] and "cd 0.55" in v["evidence"][1]
    late = _objects({"cd-s0": [(100_000, 0.2, 0.0), (250_000, 0.6, 0.0)],
                     "fc-s0": [(100_000, 0.1, 0.0), (250_000, 0.9, 0.9)]})
    v = C.check([PADDLE], C.Evidence(done, objects=late))
    assert v["verdict"].tolist() == [C.UNTESTABLE + " (one run)"]
    assert "first at 250,000" in v["evidence"][0]
    # three CD runs: the first step over seeds, before 200k or after it
    cds = pd.DataFrame({"name": ["cd-s0", "cd-s1", "cd-s2"], "cfg.ae_arch": ["cd"] * 3})
    for first, verdict in ((100_000, C.SUPPORTED), (300_000, C.CONTRADICTED)):
        pts = {f"cd-s{s}": [(first + 10_000 * s - 50_000, 0.1, 0.0), (first + 10_000 * s, 0.8, 0.0),
                            (600_000, 0.9, 0.0)] for s in range(3)}
        row = C.check([PADDLE], C.Evidence(cds, objects=_objects(pts))).iloc[0]
        assert row["verdict"] == verdict and row["test"] == C.T_ONE and row["n"] == "3"
    # the interval is in the difference's unit, thousands of steps: 200k - (100k, 110k, 120k)
    # = (100, 90, 80), mean 90, sd 10, t(0.975, 2) 4.3027 x 10 / sqrt(3) = 24.841
    first100 = {f"cd-s{s}": [(100_000 + 10_000 * s, 0.8, 0.0)] for s in range(3)}
    row = C.check([PADDLE], C.Evidence(cds, objects=_objects(first100))).iloc[0]
    assert ("200k - first step, in thousands of steps: +90.0 [95% CI +65.159, +114.841]"
            in row["evidence"])
    # a CD run still to come makes the CD verdict provisional; another architecture's does not
    pending = pd.DataFrame({"name": ["cd-s3", "fc-s3"], "cfg.ae_arch": ["cd", "fc"]})
    row = C.check([PADDLE], C.Evidence(cds, objects=_objects(pts), pending=pending)).iloc[0]
    assert row["evidence"].endswith("; provisional: cd-s3 not COMPLETED yet")
    row = C.check([PADDLE], C.Evidence(done, objects=objects, pending=pending)).iloc[0]
    assert row["verdict"] == C.UNTESTABLE + " (one run)"
    assert row["evidence"].endswith("; provisional: cd-s3 not COMPLETED yet")
    short = _objects({"cd-s0": [(960, 0.0, 0.0)], "fc-s0": [(960, 0.0, 0.0)]})
    v = C.check([PADDLE, CD], C.Evidence(done, objects=short))
    assert v["verdict"].tolist() == [C.UNTESTABLE + " (one run)", C.UNTESTABLE + " (too short)"]
    # three seeds an architecture: CD clearly ahead, then behind
    runs = [f"{a}-s{s}" for a in ("cd", "fc") for s in range(3)]
    done = pd.DataFrame({"name": runs, "cfg.ae_arch": [r[:2] for r in runs]})
    for cd, fc, verdict in ((0.8, 0.3, C.SUPPORTED), (0.3, 0.8, C.CONTRADICTED)):
        objects = _objects({r: [(300_000, (cd if r[:2] == "cd" else fc) + 0.01 * int(r[-1]),
                                 0.0)] for r in runs})
        pending = pd.DataFrame({"name": ["vcd-s0"], "variant": ["vcd"]})
        row = C.check([CD], C.Evidence(done, objects=objects, pending=pending)).iloc[0]
        assert row["verdict"] == verdict
        assert row["evidence"].endswith("provisional: vcd-s0 not COMPLETED yet")


ATT3 = ["attention-s0", "attention-s1", "attention-s2", "mse-s0", "mse-s1", "mse-s2"]


def _attention_done(names):
    return pd.DataFrame({"name": names, "cfg.attention_loss": [n.startswith("att") for n in names]})


@pytest.mark.parametrize("att,mse,verdict", [
    (200_000, None, C.SUPPORTED),          # attention shows the ball, MSE never (to 400k)
    (400_000, 200_000, C.CONTRADICTED),   # MSE first
    (None, None, C.UNTESTABLE),            # neither yet
])
def test_ball_earlier_with_attention_over_seeds(att, mse, verdict):
    def pts(first):
        return [(s, 0.5, 0.6 if first is not None and s >= first else 0.1)
                for s in (200_000, 400_000)]

    objects = _objects({r: pts(att if r.startswith("att") else mse) for r in ATT3})
    assert C.check([BALL],
                   C.Evidence(_attention_done(ATT3), objects=objects))["verdict"][0].startswith(verdict)
    one = _objects({"attention-s0": pts(att), "mse-s0": pts(mse)})
    row = C.check([BALL],
                  C.Evidence(_attention_done(["attention-s0", "mse-s0"]), objects=one)).iloc[0]
    assert row["verdict"] == (C.UNTESTABLE + " (one run a side, no ball yet)"
                              if verdict == C.UNTESTABLE else C.UNTESTABLE + ONE_SIDE)


def test_sharper_with_attention_is_decided_over_the_whole_run_not_at_205k():
    # attention ahead at 200k but behind afterwards: the whole run, not Fig. 6.2's 205k,
    # decides. attention-s0's mean contrast (paddle+ball)/2 at 50k, 200k, 400k, 600k is
    # 0, 0.6, 0.3, 0.3: trapezoid (0.3 * 150k + 0.45 * 200k + 0.3 * 200k) / 550k = 0.355
    # (its paddle 0, 0.8, 0.2, 0.2: (60k + 100k + 40k) / 550k = 0.364; ball (30k + 160k) / 550k
    # = 0.345); mse-s0's 0, 0.5, 0.65, 0.65: (37.5k + 115k + 130k) / 550k = 0.514
    def pts(p200, p_late, seed):
        return [(50_000, 0.0, 0.0), (200_000, p200 + 0.01 * seed, 0.4),
                (400_000, p_late + 0.02 * seed, 0.4), (600_000, p_late + 0.02 * seed, 0.4)]

    objects = _objects({r: pts(0.8, 0.2, int(r[-1])) if r.startswith("att")
                        else pts(0.6, 0.9, int(r[-1])) for r in ATT3})
    row = C.check([SHARP],
                  C.Evidence(_attention_done(ATT3), objects=objects)).iloc[0]
    assert row["verdict"] == C.CONTRADICTED
    ev = row["evidence"]
    assert "to 600,000 steps: attention 0.35 (paddle 0.36, ball 0.35)" in ev
    assert "MSE 0.51 (paddle" in ev and "over the run attention - MSE = -0.16" in ev
    assert "nearest ~205k: attention 0.60 (at 200,000)" in ev and "~2M" not in ev
    # the same runs the other way round: supported
    flipped = _objects({r: pts(0.6, 0.9, int(r[-1])) if r.startswith("att")
                        else pts(0.8, 0.2, int(r[-1])) for r in ATT3})
    row = C.check([SHARP],
                  C.Evidence(_attention_done(ATT3), objects=flipped)).iloc[0]
    assert row["verdict"] == C.SUPPORTED
    # the runs compare over the span they share; the ball out of view at a sample is skipped
    one = _objects({"attention-s0": [(200_000, 1.0, float("nan")), (300_000, 1.0, 0.2),
                                     (2_500_000, 0.0, 0.0)],
                    "mse-s0": [(200_000, 0.99, -0.006), (400_000, 0.9, 0.0)]})
    row = C.check([SHARP],
                  C.Evidence(_attention_done(["attention-s0", "mse-s0"]), objects=one)).iloc[0]
    assert row["verdict"] == C.UNTESTABLE + ONE_SIDE
    assert "to 400,000 steps: attention 0.80 (paddle 1.00, ball 0.20)" in row["evidence"]
    assert "~2M" not in row["evidence"]  # the shared span ends at 400k
    short = _objects({"attention-s0": [(100_000, 1.0, 0.0)], "mse-s0": [(100_000, 1.0, 0.0)]})
    row = C.check([SHARP],
                  C.Evidence(_attention_done(["attention-s0", "mse-s0"]), objects=short)).iloc[0]
    assert row["verdict"] == C.UNTESTABLE + " (too short)" and "before ~205k" in row["evidence"]



def test_verdict_counts_keep_qualified_verdicts_apart():
    table = pd.DataFrame({"verdict": [C.UNTESTABLE + ONE_SIDE, C.SUPPORTED, C.UNTESTABLE,
                                      C.UNTESTABLE + ONE_SIDE, C.CONTRADICTED, C.SIZE_EXCLUDED]})
    assert C.verdict_counts(table) == ("1 supported, 1 contradicted, 1 the thesis's size "
                                       "excluded, 1 not testable, 2 not testable (one run a "
                                       "side)")


@pytest.mark.parametrize("entry,match", [
    ('id = "a"\ncheck = "paddle_by_100k"\nsource = "s"\nquote = "q"\nquantity = "m"',
     "claims\\[0\\].check.*unknown check 'paddle_by_100k'"),
    ('id = "a"\ncheck = "cd_best"\nsource = "s"\nquantity = "m"', "claims\\[0\\].quote"),
    ('id = "a"\ncheck = "raises_average"\nsource = "s"\nquote = "q"\nquantity = "m"\n'
     'bonuses = ["du"]', "claims\\[0\\].comparator.*needs it"),
    ('id = "a"\ncheck = "raises_average"\nsource = "s"\nquote = "q"\nquantity = "m"\n'
     'bonuses = ["du"]\ncomparator = "per_game"', "claims\\[0\\].comparator.*a row of Table 6.1"),
    ('id = "a"\ncheck = "cd_best"\nsource = "s"\nquote = "q"\nquantity = "m"\nlevel = 1',
     "claims\\[0\\].level.*unknown key"),
])
def test_a_bad_register_entry_names_its_key(tmp_path, entry, match):
    from mbpaac.report.checks import check_study
    from mbpaac.study.spec import StudyError, load_study

    p = tmp_path / "s.toml"
    p.write_text('title = "t"\nexperiment = "atari"\n[grid]\nseed = [0]\n[scales.smoke]\n'
                 f'[report]\nsections = ["claims"]\n[[claims]]\n{entry}\n')
    with pytest.raises(StudyError, match=match):
        check_study(load_study(str(p)))


def test_the_old_claims_list_and_a_design_without_its_reason_are_refused(tmp_path):
    from mbpaac.report.checks import check_study
    from mbpaac.study.spec import StudyError, load_study

    p = tmp_path / "s.toml"
    base = 'title = "t"\nexperiment = "atari"\n[grid]\nseed = [0]\n[scales.smoke]\n'
    p.write_text(base + '[report]\nclaims = ["cd_best"]\n')
    with pytest.raises(StudyError, match="report.claims.*registered as"):
        check_study(load_study(str(p)))
    p.write_text(base + '[design]\npaired = true\n')
    with pytest.raises(StudyError, match="design.*the reason"):
        check_study(load_study(str(p)))


def test_every_shipped_claim_quotes_the_thesis_word_for_word():
    from pathlib import Path

    from mbpaac.report.checks import check_study
    from mbpaac.study.spec import load_study

    thesis = Path(__file__).resolve().parents[2] / "shared" / "seed" / "thesis.txt"
    if not thesis.exists():
        pytest.skip("the thesis text is not beside this checkout")
    text = thesis.read_text().replace("\u2019", "'")
    text = " ".join(text.translate({ord(c): None for c in "⁰¹²³⁴⁵⁶⁷⁸⁹"}).split())  # footnotes
    for name in ("bonus_comparison", "no_extrinsic", "ae_architectures", "attention_loss",
                 "appendix_c"):
        st = load_study(name)
        check_study(st)
        assert st.data["claims"], name
        for c in st.data["claims"]:
            for piece in c["quote"].split("[...]"):
                assert " ".join(piece.split()) in text, (name, c["id"], piece)


def test_of_two_du_variants_the_one_otherwise_like_the_baseline_is_du():
    from mbpaac.report.common import variant_with

    runs = pd.DataFrame({"variant": ["PAAC", "DU", "DU-beta_code", "PAAC", "DU"],
                         "cfg.bonus": ["none", "du", "du", "none", "du"],
                         "cfg.game": ["Pong", "Pong", "Pong", "Breakout", "Breakout"],
                         "cfg.seed": [0, 0, 0, 1, 1],
                         "cfg.beta_schedule": ["text", "text", "code", "text", "text"],
                         "cfg.lr_annealing_steps": [8e7, 8e7, 8e7, 1e6, 1e6]})
    assert variant_with(runs, "du") == "DU" and variant_with(runs, "none") == "PAAC"
    assert variant_with(runs, "bdu") is None
    tie = runs.assign(**{"cfg.beta_schedule": "text"})    # two DU variants alike: ambiguous
    assert variant_with(tie, "du") is None


def test_a_per_game_claim_lists_only_that_games_pending_runs():
    ev = _finals({"DU": [10, 11, 12], "PAAC": [5, 6, 5.5]})
    ev.pending = pd.DataFrame({"name": ["Breakout-AL-s0", "Pong-DU-s0"], "variant": ["AL", "DU"],
                               "game": ["Breakout", "Pong"]})
    row = C.check([FINAL], ev).iloc[0]
    assert "provisional: Breakout-AL-s0 not COMPLETED yet" in row["evidence"]
    assert "Pong-DU-s0" not in row["evidence"]


def test_best_of_all_methods_waits_for_the_rivals_not_run_yet_but_a_clear_loss_does_not():
    claim = "x: DU's final score is the best of all methods on Breakout"
    ev = _finals({"DU": [10, 11, 12], "PAAC": [5, 6, 5.5]})
    ev.pending = pd.DataFrame({"name": ["Breakout-AL-s0", "Breakout-BDU-s0", "Pong-DL-s0"],
                               "variant": ["AL", "BDU", "DL"],
                               "game": ["Breakout", "Breakout", "Pong"]})
    row = C.check([FINAL], ev).iloc[0]
    assert (row["claim"], row["verdict"]) == (claim, C.UNTESTABLE + " (AL, BDU not run yet)")
    assert "ahead of PAAC, the rivals run so far" in row["evidence"]
    ev.pending = ev.pending[ev.pending["game"] == "Pong"]          # only another game's run
    assert C.check([FINAL], ev).iloc[0]["verdict"] == C.SUPPORTED
    behind = _finals({"DU": [1, 2, 1.5], "PAAC": [9, 10, 11]})
    behind.pending = pd.DataFrame({"name": ["Breakout-AL-s0"], "variant": ["AL"],
                                   "game": ["Breakout"]})
    assert C.check([FINAL], behind).iloc[0]["verdict"] == C.CONTRADICTED
