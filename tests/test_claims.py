"""The thesis's Atari claims as checks, on fabricated tables small enough to read."""
import numpy as np
import pandas as pd
import pytest

from mbpaac.report import claims as C
from mbpaac.report import metrics as M
from mbpaac.report.claims import ATARI_CLAIMS


def test_every_claim_name_the_study_layer_allows_has_a_check():
    assert tuple(C.CLAIMS) == ATARI_CLAIMS


def _auc(rows):
    return pd.DataFrame(rows, columns=["game", "variant", "seed", "auc_ratio_random_shifted"])


def _verdicts(df):
    return dict(zip(df["claim"], df["verdict"]))


def _done(auc, bonus=None):
    """A done table with one run per AUC row's variant, its cfg.bonus from `bonus` (label
    -> bonus; by default the label in lower case): the claims find DU and PAAC by config."""
    bonus = bonus or {}
    v = sorted(set(auc["variant"]))
    return pd.DataFrame({"variant": v, "cfg.bonus": [bonus.get(x, x.lower()) for x in v]})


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


ONE_SIDE = " (one run a side)"


def test_bonus_ratios_decide_matches_paac_and_du_best_by_intervals_over_seeds():
    auc = _auc([("Breakout", "DU", s, r) for s, r in enumerate([1.3, 1.2, 1.25])]
               + [("Breakout", "DL", s, r) for s, r in enumerate([0.8, 0.7, 0.75])]
               + [("Breakout", "AL", s, r) for s, r in enumerate([0.9, 1.1, 1.0])])
    v = _verdicts(C.check(["bonus_matches_paac", "du_best"], C.Evidence(_done(auc), auc)))
    matches = "6.4: {}'s AUC at least matches PAAC's (ratio >= 1)"
    assert v[matches.format("DU")] == C.SUPPORTED                   # interval above 1
    assert v[matches.format("DL")] == C.NOT_SUPPORTED               # interval below 1
    assert v[matches.format("AL")] == C.UNTESTABLE                  # interval spans 1
    assert v["6.4: DU has the best AUC ratio of the bonuses"] == C.SUPPORTED
    pending = pd.DataFrame({"name": ["Breakout-DL-s3"], "variant": ["DL"]})
    rows = C.check(["bonus_matches_paac", "du_best"],
                   C.Evidence(_done(auc), auc, pending=pending)).set_index("claim")
    assert "provisional: Breakout-DL-s3" in rows.loc[matches.format("DL"), "evidence"]
    assert "provisional" not in rows.loc[matches.format("DU"), "evidence"]  # DL's run: not DU's
    assert "[95% CI" in rows.loc[matches.format("AL"), "evidence"]
    auc.loc[0, "auc_ratio_random_shifted"] = np.nan                  # PAAC at random level
    v = _verdicts(C.check(["du_best"], C.Evidence(_done(auc), auc)))
    assert v["6.4: DU has the best AUC ratio of the bonuses"] == C.UNTESTABLE


def test_claims_find_du_by_its_config_not_its_label():
    auc = _auc([("Breakout", "MC dropout", s, r) for s, r in enumerate([1.3, 1.2, 1.25])]
               + [("Breakout", "DL", s, r) for s, r in enumerate([0.8, 0.7, 0.75])])
    best = "6.4: DU has the best AUC ratio of the bonuses"
    renamed = C.Evidence(_done(auc, {"MC dropout": "du"}), auc)
    row = C.check(["du_best"], renamed).set_index("claim").loc[best]
    assert row["verdict"] == C.SUPPORTED and "MC dropout - DL = +0.500" in row["evidence"]
    # no run with bonus = "du" (or two variants of it): no DU to compare, whatever the labels
    for bonus in ({"MC dropout": "al"}, {"MC dropout": "du", "DL": "du"}):
        row = C.check(["du_best"], C.Evidence(_done(auc, bonus), auc)).iloc[0]
        assert row["verdict"] == C.UNTESTABLE and "needs DU" in row["evidence"]


