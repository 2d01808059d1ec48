"""The thesis's Atari claims as checks, on fabricated tables small enough to read."""
import numpy as np
import pandas as pd
import pytest

from mbpaac.report import claims as C
from mbpaac.study.spec import ATARI_CLAIMS


def test_every_claim_name_the_study_layer_allows_has_a_check():
    assert tuple(C.CLAIMS) == ATARI_CLAIMS


def _auc(rows):
    return pd.DataFrame(rows, columns=["game", "variant", "seed", "auc_ratio_random_shifted"])


def _verdicts(df):
    return dict(zip(df["claim"], df["verdict"]))


def test_bonus_ratios_decide_matches_paac_and_du_best():
    auc = _auc([("Breakout", "DU", 0, 1.3), ("Breakout", "DU", 1, 1.1),
                ("Breakout", "DL", 0, 0.8), ("Breakout", "AL", 0, 0.9),
                ("Breakout", "AL", 1, 1.2)])
    ev = C.Evidence(pd.DataFrame(), auc)
    v = _verdicts(C.check(["bonus_matches_paac", "du_best"], ev))
    assert v["6.4: DU's AUC at least matches PAAC's (ratio >= 1)"] == C.SUPPORTED
    assert v["6.4: DL's AUC at least matches PAAC's (ratio >= 1)"] == C.NOT_SUPPORTED
    assert v["6.4: AL's AUC at least matches PAAC's (ratio >= 1)"] == C.UNTESTABLE  # seeds split
    assert v["6.4: DU has the best AUC ratio of the bonuses"] == C.SUPPORTED
    pending = pd.DataFrame({"name": ["Breakout-DL-s1"], "variant": ["DL"]})
    ev = C.Evidence(pd.DataFrame(), auc, pending=pending)
    ev_rows = C.check(["bonus_matches_paac", "du_best"], ev).set_index("claim")["evidence"]
    matches = "6.4: {}'s AUC at least matches PAAC's (ratio >= 1)"
    assert "provisional: Breakout-DL-s1" in ev_rows[matches.format("DL")]
    assert "provisional" not in ev_rows[matches.format("DU")]      # DL's pending run: not DU's
    assert "provisional: Breakout-DL-s1" in ev_rows["6.4: DU has the best AUC ratio of the bonuses"]
    auc.loc[0, "auc_ratio_random_shifted"] = np.nan                 # PAAC at random level
    v = _verdicts(C.check(["du_best"], C.Evidence(pd.DataFrame(), auc)))
    assert v["6.4: DU has the best AUC ratio of the bonuses"] == C.UNTESTABLE


def test_auc_claims_weigh_the_ratios_against_the_seed_noise():
    auc = _auc([("Breakout", "DU", 0, 0.87), ("Breakout", "AL", 0, 0.84),
                ("Breakout", "DL", 0, 0.95)])
    matches = "6.4: {}'s AUC at least matches PAAC's (ratio >= 1)"
    best = "6.4: DU has the best AUC ratio of the bonuses"
    # PAAC's seeds differ by 0.10: 1 / 1.1 = 0.909 < DL's 0.95, so DL is within noise of 1
    ev = C.Evidence(pd.DataFrame(), auc, auc_noise=0.10)
    rows = C.check(["bonus_matches_paac", "du_best"], ev).set_index("claim")
    assert rows.loc[matches.format("DU"), "verdict"] == C.NOT_SUPPORTED
    assert rows.loc[matches.format("DL"), "verdict"] == C.UNTESTABLE
    assert "seed noise 0.100" in rows.loc[matches.format("DL"), "evidence"]
    assert rows.loc[best, "verdict"] == C.NOT_SUPPORTED                  # DL leads anyway
    auc.loc[2, "auc_ratio_random_shifted"] = 0.5
    rows = C.check(["du_best"], C.Evidence(pd.DataFrame(), auc, auc_noise=0.10))
    assert rows["verdict"][0] == C.NOT_SUPPORTED and "a tie" in rows["evidence"][0]  # 0.87/0.84
    rows = C.check(["du_best"], C.Evidence(pd.DataFrame(), auc, auc_noise=0.02))
    assert rows["verdict"][0] == C.SUPPORTED                               # 1.036 > 1.02
    rows = C.check(["du_best"], C.Evidence(pd.DataFrame(), auc))           # one PAAC seed
    assert rows["verdict"][0] == C.SUPPORTED and "seed noise" not in rows["evidence"][0]


