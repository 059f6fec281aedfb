"""Tests of edgeparts.sim.objects and edgeparts.sim.surface: meshes, files, PyBullet, points."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pybullet
import pytest
from scipy.spatial import cKDTree

from edgeparts.errors import FileFormatError, InputError
from edgeparts.geometry import matrix_from_rotvec
from edgeparts.sim import objects, surface
from edgeparts.sim.objects import Mesh

# name -> (height, width along y, x range) in metres: plausible ranges for the real objects
SIZES = {
    "goblet": ((0.12, 0.20), (0.06, 0.105), (-0.055, 0.055)),
    "mug": ((0.08, 0.12), (0.07, 0.11), (-0.055, 0.085)),
    "teapot": ((0.10, 0.18), (0.09, 0.15), (-0.11, 0.13)),
    "wine_glass": ((0.17, 0.23), (0.06, 0.105), (-0.055, 0.055)),
    "pan": ((0.045, 0.06), (0.19, 0.22), (-0.11, 0.28)),
    "knife": ((0.28, 0.30), (0.02, 0.025), (-0.012, 0.025)),
}


@pytest.fixture(scope="module")
def meshes() -> dict[str, Mesh]:
    return {name: objects.make_object(name) for name in objects.OBJECTS}


@pytest.fixture
def client():
    cid = pybullet.connect(pybullet.DIRECT)
    yield cid
    pybullet.disconnect(physicsClientId=cid)


def ray_hits(mesh: Mesh, origin, direction) -> np.ndarray:
    """Reference: distances along a unit ray to every face it crosses (Moller-Trumbore)."""
    tri = mesh.vertices[mesh.faces]
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    d = np.asarray(direction, float)
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-15
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = np.asarray(origin, float) - tri[:, 0]
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    v = (q @ d) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    return np.sort(t[ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)])


def rigid(rng: np.random.Generator) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = matrix_from_rotvec(rng.normal(size=3))
    T[:3, 3] = rng.normal(scale=0.3, size=3)
    return T


# --- Mesh and generators ----------------------------------------------------------------


@pytest.mark.parametrize("name", list(objects.OBJECTS))
def test_generated_objects_are_closed_outward_and_realistic(meshes, name):
    mesh = meshes[name]
    assert mesh.name == name
    assert mesh.is_watertight()
    assert mesh.volume > 0.0
    labels = mesh.shell_labels()
    for s in range(labels.max() + 1):  # every shell of a union is closed and outward
        shell = Mesh(name, mesh.vertices, mesh.faces[labels == s])
        assert shell.is_watertight()
        assert shell.volume > 0.0
    assert 2_000 <= len(mesh.faces) <= 8_000
    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    (h0, h1), (w0, w1), (x0, x1) = SIZES[name]
    assert lo[2] == pytest.approx(0.0, abs=1e-12)  # base on z = 0
    assert h0 <= hi[2] <= h1
    assert w0 <= hi[1] - lo[1] <= w1
    assert x0 <= lo[0]
    assert hi[0] <= x1
    assert not mesh.vertices.flags.writeable
    assert not mesh.faces.flags.writeable
    assert mesh.faces.dtype == np.int64


def test_vessels_have_real_cavities(meshes):
    # The winding number is 0 inside the cavity of an open vessel, 1 inside a closed body.
    points = {
        "goblet": [0, 0, 0.12],
        "mug": [0, 0, 0.05],
        "wine_glass": [0, 0, 0.16],
        "teapot": [0, 0, 0.05],
    }
    inside = {name: meshes[name].winding_numbers(np.array([p]))[0] for name, p in points.items()}
    assert inside["goblet"] == pytest.approx(0.0, abs=1e-9)
    assert inside["mug"] == pytest.approx(0.0, abs=1e-9)
    assert inside["wine_glass"] == pytest.approx(0.0, abs=1e-9)
    assert inside["teapot"] == pytest.approx(1.0, abs=1e-9)


def test_mug_handle_has_a_hole(meshes):
    mug = meshes["mug"]
    y = np.array([0.0, 1.0, 0.0])
    assert len(ray_hits(mug, [0.060, -0.2, 0.050], y)) == 0  # through the loop centre
    assert len(ray_hits(mug, [0.074, -0.2, 0.0502], y)) == 2  # through the tube


def test_revolved_prism_volume_area_and_centre_against_analytic():
    R, H, n = 0.04, 0.1, 24
    profile = np.array([[0.0, 0.0], [R, 0.0], [R, H], [0.0, H]])
    mesh = Mesh("prism", *objects._revolve(profile, n))
    assert mesh.is_watertight()
    # a regular n-gon prism: area of the n-gon times the height
    polygon = 0.5 * n * R**2 * math.sin(2 * math.pi / n)
    assert mesh.volume == pytest.approx(polygon * H, rel=1e-12)
    side = 2 * R * math.sin(math.pi / n)
    assert mesh.area == pytest.approx(2 * polygon + n * side * H, rel=1e-12)
    np.testing.assert_allclose(mesh.centre_of_mass(), [0, 0, H / 2], atol=1e-15)
    assert mesh.max_radius([0, 0, 0]) == pytest.approx(math.hypot(R, H))


def test_cup_profile_volume_against_analytic():
    # An open cup: outer radius 40 mm, inner 37 mm, 100 mm tall, 3 mm bottom.
    n = 32
    prof = np.array([[0, 0], [40, 0], [40, 100], [37, 100], [37, 3], [0, 3]]) * 1e-3
    mesh = Mesh("cup", *objects._revolve(prof, n))
    k = 0.5 * n * math.sin(2 * math.pi / n)  # n-gon area per squared radius
    expected = k * (0.04**2 * 0.1 - 0.037**2 * 0.097)
    assert mesh.volume == pytest.approx(expected, rel=1e-12)
    assert mesh.is_watertight()


def test_swept_tube_is_a_closed_cylinder():
    line = np.stack([np.zeros(11), np.zeros(11), np.linspace(0, 0.1, 11)], axis=1)
    mesh = Mesh("tube", *objects._tube(line, np.full(11, 0.01), 16))
    assert mesh.is_watertight()
    assert mesh.volume == pytest.approx(0.5 * 16 * 0.01**2 * math.sin(2 * math.pi / 16) * 0.1)


def test_rigid_transform_invariances(meshes):
    rng = np.random.default_rng(3)
    mesh = meshes["teapot"]
    T = rigid(rng)
    moved = mesh.transformed(T)
    com = mesh.centre_of_mass()
    np.testing.assert_allclose(moved.centre_of_mass(), T[:3, :3] @ com + T[:3, 3], atol=1e-12)
    assert moved.max_radius() == pytest.approx(mesh.max_radius(), rel=1e-12)
    assert moved.volume == pytest.approx(mesh.volume, rel=1e-9)
    assert moved.area == pytest.approx(mesh.area, rel=1e-12)
    assert moved.is_watertight()
    fn = moved.face_normals()
    np.testing.assert_allclose(fn, mesh.face_normals() @ T[:3, :3].T, atol=1e-9)


def test_is_watertight_detects_holes_and_flips(meshes):
    mug = meshes["mug"]
    assert not Mesh("open", mug.vertices, mug.faces[1:]).is_watertight()
    flipped = mug.faces.copy()
    flipped[0] = flipped[0, ::-1]
    assert not Mesh("flip", mug.vertices, flipped).is_watertight()
    assert not Mesh("empty", np.zeros((0, 3)), np.zeros((0, 3), int)).is_watertight()


def test_mesh_validation_and_names():
    with pytest.raises(InputError, match="face indices"):
        Mesh("bad", np.zeros((3, 3)), [[0, 1, 3]])
    with pytest.raises(InputError, match="shape"):
        Mesh("bad", np.zeros((3, 2)), [[0, 1, 2]])
    with pytest.raises(InputError, match="valid objects are 'goblet', 'mug'"):
        objects.make_object("vase")
    with pytest.raises(InputError, match="encloses no volume"):
        Mesh("flat", np.eye(3), [[0, 1, 2]]).centre_of_mass()
    with pytest.raises(InputError, match="segments"):
        objects.mug(segments=0)


def test_pybullet_mug():
    mug = objects.pybullet_mug()
    assert len(mug.faces) == 864
    assert mug.vertices[:, 2].max() - mug.vertices[:, 2].min() == pytest.approx(0.1, abs=1e-3)
    assert np.hypot(*mug.vertices[:, :2].T).max() > 0.041  # its handle sticks out


# --- files ------------------------------------------------------------------------------


def test_obj_round_trip(meshes, tmp_path):
    path = objects.write_obj(meshes["mug"], tmp_path / "mug.obj")
    back = objects.read_obj(path)
    assert back.name == "mug"
    np.testing.assert_array_equal(back.vertices, meshes["mug"].vertices)
    np.testing.assert_array_equal(back.faces, meshes["mug"].faces)
    assert [p.name for p in tmp_path.iterdir()] == ["mug.obj"]  # no temporary left


def test_read_obj_polygons_negative_indices_and_slashes(tmp_path):
    path = tmp_path / "quad.obj"
    path.write_text(
        "# a quad and a triangle\nmtllib x.mtl\no thing\nv 0 0 0\nv 1 0 0\nv 1 1 0 1.0\n"
        "v 0 1 0\nvt 0 0\nvn 0 0 1\nusemtl m\ns off\nf 1/1/1 2/1/1 3//1 4/1\nf -4 -2 -1\n"
    )
    mesh = objects.read_obj(path)
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [0, 2, 3], [0, 2, 3]])
    assert mesh.area == pytest.approx(1.5)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("v 0 0 0\nv 1 0\nv 0 1 0\nf 1 2 3\n", r"bad\.obj, line 2"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n", r"bad\.obj, line 4"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n", r"bad\.obj, line 4"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 0\n", r"bad\.obj, line 4"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -4\n", r"bad\.obj, line 4"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", r"bad\.obj: face 1 uses vertex 9 of 3"),
        ("v 0 0 0\n", r"bad\.obj: it has 1 vertices and 0 faces"),
        ("v 0 0 nan\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", r"bad\.obj, line 1"),
    ],
)
def test_read_obj_rejects_corrupt_files(tmp_path, text, match):
    path = tmp_path / "bad.obj"
    path.write_text(text)
    with pytest.raises(FileFormatError, match=match):
        objects.read_obj(path)


def test_read_obj_missing_file(tmp_path):
    with pytest.raises(FileFormatError, match=r"nothing\.obj"):
        objects.read_obj(tmp_path / "nothing.obj")


URDF = """<robot name="r"><link name="base">{extra}
  <{tag}><origin xyz="0 0 0.1" rpy="0 0 1.5707963267948966"/>
  <geometry><mesh filename="meshes/tri.obj" scale="2 3 4"/></geometry></{tag}>
