"""Object models, libraries, parts and part dictionaries: the value objects of Sec. III-IV.

- :class:`ObjectModel` o = (v_o, g_o) (paper Eq. 5): a visual density (surface points with
  normals, or 3D edges) and a grasp density, both in the object's frame.
- :class:`ObjectLibrary` L: the known objects, by position or by name.
- :class:`Part` p = (v_p, g_p) (Sec. IV-A): the visual points and the grasps of one object
  that lie inside a sphere, in that object's frame.
- :class:`RankedPart`: a part with its generality m(p, L) (Eq. 11) and f(p, o) per object.
- :class:`PartDictionary` K (Sec. IV-C): the k best parts and the exponent c of Eq. 7/12.

All are frozen dataclasses validated on construction; a bad field raises
:class:`~edgeparts.errors.InputError` naming the field, the value and what is valid. Arrays
are stored read-only and metadata as a private, read-only copy. The densities are held, not
copied: treat them as read-only once they are part of a model (do not refit them).
Lengths are metres, angles radians. Files: :mod:`edgeparts.io.model_files`.
"""

from __future__ import annotations

import itertools
import math
import numbers
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from functools import cached_property
from types import MappingProxyType
from typing import Any, NamedTuple, overload

import numpy as np

from edgeparts.density import BhattacharyyaEstimate, OrientedPointDensity, PoseDensity
from edgeparts.errors import InputError
from edgeparts.parallel import content_digest

__all__ = [
    "BoundingSphere",
    "ObjectLibrary",
    "ObjectModel",
    "Part",
    "PartDictionary",
    "RankedPart",
    "bounding_sphere",
    "model_digest",
]

# A part's points and grasps must lie within radius * (1 + _CONTAIN_RTOL) + _CONTAIN_ATOL.
_CONTAIN_RTOL = 1e-9
_CONTAIN_ATOL = 1e-12  # metres


# --------------------------------------------------------------------------- validation


def _check_name(value: object, field_name: str) -> str:
    if not isinstance(value, str) or not value or value.strip() != value or not value.isprintable():
        msg = (
            f"Expected {field_name} to be a non-empty printable string without surrounding "
            f"spaces, got {value!r}."
        )
        raise InputError(msg)
    return value


def _is_fitted(density: object) -> bool:
    return hasattr(density, "positions_") and hasattr(density, "weights_")


def _check_density(value: object, cls: type, field_name: str, owner: str) -> None:
    if not isinstance(value, cls):
        msg = f"Expected {owner}.{field_name} to be a {cls.__name__}, got {type(value).__name__}."
        raise InputError(msg)
    if not _is_fitted(value):
        msg = f"{owner}.{field_name} ({value!r}) is not fitted; fit it before building a {owner}."
        raise InputError(msg)


def _check_real(
    value: object, field_name: str, *, minimum: float | None = None, strict: bool = False
) -> float:
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)
    number = float(value) if ok else math.nan  # type: ignore[arg-type]
    in_range = minimum is None or number > minimum or (not strict and number == minimum)
    if math.isfinite(number) and in_range:
        return number
    if minimum is None:
        valid = "a finite number"
    else:
        valid = f"a finite number {'>' if strict else '>='} {minimum:g}"
    msg = f"Expected {field_name} to be {valid}, got {value!r}."
    raise InputError(msg)


def _json_copy(value: Any, where: str) -> Any:
    """A deep copy of ``value`` as plain JSON types, or InputError naming where it fails."""
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        number = float(value)
        if not math.isfinite(number):
            msg = f"{where} is {number!r}; JSON has no NaN or infinity, use None or a number."
            raise InputError(msg)
        return number
    if isinstance(value, Mapping):
        copy: dict[str, Any] = {}
        for key, item in value.items():
            if not isinstance(key, str):
                msg = f"{where} has the key {key!r}; JSON object keys must be strings."
                raise InputError(msg)
            copy[key] = _json_copy(item, f"{where}[{key!r}]")
        return copy
    if isinstance(value, list | tuple):
        return [_json_copy(item, f"{where}[{i}]") for i, item in enumerate(value)]
    hint = " (convert arrays with .tolist())" if isinstance(value, np.ndarray) else ""
    msg = (
        f"{where} is a {type(value).__name__}, which is not JSON{hint}; use None, bool, int, "
        "float, str, lists and dicts with str keys."
    )
    raise InputError(msg)