def test_beats_random_needs_the_interval_above_the_random_score():
    done = pd.DataFrame({"name": ["a", "b", "c"], "variant": ["DU", "DL", "DU"],
                         "game": ["Breakout"] * 3})
    returns = {"a": [3.0, 4.0, 5.0, 4.0], "b": [0.0, 4.0, 1.0, 3.0], "c": [9.0]}
    rows = C.check(["beats_random"], C.Evidence(done, eval_returns=returns))
    assert rows["verdict"].tolist() == [C.SUPPORTED, C.NOT_SUPPORTED, C.UNTESTABLE]
    assert "random 1.7" in rows["evidence"][0]


def test_du_best_final_compares_best_runs_and_needs_the_gap_outside_the_noise():
    done = pd.DataFrame({"name": ["du0", "du1", "paac0", "al0"],
                         "variant": ["DU", "DU", "PAAC", "AL"], "game": ["Breakout"] * 4})
    claim = "6.4: DU's final score is the best of all methods on Breakout (Table 6.2)"
    clear = {"du0": [9.0, 10.0, 11.0, 10.0], "du1": [1.0, 2.0, 1.0, 2.0],   # du0 is DU's best
             "paac0": [5.0, 6.0, 5.0, 6.0], "al0": [3.0, 4.0, 3.0, 4.0]}
    row = C.check(["du_best_final"], C.Evidence(done, eval_returns=clear)).iloc[0]
    assert (row["claim"], row["verdict"]) == (claim, C.SUPPORTED)
    # gap 10 - 5.5 = 4.5; Welch by hand: se = sqrt((2/3)/4 + (1/3)/4) = 0.5,
    # df = 0.25^2 / ((1/6)^2/3 + (1/12)^2/3) = 5.4, t(0.975, 5.4) = 2.514: 4.5 -+ 1.26
    assert "DU - PAAC = +4.50 [95% CI +3.24, +5.76]" in row["evidence"]
    noisy = dict(clear, du0=[0.0, 14.0, 2.0, 8.0])       # mean 6 > 5.5, spread far wider
    row = C.check(["du_best_final"], C.Evidence(done, eval_returns=noisy)).iloc[0]
    assert row["verdict"] == C.NOT_SUPPORTED and "within noise" in row["evidence"]
    behind = dict(clear, paac0=[12.0, 13.0, 12.0, 13.0])
    row = C.check(["du_best_final"], C.Evidence(done, eval_returns=behind)).iloc[0]
    assert row["verdict"] == C.NOT_SUPPORTED and "DU - PAAC = -2.50" in row["evidence"]
    row = C.check(["du_best_final"], C.Evidence(done[done.variant == "DU"],
                                                 eval_returns=clear)).iloc[0]
    assert row["verdict"] == C.UNTESTABLE
    one = {k: v[:1] for k, v in clear.items()}                # one episode each: no interval
    row = C.check(["du_best_final"], C.Evidence(done, eval_returns=one)).iloc[0]
    assert row["verdict"] == C.UNTESTABLE and "nan" not in row["evidence"]


def _objects(series):
    rows = [(run, step, p, b) for run, pts in series.items() for step, p, b in pts]
    return pd.DataFrame(rows, columns=["run", "step", "paddle", "ball"]).set_index(["run", "step"])


def test_paddle_by_200k_and_cd_best_read_the_contrast_over_steps():
    done = pd.DataFrame({"name": ["cd-s0", "fc-s0"], "cfg.ae_arch": ["cd", "fc"]})
    objects = _objects({"cd-s0": [(100_000, 0.2, 0.0), (200_000, 0.7, 0.1), (300_000, 0.8, 0.3)],
                        "fc-s0": [(100_000, 0.1, 0.0), (200_000, 0.2, 0.0), (300_000, 0.3, 0.1)]})
    v = C.check(["paddle_by_200k", "cd_best"], C.Evidence(done, objects=objects))
    assert v["verdict"].tolist() == [C.SUPPORTED, C.SUPPORTED]
    assert "first at 200,000" in v["evidence"][0] and "cd 0.55" in v["evidence"][1]
    late = _objects({"cd-s0": [(100_000, 0.2, 0.0), (250_000, 0.6, 0.0)],
                     "fc-s0": [(100_000, 0.1, 0.0), (250_000, 0.9, 0.9)]})
    v = C.check(["paddle_by_200k", "cd_best"], C.Evidence(done, objects=late))
    assert v["verdict"].tolist() == [C.NOT_SUPPORTED, C.NOT_SUPPORTED]
    pending = pd.DataFrame({"name": ["vcd-s0"], "variant": ["vcd"]})   # a cell not run yet
    row = C.check(["cd_best"], C.Evidence(done, objects=objects, pending=pending)).iloc[0]
    assert row["verdict"] == C.SUPPORTED
    assert row["evidence"].endswith("provisional: vcd-s0 not COMPLETED yet")
    short = _objects({"cd-s0": [(960, 0.0, 0.0)], "fc-s0": [(960, 0.0, 0.0)]})
    v = C.check(["paddle_by_200k", "cd_best"], C.Evidence(done, objects=short))
    assert v["verdict"].tolist() == [C.UNTESTABLE, C.UNTESTABLE]


