"""The interval methods the reports use, by simulation: each covers the true value in 93-97% of
seeded draws of normal runs with a known difference, at the run counts the reports use them
from (3 runs a side for the t intervals, BOOTSTRAP_MIN_RUNS a cell for the bootstrap), over 1
and 4 games. The percentile bootstrap the reports used before is run on the same draws at 3 runs
a side: its coverage is stated, not hidden."""
from __future__ import annotations

import numpy as np
import pytest

from mbpaac.report import metrics as M

DRAWS = 2000
DELTA = 0.7                        # the true difference
SDS = (1.0, 1.0, 2.0, 0.5)         # per-game spreads: one game noisier, one quieter


def _draw(rng, k: int, n: int, two: bool, ratio: float):
    a = {f"g{t}": rng.normal(DELTA, SDS[t], n) for t in range(k)}
    b = {f"g{t}": rng.normal(0.0, SDS[t] * ratio, n) for t in range(k)} if two else None
    return a, b


def _coverage(k: int, two: bool, ratio: float = 1.0, n: int = 3, seed: int = 0) -> float:
    rng = np.random.default_rng(seed)
    hits = 0
    for _ in range(DRAWS):
        a, b = _draw(rng, k, n, two, ratio)
        _, lo, hi, _ = M.difference_with_ci(a, b)
        hits += lo <= DELTA <= hi
    return hits / DRAWS


@pytest.mark.parametrize("k", [1, 4])
@pytest.mark.parametrize("two,ratio", [(False, 1.0), (True, 1.0), (True, 3.0)])
def test_t_intervals_cover_at_three_runs_a_side(k, two, ratio):
    """Student (one side), Welch (two, equal or 3x unequal spreads), Satterthwaite over 4 games."""
    assert 0.93 <= _coverage(k, two, ratio) <= 0.97


def test_mean_with_ci_and_curve_band_cover_at_three_seeds():
    rng = np.random.default_rng(1)
    hits_mean = hits_band = 0
    for _ in range(DRAWS):
        x = rng.normal(DELTA, 1.0, (3, 2))          # 3 seeds, a curve of 2 points
        _, lo, hi = M.mean_with_ci(x[:, 0])
        hits_mean += lo <= DELTA <= hi
        blo, bhi, what = M.curve_band(x)
        hits_band += blo[1] <= DELTA <= bhi[1]
    assert what == "95% t interval"
    assert 0.93 <= hits_mean / DRAWS <= 0.97 and 0.93 <= hits_band / DRAWS <= 0.97


def _old_bootstrap(a, b, seed):
    """The reports' former interval: a stratified percentile bootstrap of the same d."""
    tasks = sorted(a)
    samples = [a[t] for t in tasks] + ([b[t] for t in tasks] if b else [])
    k = len(tasks)

    def stat(*s, axis=-1):  # every resample at once (leading axis)
        return np.mean([s[i].mean(axis=axis) - (s[k + i].mean(axis=axis) if b else 0.0)
                        for i in range(k)], axis=0)

    return M._stratified_bootstrap(samples, stat, seed, 500, 0.95, vectorized=True)


@pytest.mark.slow
@pytest.mark.parametrize("k", [1, 4])
def test_the_old_percentile_bootstrap_covered_far_less_at_three_runs(k):
    rng = np.random.default_rng(2)
    draws, hits = 400, 0       # fewer draws: each is a bootstrap of its own
    for i in range(draws):
        a, b = _draw(rng, k, 3, True, 1.0)
        lo, hi = _old_bootstrap(a, b, i)
        hits += lo <= DELTA <= hi
    # docs/statistics.md: 0.80 (1 game) and 0.84 (4 games) for a nominal 0.95
    assert hits / draws < 0.88


@pytest.mark.slow
@pytest.mark.parametrize("k", [1, 4])
@pytest.mark.parametrize("name", ["iqm", "mean"])
def test_the_stratified_bootstrap_covers_from_its_gate(k, name):
    """The aggregates' bootstrap is given only from BOOTSTRAP_MIN_RUNS runs a cell; there it
    covers. Under the gate it gives no interval."""
    rng = np.random.default_rng(3)
    draws, hits, n = 1000, 0, M.BOOTSTRAP_MIN_RUNS
    for i in range(draws):
        scores = {f"g{t}": rng.normal(1.0, 0.1 * SDS[t], n) for t in range(k)}
        _, lo, hi = M.aggregate_with_ci(scores, name, seed=i, n_resamples=1000)
        hits += lo <= 1.0 <= hi
    assert 0.93 <= hits / draws <= 0.97
    short = {f"g{t}": rng.normal(1.0, 0.1, n - 1) for t in range(k)}
    assert np.isnan(M.aggregate_with_ci(short, name)[1])


