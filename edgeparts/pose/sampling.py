"""Weighted samples of the powered pose density q(z)^c near its modes (Eq. 7, 12)."""

from __future__ import annotations

import math

import numpy as np

from edgeparts import geometry
from edgeparts.errors import InputError
from edgeparts.pose.scorer import PoseScorer

__all__ = ["powered_pose_samples"]


def powered_pose_samples(
    scorer: PoseScorer,
    modes: np.ndarray,
    *,
    c: float,
    n_samples: int,
    rng: np.random.Generator,
    window: float = 4.0,
    position_std: float | None = None,
    rotation_std: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Weighted samples of q(z)^c restricted to the neighbourhood of its modes.

    The target is q(z)^c on the union of the windows around ``modes``: z within Mahalanobis
    radius ``window`` of a mode, in units of the nominal width of q^c near a mode. q^c has
    polynomial tails at the paper's c = 5 (a copy slid along its own surface still overlaps
    in part), so without the window its integral is dominated by poor alignments far from
    every mode and a finite sample never settles on it; with the window the estimate
    converges as ``n_samples`` grows (the same quantity for every sample size).

    Two-stage adaptive importance sampling: a pilot of at least 256 draws, spread evenly
    over the modes from isotropic Gaussians 1.5 times the nominal width, tells how much of
    q^c lies at each mode and its weighted mean and covariance there (in the mode's local
    coordinates: the rotation vector of ``m^-1 z`` about the model's centroid and the
    remaining translation). The returned ``n_samples`` draws come from the mixture adapted
    to that (each mode's share of the mass, plus a tenth spread evenly; 1.5 times its
    covariance), weighted by ``q^c / proposal``, zero outside the windows.

    Parameters
    ----------
    scorer : PoseScorer
    modes : ndarray of shape (k, 4, 4)
        Model-to-scene poses, e.g. ``AlignmentResult.poses``.
    c : float
        Exponent of Eq. 7 / 12 (> 0).
    n_samples : int
    rng : numpy.random.Generator
    window : float
        Radius of each mode's window in nominal widths (> 0; default 4).
    position_std : float, metres, optional
        Nominal width of q^c in translation; default sqrt(3 (h_scene^2 + h_model^2) / c).
    rotation_std : float, radians, optional
        Default: min(pi / 4, position_std / RMS radius of the model).

    Returns
    -------
    poses : ndarray of shape (n_samples, 4, 4)
    log_weights : ndarray of shape (n_samples,)
        log of ``q^c / proposal``, with the proposal normalised so that weights compare
        across parts (Eq. 12); ``-inf`` outside the windows or where q = 0.
    """
    modes = np.asarray(modes, dtype=np.float64).reshape(-1, 4, 4)
    if not (c > 0 and math.isfinite(c)):
        msg = f"Expected the exponent c > 0, got {c!r}."
        raise InputError(msg)
    if not (window > 0 and math.isfinite(window)):
        msg = f"Expected the window radius > 0, got {window!r}."
        raise InputError(msg)
    pts = scorer.model.positions_
    centre = pts.mean(0)
    # q is roughly Gaussian at a mode, a translation d costing |d|^2 / 3 of squared normal
    # displacement on average against the combined width h_s^2 + h_p^2; q^c is narrower by
    # sqrt(c).
    h2 = scorer.scene.position_bandwidth**2 + scorer.model.position_bandwidth**2
    ps = position_std or math.sqrt(3.0 * h2 / c)
    rs = rotation_std or min(math.pi / 4, ps / max(_rms_radius(pts), 1e-9))
    nominal = np.array([rs, rs, rs, ps, ps, ps])
    frame = _ModeFrame(modes, centre, nominal, window)
    k = len(modes)
    # Pilot: every mode equally, isotropic, 1.5 nominal widths; log q is cheap next to the
    # search, so the pilot is at least _PILOT draws whatever n_samples is.
    pilot = [(j, np.zeros(6), np.diag(1.5 * nominal), 1.0 / k) for j in range(k)]
    poses, log_w, x, which = frame.draw(scorer, c, pilot, max(n_samples, _PILOT), rng)
    if not np.isfinite(log_w).any():
        return poses[:n_samples], log_w[:n_samples]
    w = np.exp(log_w - log_w.max())
    pooled = _weighted_moments(x, w)
    # Adapted mixture: each mode in proportion to the mass of q^c the pilot found there
    # (with a tenth spread evenly, so no mode is dropped), its Gaussian from the pilot's
    # weighted moments about that mode (pooled over modes where it saw too little),
    # widened 1.5 times plus a quarter nominal width in every direction.
    mass = np.bincount(which, weights=w, minlength=k)
    probs = 0.9 * mass / mass.sum() + 0.1 / k
    components = []
    for j in range(k):
        wj = np.where(which == j, w, 0.0)
        ess = wj.sum() ** 2 / max((wj**2).sum(), 1e-300)
        mean, sigma = _weighted_moments(x, wj) if ess >= 12 else pooled
        cov = 2.25 * sigma + np.diag((0.25 * nominal) ** 2)
        components.append((j, mean, np.linalg.cholesky(cov), float(probs[j])))
    poses, log_w, _, _ = frame.draw(scorer, c, components, n_samples, rng)
    return poses, log_w


_PILOT = 256  # fewest pilot draws of powered_pose_samples


def _rms_radius(points: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((points - points.mean(0)) ** 2, axis=1))))


def _weighted_moments(x: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted mean (6,) and covariance (6, 6) of the rows of ``x``."""
    w = w / w.sum()
    mean = w @ x
    d = x - mean
    sigma = (d * w[:, None]).T @ d
    return mean, 0.5 * (sigma + sigma.T)


