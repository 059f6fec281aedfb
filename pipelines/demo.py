"""The end-to-end demo: everything edgeparts can do so far, on generated data, offline.

The foundation: a mug's surface density and grasp density, their normalisation, sampling,
Bhattacharyya coefficients under known perturbations, evaluation speed, and the file
formats. Then part learning (Sec. IV): a library of objects with different bodies and one
shared handle (:mod:`edgeparts.datasets.testbed`), candidate parts ranked by generality, and grasps
transferred to a held-out cone with the same handle, scored by how many land near it. Then
the paper's simulated experiment (Sec. V-A) at a reduced scale: PyBullet grasps on three
generated objects, parts learned without each, transferred grasps executed and scored.
Then stereo perception (Sec. V-B's visual models): a rig calibrated from rendered
checkerboards (:func:`edgeparts.calibration.calibrate_stereo_folder`, what ``edgeparts
calibrate stereo`` runs), a rendered stereo pair of a textured mug, its 3D edge primitives
scored against the renderer's exact ground truth, and the axial edge density built from
them. Then the real-data pipeline on the bundled recordings
(``sample_data/``, installed as the package data ``edgeparts.sample_data``: a simulated
robot exploring a pan, a knife and a mug, recorded as ROS1 and ROS2 bags): each is ingested
(stereo edges, tf, the gtsam grasp refinement) and checked against its ground truth; parts
are learned from the pan and the knife and grasps are transferred to the mug, known only by
its edges; a rerun replay of the learned parts. The summary is also written as
``report.md``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from edgeparts import geometry, io
from edgeparts.datasets import testbed
from edgeparts.datasets.solids import perturb, sample_mug, surface_grasps
from edgeparts.density import OrientedPointDensity, PoseDensity, bhattacharyya
from edgeparts.models import ObjectModel
from edgeparts.parts import rank_parts, transfer

__all__ = ["DemoReport", "check_sample_data", "run_demo", "sample_data_dir"]


@dataclass
class DemoReport:
    """What the demo did: rows of (step, result) and the files it wrote."""

    rows: list[tuple[str, str]] = field(default_factory=list)
    files: list[Path] = field(default_factory=list)

    def add(self, step: str, result: str) -> None:
        """Record one result row."""
        self.rows.append((step, result))

    def table(self) -> str:
        """The rows as a Markdown table."""
        width = max(len(s) for s, _ in self.rows)
        lines = [f"| {'step':<{width}} | result |", f"|{'-' * (width + 2)}|--------|"]
        lines += [f"| {s:<{width}} | {r} |" for s, r in self.rows]
        return "\n".join(lines)


_NEAR_HANDLE = 0.03  # metres from the handle's surface that count as "on the handle"


def handle_distance(positions: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Distance (m) from each position (n, 3) to the surface of a testbed handle at ``centre``.

    The handle is the half torus of :mod:`edgeparts.datasets.testbed`: centre line of radius
    ``HANDLE_MAJOR`` in the x-z plane on the +x side of ``centre``, tube ``HANDLE_MINOR``.
    Negative inside the tube.
    """
    d = positions - centre
    major = testbed.HANDLE_MAJOR
    to_arc = np.hypot(np.hypot(d[:, 0], d[:, 2]) - major, d[:, 1])
    end = np.array([0.0, 0.0, major])  # the two ends of the arc, relative to centre
    ends = np.minimum(np.linalg.norm(d - end, axis=1), np.linalg.norm(d + end, axis=1))
    return np.where(d[:, 0] >= 0, to_arc, ends) - testbed.HANDLE_MINOR