def test_auc_claims_on_one_or_two_runs_a_side_say_so_in_the_verdict():
    auc = _auc([("Breakout", "DU", 0, 0.87), ("Breakout", "DU", 1, 0.9),
                ("Breakout", "AL", 0, 0.5), ("Breakout", "DL", 0, 1.5)])
    rows = C.check(["bonus_matches_paac", "du_best"],
                   C.Evidence(_done(auc), auc)).set_index("claim")
    matches = "6.4: {}'s AUC at least matches PAAC's (ratio >= 1)"
    # far from 1 either way, and still no verdict from one run: never plain "supported"
    assert rows.loc[matches.format("AL"), "verdict"] == C.UNTESTABLE + ONE_SIDE
    assert rows.loc[matches.format("DL"), "verdict"] == C.UNTESTABLE + ONE_SIDE
    # two runs give a t interval on one degree of freedom: -0.115 +- 12.71 * 0.015
    du = rows.loc[matches.format("DU")]
    assert du["verdict"] == C.UNTESTABLE and "(SE 0.015)" in du["evidence"]
    assert "[95% CI -0.306, +0.076]: the interval spans 0" in du["evidence"]
    best = rows.loc["6.4: DU has the best AUC ratio of the bonuses"]
    # DU has two runs, AL and DL one each: the verdict says which side is that thin
    assert best["verdict"] == C.UNTESTABLE + " (one run of AL, DL)"
    assert "DU - DL = -0.615" in best["evidence"]


def test_five_games_of_one_seed_are_still_one_run_a_side_and_three_seeds_give_an_interval():
    games = ["Pong", "Breakout", "Seaquest", "Qbert", "Montezuma"]
    one = _auc([(g, "DU", 0, 1.2) for g in games])
    row = C.check(["bonus_matches_paac"], C.Evidence(pd.DataFrame(), one)).iloc[0]
    assert row["verdict"] == C.UNTESTABLE + ONE_SIDE and "5 games" in row["evidence"]
    three = _auc([(g, "DU", s, 1.2 + 0.01 * s) for g in games for s in range(3)])
    row = C.check(["bonus_matches_paac"], C.Evidence(pd.DataFrame(), three)).iloc[0]
    assert row["verdict"] == C.SUPPORTED and "[95% CI +0.2" in row["evidence"]


def test_the_verdict_names_the_games_with_one_run_a_side_when_others_have_more():
    auc = _auc([("Breakout", "DU", s, 1.0 + 0.1 * s) for s in range(3)]
               + [("Qbert", "DU", 0, 0.9), ("Seaquest", "DU", 0, 1.1)]
               + [("Breakout", "AL", 0, 0.8), ("Qbert", "AL", 0, 0.7)])
    rows = C.check(["bonus_matches_paac", "du_best"],
                   C.Evidence(_done(auc), auc)).set_index("claim")
    matches = "6.4: {}'s AUC at least matches PAAC's (ratio >= 1)"
    # DU: three seeds on Breakout, one on Qbert and Seaquest
    assert rows.loc[matches.format("DU"), "verdict"] == (
        C.UNTESTABLE + " (one run a side on Qbert, Seaquest)")
    # AL: one run on every game it has: nothing to single out
    assert rows.loc[matches.format("AL"), "verdict"] == C.UNTESTABLE + ONE_SIDE
    # DU against AL: one AL run on each game both have
    best = rows.loc["6.4: DU has the best AUC ratio of the bonuses", "verdict"]
    assert best == C.UNTESTABLE + ONE_SIDE


def test_a_gap_over_other_games_than_the_means_names_its_games():
    # DU and DL on Breakout and Qbert, AL on Breakout only: the means are over Breakout (the
    # one game every method has), DU - DL over both games the pair has: (0.1 - 0.05) / 2
    auc = _auc([("Breakout", "DU", 0, 1.2), ("Qbert", "DU", 0, 1.0),
                ("Breakout", "DL", 0, 1.1), ("Qbert", "DL", 0, 1.05),
                ("Breakout", "AL", 0, 0.5)])
    row = C.check(["du_best"], C.Evidence(_done(auc), auc)).iloc[0]
    assert "(means on Breakout, the games every method has run)" in row["evidence"]
    assert "DU - DL = +0.025 (on Breakout, Qbert)" in row["evidence"]
    # once every method has every game, the gap's games are the means' and go unsaid
    auc = pd.concat([auc, _auc([("Qbert", "AL", 0, 0.6)])], ignore_index=True)
    row = C.check(["du_best"], C.Evidence(_done(auc), auc)).iloc[0]
    assert "DU - DL = +0.025: no interval" in row["evidence"]
    assert "(on " not in row["evidence"] and "(means on" not in row["evidence"]


