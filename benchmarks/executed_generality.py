"""Would a ranking that executes grasps pick better parts? Generality measured by execution.

Eq. 11 ranks a part by m(p, L), the mean over the training objects it was not cut from of
f(p, o), an overlap of densities. ``benchmarks/part_oracle.py`` found that m barely predicts
what a part's grasps do on the held-out object. This diagnostic separates two reasons:

1. **The estimator**: does f(p, o) predict the executed success of p's grasps transferred to
   the *same* training object o? For every candidate of a fold and every training object o
   other than its source, it transfers ``--grasps`` grasps to o from o's visual model (the
   configuration's own transfer, as the experiment runs it), executes them on o and reports
   Spearman(f(p, o), rate on o) per target.
2. **The generalisation**: does the executed generality e(p, L) (the geometric mean over
   those objects of rate / planner rate, the quantity the selection scores) predict the rate
   on the held-out object? With ``--oracle CSV`` (the CSV of ``part_oracle.py`` for the same
   run, fold and configuration) it reports Spearman(m, held-out rate) beside
   Spearman(e, held-out rate) and the held-out rate of the part each would choose.

The held-out object is never loaded here; its rates come only from the oracle CSV, read
after every training-object execution is done. The grasps of candidate ``i`` on target
``j`` (index in the run's object list) are drawn with seed ``(2000, i, j)``.

Example::

    .venv/bin/python benchmarks/executed_generality.py s0 --held-out goblet --config default \\
        --grasps 100 --workers 2 --csv goblet_exec.csv --oracle s0_oracle_default_goblet.csv
"""

from __future__ import annotations

import argparse
import csv
import io as io_text
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import spearmanr

from edgeparts import geometry
from edgeparts.errors import EdgepartsError
from edgeparts.io.files import write_text_atomic
from edgeparts.models import PartDictionary
from edgeparts.parts import transfer
from edgeparts.sim.finished_run import fold_candidates
from edgeparts.sim.objects import OBJECTS
from edgeparts.sim.simulate import execute_poses

COLUMNS = (
    "rank",
    "index",
    "source",
    "radius_mm",
    "generality",
    "target",
    "f",
    "success",
    "n",
    "rate",
    "ratio",
)


