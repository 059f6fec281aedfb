"""How well does generality predict transfer? Execute grasps from every candidate of a fold.

The paper's experiment (Sec. V-A) executes grasps transferred by the one part of highest
generality m(p, L). This diagnostic asks what the other 99 would have done: on a finished
``edgeparts experiment paper-sim`` run, for one held-out object, it reads the fold's ranked
candidates back from the run's checkpoint (nothing is re-ranked), builds a one-part
dictionary of each, transfers grasps to the held-out object from its visual model (Eq. 12,
with the configuration's settings and sampling kernel), executes ``--grasps`` of them and
scores them as the experiment does (the run's friction and threshold).

It prints one row per candidate (by rank) and a summary: the planner's rate (Table II),
the rate of the part the experiment chose, the best and median candidate rates and the
Spearman correlation of generality with the executed rate. The best candidate's rate is
the ceiling of the experiment's K = 1 transfer: no ranking of these parts can do better.

The transferred grasps of candidate ``i`` are drawn with seed ``1000 + i``, so a row does
not depend on which other candidates are run.

Example::

    .venv/bin/python benchmarks/part_oracle.py paper_sim --held-out goblet --grasps 200 \\
        --workers 2 --csv goblet_oracle.csv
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

COLUMNS = ("rank", "index", "source", "radius_mm", "n_grasps", "generality", "success", "rate")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog="example: .venv/bin/python benchmarks/part_oracle.py paper_sim "
        "--held-out goblet --grasps 200 --workers 2",
    )
    parser.add_argument("run", type=Path, help="folder of a finished experiment paper-sim")
    parser.add_argument("--held-out", required=True, choices=sorted(OBJECTS), help="the fold")
    parser.add_argument("--config", help="the run's configuration (default: its main one)")
    parser.add_argument("--grasps", type=int, default=200, help="grasps per candidate (200)")
    parser.add_argument("--workers", type=int, default=1, help="processes executing grasps (1)")
    parser.add_argument("--csv", type=Path, help="also write the rows to this CSV file")
    args = parser.parse_args(argv)
    if args.grasps < 1:
        parser.error(f"--grasps must be >= 1, got {args.grasps}")
    started = time.perf_counter()
    try:  # the fold in the configuration (its own settings) it ran with, ranking read back
        fold = fold_candidates(args.run, args.held_out, args.config)
    except EdgepartsError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    config, stored, name = fold.config, fold.stored, fold.held_out
    tc, models = fold.transfer, fold.models
    if fold.computed:
        print(f"ranked {fold.computed} candidates missing from the checkpoint")
    mesh = OBJECTS[name](segments=config.segments)
    rows: list[dict[str, Any]] = []
    for rank, rp in enumerate(fold.candidates, start=1):
        got = transfer(
            PartDictionary([rp], c=tc.settings.c),
            models[name].visual,
            n_grasps=args.grasps,
            rng=np.random.default_rng(1000 + rp.index),
            settings=tc.settings,
            sample_bandwidth=tc.sample_bandwidth,
        )
        poses = geometry.transform_from_pq(got.positions, got.quaternions)
        batch = execute_poses(mesh, poses, settings=config.sim, workers=args.workers, progress=None)
        ok = int(batch.success.sum())
        rows.append(
            {
                "rank": rank,
                "index": rp.index,
                "source": rp.part.source,
                "radius_mm": round(1000 * rp.part.radius, 1),
                "n_grasps": rp.part.n_grasps,
                "generality": round(rp.generality, 4),
                "success": ok,
                "rate": round(ok / len(batch), 4),
            }
        )
        r = rows[-1]
        print(
            f"{rank:3d} {r['source']:>10} r={r['radius_mm']:6.1f} mm  m={r['generality']:.3f}  "
            f"{ok:4d} / {len(batch)} = {100 * r['rate']:5.1f} %",
            flush=True,
        )
    if args.csv is not None:
        text = io_text.StringIO(newline="")
        writer = csv.DictWriter(text, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
        write_text_atomic(args.csv, text.getvalue())
    rates = np.array([r["rate"] for r in rows])
    gen = np.array([r["generality"] for r in rows])
    planner = stored["table2"][name]["rate"]
    best = rows[int(np.argmax(rates))]
    rho = float(spearmanr(gen, rates).statistic)
    print()
    print(
        f"held out {name}: {len(rows)} candidates, {args.grasps} grasps each, "
        f"{time.perf_counter() - started:.0f} s"
    )
    print(
        "| planner | chosen part (rank 1) | best candidate | median candidate | "
        "best / planner | Spearman(m, rate) |"
    )
    print("|---:|---:|---:|---:|---:|---:|")
    print(
        f"| {100 * planner:.1f} % | {100 * rows[0]['rate']:.1f} % "
        f"({rows[0]['source']}, {rows[0]['radius_mm']:.0f} mm) | {100 * best['rate']:.1f} % "
        f"(rank {best['rank']}, {best['source']}, {best['radius_mm']:.0f} mm) | "
        f"{100 * float(np.median(rates)):.1f} % | {best['rate'] / planner:.2f}x | {rho:+.2f} |"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
