"""Meshes and point clouds written by other tools: PLY (plyfile, trimesh, MeshLab-style text),
STL, OBJ and COLLADA (trimesh), URDFs with ``package://`` meshes; truncated files.

Every file here is written by a library other than edgeparts (or by hand in the layout a
tool writes), read back with ``edgeparts.io`` and compared with the source arrays.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
import pytest

from edgeparts import io
from edgeparts.errors import FileFormatError, InputError
from edgeparts.io import meshes
from edgeparts.sim import objects


@pytest.fixture(scope="module")
def trimesh():
    return pytest.importorskip("trimesh", reason="trimesh writes the STL/OBJ/DAE/PLY fixtures")


@pytest.fixture(scope="module")
def plyfile():
    return pytest.importorskip("plyfile", reason="plyfile writes the big-endian PLY fixtures")


@pytest.fixture(scope="module")
def source(trimesh):
    """A closed, outward mesh off the origin: an icosphere (162 vertices, 320 faces)."""
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    mesh.apply_transform(trimesh.transformations.euler_matrix(0.3, -0.2, 1.1))
    mesh.apply_translation([0.1, -0.2, 0.3])
    return mesh


def _corners(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    return np.asarray(vertices)[np.asarray(faces)]


def _area_volume(mesh: meshes.TriangleMesh) -> tuple[float, float]:
    a, b, c = np.moveaxis(_corners(mesh.vertices, mesh.faces), 1, 0)
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum()
    volume = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0
    return float(area), float(volume)


# --- trimesh's files ---------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "options", "atol"),
    [
        ("binary.stl", {}, 1e-7),  # float32 corners
        ("ascii.stl", {"file_type": "stl_ascii"}, 1e-7),
        ("mesh.obj", {}, 1e-8),  # 8 decimals
        ("binary.ply", {}, 1e-7),  # float32 vertices
        ("ascii.ply", {"encoding": "ascii"}, 1e-7),
    ],
)
def test_trimesh_files_read_back_with_the_same_triangles(source, tmp_path, name, options, atol):
    path = tmp_path / name
    source.export(path, **options)
    mesh = io.read_mesh(path)
    assert isinstance(mesh, meshes.TriangleMesh)
    assert mesh.vertices.shape == (len(source.vertices), 3)  # STL's repeated corners merged
    assert mesh.faces.shape == (len(source.faces), 3)
    # the same triangles in the same order and winding
    np.testing.assert_allclose(
        _corners(mesh.vertices, mesh.faces), _corners(source.vertices, source.faces), atol=atol
    )
    area, volume = _area_volume(mesh)
    assert area == pytest.approx(source.area, rel=1e-5)
    assert volume == pytest.approx(source.volume, rel=1e-5)
    assert volume > 0  # outward faces stay outward


def test_trimesh_collada_reads_back_and_applies_its_unit(source, tmp_path):
    path = tmp_path / "mesh.dae"
    source.export(path)
    mesh = io.read_mesh(path)
    assert mesh.faces.shape == (len(source.faces), 3)
    assert len(mesh.vertices) == len(source.vertices)
    np.testing.assert_allclose(
        np.sort(mesh.vertices, axis=0), np.sort(source.vertices, axis=0), atol=1e-7
    )
    assert _area_volume(mesh)[1] == pytest.approx(source.volume, rel=1e-5)
    # the same file in millimetres: <unit meter="0.001"/> scales it to metres
    text = path.read_text().replace("<asset>", '<asset><unit meter="0.001" name="millimeter"/>', 1)
    mm = tmp_path / "mesh_mm.dae"
    mm.write_text(text)
    np.testing.assert_allclose(io.read_mesh(mm).vertices, mesh.vertices * 1e-3, atol=1e-12)


def test_trimesh_ply_vertices_read_as_a_point_cloud(source, tmp_path):
    path = tmp_path / "mesh.ply"
    source.export(path)
    columns = io.read_ply(path)  # the face element no longer stops the point-cloud reader
    assert {"x", "y", "z"} <= set(columns)
    np.testing.assert_allclose(columns["x"], source.vertices[:, 0], atol=1e-7)
    positions, _ = io.read_ply_points(path)
    assert positions.shape == (len(source.vertices), 3)
    assert positions.dtype == np.float64
    elements = io.read_ply_elements(path)
    assert list(elements) == ["vertex", "face"]
    lists = elements["face"]["vertex_indices"]
    assert isinstance(lists, io.PlyList)
    np.testing.assert_array_equal(lists.rows(3), source.faces)


# --- plyfile's files: every encoding, count type and polygon size ------------------------

POLYGONS = [[0, 1, 2, 3], [0, 1, 4], [1, 2, 4], [2, 3, 4, 5, 6], [3, 0, 4]]
FANNED = [[0, 1, 2], [0, 2, 3], [0, 1, 4], [1, 2, 4], [2, 3, 4], [2, 4, 5], [2, 5, 6], [3, 0, 4]]


def _plyfile_mesh(plyfile, path: Path, *, byte_order: str, text: bool, count: str, mixed: bool):
    rng = np.random.default_rng(5)
    n = 7
    vertex = np.empty(
        n,
        dtype=[
            ("x", "f8"), ("y", "f4"), ("z", "i2"), ("nx", "f4"), ("ny", "f4"), ("nz", "f4"),
            ("red", "u1"), ("quality", "f8"),
        ],
    )  # fmt: skip
    xyz = np.column_stack([rng.normal(size=n), rng.normal(size=n), rng.integers(-50, 50, n)])
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    for i, axis in enumerate("xyz"):
        vertex[axis] = xyz[:, i]
        vertex["n" + axis] = normals[:, i]
    vertex["red"] = np.arange(n)
    vertex["quality"] = rng.uniform(size=n)
    polygons = POLYGONS if mixed else [p[:3] for p in POLYGONS]
    face = np.empty(len(polygons), dtype=[("vertex_indices", "O"), ("flags", "i4")])
    face["vertex_indices"] = [np.array(p) for p in polygons]
    face["flags"] = np.arange(len(polygons)) * 10
    elements = [
        plyfile.PlyElement.describe(vertex, "vertex"),
        plyfile.PlyElement.describe(
            face, "face", len_types={"vertex_indices": count}, val_types={"vertex_indices": "i4"}
        ),
    ]
    plyfile.PlyData(elements, text=text, byte_order=byte_order).write(str(path))
    return vertex, polygons


@pytest.mark.parametrize(
    ("byte_order", "text"), [(">", False), ("<", False), ("=", True)], ids=["big", "little", "text"]
)
@pytest.mark.parametrize("count", ["u1", "u2", "i4"])
@pytest.mark.parametrize("mixed", [True, False], ids=["polygons", "triangles"])
def test_plyfile_meshes_read_back(plyfile, tmp_path, byte_order, text, count, mixed):
    path = tmp_path / "mesh.ply"
    vertex, polygons = _plyfile_mesh(
        plyfile, path, byte_order=byte_order, text=text, count=count, mixed=mixed
    )
    header = path.read_bytes().split(b"end_header")[0]
    assert (b"binary_big_endian" in header) == (byte_order == ">")
    columns = io.read_ply(path)
    assert list(columns) == ["x", "y", "z", "nx", "ny", "nz", "red", "quality"]
    for name in columns:
        assert columns[name].dtype == vertex.dtype[name].newbyteorder("=")
        np.testing.assert_array_equal(columns[name], vertex[name])
    positions, normals = io.read_ply_points(path)
    np.testing.assert_array_equal(positions[:, 1], vertex["y"].astype(np.float64))
    assert normals is not None
    np.testing.assert_array_equal(normals[:, 2], vertex["nz"].astype(np.float64))
    face = io.read_ply_elements(path)["face"]
    lists = face["vertex_indices"]
    assert isinstance(lists, io.PlyList)
    np.testing.assert_array_equal(lists.counts, [len(p) for p in polygons])
    np.testing.assert_array_equal(lists.values, np.concatenate(polygons))
    # plyfile 1.1.5 writes the scalars of an element with lists in native order even in a
    # big-endian file (PlyProperty._write_bin drops the byte order); its reader, like ours,
    # reads them as big-endian, so compare with its reader there.
    expected_flags = np.arange(len(polygons)) * 10
    if byte_order == ">":
        expected_flags = plyfile.PlyData.read(str(path))["face"]["flags"]
    np.testing.assert_array_equal(face["flags"], expected_flags)
    mesh = io.read_ply_mesh(path)
    expected = FANNED if mixed else [p[:3] for p in POLYGONS]
    np.testing.assert_array_equal(mesh.faces, expected)
    assert len(mesh.vertices) == len(vertex)


def test_meshlab_style_ascii_ply_with_colours_and_quads(tmp_path):
    header = [
        "ply",
        "format ascii 1.0",
        "comment VCGLIB generated",
        "element vertex 5",
        *(f"property float {name}" for name in ("x", "y", "z", "nx", "ny", "nz")),
        *(f"property uchar {name}" for name in ("red", "green", "blue", "alpha")),
        "element face 2",
        "property list uchar int vertex_indices",
        "end_header",
    ]
    rows = [
        "0 0 0 0 0 1 255 0 0 255",
        "1 0 0 0 0 1 0 255 0 255",
        "1 1 0 0 0 1 0 0 255 255",
        "0 1 0 0 0 1 10 20 30 255",
        "0.5 0.5 0.25 0 0 1 1 2 3 255",
        "4 0 1 2 3",
        "3 2 3 4",
    ]
    text = "\n".join(header) + "\n" + "".join(f"{row} \n" for row in rows)  # MeshLab's spaces
    path = tmp_path / "meshlab.ply"
    path.write_text(text)
    positions, normals = io.read_ply_points(path)
    np.testing.assert_array_equal(positions[4], [0.5, 0.5, 0.25])
    assert normals is not None
    np.testing.assert_array_equal(normals, np.tile([0.0, 0.0, 1.0], (5, 1)))
    assert io.read_ply(path)["green"].tolist() == [0, 255, 0, 20, 2]
    mesh = io.read_ply_mesh(path)
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [0, 2, 3], [2, 3, 4]])
    assert _area_volume(mesh)[0] == pytest.approx(1.0 + 0.5 * np.linalg.norm([0, -0.25, 0.5]))
    # the simulator takes it too
    sim_mesh = objects.load_mesh(path)
    assert sim_mesh.name == "meshlab"
    np.testing.assert_array_equal(sim_mesh.faces, mesh.faces)


# --- truncated and bad files -------------------------------------------------------------


@pytest.mark.parametrize(("byte_order", "text"), [(">", False), ("<", False), ("=", True)])
@pytest.mark.parametrize("mixed", [True, False], ids=["polygons", "triangles"])
def test_truncated_ply_files_are_refused(plyfile, tmp_path, byte_order, text, mixed):
    path = tmp_path / "mesh.ply"
    _plyfile_mesh(plyfile, path, byte_order=byte_order, text=text, count="u1", mixed=mixed)
    data = path.read_bytes()
    cut = tmp_path / "cut.ply"
    for keep in (len(data) - 3, len(data) - 30, data.index(b"end_header") + 20):
        cut.write_bytes(data[:keep])
        with pytest.raises(FileFormatError, match=r"cut\.ply.*(truncated|corrupt)"):
            io.read_ply_mesh(cut)
        with pytest.raises(FileFormatError, match=r"cut\.ply"):
            io.read_ply(cut)


@pytest.mark.parametrize(
    ("faces", "match"),
    [
        ("3 0 1 7\n", r"a face uses vertex 7 of 3"),
        ("2 0 1\n", r"face 0 has 2 vertices"),
        ("3 0 1 x\n", "not a number"),
    ],
)
def test_bad_ply_faces(tmp_path, faces, match):
    path = tmp_path / "bad.ply"
    path.write_text(
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
        "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
        f"0 0 0\n1 0 0\n0 1 0\n{faces}"
    )
    with pytest.raises(FileFormatError, match=match):
        io.read_ply_mesh(path)


def test_a_point_cloud_is_not_a_mesh(tmp_path):
    path = io.export_ply(tmp_path / "cloud.ply", np.zeros((4, 3)))
    with pytest.raises(FileFormatError, match=r"cloud\.ply is a point cloud, not a mesh"):
        io.read_ply_mesh(path)


@pytest.mark.parametrize("name", ["binary.stl", "ascii.stl"])
def test_truncated_stl_files_are_refused(source, tmp_path, name):
    path = tmp_path / name
    source.export(path, **({"file_type": "stl_ascii"} if name == "ascii.stl" else {}))
    data = path.read_bytes()
    cut = tmp_path / f"cut_{name}"
    for keep in (len(data) - 10, len(data) // 2, 90):
        cut.write_bytes(data[:keep])
        with pytest.raises(FileFormatError, match=re.escape(cut.name) + ".*truncated"):
            io.read_stl(cut)


def test_stl_whose_binary_header_starts_with_solid(source, tmp_path):
    path = tmp_path / "cad.stl"
    source.export(path)
    data = bytearray(path.read_bytes())
    data[:80] = b"solid exported by a CAD tool".ljust(80, b" ")
    path.write_bytes(bytes(data))
    assert io.read_stl(path).faces.shape == (len(source.faces), 3)


def test_truncated_obj_and_dae_files_are_refused(source, tmp_path):
    source.export(tmp_path / "mesh.obj")
    text = (tmp_path / "mesh.obj").read_text()
    (tmp_path / "cut.obj").write_text(text[: text.index("\nf ") + 6])  # "f 12 4" + nothing
    with pytest.raises(FileFormatError, match=r"cut\.obj"):
        io.read_mesh(tmp_path / "cut.obj")
    source.export(tmp_path / "mesh.dae")
    data = (tmp_path / "mesh.dae").read_bytes()
    (tmp_path / "cut.dae").write_bytes(data[: len(data) // 2])
    with pytest.raises(FileFormatError, match=r"Bad COLLADA file .*cut\.dae"):
        io.read_mesh(tmp_path / "cut.dae")


def test_collada_without_trimesh_names_the_extra(source, tmp_path, monkeypatch):
    source.export(tmp_path / "mesh.dae")
    monkeypatch.setitem(sys.modules, "trimesh", None)  # as if not installed
    with pytest.raises(InputError, match=r"pip install 'edgeparts\[meshes\]'"):
        io.read_mesh(tmp_path / "mesh.dae")


def test_read_mesh_errors(tmp_path):
    with pytest.raises(InputError, match=r"expected a \.ply, \.stl, \.obj, \.dae or \.urdf file"):
        io.read_mesh(tmp_path / "mesh.3ds")
    with pytest.raises(FileFormatError, match=r"missing\.stl: no such file"):
        io.read_mesh(tmp_path / "missing.stl")
    with pytest.raises(FileFormatError, match=r"missing\.stl: no such file"):
        objects.load_mesh(tmp_path / "missing.stl")
    with pytest.raises(InputError, match=r"mesh vertices as finite numbers"):
        meshes.TriangleMesh(np.zeros((3, 2)), [[0, 1, 2]])
    with pytest.raises(InputError, match=r"indices in \[0, 3\)"):
        meshes.TriangleMesh(np.zeros((3, 3)), [[0, 1, 3]])


# --- URDF with package:// meshes ----------------------------------------------------------

URDF = """<?xml version="1.0"?>
<robot name="thing">
  <link name="base_link">
    <visual><geometry><mesh filename="package://mug_description/meshes/visual.dae"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.1" rpy="0 0 1.5707963267948966"/>
      <geometry><mesh filename="{filename}" scale="0.001 0.001 0.001"/></geometry>
    </collision>
  </link>
  <link name="other"/>
