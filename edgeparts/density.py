"""Weighted kernel densities on R^3 x S^2 (oriented points) and R^3 x SO(3) (poses).

The surface and edge densities of the paper (Sec. III-A) are :class:`OrientedPointDensity`;
its grasp densities (Sec. III-C) are :class:`PoseDensity`. Both follow the estimator
protocol: construct with parameters, :meth:`fit` the data (all preparation happens there),
then :meth:`score_samples` (normalised log density), :meth:`evaluate_unnormalized` (weighted
sum of peak-1 kernels, Nuklei's ``evaluationAt``) and :meth:`sample`.

The density of kernels ``(p_i, o_i)`` with weights ``w_i`` is
``f(x) = sum_i w_i K(x; p_i, o_i) / sum_i w_i`` with each kernel ``K`` normalised; see
:mod:`edgeparts.kernels` for the two kernel families and how they are cut off. Evaluation
visits only kernels within the support radius (compiled, see :mod:`edgeparts._engine`) and
is exact for the cut-off kernels.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple, Self

import numpy as np

from edgeparts import _engine, geometry
from edgeparts.errors import InputError
from edgeparts.kernels import (
    KernelFamily,
    Symmetry,
    check_bandwidths,
    log_normalizer,
    orientation_concentration,
    sample_orientations,
    sample_position_offsets,
    support_radius,
)

__all__ = [
    "BhattacharyyaEstimate",
    "OrientedPointDensity",
    "PoseDensity",
    "bhattacharyya",
    "concatenate",
]


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64, copy=True)
    a.flags.writeable = False
    return a


class _KernelDensity:
    """Shared machinery of the two densities; not public."""

    _dim: int  # 3 for directions, 4 for quaternions
    _orientation_name: str
    space: str
    positions_: np.ndarray
    weights_: np.ndarray
    n_kernels_: int
    total_weight_: float

    def __init__(
        self,
        position_bandwidth: float,
        orientation_bandwidth: float,
        *,
        kernel: KernelFamily | str = KernelFamily.PAPER,
        cutoff: float = 4.0,
    ) -> None:
        self.position_bandwidth = position_bandwidth
        self.orientation_bandwidth = orientation_bandwidth
        self.kernel = kernel
        self.cutoff = cutoff

    # -- parameters --------------------------------------------------------------------

    @property
    def _symmetric(self) -> bool:
        return True

    def get_params(self) -> dict[str, Any]:
        """Constructor parameters as JSON-ready values (enums as strings)."""
        h, sigma, cutoff = check_bandwidths(
            self.position_bandwidth, self.orientation_bandwidth, self.cutoff
        )
        return {
            "position_bandwidth": h,
            "orientation_bandwidth": sigma,
            "kernel": KernelFamily.parse(self.kernel).value,
            "cutoff": cutoff,
        }

    def _validate_params(self) -> None:
        h, sigma, cutoff = check_bandwidths(
            self.position_bandwidth, self.orientation_bandwidth, self.cutoff
        )
        self._family = KernelFamily.parse(self.kernel)
        self._h, self._sigma, self._cut = h, sigma, cutoff
        self._kappa = orientation_concentration(self._family, sigma, self._dim)
        self._radius = support_radius(self._family, h, cutoff)
        self._log_norm = log_normalizer(
            self._family, h, sigma, cutoff, dim=self._dim, symmetric=self._symmetric
        )

    def _check_orientations(self, orientations: np.ndarray, name: str) -> np.ndarray:
        if self._dim == 3:
            return geometry.check_directions(orientations, name=name)
        return geometry.check_quaternions(orientations, name=name)

    # -- fitting -----------------------------------------------------------------------

    def _fit(self, positions: Any, orientations: Any, weights: Any) -> Self:
        self._validate_params()
        p = geometry.check_positions(positions, name="positions")
        o = self._check_orientations(orientations, self._orientation_name)
        if len(p) != len(o):
            msg = (
                f"Expected as many {self._orientation_name} as positions, "
                f"got {len(o)} and {len(p)}."
            )
            raise InputError(msg)
        if len(p) == 0:
            msg = "Cannot fit a density to zero points; give at least one."
            raise InputError(msg)
        w = geometry.check_weights(weights, len(p), name="weights")
        self.positions_ = _readonly(p)
        setattr(self, self._orientation_name + "_", _readonly(o))
        self.weights_ = _readonly(w)
        self.n_kernels_ = len(p)
        self.total_weight_ = float(w.sum())
        self._index = _engine.build_index(p, o, w, self._radius)
        return self

    @property
    def _orientations(self) -> np.ndarray:
        return getattr(self, self._orientation_name + "_")

    def _check_fitted(self) -> None:
        if not hasattr(self, "_index"):
            msg = f"This {type(self).__name__} is not fitted yet; call fit() first."
            raise InputError(msg)

    def _check_queries(self, positions: Any, orientations: Any) -> tuple[np.ndarray, np.ndarray]:
        self._check_fitted()
        p = geometry.check_positions(positions, name="query positions")
        o = self._check_orientations(orientations, "query " + self._orientation_name)
        if len(p) != len(o):
            msg = (
                f"Expected as many query {self._orientation_name} as query positions, "
                f"got {len(o)} and {len(p)}."
            )
            raise InputError(msg)
        return p, o

    # -- evaluation --------------------------------------------------------------------

    def _orientation_mode(self) -> int:
        if not self._symmetric:
            return _engine.ORI_EXP
        if self._family is KernelFamily.NUKLEI:
            return _engine.ORI_EXP_ABS
        return _engine.ORI_MIXTURE

    def _sums(self, p: np.ndarray, o: np.ndarray) -> np.ndarray:
        if self._family is KernelFamily.PAPER:
            mode, scale = _engine.POS_GAUSSIAN, 0.5 / self._h**2
        else:
            mode, scale = _engine.POS_CONE, 0.5 / self._h
        return _engine.kernel_sums(
            self._index,
            p,
            o,
            position_kernel=mode,
            position_scale=scale,
            radius=self._radius,
            orientation_kernel=self._orientation_mode(),
            concentration=self._kappa,
        )

    def _evaluate_unnormalized(self, positions: Any, orientations: Any) -> np.ndarray:
        p, o = self._check_queries(positions, orientations)
        return self._sums(p, o)

    def _score_samples(self, positions: Any, orientations: Any) -> np.ndarray:
        p, o = self._check_queries(positions, orientations)
        s = self._sums(p, o)
        with np.errstate(divide="ignore"):
            return np.log(s) - math.log(self.total_weight_) - self._log_norm

    # -- sampling ----------------------------------------------------------------------

    def _sample(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        p, o, _ = self.sample_with_kernels(n, rng=rng)
        return p, o

    def sample_with_kernels(
        self, n: int, *, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Like ``sample``, also returning the index of the kernel each sample came from.

        Returns
        -------
        positions : ndarray of shape (n, 3), metres
        orientations : ndarray of shape (n, 3) or (n, 4)
        kernels : ndarray of shape (n,), int
            Indices into ``positions_``.
        """
        self._check_fitted()
        geometry.check_rng(rng)
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
            msg = f"Expected the number of samples to be an integer >= 0, got {n!r}."
            raise InputError(msg)
        n = int(n)
        idx = rng.choice(self.n_kernels_, size=n, p=self.weights_ / self.total_weight_)
        offsets = sample_position_offsets(self._family, n, self._h, self._cut, rng)
        orientations = sample_orientations(
            self._family,
            self._orientations[idx],
            self._kappa,
            symmetric=self._symmetric,
            rng=rng,
        )
        return self.positions_[idx] + offsets, orientations, idx

    # -- derived densities -------------------------------------------------------------

    def _new(self, positions: np.ndarray, orientations: np.ndarray, weights: np.ndarray) -> Self:
        params = {k: getattr(self, k) for k in self._param_names()}
        return type(self)(**params)._fit(positions, orientations, weights)

    def _param_names(self) -> tuple[str, ...]:
        return ("position_bandwidth", "orientation_bandwidth", "kernel", "cutoff")

    def subset(self, mask: Any) -> Self:
        """A new density of the kernels selected by ``mask``.

        Parameters
        ----------
        mask : ndarray of shape (n,), bool, or integer indices
            Must select at least one kernel.
        """
        self._check_fitted()
        m = np.asarray(mask)
        if m.dtype == bool:
            if m.shape != (self.n_kernels_,):
                msg = f"Expected a boolean mask of shape ({self.n_kernels_},), got {m.shape}."
                raise InputError(msg)
        elif np.issubdtype(m.dtype, np.integer) and m.ndim == 1:
            if m.size and (m.min() < -self.n_kernels_ or m.max() >= self.n_kernels_):
                msg = (
                    f"Kernel indices must lie in [0, {self.n_kernels_}), got {m.min()}..{m.max()}."
                )
                raise InputError(msg)
        else:
            msg = f"Expected a boolean mask or integer indices, got dtype {m.dtype}."
            raise InputError(msg)
        return self._new(self.positions_[m], self._orientations[m], self.weights_[m])

    def __len__(self) -> int:
        self._check_fitted()
        return self.n_kernels_

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={getattr(self, k)!r}" for k in self._param_names())
        fitted = f", n_kernels={self.n_kernels_}" if hasattr(self, "_index") else ""
        return f"{type(self).__name__}({params}{fitted})"