def test_power_against_the_noncentral_t_by_hand_and_the_textbook():
    from scipy import stats

    # n = 5 a side, sd 1 and 2, delta 1.5: V = (1 + 4) / 5 = 1, Welch df = 1 / ((1/5)^2/4 +
    # (4/5)^2/4) = 5.882353, lambda = 1.5; power = P(T' > t_crit) + P(T' < -t_crit)
    df, lam = 1 / ((1 / 5) ** 2 / 4 + (4 / 5) ** 2 / 4), 1.5
    assert df == pytest.approx(5.882353, rel=1e-6)
    crit = stats.t.ppf(0.975, df)
    by_hand = stats.nct.sf(crit, df, lam) + stats.nct.cdf(-crit, df, lam)
    assert M.welch_power(5, 1.5, [1.0], [2.0]) == pytest.approx(by_hand, rel=1e-9)
    # Cohen's d = 1, two-sided alpha 0.05, 80% power: 17 a group (Cohen 1988, Table 2.4.1)
    assert M.seeds_for_power(1.0, [1.0], [1.0]) == 17
    assert M.welch_power(16, 1.0, [1.0], [1.0]) < 0.8 <= M.welch_power(17, 1.0, [1.0], [1.0])
    assert M.seeds_for_power(0.5, [1.0], [1.0]) == 64          # d = 0.5: 64 a group
    assert M.seeds_for_power(0.0, [1.0], [1.0]) == float("inf")
    # over 4 games of sd 1, one-sample, n = 6: V = 4 / (16 n) = 1/24, as one game of sd 1/2,
    # but Satterthwaite's df = 4 (n - 1) = 20, not 5: more power from the same V
    lam, crit = 0.5 / (1 / 24) ** 0.5, stats.t.ppf(0.975, 20)
    by_hand = stats.nct.sf(crit, 20, lam) + stats.nct.cdf(-crit, 20, lam)
    assert M.welch_power(6, 0.5, [1.0] * 4) == pytest.approx(by_hand, rel=1e-9)
    assert M.welch_power(6, 0.5, [1.0] * 4) > M.welch_power(6, 0.5, [0.5])


def test_a_spread_from_three_runs_is_uncertain_by_0_66_to_3_08():
    lo, hi = M.sd_factors(3)
    assert (lo, hi) == pytest.approx((0.659, 3.081), abs=1e-3)
    assert M.sd_factors(30)[1] < 1.3


# --- skewed runs: the AUC-ratio intervals cover on the shapes this project's runs take -------
PROJECT_AUCS = __import__("pathlib").Path(__file__).resolve().parents[1] / \
    "reports/bonus_comparison/cpu/auc_runs.csv"


@__import__("functools").cache
def _project_pool() -> np.ndarray:
    """The committed cpu runs' AUCs, each over the mean of its (game, variant): the relative
    spread of this project's runs, skew and all (from the groups with 3 runs or more)."""
    import pandas as pd

    runs = pd.read_csv(PROJECT_AUCS)
    runs = runs[runs["defined"] & (runs["auc"] > 0)]
    rel = runs.groupby(["game", "variant"])["auc"].transform(lambda x: x / x.mean())
    big = runs.groupby(["game", "variant"])["auc"].transform("size") >= 3
    return rel[big].to_numpy(float)


def _shape(rng, name: str, size) -> np.ndarray:
    """Positive runs of mean 1 (the scale of each side is its own): normal (sd 0.3),
    lognormal (sigma 1), exponential, or resampled from the project's runs."""
    if name == "normal":
        return np.abs(rng.normal(1.0, 0.3, size))
    if name == "lognormal":
        return rng.lognormal(-0.5, 1.0, size)
    if name == "exponential":
        return rng.exponential(1.0, size)
    return rng.choice(_project_pool(), size)