def _demo_parts(output: Path, seed: int, rng: np.random.Generator, report: DemoReport) -> None:
    """Learn parts on a handle library and transfer grasps to a held-out cone."""
    bandwidth = (0.003, 0.25)
    library = testbed.handle_library(
        ("cylinder", "box", "sphere"),
        rng=rng,
        n_points=800,
        n_grasps=150,
        handle_share=0.7,
        visual_bandwidth=bandwidth,
    )
    report.add(
        "handle library",
        f"{', '.join(library.names)}: 800 points, 150 grasps each, 70% on the shared handle",
    )
    start = time.perf_counter()
    dictionary, ranking = rank_parts(
        library, n_parts=16, keep=3, seed=seed, n_samples=1500, workers=1, progress=None
    )
    report.add(
        "parts ranked (Eq. 11)",
        f"16 candidates ({sum(ranking.rejections.values())} draws rejected) in "
        f"{time.perf_counter() - start:.1f} s, kept {dictionary.k}",
    )
    for rank, rp in enumerate(dictionary, start=1):
        centre = testbed.handle_centre(rp.part.source)
        on_handle = handle_distance(rp.part.grasps.positions_, centre) <= _NEAR_HANDLE
        report.add(
            f"part {rank}",
            f"{rp.part.source}, radius {rp.part.radius * 1e3:.0f} mm, "
            f"{on_handle.mean():.0%} of its {rp.part.n_grasps} grasps on the handle, "
            f"generality {rp.generality:.3f} +/- {rp.stderr:.3f}",
        )
    points, normals = testbed.handled_object("cone", 800, rng)
    cone = OrientedPointDensity(*bandwidth, symmetry="directed").fit(points, normals)
    start = time.perf_counter()
    grasps = transfer(dictionary, cone, n_grasps=100, rng=rng)
    elapsed = time.perf_counter() - start
    distance = handle_distance(grasps.positions, testbed.handle_centre("cone"))
    near = int(np.sum(distance <= _NEAR_HANDLE))
    report.add(
        "grasps transferred to a new cone (Eq. 12)",
        f"{near} of {len(distance)} within {_NEAR_HANDLE * 1e3:.0f} mm of its handle "
        f"(median {np.median(distance) * 1e3:.0f} mm; {elapsed:.1f} s)",
    )
    shares = ", ".join(f"{w:.2f}" for w in grasps.part_weights)
    report.add("share of h_delta per part", shares)
    report.files.append(io.save_library(output / "handles_library.npz", library))
    report.files.append(io.save_dictionary(output / "parts.npz", dictionary))
    report.files.append(
        io.save_model(
            output / "cone_visual.npz", ObjectModel("cone", cone, metadata={"seed": seed})
        )
    )
    report.files.append(
        io.save_grasps(
            output / "cone_grasps.npz",
            grasps,
            dictionary,
            frame="object",
            seed=seed,
            dictionary_path=output / "parts.npz",
            object_path=output / "cone_visual.npz",
        )
    )


def _timed(fn, *args):
    start = time.perf_counter()
    out = fn(*args)
    return out, (time.perf_counter() - start) * 1e3


