"""Pose-estimation benchmark: align a model density to synthetic scenes, single thread.

Protocol (the issue's; Nuklei's figures in benchmarks/anchors.toml used Nuklei's own, see
``NUKLEI``): for each object in {mug, bracket} and each setting in {full, partial,
partial+table} (see :func:`edgeparts.datasets.observations.make_scene`), ``--trials``
trials. In each trial

- the *model* is an independent 2000-point sample of the object with outward normals, in
  the object frame (:func:`edgeparts.datasets.observations.sample_object`);
- the *scene* is :func:`edgeparts.datasets.observations.make_scene`: 3000 points under a
  random pose with 1 mm position and 0.09 rad normal noise (a partial view, and a table
  top, as the setting says);
- both are fitted with ``OrientedPointDensity(h=4 mm, sigma=0.3 rad, kernel="paper",
  symmetry="directed")`` and ``edgeparts.pose.align(model, scene, rng=...)`` is timed
  (wall clock, one thread, after one untimed warm-up alignment that compiles the JIT code);
- the best pose is scored by ADD (mean distance of the model points under the estimated and
  the true pose) and the rotation error. A trial succeeds when ADD < 10 mm.

It prints the machine load, a Markdown table per object x setting with totals, the targets
(>= 29/30 successes, median ADD <= 1.5 mm, <= 1 s per alignment) and Nuklei's reference
figures. Every trial has its own seed derived from ``--seed`` and its (object, setting,
trial) indices, so filtering objects or settings does not change the other trials.

``--oracle`` replaces the aligner by ``_oracle_for_harness_testing``, which returns the true
pose plus noise: it only tests this harness. The exit code is 0 unless something crashes.
"""

from __future__ import annotations

import os

import _common  # benchmarks/_common.py

_common.single_thread()  # before numpy / numba / OpenCV are imported

import argparse  # noqa: E402
import math  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable, Sequence  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from edgeparts.datasets.observations import (  # noqa: E402
    SceneObject,
    SceneSetting,
    add_distance,
    make_scene,
    rotation_error,
    sample_object,
)
from edgeparts.density import OrientedPointDensity  # noqa: E402

OBJECTS = tuple(o.value for o in SceneObject)
SETTINGS = tuple(s.value for s in SceneSetting)
MODEL_POINTS = 2000
SCENE_POINTS = 3000
H = 0.004  # metres, position bandwidth of both densities
SIGMA = 0.3  # radians, orientation bandwidth of both densities
SUCCESS_ADD = 0.010  # metres
TARGET_SUCCESS = 29 / 30
TARGET_ADD = 0.0015  # metres, median
TARGET_SECONDS = 1.0  # median, per alignment
NUKLEI = (
    "Nuklei (benchmarks/anchors.toml, nuklei_pose; NOT this protocol: its defaults on 5 full "
    "and 10 partial views, no viewpoint, no table, single thread): mug 3/15 successes, "
    "bracket 15/15 (about 0.7 mm, 1.3 deg), 11-13 s per alignment. Like for like on the same "
    "exported mug files: full views Nuklei 3/5 (25 s each) vs edgeparts 5/5 (1.1 s) without "
    "a viewpoint; partial views Nuklei 1/5, edgeparts 2/5 without a viewpoint (the same three "
    "flipped upside down) and 5/5 with it."
)

Aligner = Callable[..., Any]


@dataclass(frozen=True)
class Trial:
    object_name: str
    setting: str
    index: int
    add: float  # metres
    rotation: float  # radians
    seconds: float
    cpu_seconds: float
    n_object: int
    n_clutter: int
    score: float
    true_score: float  # the aligner's score of the true pose; NaN if it has no scorer

    @property
    def success(self) -> bool:
        return self.add < SUCCESS_ADD


@dataclass(frozen=True)
class _OracleResult:
    best_pose: np.ndarray
    best_score: float
    poses: np.ndarray
    scores: np.ndarray


def _oracle_for_harness_testing(
    model: OrientedPointDensity,
    scene: OrientedPointDensity,
    *,
    rng: np.random.Generator,
    true_pose: np.ndarray,
) -> _OracleResult:
    """Harness testing only (``--oracle``): the true pose moved by 0.5 mm and 0.005 rad."""
    del model, scene
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = rng.normal(0.0, 0.005)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    delta = np.eye(4)
    delta[:3, :3] = np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)
    delta[:3, 3] = rng.normal(0.0, 0.0005, 3)
    pose = true_pose @ delta
    return _OracleResult(pose, 0.0, pose[None], np.zeros(1))


