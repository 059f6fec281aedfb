"""Reproduce the Nuklei KDE evaluation table on this machine, single thread.

For each row of the anchor table ``nuklei_kde`` of ``benchmarks/anchors.toml`` (Nuklei's
measured times, with their provenance), this times

- *straightforward*: ``cKDTree(queries).sparse_distance_matrix(cKDTree(kernels), 2h)`` plus
  a vectorised numpy Nuklei kernel and ``np.bincount`` (tree builds included); it is also
  the correctness reference;
- *ours*: ``edgeparts.density.OrientedPointDensity`` / ``PoseDensity`` with
  ``kernel="nuklei"``, fit + ``evaluate_unnormalized`` together and evaluation alone, after
  one warm-up call so that JIT compilation is excluded,

checks that the two agree (max |ours - reference| / max |reference| <= 1e-9 per row) and
prints a Markdown table with the anchored Nuklei times and the speed-up targets, then the peak
memory of a 10^5-kernel density measured in a fresh subprocess.

Setup (as the anchor's): kernels are surface points of the synthetic mug
(:func:`edgeparts.datasets.solids.sample_mug`) with outward normals; near-surface queries are
10^4 independent surface samples with 3 mm position noise and 0.2 rad direction noise. SE(3)
kernels and queries are :func:`edgeparts.datasets.solids.surface_grasps` poses (20 mm out along
the normal, z along -normal, random roll), the queries with 3 mm and 0.2 rad rotation
noise. The last row uses 10^4 queries uniform in the kernels' bounding box with uniform
directions. Every data set has its own seed derived from ``--seed``, so filtering rows does
not change the data of the others.
"""

from __future__ import annotations

import os

import _common  # benchmarks/_common.py

_common.single_thread()  # before numpy / numba / OpenCV are imported

import argparse  # noqa: E402
import contextlib  # noqa: E402
import ctypes  # noqa: E402
import json  # noqa: E402
import resource  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import tracemalloc  # noqa: E402
from collections.abc import Callable, Sequence  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from functools import cache  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
import scipy  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402

from edgeparts.datasets.solids import perturb, perturb_poses, sample_mug, surface_grasps  # noqa: E402

N_QUERIES = 10_000
POSITION_NOISE = 0.003  # metres
ANGLE_NOISE = 0.2  # radians
GRASP_OFFSET = 0.020  # metres
TOLERANCE = 1e-9  # max |ours - reference| / max |reference|
MEMORY_KERNELS = 100_000
MEMORY_TARGET_MB = 200.0


@dataclass(frozen=True)
class Row:
    """One row of the anchor table nuklei_kde."""

    space: str  # "s2" (R3xS2 axial) or "se3"
    kernels: int
    h: float  # metres
    sigma: float  # radians
    queries: str  # "near" (near surface) or "box" (uniform in the bounding box)
    nuklei_ms: float  # anchors.toml
    factor: float  # anchors.toml: straightforward scipy time as a multiple of Nuklei's

    @property
    def label(self) -> str:
        return "R3xS2 axial" if self.space == "s2" else "SE(3)"

    @property
    def query_label(self) -> str:
        return "near surface" if self.queries == "near" else "uniform in the bounding box"


# Reference figures: benchmarks/anchors.toml, table nuklei_kde (what was measured, where and
# how): Nuklei's time in ms, and the time of the straightforward scipy approach as a multiple
# of Nuklei's. h is stored in mm there.
ROWS: tuple[Row, ...] = tuple(
    Row(space, kernels, h_mm / 1000, sigma, queries, nuklei_ms, factor)
    for space, kernels, h_mm, sigma, queries, nuklei_ms, factor in _common.anchor("nuklei_kde")[
        "rows"
    ]
)
# The memory measurement uses the heaviest R3xS2 setting (most neighbours per query).
MEMORY_ROW = Row("s2", MEMORY_KERNELS, 0.010, 0.5, "near", float("nan"), float("nan"))

Data = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


# --------------------------------------------------------------------------- data


