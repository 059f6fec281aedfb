"""edgeparts.models and edgeparts.io.model_files: value objects, bounding spheres, files."""

from __future__ import annotations

import itertools
import json
import zipfile

import numpy as np
import pytest

from edgeparts import io
from edgeparts.datasets.solids import sample_bracket, sample_mug, surface_grasps
from edgeparts.density import BhattacharyyaEstimate, OrientedPointDensity, PoseDensity
from edgeparts.errors import FileFormatError, InputError
from edgeparts.models import (
    ObjectLibrary,
    ObjectModel,
    Part,
    PartDictionary,
    RankedPart,
    bounding_sphere,
)

# ---------------------------------------------------------------------------------------
# Fixtures, built in code


def _visual(positions, normals, **kwargs) -> OrientedPointDensity:
    params = {"symmetry": "directed", **kwargs}
    return OrientedPointDensity(0.004, 0.25, **params).fit(positions, normals)


def _grasps(positions, normals, rng, *, kernel="paper", h=0.01) -> PoseDensity:
    p, q = surface_grasps(positions, normals, rng)
    return PoseDensity(h, 0.3, kernel=kernel).fit(p, q, rng.uniform(0.5, 2.0, len(p)))


def _mug(seed: int = 0, name: str = "mug", **kwargs) -> ObjectModel:
    rng = np.random.default_rng(seed)
    p, n = sample_mug(300, rng)
    return ObjectModel(
        name,
        _visual(p, n),
        _grasps(p[:40], n[:40], rng),
        failed_grasps=_grasps(p[40:50], n[40:50], rng),
        metadata={"bag": "mug.bag", "seed": seed, "tags": ["real", 1.5]},
        **kwargs,
    )


def _bracket(seed: int = 1, name: str = "bracket") -> ObjectModel:
    rng = np.random.default_rng(seed)
    p, n = sample_bracket(250, rng)
    return ObjectModel(name, _visual(p, n), _grasps(p[:30], n[:30], rng), frame="bracket_link")


def _novel(seed: int = 2) -> ObjectModel:
    rng = np.random.default_rng(seed)
    p, n = sample_bracket(100, rng)
    return ObjectModel("novel", _visual(p, n))


def _cut(model: ObjectModel, radius: float = 0.03, k: int = 0) -> Part:
    """A part of ``model``: its points and grasps within ``radius`` of its k-th grasp."""
    assert model.grasps is not None
    centre = model.grasps.positions_[k]
    inside_v = np.linalg.norm(model.visual.positions_ - centre, axis=1) <= radius
    inside_g = np.linalg.norm(model.grasps.positions_ - centre, axis=1) <= radius
    return Part(
        model.name, centre, radius, model.visual.subset(inside_v), model.grasps.subset(inside_g)
    )


def _dictionary() -> PartDictionary:
    mug, bracket = _mug(), _bracket()
    parts = [
        RankedPart(_cut(mug, 0.04), 0.61, 0.02, {"bracket": (0.61, 0.02)}, 12),
        RankedPart(
            _cut(bracket, 0.04, k=5), 0.4, 0.03, {"mug": BhattacharyyaEstimate(0.4, 0.03, 500)}, 3
        ),
        RankedPart(_cut(mug, 0.035, k=5), 0.4, 0.01, {"bracket": [0.4, 0.01]}, 40),
    ]
    params = {"seed": 7, "n_candidates": 50, "library": ["mug", "bracket"], "n_samples": 500}
    return PartDictionary(parts, 5.0, params)


def _orientations(density):
    return density.quaternions_ if isinstance(density, PoseDensity) else density.directions_


