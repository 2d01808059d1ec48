"""The Appendix C toy without torch: data generator, input ranges, region masks, options.

The report and the study layer import this (light); `regression.py` adds the networks.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# x ranges: the thesis text (Osband et al. 2016) and the thesis code's two-interval range
# (the code's commented-out two-interval choice; its live code drew x ~ U(-4, 3)).
RANGES = {"text": ((0.0, 0.6), (0.8, 1.0)), "code": ((-2.5, -1.0), (0.8, 2.0))}
ACTIVATION_NAMES = ("relu", "tanh")  # the nn modules live in regression.py
NOISE_STD = 0.03


class OptionError(ValueError):
    def __init__(self, option: str, message: str):
        super().__init__(f"option '{option}': {message}")
        self.option = option


def check_ranges(ranges) -> tuple[tuple[float, float], ...]:
    if isinstance(ranges, str):
        if ranges not in RANGES:
            raise OptionError("ranges", f"unknown preset {ranges!r}; allowed: {', '.join(RANGES)}"
                              " or a list of [low, high] intervals")
        ranges = RANGES[ranges]
    ranges = tuple((float(lo), float(hi)) for lo, hi in ranges)
    if not ranges:
        raise OptionError("ranges", "empty input range; give at least one [low, high]")
    for lo, hi in ranges:
        if not lo < hi:
            raise OptionError("ranges", f"interval [{lo}, {hi}] is empty or inverted")
    return ranges


def true_function(x: np.ndarray, w: np.ndarray | float = 0.0) -> np.ndarray:
    """y = x + sin(4(x+w)) + sin(13(x+w)) + w (Appendix C; Osband et al. 2016)."""
    return x + np.sin(4 * (x + w)) + np.sin(13 * (x + w)) + w


def draw_inputs(n: int, rng: np.random.Generator, ranges="text",
                noise_std: float = NOISE_STD) -> tuple[np.ndarray, np.ndarray]:
    """x uniform over the union of `ranges` (length-weighted), sorted; w ~ N(0, noise_std^2)."""
    ranges = check_ranges(ranges)
    widths = np.array([hi - lo for lo, hi in ranges])
    which = rng.choice(len(ranges), size=n, p=widths / widths.sum())
    lo = np.array([r[0] for r in ranges])[which]
    x = np.sort(lo + rng.random(n) * widths[which])
    return x, rng.normal(0.0, noise_std, n)


def make_data(n: int, rng: np.random.Generator, ranges="text", noise_std: float = NOISE_STD):
    """n training points (x, y), each (n,) float64, x sorted."""
    x, w = draw_inputs(n, rng, ranges, noise_std)
    return x, true_function(x, w)


def region_masks(x: np.ndarray, ranges) -> dict[str, np.ndarray]:
    """Boolean masks over x: inside a data interval, in a gap between intervals, outside all."""
    ranges = check_ranges(ranges)
    inside = np.zeros(x.shape, bool)
    for lo, hi in ranges:
        inside |= (x >= lo) & (x <= hi)
    lo_all, hi_all = min(r[0] for r in ranges), max(r[1] for r in ranges)
    between = (x > lo_all) & (x < hi_all)
    return {"inside": inside, "gap": between & ~inside, "outside": ~between & ~inside}




def check_options(activation: str, dropout: float, heads: int) -> None:
    """OptionError naming the first bad model option."""
    if activation not in ACTIVATION_NAMES:
        raise OptionError("activation", f"{activation!r}; allowed: {', '.join(ACTIVATION_NAMES)}")
    if not 0.0 <= dropout < 1.0:
        raise OptionError("dropout", f"rate must lie in [0, 1), got {dropout}")
    if heads < 1:
        raise OptionError("heads", f"need at least one head, got {heads}")


@dataclass
class ModelSpec:
    """One model of the study: activation, dropout rate, heads, MC passes (1 = no MC)."""
    name: str
    activation: str = "relu"
    dropout: float = 0.03
    heads: int = 1
    passes: int = 100

    def check(self) -> None:
        check_options(self.activation, self.dropout, self.heads)
        if self.passes < 1 or (self.passes < 2 and self.heads < 2):
            raise OptionError("passes", f"model {self.name!r}: MC dropout needs T >= 2 passes "
                              f"(T = 1 only for bootstrap heads >= 2), got T={self.passes}")