class _ModeFrame:
    """Draws z = mode_j @ local(x) from a mixture of Gaussians in the modes' local coordinates.

    A component is ``(j, mean (6,), cholesky factor (6, 6), probability)``; local coordinates
    are (rotation vector, translation) about the model's centroid, so the proposal density
    of a pose is the mixture of each component's Gaussian at the pose's coordinates about
    that component's mode.
    """

    def __init__(self, modes: np.ndarray, centre: np.ndarray, nominal: np.ndarray, window: float):
        self.modes, self.centre, self.nominal, self.window = modes, centre, nominal, window
        self.inverse = _invert(modes)

    def local(self, poses: np.ndarray) -> np.ndarray:
        """Local coordinates (n, k, 6) of every pose about every mode."""
        rel = np.einsum("kij,njl->nkil", self.inverse, poses)
        n, k = rel.shape[:2]
        w = geometry.rotvec_from_matrix(rel[..., :3, :3].reshape(-1, 3, 3)).reshape(n, k, 3)
        rot = rel[..., :3, :3]
        v = rel[..., :3, 3] - (self.centre - np.einsum("nkij,j->nki", rot, self.centre))
        return np.concatenate([w, v], axis=-1)

    def draw(
        self,
        scorer: PoseScorer,
        c: float,
        components: list[tuple[int, np.ndarray, np.ndarray, float]],
        n: int,
        rng: np.random.Generator,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Poses, log weights, local coordinates about the drawn mode, and that mode."""
        probs = np.array([comp[3] for comp in components])
        pick = rng.choice(len(components), size=n, p=probs / probs.sum())
        eps = rng.normal(size=(n, 6))
        x = np.empty((n, 6))
        for i, (_, mean, chol, _) in enumerate(components):
            x[pick == i] = mean + eps[pick == i] @ chol.T
        which = np.array([comp[0] for comp in components])[pick]
        poses = self.modes[which] @ _local_transforms(x[:, :3], x[:, 3:], self.centre)
        loc = self.local(poses)  # (n, k, 6)
        log_prop_c = np.empty((n, len(components)))
        for i, (j, mean, chol, p) in enumerate(components):
            sol = np.linalg.solve(chol, (loc[:, j] - mean).T).T
            log_det = 2.0 * np.log(np.diag(chol)).sum()
            log_prop_c[:, i] = (
                math.log(p / probs.sum())
                - 0.5 * np.sum(sol**2, -1)
                - 0.5 * (6 * math.log(2 * math.pi) + log_det)
            )
        top = log_prop_c.max(axis=1)
        log_prop = top + np.log(np.exp(log_prop_c - top[:, None]).sum(axis=1))
        inside = (np.sum((loc / self.nominal) ** 2, -1) <= self.window**2).any(axis=1)
        log_w = np.full(n, -np.inf)
        if inside.any():
            log_w[inside] = c * scorer.log_q(poses[inside]) - log_prop[inside]
        return poses, log_w, x, which


def _invert(t: np.ndarray) -> np.ndarray:
    return geometry.invert_transforms(t)


def _local_transforms(omega: np.ndarray, shift: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Transforms rotating by ``omega`` about ``centre`` then translating by ``shift``."""
    R = geometry.matrix_from_rotvec(omega)
    out = np.tile(np.eye(4), (len(omega), 1, 1))
    out[:, :3, :3] = R
    out[:, :3, 3] = centre - R @ centre + shift
    return out