class OrientedPointDensity(_KernelDensity):
    """Weighted KDE on R^3 x S^2: surface points with normals, or edges with directions.

    Parameters
    ----------
    position_bandwidth : float, metres
        ``h``: the Gaussian's per-axis standard deviation (``paper``) or the cone's width,
        support ``2 h`` (``nuklei``).
    orientation_bandwidth : float, radians
        ``sigma`` of the orientation kernel (see :mod:`edgeparts.kernels`).
    kernel : KernelFamily or {"paper", "nuklei"}, default "paper"
    symmetry : Symmetry or {"directed", "axial"}, default "axial"
        ``directed`` for surface normals; ``axial`` for edges, where d and -d are one point.
    cutoff : float, default 4.0
        ``paper`` only: the Gaussian is truncated at ``cutoff * h`` and renormalised.

    Attributes
    ----------
    positions_ : ndarray of shape (n, 3), metres
    directions_ : ndarray of shape (n, 3), unit vectors
    weights_ : ndarray of shape (n,)
    n_kernels_ : int
    total_weight_ : float
    """

    _dim = 3
    _orientation_name = "directions"
    space = "r3xs2"
    directions_: np.ndarray

    def __init__(
        self,
        position_bandwidth: float,
        orientation_bandwidth: float,
        *,
        kernel: KernelFamily | str = KernelFamily.PAPER,
        symmetry: Symmetry | str = Symmetry.AXIAL,
        cutoff: float = 4.0,
    ) -> None:
        super().__init__(position_bandwidth, orientation_bandwidth, kernel=kernel, cutoff=cutoff)
        self.symmetry = symmetry

    @property
    def _symmetric(self) -> bool:
        return Symmetry.parse(self.symmetry) is Symmetry.AXIAL

    def _param_names(self) -> tuple[str, ...]:
        return (*super()._param_names(), "symmetry")

    def get_params(self) -> dict[str, Any]:
        """Constructor parameters as JSON-ready values (enums as strings)."""
        return {**super().get_params(), "symmetry": Symmetry.parse(self.symmetry).value}

    def fit(self, positions: Any, directions: Any, weights: Any = None) -> Self:
        """Place one kernel on each oriented point.

        Parameters
        ----------
        positions : array_like of shape (n, 3), metres
        directions : array_like of shape (n, 3)
            Unit vectors (norms within 1e-6 of 1; they are renormalised).
        weights : array_like of shape (n,), optional
            Non-negative, positive sum; default all ones.

        Returns
        -------
        self
        """
        return self._fit(positions, directions, weights)

    def score_samples(self, positions: Any, directions: Any) -> np.ndarray:
        """Normalised log density at each query.

        Parameters
        ----------
        positions : array_like of shape (m, 3), metres
        directions : array_like of shape (m, 3), unit vectors

        Returns
        -------
        ndarray of shape (m,)
            log f(x), in log(1 / (m^3 sr)); ``-inf`` outside the support.
        """
        return self._score_samples(positions, directions)

    def evaluate_unnormalized(self, positions: Any, directions: Any) -> np.ndarray:
        """Weighted sum of peak-1 kernels, ``sum_i w_i k_i(x)`` (Nuklei's ``evaluationAt``).

        Parameters
        ----------
        positions : array_like of shape (m, 3), metres
        directions : array_like of shape (m, 3), unit vectors

        Returns
        -------
        ndarray of shape (m,)
        """
        return self._evaluate_unnormalized(positions, directions)

    def sample(self, n: int, *, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Draw ``n`` i.i.d. oriented points from the density.

        Returns
        -------
        positions : ndarray of shape (n, 3), metres
        directions : ndarray of shape (n, 3), unit vectors (random sign if axial)
        """
        return self._sample(n, rng)

    def transformed(self, a2b: Any) -> OrientedPointDensity:
        """The density moved by the rigid transform ``a2b`` (data in frame a -> frame b).

        Parameters
        ----------
        a2b : array_like of shape (4, 4)
        """
        self._check_fitted()
        t = geometry.check_transforms(
            np.asarray(a2b, dtype=np.float64).reshape(-1, 4, 4), name="a2b"
        )
        if len(t) != 1:
            msg = f"Expected one transform of shape (4, 4), got {len(t)}."
            raise InputError(msg)
        p, d = geometry.transform_oriented_points(t[0], self.positions_, self.directions_)
        return self._new(p, d, self.weights_)


class PoseDensity(_KernelDensity):
    """Weighted KDE on R^3 x SO(3): gripper poses (grasp densities), with q = -q.

    Parameters
    ----------
    position_bandwidth : float, metres
        ``h``: Gaussian standard deviation (``paper``) or cone width (``nuklei``).
    orientation_bandwidth : float, radians
        ``sigma``: for ``paper`` the per-axis standard deviation of the rotation vector; for
        ``nuklei`` the kernel is ``exp(k(|q_i . q| - 1))``, k = 1 / (1 - cos(sigma / 2)).
    kernel : KernelFamily or {"paper", "nuklei"}, default "paper"
    cutoff : float, default 4.0
        ``paper`` only: Gaussian truncation radius in bandwidths.

    Attributes
    ----------
    positions_ : ndarray of shape (n, 3), metres
    quaternions_ : ndarray of shape (n, 4), unit (w, x, y, z)
    weights_ : ndarray of shape (n,)
    n_kernels_ : int
    total_weight_ : float
    """

    _dim = 4
    _orientation_name = "quaternions"
    space = "se3"
    quaternions_: np.ndarray

    def fit(self, positions: Any, quaternions: Any, weights: Any = None) -> Self:
        """Place one kernel on each pose.

        Parameters
        ----------
        positions : array_like of shape (n, 3), metres
        quaternions : array_like of shape (n, 4)
            Unit quaternions (w, x, y, z).
        weights : array_like of shape (n,), optional

        Returns
        -------
        self
        """
        return self._fit(positions, quaternions, weights)

    def fit_transforms(self, transforms: Any, weights: Any = None) -> Self:
        """Place one kernel on each pose given as a (n, 4, 4) rigid transform."""
        t = geometry.check_transforms(transforms, name="transforms")
        p, q = geometry.pq_from_transform(t)
        return self._fit(p, q, weights)

    def score_samples(self, positions: Any, quaternions: Any) -> np.ndarray:
        """Normalised log density at each query pose.

        Parameters
        ----------
        positions : array_like of shape (m, 3), metres
        quaternions : array_like of shape (m, 4), unit (w, x, y, z)

        Returns
        -------
        ndarray of shape (m,)
            log f(x), normalised over R^3 x S^3; ``-inf`` outside the support.
        """
        return self._score_samples(positions, quaternions)

    def evaluate_unnormalized(self, positions: Any, quaternions: Any) -> np.ndarray:
        """Weighted sum of peak-1 kernels, ``sum_i w_i k_i(x)`` (Nuklei's ``evaluationAt``).

        Returns
        -------
        ndarray of shape (m,)
        """
        return self._evaluate_unnormalized(positions, quaternions)

    def sample(self, n: int, *, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Draw ``n`` i.i.d. poses from the density.

        Returns
        -------
        positions : ndarray of shape (n, 3), metres
        quaternions : ndarray of shape (n, 4), unit (w, x, y, z), random sign
        """
        return self._sample(n, rng)

    def transformed(self, a2b: Any) -> PoseDensity:
        """The density moved by ``a2b``: every pose x becomes ``a2b @ x``.

        Parameters
        ----------
        a2b : array_like of shape (4, 4)
        """
        self._check_fitted()
        t = geometry.check_transforms(
            np.asarray(a2b, dtype=np.float64).reshape(-1, 4, 4), name="a2b"
        )
        if len(t) != 1:
            msg = f"Expected one transform of shape (4, 4), got {len(t)}."
            raise InputError(msg)
        p, q = geometry.transform_poses(t[0], self.positions_, self.quaternions_)
        return self._new(p, q, self.weights_)


Density = OrientedPointDensity | PoseDensity


def concatenate(densities: Sequence[Density]) -> Density:
    """One density holding the kernels of all ``densities``, weights kept as given.

    All densities must be of one class with equal parameters.
    """
    if len(densities) == 0:
        msg = "Cannot concatenate an empty list of densities; give at least one."
        raise InputError(msg)
    first = densities[0]
    for i, d in enumerate(densities):
        if type(d) is not type(first) or d.get_params() != first.get_params():
            msg = (
                f"Density {i} ({d!r}) does not match density 0 ({first!r}); only densities "
                "of one class with equal parameters can be concatenated."
            )
            raise InputError(msg)
        d._check_fitted()
    return first._new(
        np.concatenate([d.positions_ for d in densities]),
        np.concatenate([d._orientations for d in densities]),
        np.concatenate([d.weights_ for d in densities]),
    )


class BhattacharyyaEstimate(NamedTuple):
    """A Monte Carlo estimate of the Bhattacharyya coefficient, in [0, 1] up to noise."""

    coefficient: float
    stderr: float
    n_samples: int


def bhattacharyya(
    h: Density, g: Density, *, n_samples: int = 10_000, rng: np.random.Generator
) -> BhattacharyyaEstimate:
    """Bhattacharyya coefficient of ``h`` and ``g`` by importance sampling from ``g`` (Eq. 10).

    ``BC = integral sqrt(h g) ~ (1/M) sum_l sqrt(h(x_l) / g(x_l))`` with ``x_l ~ g``; the
    standard error is the sample standard deviation over sqrt(M). Both densities are
    evaluated normalised, so their kernels and bandwidths may differ, but they must live on
    the same space (and, for oriented points, have the same symmetry).

    Parameters
    ----------
    h, g : OrientedPointDensity or PoseDensity
    n_samples : int, default 10000
        M, at least 2.
    rng : numpy.random.Generator

    Returns
    -------
    BhattacharyyaEstimate
    """
    if type(h) is not type(g):
        msg = f"Cannot compare a {type(h).__name__} with a {type(g).__name__}."
        raise InputError(msg)
    if isinstance(h, OrientedPointDensity) and h._symmetric != g._symmetric:  # type: ignore[union-attr]
        msg = "Cannot compare an axial with a directed oriented-point density."
        raise InputError(msg)
    if isinstance(n_samples, bool) or not isinstance(n_samples, int | np.integer) or n_samples < 2:
        msg = f"Expected n_samples to be an integer >= 2, got {n_samples!r}."
        raise InputError(msg)
    p, o = g.sample(int(n_samples), rng=rng)
    log_ratio = h.score_samples(p, o) - g.score_samples(p, o)
    ratio = np.exp(0.5 * log_ratio)
    return BhattacharyyaEstimate(
        coefficient=float(ratio.mean()),
        stderr=float(ratio.std(ddof=1) / math.sqrt(len(ratio))),
        n_samples=int(n_samples),
    )