def test_beats_random_needs_the_interval_above_the_random_score_and_says_one_run():
    done = pd.DataFrame({"name": ["a", "b", "c"], "variant": ["DU", "DL", "DU"],
                         "game": ["Breakout"] * 3})
    returns = {"a": [3.0, 4.0, 5.0, 4.0], "b": [0.0, 4.0, 1.0, 3.0], "c": [9.0]}
    rows = C.check(["beats_random"], C.Evidence(done, eval_returns=returns))
    assert rows["verdict"].tolist() == [C.SUPPORTED + " (one run)", C.NOT_SUPPORTED + " (one run)",
                                        C.UNTESTABLE + " (one run)"]
    assert "random 1.7" in rows["evidence"][0]


def _finals(means: dict[str, list[float]]):
    """variant -> each run's mean evaluation: a done table and two episodes per run."""
    names = [(f"{v}{i}", v) for v, m in means.items() for i in range(len(m))]
    done = pd.DataFrame({"name": [n for n, _ in names], "variant": [v for _, v in names],
                         "game": ["Breakout"] * len(names),
                         "cfg.bonus": [{"PAAC": "none"}.get(v, v.lower()) for _, v in names]})
    returns = {f"{v}{i}": [x - 1, x + 1] for v, m in means.items() for i, x in enumerate(m)}
    return C.Evidence(done, eval_returns=returns)


def test_du_best_final_compares_the_methods_over_seeds():
    claim = "6.4: DU's final score is the best of all methods on Breakout (Table 6.2)"
    row = C.check(["du_best_final"], _finals({"DU": [10, 11, 12], "PAAC": [5, 6, 5.5],
                                              "AL": [3, 4, 3.5]})).iloc[0]
    assert (row["claim"], row["verdict"]) == (claim, C.SUPPORTED)
    assert "best runs: DU 12.00, PAAC 6.00, AL 4.00" in row["evidence"]
    assert "DU - PAAC = +5.500" in row["evidence"]
    row = C.check(["du_best_final"], _finals({"DU": [4, 8, 6], "PAAC": [5, 7, 6]})).iloc[0]
    assert row["verdict"] == C.UNTESTABLE and "spans 0" in row["evidence"]
    row = C.check(["du_best_final"], _finals({"DU": [1, 2, 1.5], "PAAC": [9, 10, 11]})).iloc[0]
    assert row["verdict"] == C.NOT_SUPPORTED and "PAAC clearly ahead" in row["evidence"]
    row = C.check(["du_best_final"], _finals({"DU": [10, 11], "AL": [3]})).iloc[0]
    assert row["verdict"] == C.UNTESTABLE + " (one run of AL)"         # DU has two
    # a rival with no game in common with DU (possible midway through a grid): no verdict,
    # no crash
    row = C._lead("c", "DU", {"DU": {"Pong": np.ones(3)}, "AL": {"Qbert": np.ones(1)}},
                  "{:.2f}", "")
    assert row["verdict"].startswith(C.UNTESTABLE)
    # midway through a grid: DU has two games, DL one; the means listed are over the game
    # both have (Pong: DU 1.5, DL 3.0), as the gap is, not DU's over its own two (2.5)
    row = C._lead("c", "DU", {"DU": {"Pong": np.array([1.0, 2.0]), "Qbert": np.array([3.5])},
                              "DL": {"Pong": np.array([3.0])}}, "{:.2f}", "")
    assert row["evidence"].startswith("DL 3.00, DU 1.50 (means on Pong, the games every "
                                      "method has run); DU - DL = -1.500")
    row = C.check(["du_best_final"], _finals({"DU": [3], "AL": [4]})).iloc[0]
    assert row["verdict"] == C.UNTESTABLE + ONE_SIDE
    # PAAC clearly ahead over three seeds a side refutes "best of all", though AL has one run
    row = C.check(["du_best_final"], _finals({"DU": [1, 2, 1.5], "PAAC": [9, 10, 11],
                                              "AL": [3]})).iloc[0]
    assert row["verdict"] == C.NOT_SUPPORTED and "PAAC clearly ahead" in row["evidence"]
    assert "DU - PAAC = -8.500 [95% CI" in row["evidence"]
    # the closest rival has three seeds, DL one: the gap to PAAC keeps its interval (the DL run
    # hides nothing about PAAC), and the verdict still names the thin side
    row = C.check(["du_best_final"], _finals({"DU": [4, 8, 6], "PAAC": [5, 8, 7],
                                              "DL": [1]})).iloc[0]
    assert row["verdict"] == C.UNTESTABLE + " (one run of DL)"
    assert "DU - PAAC = -0.667 [95% CI" in row["evidence"]
    assert row["evidence"].endswith("the interval spans 0; no interval against DL from so few "
                                    "runs")
    row = C.check(["du_best_final"], _finals({"DU": [10, 11]})).iloc[0]
    assert row["verdict"] == C.UNTESTABLE and "needs DU and another" in row["evidence"]
    # every run of every method scores 0 (Montezuma at 1M): the zero-width interval at 0 is
    # not an interval that "spans 0"; the evidence says what it is
    row = C.check(["du_best_final"], _finals({"DU": [0, 0, 0], "PAAC": [0, 0, 0]})).iloc[0]
    assert row["verdict"] == C.UNTESTABLE
    assert "every run of every method scores 0.00, nothing tells them apart" in row["evidence"]
    assert "spans 0" not in row["evidence"]
    row = C.check(["du_best_final"], _finals({"DU": [0, 0, 0], "AL": [0]})).iloc[0]
    assert row["verdict"] == C.UNTESTABLE + " (one run of AL)"
    assert "nothing tells them apart" in row["evidence"]


