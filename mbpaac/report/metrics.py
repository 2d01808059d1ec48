"""Report metrics as plain functions on arrays (no plotting). Randomness is passed in.

Shapes: a curve is (steps (K,), values (K,)); scores for the aggregate are a dict
task -> (num_runs,) array.
"""
from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import integrate, stats


def moving_average(steps: np.ndarray, returns: np.ndarray, window: int) -> tuple[np.ndarray, np.ndarray]:
    """Episode returns in step order -> (steps, trailing mean over `window` episodes)."""
    order = np.argsort(steps, kind="stable")
    s, r = np.asarray(steps, float)[order], np.asarray(returns, float)[order]
    smooth = pd.Series(r).rolling(window, min_periods=1).mean().to_numpy()
    return s, smooth


def on_grid(steps: np.ndarray, values: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """A curve resampled at `grid` (held flat before its first and after its last point)."""
    return np.interp(grid, steps, values)


def auc(steps: np.ndarray, values: np.ndarray, shift: float = 0.0) -> float:
    """Area under the reward curve over steps (trapezoid), of values - shift."""
    if len(steps) < 2:
        return float("nan")
    return float(integrate.trapezoid(np.asarray(values) - shift, np.asarray(steps)))


def normalised_auc(steps, values, base_steps, base_values, shift: float = 0.0,
                   points: int = 200) -> float:
    """AUC of a curve divided by the AUC of a baseline curve (thesis Table 6.1), both taken
    on a common grid spanning the steps both cover. shift = random score gives the
    random-shifted ratio, which stays meaningful for negative returns (Pong)."""
    lo = max(np.min(steps), np.min(base_steps))
    hi = min(np.max(steps), np.max(base_steps))
    if not hi > lo:
        return float("nan")
    grid = np.linspace(lo, hi, points)
    denom = auc(grid, on_grid(base_steps, base_values, grid), shift)
    if denom == 0:
        return float("nan")
    return auc(grid, on_grid(steps, values, grid), shift) / denom


def clearly_above(values: np.ndarray, level: float, z: float = 2.0) -> bool:
    """Whether the mean of `values` lies more than z standard errors above `level` (a
    normalising denominator that is not within noise of zero)."""
    v = np.asarray(values, float) - level
    if len(v) < 2:
        return False
    return bool(v.mean() > z * stats.sem(v))


def iqm(x: np.ndarray) -> float:
    """Interquartile mean: the mean of the middle 50% (scipy's 25%-trimmed mean)."""
    return float(stats.trim_mean(np.asarray(x, float).ravel(), 0.25))


def _stratified_bootstrap(samples: list[np.ndarray], statistic, seed: int, n_resamples: int,
                          confidence: float, vectorized: bool = False):
    """Percentile CI of statistic(*samples) resampling each sample (a task's runs, or a
    task's runs of one variant) on its own: the stratified bootstrap of Agarwal et al. 2021.
    A one-run sample has nothing to resample: it enters every resample as it enters the
    point estimate (repeating it would weigh it double in the resamples only). `vectorized`:
    statistic(*xs, axis=-1) takes every resample at once (xs with a leading resample axis)."""
    free = [i for i, s in enumerate(samples) if len(s) > 1]
    if not free:
        return float("nan"), float("nan")

    def stat(*xs, axis=-1):
        full = list(samples)
        for i, x in zip(free, xs):
            full[i] = x
        if not vectorized:
            return statistic(*full)
        batch = np.shape(xs[0])[:-1]
        full = [np.broadcast_to(x, batch + np.shape(x)[-1:]) for x in full]
        return statistic(*full, axis=-1)

    res = stats.bootstrap([samples[i] for i in free], stat, n_resamples=n_resamples,
                          confidence_level=confidence, method="percentile",
                          vectorized=vectorized, random_state=np.random.default_rng(seed))
    return res.confidence_interval.low, res.confidence_interval.high


# Aggregates over all runs of all tasks (Agarwal et al. 2021); rliable's names. Each takes
# an axis: the bootstrap hands them every resample at once.
AGGREGATES = {"iqm": lambda x, axis=None: stats.trim_mean(x, 0.25, axis=axis),
              "median": lambda x, axis=None: np.median(x, axis=axis),
              "mean": lambda x, axis=None: np.mean(x, axis=axis)}


def aggregate_with_ci(scores: dict[str, np.ndarray], name: str = "iqm", seed: int = 0,
                      n_resamples: int = 2000,
                      confidence: float = 0.95) -> tuple[float, float, float]:
    """scores: task -> (num_runs,). The aggregate `name` (iqm, median, mean) over all runs of
    all tasks, with a stratified bootstrap CI (nan bounds unless every task has
    BOOTSTRAP_MIN_RUNS runs: under that the percentile bootstrap covers too little)."""
    fn = AGGREGATES[name]
    samples = [np.asarray(v, float) for v in scores.values() if len(v)]
    point = float(fn(np.concatenate(samples)))
    if sum(len(s) for s in samples) < 2 or not bootstrap_covers(samples):
        return point, float("nan"), float("nan")
    lo, hi = _stratified_bootstrap(
        samples, lambda *xs, axis: fn(np.concatenate(xs, axis=axis), axis=axis), seed,
        n_resamples, confidence, vectorized=True)
    return point, float(lo), float(hi)


def prob_greater(x: np.ndarray, y: np.ndarray) -> float:
    """P(X > Y) + P(X = Y) / 2 over all pairs of a run of X and a run of Y (the
    Mann-Whitney U statistic over |X||Y|): rliable's per-task probability of improvement."""
    x, y = np.asarray(x, float)[:, None], np.asarray(y, float)[None, :]
    return float(np.mean((x > y) + 0.5 * (x == y)))


def probability_of_improvement(x: dict[str, np.ndarray], y: dict[str, np.ndarray],
                               seed: int = 0, n_resamples: int = 2000,
                               confidence: float = 0.95) -> tuple[float, float, float]:
    """x, y: task -> (num_runs,) scores of two algorithms. P(X > Y) averaged over the tasks
    both have, with a stratified bootstrap CI (each task's runs of each algorithm resampled
    on their own; nan bounds unless every cell has BOOTSTRAP_MIN_RUNS runs)."""
    tasks = [t for t in x if t in y and len(x[t]) and len(y[t])]
    if not tasks:
        return float("nan"), float("nan"), float("nan")
    samples = [np.asarray(d[t], float) for t in tasks for d in (x, y)]

    def stat(*s):
        return float(np.mean([prob_greater(s[2 * i], s[2 * i + 1]) for i in range(len(tasks))]))

    point = stat(*samples)
    if not bootstrap_covers(samples):
        return point, float("nan"), float("nan")
    lo, hi = _stratified_bootstrap(samples, stat, seed, n_resamples, confidence)
    return point, float(lo), float(hi)


def performance_profile(scores: dict[str, np.ndarray], taus: np.ndarray, seed: int = 0,
                        n_resamples: int = 500, confidence: float = 0.95):
    """Fraction of runs (all tasks pooled) whose score exceeds each tau (K,), with a
    stratified bootstrap band (nan unless every task has BOOTSTRAP_MIN_RUNS runs):
    -> (fraction (K,), low (K,), high (K,))."""
    taus = np.asarray(taus, float)
    samples = [np.asarray(v, float) for v in scores.values() if len(v)]

    def stat(*xs):
        return (np.concatenate(xs)[:, None] > taus[None, :]).mean(0)

    point = stat(*samples)
    if not bootstrap_covers(samples):
        nan = np.full_like(point, np.nan)
        return point, nan, nan
    lo, hi = _stratified_bootstrap(samples, stat, seed, n_resamples, confidence)
    return point, np.asarray(lo), np.asarray(hi)


# Interval methods, one for each quantity (tests/test_stats.py shows each covers, by
# simulation on normal and skewed runs; docs/statistics.md has the table):
# - an AUC ratio of one game: Welch on the runs' log AUCs; averaged over games, or the gap of
#   two bonuses' ratios: the delta method (ratio_gap_with_ci); seed-paired: t on log ratios;
# - a difference of means over seeds on one game, or a mean: Welch / Student t; an average
#   over games of such per-game terms: t with Satterthwaite's degrees of freedom;
# - the aggregates over runs (IQM, median, mean of normalised scores, probability of
#   improvement, performance profiles): the stratified percentile bootstrap, only where every
#   cell has BOOTSTRAP_MIN_RUNS runs (at 3 runs a cell it covered ~75% for a nominal 95%).
RUNS_FOR_INTERVAL = 2   # runs a side in every task below which there is no t interval
BOOTSTRAP_MIN_RUNS = 30  # runs a cell from which the stratified percentile bootstrap covers


def runs_per_task(a: dict[str, np.ndarray], b: dict[str, np.ndarray] | None = None
                  ) -> dict[str, int]:
    """task -> the fewer runs of the two sides, over the tasks both sides have runs of (b None:
    a's runs): what a comparison of a and b rests on, task by task."""
    return {t: len(a[t]) if b is None else min(len(a[t]), len(b[t])) for t in a
            if len(a[t]) and (b is None or (t in b and len(b[t])))}


def satterthwaite(variances: np.ndarray, ns: np.ndarray, weights: np.ndarray
                  ) -> tuple[float, float]:
    """(V, df) of sum_i w_i * mean_i, each mean of n_i runs with sample variance s_i^2:
    V = sum w_i^2 s_i^2 / n_i, df = V^2 / sum (w_i^2 s_i^2 / n_i)^2 / (n_i - 1)
    (Welch 1947, Satterthwaite 1946). df nan where V is 0."""
    terms = np.asarray(weights, float) ** 2 * np.asarray(variances, float) / np.asarray(ns, float)
    v = float(terms.sum())
    denom = float(np.sum(terms ** 2 / (np.asarray(ns, float) - 1)))
    return v, (v * v / denom if denom > 0 else float("nan"))


def _sides(a: dict[str, np.ndarray], b: dict[str, np.ndarray] | None):
    """(tasks sorted, a's samples then b's, one per task each): what a difference is over."""
    tasks = sorted(runs_per_task(a, b))  # one order: the interval does not hang on dict order
    samples = [np.asarray(a[t], float) for t in tasks]
    if b is not None:
        samples += [np.asarray(b[t], float) for t in tasks]
    return tasks, samples


def _variance(samples: list[np.ndarray], k: int) -> tuple[float, float]:
    """Satterthwaite's (V, df) of the mean over k tasks of per-task mean differences."""
    return satterthwaite([x.var(ddof=1) for x in samples], [len(x) for x in samples],
                         np.full(len(samples), 1.0 / k))


def difference_with_ci(a: dict[str, np.ndarray], b: dict[str, np.ndarray] | None = None,
                       confidence: float = 0.95) -> tuple[float, float, float, int]:
    """a, b: task -> (num_runs,) values of two sides; b None compares a with 0.

    Returns (d, low, high, n): d the mean over the tasks both sides have of mean(a_t) -
    mean(b_t); its t interval, V the sum of the per-game terms' variances (s^2 / n of each
    side, over k^2) with Satterthwaite's degrees of freedom (one game: Welch's interval; b
    None and one game: Student's); n the fewest runs of a side in a task. The bounds are nan
    when n is under RUNS_FOR_INTERVAL; a zero spread gives the zero-width interval [d, d]."""
    tasks, samples = _sides(a, b)
    if not tasks:
        return float("nan"), float("nan"), float("nan"), 0
    k = len(tasks)
    d = float(np.mean([samples[i].mean() - (samples[k + i].mean() if b is not None else 0.0)
                       for i in range(k)]))
    n = min(len(x) for x in samples)
    if n < RUNS_FOR_INTERVAL:
        return d, float("nan"), float("nan"), n
    v, df = _variance(samples, k)
    if v == 0:
        return d, d, d, n
    half = float(stats.t.ppf(0.5 + confidence / 2, df)) * np.sqrt(v)
    return d, d - half, d + half, n


def standard_error(a: dict[str, np.ndarray], b: dict[str, np.ndarray] | None = None) -> float:
    """The standard error of difference_with_ci's d (nan under RUNS_FOR_INTERVAL runs)."""
    tasks, samples = _sides(a, b)
    if not tasks or min(len(x) for x in samples) < RUNS_FOR_INTERVAL:
        return float("nan")
    return float(np.sqrt(_variance(samples, len(tasks))[0]))


def ratio_gap_with_ci(a: dict[str, np.ndarray], base: dict[str, np.ndarray],
                      b: dict[str, np.ndarray] | None = None, confidence: float = 0.95
                      ) -> tuple[float, float, float, int]:
    """Table 6.1's quantity and its interval, seeds unpaired: a, b, base task -> (num_runs,)
    positive values (each run's AUC above random) of two sides and the baseline (PAAC).

    d = the mean over the tasks all three have of mean(a_t) / mean(base_t) - (mean(b_t) /
    mean(base_t), or 1 when b is None): the ratio of the sides' mean AUCs, as Fig. 6.7 takes
    "the average over two agents per category", averaged over games. The interval is the delta
    method's: each side's mean enters with its squared coefficient of variation s^2 / (n m^2),
    weighted by its ratio over k (the baseline's by the gap between the ratios), on
    Satterthwaite's degrees of freedom. One task and no b: Welch's interval on the runs' log
    AUCs, exp'd (the ratio of geometric means: for runs of one shape at two scales, the ratio
    of means), or where a run is not above 0, the delta method on the log scale; either stays
    inside (-1, inf). Returns (d, low, high, n), n
    the fewest runs of a side in a task; d nan where a mean is not above 0 (a side at or below
    random level: no ratio)."""
    sides = [a, base] + ([b] if b is not None else [])
    tasks = sorted(set.intersection(*[{t for t, x in s.items() if len(x)} for s in sides]))
    if not tasks:
        return float("nan"), float("nan"), float("nan"), 0
    xs = [[np.asarray(s[t], float) for t in tasks] for s in sides]
    means = np.array([[x.mean() for x in side] for side in xs])       # (sides, k)
    n = int(min(len(x) for side in xs for x in side))
    if not (means > 0).all():
        return float("nan"), float("nan"), float("nan"), n
    k = len(tasks)
    ra = means[0] / means[1]
    rb = means[2] / means[1] if b is not None else np.ones(k)
    d = float(np.mean(ra - rb))
    if n < RUNS_FOR_INTERVAL:
        return d, float("nan"), float("nan"), n
    if b is None and k == 1 and all((x > 0).all() for side in xs for x in side):
        lo, hi = _log_welch(xs[0][0], xs[1][0], confidence)  # one game: on the runs' logs
        return d, lo - 1, hi - 1, n
    cv2 = np.array([[x.var(ddof=1) / m ** 2 for x, m in zip(side, ms)]
                    for side, ms in zip(xs, means)])
    ns = np.array([[len(x) for x in side] for side in xs], float)
    log_scale = b is None and k == 1
    # d's partial derivatives in each mean, times that mean (so each multiplies a CV)
    gap = ra - rb if b is not None else ra
    weights = [np.ones(k), np.ones(k)] if log_scale else [ra / k, gap / k]
    if b is not None:
        weights.append(rb / k)
    v, df = satterthwaite(cv2.ravel(), ns.ravel(), np.concatenate(weights))
    if v == 0:
        return d, d, d, n
    half = float(stats.t.ppf(0.5 + confidence / 2, df)) * np.sqrt(v)
    if log_scale:
        return d, float(ra[0] * np.exp(-half) - 1), float(ra[0] * np.exp(half) - 1), n
    return d, d - half, d + half, n


def _log_welch(xa: np.ndarray, xb: np.ndarray, confidence: float) -> tuple[float, float]:
    """exp of Welch's interval (difference_with_ci) of mean(log a) - mean(log b): the ratio
    of the two sides' geometric means (for runs of one shape at two scales, of their means)."""
    _, lo, hi, _ = difference_with_ci({"t": np.log(xa)}, {"t": np.log(xb)}, confidence)
    return float(np.exp(lo)), float(np.exp(hi))


def paired_log_ratio_with_ci(a: dict[str, np.ndarray], base: dict[str, np.ndarray],
                             confidence: float = 0.95) -> tuple[float, float, float, int]:
    """The same comparison with seeds paired: a_t and base_t aligned by seed (positive AUCs);
    each seed's log ratio, a one-sample t over seeds per task (over tasks, Satterthwaite's),
    returned as ratio - 1 on the ratio scale: exp(mean log ratio) - 1 and its bounds (the
    geometric mean of the seeds' ratios, over tasks of the games' geometric means). nan where
    a run's AUC is not above 0."""
    logs = {}
    for t in a:
        x, y = np.asarray(a[t], float), np.asarray(base.get(t, []), float)
        if len(x) and len(x) == len(y):
            if not ((x > 0).all() and (y > 0).all()):
                return float("nan"), float("nan"), float("nan"), len(x)
            logs[t] = np.log(x) - np.log(y)
    d, lo, hi, n = difference_with_ci(logs)
    return float(np.expm1(d)), float(np.expm1(lo)), float(np.expm1(hi)), n


def bootstrap_covers(samples) -> bool:
    """Whether every cell (a task's runs, of each side) has BOOTSTRAP_MIN_RUNS runs."""
    return all(len(x) >= BOOTSTRAP_MIN_RUNS for x in samples)


def curve_band(ys: np.ndarray, confidence: float = 0.95) -> tuple[np.ndarray, np.ndarray, str]:
    """ys (num_seeds, K) curves on one grid -> (low (K,), high (K,), what the band is):
    a Student t interval of the mean over seeds at each point from 3 seeds on, the min..max of
    2 (a range, drawn as such: a t interval on one degree of freedom spans 12.7 standard
    errors), nothing for one."""
    ys = np.asarray(ys, float)
    if len(ys) < 2:
        return ys[0], ys[0], "none"
    if len(ys) == 2:
        return ys.min(0), ys.max(0), "min..max"
    m, se = ys.mean(0), ys.std(0, ddof=1) / np.sqrt(len(ys))
    half = stats.t.ppf(0.5 + confidence / 2, len(ys) - 1) * se
    return m - half, m + half, f"{confidence:.0%} t interval"


def mean_with_ci(x: np.ndarray, confidence: float = 0.95) -> tuple[float, float, float]:
    """Mean and Student-t interval (nan bounds with fewer than two values, or none apart:
    scipy's interval at scale 0 is nan, and warns)."""
    x = np.asarray(x, float)
    m = float(np.mean(x)) if len(x) else float("nan")
    if len(x) < 2 or np.ptp(x) == 0:
        return m, float("nan"), float("nan")
    lo, hi = stats.t.interval(confidence, len(x) - 1, loc=m, scale=stats.sem(x))
    return m, float(lo), float(hi)


def normalised_score(score: float, random: float, reference: float) -> float:
    """(score - random) / (reference - random): 0 = random play, 1 = the reference (PAAC)."""
    if reference == random:
        return float("nan")
    return (score - random) / (reference - random)


# Where Breakout's moving objects live in the 84x84 frame (section 6.1 reads reconstructions
# for them): the paddle's rows, and the open field between the bricks and the paddle.
BREAKOUT_OBJECTS = {"paddle": (slice(74, 78), slice(4, 80)), "ball": (slice(38, 74), slice(4, 80))}


def object_contrast(frames: np.ndarray, recon: np.ndarray, region: tuple[slice, slice],
                    threshold: float = 40.0) -> float:
    """How visible an object is in the reconstruction: (recon on object - recon on background)
    / (frame on object - frame on background) inside `region`, object = frame pixels above
    `threshold`. 1 = as in the frame, 0 = invisible; NaN when the region holds no object."""
    x = np.asarray(frames, float)[(slice(None), *region)]
    r = np.asarray(recon, float)[(slice(None), *region)]
    obj = x > threshold
    if not obj.any() or obj.all():
        return float("nan")
    return float((r[obj].mean() - r[~obj].mean()) / (x[obj].mean() - x[~obj].mean()))


# --- power: the seeds a side that would decide a claim (Colas, Sigaud & Oudeyer 2018) --------
SD_CONFIDENCE = 0.80  # the interval of a spread measured on few runs that the seed range uses


def welch_power(n: int, delta: float, sd_a, sd_b=None, alpha: float = 0.05,
                games: int | None = None) -> float:
    """Power of the two-sided t test of difference_with_ci at n runs a side in every game:
    sd_a, sd_b the per-game spreads of each side (sd_b None: a one-sample test of a against
    0). The statistic's noncentrality is delta / sqrt(V), V = sum_t (s_a^2 + s_b^2) / (n k^2),
    on Satterthwaite's degrees of freedom; power = P(|T| > t_crit) under the noncentral t.
    `games` (k) where the spreads are the weighted terms of ratio_gap_with_ci rather than one
    per game and side. A power that cannot be computed raises PowerError, naming the inputs."""
    sds = [np.asarray(sd_a, float)] + ([np.asarray(sd_b, float)] if sd_b is not None else [])
    k = games or len(sds[0])
    var = np.concatenate([s ** 2 for s in sds])
    v, df = satterthwaite(var, np.full(len(var), n), np.full(len(var), 1.0 / k))
    def inputs() -> str:  # named only where the power fails (the bisection calls this often)
        def listed(x) -> str:
            return "[" + ", ".join(repr(float(y)) for y in np.ravel(x)) + "]"
        return (f"n={n}, delta={delta!r}, sd_a={listed(sd_a)}, sd_b="
                + (listed(sd_b) if sd_b is not None else "None"))

    if not (np.isfinite(v) and np.isfinite(delta)):
        raise PowerError(f"power undefined for {inputs()}: a spread or the effect is not "
                         "finite")
    if v == 0:
        return 1.0 if delta != 0 else alpha
    lam = abs(delta) / np.sqrt(v)
    crit = stats.t.ppf(1 - alpha / 2, df)
    if lam - crit > 40:  # the normal part alone leaves under 1e-300 below the critical value
        return 1.0
    # scipy's nct returns nan at 1-2 df and lam ~8-12, and ~0 for a power of 1 at large lam
    # (scipy 1.17: n = 95 a side read 8e-12): past NCT_LAM_MAX, or where it fails, one integral
    p = float(stats.nct.sf(crit, df, lam) + stats.nct.cdf(-crit, df, lam)) \
        if lam <= NCT_LAM_MAX else float("nan")
    if not np.isfinite(p):
        p = _power_by_integration(crit, df, lam)
    if not (np.isfinite(p) and 0 <= p <= 1 + 1e-9):
        raise PowerError(f"power undefined for {inputs()} (df {df}, noncentrality {lam}): "
                         f"the noncentral t gave {p}")
    return min(p, 1.0)


NCT_LAM_MAX = 5.0  # the noncentralities up to which scipy's nct agrees with the integral


class PowerError(ValueError):
    """A power that could not be computed: never read as 1.0 (it names its inputs)."""


def _power_by_integration(crit: float, df: float, lam: float) -> float:
    """P(|T| > crit) for T = (Z + lam) / sqrt(W / df), W ~ chi2(df): the noncentral t's tail
    as one integral over W (Phi of the normal part), exact where scipy's nct is not."""
    def integrand(u):  # over W's quantiles u, so the integral never misses W's mass
        s = crit * np.sqrt(stats.chi2.ppf(u, df) / df)
        return stats.norm.sf(s - lam) + stats.norm.cdf(-s - lam)

    value, _ = integrate.quad(integrand, 0, 1, limit=200)
    return float(value)


def seeds_for_power(delta: float, sd_a, sd_b=None, power: float = 0.8, alpha: float = 0.05,
                    n_max: int = 10_000, games: int | None = None) -> float:
    """The fewest runs a side (>= 2) whose welch_power reaches `power`; inf for no effect or
    none under n_max. Bisection: power grows with n."""
    if not np.isfinite(delta) or delta == 0:
        return float("inf")

    def pw(n):
        return welch_power(n, delta, sd_a, sd_b, alpha, games)

    if pw(n_max) < power:
        return float("inf")
    lo, hi = 2, n_max
    if pw(lo) >= power:
        return lo
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if pw(mid) >= power:
            hi = mid
        else:
            lo = mid
    return hi


def sd_factors(n: int, confidence: float = SD_CONFIDENCE) -> tuple[float, float]:
    """How far the true spread may lie from one measured on n runs: the chi-square interval
    of sigma / s, sqrt((n-1) / chi2_hi) .. sqrt((n-1) / chi2_lo) (n = 3, 80%: 0.66..3.08)."""
    if n < 2:
        return float("nan"), float("nan")
    q = (1 - confidence) / 2
    return (float(np.sqrt((n - 1) / stats.chi2.ppf(1 - q, n - 1))),
            float(np.sqrt((n - 1) / stats.chi2.ppf(q, n - 1))))
