"""Success rates with binomial confidence intervals, as tables and bar charts.

The experiment tables report, for every row (an object, a part, a method), the number of
successful grasps out of the number tried, the rate and a two-sided confidence interval on
the rate: the Wilson score interval by default (good coverage even at 0 or n successes), or
the exact Clopper-Pearson interval (conservative). Tables are written as Markdown and CSV,
charts as PNG; every file is written atomically (a temporary file next to the target,
renamed over it).
"""

from __future__ import annotations

import csv
import io
import math
import numbers
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from scipy import stats as _scipy_stats

from edgeparts.errors import Choice, InputError
from edgeparts.intervals import wilson_interval
from edgeparts.io.files import write_text_atomic

__all__ = [
    "CSV_COLUMNS",
    "IntervalMethod",
    "RateRow",
    "binomial_interval",
    "csv_table",
    "markdown_table",
    "ratio_interval",
    "transfer_ratio",
    "write_table",
]

CSV_COLUMNS = ("label", "successes", "total", "rate", "low", "high", "level", "method")
_RATE_ATOL = 1e-12


class IntervalMethod(Choice):
    """How :func:`binomial_interval` computes the interval."""

    WILSON = "wilson"
    CLOPPER_PEARSON = "clopper-pearson"

    @classmethod
    def _names(cls) -> tuple[str, str]:
        return ("interval method", "methods")


def _check_counts(successes: object, total: object) -> tuple[int, int]:
    for name, value in (("successes", successes), ("total", total)):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            msg = f"Expected {name} to be an integer, got {value!r}."
            raise InputError(msg)
    k, n = int(successes), int(total)  # type: ignore[call-overload]
    if n < 1:
        msg = f"Expected total to be at least 1 trial, got {n}."
        raise InputError(msg)
    if not 0 <= k <= n:
        msg = f"Expected successes between 0 and total = {n}, got {k}."
        raise InputError(msg)
    return k, n


def _check_level(level: object) -> float:
    try:
        value = float(level)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        value = math.nan
    if not 0.0 < value < 1.0:
        msg = f"Expected level to be a confidence level strictly between 0 and 1, got {level!r}."
        raise InputError(msg)
    return value


def binomial_interval(
    successes: int,
    total: int,
    level: float = 0.95,
    method: IntervalMethod | str = IntervalMethod.WILSON,
) -> tuple[float, float]:
    """Return a two-sided confidence interval on a binomial success rate.

    Parameters
    ----------
    successes : int
        Number of successes, 0 <= successes <= total.
    total : int
        Number of trials, >= 1.
    level : float
        Confidence level, strictly between 0 and 1.
    method : IntervalMethod or {"wilson", "clopper-pearson"}
        ``"wilson"``: the Wilson score interval
        ``(p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)`` with ``p = k/n`` and
        ``z`` the ``(1 + level)/2`` normal quantile. ``"clopper-pearson"``: the exact
        interval from beta quantiles, ``Beta((1-level)/2; k, n-k+1)`` and
        ``Beta((1+level)/2; k+1, n-k)``.

    Returns
    -------
    (low, high) : tuple of float
        Bounds on the rate, ``0 <= low <= k/n <= high <= 1``; ``low`` is exactly 0 when
        there is no success and ``high`` exactly 1 when every trial succeeded.
    """
    k, n = _check_counts(successes, total)
    conf = _check_level(level)
    kind = IntervalMethod.parse(method)
    alpha = 1.0 - conf
    if kind is IntervalMethod.WILSON:  # the one implementation, in core
        low, high = wilson_interval(k, n, conf)
    else:
        low = float(_scipy_stats.beta.ppf(alpha / 2.0, k, n - k + 1)) if k > 0 else 0.0
        high = float(_scipy_stats.beta.ppf(1.0 - alpha / 2.0, k + 1, n - k)) if k < n else 1.0
    if k == 0:
        low = 0.0
    if k == n:
        high = 1.0
    return low, high


