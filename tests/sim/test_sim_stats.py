"""Binomial intervals, rate tables and bar charts."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
from scipy.stats import binomtest

from edgeparts.errors import InputError
from edgeparts.sim.stats import (
    CSV_COLUMNS,
    IntervalMethod,
    RateRow,
    binomial_interval,
    ratio_interval,
    write_table,
)

Z95 = 1.959963984540054  # the 0.975 quantile of the standard normal


def wilson_by_hand(k, n, z=Z95):
    """The Wilson score interval written out, without scipy."""
    p = k / n
    centre = (p + z**2 / (2 * n)) / (1 + z**2 / n)
    half = z / (1 + z**2 / n) * math.sqrt(p * (1 - p) / n + z**2 / (4 * n**2))
    return max(0.0, centre - half), min(1.0, centre + half)


# --- intervals ---------------------------------------------------------------------------


def test_wilson_hand_computed_values():
    # 0/10: low 0, high z^2 / (n + z^2) = 3.8415 / 13.8415
    low, high = binomial_interval(0, 10)
    assert low == 0.0
    assert high == pytest.approx(Z95**2 / (10 + Z95**2), abs=1e-12)
    assert high == pytest.approx(0.27753, abs=1e-5)
    # 5/10: symmetric about 0.5, half-width z sqrt(n/4 + z^2/4) / (n + z^2)
    low, high = binomial_interval(5, 10)
    half = Z95 * math.sqrt(10 / 4 + Z95**2 / 4) / (10 + Z95**2)
    assert (low, high) == pytest.approx((0.5 - half, 0.5 + half), abs=1e-12)
    assert (low, high) == pytest.approx((0.23659, 0.76341), abs=1e-5)
    # 10/10 mirrors 0/10
    low, high = binomial_interval(10, 10)
    assert high == 1.0
    assert low == pytest.approx(10 / (10 + Z95**2), abs=1e-12)


@pytest.mark.parametrize(("k", "n"), [(0, 1), (1, 7), (13, 100), (126, 1000), (999, 1000)])
def test_wilson_matches_the_formula(k, n):
    assert binomial_interval(k, n, method="wilson") == pytest.approx(
        wilson_by_hand(k, n), abs=1e-12
    )


def test_wilson_other_level():
    z = 2.5758293035489004  # 0.995 quantile
    got = binomial_interval(3, 20, level=0.99)
    assert got == pytest.approx(wilson_by_hand(3, 20, z), abs=1e-12)


@pytest.mark.parametrize(("k", "n"), [(0, 10), (1, 10), (5, 10), (10, 10), (126, 1000)])
@pytest.mark.parametrize("level", [0.9, 0.95, 0.99])
def test_clopper_pearson_matches_scipy_binomtest(k, n, level):
    want = binomtest(k, n).proportion_ci(confidence_level=level, method="exact")
    got = binomial_interval(k, n, level, IntervalMethod.CLOPPER_PEARSON)
    assert got == pytest.approx((want.low, want.high), abs=1e-12)


def test_intervals_contain_the_rate_and_nest():
    for k in range(0, 21):
        wilson = binomial_interval(k, 20)
        exact = binomial_interval(k, 20, method="clopper-pearson")
        for low, high in (wilson, exact):
            assert 0.0 <= low <= k / 20 <= high <= 1.0
        narrow = binomial_interval(k, 20, level=0.8)
        assert wilson[0] <= narrow[0]
        assert narrow[1] <= wilson[1]


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((11, 10), "successes between 0 and total = 10, got 11"),
        ((-1, 10), "successes between 0 and total = 10, got -1"),
        ((0, 0), "total to be at least 1"),
        ((0, -3), "total to be at least 1"),
        ((1.5, 10), "successes to be an integer"),
        ((True, 10), "successes to be an integer"),
        ((1, 10.0), "total to be an integer"),
        ((1, 10, 1.0), "level"),
        ((1, 10, 0.0), "level"),
        ((1, 10, float("nan")), "level"),
        ((1, 10, 0.95, "agresti"), "Unknown interval method 'agresti'"),
    ],
)
def test_interval_errors(args, match):
    with pytest.raises(InputError, match=match):
        binomial_interval(*args)


def test_numpy_integers_are_accepted():
    assert binomial_interval(np.int64(3), np.int32(10)) == binomial_interval(3, 10)


# --- rows --------------------------------------------------------------------------------


def test_rate_row_from_counts():
    row = RateRow.from_counts("mug", 13, 100, method="clopper-pearson")
    assert (row.label, row.successes, row.total, row.rate) == ("mug", 13, 100, 0.13)
    assert (row.low, row.high) == binomial_interval(13, 100, method="clopper-pearson")
    assert (row.level, row.method) == (0.95, "clopper-pearson")
    assert list(row.as_dict()) == list(CSV_COLUMNS)


def test_rate_row_errors():
    with pytest.raises(InputError, match=r"rate = successes / total = 0.5 for 'a'"):
        RateRow("a", 5, 10, 0.4, 0.2, 0.8)
    with pytest.raises(InputError, match="low <= rate <= high"):
        RateRow("a", 5, 10, 0.5, 0.6, 0.8)
    with pytest.raises(InputError, match="low <= rate <= high"):
        RateRow("a", 5, 10, 0.5, 0.2, 1.2)
    with pytest.raises(InputError, match="successes between"):
        RateRow("a", 11, 10, 1.1, 0.2, 0.8)
    with pytest.raises(InputError, match="label to be a string"):
        RateRow(3, 5, 10, 0.5, 0.2, 0.8)  # type: ignore[arg-type]


# --- tables ------------------------------------------------------------------------------


def example_rows():
    return [
        RateRow.from_counts("mug", 126, 1000),
        RateRow.from_counts("wine | glass", 0, 40),
        RateRow.from_counts("teapot", 40, 40),
    ]


def test_write_table_round_trip(tmp_path):
    rows = example_rows()
    md_path, csv_path = write_table(
        rows, tmp_path / "rates.md", tmp_path / "rates.csv", "Random grasps"
    )
    assert (md_path, csv_path) == (tmp_path / "rates.md", tmp_path / "rates.csv")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rates.csv", "rates.md"]  # no temps

    with open(csv_path, newline="", encoding="utf-8") as fh:
        records = list(csv.DictReader(fh))
    assert list(records[0]) == list(CSV_COLUMNS)
    for record, row in zip(records, rows, strict=True):
        assert record["label"] == row.label
        assert (int(record["successes"]), int(record["total"])) == (row.successes, row.total)
        for key in ("rate", "low", "high", "level"):
            assert float(record[key]) == getattr(row, key)  # repr round-trips exactly
        assert record["method"] == "wilson"

    lines = md_path.read_text(encoding="utf-8").splitlines()
    assert lines[0] == "# Random grasps"
    table = [line for line in lines if line.startswith("|")]
    header = [c.strip() for c in table[0].strip("|").split("|")]
    assert header == [
        "label",
        "successes",
        "total",
        "rate (%)",
        "95% Wilson score interval (%)",
    ]
    assert set(table[1].replace("|", "")) <= set("-: ")
    parsed = []
    for line in table[2:]:
        cells = [c.strip() for c in line.strip("|").replace("\\|", "\0").split("|")]
        parsed.append([c.replace("\0", "|") for c in cells])
    assert [p[0] for p in parsed] == [row.label for row in rows]
    for cells, row in zip(parsed, rows, strict=True):
        assert (int(cells[1]), int(cells[2])) == (row.successes, row.total)
        assert float(cells[3]) == pytest.approx(100 * row.rate, abs=0.05)
        low, high = (float(x) for x in cells[4].split(" - "))
        assert (low, high) == pytest.approx((100 * row.low, 100 * row.high), abs=0.05)
    assert "Intervals: two-sided 95% Wilson score interval" in lines[-1]


def test_write_table_errors(tmp_path):
    md, cs = tmp_path / "t.md", tmp_path / "t.csv"
    with pytest.raises(InputError, match="at least one row"):
        write_table([], md, cs, "t")
    with pytest.raises(InputError, match="RateRow objects, got dict at row 1"):
        write_table([example_rows()[0], {"label": "x"}], md, cs, "t")
    mixed = [RateRow.from_counts("a", 1, 2), RateRow.from_counts("b", 1, 2, level=0.9)]
    with pytest.raises(InputError, match="one interval level and method"):
        write_table(mixed, md, cs, "t")
    with pytest.raises(InputError, match="Cannot write"):
        write_table(example_rows(), tmp_path / "missing" / "t.md", cs, "t")
    assert list(tmp_path.iterdir()) == []


# --- chart -------------------------------------------------------------------------------


def test_ratio_interval_katz():
    # Hand-computed: (30/100) / (10/100) = 3; log-SE sqrt(1/30 - 1/100 + 1/10 - 1/100).
    ratio, low, high = ratio_interval(30, 100, 10, 100)
    se = math.sqrt(1 / 30 - 1 / 100 + 1 / 10 - 1 / 100)
    assert ratio == pytest.approx(3.0)
    assert low == pytest.approx(3.0 * math.exp(-Z95 * se))
    assert high == pytest.approx(3.0 * math.exp(Z95 * se))
    # more trials, narrower; the interval always holds the ratio
    _, low2, high2 = ratio_interval(300, 1000, 100, 1000)
    assert low < low2 < 3.0 < high2 < high
    ratio, low, high = ratio_interval(0, 50, 5, 50)
    assert ratio == 0.0
    assert low == 0.0
    assert high > 0.0
    with pytest.raises(InputError, match="no success"):
        ratio_interval(3, 10, 0, 10)


# --- Table III pooled over seeds (sim/pooling.py) ---

_T3_HEAD = "config,seed,object,planner_successes,planner_n,transfer_successes,transfer_n,ratio\n"


def _write_t3(folder, rows):
    folder.mkdir(parents=True, exist_ok=True)
    body = "".join(f"{c},{s},{o},{a},{b},{k},{n},0\n" for c, s, o, a, b, k, n in rows)
    (folder / "table3.csv").write_text(_T3_HEAD + body)
    return folder


def test_read_table3_rows_and_types(tmp_path):
    from edgeparts.sim.pooling import read_table3

    run = _write_t3(tmp_path / "s0", [("paper", 0, "mug", 10, 100, 30, 100)])
    rows = read_table3(run)
    assert rows == [
        {
            "config": "paper",
            "object": "mug",
            "seed": 0,
            "planner_successes": 10,
            "planner_n": 100,
            "transfer_successes": 30,
            "transfer_n": 100,
        }
    ]
    assert read_table3(run / "table3.csv") == rows


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("config,seed,object\npaper,0,mug\n", "lacks the columns planner_successes"),
        (_T3_HEAD + "paper,0,mug,x,100,3,10,0\n", "planner_successes 'x' is not an integer"),
        (_T3_HEAD + "paper,0,mug,101,100,3,10,0\n", "planner 101 of 100"),
        (_T3_HEAD + "paper,0,mug,1,100,3,0,0\n", "transfer 3 of 0"),
        (_T3_HEAD + "paper,0,mug,1,100,3,10,0\npaper,0,mug,1,100,3,10,0\n", "a second row"),
        (_T3_HEAD, "has no rows"),
        (b"\xff\xfe\x00garbage", "is not a UTF-8 CSV file"),
    ],
)
def test_read_table3_errors(tmp_path, text, match):
    from edgeparts.sim.pooling import read_table3

    if isinstance(text, bytes):
        (tmp_path / "table3.csv").write_bytes(text)
    else:
        (tmp_path / "table3.csv").write_text(text)
    with pytest.raises(InputError, match=match):
        read_table3(tmp_path)
    with pytest.raises(InputError, match="No Table III at"):
        read_table3(tmp_path / "missing")


def test_pool_sums_counts_and_matches_katz(tmp_path):
    from edgeparts.sim.pooling import pool_table3, read_table3

    a = read_table3(_write_t3(tmp_path / "a", [("paper", 0, "mug", 10, 100, 30, 100)]))
    b = read_table3(_write_t3(tmp_path / "b", [("paper", 1, "mug", 20, 100, 25, 50)]))
    (p,) = pool_table3([a, b])
    assert (p["planner_successes"], p["planner_n"]) == (30, 200)
    assert (p["transfer_successes"], p["transfer_n"]) == (55, 150)
    assert p["seeds"] == [0, 1]
    # reference: the Katz log interval written out by hand
    ratio = (55 / 150) / (30 / 200)
    se = math.sqrt(1 / 55 - 1 / 150 + 1 / 30 - 1 / 200)
    assert p["ratio"] == pytest.approx(ratio)
    assert p["low"] == pytest.approx(ratio * math.exp(-1.959964 * se), rel=1e-6)
    assert p["high"] == pytest.approx(ratio * math.exp(1.959964 * se), rel=1e-6)
    assert p["seed_ratios"] == pytest.approx([3.0, 2.5])
    # invariance: the order of the runs does not matter
    (q,) = pool_table3([b, a])
    assert q == p


def test_pool_errors(tmp_path):
    from edgeparts.sim.pooling import pool_table3, read_table3

    a = read_table3(_write_t3(tmp_path / "a", [("paper", 0, "mug", 10, 100, 30, 100)]))
    with pytest.raises(InputError, match="at least one run"):
        pool_table3([])
    with pytest.raises(InputError, match="Seed 0 appears twice for paper on mug"):
        pool_table3([a, a])


def test_write_pooled_files_and_cli(tmp_path, capsys):
    from edgeparts.pipelines.cli import main

    _write_t3(
        tmp_path / "s0",
        [("paper", 0, "mug", 10, 100, 30, 100), ("default", 0, "mug", 10, 100, 12, 100)],
    )
    _write_t3(
        tmp_path / "s1",
        [("paper", 1, "mug", 20, 100, 50, 100), ("default", 1, "mug", 20, 100, 21, 100)],
    )
    out = tmp_path / "results"
    assert (
        main(["experiment", "pool", str(tmp_path / "s0"), str(tmp_path / "s1"), "-o", str(out)])
        == 0
    )
    assert "| paper | mug | 0 1 |" in capsys.readouterr().out
    with (out / "table3.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [(r["config"], r["seed"]) for r in rows] == [
        ("paper", "0"),
        ("default", "0"),
        ("paper", "1"),
        ("default", "1"),
    ]
    assert float(rows[0]["ratio"]) == pytest.approx(3.0)
    with (out / "table3_pooled.csv").open() as f:
        pooled = {r["config"]: r for r in csv.DictReader(f)}
    assert float(pooled["paper"]["ratio"]) == pytest.approx((80 / 200) / (30 / 200))
    assert pooled["paper"]["seed_ratios"] == "3.00 2.50"
    md = (out / "table3_pooled.md").read_text()
    assert "| paper | mug | 0 1 | 15.0% (30 / 200) | 40.0% (80 / 200) | 2.67x" in md
    assert md.count("| yes |") == 1  # paper: 2.67x with a lower bound above 1.5x
    # a file where the folder should be: one-line error, exit 2
    (tmp_path / "afile").write_text("x")
    assert main(["experiment", "pool", str(tmp_path / "s0"), "-o", str(tmp_path / "afile")]) == 2
    assert "is a file; give a folder" in capsys.readouterr().err


def test_transfer_ratio_is_katz_and_tolerates_a_planner_without_success():
    from edgeparts.sim.stats import transfer_ratio

    assert transfer_ratio(30, 100, 10, 100) == ratio_interval(30, 100, 10, 100)
    ratio, low, high = transfer_ratio(3, 10, 0, 100)
    assert ratio == math.inf
    assert math.isnan(low)
    assert high == math.inf
