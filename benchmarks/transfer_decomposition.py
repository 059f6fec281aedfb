"""Where does transfer lose its grasps? Each stage of one part's transfer, executed.

On a finished ``edgeparts experiment paper-sim`` run this measures, per fold (held-out
object o) and per part p cut from a training object s, the success of p's grasps moved onto
o at four stages, each executed and scored like the experiment's grasps:

- **GT**: the part's own grasp poses (the kernel centres of g_p, drawn by weight) moved by
  the known placement of s's round bowl on o's (:func:`edgeparts.sim.objects.bowl_placement`,
  roll 0): what the part carries when the alignment is right. It is the upper bound that no
  ranking can pass, for parts on the bowl.
- **MODES**: the same poses moved by the modes of q found by the alignment search, each mode
  drawn with probability proportional to q^c.
- **SAMPLED**: moved by alignments z drawn from q^c around its modes (the paper's Eq. 7,
  :func:`edgeparts.pose.powered_pose_samples`), still the exact kernel centres.
- **PIPE**: :func:`edgeparts.parts.transfer` with the run's configuration, the grasps the
  experiment executes.

The parts are "bowl parts" (centre on the bowl's equator at azimuth 90 degrees, away from
handles and spouts, radius ``--radii``) from each training object, and the fold's chosen
part (rank 1 of the configuration's dictionary). Each stage reports successes, n and a 95%
Wilson interval, and the share of q^c on modes that are "right": within 10 deg of upright
and within 5 mm of the bowl placement in height and radius (the bowl is symmetric about its
axis, so the roll is free).

``--fragility N`` also re-executes N stored successes of each object's training grasps as
they are and perturbed (lateral 1 / 2 / 5 mm, 5 mm along the approach, rotations of 1 / 2 /
5 deg about a random axis through the palm origin): the share that still succeeds is the
object's tolerance, the pose blur a transfer can afford.

Example::

    .venv/bin/python benchmarks/transfer_decomposition.py paper_sim --config paper \\
        --grasps 200 --fragility 300 --workers 2 --csv decomposition.csv
"""

from __future__ import annotations

import argparse
import csv
import io as io_text
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from edgeparts import geometry
from edgeparts.errors import EdgepartsError
from edgeparts.io.files import write_text_atomic
from edgeparts.models import Part, PartDictionary, RankedPart
from edgeparts.parts import cut_part, transfer
from edgeparts.pose import align, powered_pose_samples
from edgeparts.sim.experiment import experiment_meshes, load_run
from edgeparts.sim.finished_run import fold_candidates
from edgeparts.sim.objects import BOWLS, bowl_placement
from edgeparts.sim.simulate import execute_poses, load_batches
from edgeparts.sim.stats import binomial_interval

STAGES = ("GT", "MODES", "SAMPLED", "PIPE")
COLUMNS = (
    "kind",
    "held_out",
    "source",
    "part",
    "radius_mm",
    "stage",
    "successes",
    "n",
    "rate",
    "low",
    "high",
    "right_mode_share",
)
PERTURBATIONS = (
    ("none", 0.0, 0.0, 0.0),
    ("lateral 1 mm", 0.001, 0.0, 0.0),
    ("lateral 2 mm", 0.002, 0.0, 0.0),
    ("lateral 5 mm", 0.005, 0.0, 0.0),
    ("approach 5 mm", 0.0, 0.005, 0.0),
    ("rotation 1 deg", 0.0, 0.0, math.radians(1.0)),
    ("rotation 2 deg", 0.0, 0.0, math.radians(2.0)),
    ("rotation 5 deg", 0.0, 0.0, math.radians(5.0)),
)