def run_demo(
    output: Path,
    *,
    seed: int = 0,
    n_points: int = 2000,
    sample_data: Path | None = None,
    force: bool = False,
) -> DemoReport:
    """Run the demo, writing its files under ``output``.

    Parameters
    ----------
    output : Path
        Folder for the files the demo writes (created if missing).
    seed : int
        Seed of the only random generator.
    n_points : int
        Surface points (and grasps) of the mug.
    sample_data : Path, optional
        Folder of the sample recordings ``pan.bag``, ``knife.mcap`` and ``mug.db3`` (default
        :func:`sample_data_dir`, the bundled ones).
    force : bool
        Replace the outputs of an earlier run in ``output`` where a step refuses to
        overwrite them (the stereo rig's calibration files); without it they are an error.

    Returns
    -------
    DemoReport

    Raises
    ------
    InputError
        If a sample recording is missing (checked before any work), or an earlier run's
        calibration files are in ``output`` and ``force`` is not given.
    """
    sample_data = check_sample_data(sample_data_dir() if sample_data is None else sample_data)
    rng = np.random.default_rng(seed)
    output.mkdir(parents=True, exist_ok=True)
    report = DemoReport()

    # A mug (open cylinder, 40 mm radius, 100 mm tall, half-torus handle) and its grasps.
    points, normals = sample_mug(n_points, rng)
    surface = OrientedPointDensity(0.004, 0.2, symmetry="directed").fit(points, normals)
    grasp_positions, grasp_quaternions = surface_grasps(points, normals, rng)
    grasps = PoseDensity(0.005, 0.2).fit(grasp_positions, grasp_quaternions)
    report.add("mug surface density", f"{len(surface)} oriented points, h 4 mm, sigma 0.2 rad")
    report.add("mug grasp density", f"{len(grasps)} poses 20 mm off the surface, h 5 mm")

    # Normalisation: a Monte Carlo integral over the bounding box x S^2 should be 1.
    lo, hi = points.min(0) - 0.02, points.max(0) + 0.02
    m = 400_000
    qp = lo + rng.random((m, 3)) * (hi - lo)
    qd = geometry.random_directions(m, rng)
    values, ms = _timed(surface.score_samples, qp, qd)
    terms = np.prod(hi - lo) * 4 * math.pi * np.exp(values)
    integral, stderr = terms.mean(), terms.std(ddof=1) / math.sqrt(m)
    report.add(
        "integral of surface density",
        f"{integral:.3f} +/- {stderr:.3f} (expect 1; {m} uniform samples)",
    )
    report.add("uniform-query evaluation", f"{m} queries in {ms:.0f} ms")

    # Evaluation speed near the surface, both kernel families.
    qp, qd = perturb(*sample_mug(10_000, rng), rng, position_noise=0.003, angle_noise=0.2)
    for kernel in ("paper", "nuklei"):
        dens = OrientedPointDensity(0.005, 0.2, kernel=kernel, symmetry="directed")
        dens.fit(points, normals).score_samples(qp[:10], qd[:10])  # compile once
        _, ms = _timed(dens.score_samples, qp, qd)
        report.add(f"{kernel} kernel, 10^4 near-surface queries", f"{ms:.1f} ms")

    # Bhattacharyya coefficients of the grasp density with moved copies (Eq. 10).
    shift = np.eye(4)
    shift[0, 3] = 0.005
    turn = geometry.transform_from_pq(
        np.zeros((1, 3)), geometry.quaternion_from_rotvec(np.array([[0.0, 0.0, 0.2]]))
    )[0]
    for name, moved in (("itself", grasps), ("a 5 mm shift", grasps.transformed(shift))):
        est = bhattacharyya(moved, grasps, n_samples=10_000, rng=rng)
        report.add(f"BC(grasps, {name})", f"{est.coefficient:.3f} +/- {est.stderr:.3f}")
    est = bhattacharyya(grasps.transformed(turn), grasps, n_samples=10_000, rng=rng)
    report.add("BC(grasps, 0.2 rad about the axis)", f"{est.coefficient:.3f} +/- {est.stderr:.3f}")

    # Sampling: grasps drawn from the density stay within its kernels' reach of the mug.
    sp, sq = grasps.sample(5000, rng=rng)
    spread = np.linalg.norm(sp - sp.mean(0), axis=1).max()
    report.add("5000 grasps sampled", f"all within {spread * 1e3:.0f} mm of their centroid")

    # Files: our own format, then what Nuklei and point-cloud tools read.
    files = [
        io.save_density(output / "mug_surface.npz", surface, metadata={"object": "mug"}),
        io.save_density(output / "mug_grasps.npz", grasps, metadata={"object": "mug"}),
    ]
    back = io.load_density(files[1])
    same = np.allclose(
        back.score_samples(sp[:100], sq[:100]), grasps.score_samples(sp[:100], sq[:100])
    )
    report.add("save -> load round trip", "identical densities" if same else "MISMATCH")
    edges = OrientedPointDensity(0.004, 0.2, symmetry="axial").fit(points, normals)
    files.append(io.export_nuklei_txt(output / "mug_edges_nuklei.txt", edges, length_unit="mm"))
    files.append(io.export_nuklei_xml(output / "mug_grasps_nuklei.xml", grasps, length_unit="mm"))
    files.append(io.export_density_ply(output / "mug_surface.ply", surface))
    report.files.extend(files)

    _demo_parts(output, seed, rng, report)
    _demo_stereo(output / "stereo", seed, report, force=force)
    _demo_simulation(output / "paper_sim", seed, report)
    _demo_bags(output / "bags", sample_data, seed, report)
    report.files.append(_write_report(output / "report.md", report, seed))
    return report


_RECORDINGS = ("pan.bag", "knife.mcap", "mug.db3")
_REGENERATE = "`edgeparts generate sample-data -o DIR --seed 0` writes them"


