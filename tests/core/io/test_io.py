"""Tests of edgeparts.io: .npz densities, Nuklei TXT/XML, PLY, validation and atomicity."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from edgeparts import io
from edgeparts.density import OrientedPointDensity, PoseDensity
from edgeparts.errors import FileFormatError, InputError

# Tolerance for arrays that go through a renormalisation (fit) or a mm <-> m conversion:
# a few ulps of values of order 1.
TIGHT = {"rtol": 0, "atol": 1e-15}


def _unit_rows(rng: np.random.Generator, n: int, width: int) -> np.ndarray:
    rows = rng.normal(size=(n, width))
    return rows / np.linalg.norm(rows, axis=1, keepdims=True)


def _oriented(
    kernel: str = "paper", symmetry: str = "axial", *, weighted: bool = True, n: int = 20
) -> OrientedPointDensity:
    rng = np.random.default_rng(1)
    weights = rng.uniform(0.2, 3.0, n) if weighted else None
    density = OrientedPointDensity(0.008, 0.25, kernel=kernel, symmetry=symmetry, cutoff=3.5)
    return density.fit(rng.normal(scale=0.05, size=(n, 3)), _unit_rows(rng, n, 3), weights)


def _poses(kernel: str = "paper", *, weighted: bool = True, n: int = 15) -> PoseDensity:
    rng = np.random.default_rng(2)
    weights = rng.uniform(0.2, 3.0, n) if weighted else None
    density = PoseDensity(0.012, 0.3, kernel=kernel)
    return density.fit(rng.normal(scale=0.05, size=(n, 3)), _unit_rows(rng, n, 4), weights)


def _orientations(density: OrientedPointDensity | PoseDensity) -> np.ndarray:
    if isinstance(density, PoseDensity):
        return density.quaternions_
    return density.directions_


def _assert_same_density(
    got: OrientedPointDensity | PoseDensity,
    want: OrientedPointDensity | PoseDensity,
    *,
    atol: float = 1e-15,
) -> None:
    assert type(got) is type(want)
    assert got.get_params() == want.get_params()
    assert got.n_kernels_ == want.n_kernels_
    np.testing.assert_allclose(got.positions_, want.positions_, rtol=0, atol=atol)
    np.testing.assert_allclose(_orientations(got), _orientations(want), rtol=0, atol=atol)
    np.testing.assert_allclose(got.weights_, want.weights_, rtol=1e-15, atol=0)


def _density_file(path: Path, density, **changes) -> Path:
    """Write a density file with header entries or arrays replaced, to test validation."""
    header = io.read_header(io.save_density(path, density))
    _, arrays = io.read_npz(path, io.DENSITY_SCHEMA, io.DENSITY_VERSION)
    for key, value in changes.items():
        if key in arrays:
            arrays[key] = value
        else:
            header[key] = value
    return io.write_npz_atomic(path, arrays, header)


# ---------------------------------------------------------------------------------------
# save_density / load_density


@pytest.mark.parametrize("kernel", ["paper", "nuklei"])
@pytest.mark.parametrize(
    "make",
    [
        _oriented,
        lambda kernel: _oriented(kernel, "directed"),
        _poses,
    ],
    ids=["axial", "directed", "poses"],
)
def test_save_load_round_trip(tmp_path, make, kernel):
    density = make(kernel)
    path = io.save_density(tmp_path / "density.npz", density)
    loaded = io.load_density(path)
    _assert_same_density(loaded, density)
    np.testing.assert_array_equal(loaded.positions_, density.positions_)
    np.testing.assert_array_equal(loaded.weights_, density.weights_)


def test_save_load_accepts_str_and_pathlike(tmp_path):
    density = _poses()
    io.save_density(str(tmp_path / "a.npz"), density)
    _assert_same_density(io.load_density(str(tmp_path / "a.npz")), density)
    _assert_same_density(io.load_density(tmp_path / "a.npz"), density)


def test_header_contents(tmp_path):
    density = _oriented("nuklei", "directed")
    path = io.save_density(tmp_path / "d.npz", density, metadata={"source": "bag1", "seed": 7})
    header = io.read_header(path)
    assert header == {
        "schema": "edgeparts.density",
        "version": 1,
        "class": "OrientedPointDensity",
        "params": density.get_params(),
        "units": {"position": "m", "orientation": "rad"},
        "quaternion_order": "wxyz",
        "n_kernels": 20,
        "metadata": {"source": "bag1", "seed": 7},
    }
    assert header["params"]["symmetry"] == "directed"
    assert header["params"]["kernel"] == "nuklei"
    assert "metadata" not in io.read_header(io.save_density(tmp_path / "e.npz", _poses()))


def test_file_holds_only_the_documented_arrays(tmp_path):
    path = io.save_density(tmp_path / "d.npz", _poses())
    with np.load(path, allow_pickle=False) as npz:
        assert sorted(npz.files) == ["header", "positions", "quaternions", "weights"]
        assert npz["header"].dtype == np.uint8
        assert json.loads(npz["header"].tobytes().decode("utf-8"))["class"] == "PoseDensity"
        assert npz["quaternions"].shape == (15, 4)


def test_save_refuses_unfitted_density_and_other_objects(tmp_path):
    with pytest.raises(InputError, match=r"not fitted"):
        io.save_density(tmp_path / "d.npz", PoseDensity(0.01, 0.2))
    with pytest.raises(InputError, match=r"Expected an OrientedPointDensity or a PoseDensity"):
        io.save_density(tmp_path / "d.npz", object())
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------------------
# Corrupt and invalid density files


def test_truncated_npz_is_a_file_format_error(tmp_path):
    path = io.save_density(tmp_path / "d.npz", _oriented())
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(FileFormatError, match=r"d\.npz is not a readable \.npz file"):
        io.load_density(path)
    with pytest.raises(FileFormatError, match=r"truncated, corrupt or not a zip archive"):
        io.read_header(path)


def test_corrupt_member_is_a_file_format_error(tmp_path):
    path = io.save_density(tmp_path / "d.npz", _oriented())
    data = bytearray(path.read_bytes())
    start = data.find(b"positions.npy") + 200  # inside the stored positions data
    data[start : start + 16] = b"\xff" * 16
    path.write_bytes(bytes(data))
    with pytest.raises(FileFormatError, match=r"not a readable \.npz file"):
        io.load_density(path)


def test_non_zip_file_is_a_file_format_error(tmp_path):
    path = tmp_path / "notes.npz"
    path.write_text("just some text\n")
    with pytest.raises(FileFormatError, match=r"notes\.npz is not a readable \.npz file"):
        io.load_density(path)


def test_missing_file_is_a_file_format_error(tmp_path):
    with pytest.raises(FileFormatError, match=r"no such file"):
        io.load_density(tmp_path / "absent.npz")


def test_plain_numpy_npz_without_header(tmp_path):
    path = tmp_path / "plain.npz"
    np.savez(path, positions=np.zeros((2, 3)))
    with pytest.raises(FileFormatError, match=r"has no 'header' array"):
        io.load_density(path)


def test_wrong_schema(tmp_path):
    path = io.write_npz_atomic(
        tmp_path / "model.npz",
        {"a": np.zeros(3)},
        {"schema": "edgeparts.object_model", "version": 1},
    )
    with pytest.raises(FileFormatError, match=r"holds schema 'edgeparts.object_model', expected"):
        io.load_density(path)


def test_future_version(tmp_path):
    path = _density_file(tmp_path / "d.npz", _oriented(), version=2)
    with pytest.raises(FileFormatError, match=r"version 2, newer than version 1.*upgrade"):
        io.load_density(path)
    assert io.read_header(path)["version"] == 2  # `edgeparts info` can still show it


@pytest.mark.parametrize("name", ["positions", "directions", "weights"])
def test_nan_in_arrays(tmp_path, name):
    density = _oriented()
    arrays = {
        "positions": density.positions_,
        "directions": density.directions_,
        "weights": density.weights_,
    }
    bad = arrays[name].copy()
    bad.flat[3] = np.nan
    path = _density_file(tmp_path / "d.npz", density, **{name: bad})
    with pytest.raises(FileFormatError, match=f"array '{name}' has 1 non-finite values"):
        io.load_density(path)


def test_non_unit_directions(tmp_path):
    density = _oriented()
    path = _density_file(tmp_path / "d.npz", density, directions=density.directions_ * 1.01)
    with pytest.raises(FileFormatError, match=r"20 rows of 'directions' are not unit vectors"):
        io.load_density(path)


def test_non_unit_quaternions(tmp_path):
    density = _poses()
    quaternions = density.quaternions_.copy()
    quaternions[4] *= 0.5
    path = _density_file(tmp_path / "d.npz", density, quaternions=quaternions)
    with pytest.raises(FileFormatError, match=r"row 4 has norm 0.5"):
        io.load_density(path)


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"positions": np.zeros((20, 2))}, r"'positions' has shape \(20, 2\), expected \(20, 3\)"),
        ({"weights": np.ones(19)}, r"'weights' has shape \(19,\), expected \(20,\)"),
        ({"positions": np.zeros((20, 3), np.float32)}, "dtype float32, expected float64"),
        ({"weights": -np.ones(20)}, "weights must be >= 0"),
        ({"class": "GraspSet"}, "class 'GraspSet' is not one of"),
        ({"units": {"position": "mm", "orientation": "rad"}}, "expected metres and radians"),
        ({"quaternion_order": "xyzw"}, "quaternion_order 'xyzw', expected 'wxyz'"),
        ({"n_kernels": 21}, r"shape \(20, 3\), expected \(21, 3\)"),
        ({"n_kernels": "20"}, "n_kernels is '20'"),
        ({"params": {"position_bandwidth": 0.01}}, "params lack orientation_bandwidth"),
        ({"extra": "hello"}, None),  # an unknown header key is fine
    ],
)
def test_invalid_density_contents(tmp_path, changes, match):
    path = _density_file(tmp_path / "d.npz", _oriented(), **changes)
    if match is None:
        io.load_density(path)
        return
    with pytest.raises(FileFormatError, match=match):
        io.load_density(path)


def test_missing_header_key(tmp_path):
    path = io.save_density(tmp_path / "d.npz", _poses())
    header = io.read_header(path)
    del header["n_kernels"]
    _, arrays = io.read_npz(path, io.DENSITY_SCHEMA, 1)
    io.write_npz_atomic(path, arrays, header)
    with pytest.raises(FileFormatError, match=r"its header has no 'n_kernels'"):
        io.load_density(path)


def test_unexpected_and_missing_arrays(tmp_path):
    density = _poses()
    header = io.read_header(io.save_density(tmp_path / "d.npz", density))
    _, arrays = io.read_npz(tmp_path / "d.npz", io.DENSITY_SCHEMA, 1)
    io.write_npz_atomic(tmp_path / "extra.npz", {**arrays, "colors": np.zeros(3)}, header)
    with pytest.raises(FileFormatError, match=r"unexpected arrays \['colors'\]"):
        io.load_density(tmp_path / "extra.npz")
    del arrays["quaternions"]
    io.write_npz_atomic(tmp_path / "missing.npz", arrays, header)
    with pytest.raises(FileFormatError, match=r"array 'quaternions' is missing"):
        io.load_density(tmp_path / "missing.npz")


def test_parameters_refused_by_the_density_class(tmp_path):
    density = _poses()
    params = {**density.get_params(), "position_bandwidth": -1.0}
    path = _density_file(tmp_path / "d.npz", density, params=params)
    with pytest.raises(FileFormatError, match=r"PoseDensity parameters or arrays are refused"):
        io.load_density(path)
    params = {**density.get_params(), "symmetry": "axial"}  # not a PoseDensity parameter
    path = _density_file(tmp_path / "d.npz", density, params=params)
    with pytest.raises(FileFormatError, match=r"refused"):
        io.load_density(path)


# ---------------------------------------------------------------------------------------
# The generic .npz helpers


def test_generic_npz_round_trip(tmp_path):
    arrays = {
        "labels": np.arange(5, dtype=np.int64),
        "poses": np.eye(4)[None].repeat(5, axis=0),
        "names": np.array(["mug", "cup"]),
    }
    header = {"schema": "edgeparts.part_dictionary", "version": 3, "frame": "object"}
    path = io.write_npz_atomic(tmp_path / "parts.npz", arrays, header)
    got_header, got = io.read_npz(path, "edgeparts.part_dictionary", max_version=3)
    assert got_header == header
    assert sorted(got) == ["labels", "names", "poses"]
    for name, array in arrays.items():
        np.testing.assert_array_equal(got[name], array)
        assert got[name].dtype == array.dtype
    poses = io.check_npz_array(path, got, "poses", (None, 4, 4))
    assert poses.shape == (5, 4, 4)
    labels = io.check_npz_array(path, got, "labels", (5,), dtype=np.int64)
    assert labels.dtype == np.int64
    with pytest.raises(FileFormatError, match=r"'poses' has shape \(5, 4, 4\), expected \(n, 3\)"):
        io.check_npz_array(path, got, "poses", (None, 3))
    with pytest.raises(FileFormatError, match=r"dtype int64, expected float64"):
        io.check_npz_array(path, got, "labels", (5,))
    with pytest.raises(FileFormatError, match=r"'scores' is missing"):
        io.check_npz_array(path, got, "scores", (5,))
    with pytest.raises(FileFormatError, match=r"newer than version 2"):
        io.read_npz(path, "edgeparts.part_dictionary", max_version=2)
    with pytest.raises(FileFormatError, match=r"expected 'edgeparts.density'"):
        io.read_header(path, schema="edgeparts.density")


@pytest.mark.parametrize(
    ("arrays", "header", "match"),
    [
        ({"header": np.zeros(2)}, {"schema": "s", "version": 1}, "array name 'header'"),
        ({"file": np.zeros(2)}, {"schema": "s", "version": 1}, "array name 'file'"),
        ({"a b": np.zeros(2)}, {"schema": "s", "version": 1}, "array name 'a b'"),
        ({"x": np.array([{}, 1], dtype=object)}, {"schema": "s", "version": 1}, "no pickle"),
        ({}, {"version": 1}, "needs a non-empty 'schema'"),
        ({}, {"schema": "s", "version": 0}, "needs an int 'version'"),
        ({}, {"schema": "s", "version": True}, "needs an int 'version'"),
        ({}, {"schema": "s", "version": 1, "h": float("nan")}, "not plain JSON"),
        ({}, {"schema": "s", "version": 1, "h": np.int64(3)}, "not plain JSON"),
    ],
)
def test_write_npz_refuses_bad_input_and_writes_nothing(tmp_path, arrays, header, match):
    with pytest.raises(InputError, match=match):
        io.write_npz_atomic(tmp_path / "f.npz", arrays, header)
    assert list(tmp_path.iterdir()) == []


def test_read_npz_refuses_object_arrays(tmp_path):
    path = tmp_path / "pickled.npz"
    header = np.frombuffer(b'{"schema": "s", "version": 1}', dtype=np.uint8)
    np.savez(path, header=header, x=np.array([{}, 1], dtype=object))
    with pytest.raises(FileFormatError, match=r"not a readable \.npz file.*allow_pickle"):
        io.read_npz(path, "s", 1)


def test_header_that_is_not_json(tmp_path):
    path = tmp_path / "f.npz"
    np.savez(path, header=np.frombuffer(b"{not json", dtype=np.uint8))
    with pytest.raises(FileFormatError, match=r"header is not UTF-8 JSON"):
        io.read_header(path)


# ---------------------------------------------------------------------------------------
# Atomic writes


def _failing_savez(*args, **kwargs):
    file = args[0]
    file.write(b"PK\x03\x04 half an archive")
    msg = "disk full"
    raise OSError(msg)


def test_failed_write_leaves_no_file_and_no_temporary(tmp_path, monkeypatch):
    monkeypatch.setattr(np, "savez", _failing_savez)
    with pytest.raises(OSError, match=r"disk full"):
        io.save_density(tmp_path / "d.npz", _oriented())
    assert list(tmp_path.iterdir()) == []


def test_failed_write_does_not_clobber_an_existing_file(tmp_path, monkeypatch):
    path = io.save_density(tmp_path / "d.npz", _oriented())
    good = path.read_bytes()
    monkeypatch.setattr(np, "savez", _failing_savez)
    with pytest.raises(OSError, match=r"disk full"):
        io.save_density(path, _poses())
    assert path.read_bytes() == good
    assert [p.name for p in tmp_path.iterdir()] == ["d.npz"]
    assert isinstance(io.load_density(path), OrientedPointDensity)


def test_unserialisable_metadata_leaves_no_file_and_keeps_the_old_one(tmp_path):
    path = io.save_density(tmp_path / "d.npz", _oriented())
    good = path.read_bytes()
    with pytest.raises(InputError, match=r"not plain JSON"):
        io.save_density(path, _poses(), metadata={"when": object()})
    with pytest.raises(InputError, match=r"not plain JSON"):
        io.save_density(tmp_path / "new.npz", _poses(), metadata={"when": object()})
    assert path.read_bytes() == good
    assert [p.name for p in tmp_path.iterdir()] == ["d.npz"]


def test_interrupted_text_write_leaves_nothing(tmp_path, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(np, "savetxt", interrupted)
    with pytest.raises(KeyboardInterrupt):
        io.export_nuklei_txt(tmp_path / "d.txt", _oriented(weighted=False))
    assert list(tmp_path.iterdir()) == []


def test_write_into_a_missing_directory(tmp_path):
    with pytest.raises(InputError, match=r"Cannot write .*d.npz"):
        io.save_density(tmp_path / "no" / "such" / "d.npz", _poses())


def test_written_file_honours_umask(tmp_path):
    path = io.save_density(tmp_path / "d.npz", _poses())
    umask = os.umask(0)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask


# ---------------------------------------------------------------------------------------
# Nuklei TXT


@pytest.mark.parametrize("unit", ["m", "mm"])
@pytest.mark.parametrize("make", [_oriented, _poses], ids=["oriented", "poses"])
def test_nuklei_txt_round_trip(tmp_path, make, unit):
    density = make("nuklei", weighted=False)
    path = io.export_nuklei_txt(tmp_path / "d.txt", density, length_unit=unit)
    params = density.get_params()
    got = io.import_nuklei_txt(
        path,
        position_bandwidth=params["position_bandwidth"],
        orientation_bandwidth=params["orientation_bandwidth"],
        length_unit=unit,
    )
    assert type(got) is type(density)
    assert got.get_params()["kernel"] == "nuklei"
    np.testing.assert_allclose(got.positions_, density.positions_, **TIGHT)
    np.testing.assert_allclose(_orientations(got), _orientations(density), **TIGHT)
    np.testing.assert_array_equal(got.weights_, np.ones(len(density.positions_)))


def test_nuklei_txt_layout_and_mm(tmp_path):
    density = OrientedPointDensity(0.01, 0.2).fit([[0.1, -0.025, 0.0]], [[0.0, 0.0, 1.0]])
    path = io.export_nuklei_txt(tmp_path / "d.txt", density, length_unit="mm")
    assert path.read_text() == "100 -25 0 0 0 1\n"
    poses = PoseDensity(0.01, 0.2).fit([[0.001, 0.002, 0.003]], [[1.0, 0.0, 0.0, 0.0]])
    path = io.export_nuklei_txt(tmp_path / "p.txt", poses)
    assert path.read_text() == "0.001 0.002 0.0030000000000000001 1 0 0 0\n"


def test_nuklei_txt_import_options(tmp_path):
    path = tmp_path / "points.txt"
    path.write_text("10 20 30 0 0 2\n\n  40\t50 60  0 3 0 \n")  # tolerant of spacing
    got = io.import_nuklei_txt(
        path,
        position_bandwidth=0.005,
        orientation_bandwidth=0.3,
        length_unit="mm",
        symmetry="directed",
        kernel="paper",
    )
    assert isinstance(got, OrientedPointDensity)
    assert got.get_params() == {
        "position_bandwidth": 0.005,
        "orientation_bandwidth": 0.3,
        "kernel": "paper",
        "cutoff": 4.0,
        "symmetry": "directed",
    }
    np.testing.assert_allclose(got.positions_, [[0.01, 0.02, 0.03], [0.04, 0.05, 0.06]], **TIGHT)
    np.testing.assert_array_equal(got.directions_, [[0, 0, 1], [0, 1, 0]])  # normalised


def test_nuklei_import_bandwidths_are_input_errors_not_file_errors(tmp_path):
    path = io.export_nuklei_txt(tmp_path / "d.txt", _poses(weighted=False))
    with pytest.raises(InputError) as caught:
        io.import_nuklei_txt(path, position_bandwidth=-0.01, orientation_bandwidth=0.2)
    assert not isinstance(caught.value, FileFormatError)
    path = io.export_nuklei_xml(tmp_path / "d.xml", _poses())
    with pytest.raises(InputError) as caught:
        io.import_nuklei_xml(path, orientation_bandwidth=0.0)
    assert not isinstance(caught.value, FileFormatError)


def test_nuklei_txt_export_refuses_weight_and_symmetry_loss(tmp_path):
    with pytest.raises(InputError, match=r"weights range from .*allow_weight_loss=True"):
        io.export_nuklei_txt(tmp_path / "d.txt", _oriented())
    with pytest.raises(InputError, match=r"directed.*allow_symmetry_loss=True"):
        io.export_nuklei_txt(tmp_path / "d.txt", _oriented(symmetry="directed", weighted=False))
    assert list(tmp_path.iterdir()) == []
    io.export_nuklei_txt(tmp_path / "d.txt", _oriented(), allow_weight_loss=True)
    io.export_nuklei_txt(
        tmp_path / "e.txt", _oriented(symmetry="directed", weighted=False), allow_symmetry_loss=True
    )
    assert len((tmp_path / "d.txt").read_text().splitlines()) == 20


def test_length_unit_is_validated(tmp_path):
    with pytest.raises(InputError, match=r"Expected length_unit 'm' or 'mm', got 'cm'"):
        io.export_nuklei_txt(tmp_path / "d.txt", _poses(weighted=False), length_unit="cm")
    with pytest.raises(InputError, match=r"got 'inch'"):
        io.import_nuklei_xml(tmp_path / "d.xml", length_unit="inch")


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("1 2 3 4 5\n", r"line 1: 5 columns; expected 6 \(x y z nx ny nz"),
        ("1 2 3\n", r"line 1: 3 columns \(x y z: positions only\)"),
        ("0 0 0 0 0 1\n0 0 0 1 0 0 0\n", r"line 2: 7 columns, but line 1 has 6"),
        ("0 0 0 1 0 0 0\n\n0 0 0 1 0 0\n", r"line 3: 6 columns, but line 1 has 7"),
        ("0 0 0 0 0 1\n0 0 x 0 0 1\n", r"line 2: 'x' is not a number"),
        ("0 0 nan 0 0 1\n", r"line 1: values must be finite"),
        ("0 0 0 0 0 1\n1 1 1 0 0 0\n", r"line 2: the orientation has zero length"),
        ("\n  \n", "holds no points"),
    ],
)
def test_nuklei_txt_bad_files(tmp_path, text, match):
    path = tmp_path / "bad.txt"
    path.write_text(text)
    with pytest.raises(FileFormatError, match=f"bad.txt, {match}" if "line" in match else match):
        io.import_nuklei_txt(path, position_bandwidth=0.01, orientation_bandwidth=0.2)


def test_nuklei_txt_binary_file(tmp_path):
    path = tmp_path / "bad.txt"
    path.write_bytes(b"\x00\xff\xfe")
    with pytest.raises(FileFormatError, match=r"is not UTF-8 text"):
        io.import_nuklei_txt(path, position_bandwidth=0.01, orientation_bandwidth=0.2)


# ---------------------------------------------------------------------------------------
# Nuklei XML


@pytest.mark.parametrize("unit", ["m", "mm"])
@pytest.mark.parametrize(
    "make",
    [
        _oriented,
        lambda kernel: _oriented(kernel, "directed"),
        _poses,
    ],
    ids=["axial", "directed", "poses"],
)
def test_nuklei_xml_round_trip_with_weights(tmp_path, make, unit):
    density = make("nuklei")
    path = io.export_nuklei_xml(tmp_path / "d.xml", density, length_unit=unit)
    got = io.import_nuklei_xml(path, length_unit=unit)
    want = density.get_params()
    params = got.get_params()
    assert params.pop("cutoff") == 4.0  # Nuklei has no cutoff; the default comes back
    assert params == {key: value for key, value in want.items() if key != "cutoff"}
    np.testing.assert_allclose(got.positions_, density.positions_, **TIGHT)
    np.testing.assert_allclose(_orientations(got), _orientations(density), **TIGHT)
    np.testing.assert_array_equal(got.weights_, density.weights_)


def test_nuklei_xml_layout(tmp_path):
    density = PoseDensity(0.04, 0.4, kernel="nuklei").fit(
        [[0.6, -0.4, 0.2]], [[0.5, 0.5, -0.5, 0.5]], [0.01]
    )
    text = io.export_nuklei_xml(tmp_path / "d.xml", density, length_unit="mm").read_text()
    assert text.startswith('<?xml version="1.0" encoding="UTF-8" ?>\n')
    assert '<kernelCollection version="1.0">' in text
    for line in [
        "<weight>0.01</weight>",
        '<location domain="r3">',
        "<vector3>600 -400 200</vector3>",
        "<width>40</width>",
        '<orientation domain="so3">',
        '<quaternion format="wxyz">0.5 0.5 -0.5 0.5</quaternion>',
        "<width>0.40000000000000002</width>",
    ]:
        assert line in text
    axial = io.export_nuklei_xml(tmp_path / "a.xml", _oriented()).read_text()
    directed = io.export_nuklei_xml(tmp_path / "b.xml", _oriented(symmetry="directed")).read_text()
    assert axial.count('<orientation domain="s2p">') == 20
    assert directed.count('<orientation domain="s2">') == 20
    assert "kernel family paper" in axial


# A file in the layout Nuklei itself writes (its examples/data/density1.xml, in mm), with the
# legacy "se3" domain of old Nuklei builds in the second kernel and no weight in the third.
NUKLEI_SAMPLE = """<?xml version="1.0" encoding="UTF-8" ?>
<kernelCollection version="1.0">
    <kernel>
        <weight>0.01</weight>
        <location domain="r3">
            <vector3>621.84666747710105 -430.17460669948161 218.92356336803735</vector3>
            <width>40</width>
        </location>
        <orientation domain="so3">
            <quaternion format="wxyz">-0.33787588876953006 0.80907375394048875 -0.48079881124399226 -0.0084880845430323967</quaternion>
            <width>0.40000000000000002</width>
        </orientation>
    </kernel>
    <kernel>
        <weight>0.02</weight>
        <location domain="r3">
            <vector3>637.01601450349392 -417.64048503386977 215.3226203469485</vector3>
            <width>40</width>
        </location>
        <orientation domain="se3">
            <quaternion format="wxyz">0.048378803016407193 -0.34259160595466104 -0.76995025079539092 -0.5361595790883722</quaternion>
            <width>0.40000000000000002</width>
        </orientation>
    </kernel>
    <kernel>
        <location>
            <vector3>725.75180579236155 -522.27649981275204 185.1679362387359</vector3>
            <width>40</width>
        </location>
        <orientation domain="so3">
            <quaternion>0.1086865317021168 0.77733989296323658 -0.32572762263958349 -0.52709718694376817</quaternion>
            <width>0.40000000000000002</width>
        </orientation>
    </kernel>