def _assert_same_density(got, want) -> None:
    assert type(got) is type(want)
    assert got.get_params() == want.get_params()
    np.testing.assert_array_equal(got.positions_, want.positions_)
    np.testing.assert_allclose(_orientations(got), _orientations(want), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(got.weights_, want.weights_)


def _assert_same_model(got: ObjectModel, want: ObjectModel) -> None:
    assert (got.name, got.frame) == (want.name, want.frame)
    assert dict(got.metadata) == dict(want.metadata)
    _assert_same_density(got.visual, want.visual)
    for name in ("grasps", "failed_grasps"):
        if getattr(want, name) is None:
            assert getattr(got, name) is None
        else:
            _assert_same_density(getattr(got, name), getattr(want, name))


# ---------------------------------------------------------------------------------------
# ObjectModel


def test_object_model_counts_and_properties():
    model = _mug()
    assert (model.n_points, model.n_grasps, model.n_failed_grasps) == (300, 40, 10)
    assert model.frame == "object"
    centre, radius = model.bounding_sphere
    assert model.diameter == pytest.approx(2 * radius)
    # The mug: radius 40 mm, height 100 mm, handle reaching 25 + 6 mm beyond the wall.
    assert 0.05 < radius < 0.08
    assert centre.shape == (3,)
    assert not centre.flags.writeable
    novel = _novel()
    assert novel.grasps is None
    assert (novel.n_grasps, novel.n_failed_grasps) == (0, 0)


def test_with_name_keeps_everything_else():
    model = _mug()
    renamed = model.with_name("cup")
    assert renamed.name == "cup"
    assert renamed.visual is model.visual
    assert renamed.grasps is model.grasps
    assert dict(renamed.metadata) == dict(model.metadata)
    with pytest.raises(InputError, match=r"ObjectModel\.name"):
        model.with_name("")


def test_metadata_is_a_read_only_deep_copy():
    tags = ["a", {"b": 1}]
    source = {"tags": tags, "seed": np.int64(4), "scale": np.float32(0.5), "ok": np.bool_(True)}
    model = ObjectModel("m", _mug().visual, metadata=source)
    tags.append("changed")
    assert model.metadata["tags"] == ["a", {"b": 1}]
    assert type(model.metadata["seed"]) is int
    assert type(model.metadata["ok"]) is bool
    assert json.loads(json.dumps(dict(model.metadata))) == dict(model.metadata)
    with pytest.raises(TypeError):
        model.metadata["seed"] = 5  # type: ignore[index]


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"name": ""}, r"Expected ObjectModel\.name to be a non-empty printable string.*''"),
        ({"name": " mug"}, r"ObjectModel\.name.*' mug'"),
        ({"name": 3}, r"ObjectModel\.name.*got 3"),
        ({"frame": "a\nb"}, r"ObjectModel\.frame"),
        ({"visual": None}, r"ObjectModel\.visual to be a OrientedPointDensity, got NoneType"),
        ({"visual": "points"}, r"ObjectModel\.visual.*got str"),
        ({"visual": OrientedPointDensity(0.01, 0.2)}, r"ObjectModel\.visual .* is not fitted"),
        ({"grasps": PoseDensity(0.01, 0.2)}, r"ObjectModel\.grasps .* is not fitted"),
        ({"grasps": "grasps"}, r"ObjectModel\.grasps to be a PoseDensity, got str"),
        ({"failed_grasps": 1}, r"ObjectModel\.failed_grasps to be a PoseDensity"),
        ({"metadata": [1, 2]}, r"ObjectModel\.metadata to be a dict of JSON values, got list"),
        ({"metadata": {"x": float("nan")}}, r"ObjectModel\.metadata\['x'\] is nan.*no NaN"),
        ({"metadata": {"x": np.zeros(2)}}, r"metadata\['x'\] is a ndarray.*\.tolist\(\)"),
        ({"metadata": {1: "a"}}, r"ObjectModel\.metadata has the key 1; JSON object keys must"),
        ({"metadata": {"a": [{"b": {3}}]}}, r"metadata\['a'\]\[0\]\['b'\] is a set"),
    ],
)
def test_object_model_validation(changes, match):
    model = _mug()
    fields = {"name": "mug", "visual": model.visual, "grasps": model.grasps, **changes}
    with pytest.raises(InputError, match=match):
        ObjectModel(**fields)


def test_visual_must_be_oriented_points_and_grasps_poses():
    model = _mug()
    with pytest.raises(InputError, match=r"visual to be a OrientedPointDensity, got PoseDensity"):
        ObjectModel("m", model.grasps)  # type: ignore[arg-type]
    with pytest.raises(InputError, match=r"grasps to be a PoseDensity, got OrientedPoint"):
        ObjectModel("m", model.visual, model.visual)  # type: ignore[arg-type]


def test_object_model_is_frozen():
    model = _mug()
    with pytest.raises(AttributeError):
        model.name = "other"  # type: ignore[misc]


# ---------------------------------------------------------------------------------------
# Bounding sphere against a brute-force reference


def _reference_sphere(points: np.ndarray) -> float:
    """The exact smallest enclosing radius: the smallest enclosing circumsphere of any
    1-4 points (the support of the minimum ball has at most 4 points), O(n^5)."""
    best = np.inf
    for size in range(1, 5):
        for subset in itertools.combinations(range(len(points)), size):
            q = points[list(subset)]
            if size == 1:
                centre = q[0]
            else:
                edges = q[1:] - q[0]
                gram = edges @ edges.T
                if np.linalg.matrix_rank(gram, tol=1e-12) < size - 1:
                    continue
                centre = q[0] + np.linalg.solve(2 * gram, np.diag(gram)) @ edges
            radius = np.max(np.linalg.norm(q - centre, axis=1))
            if np.all(np.linalg.norm(points - centre, axis=1) <= radius * (1 + 1e-12)):
                best = min(best, radius)
    return float(best)


