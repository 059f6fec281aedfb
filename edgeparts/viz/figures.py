"""Matplotlib figures of the paper: generality vs size (Fig. 11), Table III bars, part panels.

Private; the public names are re-exported by :mod:`edgeparts.viz`. Figures are built
without pyplot (no global state, no GUI backend: a :class:`matplotlib.figure.Figure` on the
Agg canvas) and written atomically as PNG or SVG by the suffix of each path. matplotlib is
imported inside the functions only.
"""

from __future__ import annotations

import io
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from edgeparts.errors import InputError
from edgeparts.intervals import wilson_interval
from edgeparts.io.files import write_bytes_atomic
from edgeparts.models import ObjectLibrary, ObjectModel, Part, RankedPart

__all__ = [
    "plot_generality_vs_size",
    "plot_part_panels",
    "plot_table3",
    "save_figure",
    "table3_rows",
    "wilson_interval",
]

_FORMATS = ("png", "svg")
_PathArg = str | os.PathLike[str] | Sequence[str | os.PathLike[str]] | None


def _figure(width: float, height: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _paths(path: _PathArg) -> list[Path]:
    if path is None:
        return []
    items = [path] if isinstance(path, str | os.PathLike) else list(path)
    out = []
    for item in items:
        target = Path(os.fspath(item))
        fmt = target.suffix.lower().lstrip(".")
        if fmt not in _FORMATS:
            msg = f"Expected a figure path ending in .png or .svg, got {target}."
            raise InputError(msg)
        out.append(target)
    return out


def save_figure(fig: Any, path: _PathArg) -> list[Path]:
    """Write ``fig`` to each path, as PNG or SVG by its suffix, atomically.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : path or sequence of paths
        Each ending in ``.png`` or ``.svg``.

    Returns
    -------
    list of Path
    """
    import matplotlib

    written = []
    for target in _paths(path):
        buffer = io.BytesIO()
        fmt = target.suffix.lower().lstrip(".")
        # No date and fixed element ids keep the output byte-identical between runs.
        metadata = {"Date": None} if fmt == "svg" else {"Software": None}
        with matplotlib.rc_context({"svg.hashsalt": "edgeparts"}):
            fig.savefig(buffer, format=fmt, dpi=120, metadata=metadata)
        written.append(write_bytes_atomic(target, buffer.getvalue()))
    return written


def plot_generality_vs_size(
    sizes_m: Any,
    generality: Any,
    path: _PathArg = None,
    *,
    stderr: Any = None,
    labels: Sequence[str] | None = None,
    title: str = "Generality vs part size",
) -> Any:
    """Fig. 11: generality m(p, L) against part diameter, with the best part marked.

    Parameters
    ----------
    sizes_m : array_like of shape (n,), metres
        Part diameters (2 r), plotted in millimetres.
    generality : array_like of shape (n,)
    path : path or sequence of paths, optional
        ``.png`` / ``.svg`` files to write.
    stderr : array_like of shape (n,), optional
        Error bars.
    labels : sequence of n str, optional
        A group per part (its source object): one colour and legend entry per group.
    title : str

    Returns
    -------
    matplotlib.figure.Figure
        One axes: one scatter collection per group, then the best-part marker.
    """
    x = 1e3 * np.asarray(sizes_m, dtype=np.float64).reshape(-1)
    y = np.asarray(generality, dtype=np.float64).reshape(-1)
    if x.shape != y.shape or len(x) == 0:
        msg = f"Expected as many sizes as generalities (at least one), got {len(x)} and {len(y)}."
        raise InputError(msg)
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        msg = "Expected finite sizes and generalities, got NaN or infinity."
        raise InputError(msg)
    groups = ["part"] * len(x) if labels is None else [str(s) for s in labels]
    if len(groups) != len(x):
        msg = f"Expected {len(x)} labels, got {len(groups)}."
        raise InputError(msg)
    fig = _figure(6.0, 4.0)
    ax = fig.add_subplot()
    if stderr is not None:
        e = np.asarray(stderr, dtype=np.float64).reshape(-1)
        ax.errorbar(x, y, yerr=e, fmt="none", ecolor="0.7", elinewidth=0.8, zorder=1)
    for g in dict.fromkeys(groups):
        mine = np.array([s == g for s in groups])
        ax.scatter(x[mine], y[mine], s=18, label=g if labels is not None else None, zorder=2)
    best = int(np.argmax(y))
    ax.scatter([x[best]], [y[best]], s=160, marker="*", color="crimson", zorder=3, label="best")
    ax.annotate(
        f"best: {x[best]:.0f} mm, {y[best]:.3f}",
        (x[best], y[best]),
        xytext=(6, 6),
        textcoords="offset points",
        fontsize=8,
    )
    ax.set_xlabel("part diameter (mm)")
    ax.set_ylabel("generality m(p, L)")
    ax.set_title(title, fontsize=10)
    ax.set_xlim(0.0, 1.1 * float(x.max()) + 1e-9)
    ax.set_ylim(0.0, 1.15 * float(y.max()) + 1e-9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    save_figure(fig, path)
    return fig


def _rate(value: Any, where: str) -> tuple[float, float, float]:
    """(rate, low, high) from a mapping/object with rate, low, high or a (successes, total)."""
    if value is None:  # this row lacks the series: no bar
        return math.nan, math.nan, math.nan
    if isinstance(value, tuple | list) and len(value) == 2:
        k, n = int(value[0]), int(value[1])
        lo, hi = wilson_interval(k, n)
        return k / n, lo, hi
    names = ("rate", "low", "high")
    if isinstance(value, Mapping):
        found = [value.get(name) for name in names]
    else:
        found = [getattr(value, name, None) for name in names]
    if found[0] is None:
        msg = f"Expected {where} as (successes, total) or with rate, low and high, got {value!r}."
        raise InputError(msg)
    rate = float(found[0])
    low = rate if found[1] is None else float(found[1])
    return rate, low, rate if found[2] is None else float(found[2])


def table3_rows(experiment: Mapping[str, Any], k: int = 1) -> list[dict[str, Any]]:
    """Rows for :func:`plot_table3` from the contents of a paper-sim ``experiment.json``.

    Planner rates from ``table2``, transfer rates from ``table1[str(k)]`` and, when present,
    the own-g_o reference from ``own`` (each a RateRow dict with rate, low, high).
    """
    try:
        planner = experiment["table2"]
        transfer = experiment["table1"][str(k)]
    except (KeyError, TypeError) as err:
        msg = f"Expected an experiment.json with table2 and table1[{str(k)!r}], missing {err}."
        raise InputError(msg) from err
    own = experiment.get("own", {})
    rows = []
    for name in planner:
        row: dict[str, Any] = {"object": name, "planner": planner[name], "transfer": transfer[name]}
        if name in own:
            row["own g_o"] = own[name]
        rows.append(row)
    return rows


def plot_table3(
    rows: Sequence[Mapping[str, Any]],
    path: _PathArg = None,
    *,
    title: str = "Table III: surface-normal planner vs grasp transfer",
    percent: bool = True,
) -> Any:
    """Table III as grouped bars: per object, planner vs transfer (and more) with 95% intervals.

    Parameters
    ----------
    rows : sequence of mappings
        One per object: ``"object"`` (its name) and one entry per series (``"planner"``,
        ``"transfer"``, optionally ``"own g_o"`` ...), each a ``(successes, total)`` pair
        (Wilson 95% interval) or a mapping / object with ``rate``, ``low``, ``high`` (e.g.
        ``edgeparts.sim.stats.RateRow`` or its ``as_dict()``). Series are taken in the order
        of the first row; a row without one gets no bar there.
    path : path or sequence of paths, optional
    title : str
    percent : bool
        Rates in percent (0-100) rather than fractions.

    Returns
    -------
    matplotlib.figure.Figure
        One axes with one bar container per series.
    """
    rows = list(rows)
    if not rows or not all(isinstance(r, Mapping) and "object" in r for r in rows):
        msg = "Expected at least one row, each a mapping with an 'object' name and its rates."
        raise InputError(msg)
    series = [key for key in rows[0] if key != "object"]
    if not series:
        msg = f"Expected rates (e.g. 'planner', 'transfer') in the rows, got only {rows[0]!r}."
        raise InputError(msg)
    scale = 100.0 if percent else 1.0
    fig = _figure(max(5.0, 1.6 * len(rows) + 2.0), 4.0)
    ax = fig.add_subplot()
    width = 0.8 / len(series)
    x = np.arange(len(rows))
    for i, name in enumerate(series):
        values = [_rate(r.get(name), f"rows[{j}][{name!r}]") for j, r in enumerate(rows)]
        rate = np.array([v[0] for v in values]) * scale
        low = np.array([v[1] for v in values]) * scale
        high = np.array([v[2] for v in values]) * scale
        ax.bar(
            x + (i - (len(series) - 1) / 2) * width,
            rate,
            width,
            yerr=[rate - low, high - rate],
            capsize=3,
            label=name,
        )
    ax.set_xticks(x, [str(r["object"]) for r in rows])
    ax.set_ylabel("success rate (%)" if percent else "success rate")
    ax.set_xlabel("object")
    ax.set_title(f"{title}\n(95% intervals)", fontsize=10)
    ax.set_ylim(bottom=0.0)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    save_figure(fig, path)
    return fig


def _models(objects: Any) -> dict[str, ObjectModel]:
    if isinstance(objects, ObjectLibrary):
        return {m.name: m for m in objects}
    if isinstance(objects, Mapping):
        return dict(objects)
    return {m.name: m for m in objects}


def _subsample(n: int, k: int) -> np.ndarray:
    return np.arange(n) if n <= k else np.unique(np.linspace(0, n - 1, k).round().astype(int))


def plot_part_panels(
    parts: Sequence[Part | RankedPart],
    objects: ObjectLibrary | Mapping[str, ObjectModel] | Sequence[ObjectModel],
    path: _PathArg = None,
    *,
    max_points: int = 1500,
    max_grasps: int = 150,
    approach: float = 0.02,
) -> Any:
    """Per-part panels in the spirit of the paper's Fig. 6/12/13.

    One row per part, three orthographic panels in millimetres: the source object with the
    part's points highlighted and its sphere (side view, x-z), then the part's visual model
    and its grasps (palm positions, with a segment of ``approach`` metres behind each palm
    along the approach axis, the "lollipop") from the side (x-z) and from above (x-y).

    Parameters
    ----------
    parts : sequence of Part or RankedPart
    objects : ObjectLibrary, mapping of name to ObjectModel, or sequence of ObjectModel
        Must hold each part's source.
    path : path or sequence of paths, optional
    max_points, max_grasps : int
        Points and grasps drawn per panel (evenly subsampled).
    approach : float, metres

    Returns
    -------
    matplotlib.figure.Figure
        ``3 * len(parts)`` axes, row-major.
    """
    from edgeparts import geometry

    items = list(parts)
    if not items:
        msg = "Expected at least one part to draw, got none."
        raise InputError(msg)
    models = _models(objects)
    fig = _figure(10.0, 3.2 * len(items))
    axes = fig.subplots(len(items), 3, squeeze=False)
    for row, item in enumerate(items):
        part = item.part if isinstance(item, RankedPart) else item
        if not isinstance(part, Part):
            msg = f"Expected parts[{row}] to be a Part or RankedPart, got {type(item).__name__}."
            raise InputError(msg)
        if part.source not in models:
            known = ", ".join(models) or "none"
            msg = f"Part {row} was cut from {part.source!r}, not among the objects ({known})."
            raise InputError(msg)
        source = models[part.source]
        op = 1e3 * source.visual.positions_[_subsample(source.n_points, max_points)]
        pp = 1e3 * part.visual.positions_[_subsample(part.n_points, max_points)]
        gi = _subsample(part.n_grasps, max_grasps)
        gp = part.grasps.positions_[gi]
        axis = geometry.rotate_vectors(part.grasps.quaternions_[gi], np.array([0.0, 0.0, 1.0]))
        tail = 1e3 * (gp - approach * axis)
        gp = 1e3 * gp
        c = 1e3 * part.centre
        what = f"part {row}: {part.source}, r = {1e3 * part.radius:.0f} mm"
        if isinstance(item, RankedPart):
            what += f", m = {item.generality:.3f}"
        ax = axes[row, 0]
        ax.scatter(op[:, 0], op[:, 2], s=2, color="0.75", label="object")
        ax.scatter(pp[:, 0], pp[:, 2], s=3, color="darkorange", label="part")
        ax.add_patch(_circle(c[0], c[2], 1e3 * part.radius))
        ax.set_title(what, fontsize=9)
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("z (mm)")
        for ax, (i, j), name in (
            (axes[row, 1], (0, 2), "side (x-z)"),
            (axes[row, 2], (0, 1), "top (x-y)"),
        ):
            ax.scatter(pp[:, i], pp[:, j], s=3, color="darkorange")
            segments = list(np.stack([tail[:, [i, j]], gp[:, [i, j]]], axis=1))
            from matplotlib.collections import LineCollection

            ax.add_collection(LineCollection(segments, colors="tab:blue", linewidths=0.6))
            ax.scatter(gp[:, i], gp[:, j], s=6, color="tab:blue")
            ax.set_title(f"visual model and grasps, {name}", fontsize=9)
            ax.set_xlabel("xyz"[i] + " (mm)")
            ax.set_ylabel("xyz"[j] + " (mm)")
        for ax in axes[row]:
            ax.set_aspect("equal", adjustable="datalim")
    save_figure(fig, path)
    return fig


def _circle(x: float, y: float, r: float) -> Any:
    from matplotlib.patches import Circle

    return Circle((x, y), r, fill=False, color="crimson", linewidth=0.8)