def _frozen_json(value: object, field_name: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        msg = f"Expected {field_name} to be a dict of JSON values, got {type(value).__name__}."
        raise InputError(msg)
    return MappingProxyType(_json_copy(value, field_name))


def _reduce(obj: Any) -> tuple[Any, tuple[Any, ...]]:
    """Pickle support for the frozen value objects (for worker processes, never files).

    Their read-only mappings (``MappingProxyType``) do not pickle; they are rebuilt from
    plain dicts by the constructor, which re-validates them.
    """
    values = tuple(
        dict(v) if isinstance(v, MappingProxyType) else v
        for v in (getattr(obj, f.name) for f in fields(obj))
    )
    return type(obj), values


def _readonly(array: np.ndarray) -> np.ndarray:
    copy = np.array(array, dtype=np.float64, copy=True)
    copy.flags.writeable = False
    return copy


# --------------------------------------------------------------------------- bounding sphere


class BoundingSphere(NamedTuple):
    """A sphere enclosing a point set: ``centre`` (3,) metres and ``radius`` metres."""

    centre: np.ndarray
    radius: float


# Relative tolerances of bounding_sphere, on squared radii.
_SPHERE_STOP = 1e-9  # stop once no point lies farther than sqrt(1 + this) radii
_SPHERE_FIT = 1e-10  # a candidate sphere must hold its 5 points within this
_SPHERE_RCOND = 1e-12  # smaller singular values make a subset affinely dependent


def _circumsphere(points: np.ndarray) -> tuple[np.ndarray, float, np.ndarray] | None:
    """Centre in aff(points), squared radius and affine weights of the sphere through them.

    ``points`` are 1 to 4 rows; ``None`` if they are affinely dependent.
    """
    if len(points) == 1:
        return points[0].copy(), 0.0, np.ones(1)
    edges = points[1:] - points[0]
    gram = edges @ edges.T
    mu, _, rank, singular = np.linalg.lstsq(2.0 * gram, np.diag(gram), rcond=None)
    if rank < len(edges) or singular[-1] <= _SPHERE_RCOND * singular[0]:
        return None
    centre = points[0] + mu @ edges
    r2 = float(np.max(np.sum((points - centre) ** 2, axis=1)))
    return centre, r2, np.concatenate([[1.0 - mu.sum()], mu])


def _enclosing_with(points: np.ndarray) -> tuple[np.ndarray, float, list[int]] | None:
    """The smallest sphere enclosing ``points`` (at most 5) with the last one on it.

    Returns its centre, squared radius and support (rows with a positive weight), found
    among the circumspheres of the subsets that hold the last row.
    """
    last = len(points) - 1
    best: tuple[np.ndarray, float, list[int]] | None = None
    for size in range(min(3, last) + 1):
        for subset in itertools.combinations(range(last), size):
            rows = [*subset, last]
            found = _circumsphere(points[rows])
            if found is None:
                continue
            centre, r2, weights = found
            if np.any(weights < -_SPHERE_RCOND):
                continue  # the sphere of a smaller subset is smaller
            if np.any(np.sum((points - centre) ** 2, axis=1) > r2 * (1.0 + _SPHERE_FIT)):
                continue
            if best is None or r2 < best[1]:
                best = (centre, r2, [row for row, w in zip(rows, weights, strict=True) if w > 0])
    return best


def bounding_sphere(positions: Any, *, max_iterations: int = 1000) -> BoundingSphere:
    """The smallest sphere enclosing ``positions``, exact up to rounding.

    An iterative support update, like the simplex method (cf. Welzl 1991; Gartner 1999):
    the current sphere is the smallest one enclosing a support S of at most 4 points; the
    point j farthest from its centre is added, and S becomes the support of the smallest
    sphere enclosing S + {j}, found among the <= 15 circumspheres of subsets holding j. The
    radius grows strictly at every step and each sphere is that of a subset, so the loop
    ends, typically within 10 steps; it stops once no point lies farther than
    ``sqrt(1 + 1e-9)`` radii from the centre. Since the sphere of S is never larger than
    the smallest sphere r* of all points, the returned radius -- the largest distance from
    the final centre -- satisfies ``r <= (1 + 5e-10) r*`` up to the rounding of the small
    linear solves (far below 1e-9 unless the support is nearly degenerate). If a
    numerical stall or ``max_iterations`` ends the loop early, the sphere still encloses
    every point, only not tightly.

    Parameters
    ----------
    positions : array_like of shape (n, 3), metres
        At least one point, all finite.
    max_iterations : int, default 1000
        Budget of support updates.

    Returns
    -------
    BoundingSphere
        ``centre`` (3,) metres (read-only) and ``radius`` metres, with
        ``|p_i - centre| <= radius`` for every point (as computed by ``np.linalg.norm``).
    """
    points = np.asarray(positions, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        msg = f"Expected positions with shape (n, 3) and n >= 1, got {points.shape}."
        raise InputError(msg)
    if not np.all(np.isfinite(points)):
        msg = "Expected finite positions, got NaN or infinity."
        raise InputError(msg)
    # Work about the box centre, so that |p - c|^2 = |p|^2 - 2 p.c + |c|^2 is well
    # conditioned.
    origin = 0.5 * (points.min(axis=0) + points.max(axis=0))
    local = points - origin
    squares = np.sum(local**2, axis=1)
    support = [0]
    centre, r2 = local[0].copy(), 0.0
    for _ in range(int(max_iterations)):
        d2 = squares - 2.0 * (local @ centre) + centre @ centre
        j = int(np.argmax(d2))
        if d2[j] <= r2 * (1.0 + _SPHERE_STOP):
            break
        candidates = [*support, j]
        found = _enclosing_with(local[candidates])
        if found is None or found[1] <= r2:
            break  # a numerical stall: keep the current centre
        centre, r2 = found[0], found[1]
        support = [candidates[row] for row in found[2]]
    centre = centre + origin
    radius = float(np.max(np.linalg.norm(points - centre, axis=1)))
    centre.flags.writeable = False
    return BoundingSphere(centre, radius)


# --------------------------------------------------------------------------- object models


@dataclass(frozen=True, eq=False)
class ObjectModel:
    """An object model o = (v_o, g_o) in the object's frame (paper Sec. III-D, Eq. 5).

    Parameters
    ----------
    name : str
        Unique within a library; non-empty, printable, no surrounding spaces.
    visual : OrientedPointDensity
        v_o, fitted: surface points with normals (directed) or 3D edges (axial), metres.
    grasps : PoseDensity, optional
        g_o, fitted: object-relative gripper poses of successful grasps. ``None`` means no
        successful grasps: a novel object known only by its visual model.
    failed_grasps : PoseDensity, optional
        Poses of failed grasp attempts, kept for analysis.
    frame : str, default "object"
        The frame the densities are expressed in (a ROS frame id).
    metadata : mapping of str to JSON values, default {}
        Provenance (source bag, seed, ...); stored as a read-only deep copy.

    Attributes
    ----------
    bounding_sphere : BoundingSphere
        ``(centre (3,), radius)`` of ``visual.positions_``, see :func:`bounding_sphere`.
    diameter : float, metres
    n_points, n_grasps, n_failed_grasps : int
    """

    name: str
    visual: OrientedPointDensity
    grasps: PoseDensity | None = None
    failed_grasps: PoseDensity | None = None
    frame: str = "object"
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _check_name(self.name, "ObjectModel.name")
        _check_density(self.visual, OrientedPointDensity, "visual", "ObjectModel")
        for name in ("grasps", "failed_grasps"):
            if getattr(self, name) is not None:
                _check_density(getattr(self, name), PoseDensity, name, "ObjectModel")
        _check_name(self.frame, "ObjectModel.frame")
        object.__setattr__(self, "metadata", _frozen_json(self.metadata, "ObjectModel.metadata"))

    @cached_property
    def bounding_sphere(self) -> BoundingSphere:
        """The smallest sphere enclosing the visual points, see :func:`bounding_sphere`."""
        return bounding_sphere(self.visual.positions_)

    @property
    def diameter(self) -> float:
        """The bounding sphere's diameter d, metres (Sec. IV-A draws part radii in [0, d])."""
        return 2.0 * self.bounding_sphere.radius

    @property
    def n_points(self) -> int:
        """The number of visual kernels."""
        return int(self.visual.n_kernels_)

    @property
    def n_grasps(self) -> int:
        """The number of successful grasps (0 if ``grasps`` is None)."""
        return 0 if self.grasps is None else int(self.grasps.n_kernels_)

    @property
    def n_failed_grasps(self) -> int:
        """The number of failed grasps (0 if ``failed_grasps`` is None)."""
        return 0 if self.failed_grasps is None else int(self.failed_grasps.n_kernels_)

    def with_name(self, name: str) -> ObjectModel:
        """The same model under another name."""
        return replace(self, name=name)

    def __repr__(self) -> str:
        return (
            f"ObjectModel(name={self.name!r}, frame={self.frame!r}, n_points={self.n_points}, "
            f"n_grasps={self.n_grasps}, n_failed_grasps={self.n_failed_grasps})"
        )


def model_digest(model: ObjectModel) -> str:
    """A sha256 digest of everything in a model that results computed from it depend on.

    Covers the name, the frame and, for each of ``visual``, ``grasps`` and
    ``failed_grasps``, its class, its kernel parameters (``get_params()``: bandwidths,
    kernel, symmetry, cutoff) and its arrays: positions (n, 3) and weights (n,) exactly, and
    directions (n, 3) or quaternions (n, 4) rounded to float32 (a relative precision of
    6e-8, about 1e-7 rad). Fitting renormalises unit vectors, so a model read back from its
    file differs from the model that was saved in the last bit or two of its unit vectors;
    the rounding makes the two digests equal, while any real edit (a point moved, a grasp
    turned by more than about 1e-7 rad) changes the digest. Arrays are hashed by value
    (:func:`edgeparts.parallel.content_digest`), whatever their memory layout.
    ``metadata`` (provenance) is left out. Checkpoints keep the digest in their key
    (:func:`edgeparts.parts.rank_parts`), so that results of other contents are never
    resumed.

    Parameters
    ----------
    model : ObjectModel

    Returns
    -------
    str
        64 hexadecimal digits.

    Raises
    ------
    InputError
        If ``model`` is not an :class:`ObjectModel`.
    """
    if not isinstance(model, ObjectModel):
        msg = f"Expected an ObjectModel to digest, got {type(model).__name__}."
        raise InputError(msg)
    fields: dict[str, Any] = {"name": model.name, "frame": model.frame}
    for role in ("visual", "grasps", "failed_grasps"):
        density = getattr(model, role)
        if density is None:
            fields[role] = None
            continue
        fields[f"{role}.class"] = type(density).__name__
        fields[f"{role}.params"] = density.get_params()
        fields[f"{role}.positions"] = density.positions_
        orientations = "directions" if isinstance(density, OrientedPointDensity) else "quaternions"
        # float32: robust to the renormalisation of every fit (see above).
        unit = np.asarray(getattr(density, orientations + "_"), dtype=np.float32)
        fields[f"{role}.{orientations}"] = unit
        fields[f"{role}.weights"] = density.weights_
    return content_digest(fields)


def _kernel_signature(density: OrientedPointDensity | PoseDensity) -> dict[str, Any]:
    params = density.get_params()
    keys = ("kernel", "symmetry") if isinstance(density, OrientedPointDensity) else ("kernel",)
    return {key: params[key] for key in keys}


@dataclass(frozen=True, eq=False)
class ObjectLibrary:
    """A library L of object models (paper Eq. 5), indexed by position or name.

    Any set of uniquely named models is a valid library, even an empty one;
    :meth:`check_learnable` says whether parts can be learned from it.

    Parameters
    ----------
    models : sequence of ObjectModel
        Stored as a tuple, in the order given; names must be unique.
    """

    models: Sequence[ObjectModel] = ()
    _positions: dict[str, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        models = self.models
        if isinstance(models, str | bytes | Mapping | ObjectModel) or not isinstance(
            models, Iterable
        ):
            msg = f"Expected ObjectLibrary.models to be a sequence of ObjectModel, got {models!r}."
            raise InputError(msg)
        models = tuple(models)
        seen: dict[str, int] = {}
        for i, model in enumerate(models):
            if not isinstance(model, ObjectModel):
                msg = (
                    f"Expected ObjectLibrary.models[{i}] to be an ObjectModel, "
                    f"got {type(model).__name__}."
                )
                raise InputError(msg)
            if model.name in seen:
                msg = (
                    f"ObjectLibrary.models[{i}] is named {model.name!r} like models"
                    f"[{seen[model.name]}]; names must be unique (rename one with with_name())."
                )
                raise InputError(msg)
            seen[model.name] = i
        object.__setattr__(self, "models", models)
        object.__setattr__(self, "_positions", seen)

    @property
    def names(self) -> tuple[str, ...]:
        """The object names, in order."""
        return tuple(model.name for model in self.models)

    def index(self, name: str) -> int:
        """The position of the object called ``name``."""
        positions = self._positions
        if not isinstance(name, str) or name not in positions:
            known = ", ".join(repr(n) for n in self.names) or "none"
            msg = f"No object named {name!r} in the library; its objects are {known}."
            raise InputError(msg)
        return positions[name]

    def without(self, name: str) -> ObjectLibrary:
        """The library minus the object called ``name`` (L' of Eq. 11)."""
        i = self.index(name)
        return ObjectLibrary([model for j, model in enumerate(self.models) if j != i])

    def check_learnable(self) -> ObjectLibrary:
        """Check that parts can be learned from this library, and return it.

        Learning needs at least two objects (a part's generality is measured on the objects
        it was not cut from, Eq. 11), successful grasps on every object, visual densities of
        one kernel family and symmetry, and grasp densities of one kernel family (their
        bandwidths may differ).

        Raises
        ------
        InputError
            Naming the first object that violates one of these.
        """
        if len(self) == 0:
            msg = "The library is empty; give at least two object models."
            raise InputError(msg)
        if len(self) == 1:
            msg = (
                f"The library holds one object ({self.models[0].name!r}); learning parts needs "
                "at least 2 objects, since a part is scored on the objects it was not cut from."
            )
            raise InputError(msg)
        first = self.models[0]
        visual: dict[str, Any] = {}
        grasp: dict[str, Any] = {}
        for i, model in enumerate(self.models):
            if model.grasps is None:
                msg = (
                    f"Object {model.name!r} has no successful grasps; learning needs a grasp "
                    f"density for every object (add its grasps, or leave it out with "
                    f"without({model.name!r}))."
                )
                raise InputError(msg)
            signatures = (
                ("visual", visual, _kernel_signature(model.visual), " and symmetry"),
                ("grasp", grasp, _kernel_signature(model.grasps), ""),
            )
            for what, want, got, also in signatures:
                if i == 0:
                    want.update(got)
                elif got != want:
                    msg = (
                        f"Object {model.name!r} has a {what} density with {got}, but object "
                        f"{first.name!r} has {want}; all {what} densities of a library must "
                        f"share kernel family{also} (bandwidths may differ)."
                    )
                    raise InputError(msg)
        return self

    def __len__(self) -> int:
        return len(self.models)

    def __iter__(self) -> Iterator[ObjectModel]:
        return iter(self.models)

    def __contains__(self, item: object) -> bool:
        if isinstance(item, ObjectModel):
            return any(model is item for model in self.models)
        return isinstance(item, str) and item in self._positions

    @overload
    def __getitem__(self, key: int | str) -> ObjectModel: ...
    @overload
    def __getitem__(self, key: slice) -> ObjectLibrary: ...
    def __getitem__(self, key: int | str | slice) -> ObjectModel | ObjectLibrary:
        if isinstance(key, str):
            return self.models[self.index(key)]
        if isinstance(key, slice):
            return ObjectLibrary(self.models[key])
        if isinstance(key, numbers.Integral) and not isinstance(key, bool):
            return self.models[int(key)]  # IndexError when out of range, like a tuple
        msg = f"Index an ObjectLibrary with an int, a name or a slice, got {key!r}."
        raise InputError(msg)

    def __repr__(self) -> str:
        return f"ObjectLibrary({list(self.names)!r})"


# --------------------------------------------------------------------------- parts


def _check_inside(positions: np.ndarray, centre: np.ndarray, radius: float, what: str) -> None:
    distances = np.linalg.norm(positions - centre, axis=1)
    limit = radius * (1.0 + _CONTAIN_RTOL) + _CONTAIN_ATOL
    outside = np.flatnonzero(distances > limit)
    if outside.size:
        i = int(outside[np.argmax(distances[outside])])
        msg = (
            f"Part.{what} has {outside.size} kernels outside the part's sphere (kernel {i} is "
            f"{distances[i]:.6g} m from the centre, radius {radius:.6g} m); a part holds only "
            "the points and grasps within its sphere (Sec. IV-A)."
        )
        raise InputError(msg)


@dataclass(frozen=True, eq=False)
class Part:
    """A visuomotor part p = (v_p, g_p) cut from object ``source`` (paper Sec. IV-A).

    The visual points and grasp poses of ``source`` that lie within the sphere of
    ``radius`` about ``centre``, in the source object's frame.

    Parameters
    ----------
    source : str
        The name of the object it was cut from.
    centre : array_like of shape (3,), metres
        The sphere centre a (the position of a grasp drawn from g_o); stored read-only.
    radius : float, metres
        r > 0, drawn in [0, d] with d the source's bounding-sphere diameter.
    visual : OrientedPointDensity
        v_p, fitted; every kernel within the sphere.
    grasps : PoseDensity
        g_p, fitted; every kernel position within the sphere.
    """

    source: str
    centre: np.ndarray
    radius: float
    visual: OrientedPointDensity
    grasps: PoseDensity

    def __post_init__(self) -> None:
        _check_name(self.source, "Part.source")
        centre = np.asarray(self.centre, dtype=np.float64) if _is_numeric(self.centre) else None
        if centre is None or centre.shape != (3,) or not np.all(np.isfinite(centre)):
            msg = f"Expected Part.centre to be 3 finite numbers (metres), got {self.centre!r}."
            raise InputError(msg)
        object.__setattr__(self, "centre", _readonly(centre))
        object.__setattr__(
            self, "radius", _check_real(self.radius, "Part.radius", minimum=0.0, strict=True)
        )
        _check_density(self.visual, OrientedPointDensity, "visual", "Part")
        _check_density(self.grasps, PoseDensity, "grasps", "Part")
        _check_inside(self.visual.positions_, self.centre, self.radius, "visual")
        _check_inside(self.grasps.positions_, self.centre, self.radius, "grasps")

    @property
    def diameter(self) -> float:
        """2 r, metres."""
        return 2.0 * self.radius

    @property
    def n_points(self) -> int:
        """The number of visual kernels."""
        return int(self.visual.n_kernels_)

    @property
    def n_grasps(self) -> int:
        """The number of grasp kernels."""
        return int(self.grasps.n_kernels_)

    def __repr__(self) -> str:
        return (
            f"Part(source={self.source!r}, centre={self.centre.tolist()!r}, "
            f"radius={self.radius!r}, n_points={self.n_points}, n_grasps={self.n_grasps})"
        )


def _is_numeric(value: object) -> bool:
    try:
        return np.asarray(value).dtype.kind in "iuf"
    except (TypeError, ValueError):
        return False


def _check_score(value: object, where: str) -> tuple[float, float]:
    if isinstance(value, BhattacharyyaEstimate):
        pair: Any = (value.coefficient, value.stderr)
    else:
        pair = value
    if not isinstance(pair, Sequence) or isinstance(pair, str) or len(pair) != 2:
        msg = f"Expected {where} to be a pair (f, stderr), got {value!r}."
        raise InputError(msg)
    return (
        _check_real(pair[0], f"{where}[0] (f)", minimum=0.0),
        _check_real(pair[1], f"{where}[1] (stderr)", minimum=0.0),
    )


@dataclass(frozen=True, eq=False)
class RankedPart:
    """A candidate part with its generality m(p, L) (paper Eq. 11).

    Parameters
    ----------
    part : Part
    generality : float
        m(p, L) >= 0, the mean of f(p, o) over the objects o other than the part's source.
    stderr : float
        Its Monte Carlo standard error, >= 0.
    per_object : mapping of str to (float, float)
        f(p, o) (Eq. 8-10) and its standard error for each other object o, by name (a
        :class:`~edgeparts.density.BhattacharyyaEstimate` is accepted as a pair); the
        source itself is not allowed. Stored read-only, in the order given.
    index : int
        The candidate's index in the ranking run, >= 0.
    """

    part: Part
    generality: float
    stderr: float
    per_object: Mapping[str, tuple[float, float]]
    index: int

    def __post_init__(self) -> None:
        if not isinstance(self.part, Part):
            msg = f"Expected RankedPart.part to be a Part, got {type(self.part).__name__}."
            raise InputError(msg)
        generality = _check_real(self.generality, "RankedPart.generality", minimum=0.0)
        object.__setattr__(self, "generality", generality)
        stderr = _check_real(self.stderr, "RankedPart.stderr", minimum=0.0)
        object.__setattr__(self, "stderr", stderr)
        if not isinstance(self.per_object, Mapping):
            msg = (
                "Expected RankedPart.per_object to be a dict of object name to (f, stderr), "
                f"got {type(self.per_object).__name__}."
            )
            raise InputError(msg)
        scores: dict[str, tuple[float, float]] = {}
        for name, value in self.per_object.items():
            _check_name(name, "a RankedPart.per_object key")
            if name == self.part.source:
                msg = (
                    f"RankedPart.per_object scores the part's own source {name!r}; generality "
                    "is measured on the other objects only (Eq. 11)."
                )
                raise InputError(msg)
            scores[name] = _check_score(value, f"RankedPart.per_object[{name!r}]")
        object.__setattr__(self, "per_object", MappingProxyType(scores))
        index = self.index
        if not isinstance(index, numbers.Integral) or isinstance(index, bool) or index < 0:
            msg = f"Expected RankedPart.index to be an int >= 0, got {index!r}."
            raise InputError(msg)
        object.__setattr__(self, "index", int(index))

    def __repr__(self) -> str:
        return (
            f"RankedPart(index={self.index}, generality={self.generality:.4g}, "
            f"stderr={self.stderr:.2g}, part={self.part!r})"
        )


@dataclass(frozen=True, eq=False)
class PartDictionary:
    """The dictionary K of the k most general parts (paper Sec. IV-C, Eq. 12).

    Parameters
    ----------
    parts : sequence of RankedPart
        At least one, sorted by generality, descending; candidate indices unique.
    c : float
        The exponent of the pose density in Eq. 7/12, > 0 (the paper uses 5).
    params : mapping of str to JSON values, default {}
        The run's parameters (seed, number of candidates, library names, ...); stored as a
        read-only deep copy.
    """

    parts: Sequence[RankedPart]
    c: float
    params: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        parts = self.parts
        if isinstance(parts, str | bytes | Mapping | RankedPart) or not isinstance(parts, Iterable):
            msg = f"Expected PartDictionary.parts to be a sequence of RankedPart, got {parts!r}."
            raise InputError(msg)
        parts = tuple(parts)
        if not parts:
            msg = "PartDictionary.parts is empty; a dictionary needs at least one part."
            raise InputError(msg)
        seen: dict[int, int] = {}
        for i, part in enumerate(parts):
            if not isinstance(part, RankedPart):
                msg = (
                    f"Expected PartDictionary.parts[{i}] to be a RankedPart, "
                    f"got {type(part).__name__}."
                )
                raise InputError(msg)
            if part.index in seen:
                msg = (
                    f"PartDictionary.parts[{i}] and parts[{seen[part.index]}] are both "
                    f"candidate {part.index}; each candidate may appear once."
                )
                raise InputError(msg)
            seen[part.index] = i
            if i and part.generality > parts[i - 1].generality:
                msg = (
                    f"PartDictionary.parts must be sorted by generality, descending: parts[{i}] "
                    f"has {part.generality:.6g} > parts[{i - 1}] {parts[i - 1].generality:.6g}."
                )
                raise InputError(msg)
        object.__setattr__(self, "parts", parts)
        object.__setattr__(
            self, "c", _check_real(self.c, "PartDictionary.c", minimum=0.0, strict=True)
        )
        object.__setattr__(self, "params", _frozen_json(self.params, "PartDictionary.params"))

    @property
    def k(self) -> int:
        """The number of parts."""
        return len(self.parts)

    def __len__(self) -> int:
        return len(self.parts)

    def __iter__(self) -> Iterator[RankedPart]:
        return iter(self.parts)

    def __getitem__(self, i: int) -> RankedPart:
        return self.parts[i]

    def __repr__(self) -> str:
        return f"PartDictionary(k={self.k}, c={self.c!r}, params={dict(self.params)!r})"


for _cls in (ObjectModel, RankedPart, PartDictionary):
    _cls.__reduce__ = _reduce  # type: ignore[method-assign,assignment]
del _cls
