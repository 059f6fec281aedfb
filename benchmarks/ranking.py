"""Time and memory of ranking candidate parts (Sec. IV-B) over a generated library.

Builds :func:`edgeparts.datasets.testbed.handle_library` (bodies cylinder, box, sphere; ``--points``
surface points and ``--grasps`` successful grasps each), ranks ``--parts`` candidate parts
with :func:`edgeparts.parts.rank_parts` on ``--workers`` local processes, and prints a
Markdown table of wall time, time per part and peak memory against the targets (<= 120 s,
<= 1 GB), then the top-5 parts.

Peak memory is the high-water mark of resident memory (``VmHWM`` in ``/proc/PID/status``) of
this process and of every worker process, sampled by a background thread every 0.1 s (a
worker's mark only grows, so the last sample before it exits is its peak), and checked
against ``getrusage(RUSAGE_CHILDREN)`` once the workers are gone. The memory target applies
to the sum: main process plus all workers.
"""

from __future__ import annotations

import os

import _common  # benchmarks/_common.py

_common.single_thread()  # before numpy / numba / OpenCV are imported

import argparse  # noqa: E402
import resource  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import psutil  # noqa: E402  (a dependency of dask.distributed)

from edgeparts.datasets import testbed  # noqa: E402
from edgeparts.parts import rank_parts  # noqa: E402

WALL_TARGET_S = 120.0
MEMORY_TARGET_MB = 1024.0


def _hwm_mb(pid: int) -> float | None:
    """Peak resident memory of process ``pid`` in MB, from /proc (None if it is gone)."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    for line in text.splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024.0  # kB
    return None


class PeakMemory:
    """Sample the memory high-water marks of this process and its children in a thread."""

    def __init__(self, interval: float = 0.1) -> None:
        self.interval = interval
        self.children: dict[int, float] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def _sample(self) -> None:
        for child in psutil.Process().children(recursive=True):
            peak = _hwm_mb(child.pid)
            if peak is not None:
                self.children[child.pid] = max(peak, self.children.get(child.pid, 0.0))

    def _loop(self) -> None:
        while not self._stop.wait(self.interval):
            self._sample()

    def __enter__(self) -> PeakMemory:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    @property
    def main_mb(self) -> float:
        """This process's peak (VmHWM), MB."""
        return _hwm_mb(os.getpid()) or resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

    @property
    def largest_child_mb(self) -> float:
        """The largest child peak: sampled, or by the kernel's count once they are reaped."""
        reaped = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
        return max([reaped, *self.children.values()])


def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=(
            "Example:\n"
            "  .venv/bin/python benchmarks/ranking.py --parts 100 --workers 2 "
            "--points 2000 --grasps 2000 --seed 0"
        ),
    )
    parser.add_argument("--parts", type=int, default=100, help="candidate parts (default 100)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--points", type=int, default=2000, help="points per object (2000)")
    parser.add_argument("--grasps", type=int, default=2000, help="grasps per object (2000)")
    parser.add_argument(
        "--samples", type=int, default=4000, help="Bhattacharyya samples per f(p, o) (4000)"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed (default 0, printed)")
    args = _common.parse_with_quick(
        parser, argv, parts=4, points=300, grasps=300, samples=500, workers=1
    )
    if min(args.parts, args.workers, args.points, args.grasps, args.samples) < 1:
        parser.error("--parts, --workers, --points, --grasps and --samples must be at least 1")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark and print its tables."""
    args = _parse(argv)
    print(
        f"seed {args.seed}: {args.parts} parts, 3 objects x {args.points} points x "
        f"{args.grasps} grasps, {args.samples} samples, {args.workers} workers, "
        f"{os.cpu_count()} cores"
    )
    library = testbed.handle_library(
        ("cylinder", "box", "sphere"),
        rng=np.random.default_rng(args.seed),
        n_points=args.points,
        n_grasps=args.grasps,
    )
    with PeakMemory() as memory:
        start = time.perf_counter()
        _, report = rank_parts(
            library,
            n_parts=args.parts,
            keep=min(5, args.parts),
            seed=args.seed,
            n_samples=args.samples,
            workers=args.workers,
        )
        wall = time.perf_counter() - start
    main_mb, child_mb = memory.main_mb, memory.largest_child_mb
    workers = sorted(memory.children.values(), reverse=True)[: args.workers]
    total_mb = main_mb + (sum(workers) if workers else 0.0)
    rows = [
        ("wall time (s)", f"{wall:.1f}", f"<= {WALL_TARGET_S:.0f}", wall <= WALL_TARGET_S),
        ("per part (s)", f"{wall / args.parts:.2f}", "", None),
        ("per part, one core (s)", f"{wall * args.workers / args.parts:.2f}", "", None),
        ("peak memory, main process (MB)", f"{main_mb:.0f}", "", None),
        ("peak memory, largest worker (MB)", f"{child_mb:.0f}", "", None),
        (
            f"peak memory, main + {len(workers)} workers (MB)",
            f"{total_mb:.0f}",
            f"<= {MEMORY_TARGET_MB:.0f}",
            total_mb <= MEMORY_TARGET_MB,
        ),
    ]
    print()
    print("| measure | value | target | met |")
    print("|---|---|---|---|")
    for name, value, target, met in rows:
        verdict = "" if met is None else ("yes" if met else "NO")
        print(f"| {name} | {value} | {target} | {verdict} |")
    print()
    print(report.table(top=5))
    return _common.exit_code(wall <= WALL_TARGET_S and total_mb <= MEMORY_TARGET_MB)


if __name__ == "__main__":
    raise SystemExit(main())
