"""The statistics the studies report: Wilson intervals of success rates."""

from __future__ import annotations

__all__ = ["wilson_interval"]


def wilson_interval(k: int, n: int) -> tuple[float, float]:
    """The Wilson 95 % interval of a success rate k/n (scipy's binomtest)."""
    from scipy.stats import binomtest

    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=0.95, method="wilson")
    return float(ci.low), float(ci.high)