@pytest.mark.parametrize("seed", range(8))
def test_bounding_sphere_matches_the_brute_force_reference(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 11))
    points = rng.normal(size=(n, 3)) * rng.uniform(0.01, 1.0, size=3) + rng.normal(size=3)
    centre, radius = bounding_sphere(points)
    assert np.all(np.linalg.norm(points - centre, axis=1) <= radius)
    # The reference is exact; ours is exact up to rounding (see the docstring).
    assert radius == pytest.approx(_reference_sphere(points), rel=1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_bounding_sphere_of_points_on_a_sphere(seed):
    # 2000 points on a sphere of radius 7 cm: the smallest enclosing sphere is that sphere
    # up to the sampling (its radius within 1 %, and not larger than 7 cm).
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(2000, 3))
    points = 0.07 * x / np.linalg.norm(x, axis=1, keepdims=True) + [0.3, -0.2, 1.0]
    centre, radius = bounding_sphere(points)
    assert np.all(np.linalg.norm(points - centre, axis=1) <= radius)
    assert 0.07 * 0.99 <= radius <= 0.07 * (1 + 1e-9)
    np.testing.assert_allclose(centre, [0.3, -0.2, 1.0], atol=0.07 * 0.15)


def test_bounding_sphere_of_a_hemisphere_is_its_great_circle():
    # The hardest case for iterative methods: a flat optimum.
    rng = np.random.default_rng(5)
    x = rng.normal(size=(4000, 3))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    points = x[x[:, 2] > 0]
    _, radius = bounding_sphere(points)
    assert 0.999 <= radius <= 1.0 + 1e-9


@pytest.mark.parametrize("shape", ["cube", "gauss", "mug"])
def test_bounding_sphere_of_large_clouds_is_optimal(shape):
    # Optimality certificate (KKT): a sphere enclosing the points is the smallest one iff
    # its centre is a convex combination of the points on its surface.
    from scipy.optimize import nnls

    rng = np.random.default_rng(3)
    if shape == "cube":
        points = rng.uniform(-1.0, 1.0, size=(50_000, 3))
    elif shape == "gauss":
        points = rng.normal(size=(50_000, 3)) * [0.1, 0.05, 0.02]
    else:
        points = sample_mug(20_000, rng)[0]
    centre, radius = bounding_sphere(points)
    distances = np.linalg.norm(points - centre, axis=1)
    assert np.all(distances <= radius)
    surface = points[distances >= radius * (1 - 1e-9)]
    assert 2 <= len(surface) <= 10
    weights, residual = nnls(np.vstack([surface.T, 1e3 * np.ones(len(surface))]), [*centre, 1e3])
    assert residual < 1e-9 * radius
    assert weights.sum() == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize(
    ("points", "radius"),
    [
        (np.zeros((1, 3)), 0.0),
        (np.ones((6, 3)), 0.0),
        ([[0, 0, 0], [1, 0, 0]], 0.5),
        (np.outer(np.linspace(0, 1, 9), [1, 2, 2]), 1.5),  # collinear
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], np.sqrt(0.5)),  # cocircular square
        (np.stack(np.meshgrid(*[np.linspace(0, 1, 5)] * 3), -1).reshape(-1, 3), np.sqrt(0.75)),
        ([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], np.sqrt(3.0)),  # tetrahedron
    ],
)
def test_bounding_sphere_of_degenerate_clouds(points, radius):
    points = np.asarray(points, dtype=float)
    centre, got = bounding_sphere(points)
    assert got == pytest.approx(radius, rel=1e-9, abs=1e-15)
    assert np.all(np.linalg.norm(points - centre, axis=1) <= got)


def test_bounding_sphere_is_invariant_to_rigid_motion_and_order():
    rng = np.random.default_rng(9)
    points = rng.normal(size=(300, 3)) * [0.05, 0.02, 0.01]
    centre, radius = bounding_sphere(points)
    rotation, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    moved = points @ rotation.T + [2.0, -1.0, 0.5]
    centre2, radius2 = bounding_sphere(moved[rng.permutation(len(moved))])
    assert radius2 == pytest.approx(radius, rel=1e-9)
    np.testing.assert_allclose(centre2, rotation @ centre + [2.0, -1.0, 0.5], atol=1e-9)


@pytest.mark.parametrize(
    ("points", "match"),
    [
        (np.zeros((0, 3)), r"shape \(n, 3\) and n >= 1, got \(0, 3\)"),
        (np.zeros((4, 2)), r"got \(4, 2\)"),
        ([[0, 0, np.nan]], "finite"),
    ],
)
def test_bounding_sphere_refuses_bad_input(points, match):
    with pytest.raises(InputError, match=match):
        bounding_sphere(points)


# ---------------------------------------------------------------------------------------
# ObjectLibrary


