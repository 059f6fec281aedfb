"""The pose density q(x) of a part in an object (Eq. 2-4, 6), by Monte Carlo.

The pose density of a model (a part's visual density ``v_p``) in a scene (an object's visual
density ``v_o``) is the SE(3) cross-correlation of Eq. 6,

    q(x) = integral v_p(y - x) v_o(y) dy = E_{z ~ v_p} [ v_o(t_x(z)) ],

the second form because a rigid motion preserves volume. :class:`PoseScorer` estimates it by
Monte Carlo (Eq. 4) with M samples of ``v_p`` drawn once, so that q is a smooth function of
x (common random numbers) and poses are compared on equal terms; :func:`widened` is the
scene density its kernel-centre estimate evaluates.
"""

from __future__ import annotations

import math

import numpy as np

from edgeparts.density import OrientedPointDensity
from edgeparts.errors import InputError
from edgeparts.kernels import Symmetry

__all__ = ["PoseScorer", "widened"]


def _check_visual(density: object, name: str) -> OrientedPointDensity:
    if not isinstance(density, OrientedPointDensity) or not hasattr(density, "n_kernels_"):
        msg = f"Expected {name} to be a fitted OrientedPointDensity, got {type(density).__name__}."
        raise InputError(msg)
    return density


def _check_pair(model: object, scene: object) -> tuple[OrientedPointDensity, OrientedPointDensity]:
    m = _check_visual(model, "the model (part) visual density")
    s = _check_visual(scene, "the scene (object) visual density")
    if Symmetry.parse(m.symmetry) is not Symmetry.parse(s.symmetry):
        msg = (
            f"Cannot align a {Symmetry.parse(m.symmetry).value} density with a "
            f"{Symmetry.parse(s.symmetry).value} one; surface normals and edges do not mix."
        )
        raise InputError(msg)
    return m, s


class PoseScorer:
    """Monte Carlo estimate of the pose density q(x) of Eq. 6.

    ``q(x) = E_{z ~ v_p}[v_o(t_x(z))]``. With ``method="centres"`` (the default) z runs over
    the kernel centres of ``v_p`` (all of them, or a weighted random subset of
    ``n_samples``) and each kernel's own spread is integrated analytically: a Gaussian
    kernel of width h_p averaged over a Gaussian density of width h_o is that density with
    width sqrt(h_o^2 + h_p^2) (and likewise, to first order, for the orientation kernels).
    This Rao-Blackwellised estimate has far less variance than drawing noisy samples, which
    is what lets the handle of a mug decide its roll. ``method="samples"`` is the literal
    Eq. 4: M samples of ``v_p`` evaluated in ``v_o``. For the ``nuklei`` cone the widened
    density is the same width rule applied to cones (an approximation). Either way the
    points are drawn once, so q is a smooth function of x and poses compare on equal terms.

    Parameters
    ----------
    model : OrientedPointDensity
        ``v_p``, the part's (model's) visual density, in the model frame.
    scene : OrientedPointDensity
        ``v_o``, the object's (scene's) visual density, in the scene frame.
    n_samples : int
        Points of ``v_p`` used.
    rng : numpy.random.Generator
    method : {"centres", "samples"}

    Attributes
    ----------
    points, directions : ndarray of shape (M, 3)
        The points of ``v_p`` used (model frame).
    weights : ndarray of shape (M,)
        Their weights, summing to 1.
    target : OrientedPointDensity
        The scene density they are evaluated in.
    """

    def __init__(
        self,
        model: OrientedPointDensity,
        scene: OrientedPointDensity,
        *,
        n_samples: int = 1000,
        rng: np.random.Generator,
        method: str = "centres",
    ) -> None:
        self.model, self.scene = _check_pair(model, scene)
        if (
            isinstance(n_samples, bool)
            or not isinstance(n_samples, int | np.integer)
            or n_samples < 1
        ):
            msg = f"Expected n_samples to be an integer >= 1, got {n_samples!r}."
            raise InputError(msg)
        if method == "samples":
            self.points, self.directions = self.model.sample(int(n_samples), rng=rng)
            self.weights = np.full(len(self.points), 1.0 / len(self.points))
            self.target = self.scene
        elif method == "centres":
            w = self.model.weights_ / self.model.total_weight_
            if self.model.n_kernels_ > n_samples:
                idx = rng.choice(self.model.n_kernels_, size=int(n_samples), replace=False, p=None)
                idx.sort()
                w = w[idx] / w[idx].sum()
            else:
                idx = np.arange(self.model.n_kernels_)
            self.points = self.model.positions_[idx]
            self.directions = self.model.directions_[idx]
            self.weights = w
            self.target = widened(self.scene, self.model)
        else:
            msg = f"Unknown scoring method {method!r}; valid methods are 'centres' and 'samples'."
            raise InputError(msg)
        # Shuffled, so that any prefix is a random subset (see ``max_points``).
        perm = rng.permutation(len(self.points))
        self.points, self.directions = self.points[perm], self.directions[perm]
        self.weights = self.weights[perm]

    def log_q(
        self,
        poses: np.ndarray,
        *,
        density: OrientedPointDensity | None = None,
        max_points: int | None = None,
    ) -> np.ndarray:
        """log q(x) for each model-to-scene pose.

        Parameters
        ----------
        poses : ndarray of shape (k, 4, 4)
            Model-to-scene rigid transforms.
        density : OrientedPointDensity, optional
            Evaluate against this scene density instead of ``target``.
        max_points : int, optional
            Use only this many of the points (a random subset), for a quick estimate.

        Returns
        -------
        ndarray of shape (k,)
            log q, in log(1 / (m^3 sr)); ``-inf`` where the part overlaps nothing.
        """
        t = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
        target = self.target if density is None else density
        m = len(self.points) if max_points is None else min(max_points, len(self.points))
        pts, dirs, wts = (
            self.points[:m],
            self.directions[:m],
            self.weights[:m] / self.weights[:m].sum(),
        )
        moved_p = np.einsum("kij,nj->kni", t[:, :3, :3], pts) + t[:, None, :3, 3]
        moved_d = np.einsum("kij,nj->kni", t[:, :3, :3], dirs)
        logs = target.score_samples(moved_p.reshape(-1, 3), moved_d.reshape(-1, 3)).reshape(
            len(t), m
        )
        top = logs.max(axis=1)
        finite = np.isfinite(top)
        out = np.full(len(t), -np.inf)
        if finite.any():
            # An elementwise sum, not a BLAS matrix product: BLAS sums in an order that depends
            # on its thread count, and results must not depend on where a task runs.
            shifted = np.sum(np.exp(logs[finite] - top[finite, None]) * wts, axis=1)
            out[finite] = top[finite] + np.log(shifted)
        return out


def widened(scene: OrientedPointDensity, model: OrientedPointDensity) -> OrientedPointDensity:
    """``scene`` refitted with bandwidths sqrt(h_s^2 + h_m^2), sqrt(sigma_s^2 + sigma_m^2)."""
    h = math.hypot(scene.position_bandwidth, model.position_bandwidth)
    sigma = min(math.hypot(scene.orientation_bandwidth, model.orientation_bandwidth), math.pi)
    return OrientedPointDensity(
        h, sigma, kernel=scene.kernel, symmetry=scene.symmetry, cutoff=scene.cutoff
    ).fit(scene.positions_, scene.directions_, scene.weights_)