</link><link name="other"/></robot>"""


@pytest.mark.parametrize("tag", ["collision", "visual"])
def test_load_urdf_applies_scale_and_origin(tmp_path, tag):
    (tmp_path / "meshes").mkdir()
    tri = Mesh("tri", [[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], [[0, 2, 1], [0, 1, 3]])
    objects.write_obj(tri, tmp_path / "meshes" / "tri.obj")
    extra = (
        "<visual><geometry><box size='1 1 1'/></geometry></visual>" if tag == "collision" else ""
    )
    (tmp_path / "thing.urdf").write_text(URDF.format(tag=tag, extra=extra))
    mesh = objects.load_mesh(tmp_path / "thing.urdf")
    scaled = tri.vertices * [2, 3, 4]
    expected = np.stack([-scaled[:, 1], scaled[:, 0], scaled[:, 2] + 0.1], axis=1)  # yaw 90
    np.testing.assert_allclose(mesh.vertices, expected, atol=1e-12)
    np.testing.assert_array_equal(mesh.faces, tri.faces)
    assert mesh.name == "thing"


def test_load_urdf_negative_scale_keeps_faces_outward(tmp_path, meshes):
    objects.write_obj(meshes["goblet"], tmp_path / "g.obj")
    (tmp_path / "g.urdf").write_text(
        '<robot name="g"><link name="l"><collision><geometry>'
        '<mesh filename="g.obj" scale="-1 1 1"/></geometry></collision></link></robot>'
    )
    mesh = objects.load_mesh(tmp_path / "g.urdf")
    assert mesh.volume == pytest.approx(meshes["goblet"].volume)


def test_load_mesh_errors(tmp_path):
    (tmp_path / "box.urdf").write_text(
        '<robot name="b"><link name="l"><collision><geometry><box size="1 1 1"/>'
        "</geometry></collision></link></robot>"
    )
    with pytest.raises(InputError, match="no first link with a collision or visual mesh"):
        objects.load_mesh(tmp_path / "box.urdf")
    (tmp_path / "broken.urdf").write_text("<robot><link>")
    with pytest.raises(FileFormatError, match=r"broken\.urdf"):
        objects.load_mesh(tmp_path / "broken.urdf")
    with pytest.raises(InputError, match=r"expected a \.ply, \.stl, \.obj, \.dae or \.urdf file"):
        objects.load_mesh(tmp_path / "mug.3ds")


def test_load_pybullet_urdf():
    import pybullet_data

    mesh = objects.load_mesh(Path(pybullet_data.getDataPath()) / "objects" / "mug.urdf")
    assert mesh.name == "mug"  # the collision mesh mug_col.obj
    assert len(mesh.faces) > 0


# --- PyBullet ---------------------------------------------------------------------------


def test_concave_body_keeps_the_cavity_open(meshes, client):
    body = objects.add_to_world(client, meshes["mug"])
    hit = pybullet.rayTest([0, 0, 0.3], [0, 0, -0.1], physicsClientId=client)[0]
    assert hit[0] == body
    assert hit[3][2] == pytest.approx(0.004, abs=1e-6)  # the inner bottom, not the rim
    assert hit[4][2] > 0.99  # the round floor's pole, facing up
    through = pybullet.rayTest([0.060, -0.2, 0.050], [0.060, 0.2, 0.050], physicsClientId=client)
    assert through[0][0] == -1  # the handle loop is open too
    # contrast: a convex hull shape (vertices without indices) closes the cavity at the rim
    hull = pybullet.createCollisionShape(
        pybullet.GEOM_MESH, vertices=meshes["mug"].vertices.tolist(), physicsClientId=client
    )
    other = pybullet.createMultiBody(0, hull, basePosition=[1, 0, 0], physicsClientId=client)
    hit = pybullet.rayTest([1, 0, 0.3], [1, 0, -0.1], physicsClientId=client)[0]
    assert hit[0] == other
    assert hit[3][2] > 0.09


def test_add_to_world_pose_and_errors(meshes, client):
    T = rigid(np.random.default_rng(1))
    body = objects.add_to_world(client, meshes["goblet"], T)
    pos, _ = pybullet.getBasePositionAndOrientation(body, physicsClientId=client)
    np.testing.assert_allclose(pos, T[:3, 3], atol=1e-6)
    with pytest.raises(InputError, match="not connected"):
        objects.add_to_world(client + 100, meshes["goblet"])


# --- surface sampling -------------------------------------------------------------------


def test_sampling_is_uniform_by_area():
    # Two disjoint triangles with areas 1 : 3 (square metres).
    mesh = Mesh(
        "two",
        [[-2, 0, 0], [-1, 0, 0], [-2, 2, 0], [0, 0, 0], [3, 0, 0], [0, 2, 0]],
        [[0, 1, 2], [3, 4, 5]],
    )
    n = 40_000
    pos, nrm = surface.sample_surface(mesh, n, np.random.default_rng(0))
    left = int((pos[:, 0] < -0.5).sum())
    # Binomial(n, 1/4): sd = 86.6; 5 sd (433) cannot flake by chance (p < 1e-6) and the seed
    # is fixed anyway.
    assert abs(left - n / 4) < 5 * math.sqrt(n * 0.25 * 0.75)
    # uniform inside each triangle: the sample mean is the centroid (sd about 3 mm)
    right = pos[pos[:, 0] > -0.5]
    np.testing.assert_allclose(right.mean(axis=0), [1, 2 / 3, 0], atol=0.03)
    np.testing.assert_allclose(nrm, np.tile([0, 0, 1], (n, 1)))


def test_sampled_normals_are_unit_and_outward(meshes):
    mesh = meshes["goblet"]
    pos, nrm = surface.sample_surface(mesh, 400, np.random.default_rng(1))
    np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-12)
    eps = 2e-4  # well below the 4 mm wall
    assert (mesh.winding_numbers(pos + eps * nrm) < 0.5).all()
    assert (mesh.winding_numbers(pos - eps * nrm) > 0.5).all()


def test_samples_avoid_buried_surfaces(meshes):
    # A sample on the buried end of the handle or on the wall inside the handle would, moved
    # 10 um along its normal, be inside the other shell: winding number >= 1 over the union.
    mug = meshes["mug"]
    pos, nrm = surface.sample_surface(mug, 20_000, np.random.default_rng(2))
    handle = mug.vertices[mug.faces[mug.shell_labels() == 1]].reshape(-1, 3)
    near = cKDTree(handle).query(pos)[0] < 0.015  # the rest is far from the other shell
    assert near.sum() > 1000
    assert (mug.winding_numbers(pos[near] + 1e-5 * nrm[near]) < 0.5).all()
    # and the reference check does see buried points: the handle's end caps at x = 44 mm
    # (top, z = 80 mm) and 42 mm (bottom, z = 20 mm)
    cap = np.array([[0.044, 0.002, 0.083], [0.042, -0.003, 0.017]])
    assert (mug.winding_numbers(cap + np.array([1e-5, 0.0, 0.0])) > 0.5).all()


def test_pca_normals_match_mesh_normals_on_thick_objects(meshes):
    mesh = meshes["teapot"]
    pos, nrm = surface.sample_surface(mesh, 20_000, np.random.default_rng(4))
    pos2, pca = surface.sample_surface(mesh, 20_000, np.random.default_rng(4), normals="pca")
    np.testing.assert_array_equal(pos, pos2)
    np.testing.assert_allclose(np.linalg.norm(pca, axis=1), 1.0, atol=1e-9)
    assert (np.einsum("ij,ij->i", pca, nrm) > 0).all()  # oriented by the source face
    angles = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", pca, nrm), -1, 1)))
    assert np.median(angles) < 5.0


def test_pca_normals_fail_on_thin_walls_when_sparse(meshes):
    # The documented limitation: 10k points on the goblet's 4 mm wall mix the two faces.
    mesh = meshes["goblet"]
    _, nrm = surface.sample_surface(mesh, 10_000, np.random.default_rng(4))
    _, pca = surface.sample_surface(mesh, 10_000, np.random.default_rng(4), normals="pca")
    angles = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", pca, nrm), -1, 1)))
    assert np.median(angles) > 8.0


def test_sampling_is_deterministic_for_a_seed(meshes):
    a = surface.sample_surface(meshes["mug"], 500, np.random.default_rng(7), normals="pca")
    b = surface.sample_surface(meshes["mug"], 500, np.random.default_rng(7), normals="pca")
    c = surface.sample_surface(meshes["mug"], 500, np.random.default_rng(8), normals="pca")
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])
    assert a[0].shape == (500, 3)


def test_sampling_input_errors(meshes):
    rng = np.random.default_rng(0)
    mesh = meshes["mug"]
    with pytest.raises(InputError, match="n to be a positive integer"):
        surface.sample_surface(mesh, 0, rng)
    with pytest.raises(InputError, match="n to be a positive integer"):
        surface.sample_surface(mesh, 2.5, rng)  # type: ignore[arg-type]
    with pytest.raises(InputError, match=r"numpy\.random\.Generator"):
        surface.sample_surface(mesh, 10, 0)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="valid sources are 'mesh', 'pca'"):
        surface.sample_surface(mesh, 10, rng, normals="centroid")
    with pytest.raises(InputError, match=r"k in \[3, n = 10\]"):
        surface.sample_surface(mesh, 10, rng, normals="pca", k=16)
    with pytest.raises(InputError, match="faces with a positive area"):
        surface.sample_surface(Mesh("e", np.zeros((0, 3)), np.zeros((0, 3), int)), 10, rng)
    with pytest.raises(InputError, match="Mesh"):
        surface.sample_surface(mesh.vertices, 10, rng)  # type: ignore[arg-type]


# --- rendered points --------------------------------------------------------------------


def test_rendered_points_lie_on_the_surface_and_face_the_camera(meshes):
    mesh = meshes["mug"]
    pos, nrm, views = surface.rendered_points(mesh, np.random.default_rng(0), n_views=3)
    assert len(pos) > 3000
    assert pos.shape == nrm.shape == (len(views), 3)
    assert set(np.unique(views)) == {0, 1, 2}
    np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-9)
    # distance to a dense surface sample (spacing ~0.3 mm): every point within 1 mm
    dense, dense_n = surface.sample_surface(mesh, 300_000, np.random.default_rng(1))
    dist, idx = cKDTree(dense).query(pos)
    assert dist.max() < 1e-3
    assert np.median(dist) < 0.3e-3
    # a camera sees the outside of what it sees: normals towards it agree with the mesh's
    assert np.mean(np.einsum("ij,ij->i", nrm, dense_n[idx]) > 0) > 0.97
    again = surface.rendered_points(mesh, np.random.default_rng(0), n_views=3)
    np.testing.assert_array_equal(again[0], pos)


def test_rendered_points_input_errors(meshes):
    rng = np.random.default_rng(0)
    with pytest.raises(InputError, match="distance"):
        surface.rendered_points(meshes["mug"], rng, distance=0.05)
    with pytest.raises(InputError, match="elevation_deg"):
        surface.rendered_points(meshes["mug"], rng, elevation_deg=(70.0, 20.0))
    with pytest.raises(InputError, match="n_views"):
        surface.rendered_points(meshes["mug"], rng, n_views=0)


def test_every_vessel_is_built_around_its_bowl(meshes):
    # The four objects of Sec. V-A share a round bowl: points of each mesh near the bowl's
    # equator lie on its sphere (the goblet, mug and teapot are spheres there; the wine
    # glass below its equator).
    for name, bowl in objects.BOWLS.items():
        mesh = meshes[name]
        pos, nrm = surface.sample_surface(mesh, 20_000, np.random.default_rng(0))
        rel = pos - [0.0, 0.0, bowl.centre_z]
        band = (rel[:, 2] < 0.0) & (rel[:, 2] > -0.3 * bowl.radius)
        band &= np.einsum("ij,ij->i", rel, nrm) > 0  # outer surface, away from handles
        band &= np.abs(pos[:, 1]) > 0.6 * bowl.radius
        assert band.sum() > 100
        np.testing.assert_allclose(np.linalg.norm(rel[band], axis=1), bowl.radius, atol=1.5e-3)


def test_bowl_placement_puts_one_bowl_on_another():
    T = objects.bowl_placement("wine_glass", "mug", roll=0.3)
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    src, dst = objects.BOWLS["wine_glass"], objects.BOWLS["mug"]
    np.testing.assert_allclose(T @ [0, 0, src.centre_z, 1], [0, 0, dst.centre_z, 1], atol=1e-12)
    # a turn about the common axis by the roll, nothing else
    np.testing.assert_allclose(T[:3, :3] @ [1, 0, 0], [math.cos(0.3), math.sin(0.3), 0])
    back = objects.bowl_placement("mug", "wine_glass", roll=-0.3)
    np.testing.assert_allclose(back @ T, np.eye(4), atol=1e-12)
    with pytest.raises(InputError, match="no known bowl"):
        objects.bowl_placement("pan", "mug")


def test_object_from_spec_takes_names_and_mesh_files(tmp_path):
    assert objects.object_from_spec("mug").name == "mug"
    assert len(objects.object_from_spec("mug").faces) == len(objects.make_object("mug").faces)
    assert objects.object_from_spec("pybullet_mug").name == "pybullet_mug"
    goblet = objects.goblet(segments=8)
    path = objects.write_obj(goblet, tmp_path / "cup.obj")
    loaded = objects.object_from_spec(str(path))
    assert loaded.name == "cup"
    np.testing.assert_array_equal(loaded.vertices, goblet.vertices)
    np.testing.assert_array_equal(loaded.faces, goblet.faces)
    objects.check_object_spec(str(path))  # nothing loaded, nothing raised


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ("spoon", r"Unknown object 'spoon': give one of goblet, .*pybullet_mug, or a .*\.obj"),
        ("missing.stl", r"missing\.stl: no such mesh file"),
    ],
)
def test_object_specs_that_name_nothing_are_one_line_errors(spec, match):
    for call in (objects.check_object_spec, objects.object_from_spec):
        with pytest.raises(InputError, match=match):
            call(spec)
