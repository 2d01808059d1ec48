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