def _kernel_poses(part: Part, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` of the part's grasp kernel centres (palm -> source object), drawn by weight."""
    g = part.grasps
    w = g.weights_ / g.total_weight_
    pick = rng.choice(len(w), size=n, p=w)
    return geometry.transform_from_pq(g.positions_[pick], g.quaternions_[pick])


def _right_modes(modes: np.ndarray, weights: np.ndarray, part: Part, gt: np.ndarray) -> float:
    """Share of ``weights`` on modes that put the part's centre where the bowl placement
    does, up to the free roll about the axis (height and radius within 5 mm), upright
    within 10 deg."""
    c = part.visual.positions_.mean(axis=0)
    want = gt[:3, :3] @ c + gt[:3, 3]
    got = modes[:, :3, :3] @ c + modes[:, :3, 3]
    # the bowls sit on the z axis: compare heights and radii
    dz = np.abs(got[:, 2] - want[2])
    dr = np.abs(np.hypot(got[:, 0], got[:, 1]) - math.hypot(want[0], want[1]))
    tilt = np.degrees(np.arccos(np.clip(modes[:, 2, 2], -1.0, 1.0)))
    right = (dz < 0.005) & (dr < 0.005) & (tilt < 10.0)
    return float(weights[right].sum() / max(weights.sum(), 1e-300))


def _stage_poses(
    part: Part,
    rp: RankedPart,
    target_visual: Any,
    gt: np.ndarray,
    tc: Any,
    n: int,
    rng: np.random.Generator,
) -> tuple[dict[str, np.ndarray], float]:
    """The poses each stage executes, and the right-mode share of q^c."""
    settings = tc.settings
    out = {"GT": gt @ _kernel_poses(part, n, rng)}
    result = align(part.visual, target_visual, rng=rng, options=settings.alignment)
    finite = np.isfinite(result.log_q)
    log_w = np.where(finite, settings.c * result.log_q, -np.inf)
    w = np.exp(log_w - log_w[finite].max()) if finite.any() else np.zeros(len(log_w))
    share = _right_modes(result.poses, w, part, gt)
    if w.sum() > 0:
        pick = rng.choice(len(w), size=n, p=w / w.sum())
        out["MODES"] = result.poses[pick] @ _kernel_poses(part, n, rng)
        poses, lw = powered_pose_samples(
            result.scorer, result.poses, c=settings.c, n_samples=settings.n_poses, rng=rng
        )
        ok = np.isfinite(lw)
        ws = np.exp(lw[ok] - lw[ok].max())
        pick = rng.choice(int(ok.sum()), size=n, p=ws / ws.sum())
        out["SAMPLED"] = poses[ok][pick] @ _kernel_poses(part, n, rng)
    got = transfer(
        PartDictionary([rp], c=settings.c, params={"transfer": settings.as_dict()}),
        target_visual,
        n_grasps=n,
        rng=rng,
        settings=settings,
        sample_bandwidth=tc.sample_bandwidth,
    )
    out["PIPE"] = geometry.transform_from_pq(got.positions, got.quaternions)
    return out, share


def _perturbed(poses: np.ndarray, lateral: float, along: float, angle: float, rng) -> np.ndarray:
    """``poses`` (palm -> object) moved in the palm frame: ``lateral`` metres in a random
    direction normal to the approach, ``along`` metres along it, turned by ``angle`` about
    a random axis through the palm origin."""
    n = len(poses)
    delta = np.tile(np.eye(4), (n, 1, 1))
    phi = rng.uniform(0.0, 2.0 * math.pi, n)
    delta[:, 0, 3] = lateral * np.cos(phi)
    delta[:, 1, 3] = lateral * np.sin(phi)
    delta[:, 2, 3] = along
    if angle:
        axis = rng.normal(size=(n, 3))
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        delta[:, :3, :3] = geometry.matrix_from_rotvec(angle * axis)
    return poses @ delta


def _row(kind: str, held_out: str, source: str, part: str, radius: float, stage: str,
         ok: int, n: int, share: float) -> dict[str, Any]:  # fmt: skip
    low, high = binomial_interval(ok, n) if n else (math.nan, math.nan)
    return {
        "kind": kind,
        "held_out": held_out,
        "source": source,
        "part": part,
        "radius_mm": round(1000 * radius, 1),
        "stage": stage,
        "successes": ok,
        "n": n,
        "rate": round(ok / n, 4) if n else math.nan,
        "low": round(low, 4),
        "high": round(high, 4),
        "right_mode_share": round(share, 3) if not math.isnan(share) else math.nan,
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog="example: .venv/bin/python benchmarks/transfer_decomposition.py paper_sim "
        "--config paper --grasps 200 --fragility 300 --workers 2",
    )
    parser.add_argument("run", type=Path, help="folder of a finished experiment paper-sim")
    parser.add_argument("--config", help="the run's configuration to decompose (its main one)")
    parser.add_argument("--held-out", nargs="+", help="folds (default: every object)")
    parser.add_argument("--grasps", type=int, default=200, help="grasps per stage (200)")
    parser.add_argument(
        "--radii", type=float, nargs="+", default=[20, 40, 60, 100], help="bowl parts, mm"
    )
    parser.add_argument("--fragility", type=int, default=0, metavar="N", help="also fragility")
    parser.add_argument("--seed", type=int, default=0, help="random seed (0)")
    parser.add_argument("--workers", type=int, default=1, help="processes executing grasps (1)")
    parser.add_argument("--csv", type=Path, help="also write the rows to this CSV file")
    args = parser.parse_args(argv)
    if args.grasps < 1 or args.fragility < 0:
        parser.error("--grasps must be >= 1 and --fragility >= 0")
    try:  # each fold in the configuration (its own settings) it ran with
        config, _ = load_run(args.run)
        folds = args.held_out or list(config.objects)
        bad = [f for f in folds if f not in BOWLS]
        if bad:
            parser.error(f"--held-out {bad}: not objects with a known bowl")
        runs = {held: fold_candidates(args.run, held, args.config, rank=False) for held in folds}
    except EdgepartsError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    meshes = experiment_meshes(config)
    models = runs[folds[0]].models
    layout = runs[folds[0]].layout
    root = np.random.SeedSequence(args.seed)
    rows: list[dict[str, Any]] = []
    started = time.perf_counter()
    if args.fragility:
        for i, name in enumerate(config.objects):
            rng = np.random.default_rng(root.spawn(1000 + i)[-1])
            batch = load_batches(layout.grasps_checkpoint(name), config.sim.threshold)
            good = batch.reached[batch.success]
            base = good[rng.choice(len(good), size=min(args.fragility, len(good)), replace=False)]
            tasks = [_perturbed(base, lat, al, ang, rng) for _, lat, al, ang in PERTURBATIONS]
            done = execute_poses(
                meshes[name],
                np.concatenate(tasks),
                settings=config.sim,
                workers=args.workers,
                progress=f"fragility of {name}",
            )
            for j, (label, *_) in enumerate(PERTURBATIONS):
                ok = int(done.success[j * len(base) : (j + 1) * len(base)].sum())
                rows.append(_row("fragility", name, name, label, 0.0, "-", ok, len(base), math.nan))
                print(f"{name:>10} {label:>15}: {ok:4d} / {len(base)} kept", flush=True)
    for f, held in enumerate(folds):
        tc = runs[held].transfer  # a per-fold configuration (the default) has its own settings
        target = models[held]
        jobs: list[tuple[str, str, float, dict[str, np.ndarray], float]] = []
        chosen = runs[held].dictionary().parts[0]
        parts: list[tuple[str, RankedPart]] = [("chosen", chosen)]
        for source in config.objects:
            if source == held:
                continue
            b = BOWLS[source]
            for r in args.radii:
                cut = cut_part(models[source], (0.0, b.radius, b.centre_z), r / 1000.0)
                if isinstance(cut, Part):
                    parts.append((f"bowl {r:g}", RankedPart(cut, 0.0, 0.0, {}, 0)))
        for j, (label, rp) in enumerate(parts):
            rng = np.random.default_rng(root.spawn(10 * f + 1)[-1].spawn(j + 1)[-1])
            gt = bowl_placement(rp.part.source, held)
            poses, share = _stage_poses(rp.part, rp, target.visual, gt, tc, args.grasps, rng)
            jobs.append((label, rp.part.source, rp.part.radius, poses, share))
        flat = [p for *_, poses, _ in jobs for p in poses.values()]
        done = execute_poses(
            meshes[held],
            np.concatenate(flat),
            settings=config.sim,
            workers=args.workers,
            progress=f"stages on {held}",
        )
        at = 0
        for label, source, radius, poses, share in jobs:
            for stage in STAGES:
                if stage not in poses:
                    rows.append(_row("stage", held, source, label, radius, stage, 0, 0, share))
                    continue
                n = len(poses[stage])
                ok = int(done.success[at : at + n].sum())
                at += n
                rows.append(_row("stage", held, source, label, radius, stage, ok, n, share))
            cells = " ".join(
                f"{r['stage']} {100 * r['rate']:5.1f}%" for r in rows[-len(STAGES) :] if r["n"]
            )
            print(
                f"{held:>10} <- {source:>10} {label:>9} r={1000 * radius:5.0f} mm: {cells}"
                f"  (right modes {share:.2f})",
                flush=True,
            )
    if args.csv is not None:
        text = io_text.StringIO(newline="")
        writer = csv.DictWriter(text, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
        write_text_atomic(args.csv, text.getvalue())
    print(f"\n{len(rows)} rows in {time.perf_counter() - started:.0f} s")
    _print_tables(rows)
    return 0


def _print_tables(rows: list[dict[str, Any]]) -> None:
    """Markdown: the fragility table and, per fold, one line per part with every stage."""
    frag = [r for r in rows if r["kind"] == "fragility"]
    if frag:
        names = list(dict.fromkeys(r["held_out"] for r in frag))
        labels = list(dict.fromkeys(r["part"] for r in frag))
        print("\n| perturbation | " + " | ".join(names) + " |")
        print("|---|" + "---|" * len(names))
        for label in labels:
            cells = []
            for name in names:
                (r,) = [x for x in frag if x["held_out"] == name and x["part"] == label]
                cells.append(f"{100 * r['rate']:.0f}% ({r['successes']}/{r['n']})")
            print(f"| {label} | " + " | ".join(cells) + " |")
    stage = [r for r in rows if r["kind"] == "stage"]
    if stage:
        print("\n| held out | source | part | " + " | ".join(STAGES) + " | right modes |")
        print("|---|---|---|" + "---|" * (len(STAGES) + 1))
        keys = list(dict.fromkeys((r["held_out"], r["source"], r["part"]) for r in stage))
        for key in keys:
            mine = {r["stage"]: r for r in stage if (r["held_out"], r["source"], r["part"]) == key}
            cells = []
            for s in STAGES:
                r = mine[s]
                cells.append(
                    "-"
                    if not r["n"]
                    else f"{100 * r['rate']:.0f}% [{100 * r['low']:.0f}-{100 * r['high']:.0f}]"
                )
            share = mine[STAGES[0]]["right_mode_share"]
            print(f"| {key[0]} | {key[1]} | {key[2]} | " + " | ".join(cells) + f" | {share} |")


if __name__ == "__main__":
    raise SystemExit(main())