RATIOS = (0.8, 1.0, 1.3, 2.0)     # per-game true ratios of the means (Table 6.1's range and more)


def _ratio_coverage(shape: str, n: int, k: int, method: str, seed: int = 0) -> float:
    """Coverage of the true ratio - 1 (averaged over k games; for 'gap' the true gap to a
    second bonus at 1.1x PAAC) by ratio_gap_with_ci, or paired_log_ratio_with_ci on runs whose
    ratio is a scale (the paired method's quantity, the geometric mean, is then the ratio)."""
    rng = np.random.default_rng(seed)
    hits = 0
    ratios = RATIOS[:k] if k > 1 else (1.3,)
    for _ in range(DRAWS):
        games = [f"g{t}" for t in range(k)]
        base = {g: _shape(rng, shape, n) for g in games}
        a = {g: r * _shape(rng, shape, n) for g, r in zip(games, ratios)}
        if method == "gap":
            b = {g: 1.1 * _shape(rng, shape, n) for g in games}
            truth = float(np.mean(ratios)) - 1.1
            _, lo, hi, _ = M.ratio_gap_with_ci(a, base, b)
        elif method == "paired":
            a = {g: r * base[g] * _shape(rng, shape, n) / _shape(rng, shape, n)
                 for g, r in zip(games, ratios)}
            truth = float(np.exp(np.mean(np.log(ratios)))) - 1   # the geometric mean over games
            _, lo, hi, _ = M.paired_log_ratio_with_ci(a, base)
        else:
            truth = float(np.mean(ratios)) - 1
            _, lo, hi, _ = M.ratio_gap_with_ci(a, base)
        hits += lo <= truth <= hi
    return hits / DRAWS


@pytest.mark.parametrize("shape", ["normal", "lognormal", "exponential", "project"])
@pytest.mark.parametrize("k,method", [(1, "ratio"), (4, "ratio"), (4, "gap"), (1, "paired")])
def test_the_auc_ratio_intervals_cover_on_skewed_runs_at_three_a_side(shape, k, method):
    """The claims' AUC intervals: one game (Welch on log AUCs), four games (delta method), a
    gap between two bonuses over four games (delta method, PAAC shared), and the seed-paired
    log ratio; at 3 runs a side on normal, lognormal, exponential and resampled project runs."""
    assert 0.93 <= _ratio_coverage(shape, 3, k, method) <= 0.999


@pytest.mark.slow
@pytest.mark.parametrize("shape", ["normal", "lognormal", "exponential", "project"])
@pytest.mark.parametrize("n", [2, 4, 5])
@pytest.mark.parametrize("k,method", [(1, "ratio"), (4, "ratio"), (4, "gap"), (1, "paired")])
def test_the_auc_ratio_intervals_cover_on_skewed_runs_at_two_to_five_a_side(shape, n, k, method):
    assert 0.93 <= _ratio_coverage(shape, n, k, method) <= 0.999


def _mean_coverage(shape: str, n: int, two: bool, scale: float, seed: int = 0) -> float:
    """Student (two False) or Welch (two True: the second side `scale` times the first) on
    skewed runs: the final-score gaps, beats-random over runs, a first-visible step."""
    rng = np.random.default_rng(seed)
    hits = 0
    for _ in range(DRAWS):
        a = {"g": scale * _shape(rng, shape, n)}
        b = {"g": _shape(rng, shape, n)} if two else None
        _, lo, hi, _ = M.difference_with_ci(a, b)
        hits += lo <= (scale - 1 if two else scale) <= hi
    return hits / DRAWS


def test_welch_covers_skewed_runs_of_one_scale_but_not_of_3x_or_student_on_one_side():
    """What docs/statistics.md and the reports state for the raw-scale t intervals: Welch on
    two skewed sides of similar scale covers; with a 3x scale gap (lognormal) it falls short,
    and Student on one skewed side falls shorter: such verdicts are weaker than 95%."""
    assert _mean_coverage("lognormal", 3, True, 1.3) >= 0.93
    assert _mean_coverage("exponential", 3, True, 1.3) >= 0.93
    assert 0.85 <= _mean_coverage("lognormal", 3, True, 3.0) < 0.93
    assert 0.80 <= _mean_coverage("exponential", 3, False, 1.0) < 0.93
    assert 0.80 <= _mean_coverage("lognormal", 3, False, 1.0) < 0.93