def test_library_indexing():
    mug, bracket, novel = _mug(), _bracket(), _novel()
    library = ObjectLibrary([mug, bracket, novel])
    assert len(library) == 3
    assert library.names == ("mug", "bracket", "novel")
    assert list(library) == [mug, bracket, novel]
    assert library[0] is mug
    assert library[-1] is novel
    assert library["bracket"] is bracket
    assert library.index("novel") == 2
    assert "mug" in library
    assert mug in library
    assert "cup" not in library
    assert library[1:].names == ("bracket", "novel")
    assert library.without("bracket").names == ("mug", "novel")
    assert library.names == ("mug", "bracket", "novel")  # unchanged
    assert isinstance(library.models, tuple)
    with pytest.raises(IndexError):
        library[3]
    with pytest.raises(InputError, match=r"No object named 'cup' in the library; its objects "):
        library["cup"]
    with pytest.raises(InputError, match=r"No object named 'cup'"):
        library.without("cup")
    with pytest.raises(InputError, match=r"Index an ObjectLibrary with an int, a name or a slice"):
        library[1.5]  # type: ignore[call-overload]


def test_library_validation():
    mug = _mug()
    with pytest.raises(InputError, match=r"models\[1\] is named 'mug' like models\[0\]"):
        ObjectLibrary([mug, mug.with_name("mug")])
    with pytest.raises(InputError, match=r"models\[1\] to be an ObjectModel, got str"):
        ObjectLibrary([mug, "cup"])  # type: ignore[list-item]
    with pytest.raises(InputError, match=r"sequence of ObjectModel"):
        ObjectLibrary(mug)  # type: ignore[arg-type]
    assert len(ObjectLibrary([])) == 0
    assert len(ObjectLibrary()) == 0
    assert ObjectLibrary(iter([mug])).names == ("mug",)


def test_check_learnable_accepts_a_good_library_with_different_bandwidths():
    mug, bracket = _mug(), _bracket()
    rng = np.random.default_rng(4)
    p, n = sample_mug(100, rng)
    cup = ObjectModel(
        "cup",
        OrientedPointDensity(0.008, 0.4, symmetry="directed").fit(p, n),
        _grasps(p, n, rng, h=0.02),
    )
    library = ObjectLibrary([mug, bracket, cup])
    assert library.check_learnable() is library


def test_check_learnable_refuses_empty_single_and_graspless_libraries():
    with pytest.raises(
        InputError, match=r"The library is empty; give at least two object models\."
    ):
        ObjectLibrary([]).check_learnable()
    with pytest.raises(InputError, match=r"one object \('mug'\).*needs at least 2 objects"):
        ObjectLibrary([_mug()]).check_learnable()
    library = ObjectLibrary([_mug(), _novel()])
    with pytest.raises(
        InputError, match=r"Object 'novel' has no successful grasps; .*without\('novel'\)"
    ):
        library.check_learnable()
    ObjectLibrary([_mug(), _bracket(), _novel()]).without("novel").check_learnable()


def test_check_learnable_refuses_mismatched_kernels():
    mug = _mug()
    rng = np.random.default_rng(6)
    p, n = sample_bracket(100, rng)
    grasps = _grasps(p, n, rng)
    axial = ObjectModel("edges", _visual(p, n, symmetry="axial"), grasps)
    with pytest.raises(
        InputError,
        match=r"Object 'edges' has a visual density with .*'axial'.*share kernel family and symm",
    ):
        ObjectLibrary([mug, axial]).check_learnable()
    nuklei = ObjectModel("nk", _visual(p, n, kernel="nuklei"), grasps)
    with pytest.raises(
        InputError, match=r"Object 'nk' has a visual density with \{'kernel': 'nuklei'"
    ):
        ObjectLibrary([mug, nuklei]).check_learnable()
    other_grasps = ObjectModel("g", _visual(p, n), _grasps(p, n, rng, kernel="nuklei"))
    with pytest.raises(
        InputError,
        match=r"Object 'g' has a grasp density with \{'kernel': 'nuklei'\}.*share kernel family \(",
    ):
        ObjectLibrary([mug, other_grasps]).check_learnable()


# ---------------------------------------------------------------------------------------
# Parts, ranked parts and dictionaries


