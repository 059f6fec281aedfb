"""Tables, figures and the report of :mod:`edgeparts.pipelines.real_robot` (Fig. 11-13)."""

from __future__ import annotations

import csv
import io as _io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from edgeparts.models import ObjectLibrary, ObjectModel, PartDictionary, RankedPart
from edgeparts.parts import RankingReport
from edgeparts.pipelines.real_robot.scoring import (
    CSV_COLUMNS,
    PAPER,
    OptimumTest,
    ScoredParts,
)

__all__ = ["plot_fig11"]


def plot_fig11(
    diameters: Any,
    generality: Any,
    path: Any = None,
    *,
    stderr: Any = None,
    optimum: OptimumTest | None = None,
    title: str = "Generality vs part size",
) -> Any:
    """Fig. 11: one cross per part (diameter, generality), the best starred, binned medians.

    :func:`edgeparts.viz.plot_generality_vs_size` with, when ``optimum`` is given, the
    median generality of each size bin drawn as a line at the bins' median diameters.

    Parameters
    ----------
    diameters : array_like of shape (n,), metres
    generality : array_like of shape (n,)
    path : path or sequence of paths, optional
        ``.png`` / ``.svg`` files to write.
    stderr : array_like of shape (n,), optional
    optimum : OptimumTest, optional
    title : str

    Returns
    -------
    matplotlib.figure.Figure
    """
    from edgeparts import viz

    fig = viz.plot_generality_vs_size(diameters, generality, None, stderr=stderr, title=title)
    if optimum is not None:
        d = 1e3 * np.asarray(diameters, dtype=np.float64).reshape(-1)
        chunks = np.array_split(np.argsort(d, kind="stable"), len(optimum.medians))
        x = [float(np.median(d[chunk])) for chunk in chunks]
        ax = fig.axes[0]
        verdict = "interior optimum" if optimum.appears else "no clear interior optimum"
        ax.plot(
            x,
            optimum.medians,
            color="0.2",
            linewidth=1.2,
            marker="s",
            markersize=4,
            label=f"binned medians ({verdict})",
            zorder=4,
        )
        ax.legend(fontsize=8)
    viz.save_figure(fig, path)
    return fig


def _pick_fig13(parts: ScoredParts) -> list[tuple[str, RankedPart]]:
    """The best part, the most general part at most half its size, the worst large part."""
    d, g = parts.diameters, parts.generality
    best = parts.best_first()[0]
    chosen = [("best", best)]
    small = [rp for rp in parts.best_first() if d[rp.index] <= 0.5 * d[best.index]]
    if not small:
        small = [rp for rp in parts.best_first() if d[rp.index] < d[best.index]]
    if small:
        chosen.append(("good small", small[0]))
    taken = {rp.index for _, rp in chosen}
    large = [
        i for i in np.argsort(g, kind="stable") if d[i] >= np.quantile(d, 0.75) and i not in taken
    ]
    if large:
        chosen.append(("large poor", parts.ranked[int(large[0])]))
    return chosen


# -- the report ---------------------------------------------------------------------------


def _csv_text(rows: list[dict[str, Any]]) -> str:
    buffer = _io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=CSV_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