def executed_generality(rows: list[dict[str, Any]]) -> dict[int, float]:
    """Geometric mean of rate / planner over each candidate's targets, by candidate index.

    A rate of 0 counts as half a success, so that one empty cell does not make e zero.
    """
    by_part: dict[int, list[float]] = {}
    for r in rows:
        rate = max(r["success"], 0.5) / r["n"]
        by_part.setdefault(r["index"], []).append(np.log(rate / r["planner"]))
    return {i: float(np.exp(np.mean(v))) for i, v in by_part.items()}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog="example: .venv/bin/python benchmarks/executed_generality.py s0 "
        "--held-out goblet --grasps 100 --workers 2 --oracle goblet_oracle.csv",
    )
    parser.add_argument("run", type=Path, help="folder of a finished experiment paper-sim")
    parser.add_argument("--held-out", required=True, choices=sorted(OBJECTS), help="the fold")
    parser.add_argument("--config", help="the run's configuration (default: its main one)")
    parser.add_argument(
        "--grasps", type=int, default=100, help="grasps per candidate and target (100)"
    )
    parser.add_argument("--workers", type=int, default=1, help="processes executing grasps (1)")
    parser.add_argument("--csv", type=Path, help="also write the rows to this CSV file")
    parser.add_argument(
        "--oracle", type=Path, help="part_oracle.py's CSV of this fold: held-out rates"
    )
    args = parser.parse_args(argv)
    if args.grasps < 1:
        parser.error(f"--grasps must be >= 1, got {args.grasps}")
    if args.oracle is not None and not args.oracle.is_file():
        parser.error(f"--oracle {args.oracle} is not a file")
    started = time.perf_counter()
    try:  # the fold in the configuration (its own settings) it ran with, ranking read back
        fold = fold_candidates(args.run, args.held_out, args.config)
    except EdgepartsError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    config, stored, name = fold.config, fold.stored, fold.held_out
    tc, models, training = fold.transfer, fold.models, list(fold.training)
    if fold.computed:
        print(f"ranked {fold.computed} candidates missing from the checkpoint")
    meshes = {o: OBJECTS[o](segments=config.segments) for o in training}
    planner = {o: stored["table2"][o]["rate"] for o in training}
    rows: list[dict[str, Any]] = []
    for rank, rp in enumerate(fold.candidates, start=1):
        cells = []
        for target in training:
            if target == rp.part.source:
                continue
            got = transfer(
                PartDictionary([rp], c=tc.settings.c),
                models[target].visual,
                n_grasps=args.grasps,
                rng=np.random.default_rng([2000, rp.index, config.objects.index(target)]),
                settings=tc.settings,
                sample_bandwidth=tc.sample_bandwidth,
            )
            poses = geometry.transform_from_pq(got.positions, got.quaternions)
            batch = execute_poses(
                meshes[target], poses, settings=config.sim, workers=args.workers, progress=None
            )
            ok = int(batch.success.sum())
            rows.append(
                {
                    "rank": rank,
                    "index": rp.index,
                    "source": rp.part.source,
                    "radius_mm": round(1000 * rp.part.radius, 1),
                    "generality": round(rp.generality, 4),
                    "target": target,
                    "f": round(float(rp.per_object[target][0]), 4),
                    "success": ok,
                    "n": len(batch),
                    "rate": round(ok / len(batch), 4),
                    "ratio": round(ok / len(batch) / planner[target], 3),
                    "planner": planner[target],
                }
            )
            cells.append(f"{target} {100 * rows[-1]['rate']:5.1f}%")
        print(
            f"{rank:3d} {rp.part.source:>10} r={1000 * rp.part.radius:6.1f} mm "
            f"m={rp.generality:.3f}  " + "  ".join(cells),
            flush=True,
        )
    if args.csv is not None:
        text = io_text.StringIO(newline="")
        writer = csv.DictWriter(text, fieldnames=COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
        write_text_atomic(args.csv, text.getvalue())
    print()
    print(
        f"held out {name} ({tc.name}): {len(fold.candidates)} candidates, {args.grasps} grasps "
        f"per candidate and target, {time.perf_counter() - started:.0f} s"
    )
    print("| training target | planner | parts | Spearman(f, rate) | median rate | best rate |")
    print("|---|---:|---:|---:|---:|---:|")
    for target in training:
        sub = [r for r in rows if r["target"] == target]
        if not sub:  # every candidate was cut from this object: nothing was moved onto it
            print(f"| {target} | {100 * planner[target]:.1f}% | 0 | - | - | - |")
            continue
        f = np.array([r["f"] for r in sub])
        rate = np.array([r["rate"] for r in sub])
        print(
            f"| {target} | {100 * planner[target]:.1f}% | {len(sub)} | "
            f"{spearmanr(f, rate).statistic:+.2f} | {100 * np.median(rate):.1f}% | "
            f"{100 * rate.max():.1f}% |"
        )
    e = executed_generality(rows)
    if args.oracle is not None:
        with args.oracle.open(newline="") as fh:
            held = {int(r["index"]): float(r["rate"]) for r in csv.DictReader(fh)}
        common = [rp for rp in fold.candidates if rp.index in held]
        m = np.array([rp.generality for rp in common])
        ev = np.array([e[rp.index] for rp in common])
        hr = np.array([held[rp.index] for rp in common])
        by_m = common[int(np.argmax(m))]
        by_e = common[int(np.argmax(ev))]
        top10_e = np.argsort(-ev)[:10]
        print()
        print(
            "| held out | parts | Spearman(m, held-out rate) | Spearman(e, held-out rate) | "
            "chosen by m | chosen by e | top 10 by m | top 10 by e | best |"
        )
        print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
        print(
            f"| {name} | {len(common)} | {spearmanr(m, hr).statistic:+.2f} | "
            f"{spearmanr(ev, hr).statistic:+.2f} | {100 * held[by_m.index]:.1f}% | "
            f"{100 * held[by_e.index]:.1f}% ({by_e.part.source}, "
            f"{1000 * by_e.part.radius:.0f} mm) | {100 * hr[np.argsort(-m)[:10]].mean():.1f}% | "
            f"{100 * hr[top10_e].mean():.1f}% | {100 * hr.max():.1f}% |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