def _objects(series):
    rows = [(run, step, p, b) for run, pts in series.items() for step, p, b in pts]
    return pd.DataFrame(rows, columns=["run", "step", "paddle", "ball"]).set_index(["run", "step"])


def test_paddle_by_200k_is_per_run_and_cd_best_needs_seeds():
    done = pd.DataFrame({"name": ["cd-s0", "fc-s0"], "cfg.ae_arch": ["cd", "fc"]})
    objects = _objects({"cd-s0": [(100_000, 0.2, 0.0), (200_000, 0.7, 0.1), (300_000, 0.8, 0.3)],
                        "fc-s0": [(100_000, 0.1, 0.0), (200_000, 0.2, 0.0), (300_000, 0.3, 0.1)]})
    v = C.check(["paddle_by_200k", "cd_best"], C.Evidence(done, objects=objects))
    assert v["verdict"].tolist() == [C.SUPPORTED + " (one run)", C.UNTESTABLE + ONE_SIDE]
    assert "first at 200,000" in v["evidence"][0] and "cd 0.55" in v["evidence"][1]
    late = _objects({"cd-s0": [(100_000, 0.2, 0.0), (250_000, 0.6, 0.0)],
                     "fc-s0": [(100_000, 0.1, 0.0), (250_000, 0.9, 0.9)]})
    v = C.check(["paddle_by_200k"], C.Evidence(done, objects=late))
    assert v["verdict"].tolist() == [C.NOT_SUPPORTED + " (one run)"]
    short = _objects({"cd-s0": [(960, 0.0, 0.0)], "fc-s0": [(960, 0.0, 0.0)]})
    v = C.check(["paddle_by_200k", "cd_best"], C.Evidence(done, objects=short))
    assert v["verdict"].tolist() == [C.UNTESTABLE + " (one run)", C.UNTESTABLE]
    # three seeds an architecture: CD clearly ahead, then behind
    runs = [f"{a}-s{s}" for a in ("cd", "fc") for s in range(3)]
    done = pd.DataFrame({"name": runs, "cfg.ae_arch": [r[:2] for r in runs]})
    for cd, fc, verdict in ((0.8, 0.3, C.SUPPORTED), (0.3, 0.8, C.NOT_SUPPORTED)):
        objects = _objects({r: [(300_000, (cd if r[:2] == "cd" else fc) + 0.01 * int(r[-1]),
                                 0.0)] for r in runs})
        pending = pd.DataFrame({"name": ["vcd-s0"], "variant": ["vcd"]})
        row = C.check(["cd_best"], C.Evidence(done, objects=objects, pending=pending)).iloc[0]
        assert row["verdict"] == verdict
        assert row["evidence"].endswith("provisional: vcd-s0 not COMPLETED yet")