def _density(positions: np.ndarray, normals: np.ndarray) -> OrientedPointDensity:
    return OrientedPointDensity(H, SIGMA, kernel="paper", symmetry="directed").fit(
        positions, normals
    )


def run_trial(
    aligner: Aligner | None, object_name: str, setting: str, index: int, seed: int
) -> Trial:
    """One trial; ``aligner`` None means the oracle."""
    seeds = np.random.SeedSequence(
        [seed, OBJECTS.index(object_name), SETTINGS.index(setting), index]
    ).spawn(3)
    model_rng, scene_rng, align_rng = (np.random.default_rng(s) for s in seeds)
    model_p, model_n = sample_object(object_name, MODEL_POINTS, model_rng)
    scene = make_scene(object_name, setting, scene_rng, n_points=SCENE_POINTS)
    model = _density(model_p, model_n)
    observed = _density(scene.positions, scene.normals)
    wall, cpu = time.perf_counter(), time.process_time()
    if aligner is None:
        result = _oracle_for_harness_testing(
            model, observed, rng=align_rng, true_pose=scene.object2world
        )
    else:
        # Partial views come from a known camera, as on a robot: say where it stood.
        view = None if scene.cam2world is None else scene.cam2world[:3, 3]
        result = aligner(model, observed, rng=align_rng, viewpoint=view)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    best = np.asarray(result.best_pose, dtype=np.float64)
    return Trial(
        object_name,
        setting,
        index,
        add_distance(model_p, best, scene.object2world),
        rotation_error(best, scene.object2world),
        wall,
        cpu,
        scene.n_object_points,
        scene.n_clutter_points,
        float(result.best_score),
        _true_score(result, scene.object2world),
    )


def _true_score(result: Any, true_pose: np.ndarray) -> float:
    """The aligner's own score of the true pose, if its result exposes a ``scorer.log_q``.

    A failure whose true pose scores higher than the returned one is a search failure; one
    whose true pose scores lower is a scoring failure (anchor nuklei_pose).
    """
    log_q = getattr(getattr(result, "scorer", None), "log_q", None)
    if not callable(log_q):
        return float("nan")
    return float(np.asarray(log_q(true_pose[None]), dtype=np.float64).reshape(-1)[0])


def _load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f} on {os.cpu_count()} CPUs"


def _row(label: Sequence[str], trials: Sequence[Trial]) -> str:
    ok = sum(t.success for t in trials)
    add = statistics.median(t.add for t in trials) * 1e3
    rot = math.degrees(statistics.median(t.rotation for t in trials))
    sec = statistics.median(t.seconds for t in trials)
    return f"| {' | '.join(label)} | {len(trials)} | {ok} | {add:.2f} | {rot:.2f} | {sec:.3f} |"


def targets_met(trials: Sequence[Trial]) -> dict[str, bool]:
    """Whether the trials meet each target: successes, median ADD, median time."""
    ok = sum(t.success for t in trials)
    return {
        "successes": ok >= TARGET_SUCCESS * len(trials) - 1e-9,
        "ADD": statistics.median(t.add for t in trials) <= TARGET_ADD,
        "time": statistics.median(t.seconds for t in trials) <= TARGET_SECONDS,
    }


def report(trials: Sequence[Trial], *, verbose: bool) -> str:
    lines = []
    if verbose:
        lines += [
            "| object | setting | trial | ADD mm | rotation deg | s | CPU s | object pts "
            "| clutter pts | score | true pose's score | success |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        lines += [
            f"| {t.object_name} | {t.setting} | {t.index} | {t.add * 1e3:.2f} "
            f"| {math.degrees(t.rotation):.2f} | {t.seconds:.3f} | {t.cpu_seconds:.3f} "
            f"| {t.n_object} | {t.n_clutter} | {t.score:.4g} | {t.true_score:.4g} "
            f"| {'yes' if t.success else 'no'} |"
            for t in trials
        ]
        lines.append("")
    lines += [
        "| object | setting | trials | successes | median ADD mm | median rotation deg "
        "| median s / alignment |",
        "|---|---|---|---|---|---|---|",
    ]
    cells = dict.fromkeys((t.object_name, t.setting) for t in trials)
    for name, setting in cells:
        lines.append(
            _row(
                [name, setting],
                [t for t in trials if (t.object_name, t.setting) == (name, setting)],
            )
        )
    for name in dict.fromkeys(t.object_name for t in trials):
        lines.append(_row([f"**{name}**", "all"], [t for t in trials if t.object_name == name]))
    lines.append(_row(["**total**", "all"], trials))
    ok = sum(t.success for t in trials)
    add = statistics.median(t.add for t in trials)
    sec = statistics.median(t.seconds for t in trials)
    met = targets_met(trials)
    failures = [t for t in trials if not t.success and math.isfinite(t.true_score)]
    search = sum(t.true_score > t.score for t in failures)
    diagnosis = (
        f"Failures: {len(failures)} with a score of the true pose; in {search} the true pose "
        f"scores higher (search failures), in {len(failures) - search} lower or equal "
        "(scoring failures)."
        if failures
        else ""
    )
    lines += [
        "",
        f"Success: ADD < {SUCCESS_ADD * 1e3:.0f} mm. Targets: >= 29/30 successes "
        f"({ok}/{len(trials)}: {'met' if met['successes'] else 'NOT met'}), median ADD <= "
        f"{TARGET_ADD * 1e3:.1f} mm ({add * 1e3:.2f}: {'met' if met['ADD'] else 'NOT met'}), "
        f"<= {TARGET_SECONDS:.0f} s per alignment (median {sec:.3f}: "
        f"{'met' if met['time'] else 'NOT met'}).",
        NUKLEI,
    ]
    if diagnosis:
        lines.append(diagnosis)
    return "\n".join(lines)


