"""Tests of the real-robot objects of the paper (Sec. V-B): the pan and the knife."""

from __future__ import annotations

import math

import numpy as np
import pybullet
import pytest

from edgeparts.sim import objects, render
from edgeparts.sim.experiment import ExperimentConfig
from edgeparts.sim.grasping import GraspStatus, execute_grasp, surface_normal_poses
from edgeparts.sim.hand import Hand
from edgeparts.sim.objects import Mesh
from edgeparts.sim.surface import sample_surface


@pytest.fixture(scope="module")
def pan() -> Mesh:
    return objects.pan()


@pytest.fixture(scope="module")
def knife() -> Mesh:
    return objects.knife()


def shells(mesh: Mesh) -> list[Mesh]:
    """The closed shells of a union, each with its own vertices only."""
    labels = mesh.shell_labels()
    out = []
    for s in range(labels.max() + 1):
        used, faces = np.unique(mesh.faces[labels == s], return_inverse=True)
        out.append(Mesh(mesh.name, mesh.vertices[used], faces.reshape(-1, 3)))
    return out


def test_registered_without_changing_the_paper_defaults():
    assert objects.OBJECTS["pan"] is objects.pan
    assert objects.OBJECTS["knife"] is objects.knife
    assert objects.make_object("pan").name == "pan"
    assert ExperimentConfig().objects == ("goblet", "mug", "teapot", "wine_glass")


@pytest.mark.parametrize("name", ["pan", "knife"])
def test_closed_outward_shells(name):
    mesh = objects.make_object(name)
    assert mesh.is_watertight()
    parts = shells(mesh)
    assert len(parts) == 2  # a body of revolution and a handle / blade
    for shell in parts:
        assert shell.is_watertight()
        assert shell.volume > 0.0
    assert mesh.vertices.min(axis=0)[2] == pytest.approx(0.0, abs=1e-12)
    assert 2_000 <= len(mesh.faces) <= 8_000
    assert mesh.faces.dtype == np.int64
    assert not mesh.vertices.flags.writeable


@pytest.mark.parametrize(("segments", "tube"), [(24, 8), (64, 16)])
def test_resolution_parameters(segments, tube):
    for gen in (objects.pan, objects.knife):
        mesh = gen(segments=segments, tube_segments=tube)
        assert mesh.is_watertight()
        body = shells(mesh)[0]
        r = np.hypot(body.vertices[:, 0], body.vertices[:, 1])
        rings = np.unique(np.round(np.c_[r, body.vertices[:, 2]], 9)[r > 1e-9], axis=0)
        assert len(r[r > 1e-9]) == segments * len(rings)


def test_pan_dimensions(pan):
    body, handle = shells(pan)
    lo, hi = body.vertices.min(axis=0), body.vertices.max(axis=0)
    assert 0.195 <= hi[1] - lo[1] <= 0.215  # about 200 mm across the rim
    assert hi[2] == pytest.approx(0.045, abs=1e-3)  # 45 mm wall
    floor = body.vertices[np.abs(body.vertices[:, 2]) < 1e-12]
    assert np.hypot(floor[:, 0], floor[:, 1]).max() == pytest.approx(0.085, abs=1e-6)
    # the handle: a tube of radius 11 mm reaching ~170 mm beyond the rim, raised
    hv = handle.vertices
    assert hv[:, 0].max() - hi[0] == pytest.approx(0.17, abs=0.01)
    assert hv[:, 2].max() > body.vertices[:, 2].max()  # it rises above the rim
    assert 0.020 <= np.ptp(hv[:, 1]) <= 0.0221
    # a real cavity: empty above the 3 mm floor, solid inside the floor and the wall
    w = pan.winding_numbers(np.array([[0.0, 0.0, 0.02], [0.0, 0.0, 0.0015], [0.2, 0.0, 0.03]]))
    assert w == pytest.approx([0.0, 1.0, 1.0], abs=1e-6)