</robot>
"""


def _package(root: Path, source, folder: str = "mug_description") -> Path:
    """A ROS package mug_description (in ``root/folder``) holding meshes/mug.stl in mm."""
    package = root / folder
    (package / "meshes").mkdir(parents=True)
    (package / "package.xml").write_text(
        '<?xml version="1.0"?>\n<package format="3">\n  <name>mug_description</name>\n'
        "  <version>0.1.0</version>\n</package>\n"
    )
    mm = source.copy()
    mm.apply_scale(1000.0)
    mm.export(package / "meshes" / "mug.stl")
    return package


def _expected(source) -> np.ndarray:
    v = source.vertices
    return np.column_stack([-v[:, 1], v[:, 0], v[:, 2] + 0.1])  # yaw 90 deg, then z + 0.1


@pytest.fixture
def no_ros_env(monkeypatch):
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)


def _urdf(path: Path, filename: str = "package://mug_description/meshes/mug.stl") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(URDF.format(filename=filename))
    return path


def _check_urdf_mesh(mesh, source) -> None:
    assert mesh.faces.shape == (len(source.faces), 3)
    np.testing.assert_allclose(
        np.sort(mesh.vertices, axis=0), np.sort(_expected(source), axis=0), atol=1e-6
    )
    assert _area_volume(meshes.TriangleMesh(mesh.vertices, mesh.faces))[1] == pytest.approx(
        source.volume, rel=1e-4
    )


def test_urdf_package_uri_through_package_path(source, tmp_path, no_ros_env):
    workspace = tmp_path / "ws" / "src"
    _package(workspace, source)
    urdf = _urdf(tmp_path / "robots" / "mug.urdf")
    _check_urdf_mesh(io.read_mesh(urdf, package_path=[workspace]), source)
    mesh = objects.load_mesh(urdf, package_path=str(workspace))  # the simulator's loader
    assert mesh.name == "mug"
    _check_urdf_mesh(mesh, source)


def test_urdf_package_uri_through_the_environment(source, tmp_path, monkeypatch, no_ros_env):
    # ROS 1: ROS_PACKAGE_PATH is crawled for package.xml, whatever the folder is called.
    _package(tmp_path / "ws" / "src" / "group", source, folder="mug_pkg_checkout")
    urdf = _urdf(tmp_path / "robots" / "mug.urdf")
    with pytest.raises(FileFormatError, match=r"no package 'mug_description'"):
        io.read_mesh(urdf)
    monkeypatch.setenv("ROS_PACKAGE_PATH", f"{tmp_path / 'nothing'}:{tmp_path / 'ws'}")
    _check_urdf_mesh(io.read_mesh(urdf), source)
    # ROS 2: an install prefix in AMENT_PREFIX_PATH holds share/PKG.
    monkeypatch.delenv("ROS_PACKAGE_PATH")
    _package(tmp_path / "install" / "share", source)
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path / "install"))
    _check_urdf_mesh(io.read_mesh(urdf), source)


def test_urdf_inside_its_own_package(source, tmp_path, no_ros_env):
    package = _package(tmp_path, source)
    urdf = _urdf(package / "urdf" / "mug.urdf")
    _check_urdf_mesh(io.read_mesh(urdf), source)
    relative = _urdf(package / "urdf" / "relative.urdf", filename="../meshes/mug.stl")
    _check_urdf_mesh(io.read_mesh(relative), source)
    absolute = _urdf(package / "urdf" / "abs.urdf", filename=f"file://{package}/meshes/mug.stl")
    _check_urdf_mesh(io.read_mesh(absolute), source)


def test_urdf_mesh_errors(source, tmp_path, no_ros_env):
    workspace = tmp_path / "src"
    _package(workspace, source)
    missing_file = _urdf(
        tmp_path / "a" / "missing.urdf", filename="package://mug_description/meshes/nope.stl"
    )
    with pytest.raises(FileFormatError, match=r"package 'mug_description' is .* no meshes/nope"):
        io.read_mesh(missing_file, package_path=[workspace])
    unknown = _urdf(tmp_path / "a" / "unknown.urdf", filename="package://other_pkg/m.stl")
    with pytest.raises(FileFormatError) as info:
        io.read_mesh(unknown, package_path=[workspace])
    message = str(info.value)
    assert "no package 'other_pkg'" in message
    assert str(workspace) in message
    assert "--package-path" in message
    assert "\n" not in message
    bad_uri = _urdf(tmp_path / "a" / "uri.urdf", filename="package://no_path_here")
    with pytest.raises(FileFormatError, match=r"expected package://PACKAGE/relative/path"):
        io.read_mesh(bad_uri)
    web = _urdf(tmp_path / "a" / "web.urdf", filename="https://example.invalid/m.stl")
    with pytest.raises(FileFormatError, match=r"relative paths, file:// paths or package://"):
        io.read_mesh(web)
    gltf = _urdf(tmp_path / "a" / "gltf.urdf", filename="m.glb")
    with pytest.raises(InputError, match=r"edgeparts reads \.ply, \.stl, \.obj and \.dae"):
        io.read_mesh(gltf)


def test_package_search_path_order(tmp_path, monkeypatch):
    monkeypatch.setenv("ROS_PACKAGE_PATH", f"{tmp_path / 'b'}:{tmp_path / 'a'}")
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path / "install"))
    assert io.package_search_path([tmp_path / "a", tmp_path / "c"]) == [
        tmp_path / "a",
        tmp_path / "c",
        tmp_path / "b",
        tmp_path / "install" / "share",
    ]


def test_pybullet_urdf_still_loads():
    import pybullet_data

    urdf = Path(pybullet_data.getDataPath()) / "objects" / "mug.urdf"
    mesh = objects.load_mesh(urdf)
    col = objects.read_obj(Path(pybullet_data.getDataPath()) / "objects" / "mug_col.obj")
    assert mesh.name == "mug"
    assert len(mesh.faces) == len(col.faces) > 0


def test_transfer_reads_a_big_endian_ply_with_faces_as_its_point_cloud(plyfile, tmp_path, capsys):
    """The CLI's point-cloud input (``transfer --object``) takes a mesh PLY of another tool."""
    from edgeparts.density import OrientedPointDensity, PoseDensity
    from edgeparts.models import Part, PartDictionary, RankedPart
    from edgeparts.pipelines.cli import main

    rng = np.random.default_rng(4)

    def unit(n: int) -> np.ndarray:
        d = rng.normal(size=(n, 3))
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    q = np.concatenate([np.ones((5, 1)), np.zeros((5, 3))], axis=1)
    part = Part(
        "mug",
        np.zeros(3),
        0.05,
        OrientedPointDensity(0.005, 0.3).fit(rng.uniform(-0.01, 0.01, (20, 3)), unit(20)),
        PoseDensity(0.005, 0.2).fit(rng.uniform(-0.01, 0.01, (5, 3)), q),
    )
    dictionary = io.save_dictionary(
        tmp_path / "parts.npz",
        PartDictionary([RankedPart(part, 0.8, 0.01, {"pan": (0.8, 0.01)}, index=0)], c=5.0),
    )
    names = ("x", "y", "z", "nx", "ny", "nz")
    vertex = np.empty(60, dtype=[(name, "f4") for name in names])
    table = np.column_stack([rng.uniform(-0.02, 0.02, (60, 3)), unit(60)])
    for i, name in enumerate(names):
        vertex[name] = table[:, i]
    face = np.empty(2, dtype=[("vertex_indices", "O")])
    face["vertex_indices"] = [np.array([0, 1, 2, 3]), np.array([4, 5, 6])]
    path = tmp_path / "scan.ply"
    elements = [
        plyfile.PlyElement.describe(vertex, "vertex"),
        plyfile.PlyElement.describe(face, "face"),
    ]
    plyfile.PlyData(elements, byte_order=">").write(str(path))
    out = tmp_path / "grasps.npz"
    argv = ["transfer", "--dictionary", str(dictionary), "--object", str(path), "-o", str(out)]
    assert main([*argv, "--samples", "5"]) == 0
    assert "60 points" in capsys.readouterr().err  # a status line: stderr
    assert out.is_file()


@pytest.mark.parametrize("text", [False, True], ids=["binary", "ascii"])
def test_empty_face_element_and_trailing_data(plyfile, tmp_path, text):
    vertex = np.zeros(3, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    face = np.empty(0, dtype=[("vertex_indices", "O")])
    path = tmp_path / "empty.ply"
    elements = [
        plyfile.PlyElement.describe(vertex, "vertex"),
        plyfile.PlyElement.describe(face, "face"),
    ]
    plyfile.PlyData(elements, text=text, byte_order=">").write(str(path))
    assert io.read_ply(path)["x"].shape == (3,)  # a point cloud with an empty face element
    assert io.read_ply_elements(path)["face"]["vertex_indices"].counts.shape == (0,)
    with pytest.raises(FileFormatError, match=r"it has 3 vertices and 0 faces"):
        io.read_ply_mesh(path)
    path.write_bytes(path.read_bytes() + b"\n")  # trailing whitespace is tolerated
    assert io.read_ply(path)["x"].shape == (3,)
    path.write_bytes(path.read_bytes() + b"\x01\x02\x03\x04")
    with pytest.raises(FileFormatError, match=r"after the last element 'face'"):
        io.read_ply(path)