def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="benchmarks/pose.py",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=(
            "example:\n"
            "  .venv/bin/python benchmarks/pose.py --trials 5 --seed 0 --verbose\n"
            "  .venv/bin/python benchmarks/pose.py --objects mug --settings partial+table\n"
            "  .venv/bin/python benchmarks/pose.py --oracle --quick   # test the harness only"
        ),
    )
    parser.add_argument("--trials", type=int, default=5, help="trials per object and setting")
    parser.add_argument("--seed", type=int, default=0, help="base seed (printed)")
    parser.add_argument(
        "--objects",
        nargs="+",
        choices=OBJECTS,
        default=list(OBJECTS),
        metavar="OBJECT",
        help=f"objects to run, from {', '.join(OBJECTS)} (default all)",
    )
    parser.add_argument(
        "--settings",
        nargs="+",
        choices=SETTINGS,
        default=list(SETTINGS),
        metavar="SETTING",
        help=f"settings to run, from {', '.join(SETTINGS)} (default all)",
    )
    parser.add_argument("--quick", action="store_true", help="one trial per object and setting")
    parser.add_argument(
        "--oracle",
        action="store_true",
        help="use a stand-in that returns the true pose plus noise (tests the harness only)",
    )
    parser.add_argument("--verbose", action="store_true", help="also print one row per trial")
    args = parser.parse_args(argv)
    if args.trials < 1:
        parser.error(f"--trials must be >= 1, got {args.trials}")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    args = _parse(argv)
    trials_per_cell = 1 if args.quick else args.trials
    aligner: Aligner | None = None
    if not args.oracle:
        try:
            from edgeparts.pose import align
        except ImportError as err:
            print(
                f"edgeparts.pose.align is not available ({err}); use --oracle to test the harness."
            )
            return 2
        aligner = align
    print(f"# Pose benchmark, seed {args.seed}, {trials_per_cell} trial(s) per cell")
    print(f"start: {_load()}")
    label = (
        "ORACLE (harness test, true pose + noise)" if aligner is None else "edgeparts.pose.align"
    )
    print(
        f"aligner: {label}; "
        f"model {MODEL_POINTS} points, scene {SCENE_POINTS} points; "
        f"OrientedPointDensity(h={H * 1e3:g} mm, sigma={SIGMA} rad, paper, directed); "
        f"threads: NUMBA_NUM_THREADS={os.environ['NUMBA_NUM_THREADS']}"
    )
    if aligner is not None:  # compile the JIT code outside the timings
        warm = time.perf_counter()
        run_trial(aligner, OBJECTS[0], SETTINGS[0], 10_000, args.seed)  # an unused trial index
        print(f"warm-up alignment: {time.perf_counter() - warm:.2f} s (not counted)")
    sys.stdout.flush()
    trials = []
    for name in args.objects:
        for setting in args.settings:
            for index in range(trials_per_cell):
                trial = run_trial(aligner, name, setting, index, args.seed)
                trials.append(trial)
                print(
                    f"  {name:8s} {setting:14s} trial {index}: ADD {trial.add * 1e3:7.2f} mm, "
                    f"rotation {math.degrees(trial.rotation):7.2f} deg, {trial.seconds:6.3f} s",
                    flush=True,
                )
    print()
    print(report(trials, verbose=args.verbose))
    print()
    print(f"end: {_load()}")
    met = targets_met(trials)
    print("All targets met." if all(met.values()) else "A target was missed.")
    return _common.exit_code(all(met.values()))


if __name__ == "__main__":
    sys.exit(main())