def sample_data_dir() -> Path:
    """The folder of the bundled sample recordings, package data ``edgeparts.sample_data``.

    Found with :mod:`importlib.resources`: ``edgeparts/sample_data/`` of an installed wheel.
    An editable install cannot import it (setuptools' editable finder does not map a
    data-only package, one without ``__init__.py``, into a regular package); there the
    checkout's ``sample_data/`` is used, found beside the source folders.

    Returns
    -------
    Path
        A folder on the file system (the package is installed unzipped).

    Raises
    ------
    InputError
        If neither exists (an installation without its data): give the folder instead
        (``--data DIR``).
    """
    from importlib import resources

    from edgeparts.errors import InputError

    try:
        readme = resources.files("edgeparts.sample_data").joinpath("README.md")
    except ModuleNotFoundError:
        readme = None
    if isinstance(readme, Path) and readme.is_file():
        return readme.parent
    checkout = Path(__file__).resolve().parents[1] / "sample_data"
    if (checkout / "README.md").is_file():
        return checkout
    msg = (
        "The bundled sample data (package data edgeparts.sample_data) is not installed; give "
        f"a folder of sample recordings with --data DIR ({_REGENERATE})."
    )
    raise InputError(msg)


def check_sample_data(folder: Path, names: tuple[str, ...] = _RECORDINGS) -> Path:
    """Return ``folder`` if it holds every recording in ``names``, else raise InputError.

    Parameters
    ----------
    folder : Path
        A folder of sample recordings (``--data DIR``).
    names : tuple of str
        The files it must hold (default: pan.bag, knife.mcap, mug.db3).
    """
    from edgeparts.errors import InputError

    folder = Path(folder)
    if not folder.is_dir():
        msg = f"{folder}: no such folder; give a folder of sample recordings ({_REGENERATE})."
        raise InputError(msg)
    missing = [name for name in names if not (folder / name).exists()]
    if missing:
        msg = f"{folder}: missing sample recordings {', '.join(missing)}; {_REGENERATE}."
        raise InputError(msg)
    return folder


def _write_report(path: Path, report: DemoReport, seed: int) -> Path:
    from edgeparts.io.files import write_text_atomic

    lines = [
        "# edgeparts demo",
        "",
        f"Seed {seed}. Every number below was computed by this run (`edgeparts demo`).",
        "",
        report.table(),
        "",
        "## Figures and files",
        "",
    ]
    for file in report.files:
        rel = file.relative_to(path.parent) if file.is_relative_to(path.parent) else file
        if file.suffix in (".png", ".svg"):
            lines.append(f"![{file.stem}]({rel})")
            lines.append("")
        else:
            lines.append(f"- `{rel}`")
    return write_text_atomic(path, "\n".join(lines) + "\n")


