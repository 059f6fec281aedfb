"""Tests of the matplotlib figures of edgeparts.viz (Fig. 11, Table III, part panels)."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from edgeparts import viz
from edgeparts.datasets import testbed
from edgeparts.errors import InputError
from edgeparts.parts import cut_part
from edgeparts.sim.stats import RateRow, binomial_interval

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _svg_ok(path):
    root = ET.parse(path).getroot()
    assert root.tag.endswith("svg")


def test_generality_vs_size_points_labels_and_best(tmp_path):
    sizes = np.array([0.02, 0.05, 0.08, 0.11])
    gen = np.array([0.1, 0.4, 0.3, 0.2])
    png, svg = tmp_path / "g.png", tmp_path / "g.svg"
    fig = viz.plot_generality_vs_size(
        sizes, gen, [png, svg], stderr=np.full(4, 0.02), labels=["a", "b", "a", "b"]
    )
    (ax,) = fig.axes
    assert ax.get_xlabel() == "part diameter (mm)"
    assert ax.get_ylabel() == "generality m(p, L)"
    offsets = [c.get_offsets() for c in ax.collections if c.get_label() in ("a", "b")]
    assert sum(len(o) for o in offsets) == 4
    np.testing.assert_allclose(np.sort(np.concatenate(offsets)[:, 0]), 1e3 * sizes)
    (best,) = [c for c in ax.collections if c.get_label() == "best"]
    np.testing.assert_allclose(best.get_offsets(), [[50.0, 0.4]])
    assert png.read_bytes().startswith(PNG_MAGIC)
    _svg_ok(svg)
    # The same figure twice gives the same SVG bytes (no date in the file).
    again = [tmp_path / "again.png", tmp_path / "again.svg"]
    viz.plot_generality_vs_size(
        sizes, gen, again, stderr=np.full(4, 0.02), labels=["a", "b", "a", "b"]
    )
    assert again[1].read_bytes() == svg.read_bytes()


def test_generality_vs_size_errors(tmp_path):
    with pytest.raises(InputError, match="as many sizes"):
        viz.plot_generality_vs_size([0.1, 0.2], [0.3])
    with pytest.raises(InputError, match="finite"):
        viz.plot_generality_vs_size([0.1], [np.nan])
    with pytest.raises(InputError, match=r"\.png or \.svg"):
        viz.plot_generality_vs_size([0.1], [0.3], tmp_path / "g.pdf")
    with pytest.raises(InputError, match="Cannot write"):
        viz.plot_generality_vs_size([0.1], [0.3], tmp_path / "missing" / "g.png")
    assert not (tmp_path / "missing").exists()


def test_wilson_interval_matches_sim_stats():
    for k, n in [(0, 10), (3, 10), (10, 10), (151, 1000)]:
        np.testing.assert_allclose(viz.wilson_interval(k, n), binomial_interval(k, n), atol=1e-12)
    with pytest.raises(InputError, match="successes"):
        viz.wilson_interval(5, 3)


def test_table3_bars_and_intervals(tmp_path):
    rows = [
        {"object": "mug", "planner": (15, 100), "transfer": RateRow.from_counts("m", 30, 100)},
        {
            "object": "goblet",
            "planner": RateRow.from_counts("g", 5, 80).as_dict(),
            "transfer": (20, 80),
        },
    ]
    fig = viz.plot_table3(rows, [tmp_path / "t.png", tmp_path / "t.svg"])
    (ax,) = fig.axes
    assert ax.get_ylabel() == "success rate (%)"
    assert [t.get_text() for t in ax.get_xticklabels()] == ["mug", "goblet"]
    assert len(ax.containers) >= 2
    bars = [c for c in ax.containers if hasattr(c, "patches")]
    heights = [[p.get_height() for p in c.patches] for c in bars]
    np.testing.assert_allclose(heights, [[15.0, 6.25], [30.0, 25.0]])
    caps = [c for c in ax.containers if not hasattr(c, "patches")]
    segs = caps[0].lines[2][0].get_segments()  # planner error bars
    low, high = binomial_interval(15, 100)
    np.testing.assert_allclose([segs[0][0][1], segs[0][1][1]], [100 * low, 100 * high])
    assert (tmp_path / "t.png").read_bytes().startswith(PNG_MAGIC)
    _svg_ok(tmp_path / "t.svg")


def test_table3_rows_from_experiment_json_and_errors():
    rate = RateRow.from_counts("x", 3, 10).as_dict()
    experiment = {
        "table2": {"mug": rate, "cup": rate},
        "table1": {"1": {"mug": rate, "cup": rate}},
        "own": {"mug": rate},
    }
    rows = viz.table3_rows(experiment)
    assert [r["object"] for r in rows] == ["mug", "cup"]
    assert list(rows[0]) == ["object", "planner", "transfer", "own g_o"]
    fig = viz.plot_table3(rows)
    bars = [c for c in fig.axes[0].containers if hasattr(c, "patches")]
    assert len(bars) == 3
    assert np.isnan(bars[2].patches[1].get_height())
    with pytest.raises(InputError, match="table1"):
        viz.table3_rows({"table2": {}})
    with pytest.raises(InputError, match="at least one row"):
        viz.plot_table3([])
    with pytest.raises(InputError, match="rate, low and high"):
        viz.plot_table3([{"object": "a", "planner": {"n": 3}}])


def test_part_panels(tmp_path):
    library = testbed.handle_library(rng=np.random.default_rng(0), n_points=300, n_grasps=40)
    model = library[0]
    parts = [cut_part(model, model.grasps.positions_[i], 0.05, min_points=5) for i in (0, 5)]
    fig = viz.plot_part_panels(parts, library, tmp_path / "p.png", max_points=200, max_grasps=30)
    assert len(fig.axes) == 6
    first = fig.axes[0]
    assert (first.get_xlabel(), first.get_ylabel()) == ("x (mm)", "z (mm)")
    n_obj, n_part = (len(c.get_offsets()) for c in first.collections[:2])
    assert n_obj == 200
    assert n_part == min(parts[0].n_points, 200)
    top = fig.axes[2]
    assert (top.get_xlabel(), top.get_ylabel()) == ("x (mm)", "y (mm)")
    palms = top.collections[-1].get_offsets()
    assert len(palms) == min(parts[0].n_grasps, 30)
    assert (tmp_path / "p.png").read_bytes().startswith(PNG_MAGIC)
    with pytest.raises(InputError, match="not among the objects"):
        viz.plot_part_panels(parts, [library[1]])
    with pytest.raises(InputError, match="at least one part"):
        viz.plot_part_panels([], library)