@pytest.mark.parametrize("att,mse,verdict", [
    ([(200_000, 0.5, 0.2), (400_000, 0.5, 0.6)], [(200_000, 0.5, 0.1), (400_000, 0.5, 0.2)],
     C.SUPPORTED),                                   # attention shows the ball, MSE never
    ([(200_000, 0.5, 0.1), (400_000, 0.5, 0.6)], [(200_000, 0.5, 0.7), (400_000, 0.5, 0.8)],
     C.NOT_SUPPORTED),                               # MSE first
    ([(200_000, 0.5, 0.1)], [(200_000, 0.5, 0.1)], C.UNTESTABLE),   # neither yet
])
def test_ball_earlier_with_attention(att, mse, verdict):
    done = pd.DataFrame({"name": ["attention-s0", "mse-s0"], "cfg.attention_loss": [True, False]})
    ev = C.Evidence(done, objects=_objects({"attention-s0": att, "mse-s0": mse}))
    assert C.check(["ball_earlier_with_attention"], ev)["verdict"][0] == verdict


def test_sharper_with_attention_compares_the_sample_nearest_205k():
    done = pd.DataFrame({"name": ["attention-s0", "mse-s0"], "cfg.attention_loss": [True, False]})
    objects = _objects({"attention-s0": [(50_000, 0.0, 0.0), (200_000, 0.8, 0.4)],
                        "mse-s0": [(50_000, 0.9, 0.9), (200_000, 0.6, 0.2)]})
    row = C.check(["sharper_with_attention"], C.Evidence(done, objects=objects)).iloc[0]
    assert row["verdict"] == C.SUPPORTED and "attention 0.60" in row["evidence"]


def test_a_contrast_gap_under_the_tie_margin_is_not_sharper_nor_best():
    """Both paddles learnt, no ball in either: 0.50 against 0.49 is sample noise (TIE)."""
    done = pd.DataFrame({"name": ["attention-s0", "mse-s0"], "cfg.attention_loss": [True, False]})
    objects = _objects({"attention-s0": [(200_000, 1.0, -0.005)],
                        "mse-s0": [(200_000, 0.99, -0.006)]})
    row = C.check(["sharper_with_attention"], C.Evidence(done, objects=objects)).iloc[0]
    assert row["verdict"] == C.NOT_SUPPORTED and "a tie" in row["evidence"]
    done = pd.DataFrame({"name": ["cd-s0", "fc-s0"], "cfg.ae_arch": ["cd", "fc"]})
    for fc, verdict in ((0.97, C.NOT_SUPPORTED), (0.8, C.SUPPORTED)):
        objects = _objects({"cd-s0": [(300_000, 1.0, 0.0)], "fc-s0": [(300_000, fc, 0.0)]})
        assert C.check(["cd_best"], C.Evidence(done, objects=objects))["verdict"][0] == verdict


def test_an_unknown_claim_in_a_study_file_names_the_key(tmp_path):
    from mbpaac.study.spec import StudyError, load_study

    p = tmp_path / "s.toml"
    p.write_text('title = "t"\nexperiment = "atari"\n[grid]\nseed = [0]\n[scales.smoke]\n'
                 '[report]\nsections = ["claims"]\nclaims = ["paddle_by_100k"]\n')
    with pytest.raises(StudyError, match="report.claims.*unknown claim 'paddle_by_100k'"):
        load_study(str(p))
