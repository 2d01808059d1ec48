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
    all tasks, with a stratified bootstrap CI (nan bounds when nothing can be resampled)."""
    fn = AGGREGATES[name]
    samples = [np.asarray(v, float) for v in scores.values() if len(v)]
    point = float(fn(np.concatenate(samples)))
    if sum(len(s) for s in samples) < 2:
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
    on their own)."""
    tasks = [t for t in x if t in y and len(x[t]) and len(y[t])]
    if not tasks:
        return float("nan"), float("nan"), float("nan")
    samples = [np.asarray(d[t], float) for t in tasks for d in (x, y)]

    def stat(*s):
        return float(np.mean([prob_greater(s[2 * i], s[2 * i + 1]) for i in range(len(tasks))]))

    point = stat(*samples)
    lo, hi = _stratified_bootstrap(samples, stat, seed, n_resamples, confidence)
    return point, float(lo), float(hi)


def performance_profile(scores: dict[str, np.ndarray], taus: np.ndarray, seed: int = 0,
                        n_resamples: int = 500, confidence: float = 0.95):
    """Fraction of runs (all tasks pooled) whose score exceeds each tau (K,), with a
    stratified bootstrap band: -> (fraction (K,), low (K,), high (K,))."""
    taus = np.asarray(taus, float)
    samples = [np.asarray(v, float) for v in scores.values() if len(v)]

    def stat(*xs):
        return (np.concatenate(xs)[:, None] > taus[None, :]).mean(0)

    point = stat(*samples)
    free = [i for i, s in enumerate(samples) if len(s) > 1]
    if not free:
        nan = np.full_like(point, np.nan)
        return point, nan, nan
    lo, hi = _stratified_bootstrap(samples, stat, seed, n_resamples, confidence)
    return point, np.asarray(lo), np.asarray(hi)


RUNS_FOR_INTERVAL = 3  # runs a side in every task below which a bootstrap gives no interval


def runs_per_task(a: dict[str, np.ndarray], b: dict[str, np.ndarray] | None = None
                  ) -> dict[str, int]:
    """task -> the fewer runs of the two sides, over the tasks both sides have runs of (b None:
    a's runs): what a comparison of a and b rests on, task by task."""
    return {t: len(a[t]) if b is None else min(len(a[t]), len(b[t])) for t in a
            if len(a[t]) and (b is None or (t in b and len(b[t])))}


def difference_with_ci(a: dict[str, np.ndarray], b: dict[str, np.ndarray] | None = None,
                       seed: int = 0, n_resamples: int = 2000,
                       confidence: float = 0.95) -> tuple[float, float, float, int]:
    """a, b: task -> (num_runs,) values of two sides; b None compares a with 0.

    Returns (d, low, high, n): d the mean over the tasks both sides have of mean(a_t) -
    mean(b_t), its stratified bootstrap CI (each task's runs of each side resampled on their
    own), and n the fewest runs of a side in a task. The bounds are nan when n is under
    RUNS_FOR_INTERVAL: two values resample to their own min..max, which is no interval."""
    tasks = sorted(runs_per_task(a, b))  # one order: the interval does not hang on dict order
    if not tasks:
        return float("nan"), float("nan"), float("nan"), 0
    samples = [np.asarray(a[t], float) for t in tasks]
    if b is not None:
        samples += [np.asarray(b[t], float) for t in tasks]
    k = len(tasks)

    def stat(*s):
        return float(np.mean([s[i].mean() - (s[k + i].mean() if b is not None else 0.0)
                              for i in range(k)]))

    d, n = stat(*samples), min(len(s) for s in samples)
    if n < RUNS_FOR_INTERVAL:
        return d, float("nan"), float("nan"), n
    lo, hi = _stratified_bootstrap(samples, stat, seed, n_resamples, confidence)
    return d, float(lo), float(hi), n


def curve_band(ys: np.ndarray, seed: int = 0, n_resamples: int = 1000,
               confidence: float = 0.95) -> tuple[np.ndarray, np.ndarray, str]:
    """ys (num_seeds, K) curves on one grid -> (low (K,), high (K,), what the band is):
    a bootstrap CI of the mean over seeds from 3 seeds on, the min..max of 2 (a bootstrap of
    two values is no interval), nothing for one."""
    ys = np.asarray(ys, float)
    if len(ys) < 2:
        return ys[0], ys[0], "none"
    if len(ys) == 2:
        return ys.min(0), ys.max(0), "min..max"
    res = stats.bootstrap((ys,), np.mean, axis=0, n_resamples=n_resamples,
                          confidence_level=confidence, method="percentile",
                          random_state=np.random.default_rng(seed))
    return (np.asarray(res.confidence_interval.low), np.asarray(res.confidence_interval.high),
            f"{confidence:.0%} bootstrap CI")


def mean_with_ci(x: np.ndarray, confidence: float = 0.95) -> tuple[float, float, float]:
    """Mean and Student-t interval (nan bounds with fewer than two values, or none apart:
    scipy's interval at scale 0 is nan, and warns)."""
    x = np.asarray(x, float)
    m = float(np.mean(x)) if len(x) else float("nan")
    if len(x) < 2 or np.ptp(x) == 0:
        return m, float("nan"), float("nan")
    lo, hi = stats.t.interval(confidence, len(x) - 1, loc=m, scale=stats.sem(x))
    return m, float(lo), float(hi)


def seed_spread(ratios: np.ndarray) -> float:
    """How far ratios between two runs of one method stray from 1, either way: the largest
    max(r, 1/r) - 1 (nan for none, or a non-positive ratio)."""
    r = np.asarray(ratios, float)
    if not len(r) or (r <= 0).any():
        return float("nan")
    return float(np.max(np.maximum(r, 1 / r)) - 1)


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