@cache
def make_data(space: str, kernels: int, queries: str, seed: int) -> Data:
    """Kernels and queries of one setting, read-only: (kernel positions, orientations,
    query positions, orientations). Kernels depend on (seed, space, kernels) only."""
    space_id = {"s2": 0, "se3": 1}[space]
    kernel_rng = np.random.default_rng([seed, space_id, kernels])
    query_rng = np.random.default_rng([seed, space_id, kernels, {"near": 1, "box": 2}[queries]])
    kp, ko = sample_mug(kernels, kernel_rng)
    if space == "se3":
        kp, ko = surface_grasps(kp, ko, kernel_rng, offset=GRASP_OFFSET)
    rng = query_rng
    if queries == "near":
        qp, qn = sample_mug(N_QUERIES, rng)
        if space == "s2":
            qp, qo = perturb(qp, qn, rng, position_noise=POSITION_NOISE, angle_noise=ANGLE_NOISE)
        else:
            qp, qo = surface_grasps(qp, qn, rng, offset=GRASP_OFFSET)
            qp, qo = perturb_poses(
                qp, qo, rng, position_noise=POSITION_NOISE, angle_noise=ANGLE_NOISE
            )
    elif space == "s2":
        qp = rng.uniform(kp.min(axis=0), kp.max(axis=0), (N_QUERIES, 3))
        qo = rng.normal(size=(N_QUERIES, 3))
        qo /= np.linalg.norm(qo, axis=1, keepdims=True)
    else:
        msg = f"Uniform queries are only set up for R3xS2, got space {space!r}."
        raise ValueError(msg)
    for a in (kp, ko, qp, qo):
        a.setflags(write=False)
    return kp, ko, qp, qo


# --------------------------------------------------------------------------- the two methods


def straightforward(
    kernel_positions: np.ndarray,
    kernel_orientations: np.ndarray,
    query_positions: np.ndarray,
    query_orientations: np.ndarray,
    h: float,
    sigma: float,
) -> np.ndarray:
    """Nuklei's unnormalised KDE value at each query, the obvious scipy + numpy way.

    Sum over kernels of ``max(0, 1 - d / (2h)) * exp(k (|mu . x| - 1))`` with unit weights;
    ``k = 1 / (1 - cos sigma)`` for directions (S^2, width 3) and ``1 / (1 - cos(sigma / 2))``
    for quaternions (width 4). Neighbours within 2h come from
    ``cKDTree.sparse_distance_matrix``, tree builds included.

    Parameters
    ----------
    kernel_positions : ndarray of shape (n, 3), metres
    kernel_orientations : ndarray of shape (n, 3) or (n, 4)
    query_positions : ndarray of shape (m, 3), metres
    query_orientations : ndarray of shape (m, 3) or (m, 4)
    h : float, metres
    sigma : float, radians

    Returns
    -------
    ndarray of shape (m,)
    """
    radius = 2.0 * h
    pairs = cKDTree(query_positions).sparse_distance_matrix(
        cKDTree(kernel_positions), radius, output_type="coo_matrix"
    )
    i, j, d = pairs.row, pairs.col, pairs.data
    half = 0.5 if kernel_orientations.shape[1] == 4 else 1.0
    k = 1.0 / (1.0 - np.cos(half * sigma))
    dots = np.abs(np.einsum("ij,ij->i", query_orientations[i], kernel_orientations[j]))
    values = np.maximum(0.0, 1.0 - d / radius) * np.exp(k * (dots - 1.0))
    return np.bincount(i, weights=values, minlength=len(query_positions))


def density_module() -> Any | None:
    """``edgeparts.density`` if it is importable with the expected classes, else None."""
    try:
        from edgeparts import density
    except ImportError:
        return None
    if not all(hasattr(density, name) for name in ("OrientedPointDensity", "PoseDensity")):
        return None
    return density


def make_density(module: Any, row: Row) -> Any:
    """An unfitted density of ours for a row's setting."""
    if row.space == "s2":
        return module.OrientedPointDensity(
            position_bandwidth=row.h,
            orientation_bandwidth=row.sigma,
            kernel="nuklei",
            symmetry="axial",
        )
    return module.PoseDensity(
        position_bandwidth=row.h, orientation_bandwidth=row.sigma, kernel="nuklei"
    )


def ours(module: Any, row: Row, data: Data) -> np.ndarray:
    """Fit our density to the kernels and evaluate it at the queries."""
    kp, ko, qp, qo = data
    return make_density(module, row).fit(kp, ko).evaluate_unnormalized(qp, qo)


# --------------------------------------------------------------------------- timing


def timings(fn: Callable[[], object], repeats: int) -> list[float]:
    """Wall times of ``repeats`` calls, milliseconds."""
    out = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        out.append(1e3 * (time.perf_counter() - start))
    return out


