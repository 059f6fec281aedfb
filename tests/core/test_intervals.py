"""One Wilson interval: edgeparts.intervals (viz.wilson_interval) and sim.stats agree."""

from __future__ import annotations

import math

import pytest
from scipy.stats import norm

from edgeparts import viz
from edgeparts.errors import InputError
from edgeparts.intervals import wilson_interval
from edgeparts.sim.stats import binomial_interval


def _by_hand(k: int, n: int, level: float) -> tuple[float, float]:
    """The Wilson score interval written out (the reference)."""
    z = float(norm.ppf(0.5 + level / 2.0))
    p = k / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2.0 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n)) / denom
    return (0.0 if k == 0 else centre - half), (1.0 if k == n else centre + half)


@pytest.mark.parametrize("level", [0.8, 0.95, 0.99])
@pytest.mark.parametrize("n", [1, 2, 7, 30, 200, 2000])
def test_figures_and_stats_give_the_same_wilson_interval(n, level):
    for k in sorted({0, 1, n // 3, n // 2, n - 1, n}):
        figure = wilson_interval(k, n, level)
        stats = binomial_interval(k, n, level, method="wilson")
        assert figure == pytest.approx(stats, abs=1e-14)
        assert figure == pytest.approx(_by_hand(k, n, level), abs=1e-12)
        assert figure[0] <= k / n <= figure[1]


def test_wilson_interval_errors():
    with pytest.raises(InputError, match="successes <= total"):
        wilson_interval(3, 2)
    with pytest.raises(InputError, match="confidence level"):
        wilson_interval(1, 2, level=1.0)


def test_viz_exports_the_same_function():
    assert viz.wilson_interval is wilson_interval