def test_pan_handle_end_is_buried_in_the_wall(pan):
    _body, handle = shells(pan)
    cap = handle.vertices[[*range(12), -2]]  # the tube's first ring and its cap's centre
    assert np.linalg.norm(cap[:12] - cap[12], axis=1) == pytest.approx(np.full(12, 0.011))
    w = pan.winding_numbers(cap, np.flatnonzero(pan.shell_labels() == 0))
    assert w == pytest.approx(np.ones(len(cap)), abs=1e-6)


def test_knife_dimensions(knife):
    grip, blade = shells(knife)
    g = grip.vertices
    assert g[:, 2].max() == pytest.approx(0.110, abs=1e-9)
    assert np.hypot(g[:, 0], g[:, 1]).max() == pytest.approx(0.011, abs=1e-9)
    b = blade.vertices
    assert np.ptp(b[:, 1]) == pytest.approx(0.0022, abs=1e-12)  # thickness
    assert np.ptp(b[:, 0]) == pytest.approx(0.028, abs=1e-9)  # width
    assert b[:, 2].max() - g[:, 2].max() == pytest.approx(0.182, abs=1e-9)  # beyond the grip
    tip = b[np.argmax(b[:, 2])]
    assert tip[0] == pytest.approx(-0.006)  # the tip is on the straight spine
    base = b[b[:, 2] < 0.0881]
    w = knife.winding_numbers(base, np.flatnonzero(knife.shell_labels() == 0))
    assert w == pytest.approx(np.ones(len(base)), abs=1e-6)  # the tang is inside the grip


@pytest.mark.parametrize("name", ["pan", "knife"])
def test_object_scene_textures_the_body_and_renders(name):
    scene = render.object_scene(name, np.random.default_rng(3), segments=48)
    assert len(scene.texture_edges) > 50
    assert len(scene.crease_edges) > 10
    mesh = objects.make_object(name)
    body = shells(mesh)[0]
    # texture edges lie on the body of revolution (within the polygonal approximation)
    mid = scene.texture_edges.mean(axis=1)
    r = np.hypot(mid[:, 0], mid[:, 1])
    assert r.max() <= np.hypot(body.vertices[:, 0], body.vertices[:, 1]).max() + 1e-6
    assert mid[:, 2].max() <= body.vertices[:, 2].max() + 1e-6
    rig = render.StereoRender(width=200, height=150, fx=200.0, supersample=1)
    centre = 0.5 * (mesh.vertices.min(axis=0) + mesh.vertices.max(axis=0))
    eye = centre + np.array([0.15, -0.35, 0.4])
    frame = render.render_stereo(scene, rig, rig.look_at(centre, eye))
    assert frame.mask_left.mean() > 0.02
    assert frame.mask_right.mean() > 0.02
    seen = frame.left[frame.mask_left]
    assert seen.std(axis=0).max() > 10.0  # the texture shows


@pytest.mark.parametrize(
    ("name", "box"),
    [
        ("pan", ((0.11, -0.05, -0.01), (0.30, 0.05, 0.10))),  # the handle
        ("knife", ((-0.05, -0.05, 0.0), (0.05, 0.05, 0.115))),  # the grip
    ],
)
def test_grasps_execute_on_the_handles(name, box):
    mesh = objects.make_object(name)
    rng = np.random.default_rng(0)
    points, normals = sample_surface(mesh, 4000, rng)
    keep = ((points >= box[0]) & (points <= box[1])).all(axis=1)
    poses = surface_normal_poses(points[keep], normals[keep], 12, rng)
    client = pybullet.connect(pybullet.DIRECT)
    try:
        hand = Hand(client)
        body = objects.add_to_world(client, mesh)
        results = [execute_grasp(client, hand, body, pose) for pose in poses]
    finally:
        pybullet.disconnect(physicsClientId=client)
    ok = [r for r in results if r.status is GraspStatus.OK]
    assert len(ok) >= 6
    assert max(r.n_fingers_in_contact for r in ok) >= 2
    lo, hi = mesh.vertices.min(axis=0) - 1e-3, mesh.vertices.max(axis=0) + 1e-3
    for r in ok:  # contacts are on the object
        assert ((r.positions >= lo) & (r.positions <= hi)).all()
    assert all(math.isfinite(r.palm2object.sum()) for r in results)