def test_part_fields():
    mug = _mug()
    part = _cut(mug, 0.03)
    assert part.source == "mug"
    assert part.diameter == pytest.approx(0.06)
    assert not part.centre.flags.writeable
    assert part.n_points == int(
        np.sum(np.linalg.norm(mug.visual.positions_ - part.centre, axis=1) <= 0.03)
    )
    assert 1 <= part.n_grasps <= mug.n_grasps
    with pytest.raises(ValueError, match="read-only"):
        part.centre[0] = 1.0


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"source": ""}, r"Part\.source"),
        (
            {"centre": [0.0, 0.0]},
            r"Part\.centre to be 3 finite numbers \(metres\), got \[0\.0, 0\.0\]",
        ),
        ({"centre": [0.0, np.inf, 0.0]}, r"Part\.centre"),
        ({"centre": "abc"}, r"Part\.centre"),
        ({"radius": 0.0}, r"Part\.radius to be a finite number > 0, got 0\.0"),
        ({"radius": float("nan")}, r"Part\.radius"),
        ({"radius": "1"}, r"Part\.radius"),
        ({"radius": 0.01}, r"Part\.visual has \d+ kernels outside the part's sphere"),
        ({"visual": None}, r"Part\.visual to be a OrientedPointDensity"),
        ({"grasps": None}, r"Part\.grasps to be a PoseDensity"),
    ],
)
def test_part_validation(changes, match):
    part = _cut(_mug(), 0.03)
    fields = {
        "source": part.source,
        "centre": part.centre,
        "radius": part.radius,
        "visual": part.visual,
        "grasps": part.grasps,
        **changes,
    }
    with pytest.raises(InputError, match=match):
        Part(**fields)


def test_part_grasps_must_lie_in_the_sphere():
    mug = _mug()
    part = _cut(mug, 0.03)
    with pytest.raises(InputError, match=r"Part\.grasps has \d+ kernels outside"):
        Part("mug", part.centre, 0.03, part.visual, mug.grasps)  # type: ignore[arg-type]


def test_ranked_part_fields_and_validation():
    part = _cut(_mug(), 0.03)
    ranked = RankedPart(part, 0.5, 0.02, {"bracket": BhattacharyyaEstimate(0.5, 0.02, 100)}, 4)
    assert ranked.per_object == {"bracket": (0.5, 0.02)}
    with pytest.raises(TypeError):
        ranked.per_object["cup"] = (0.1, 0.1)  # type: ignore[index]
    bad = [
        ({"part": "p"}, r"RankedPart\.part to be a Part, got str"),
        ({"generality": -0.1}, r"RankedPart\.generality to be a finite number >= 0, got -0\.1"),
        ({"generality": float("nan")}, r"RankedPart\.generality"),
        ({"stderr": -1}, r"RankedPart\.stderr"),
        ({"per_object": {"mug": (0.5, 0.1)}}, r"scores the part's own source 'mug'"),
        ({"per_object": {"b": (0.5,)}}, r"per_object\['b'\] to be a pair \(f, stderr\)"),
        ({"per_object": {"b": (0.5, -0.1)}}, r"per_object\['b'\]\[1\] \(stderr\)"),
        ({"per_object": [("b", (1, 1))]}, r"per_object to be a dict"),
        ({"index": -1}, r"RankedPart\.index to be an int >= 0, got -1"),
        ({"index": True}, r"RankedPart\.index"),
        ({"index": 1.0}, r"RankedPart\.index"),
    ]
    for changes, match in bad:
        fields = {
            "part": part,
            "generality": 0.5,
            "stderr": 0.02,
            "per_object": {"bracket": (0.5, 0.02)},
            "index": 4,
            **changes,
        }
        with pytest.raises(InputError, match=match):
            RankedPart(**fields)


def test_part_dictionary_fields_and_validation():
    dictionary = _dictionary()
    assert dictionary.k == len(dictionary) == 3
    assert [p.index for p in dictionary] == [12, 3, 40]
    assert dictionary[0].generality == 0.61
    assert dictionary.params["library"] == ["mug", "bracket"]
    with pytest.raises(TypeError):
        dictionary.params["seed"] = 1  # type: ignore[index]
    parts = list(dictionary.parts)
    with pytest.raises(
        InputError,
        match=r"sorted by generality, descending: parts\[1\] has 0\.61 > parts\[0\] 0\.4",
    ):
        PartDictionary([parts[1], parts[0]], 5.0)
    with pytest.raises(InputError, match=r"parts is empty; a dictionary needs at least one part"):
        PartDictionary([], 5.0)
    with pytest.raises(InputError, match=r"parts\[1\] and parts\[0\] are both candidate 12"):
        PartDictionary([parts[0], parts[0]], 5.0)
    with pytest.raises(InputError, match=r"PartDictionary\.c to be a finite number > 0, got 0"):
        PartDictionary(parts, 0)
    with pytest.raises(
        InputError, match=r"PartDictionary\.parts\[0\] to be a RankedPart, got Part"
    ):
        PartDictionary([parts[0].part], 5.0)  # type: ignore[list-item]
    with pytest.raises(InputError, match=r"PartDictionary\.params\['rng'\] is a Generator"):
        PartDictionary(parts, 5.0, {"rng": np.random.default_rng()})


# ---------------------------------------------------------------------------------------
# Files: round trips


@pytest.mark.parametrize("make", [_mug, _bracket, _novel])
def test_model_round_trip(tmp_path, make):
    model = make()
    path = io.save_model(tmp_path / "model.npz", model)
    back = io.load_model(path)
    _assert_same_model(back, model)
    np.testing.assert_allclose(back.bounding_sphere.centre, model.bounding_sphere.centre)
    assert back.diameter == pytest.approx(model.diameter, rel=1e-12)


