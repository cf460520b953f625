"""Statistics of batch results: the Wilson interval of a success rate."""

from __future__ import annotations


def wilson_interval(successes: int, trials: int, z: float = 1.959963984540054) -> tuple:
    """The Wilson score interval of a binomial proportion (95 % for the default z).

    (p̂ + z²/2n ± z √(p̂(1 − p̂)/n + z²/4n²)) / (1 + z²/n); (nan, nan) for n = 0.
    """
    import math

    if trials <= 0:
        return (math.nan, math.nan)
    n, p = float(trials), successes / trials
    center = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, center - half), min(1.0, center + half))