ATT3 = ["attention-s0", "attention-s1", "attention-s2", "mse-s0", "mse-s1", "mse-s2"]


def _attention_done(names):
    return pd.DataFrame({"name": names, "cfg.attention_loss": [n.startswith("att") for n in names]})


@pytest.mark.parametrize("att,mse,verdict", [
    (200_000, None, C.SUPPORTED),          # attention shows the ball, MSE never (to 400k)
    (400_000, 200_000, C.NOT_SUPPORTED),   # MSE first
    (None, None, C.UNTESTABLE),            # neither yet
])
def test_ball_earlier_with_attention_over_seeds(att, mse, verdict):
    def pts(first):
        return [(s, 0.5, 0.6 if first is not None and s >= first else 0.1)
                for s in (200_000, 400_000)]

    objects = _objects({r: pts(att if r.startswith("att") else mse) for r in ATT3})
    assert C.check(["ball_earlier_with_attention"],
                   C.Evidence(_attention_done(ATT3), objects=objects))["verdict"][0] == verdict
    one = _objects({"attention-s0": pts(att), "mse-s0": pts(mse)})
    row = C.check(["ball_earlier_with_attention"],
                  C.Evidence(_attention_done(["attention-s0", "mse-s0"]), objects=one)).iloc[0]
    assert row["verdict"] == (C.UNTESTABLE if verdict == C.UNTESTABLE else C.UNTESTABLE + ONE_SIDE)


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
    row = C.check(["sharper_with_attention"],
                  C.Evidence(_attention_done(ATT3), objects=objects)).iloc[0]
    assert row["verdict"] == C.NOT_SUPPORTED
    ev = row["evidence"]
    assert "to 600,000 steps: attention 0.35 (paddle 0.36, ball 0.35)" in ev
    assert "MSE 0.51 (paddle" in ev and "over the run attention - MSE = -0.16" in ev
    assert "nearest ~205k: attention 0.60 (at 200,000)" in ev and "~2M" not in ev
    # the same runs the other way round: supported
    flipped = _objects({r: pts(0.6, 0.9, int(r[-1])) if r.startswith("att")
                        else pts(0.8, 0.2, int(r[-1])) for r in ATT3})
    row = C.check(["sharper_with_attention"],
                  C.Evidence(_attention_done(ATT3), objects=flipped)).iloc[0]
    assert row["verdict"] == C.SUPPORTED
    # the runs compare over the span they share; the ball out of view at a sample is skipped
    one = _objects({"attention-s0": [(200_000, 1.0, float("nan")), (300_000, 1.0, 0.2),
                                     (2_500_000, 0.0, 0.0)],
                    "mse-s0": [(200_000, 0.99, -0.006), (400_000, 0.9, 0.0)]})
    row = C.check(["sharper_with_attention"],
                  C.Evidence(_attention_done(["attention-s0", "mse-s0"]), objects=one)).iloc[0]
    assert row["verdict"] == C.UNTESTABLE + ONE_SIDE
    assert "to 400,000 steps: attention 0.80 (paddle 1.00, ball 0.20)" in row["evidence"]
    assert "~2M" not in row["evidence"]  # the shared span ends at 400k
    short = _objects({"attention-s0": [(100_000, 1.0, 0.0)], "mse-s0": [(100_000, 1.0, 0.0)]})
    row = C.check(["sharper_with_attention"],
                  C.Evidence(_attention_done(["attention-s0", "mse-s0"]), objects=short)).iloc[0]
    assert row["verdict"] == C.UNTESTABLE and "before ~205k" in row["evidence"]


def test_verdict_counts_keep_qualified_verdicts_apart():
    table = pd.DataFrame({"verdict": [C.UNTESTABLE + ONE_SIDE, C.SUPPORTED, C.UNTESTABLE,
                                      C.UNTESTABLE + ONE_SIDE, C.NOT_SUPPORTED + " (one run)"]})
    assert C.verdict_counts(table) == ("1 supported, 1 not supported (one run), 1 not testable "
                                       "at this scale, 2 not testable at this scale (one run a "
                                       "side)")