def test_model_header_carries_units_counts_and_params(tmp_path):
    model = _mug()
    header = io.read_header(io.save_model(tmp_path / "m.npz", model))
    assert header["schema"] == "edgeparts.model"
    assert header["version"] == 1
    assert header["units"] == {"position": "m", "orientation": "rad"}
    assert header["quaternion_order"] == "wxyz"
    assert (header["name"], header["frame"]) == ("mug", "object")
    assert (header["n_points"], header["n_grasps"], header["n_failed_grasps"]) == (300, 40, 10)
    assert header["bounding_sphere"]["radius"] == pytest.approx(model.bounding_sphere.radius)
    assert header["visual"]["params"] == model.visual.get_params()
    assert header["grasps"]["class"] == "PoseDensity"
    assert header["metadata"] == dict(model.metadata)
    with zipfile.ZipFile(tmp_path / "m.npz") as archive:
        names = {info.filename for info in archive.infolist()}
    expected = {"header.npy"} | {
        f"{prefix}_{array}.npy"
        for prefix, orientation in (
            ("visual", "directions"),
            ("grasps", "quaternions"),
            ("failed_grasps", "quaternions"),
        )
        for array in ("positions", orientation, "weights")
    }
    assert names == expected


def test_model_without_grasps_round_trips_none(tmp_path):
    novel = _novel()
    header = io.read_header(io.save_model(tmp_path / "n.npz", novel))
    assert header["grasps"] is None
    assert header["n_grasps"] == 0
    back = io.load_model(tmp_path / "n.npz")
    assert back.grasps is None
    assert back.failed_grasps is None


def test_library_round_trip(tmp_path):
    library = ObjectLibrary([_mug(), _bracket(), _novel()])
    path = io.save_library(tmp_path / "library.npz", library)
    back = io.load_library(path)
    assert back.names == library.names
    for got, want in zip(back, library, strict=True):
        _assert_same_model(got, want)
    header = io.read_header(path)
    assert header["n_objects"] == 3
    assert [o["name"] for o in header["objects"]] == ["mug", "bracket", "novel"]
    _, arrays = io.read_npz(path, "edgeparts.library", 1)
    assert "o0_visual_positions" in arrays
    assert "o2_grasps_positions" not in arrays
    assert len(io.load_library(io.save_library(tmp_path / "empty.npz", ObjectLibrary()))) == 0


def test_dictionary_round_trip(tmp_path):
    dictionary = _dictionary()
    path = io.save_dictionary(tmp_path / "parts.npz", dictionary)
    back = io.load_dictionary(path)
    assert back.c == dictionary.c
    assert dict(back.params) == dict(dictionary.params)
    assert len(back) == len(dictionary)
    for got, want in zip(back, dictionary, strict=True):
        assert (got.index, got.generality, got.stderr) == (want.index, want.generality, want.stderr)
        assert dict(got.per_object) == dict(want.per_object)
        assert got.part.source == want.part.source
        assert got.part.radius == want.part.radius
        np.testing.assert_array_equal(got.part.centre, want.part.centre)
        _assert_same_density(got.part.visual, want.part.visual)
        _assert_same_density(got.part.grasps, want.part.grasps)
    header = io.read_header(path)
    assert header["n_parts"] == 3
    assert [p["n_points"] for p in header["parts"]] == [p.part.n_points for p in dictionary]


def test_savers_refuse_other_objects(tmp_path):
    with pytest.raises(InputError, match=r"Expected model to be a ObjectModel, got ObjectLibrary"):
        io.save_model(tmp_path / "x.npz", ObjectLibrary())  # type: ignore[arg-type]
    with pytest.raises(InputError, match=r"Expected library to be a ObjectLibrary, got list"):
        io.save_library(tmp_path / "x.npz", [_mug()])  # type: ignore[arg-type]
    with pytest.raises(InputError, match=r"Expected dictionary to be a PartDictionary"):
        io.save_dictionary(tmp_path / "x.npz", None)  # type: ignore[arg-type]
    assert not (tmp_path / "x.npz").exists()


# ---------------------------------------------------------------------------------------
# Files: bad files


def _rewrite(path, *, header_changes=None, array_changes=None, drop=()):
    """Rewrite an edgeparts file with header keys and arrays changed, bypassing validation."""
    header = io.read_header(path)
    schema = header["schema"]
    _, arrays = io.read_npz(path, schema, header["version"])
    for key, value in (header_changes or {}).items():
        target = header
        *parents, last = key.split(".")
        for parent in parents:
            target = target[int(parent)] if isinstance(target, list) else target[parent]
        target[int(last) if isinstance(target, list) else last] = value
    arrays.update(array_changes or {})
    for name in drop:
        del arrays[name]
    io.write_npz_atomic(path, arrays, header)
    return path


