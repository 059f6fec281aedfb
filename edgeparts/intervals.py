"""Confidence intervals on success rates (the executed-grasp tables and figures)."""

from __future__ import annotations

from edgeparts.errors import InputError

__all__ = ["wilson_interval"]


def wilson_interval(successes: int, total: int, level: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval (low, high) on a success rate ``successes / total``.

    Parameters
    ----------
    successes, total : int
        0 <= successes <= total, total >= 1.
    level : float
        Confidence level, strictly between 0 and 1 (default 0.95).

    Returns
    -------
    (float, float)
        The interval's ends, rates in [0, 1].

    scipy's ``binomtest(successes, total).proportion_ci(method="wilson")``, exactly 0 and 1
    at no and at every success. The project's one Wilson interval: the figures of
    :mod:`edgeparts.viz` and :func:`edgeparts.sim.stats.binomial_interval` (``method="wilson"``)
    call it.
    """
    from scipy.stats import binomtest

    if total < 1 or not 0 <= successes <= total:
        msg = f"Expected 0 <= successes <= total and total >= 1, got {successes} of {total}."
        raise InputError(msg)
    if not 0.0 < level < 1.0:
        msg = f"Expected a confidence level strictly between 0 and 1, got {level}."
        raise InputError(msg)
    ci = binomtest(successes, total).proportion_ci(confidence_level=level, method="wilson")
    low = 0.0 if successes == 0 else max(0.0, float(ci.low))
    high = 1.0 if successes == total else min(1.0, float(ci.high))
    return low, high