def test_an_unknown_claim_in_a_study_file_names_the_key(tmp_path):
    from mbpaac.study.spec import StudyError, load_study

    p = tmp_path / "s.toml"
    p.write_text('title = "t"\nexperiment = "atari"\n[grid]\nseed = [0]\n[scales.smoke]\n'
                 '[report]\nsections = ["claims"]\nclaims = ["paddle_by_100k"]\n')
    from mbpaac.report.checks import check_study

    with pytest.raises(StudyError, match="report.claims.*unknown claim 'paddle_by_100k'"):
        check_study(load_study(str(p)))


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
    row = C.check(["du_best_final"], ev).iloc[0]
    assert "provisional: Breakout-AL-s0 not COMPLETED yet" in row["evidence"]
    assert "Pong-DU-s0" not in row["evidence"]


def test_a_game_whose_ratio_is_undefined_is_left_out_and_named_not_the_whole_claim():
    # four games of three DU seeds at 1.2; Montezuma's PAAC is at random level (NaN ratios)
    games = ["Pong", "Breakout", "Seaquest", "Qbert"]
    rows = [(g, "DU", s, 1.2) for g in games for s in range(3)]
    rows += [("MontezumaRevenge", "DU", s, np.nan) for s in range(3)]
    rows += [(g, "AL", s, 0.8) for g in games for s in range(3)]
    auc = _auc(rows)
    got = C.check(["bonus_matches_paac", "du_best"], C.Evidence(_done(auc), auc)).set_index("claim")
    du = got.loc["6.4: DU's AUC at least matches PAAC's (ratio >= 1)"]
    assert du["verdict"] == C.SUPPORTED and "over 4 games" in du["evidence"]
    assert "MontezumaRevenge left out (ratio undefined" in du["evidence"]
    best = got.loc["6.4: DU has the best AUC ratio of the bonuses"]
    assert best["verdict"] == C.SUPPORTED and "DU - AL = +0.400" in best["evidence"]
    assert "MontezumaRevenge left out" in best["evidence"]
    # every game undefined: no ratio to speak of
    nan = _auc([("MontezumaRevenge", "DU", s, np.nan) for s in range(3)])
    row = C.check(["bonus_matches_paac"], C.Evidence(_done(nan), nan)).iloc[0]
    assert row["verdict"] == C.UNTESTABLE and "undefined" in row["evidence"]


def test_best_of_all_methods_waits_for_the_rivals_not_run_yet_but_a_clear_loss_does_not():
    claim = "6.4: DU's final score is the best of all methods on Breakout (Table 6.2)"
    ev = _finals({"DU": [10, 11, 12], "PAAC": [5, 6, 5.5]})
    ev.pending = pd.DataFrame({"name": ["Breakout-AL-s0", "Breakout-BDU-s0", "Pong-DL-s0"],
                               "variant": ["AL", "BDU", "DL"],
                               "game": ["Breakout", "Breakout", "Pong"]})
    row = C.check(["du_best_final"], ev).iloc[0]
    assert (row["claim"], row["verdict"]) == (claim, C.UNTESTABLE + " (AL, BDU not run yet)")
    assert "ahead of PAAC, the rivals run so far" in row["evidence"]
    ev.pending = ev.pending[ev.pending["game"] == "Pong"]          # only another game's run
    assert C.check(["du_best_final"], ev).iloc[0]["verdict"] == C.SUPPORTED
    behind = _finals({"DU": [1, 2, 1.5], "PAAC": [9, 10, 11]})
    behind.pending = pd.DataFrame({"name": ["Breakout-AL-s0"], "variant": ["AL"],
                                   "game": ["Breakout"]})
    assert C.check(["du_best_final"], behind).iloc[0]["verdict"] == C.NOT_SUPPORTED
    # the AUC claim: DU ahead of DL, AL's runs all pending
    auc = _auc([("Breakout", "DU", s, 1.3) for s in range(3)]
               + [("Breakout", "DL", s, 0.8 + 0.01 * s) for s in range(3)])
    pending = pd.DataFrame({"name": ["Breakout-AL-s0", "Breakout-PAAC-s3"],
                            "variant": ["AL", "PAAC"], "game": ["Breakout"] * 2})
    done = _done(pd.concat([auc, _auc([("Breakout", "PAAC", 0, 1.0)])]), {"PAAC": "none"})
    row = C.check(["du_best"], C.Evidence(done, auc, pending=pending)).iloc[0]
    assert row["verdict"] == C.UNTESTABLE + " (AL not run yet)"     # PAAC is no rival here
