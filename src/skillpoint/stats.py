"""Success-rate statistics: binomial k/n with Wilson score intervals, and medians for timings."""

from __future__ import annotations

import math
from collections.abc import Iterable


def wilson_interval(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (95 % by default).

    Args:
        k: number of successes, 0 <= k <= n.
        n: number of trials; n == 0 gives the uninformative interval (0, 1).
        z: the normal quantile of the two-sided confidence level.

    Returns:
        (low, high) as fractions in [0, 1].
    """
    if n < 0 or k < 0 or k > n:
        raise ValueError(f"need 0 <= k <= n, got k={k}, n={n}")
    if n == 0:
        return 0.0, 1.0
    p = k / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def format_rate(k: int, n: int, interval: bool = False) -> str:
    """Format a success count as ``k/n (p%)``, optionally with its Wilson 95 % interval."""
    if n == 0:
        return "0/0 (-)"
    text = f"{k}/{n} ({100.0 * k / n:.0f}%)"
    if interval:
        lo, hi = wilson_interval(k, n)
        text += f" [{100 * lo:.0f}-{100 * hi:.0f}]"
    return text


def median(values: Iterable[float]) -> float:
    """Median of a non-empty collection (the mean of the middle two for an even count)."""
    xs = sorted(values)
    if not xs:
        raise ValueError("median of an empty collection")
    mid = len(xs) // 2
    return xs[mid] if len(xs) % 2 else 0.5 * (xs[mid - 1] + xs[mid])
