"""Simulated grasps per second per core: planner pose -> execute_grasp -> ferrari_canny.

For each object (pybullet_data's mug, 864 triangles, and the four generated objects) this
builds one DIRECT PyBullet client with the object as a static concave body and one
kinematic Barrett hand, samples surface points with mesh normals, draws ``--grasps``
surface-normal planner poses (:func:`edgeparts.sim.grasping.surface_normal_poses`), and then
times, per grasp, everything that turns a pose into a score: :func:`execute_grasp` and
:func:`ferrari_canny` at mu = 0.3 on finger links and 0.2 on the palm (the experiment's
per-contact friction), 8 cone edges, torque scale = the object's max radius.
The one-time setup (mesh generation, client, hand URDF, surface samples, poses, centre of
mass) is timed separately. Single process, one thread; the target is >= 50 grasps/s on the
864-triangle mug.

``--no-volume`` scores with ``ferrari_canny(..., volume=False)``: the same epsilon and
success, no hull volume, and no 6-D hull when epsilon is provably 0.

Example::

    .venv/bin/python benchmarks/grasp_sim.py --grasps 500 --seed 0
"""

from __future__ import annotations

import _common  # benchmarks/_common.py

_common.single_thread()  # before numpy / numba / OpenCV are imported

import argparse  # noqa: E402
import time  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from dataclasses import dataclass  # noqa: E402

import numpy as np  # noqa: E402
import pybullet as p  # noqa: E402

from edgeparts.sim.grasping import GraspStatus, execute_grasp, surface_normal_poses  # noqa: E402
from edgeparts.sim.hand import Hand  # noqa: E402
from edgeparts.sim.objects import Mesh, add_to_world, make_object, pybullet_mug  # noqa: E402
from edgeparts.sim.quality import ferrari_canny  # noqa: E402
from edgeparts.sim.simulate import SimSettings  # noqa: E402
from edgeparts.sim.surface import sample_surface  # noqa: E402

OBJECTS = ("pybullet_mug", "goblet", "mug", "teapot", "wine_glass")
SURFACE_POINTS = 2000
TARGET = 50.0  # grasps/s on the pybullet mug


@dataclass(frozen=True)
class Row:
    """One object's timing: setup and per-grasp seconds, success rate, mean contacts."""

    name: str
    triangles: int
    grasps: int
    setup_s: float
    seconds: float
    success: float
    contacts: float

    @property
    def rate(self) -> float:
        return self.grasps / self.seconds


def _mesh(name: str) -> Mesh:
    return pybullet_mug() if name == "pybullet_mug" else make_object(name)


def run(name: str, grasps: int, seed: int, *, volume: bool = True) -> Row:
    """Time ``grasps`` scored grasps on object ``name`` (setup excluded, reported apart)."""
    t0 = time.perf_counter()
    mesh = _mesh(name)
    client = p.connect(p.DIRECT)
    try:
        body = add_to_world(client, mesh)
        hand = Hand(client)
        rng = np.random.default_rng(seed)
        points, normals = sample_surface(mesh, SURFACE_POINTS, rng)
        poses = surface_normal_poses(points, normals, grasps, rng)
        centre = mesh.centre_of_mass()
        scale = mesh.max_radius(centre)
        sim = SimSettings()  # the experiment's: finger links 0.3, palm 0.2 (GraspIt's), 8 edges
        settings = sim.quality()
        setup = time.perf_counter() - t0
        successes, contacts = 0, 0
        t1 = time.perf_counter()
        for palm2object in poses:
            result = execute_grasp(client, hand, body, palm2object)
            if result.status is GraspStatus.OK:
                quality = ferrari_canny(
                    result.positions,
                    result.normals,
                    centre,
                    scale,
                    settings,
                    volume=volume,
                    friction=sim.friction(result.fingers),
                )
                successes += quality.success
            contacts += result.n_contacts
        seconds = time.perf_counter() - t1
    finally:
        p.disconnect(physicsClientId=client)
    return Row(name, len(mesh.faces), grasps, setup, seconds, successes / grasps, contacts / grasps)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog="example: .venv/bin/python benchmarks/grasp_sim.py --grasps 500 --seed 0",
    )
    parser.add_argument("--grasps", type=int, default=500, help="grasps per object (500)")
    parser.add_argument("--seed", type=int, default=0, help="seed of points and poses (0)")
    parser.add_argument(
        "--objects", nargs="+", choices=OBJECTS, default=list(OBJECTS), help="objects to time"
    )
    parser.add_argument(
        "--no-volume", action="store_true", help="score with ferrari_canny(..., volume=False)"
    )
    args = _common.parse_with_quick(parser, argv, grasps=20, objects=["pybullet_mug"])
    if args.grasps < 1:
        parser.error(f"--grasps must be >= 1, got {args.grasps}")
    rows = [run(name, args.grasps, args.seed, volume=not args.no_volume) for name in args.objects]
    print(f"volume computed: {not args.no_volume}; mu = 0.3 (palm 0.2), 8 edges, threshold 0.05")
    header = ("object", "triangles", "grasps", "seconds", "grasps/s", "success")
    print("| " + " | ".join((*header, "contacts", "setup s")) + " |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(
            f"| {r.name} | {r.triangles} | {r.grasps} | {r.seconds:.2f} | {r.rate:.1f} | "
            f"{100 * r.success:.1f} % | {r.contacts:.2f} | {r.setup_s:.2f} |"
        )
    mug = next((r for r in rows if r.name == "pybullet_mug"), None)
    if mug is None:
        print("the target applies to pybullet_mug, which was not run")
        return _common.exit_code(True)
    verdict = "met" if mug.rate >= TARGET else "MISSED"
    print(f"target >= {TARGET:.0f} grasps/s on the 864-triangle mug: {verdict} ({mug.rate:.1f})")
    return _common.exit_code(mug.rate >= TARGET)


if __name__ == "__main__":
    raise SystemExit(main())