def _top_table(parts: ScoredParts, top: int) -> list[str]:
    lines = [
        "| rank | part | centre (mm) | radius (mm) | diameter (mm) | points | grasps | "
        f"f(p, {parts.target}) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for k, rp in enumerate(parts.best_first()[:top], start=1):
        c = ", ".join(f"{1e3 * v:.1f}" for v in rp.part.centre)
        lines.append(
            f"| {k} | {rp.index} | ({c}) | {1e3 * rp.part.radius:.1f} | "
            f"{1e3 * parts.diameters[rp.index]:.1f} | {rp.part.n_points} | {rp.part.n_grasps} | "
            f"{rp.generality:.3f} +/- {rp.stderr:.3f} |"
        )
    return lines


def _optimum_lines(parts: ScoredParts, test: OptimumTest | None) -> list[str]:
    if test is None:
        return [f"Fewer than 3 {parts.source} parts: no test for an interior optimum."]
    lines = [
        "| bin | diameters (mm) | parts | median generality |",
        "|---|---|---|---|",
    ]
    for b in range(len(test.medians)):
        mark = " (peak)" if b == test.peak else ""
        lines.append(
            f"| {b + 1} | {1e3 * test.edges[b]:.1f} - {1e3 * test.edges[b + 1]:.1f} | "
            f"{test.counts[b]} | {test.medians[b]:.3f}{mark} |"
        )
    verdict = "**yes**" if test.appears else "**no**"
    support = "n/a" if math.isnan(test.support) else f"{test.support:.2f}"
    where = "inside the size range" if test.interior else "at an end of the size range"
    lines += [
        "",
        f"Interior optimum for the {parts.source} parts: {verdict}. The highest median is "
        f"in bin {test.peak + 1} of {len(test.medians)} ({where}), {test.margin:+.3f} above "
        f"the larger end bin (needed: {test.min_margin:.3f}); {support} of {test.n_boot} "
        f"bootstrap resamples put it inside (needed: {test.min_support:.2f}).",
    ]
    return lines


def _whole_lines(parts: ScoredParts, model: ObjectModel) -> list[str]:
    """The spread of f over the candidates that are the whole object: f's own noise."""
    g = [
        rp.generality
        for rp in parts.ranked
        if rp.part.n_points == model.n_points and rp.part.n_grasps == model.n_grasps
    ]
    if len(g) < 2:
        return []
    return [
        "",
        f"{len(g)} of the {parts.source} candidates hold the whole object (every point and "
        f"grasp): one and the same part, scored with different seeds. Their generality "
        f"ranges {min(g):.3f} - {max(g):.3f} (median {float(np.median(g)):.3f}): the noise of "
        "f(p, o) itself (alignment search and Monte Carlo), against which differences "
        "between parts must be read.",
    ]


def _verdict(parts: ScoredParts, test: OptimumTest | None) -> str:
    if test is None:
        return f"{parts.source} parts: too few for the test"
    shows = "show" if test.appears else "do not show"
    return f"{parts.source} parts {shows} an interior optimum (support {test.support:.2f})"


def _report(
    result: dict[str, Any],
    models: Sequence[ObjectModel],
    scored: Sequence[ScoredParts],
    tests: Sequence[OptimumTest | None],
    fig13: Sequence[tuple[str, RankedPart]],
    top: int,
) -> str:
    p = result["parameters"]
    lines = [
        "# Sec. V-B: part generality across two objects learned by a robot",
        "",
        f"{p['n_parts']} parts cut from each object (Sec. IV-A), each scored on the other "
        f"object: m(p, {{pan, knife}}) = f(p, other) (Eq. 8-11), with c = {p['c']}, "
        f"{p['n_samples']} Monte Carlo samples per coefficient, at least {p['min_points']} "
        f"visual points per part, seed {p['seed']}; grasp kernels "
        + (
            "as in the models"
            if p["grasp_bandwidth"] is None
            else f"refitted to {1e3 * p['grasp_bandwidth'][0]:.1f} mm / "
            f"{math.degrees(p['grasp_bandwidth'][1]):.1f} deg"
        )
        + f". Scoring took {result['wall_time_s']:.1f} s with {p['workers']} worker(s).",
        "",
        _settings_line(p),
        "",
        "| object | from | visual points | grasps | diameter (mm) | grasp kernel (mm, deg) |",
        "|---|---|---|---|---|---|",
    ]
    for name, info in result["objects"].items():
        h, sigma = info["own_grasp_bandwidth"]
        source = f"{info['input']['kind']}: `{info['input']['path']}`"
        made = info["input"].get("recording")
        if made:
            source += (
                f" (simulated by edgeparts.sim.recorder: {made['trials']} trials, "
                f"{made['successes']} successful, seed {made['seed']})"
            )
        lines.append(
            f"| {name} | {source} | {info['points']} | {info['grasps']} | "
            f"{info['diameter_mm']:.1f} | {1e3 * h:.1f}, {math.degrees(sigma):.1f} |"
        )
    lines += [
        "",
        "Part size is the diameter of the bounding sphere of the part's visual points "
        "(Fig. 11's abscissa); the cutting sphere's radius r is listed beside it.",
        "",
    ]
    figs = ("fig11a", "fig11b")
    for model, parts, test, fig in zip(models, scored, tests, figs, strict=True):
        best = parts.best_first()[0]
        lines += [
            f"## {parts.source} parts, scored on the {parts.target} ({fig}.png)",
            "",
            f"Best part: candidate {best.index}, diameter "
            f"{1e3 * parts.diameters[best.index]:.1f} mm (r = {1e3 * best.part.radius:.1f} mm, "
            f"{best.part.n_points} points, {best.part.n_grasps} grasps), generality "
            f"{best.generality:.3f} +/- {best.stderr:.3f}.",
            "",
            *_top_table(parts, top),
            "",
            *_optimum_lines(parts, test),
            *_whole_lines(parts, model),
            "",
        ]
    lines += [
        "## Beside the paper",
        "",
        f"- Paper, knife: the best knife part is {PAPER['knife_best']}. Here: "
        + _best_phrase(scored[1])
        + ".",
        "- Paper, pan (Fig. 13): parts of 71.2 mm (0.519) and 16 mm (0.508) score high, a "
        "186 mm part low (0.177). Here: "
        + "; ".join(
            f"{label} {1e3 * scored[0].diameters[rp.index]:.1f} mm ({rp.generality:.3f})"
            for label, rp in fig13
        )
        + " (fig13.png).",
        f"- Paper: {PAPER['finding']}. Here: "
        + "; ".join(_verdict(parts, t) for parts, t in zip(scored, tests, strict=True))
        + ".",
        "",
        "The paper calls 71.2 mm the *radius* of the part's bounding sphere in the text but "
        "plots the *diameter* in Fig. 11; we plot the diameter. Its models came from a real "
        "robot (edge models from a stereo rig and grasps from real exploration); ours are the "
        "inputs listed above.",
        "",
    ]
    return "\n".join(lines)


def _settings_line(p: dict[str, Any]) -> str:
    """One sentence on the transfer settings (:class:`edgeparts.parts.TransferSettings`)."""
    t = p["transfer_settings"]
    name = p.get("settings_name") or "the paper's (TransferSettings defaults)"
    poses = (
        "h_o from the modes of q"
        if t["poses"] == "modes"
        else f"h_o from {t['n_poses']} alignments sampled from q^c"
    )
    kernel = (
        "f compares h_o and g_o with the grasp kernels"
        if t["bandwidth"] is None
        else f"f compares them with a {1e3 * t['bandwidth'][0]:.1f} mm / "
        f"{math.degrees(t['bandwidth'][1]):.1f} deg kernel"
    )
    a = t["alignment"]
    tilt = (
        "no upright prior"
        if a["max_tilt"] is None
        else f"an upright prior of {math.degrees(a['max_tilt']):.0f} deg"
    )
    return (
        f"Transfer settings: {name}; {poses}; {kernel}; alignment search with "
        f"{a['n_modes']} modes, {a['n_refine']} refined hypotheses, {tilt}."
    )


def _best_phrase(parts: ScoredParts) -> str:
    best = parts.best_first()[0]
    return (
        f"candidate {best.index}, {1e3 * parts.diameters[best.index]:.1f} mm across "
        f"({best.part.n_points} visual points, {best.part.n_grasps} grasps), generality "
        f"{best.generality:.3f}"
    )


def _record(path: Path, pan: ObjectModel, knife: ObjectModel, scored, key: dict) -> None:
    """A rerun recording: both objects, the five best parts of each, every part's score."""
    from edgeparts import viz

    n = len(scored[0].ranked)
    ranked = []
    for oi, parts in enumerate(scored):
        for rp in parts.ranked:
            ranked.append(
                RankedPart(rp.part, rp.generality, rp.stderr, rp.per_object, oi * n + rp.index)
            )
    ranked.sort(key=lambda rp: (-rp.generality, rp.index))
    top = [rp for parts_ in scored for rp in parts_.best_first()[:5]]
    top = [next(r for r in ranked if r.part is rp.part) for rp in top]
    top.sort(key=lambda rp: (-rp.generality, rp.index))
    dictionary = PartDictionary(parts=top, c=float(key["c"]), params={})
    blueprint = viz.default_blueprint(logs=None)
    with viz.open_rrd(path, key=key, name="real-robot", blueprint=blueprint) as stream:
        viz.log_ranking(
            stream, ObjectLibrary([pan, knife]), dictionary, RankingReport(ranked=ranked)
        )