def test_power_fails_loudly_and_holds_where_scipys_noncentral_t_does_not():
    from scipy import stats

    # Qbert's inputs in the cpu plan before: a one-sample test of +0.111 (1.111 - 1 in
    # floating point) at n = 2, one degree of freedom, noncentrality ~8: scipy's nct gives nan
    # there, which was read as power 1.0; the true power is about a half
    delta = 1.111 - 1
    sd = delta / 8 * 2 ** 0.5
    crit = stats.t.ppf(0.975, 1)
    p = M.welch_power(2, delta, [sd])      # (scipy 1.17's nct: nan at lam 7.72, 7.78, ...)
    assert 0.4 < p < 0.6 and p == pytest.approx(M._power_by_integration(crit, 1, 8.0))
    # the integral agrees with the noncentral t where scipy computes it
    for df, lam in ((1, 3.0), (3, 4.5), (20, 2.0), (200, 1.0)):
        c = stats.t.ppf(0.975, df)
        assert M._power_by_integration(c, df, lam) == pytest.approx(
            stats.nct.sf(c, df, lam) + stats.nct.cdf(-c, df, lam), abs=1e-7)
    # power grows with n where scipy's nct fell to ~0 (n = 95 read 8e-12)
    sds = ([0.3, 0.1, 0.05, 0.08], [0.2, 0.1, 0.04, 0.07])
    powers = [M.welch_power(n, 0.14, *sds) for n in (2, 5, 11, 85, 95, 1000)]
    assert powers == sorted(powers) and powers[-1] == 1.0
    with pytest.raises(M.PowerError, match="sd_a=\\[nan\\]"):
        M.welch_power(3, 0.1, [float("nan")])


# --- seeds added in planned looks (report.sequential, `mbpaac study decide`) ----------------
def test_the_spending_functions_by_hand_and_their_levels_sum_to_alpha():
    from scipy import stats

    from mbpaac.report import sequential as S

    # O'Brien-Fleming-like at t = 1/4: 2 - 2 Phi(1.959964 / 0.5) = 2 - 2 Phi(3.919928)
    assert S.obrien_fleming(0.25, 0.05) == pytest.approx(2 - 2 * stats.norm.cdf(3.919928),
                                                         rel=1e-5)
    assert S.obrien_fleming(1.0, 0.05) == pytest.approx(0.05)
    assert S.pocock(1.0, 0.05) == pytest.approx(0.05) and S.pocock(0.0, 0.05) == 0.0
    assert S.looks(3, 12, 3) == [3, 8, 12] and S.looks(1, 2, 3) == [2] and S.looks(5, 5, 3) == [5]
    for spend in S.SPENDING:
        lv = S.levels([3, 8, 12], 0.05, spend)
        assert sum(lv) == pytest.approx(0.05) and all(x >= 0 for x in lv)
    assert S.levels([3, 8, 12], 0.05, "obrien-fleming")[0] < 1e-3   # little spent early


@pytest.mark.parametrize("spending", ["obrien-fleming", "pocock"])
def test_planned_looks_hold_the_error_at_alpha_and_naive_looks_do_not(spending):
    """Under no effect (two sides of one skewed shape), campaigns that add seeds and look at 3,
    6 and 10 a side: deciding at each look's spent share errs at most alpha (0.05) of the
    time over the whole campaign; deciding at 95% at every look errs about twice as often."""
    from mbpaac.report import sequential as S

    ns, rng = [3, 6, 10], np.random.default_rng(7)
    levels = S.levels(ns, 0.05, spending)
    planned = naive = 0
    for _ in range(DRAWS):
        a, b = rng.lognormal(0, 1, ns[-1]), rng.lognormal(0, 1, ns[-1])

        def decided(n, confidence):
            _, lo, hi, _ = M.ratio_gap_with_ci({"g": a[:n]}, {"g": b[:n]}, confidence=confidence)
            return lo > 0 or hi < 0

        planned += any(decided(n, 1 - lv) for n, lv in zip(ns, levels))
        naive += any(decided(n, 0.95) for n in ns)
    assert planned / DRAWS <= 0.05 < 0.07 < naive / DRAWS