def ratio_interval(
    successes_a: int, total_a: int, successes_b: int, total_b: int, level: float = 0.95
) -> tuple[float, float, float]:
    """The ratio of two success rates, (k_a / n_a) / (k_b / n_b), with a confidence interval.

    The Katz log interval of a risk ratio: ``log r +- z sqrt(1/k_a - 1/n_a + 1/k_b - 1/n_b)``,
    z the ``(1 + level) / 2`` normal quantile; with no success in a the ratio and its low
    bound are 0 and the high bound uses 0.5 successes (the usual continuity correction).

    Parameters
    ----------
    successes_a, total_a : int
        Numerator counts (e.g. transferred grasps).
    successes_b, total_b : int
        Denominator counts (e.g. the planner's), ``successes_b >= 1``.
    level : float

    Returns
    -------
    (ratio, low, high) : tuple of float
    """
    ka, na = _check_counts(successes_a, total_a)
    kb, nb = _check_counts(successes_b, total_b)
    if kb == 0:
        msg = "The denominator rate has no success; the ratio is undefined."
        raise InputError(msg)
    z = float(_scipy_stats.norm.ppf(0.5 + _check_level(level) / 2.0))
    ratio = (ka / na) / (kb / nb)
    k_eff = ka if ka > 0 else 0.5
    spread = z * math.sqrt(1.0 / k_eff - 1.0 / na + 1.0 / kb - 1.0 / nb)
    centre = math.log((k_eff / na) / (kb / nb))
    low = 0.0 if ka == 0 else math.exp(centre - spread)
    return ratio, low, math.exp(centre + spread)


def transfer_ratio(
    transfer_successes: int, transfer_n: int, planner_successes: int, planner_n: int
) -> tuple[float, float, float]:
    """Table III's ratio, transfer rate / planner rate, with its 95% Katz interval.

    As :func:`ratio_interval`, except that a planner without a success gives
    ``(inf, nan, inf)`` instead of an error, so that a table can still be written.
    """
    if planner_successes == 0:
        return math.inf, math.nan, math.inf
    return ratio_interval(transfer_successes, transfer_n, planner_successes, planner_n)


@dataclass(frozen=True)
class RateRow:
    """One row of a success-rate table.

    Attributes
    ----------
    label : str
        What the row counts (an object, a part, a method).
    successes, total : int
        Successful trials and trials, ``0 <= successes <= total``, ``total >= 1``.
    rate : float
        ``successes / total``.
    low, high : float
        Confidence interval on the rate, ``0 <= low <= rate <= high <= 1``.
    level : float
        Confidence level of the interval.
    method : str
        Interval method (an :class:`IntervalMethod` value).
    """

    label: str
    successes: int
    total: int
    rate: float
    low: float
    high: float
    level: float = 0.95
    method: str = IntervalMethod.WILSON.value

    def __post_init__(self) -> None:
        if not isinstance(self.label, str):
            msg = f"Expected label to be a string, got {type(self.label).__name__}."
            raise InputError(msg)
        k, n = _check_counts(self.successes, self.total)
        level = _check_level(self.level)
        method = IntervalMethod.parse(self.method).value
        rate, low, high = (float(x) for x in (self.rate, self.low, self.high))
        if abs(rate - k / n) > _RATE_ATOL:
            msg = f"Expected rate = successes / total = {k / n!r} for {self.label!r}, got {rate!r}."
            raise InputError(msg)
        if not (0.0 <= low <= rate + _RATE_ATOL and rate <= high + _RATE_ATOL and high <= 1.0):
            msg = (
                f"Expected 0 <= low <= rate <= high <= 1 for {self.label!r}, "
                f"got low {low!r}, rate {rate!r}, high {high!r}."
            )
            raise InputError(msg)
        for name, value in (
            ("successes", k),
            ("total", n),
            ("rate", rate),
            ("low", low),
            ("high", high),
            ("level", level),
            ("method", method),
        ):
            object.__setattr__(self, name, value)

    @classmethod
    def from_counts(
        cls,
        label: str,
        successes: int,
        total: int,
        level: float = 0.95,
        method: IntervalMethod | str = IntervalMethod.WILSON,
    ) -> RateRow:
        """Build a row from counts with :func:`binomial_interval`."""
        low, high = binomial_interval(successes, total, level, method)
        k, n = _check_counts(successes, total)
        kind = IntervalMethod.parse(method).value
        return cls(label, k, n, k / n, low, high, level, kind)

    def as_dict(self) -> dict[str, Any]:
        """Return the row as JSON-ready builtins, keys in :data:`CSV_COLUMNS` order."""
        return {name: getattr(self, name) for name in CSV_COLUMNS}