def _demo_bags(output: Path, sample_data: Path, seed: int, report: DemoReport) -> None:
    """Ingest the sample recordings, learn parts on the pan and knife, transfer to the mug."""
    from edgeparts import viz
    from edgeparts.models import ObjectLibrary
    from edgeparts.pipelines.ingest import ingest
    from edgeparts.pipelines.refine import grasp_errors
    from edgeparts.sim.recorder import read_truth, truth_path

    check_sample_data(sample_data)  # checked in run_demo already; the files may have gone
    output.mkdir(parents=True, exist_ok=True)
    from edgeparts.pipelines.ingest.rerun_replay import replay_ingest
    from edgeparts.pipelines.real_robot import run_real_robot

    models = {}
    for name in _RECORDINGS:
        path = sample_data / name
        start = time.perf_counter()
        result = ingest(path, rng=np.random.default_rng([seed, 7]))
        model, rep = result.model, result.report
        models[model.name] = model
        if model.name == "pan":
            replay = replay_ingest(output / "pan_ingest.rrd", [path], result, max_images=6)
            report.files.append(replay)
        report.files.append(io.save_model(output / f"{model.name}.npz", model))
        report.add(
            f"ingest {name}",
            f"{rep.views_used} survey views -> {model.n_points} edge primitives; "
            f"{rep.trials} trials ({rep.successes} successful), {model.n_grasps} grasps in "
            f"g_o; {time.perf_counter() - start:.1f} s",
        )
        if truth_path(path).is_file() and result.refined is not None:
            truth = read_truth(truth_path(path))
            index = {int(t): k for k, t in enumerate(truth.trial_ids)}
            gt = truth.gripper2object[[index[result.trials[i].trial_id] for i in result.trial_rows]]
            et, er = grasp_errors(result.refined.gripper2object, gt)
            nt, _ = grasp_errors(result.naive, gt)
            report.add(
                f"{model.name}: refined grasps vs truth",
                f"median {np.nanmedian(et) * 1e3:.1f} mm, {math.degrees(np.nanmedian(er)):.1f} "
                f"deg; naive composition {np.nanmedian(nt) * 1e3:.1f} mm "
                f"({np.nanmedian(et) / np.nanmedian(nt):.2f}x)",
            )
    library = ObjectLibrary([models["pan"], models["knife"]])
    start = time.perf_counter()
    dictionary, ranking = rank_parts(
        library, n_parts=20, keep=3, seed=seed, n_samples=1000, workers=1, progress=None
    )
    report.add(
        "parts learned from the pan and the knife",
        f"20 candidates in {time.perf_counter() - start:.1f} s; best: "
        + ", ".join(
            f"{rp.part.source} r {rp.part.radius * 1e3:.0f} mm ({rp.generality:.3f})"
            for rp in dictionary
        ),
    )
    report.files.append(io.save_dictionary(output / "parts.npz", dictionary))
    mug = models["mug"]
    start = time.perf_counter()
    grasps = transfer(dictionary, mug.visual, n_grasps=100, rng=np.random.default_rng([seed, 8]))
    own = mug.grasps.positions_ if mug.grasps is not None else np.zeros((0, 3))
    near = 0
    if len(own):
        gaps = np.linalg.norm(grasps.positions[:, None] - own[None], axis=-1).min(axis=1)
        near = int(np.sum(gaps <= 0.02))
    report.add(
        "grasps transferred to the mug (edges only)",
        f"100 in {time.perf_counter() - start:.1f} s; {near} within 20 mm of one of the mug's "
        f"own {len(own)} successful grasps",
    )
    rrd = viz.replay_ranking(output / "parts.rrd", library, dictionary, ranking, key={"seed": seed})
    report.files.append(rrd)

    # Sec. V-B, Fig. 11 at a reduced scale: pan parts scored on the knife and vice versa.
    start = time.perf_counter()
    real = run_real_robot(
        models["pan"],
        models["knife"],
        output / "real_robot",
        n_parts=30,
        seed=seed,
        n_samples=1500,
        workers=1,
        progress=None,
    )
    for role, other in (("knife", "pan"), ("pan", "knife")):
        best, optimum = real["best"][role], real["optimum"][role]
        verdict = "an interior optimum" if optimum and optimum["appears"] else "no interior optimum"
        report.add(
            f"real-robot analogue: {role} parts on the {other} (Fig. 11)",
            f"best {best['diameter_mm']:.0f} mm part, generality {best['generality']:.3f} "
            f"+/- {best['stderr']:.3f}; {verdict} over 30 parts",
        )
    report.add("real-robot analogue time", f"{time.perf_counter() - start:.1f} s")
    for fig in ("fig11a.png", "fig11b.png", "fig12.png", "fig13.png", "real_robot.md"):
        report.files.append(output / "real_robot" / fig)


