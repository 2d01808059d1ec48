"""Seeds added in planned looks (a group-sequential design): how much of the error rate each
look may spend, so that a claim looked at K times as its seeds grow is still wrong at most
alpha of the time, however many looks are taken (Lan & DeMets 1983; Jennison & Turnbull 2000).

A design fixes, before the first new run, the most runs a side (n_max) and the looks (the runs
a side at each, n_1 < ... < n_K = n_max). Look k may spend alpha(t_k) - alpha(t_{k-1}) of the
error, t_k = n_k / n_max, by the spending function (SPENDING); the claim is checked at look k
with two-sided intervals at confidence 1 - that increment, and stops once decided. By the
union bound the chance of any wrong decision over the looks is at most the sum of the
increments, alpha(1) = alpha, whatever the looks' correlation: a conservative use of the
spending function (the exact boundaries, which use that correlation, are narrower). Pure
functions; no I/O.
"""
from __future__ import annotations

import math

from scipy import stats


def obrien_fleming(t: float, alpha: float) -> float:
    """Lan-DeMets' O'Brien-Fleming-like spending: 2 - 2 Phi(z_{1-alpha/2} / sqrt(t)); spends
    almost nothing early and nearly all of alpha at the last look."""
    if t <= 0:
        return 0.0
    return float(2 - 2 * stats.norm.cdf(stats.norm.ppf(1 - alpha / 2) / math.sqrt(min(t, 1.0))))


def pocock(t: float, alpha: float) -> float:
    """Lan-DeMets' Pocock-like spending: alpha log(1 + (e - 1) t); spends evenly."""
    return float(alpha * math.log(1 + (math.e - 1) * min(max(t, 0.0), 1.0)))


SPENDING = {"obrien-fleming": obrien_fleming, "pocock": pocock}


def looks(n_now: int, n_max: int, k: int) -> list[int]:
    """The runs a side at each of up to k looks, evenly from the runs there are (at least 2,
    the fewest with an interval) to n_max, each look more than the one before."""
    first = max(2, n_now)
    if n_max <= first:
        return [max(first, n_max)]
    steps = [first + math.ceil((n_max - first) * i / (k - 1)) for i in range(k)] if k > 1 \
        else [n_max]
    return sorted(set(steps))


def levels(ns: list[int], alpha: float, spending: str) -> list[float]:
    """Each look's two-sided error to spend (its intervals' confidence is 1 minus it)."""
    spend, n_max = SPENDING[spending], ns[-1]
    spent, out = 0.0, []
    for n in ns:
        now = spend(n / n_max, alpha)
        out.append(max(now - spent, 0.0))
        spent = now
    return out
