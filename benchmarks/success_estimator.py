"""Which score, computed without executing, predicts the executed success of a transfer?

``benchmarks/executed_generality.py`` executes, for every candidate of a fold, grasps
transferred to each training object it was not cut from, and records f(p, o) beside the
executed rate. This diagnostic takes those executed rows and computes, on the *same*
transferred grasps (the same seeds, so the same poses), scores that need no execution:

- ``f``: the paper's f(p, o) (Eq. 8-10, as ranked), copied from the rows;
- ``phat@H``: the success rate the object's own logged attempts predict for those grasps, a
  Nadaraya-Watson estimate P(success | x) = S(x) / (S(x) + F(x)) averaged over the
  transferred grasps, with S and F the kernel sums over the object's successful and
  failed attempts at bandwidth H (mm / rad); a grasp with no attempt near it counts 0;
- ``logq``: the best alignment's log q of the part on the object (its visual fit alone).

and prints each score's Spearman correlation with the executed rate, per training target.
Everything here is computed on training objects only: the held-out object is not loaded.

Example::

    .venv/bin/python benchmarks/success_estimator.py s0 --held-out goblet --config default \\
        --rows s0_exec_default_goblet.csv --csv s0_phat_goblet.csv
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

from edgeparts.density import PoseDensity
from edgeparts.errors import EdgepartsError
from edgeparts.io.files import write_text_atomic
from edgeparts.models import ObjectModel, PartDictionary
from edgeparts.parts import transfer
from edgeparts.pose import align
from edgeparts.sim.finished_run import fold_candidates
from edgeparts.sim.objects import OBJECTS

BANDWIDTHS = ((0.002, 0.05), (0.005, 0.15), (0.005, 0.3), (0.01, 0.5))


def _label(h: tuple[float, float]) -> str:
    return f"phat@{1000 * h[0]:g}mm/{h[1]:g}"


class SuccessEstimate:
    """P(success | grasp pose) from an object's logged attempts (Nadaraya-Watson).

    Parameters
    ----------
    model : ObjectModel
        With ``grasps`` (successes) and ``failed_grasps`` (failures), object frame.
    bandwidth : (metres, radians)
    """

    def __init__(self, model: ObjectModel, bandwidth: tuple[float, float]) -> None:
        if model.grasps is None or model.failed_grasps is None:
            msg = f"Expected {model.name} to keep its successful and failed attempts."
            raise EdgepartsError(msg)
        params = model.grasps.get_params()
        self.densities = []
        for d in (model.grasps, model.failed_grasps):
            k = PoseDensity(*bandwidth, kernel=params["kernel"], cutoff=params["cutoff"])
            self.densities.append(k.fit(d.positions_, d.quaternions_))

    def __call__(self, positions: np.ndarray, quaternions: np.ndarray) -> np.ndarray:
        """(n,) estimated success probability of each pose; 0 where no attempt is near."""
        s, f = (d.evaluate_unnormalized(positions, quaternions) for d in self.densities)
        total = s + f
        out = np.zeros(len(total))
        near = total > 1e-12 * max(float(total.max()), 1e-300)
        out[near] = s[near] / total[near]
        return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog="example: .venv/bin/python benchmarks/success_estimator.py s0 --held-out goblet "
        "--rows s0_exec_default_goblet.csv",
    )
    parser.add_argument("run", type=Path, help="folder of a finished experiment paper-sim")
    parser.add_argument("--held-out", required=True, choices=sorted(OBJECTS), help="the fold")
    parser.add_argument("--config", help="the run's configuration (default: its main one)")
    parser.add_argument("--rows", type=Path, required=True, help="executed_generality.py's CSV")
    parser.add_argument("--grasps", type=int, default=100, help="as executed (100)")
    parser.add_argument("--csv", type=Path, help="also write the scores to this CSV file")
    args = parser.parse_args(argv)
    try:  # the fold in the configuration (its own settings) it ran with, ranking read back
        fold = fold_candidates(args.run, args.held_out, args.config)
    except EdgepartsError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    config, name = fold.config, fold.held_out
    tc, models, training = fold.transfer, fold.models, list(fold.training)
    by_index = {rp.index: rp for rp in fold.candidates}
    with args.rows.open(newline="") as fh:
        executed = list(csv.DictReader(fh))
    estimators = {o: [SuccessEstimate(models[o], h) for h in BANDWIDTHS] for o in training}
    started = time.perf_counter()
    out: list[dict[str, Any]] = []
    for row in executed:
        rp, target = by_index[int(row["index"])], row["target"]
        got = transfer(
            PartDictionary([rp], c=tc.settings.c),
            models[target].visual,
            n_grasps=args.grasps,
            rng=np.random.default_rng([2000, rp.index, config.objects.index(target)]),
            settings=tc.settings,
            sample_bandwidth=tc.sample_bandwidth,
        )
        fit = align(
            rp.part.visual,
            models[target].visual,
            rng=np.random.default_rng([3000, rp.index, config.objects.index(target)]),
            options=tc.settings.alignment,
        )
        scores = {
            "index": rp.index,
            "target": target,
            "rate": float(row["rate"]),
            "f": float(row["f"]),
            "logq": float(np.max(fit.log_q)),
        }
        for h, est in zip(BANDWIDTHS, estimators[target], strict=True):
            scores[_label(h)] = round(float(est(got.positions, got.quaternions).mean()), 4)
        out.append(scores)
        if len(out) % 20 == 0:
            print(f"{len(out)} / {len(executed)} ({time.perf_counter() - started:.0f} s)")
    if args.csv is not None:
        text = io_text.StringIO(newline="")
        writer = csv.DictWriter(text, fieldnames=list(out[0]))
        writer.writeheader()
        writer.writerows(out)
        write_text_atomic(args.csv, text.getvalue())
    keys = ["f", "logq", *(_label(h) for h in BANDWIDTHS)]
    print(f"\nheld out {name} ({tc.name}): Spearman of each score with the executed rate")
    print("| training target | parts | " + " | ".join(keys) + " |")
    print("|---|---:|" + "---:|" * len(keys))
    for target in training:
        sub = [r for r in out if r["target"] == target]
        rate = [r["rate"] for r in sub]
        rhos = [spearmanr([r[k] for r in sub], rate).statistic for k in keys]
        print(f"| {target} | {len(sub)} | " + " | ".join(f"{x:+.2f}" for x in rhos) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