def _demo_stereo(output: Path, seed: int, report: DemoReport, *, force: bool) -> None:
    """Calibrate a rendered rig, then build a mug's edge density from one stereo pair.

    ``force``: the rig folder's calibration files of an earlier run may be replaced.
    """
    from edgeparts.calibration import Checkerboard, calibrate_stereo_folder
    from edgeparts.calibration.board_render import random_board_poses, render_board
    from edgeparts.camera import CameraInfo, StereoRig, read_camera_info
    from edgeparts.edges import draw_matches, edge_density, stereo_edges, write_edges_ply
    from edgeparts.io.files import write_bytes_atomic
    from edgeparts.sim import render

    rng = np.random.default_rng([seed, 5])
    cam = render.StereoRender()  # 640 x 480, fx 650 px, baseline 90 mm, 3 x 3 anti-aliasing
    left_cam = CameraInfo(cam.width, cam.height, cam.K, name="left")
    right_cam = CameraInfo(cam.width, cam.height, cam.K, name="right")
    board = Checkerboard(9, 6, 0.025)
    poses = random_board_poses(12, rng, board, [left_cam, right_cam], [np.eye(4), cam.left2right])
    boards = output / "boards"
    boards.mkdir(parents=True, exist_ok=True)
    for i, board2left in enumerate(poses):
        for side, camera, pose in (
            ("left", left_cam, board2left),
            ("right", right_cam, cam.left2right @ board2left),
        ):
            image = render_board(camera, board, pose)
            write_bytes_atomic(boards / f"{side}_{i:02d}.png", io.encode_png(image))
    rig_dir = output / "rig"
    calibrate_stereo_folder(
        str(boards / "left_*.png"),
        str(boards / "right_*.png"),
        Checkerboard.parse("9x6", 0.025),
        rig_dir,
        force=force,
    )
    rig = StereoRig(
        read_camera_info(rig_dir / "left.yaml"), read_camera_info(rig_dir / "right.yaml")
    )
    report.add(
        "stereo rig calibrated (12 rendered board pairs)",
        f"baseline {rig.baseline * 1e3:.3f} mm (true {cam.baseline * 1e3:.3f}), "
        f"fx {rig.fx:.2f} px (true {cam.K[0, 0]:.2f}); {rig_dir / 'left.yaml'}",
    )

    scene = render.object_scene("mug", rng)
    points = scene.edges().reshape(-1, 3)
    centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
    eye = centre + 0.45 * np.array([0.7, -0.4, 0.6]) / np.linalg.norm([0.7, -0.4, 0.6])
    left2world = cam.look_at(centre, eye)
    frame = render.render_stereo(scene, cam, left2world)
    for side, image in (("left", frame.left), ("right", frame.right)):
        report.files.append(write_bytes_atomic(output / f"mug_{side}.png", io.encode_png(image)))
    start = time.perf_counter()
    edges = stereo_edges(frame.left, frame.right, rig)
    ms = (time.perf_counter() - start) * 1e3
    R, t = left2world[:3, :3], left2world[:3, 3]
    distance, angle = render.edge_ground_truth(
        scene, edges.positions @ R.T + t, edges.directions @ R.T
    )
    inner = ~edges.occluding
    report.add(
        "mug stereo pair -> 3D edge primitives",
        f"{edges.counts['left']} / {edges.counts['right']} segments, {len(edges)} matched "
        f"in {ms:.0f} ms; not flagged occluding (unflagged silhouettes included): median "
        f"{np.median(distance[inner]) * 1e3:.2f} "
        f"mm and {math.degrees(float(np.median(angle[inner]))):.1f} deg from the true edges",
    )
    density = edge_density(edges, (0.004, 0.2))
    report.add("mug edge density (axial)", f"{len(density)} kernels, h 4 mm, sigma 0.2 rad")
    report.files.append(
        io.save_density(output / "mug_edges.npz", density, metadata={"object": "mug"})
    )
    report.files.append(write_edges_ply(output / "mug_edges.ply", edges))
    preview = draw_matches(frame.left, edges)
    report.files.append(
        write_bytes_atomic(output / "mug_edges_preview.png", io.encode_png(preview))
    )
    report.files.extend([rig_dir / "left.yaml", rig_dir / "right.yaml", rig_dir / "report.json"])


def _demo_simulation(output: Path, seed: int, report: DemoReport) -> None:
    """The paper's simulated experiment (Sec. V-A) at a reduced scale, three objects."""
    from edgeparts.sim.experiment import ExperimentConfig, run_paper_sim

    config = ExperimentConfig(
        objects=("goblet", "mug", "teapot"),
        n_grasps=800,
        n_parts=10,
        n_eval=300,
        ks=(1,),
        bc_samples=1000,
        n_points=1000,
        segments=24,
        seed=seed,
    )
    start = time.perf_counter()
    result = run_paper_sim(config, output, workers=2, log=None)
    report.add(
        "simulated leave-one-out (Sec. V-A, reduced)",
        f"3 objects, 800 surface-normal grasps each, 10 parts per fold, 300 transferred "
        f"grasps executed per object, mu {config.sim.mu:g}, in {time.perf_counter() - start:.0f} s",
    )
    main = config.main.name
    for row in result["table3"]:
        got = row[main]
        report.add(
            f"{row['object']}: planner -> transfer ({main})",
            f"{100 * row['planner']:.1f}% -> {100 * got['transfer']:.1f}% ({got['ratio']:.2f}x)",
        )
    for name in (f"table1_{main}.md", "table2.md", "table3.md", "table3.png", "experiment.json"):
        report.files.append(output / name)