_LOADERS = {
    "model": (io.save_model, io.load_model, _mug),
    "library": (io.save_library, io.load_library, lambda: ObjectLibrary([_mug(), _novel()])),
    "dictionary": (io.save_dictionary, io.load_dictionary, _dictionary),
}


@pytest.mark.parametrize("kind", sorted(_LOADERS))
def test_truncated_and_corrupt_files(tmp_path, kind):
    save, load, make = _LOADERS[kind]
    path = save(tmp_path / "f.npz", make())
    data = path.read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(FileFormatError, match=r"cut\.npz is not a readable \.npz file"):
        load(tmp_path / "cut.npz")
    (tmp_path / "junk.npz").write_bytes(b"junk" * 100)
    with pytest.raises(FileFormatError, match=r"junk\.npz is not a readable"):
        load(tmp_path / "junk.npz")
    with pytest.raises(FileFormatError, match=r"no such file"):
        load(tmp_path / "absent.npz")


@pytest.mark.parametrize("kind", sorted(_LOADERS))
def test_wrong_schema_and_future_version(tmp_path, kind):
    save, load, make = _LOADERS[kind]
    density_file = io.save_density(tmp_path / "density.npz", _mug().visual)
    with pytest.raises(
        FileFormatError,
        match=rf"density\.npz holds schema 'edgeparts.density', expected 'edgeparts.{kind}'",
    ):
        load(density_file)
    path = _rewrite(save(tmp_path / "future.npz", make()), header_changes={"version": 2})
    with pytest.raises(
        FileFormatError,
        match=rf"future\.npz is edgeparts\.{kind} version 2, newer than version 1 .*upgrade",
    ):
        load(path)


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        (
            {"header_changes": {"units": {"position": "mm", "orientation": "rad"}}},
            "expected metres and radians",
        ),
        ({"header_changes": {"quaternion_order": "xyzw"}}, "quaternion_order 'xyzw'"),
        (
            {"header_changes": {"n_points": 299}},
            r"its header says n_points = 299, but its density holds 300",
        ),
        ({"header_changes": {"n_grasps": 0}}, r"n_grasps = 0, but its density holds 40"),
        (
            {"header_changes": {"n_failed_grasps": -1}},
            r"'n_failed_grasps' in its header is -1, expected an int >= 0",
        ),
        (
            {"header_changes": {"name": ""}},
            r"its header is not a valid ObjectModel: Expected ObjectModel\.name",
        ),
        (
            {"header_changes": {"metadata": [1]}},
            r"'metadata' in its header is a list, expected a JSON object",
        ),
        ({"header_changes": {"visual": None}}, r"has no visual density"),
        (
            {
                "header_changes": {
                    "grasps": {"class": "OrientedPointDensity", "params": {}, "n_kernels": 40}
                }
            },
            r"params lack|expected a PoseDensity",
        ),
        (
            {"header_changes": {"bounding_sphere": {"centre": [0, 0, 0], "radius": 0.001}}},
            r"bounding sphere of its header \(radius 0\.001 m\) does not enclose",
        ),
        (
            {"header_changes": {"bounding_sphere": {"centre": [0, 0], "radius": 1}}},
            r"'centre' in the bounding sphere of its header is \[0, 0\], expected a list of 3",
        ),
        (
            {"header_changes": {"visual.n_kernels": 301}},
            r"'visual_positions' has shape \(300, 3\), expected \(301, 3\)",
        ),
        (
            {"array_changes": {"visual_positions": np.full((300, 3), np.nan)}},
            r"array 'visual_positions' has 900 non-finite values",
        ),
        (
            {"array_changes": {"grasps_quaternions": np.ones((40, 4))}},
            r"40 rows of 'grasps_quaternions' are not unit vectors",
        ),
        ({"array_changes": {"colours": np.zeros(3)}}, r"unexpected arrays \['colours'\]"),
        ({"drop": ["failed_grasps_weights"]}, r"array 'failed_grasps_weights' is missing"),
        ({"header_changes": {"frame": None}}, r"ObjectModel\.frame"),
    ],
)
def test_invalid_model_contents(tmp_path, changes, match):
    path = _rewrite(io.save_model(tmp_path / "m.npz", _mug()), **changes)
    with pytest.raises(FileFormatError, match=match):
        io.load_model(path)