</kernelCollection>
"""  # noqa: E501


def test_nuklei_xml_reads_nuklei_layout(tmp_path):
    path = tmp_path / "density1.xml"
    path.write_text(NUKLEI_SAMPLE)
    got = io.import_nuklei_xml(path, length_unit="mm")
    assert isinstance(got, PoseDensity)
    assert got.get_params()["kernel"] == "nuklei"
    assert got.get_params()["position_bandwidth"] == pytest.approx(0.04, rel=1e-15)
    assert got.get_params()["orientation_bandwidth"] == 0.4
    np.testing.assert_array_equal(got.weights_, [0.01, 0.02, 1.0])
    np.testing.assert_allclose(
        got.positions_[0], [0.62184666747710105, -0.43017460669948161, 0.21892356336803735], **TIGHT
    )
    assert got.quaternions_[0, 0] == pytest.approx(-0.33787588876953006, abs=1e-12)


def test_nuklei_xml_point_files_need_bandwidths(tmp_path):
    # Nuklei writes raw point sets (its points1.xml) with widths 0.
    density = _oriented("nuklei")
    text = io.export_nuklei_xml(tmp_path / "d.xml", density).read_text()
    text = text.replace("<width>0.0080000000000000002</width>", "<width>0</width>")
    path = tmp_path / "points.xml"
    path.write_text(text)
    with pytest.raises(FileFormatError, match=r"holds points rather than a density.*position_band"):
        io.import_nuklei_xml(path)
    got = io.import_nuklei_xml(path, position_bandwidth=0.005)
    assert got.get_params()["position_bandwidth"] == 0.005
    assert got.get_params()["orientation_bandwidth"] == 0.25


def _edited_xml(tmp_path, old: str, new: str, count: int = 1) -> Path:
    text = io.export_nuklei_xml(tmp_path / "good.xml", _oriented("nuklei", n=3)).read_text()
    assert old in text
    path = tmp_path / "bad.xml"
    path.write_text(text.replace(old, new, count))
    return path


@pytest.mark.parametrize(
    ("old", "new", "count", "match"),
    [
        ("</kernelCollection>", "", 1, r"is not well-formed XML"),
        ("<weight>", "<weight", 1, r"is not well-formed XML"),
        (
            "<width>0.0080000000000000002</width>",
            "<width>0.01</width>",
            1,
            r"location widths differ across kernels.*one bandwidth per density",
        ),
        ("<width>0.25</width>", "<width>0.3</width>", 1, r"orientation widths differ"),
        ('domain="s2p"', 'domain="s2"', 1, r"kernel 2 of 3: domain 's2p', but kernel 1 has 's2'"),
        ('domain="s2p"', 'domain="r3xs2"', 1, r"orientation domain 'r3xs2'; expected 's2p'"),
        ("kernelCollection", "kernels", 2, r"root element is <kernels>"),
        ('Collection version="1.0"', 'Collection version="2.0"', 1, r"version '2.0'"),
        ("<vector3>", "<vector3>1 ", 1, r"<vector3> has 4 numbers, expected 3"),
        ("<weight>", "<weight>abc", 1, r"expected numbers"),
        ("<weight>", "<weight>-", 1, r"weights must be >= 0"),
        ("<width>0.25</width>", "<width>nan</width>", 1, r"holds NaN or infinity"),
        ("<width>0.25</width>", "", 1, r"some kernels have no orientation width"),
        ("location", "place", 2, r"kernel 1 of 3: expected <location>"),
        ('domain="s2p">', 'domain="s2p"><color/>', 1, r"starts with <color>, expected <vector3>"),
        ("</orientation>", "</orientation><color/>", 1, r"expected one <orientation>"),
        ("</location>", "<color/></location>", 1, r"<color> after <vector3>; expected <width>"),
        ("<kernel>", "<color/><kernel>", 1, r"element 1 is <color>, expected <kernel>"),
    ],
)
def test_nuklei_xml_bad_files(tmp_path, old, new, count, match):
    path = _edited_xml(tmp_path, old, new, count)
    with pytest.raises(FileFormatError, match=match):
        io.import_nuklei_xml(path)


def test_nuklei_xml_position_only_kernels(tmp_path):
    text = io.export_nuklei_xml(tmp_path / "d.xml", _oriented(n=1)).read_text()
    start, end = text.index("        <orientation"), text.index("</orientation>\n")
    path = tmp_path / "r3.xml"
    path.write_text(text[:start] + text[end + len("</orientation>\n") :])
    with pytest.raises(FileFormatError, match=r"position-only \(r3\) kernel"):
        io.import_nuklei_xml(path)


def test_nuklei_xml_wrong_quaternion_order(tmp_path):
    path = tmp_path / "d.xml"
    path.write_text(NUKLEI_SAMPLE.replace('format="wxyz"', 'format="xyzw"', 1))
    with pytest.raises(FileFormatError, match=r"kernel 1 of 3: quaternion format 'xyzw'"):
        io.import_nuklei_xml(path, length_unit="mm")


@pytest.mark.parametrize(
    "prolog",
    [
        '<!DOCTYPE kernelCollection SYSTEM "http://example.com/kc.dtd">\n',
        '<!DOCTYPE lolz [<!ENTITY lol "lol"><!ENTITY lol2 "&lol;&lol;&lol;">]>\n',
        "<!doctype kernelCollection>\n",
    ],
)
def test_nuklei_xml_refuses_dtds(tmp_path, prolog):
    head, tail = NUKLEI_SAMPLE.split("\n", 1)
    path = tmp_path / "evil.xml"
    path.write_text(f"{head}\n{prolog}{tail}")
    with pytest.raises(FileFormatError, match=r"evil\.xml declares a DTD or entities"):
        io.import_nuklei_xml(path, length_unit="mm")


def test_nuklei_xml_empty_collection(tmp_path):
    path = tmp_path / "empty.xml"
    path.write_text('<?xml version="1.0" encoding="UTF-8" ?>\n<kernelCollection version="1.0"/>')
    with pytest.raises(FileFormatError, match=r"holds no kernels"):
        io.import_nuklei_xml(path)


# ---------------------------------------------------------------------------------------
# PLY


@pytest.mark.parametrize("binary", [True, False], ids=["binary", "ascii"])
def test_ply_round_trip(tmp_path, binary):
    rng = np.random.default_rng(3)
    positions = rng.normal(size=(50, 3))
    directions = _unit_rows(rng, 50, 3)
    confidence = rng.uniform(size=50)
    path = io.export_ply(
        str(tmp_path / "p.ply"),
        positions,
        directions,
        scalars={"confidence": confidence, "label": np.arange(50)},
        binary=binary,
    )
    got = io.read_ply(path)
    assert list(got) == ["x", "y", "z", "nx", "ny", "nz", "confidence", "label"]
    np.testing.assert_array_equal(np.column_stack([got["x"], got["y"], got["z"]]), positions)
    assert got["x"].dtype == np.float64
    normals = np.column_stack([got["nx"], got["ny"], got["nz"]])
    assert normals.dtype == np.float32
    np.testing.assert_array_equal(normals, directions.astype(np.float32))
    np.testing.assert_array_equal(got["confidence"], confidence.astype(np.float32))
    np.testing.assert_array_equal(got["label"], np.arange(50, dtype=np.float32))
    header = path.read_bytes().split(b"end_header\n")[0].decode()
    fmt = "binary_little_endian" if binary else "ascii"
    assert header.splitlines()[:4] == [
        "ply",
        f"format {fmt} 1.0",
        "comment written by edgeparts",
        "element vertex 50",
    ]
    assert "property double x\n" in header
    assert "property float nx\n" in header


def test_ply_positions_only(tmp_path):
    got = io.read_ply(io.export_ply(tmp_path / "p.ply", np.zeros((4, 3)), binary=False))
    assert list(got) == ["x", "y", "z"]
    assert got["z"].shape == (4,)


@pytest.mark.parametrize("binary", [True, False], ids=["binary", "ascii"])
def test_density_ply(tmp_path, binary):
    density = _oriented()
    got = io.read_ply(io.export_density_ply(tmp_path / "d.ply", density, binary=binary))
    assert list(got) == ["x", "y", "z", "nx", "ny", "nz", "weight"]
    np.testing.assert_array_equal(got["weight"], density.weights_.astype(np.float32))
    np.testing.assert_array_equal(got["y"], density.positions_[:, 1])
    with pytest.raises(InputError, match=r"oriented-point densities"):
        io.export_density_ply(tmp_path / "p.ply", _poses())


def test_export_ply_bad_input(tmp_path):
    with pytest.raises(InputError, match=r"positions with shape \(n, 3\), got \(4, 2\)"):
        io.export_ply(tmp_path / "p.ply", np.zeros((4, 2)))
    with pytest.raises(InputError, match=r"Expected 4 directions, one per position, got 3"):
        io.export_ply(tmp_path / "p.ply", np.zeros((4, 3)), np.ones((3, 3)))
    with pytest.raises(InputError, match=r"finite positions"):
        io.export_ply(tmp_path / "p.ply", np.full((4, 3), np.nan))
    with pytest.raises(InputError, match=r"scalar 'w' with shape \(4,\), got \(5,\)"):
        io.export_ply(tmp_path / "p.ply", np.zeros((4, 3)), scalars={"w": np.ones(5)})
    with pytest.raises(InputError, match=r"'nx' is taken"):
        io.export_ply(
            tmp_path / "p.ply", np.zeros((4, 3)), np.ones((4, 3)), scalars={"nx": [0] * 4}
        )
    with pytest.raises(InputError, match=r"scalar name of letters"):
        io.export_ply(tmp_path / "p.ply", np.zeros((4, 3)), scalars={"my weight": np.ones(4)})
    assert list(tmp_path.iterdir()) == []


def _ply(body: bytes, fmt: str = "ascii", extra: str = "") -> bytes:
    header = f"ply\nformat {fmt} 1.0\nelement vertex 2\nproperty float x\n{extra}end_header\n"
    return header.encode() + body


@pytest.mark.parametrize(
    ("data", "match"),
    [
        (b"solid cube\n", "is not a PLY file"),
        (_ply(b"", "binary_big_endian"), r"0 bytes of vertex data, expected 8"),
        (
            _ply(b"1\n2\n", extra="element face 1\nproperty list uchar int vertex_indices\n"),
            r"ends inside face row 0 of 1",
        ),
        (_ply(b"1\n2\n", extra="property list uchar int idx\n"), r"no lists"),
        (_ply(b"1\n2\n", extra="property float x\n"), "property 'x' appears twice"),
        (_ply(b"1\n"), "1 values of vertex data, expected 2"),
        (_ply(b"1\nfoo\n"), "not a number"),
        (_ply(b"\x00\x00\x80\x3f", "binary_little_endian"), "4 bytes of vertex data, expected 8"),
        (b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\n", "'end_header' line"),
    ],
)
def test_read_ply_bad_files(tmp_path, data, match):
    path = tmp_path / "bad.ply"
    path.write_bytes(data)
    with pytest.raises(FileFormatError, match=match):
        io.read_ply(path)


def test_write_bytes_atomic_writes_whole_files_or_nothing(tmp_path):
    from edgeparts.io.files import write_bytes_atomic

    target = tmp_path / "preview.png"
    assert write_bytes_atomic(target, b"\x89PNG data") == target
    assert target.read_bytes() == b"\x89PNG data"
    with pytest.raises(InputError, match="Cannot write"):
        write_bytes_atomic(tmp_path / "missing" / "x.png", b"data")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["preview.png"]


# ------------------------------------------------------------------------ load_visual


def test_load_visual_reads_a_model_a_density_and_a_ply(tmp_path):
    from edgeparts.models import ObjectModel

    like = _oriented(symmetry="directed")
    model = ObjectModel("cup", like, frame="cup_link")
    density, frame = io.load_visual(io.save_model(tmp_path / "m.npz", model))
    assert frame == "cup_link"
    np.testing.assert_array_equal(density.positions_, like.positions_)
    density, frame = io.load_visual(io.save_density(tmp_path / "d.npz", like))
    assert frame == "object"
    np.testing.assert_array_equal(density.directions_, like.directions_)
    # A PLY of points with (unnormalised) normals, fitted with like's kernel: the same
    # density as fitting the stored (float32) normals directly, whatever their length.
    rng = np.random.default_rng(5)
    p, d, w = rng.normal(scale=0.03, size=(30, 3)), _unit_rows(rng, 30, 3), rng.random(30) + 0.5
    ply = io.export_ply(tmp_path / "o.ply", p, 2.5 * d, scalars={"weight": w})
    density, frame = io.load_visual(ply, like=like)
    assert frame == "object"
    assert len(density) == 30
    assert density.get_params() == like.get_params()
    stored = io.read_ply(ply)
    n = np.column_stack([stored[c] for c in ("nx", "ny", "nz")]).astype(np.float64)
    reference = OrientedPointDensity(0.008, 0.25, symmetry="directed", cutoff=3.5).fit(
        p, n / np.linalg.norm(n, axis=1, keepdims=True), stored["weight"].astype(np.float64)
    )
    qp, qd = rng.normal(scale=0.03, size=(50, 3)), _unit_rows(rng, 50, 3)
    np.testing.assert_allclose(
        density.score_samples(qp, qd), reference.score_samples(qp, qd), rtol=1e-12
    )


def test_load_visual_errors_name_the_file(tmp_path):
    like = _oriented()
    rng = np.random.default_rng(6)
    p, d = rng.normal(size=(4, 3)), _unit_rows(rng, 4, 3)
    points = io.export_ply(tmp_path / "points.ply", p)
    zero = io.export_ply(tmp_path / "zero.ply", p, d * np.array([[1], [0], [1], [1]]))
    poses = io.save_density(tmp_path / "poses.npz", _poses())
    cases = [
        (points, {"like": like}, FileFormatError, r"points\.ply: no nx ny nz vertex properties"),
        (zero, {"like": like}, FileFormatError, r"zero\.ply: 1 points have a zero normal"),
        (zero, {}, InputError, r"zero\.ply: a PLY of points needs like="),
        (poses, {}, FileFormatError, r"poses\.npz holds 'edgeparts\.density' \(a pose density\)"),
    ]
    for path, kwargs, error, match in cases:
        with pytest.raises(error, match=match) as info:
            io.load_visual(path, **kwargs)
        assert "\n" not in str(info.value)


# ------------------------------------------------------------------------ export_density


def test_export_format_names_every_suffix():
    formats = {s: io.export_format(f"a/b{s}") for s in (".txt", ".XML", ".ply", ".csv", ".mcap")}
    assert formats == {
        ".txt": "nuklei-txt",
        ".XML": "nuklei-xml",
        ".ply": "ply",
        ".csv": "csv",
        ".mcap": "ros2-mcap",
    }
    assert io.export_format("grasps.yaml") is None
    assert io.export_format("bag_folder") is None
    assert set(io.EXPORT_FORMATS) == {f.value for f in io.DensityFormat} | {
        f.value for f in io.PoseFormat
    }


def test_export_density_writes_what_each_format_writer_writes(tmp_path):
    oriented, poses = _oriented(), _poses()
    for name, density, reference in (
        ("a.xml", poses, io.export_nuklei_xml),
        ("b.txt", _oriented(weighted=False), io.export_nuklei_txt),
        ("c.ply", oriented, io.export_density_ply),
    ):
        path = io.export_density(tmp_path / name, density)  # the format from the suffix
        assert path.read_bytes() == reference(tmp_path / f"ref_{name}", density).read_bytes()
    mm = io.export_density(tmp_path / "mm.xml", poses, "nuklei-xml", length_unit="mm")
    reference = io.export_nuklei_xml(tmp_path / "r.xml", poses, length_unit="mm")
    assert mm.read_bytes() == reference.read_bytes()
    # A pose density's kernels as poses: its positions, ROS-order quaternions and weights
    # normalised to sum 1, in the frame given.
    csv = io.export_density(tmp_path / "k.csv", poses, frame_id="cup")
    rows = csv.read_text().splitlines()
    assert rows[0].startswith("x,y,z,qx,qy,qz,qw,frame_id,weight")
    values = np.array([[float(v) for v in r.split(",")[:7]] for r in rows[1:]])
    np.testing.assert_allclose(values[:, :3], poses.positions_, **TIGHT)
    np.testing.assert_allclose(values[:, 3:7], poses.quaternions_[:, [1, 2, 3, 0]], **TIGHT)
    weights = np.array([float(r.split(",")[8]) for r in rows[1:]])
    np.testing.assert_allclose(weights, poses.weights_ / poses.weights_.sum(), rtol=1e-15)
    assert {r.split(",")[7] for r in rows[1:]} == {"cup"}


@pytest.mark.parametrize(
    ("name", "density", "fmt", "match"),
    [
        ("p.ply", "poses", None, r"oriented points for PLY export, got a pose density"),
        ("o.csv", "oriented", None, r"pose density for csv, got oriented points"),
        ("o.x", "oriented", None, r"Cannot tell the format of .*o\.x from its suffix"),
        ("o.x", "oriented", "obj", r"Unknown export format 'obj'; valid formats are nuklei-txt"),
    ],
)
def test_export_density_errors(tmp_path, name, density, fmt, match):
    density = _poses() if density == "poses" else _oriented()
    with pytest.raises(InputError, match=match):
        io.export_density(tmp_path / name, density, fmt)
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------ images


def test_images_round_trip_through_png(tmp_path):
    import cv2

    rng = np.random.default_rng(8)
    bgr = rng.integers(0, 256, (5, 7, 3), dtype=np.uint8)
    grey16 = rng.integers(0, 65536, (5, 7), dtype=np.uint16)
    for image in (bgr, grey16):
        data = io.encode_png(image)
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
        np.testing.assert_array_equal(
            cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED), image
        )
        path = tmp_path / f"{image.dtype}.png"
        path.write_bytes(data)
        back = io.read_image(path)
        assert back.dtype == image.dtype
        np.testing.assert_array_equal(back, image)
    # An alpha channel is dropped on reading.
    bgra = np.dstack([bgr, np.full((5, 7), 9, np.uint8)])
    (tmp_path / "a.png").write_bytes(io.encode_png(bgra))
    np.testing.assert_array_equal(io.read_image(tmp_path / "a.png"), bgr)


def test_image_errors_name_the_file_or_the_array(tmp_path):
    (tmp_path / "bad.png").write_bytes(b"not a png")
    with pytest.raises(FileFormatError, match=r"missing\.png: no such left image file"):
        io.read_image(tmp_path / "missing.png", "left image")
    with pytest.raises(FileFormatError, match=r"bad\.png: cannot be read as an image"):
        io.read_image(tmp_path / "bad.png")
    for array in (np.zeros((2, 2), np.float64), np.zeros((2, 2, 2), np.uint8)):
        with pytest.raises(InputError, match=r"Cannot encode the preview as PNG: expected uint8"):
            io.encode_png(array, "preview")


# ------------------------------------------------------------------------ describe_file


def test_describe_file_reads_only_the_header(tmp_path):
    from edgeparts.models import ObjectModel

    density = _oriented(symmetry="directed")
    path = io.save_model(tmp_path / "cup.npz", ObjectModel("cup", density, frame="cup_link"))
    text = io.describe_file(path)
    lines = text.splitlines()
    assert lines[0] == f"{path}:"
    assert lines[1].split() == ["schema", "edgeparts.model", "v1"]
    assert "  name        cup" in lines
    assert "  frame       cup_link" in lines
    assert "  visual      paper h=8.0 mm sigma=0.25 rad directed" in lines
    assert io.describe_file(path, io.read_header(path)) == text
    header = {**io.read_header(path), "version": 2}
    assert "v2 (newer than v1, which this edgeparts reads)" in io.describe_file(path, header)
    saved = io.save_density(tmp_path / "d.npz", _poses())
    assert "  class       PoseDensity" in io.describe_file(saved).splitlines()
    assert set(io.DESCRIBED_SCHEMAS) == {
        io.DENSITY_SCHEMA, io.MODEL_SCHEMA, io.LIBRARY_SCHEMA, io.DICTIONARY_SCHEMA,
        io.GRASPS_SCHEMA,
    }  # fmt: skip
    with pytest.raises(FileFormatError, match=r"holds schema 'x\.y', which this edgeparts does"):
        io.describe_file(path, {"schema": "x.y", "version": 1})
    with pytest.raises(FileFormatError, match=r"its header's 'objects' is not a list"):
        io.describe_file(path, {"schema": io.LIBRARY_SCHEMA, "version": 1, "objects": 3})