def _check_rows(rows: object) -> list[RateRow]:
    if isinstance(rows, RateRow) or not isinstance(rows, Sequence):
        msg = f"Expected rows to be a sequence of RateRow, got {type(rows).__name__}."
        raise InputError(msg)
    out = list(rows)
    if not out:
        msg = "Expected at least one row, got none."
        raise InputError(msg)
    for i, row in enumerate(out):
        if not isinstance(row, RateRow):
            msg = f"Expected rows to be RateRow objects, got {type(row).__name__} at row {i}."
            raise InputError(msg)
    return out


def _interval_caption(rows: list[RateRow]) -> str:
    kinds = {(row.level, row.method) for row in rows}
    if len(kinds) != 1:
        msg = f"Expected every row to share one interval level and method, got {sorted(kinds)}."
        raise InputError(msg)
    level, method = kinds.pop()
    name = {"wilson": "Wilson score", "clopper-pearson": "Clopper-Pearson (exact)"}[method]
    return f"{100.0 * level:g}% {name} interval"


def _md_cell(text: str) -> str:
    return text.replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ")


def markdown_table(rows: Sequence[RateRow], title: str) -> str:
    """Return the Markdown text that :func:`write_table` writes (rates in percent)."""
    checked = _check_rows(rows)
    caption = _interval_caption(checked)
    lines = [
        f"# {_md_cell(str(title))}",
        "",
        f"| label | successes | total | rate (%) | {caption} (%) |",
        "|---|---:|---:|---:|---:|",
    ]
    for row in checked:
        lines.append(
            f"| {_md_cell(row.label)} | {row.successes} | {row.total} | "
            f"{100.0 * row.rate:.1f} | {100.0 * row.low:.1f} - {100.0 * row.high:.1f} |"
        )
    lines += ["", f"Intervals: two-sided {caption} on the success rate.", ""]
    return "\n".join(lines)


def csv_table(rows: Sequence[RateRow]) -> str:
    """Return the CSV text that :func:`write_table` writes (rates as fractions, full precision)."""
    checked = _check_rows(rows)
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for row in checked:
        writer.writerow([repr(v) if isinstance(v, float) else v for v in row.as_dict().values()])
    return buffer.getvalue()


def write_table(
    rows: Sequence[RateRow],
    md_path: str | os.PathLike[str],
    csv_path: str | os.PathLike[str],
    title: str,
) -> tuple[Path, Path]:
    """Write a success-rate table as Markdown and as CSV, each atomically.

    Parameters
    ----------
    rows : sequence of RateRow
        At least one row; all rows share one interval level and method.
    md_path : path
        Markdown file: a ``# title`` heading, a table with rates and intervals in percent
        (one decimal) and a line naming the interval.
    csv_path : path
        CSV file with the header :data:`CSV_COLUMNS`, rates as fractions at full precision.
    title : str
        Heading of the Markdown table.

    Returns
    -------
    (md_path, csv_path) : tuple of Path
    """
    md_text = markdown_table(rows, title)
    csv_text = csv_table(rows)
    return write_text_atomic(md_path, md_text), write_text_atomic(csv_path, csv_text)