def test_missing_model_header_keys(tmp_path):
    path = io.save_model(tmp_path / "m.npz", _mug())
    for key in ("name", "n_points", "bounding_sphere", "grasps", "units"):
        header = io.read_header(path)
        _, arrays = io.read_npz(path, "edgeparts.model", 1)
        del header[key]
        io.write_npz_atomic(tmp_path / "bad.npz", arrays, header)
        with pytest.raises(FileFormatError, match=rf"bad\.npz: its header has no '{key}'"):
            io.load_model(tmp_path / "bad.npz")


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"header_changes": {"n_objects": 3}}, r"n_objects is 3, but the header lists 2 objects"),
        (
            {"header_changes": {"objects": {"a": 1}}},
            r"'objects' in its header is a dict, expected a JSON list",
        ),
        ({"header_changes": {"objects.1": "novel"}}, r"object 1 is a JSON str, expected an object"),
        (
            {"header_changes": {"objects.1.name": "mug"}},
            r"its library is not a valid ObjectLibrary: .*named 'mug' like models\[0\]",
        ),
        ({"header_changes": {"objects.0.n_grasps": 4}}, r"object 0 says n_grasps = 4"),
        ({"drop": ["o1_visual_directions"]}, r"array 'o1_visual_directions' is missing"),
        (
            {"array_changes": {"o2_visual_positions": np.zeros((3, 3))}},
            r"unexpected arrays \['o2_visual_positions'\]",
        ),
        ({"array_changes": {"o0_grasps_weights": -np.ones(40)}}, r"o0_grasps_weights must be >= 0"),
    ],
)
def test_invalid_library_contents(tmp_path, changes, match):
    library = ObjectLibrary([_mug(), _novel()])
    path = _rewrite(io.save_library(tmp_path / "l.npz", library), **changes)
    with pytest.raises(FileFormatError, match=match):
        io.load_library(path)


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        (
            {"header_changes": {"c": 0}},
            r"its dictionary is not a valid PartDictionary: .*c to be a finite number > 0",
        ),
        ({"header_changes": {"c": "5"}}, r"'c' in its header is '5', expected a finite number"),
        ({"header_changes": {"n_parts": 2}}, r"n_parts is 2, but the header lists 3 parts"),
        ({"header_changes": {"parts.0.generality": 0.1}}, r"sorted by generality"),
        (
            {"header_changes": {"parts.1.radius": 0.001}},
            r"part 1 is not a valid Part: .*outside the part's sphere",
        ),
        (
            {"header_changes": {"parts.1.per_object": {"mug": [0.4]}}},
            r"per_object\['mug'\] of part 1 is \[0\.4\], expected \[f, stderr\]",
        ),
        ({"header_changes": {"parts.2.index": 12}}, r"both candidate 12"),
        ({"header_changes": {"parts.0.n_grasps": 1000}}, r"part 0 says n_grasps = 1000"),
        (
            {"header_changes": {"parts.0.grasps": None, "parts.0.n_grasps": 0}},
            r"part 0 is not a valid Part: Expected Part\.grasps to be a PoseDensity",
        ),
        ({"drop": ["p2_grasps_positions"]}, r"'p2_grasps_positions' is missing"),
    ],
)
def test_invalid_dictionary_contents(tmp_path, changes, match):
    path = _rewrite(io.save_dictionary(tmp_path / "d.npz", _dictionary()), **changes)
    with pytest.raises(FileFormatError, match=match):
        io.load_dictionary(path)


def test_failed_save_keeps_the_old_file(tmp_path):
    path = io.save_model(tmp_path / "m.npz", _mug())
    before = path.read_bytes()
    with pytest.raises(InputError):
        io.save_library(path, "not a library")  # type: ignore[arg-type]
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.npz"]


# ---------------------------------------------------------------------------------------
# load_models


def test_load_models_mixes_model_and_library_files_in_order(tmp_path):
    mug, bracket, novel = _mug(), _bracket(), _novel()
    a = io.save_model(tmp_path / "a.npz", bracket)
    b = io.save_library(tmp_path / "b.npz", ObjectLibrary([mug, novel]))
    c = io.save_model(tmp_path / "c.npz", mug.with_name("cup"))
    library = io.load_models([a, b, str(c)])
    assert library.names == ("bracket", "mug", "novel", "cup")
    _assert_same_model(library["mug"], mug)
    _assert_same_model(library["bracket"], bracket)
    assert io.load_models(a).names == ("bracket",)
    assert len(io.load_models([])) == 0


def test_load_models_refuses_duplicates_and_other_schemas(tmp_path):
    mug = _mug()
    a = io.save_model(tmp_path / "a.npz", mug)
    b = io.save_library(tmp_path / "b.npz", ObjectLibrary([_bracket(), mug]))
    with pytest.raises(InputError, match=r"Object 'mug' is in both .*a\.npz and .*b\.npz"):
        io.load_models([a, b])
    d = io.save_dictionary(tmp_path / "d.npz", _dictionary())
    with pytest.raises(
        FileFormatError,
        match=r"d\.npz holds schema 'edgeparts.dictionary'; expected an object model",
    ):
        io.load_models([a, d])
    (tmp_path / "broken.npz").write_bytes(b"broken")
    with pytest.raises(FileFormatError, match=r"broken\.npz"):
        io.load_models([a, tmp_path / "broken.npz"])