@dataclass
class Result:
    row: Row
    straightforward_ms: list[float]
    ours_ms: list[float] | None = None
    eval_ms: list[float] | None = None
    deviation: float | None = None


def run_row(row: Row, module: Any | None, repeats: int, seed: int) -> Result:
    data = make_data(row.space, row.kernels, row.queries, seed)
    reference = straightforward(*data, row.h, row.sigma)  # untimed warm-up, and the reference
    result = Result(row, timings(lambda: straightforward(*data, row.h, row.sigma), repeats))
    if module is None:
        return result
    values = ours(module, row, data)  # warm-up: JIT compilation or cache loading
    scale = float(np.max(np.abs(reference)))
    result.deviation = float(np.max(np.abs(values - reference))) / max(scale, 1e-300)
    result.ours_ms = timings(lambda: ours(module, row, data), repeats)
    fitted = make_density(module, row).fit(data[0], data[1])
    result.eval_ms = timings(lambda: fitted.evaluate_unnormalized(data[2], data[3]), repeats)
    return result


# --------------------------------------------------------------------------- memory


def _maxrss_mb() -> float:
    kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # kilobytes on Linux
    return kb / (1024.0 * 1024.0) if sys.platform == "darwin" else kb / 1024.0


def _vmhwm_mb() -> float:
    """The process's own peak resident set (Linux ``VmHWM``), MB; NaN where unavailable."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def _reset_peak_rss() -> bool:
    """Reset the kernel's peak-RSS mark (Linux >= 4.0), so ru_maxrss restarts from now.

    Free heap memory is first returned to the system (glibc ``malloc_trim``), so that the
    measured increase is not hidden by pages freed earlier but still resident.
    """
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        return False
    return True


def memory_child(method: str, seed: int) -> dict[str, float]:
    """Peak memory of fit + evaluate of a 10^5-kernel density, in this (fresh) process."""
    row = MEMORY_ROW
    data = make_data(row.space, row.kernels, row.queries, seed)
    module = density_module()
    kp, ko, qp, qo = data
    small: Data = (kp[:1000], ko[:1000], qp[:1000], qo[:1000])  # for the warm-up
    if method == "ours":
        if module is None:
            msg = "edgeparts.density is not importable."
            raise RuntimeError(msg)
        ours(module, row, small)  # JIT compilation / cache loading

        def run() -> object:
            return ours(module, row, data)
    else:
        straightforward(*small, row.h, row.sigma)

        def run() -> object:
            return straightforward(*data, row.h, row.sigma)

    # Without a reset, transient peaks of the data generation and warm-up would hide ours.
    reset = _reset_peak_rss()
    baseline, baseline_hwm = _maxrss_mb(), _vmhwm_mb()
    start = time.perf_counter()
    run()
    seconds = time.perf_counter() - start
    rss, hwm = _maxrss_mb() - baseline, _vmhwm_mb() - baseline_hwm
    tracemalloc.start()
    run()
    _, traced_peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return {
        "baseline_mb": baseline,
        "rss_mb": rss,
        "hwm_mb": hwm,
        "traced_mb": traced_peak / 2**20,
        "seconds": seconds,
        "reset": float(reset),
    }


def measure_memory(method: str, seed: int) -> dict[str, float] | str:
    """Run :func:`memory_child` in a fresh interpreter; its result, or the error text."""
    command = [sys.executable, os.path.abspath(__file__), "--memory-child", method]
    command += ["--seed", str(seed)]
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        lines = (done.stderr or done.stdout).strip().splitlines()
        return lines[-1] if lines else f"exit code {done.returncode}"
    return json.loads(done.stdout.strip().splitlines()[-1])


# --------------------------------------------------------------------------- report


def parse_rows(text: str | None) -> list[int]:
    """1-based row numbers from ``"1,3,5-8"`` (all rows if None)."""
    if text is None:
        return list(range(1, len(ROWS) + 1))
    chosen: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.strip().partition("-")
        try:
            first, last = int(lo), int(hi or lo)
        except ValueError:
            msg = f"--rows: expected numbers or ranges like 1,3,5-8, got {text!r}."
            raise argparse.ArgumentTypeError(msg) from None
        if not 1 <= first <= last <= len(ROWS):
            msg = f"--rows: rows are 1..{len(ROWS)}, got {part.strip()!r}."
            raise argparse.ArgumentTypeError(msg)
        chosen += [r for r in range(first, last + 1) if r not in chosen]
    return chosen


def table(results: Sequence[tuple[int, Result]], stat: Callable[[list[float]], float]) -> str:
    head = (
        "| # | density | kernels | h mm | sigma | queries | Nuklei ms | straightforward ms "
        "| ours ms (fit+eval) | ours eval-only ms | speed-up | target speed-up | met "
        "| ours / Nuklei | max rel dev |"
    )
    lines = [head, "|" + "---|" * 15]
    for number, res in results:
        r = res.row
        sf = stat(res.straightforward_ms)
        cells = [
            str(number),
            r.label,
            str(r.kernels),
            f"{1e3 * r.h:g}",
            f"{r.sigma:g}",
            r.query_label,
            f"{r.nuklei_ms:.1f}",
            f"{sf:.1f}",
        ]
        target = 2.0 * r.factor
        if res.ours_ms is None or res.eval_ms is None or res.deviation is None:
            cells += ["n/a", "n/a", "n/a", f"{target:.2f}", "n/a", "n/a", "n/a"]
        else:
            mine = stat(res.ours_ms)
            speedup = sf / mine
            cells += [
                f"{mine:.1f}",
                f"{stat(res.eval_ms):.1f}",
                f"{speedup:.2f}",
                f"{target:.2f}",
                "yes" if speedup >= target else "no",
                f"{mine / r.nuklei_ms:.2f}",
                f"{res.deviation:.1e}" + ("" if res.deviation <= TOLERANCE else " FAIL"),
            ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def measure_all_memory(seed: int, reference: bool) -> dict[str, dict[str, float] | str]:
    """Memory of ours (and the straightforward method) in fresh subprocesses.

    Run this before the parent process grows: Linux carries the parent's peak RSS at spawn
    into the child's ``ru_maxrss`` (``signal->maxrss`` at exec), which would hide the child's
    own peak; ``VmHWM`` is not affected and is reported as a cross-check.
    """
    methods = ["ours", "straightforward"] if reference else ["ours"]
    return {method: measure_memory(method, seed) for method in methods}


def memory_report(measured: dict[str, dict[str, float] | str]) -> list[str]:
    lines = [
        "",
        f"Peak memory, fit + evaluate: {MEMORY_KERNELS} kernels (R3xS2 axial, h = "
        f"{1e3 * MEMORY_ROW.h:g} mm, sigma = {MEMORY_ROW.sigma:g}), {N_QUERIES} near-surface "
        "queries, fresh subprocess; maxrss above the baseline after imports, data and a "
        "small warm-up (peak mark reset via /proc/self/clear_refs where possible); "
        "tracemalloc sees numpy allocations only (not numba's NRT).",
        "",
        "| method | maxrss increase MB | VmHWM increase MB | tracemalloc peak MB | time s "
        "| target | met |",
        "|---|---|---|---|---|---|---|",
    ]
    for method, got in measured.items():
        target = f"< {MEMORY_TARGET_MB:.0f} MB" if method == "ours" else "-"
        if isinstance(got, str):
            lines.append(f"| {method} | failed: {got} | | | | {target} | n/a |")
            continue
        worst = max(got["rss_mb"], got["hwm_mb"])  # NaN-safe: max keeps rss_mb first
        met = "-" if method != "ours" else ("yes" if worst < MEMORY_TARGET_MB else "no")
        note = "" if got["reset"] else " (peak mark not reset: may hide a smaller peak)"
        lines.append(
            f"| {method} | {got['rss_mb']:.1f}{note} | {got['hwm_mb']:.1f} "
            f"| {got['traced_mb']:.1f} | {got['seconds']:.2f} | {target} | {met} |"
        )
    return lines


def build_parser() -> argparse.ArgumentParser:
    listing = "\n".join(
        f"  {i:2d}  {r.label:<11} {r.kernels:>6} kernels  h {1e3 * r.h:g} mm  "
        f"sigma {r.sigma:g}  {r.query_label}"
        for i, r in enumerate(ROWS, start=1)
    )
    parser = argparse.ArgumentParser(
        description="Time KDE evaluation (straightforward scipy vs edgeparts.density) "
        "against the Nuklei figures of benchmarks/anchors.toml, single thread.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example:\n  .venv/bin/python benchmarks/kde.py --repeats 5 --rows 1-4,13\n"
        "  .venv/bin/python benchmarks/kde.py --quick\n\nrows:\n" + listing,
    )
    parser.add_argument("--repeats", type=int, default=5, help="timed calls per cell (5)")
    parser.add_argument(
        "--statistic",
        choices=("best", "median"),
        default="best",
        help="which of the repeats the table reports (best)",
    )
    parser.add_argument("--rows", type=str, default=None, help="rows to run, e.g. 1,3,5-8")
    parser.add_argument(
        "--quick",
        action="store_true",
        help="1 repeat, no memory measurement, rows 1 and 9 unless --rows is given",
    )
    parser.add_argument("--no-memory", action="store_true", help="skip the memory measurement")
    parser.add_argument(
        "--memory-reference",
        action="store_true",
        help="also measure the straightforward method's memory (about 1-2 GB, slow)",
    )
    parser.add_argument("--seed", type=int, default=0, help="base seed of the data (0)")
    parser.add_argument(
        "--memory-child", choices=("ours", "straightforward"), help=argparse.SUPPRESS
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.memory_child:
        print(json.dumps(memory_child(args.memory_child, args.seed)))
        return 0
    try:
        rows = parse_rows("1,9" if args.quick and args.rows is None else args.rows)
    except argparse.ArgumentTypeError as err:
        parser.error(str(err))
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}.")
    repeats = 1 if args.quick else args.repeats
    stat = min if args.statistic == "best" else statistics.median

    load = os.getloadavg()
    print(f"load average (1, 5, 15 min): {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    print(
        f"python {sys.version.split()[0]}, numpy {np.__version__}, scipy {scipy.__version__}, "
        f"{os.cpu_count()} CPUs, NUMBA_NUM_THREADS={os.environ['NUMBA_NUM_THREADS']}, "
        f"seed {args.seed}, {repeats} repeats, {args.statistic} shown"
    )
    module = density_module()
    if module is None:
        print("edgeparts.density is not available: only the straightforward column is timed.")
    print()
    memory = None
    if not (args.quick or args.no_memory) and module is not None:
        memory = measure_all_memory(args.seed, args.memory_reference)  # while we are small

    results = []
    for number in rows:
        results.append((number, run_row(ROWS[number - 1], module, repeats, args.seed)))
        print(f"  row {number} done", file=sys.stderr, flush=True)
    print(table(results, stat))
    print()
    print(
        "Nuklei ms and its factors are the nuklei_kde anchor's; target speed-up = 2 x its "
        "straightforward/Nuklei factor (ours <= half of Nuklei's time, measured against the "
        "straightforward method on this machine); ours / Nuklei compares with the anchor's "
        "absolute times instead (target <= 0.5). max rel dev = max |ours - reference| / "
        f"max |reference|, must be <= {TOLERANCE:g}."
    )
    ratios = [
        stat(res.straightforward_ms) / (res.row.nuklei_ms * res.row.factor) for _, res in results
    ]
    print(
        "straightforward here / straightforward on the anchor's machine (= Nuklei ms x factor): "
        f"median {statistics.median(ratios):.2f}, range {min(ratios):.2f}-{max(ratios):.2f}"
    )
    if memory is not None:
        print("\n".join(memory_report(memory)))
    load = os.getloadavg()
    print(f"\nload average at the end: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    bad = [n for n, res in results if res.deviation is not None and res.deviation > TOLERANCE]
    if bad:
        print(f"\nours and the reference disagree beyond {TOLERANCE:g} on rows {bad}.")
    slow = [
        n
        for n, res in results
        if res.ours_ms is None
        or stat(res.straightforward_ms) / stat(res.ours_ms) < 2.0 * res.row.factor
    ]
    if slow:
        print(f"speed-up target missed (or not measured) on rows {slow}.")
    heavy = memory is not None and not _memory_ok(memory)
    if heavy:
        print(f"memory target (< {MEMORY_TARGET_MB:.0f} MB) missed or not measured.")
    ok = not (bad or slow or heavy)
    print("All targets met." if ok else "A target was missed.")
    return _common.exit_code(ok)


def _memory_ok(measured: dict[str, dict[str, float] | str]) -> bool:
    got = measured.get("ours")
    if not isinstance(got, dict):
        return False
    return max(got["rss_mb"], got["hwm_mb"]) < MEMORY_TARGET_MB


if __name__ == "__main__":
    sys.exit(main())
