"""Kernel families of the densities: their formulas, normalisers and samplers.

Two families, chosen by :class:`KernelFamily`:

``paper`` (the default)
    The kernels of Detry et al.: an isotropic trivariate Gaussian in position, with standard
    deviation ``h`` per axis, times a von Mises-Fisher kernel in orientation. On S^2
    (directions) the concentration is ``kappa = 1 / sigma^2`` and on S^3 (quaternions)
    ``kappa = 4 / sigma^2``: for small angles both give a tangent-space standard deviation of
    ``sigma`` radians per axis (for rotations: per component of the rotation vector). Axial
    directions (d = -d) and quaternions (q = -q) use the symmetric mixture
    ``(vMF(mu) + vMF(-mu)) / 2``. The Gaussian is truncated at ``cutoff * h`` and renormalised,
    so evaluation, sampling and normalisation all describe exactly the same density (see
    :func:`gaussian_truncation_error` for how far it is from the untruncated Gaussian).

``nuklei``
    The kernels of Nuklei, the authors' C++ library, formula for formula: a cone
    ``max(0, 1 - d / (2 h))`` in position (support ``2 h``) times ``exp(k (|mu . x| - 1))`` in
    orientation, with ``k = 1 / (1 - cos sigma)`` on S^2 and ``k = 1 / (1 - cos(sigma / 2))``
    on S^3. Directed directions drop the absolute value. A cone of width ``h`` has a per-axis
    standard deviation of about ``0.73 h``.

All kernels here have peak value 1 (the *unnormalised* kernels); ``log_normalizer`` gives the
log of their integral over R^3 x S^2 (area 4 pi) or R^3 x S^3 (area 2 pi^2). Orientation
densities are normalised over the whole sphere, counting d and -d (q and -q) separately.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import integrate, special

from edgeparts.errors import Choice, InputError

__all__ = [
    "KernelFamily",
    "Symmetry",
    "check_bandwidths",
    "gaussian_truncation_error",
    "log_normalizer",
    "orientation_concentration",
    "orientation_kernel",
    "position_kernel",
    "sample_orientations",
    "sample_position_offsets",
    "support_radius",
]


class KernelFamily(Choice):
    """Which kernels a density uses (see the module docstring)."""

    PAPER = "paper"
    NUKLEI = "nuklei"

    @classmethod
    def _names(cls) -> tuple[str, str]:
        return ("kernel family", "families")


class Symmetry(Choice):
    """Whether a direction d and its opposite -d are the same point (edges) or not (normals)."""

    DIRECTED = "directed"
    AXIAL = "axial"

    @classmethod
    def _names(cls) -> tuple[str, str]:
        return ("direction symmetry", "values")


def check_bandwidths(
    position_bandwidth: object, orientation_bandwidth: object, cutoff: object
) -> tuple[float, float, float]:
    """Validate bandwidths (metres, radians) and the Gaussian cutoff (in bandwidths).

    Returns
    -------
    (float, float, float)
        The three values as floats.
    """
    values = []
    for name, value, upper in (
        ("position_bandwidth", position_bandwidth, math.inf),
        ("orientation_bandwidth", orientation_bandwidth, math.pi),
        ("cutoff", cutoff, math.inf),
    ):
        try:
            v = float(value)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            msg = f"Expected {name} to be a number, got {value!r}."
            raise InputError(msg) from None
        if not (math.isfinite(v) and 0.0 < v <= upper):
            bound = "a finite number > 0" if upper == math.inf else f"in (0, {upper:.4g}]"
            msg = f"Expected {name} {bound}, got {value!r}."
            raise InputError(msg)
        values.append(v)
    if values[2] < 1.0:
        msg = f"Expected cutoff >= 1 (in position bandwidths), got {cutoff!r}."
        raise InputError(msg)
    return values[0], values[1], values[2]


def orientation_concentration(family: KernelFamily, sigma: float, dim: int) -> float:
    """The concentration k of the orientation kernel of bandwidth ``sigma`` radians.

    Parameters
    ----------
    family : KernelFamily
    sigma : float, radians
    dim : int
        3 for directions on S^2, 4 for quaternions on S^3.
    """
    if family is KernelFamily.PAPER:
        return 1.0 / sigma**2 if dim == 3 else 4.0 / sigma**2
    angle = sigma if dim == 3 else sigma / 2.0
    return 1.0 / (1.0 - math.cos(angle))


def support_radius(family: KernelFamily, h: float, cutoff: float) -> float:
    """Radius in metres beyond which the position kernel is zero."""
    return cutoff * h if family is KernelFamily.PAPER else 2.0 * h


def gaussian_truncation_error(cutoff: float) -> float:
    """Probability mass of a 3-D standard Gaussian beyond radius ``cutoff``.

    The truncated, renormalised ``paper`` kernel differs from the untruncated Gaussian by at
    most this much in total variation (mass moved from the tail to the inside), and its
    values inside the support are larger by the factor ``1 / (1 - error)``. At the default
    cutoff 4 the error is 1.1e-3; at 5 it is 1.5e-5.
    """
    c = float(cutoff)
    return float(
        special.erfc(c / math.sqrt(2.0)) + math.sqrt(2.0 / math.pi) * c * math.exp(-c * c / 2.0)
    )


def position_kernel(
    family: KernelFamily, distances: np.ndarray, h: float, cutoff: float
) -> np.ndarray:
    """Peak-1 position kernel at ``distances`` (metres); zero beyond the support."""
    d = np.asarray(distances, dtype=np.float64)
    if family is KernelFamily.PAPER:
        return np.where(d <= cutoff * h, np.exp(-0.5 * (d / h) ** 2), 0.0)
    return np.maximum(0.0, 1.0 - d / (2.0 * h))


def orientation_kernel(
    family: KernelFamily, dots: np.ndarray, kappa: float, *, symmetric: bool
) -> np.ndarray:
    """Peak-1 orientation kernel as a function of ``dots`` = mu . x.

    ``symmetric`` is True for axial directions and for quaternions (x and -x identical).
    """
    t = np.asarray(dots, dtype=np.float64)
    if not symmetric:
        return np.exp(kappa * (t - 1.0))
    a = np.abs(t)
    if family is KernelFamily.NUKLEI:
        return np.exp(kappa * (a - 1.0))
    return (
        np.exp(kappa * (a - 1.0)) * (1.0 + np.exp(-2.0 * kappa * a)) / (1.0 + np.exp(-2.0 * kappa))
    )


def _log_position_integral(family: KernelFamily, h: float, cutoff: float) -> float:
    if family is KernelFamily.PAPER:
        mass = 1.0 - gaussian_truncation_error(cutoff)
        return 1.5 * math.log(2.0 * math.pi * h * h) + math.log(mass)
    return math.log(8.0 * math.pi / 3.0) + 3.0 * math.log(h)


def _log_s2_integral(family: KernelFamily, kappa: float, symmetric: bool) -> float:
    # Integral of exp(k (t - 1)) over S^2 = 2 pi (1 - e^{-2k}) / k.
    log_directed = math.log(2.0 * math.pi) + math.log(-math.expm1(-2.0 * kappa)) - math.log(kappa)
    if not symmetric:
        return log_directed
    if family is KernelFamily.NUKLEI:
        # Integral of exp(k (|t| - 1)) = 4 pi (1 - e^{-k}) / k.
        return math.log(4.0 * math.pi) + math.log(-math.expm1(-kappa)) - math.log(kappa)
    # (exp(k(t-1)) + exp(k(-t-1))) / (1 + e^{-2k}): twice the directed integral over the norm.
    return math.log(2.0) + log_directed - math.log1p(math.exp(-2.0 * kappa))


def _log_s3_integral(family: KernelFamily, kappa: float) -> float:
    if family is KernelFamily.PAPER:
        # Integral of exp(k (t - 1)) over S^3 = 4 pi^2 I_1(k) e^{-k} / k.
        log_directed = (
            math.log(4.0 * math.pi**2) + math.log(special.ive(1, kappa)) - math.log(kappa)
        )
        return math.log(2.0) + log_directed - math.log1p(math.exp(-2.0 * kappa))
    # Integral of exp(k (|t| - 1)) over S^3, with t = cos(theta) and area element
    # 4 pi sin^2(theta) d theta: 8 pi * int_0^{pi/2} sin^2 exp(k (cos - 1)).
    value, _ = integrate.quad(
        lambda th: math.sin(th) ** 2 * math.exp(kappa * (math.cos(th) - 1.0)),
        0.0,
        math.pi / 2.0,
        epsabs=0.0,
        epsrel=1e-12,
        limit=200,
    )
    return math.log(8.0 * math.pi * value)


def log_normalizer(
    family: KernelFamily, h: float, sigma: float, cutoff: float, *, dim: int, symmetric: bool
) -> float:
    """Log of the integral of one peak-1 kernel over R^3 x S^(dim-1).

    Parameters
    ----------
    family : KernelFamily
    h : float, metres
    sigma : float, radians
    cutoff : float
        Gaussian truncation radius in units of ``h`` (``paper`` only).
    dim : int
        3 (directions) or 4 (quaternions).
    symmetric : bool
        Axial directions or quaternions.
    """
    kappa = orientation_concentration(family, sigma, dim)
    log_pos = _log_position_integral(family, h, cutoff)
    if dim == 3:
        return log_pos + _log_s2_integral(family, kappa, symmetric)
    return log_pos + _log_s3_integral(family, kappa)


# -- sampling ---------------------------------------------------------------------------


def sample_position_offsets(
    family: KernelFamily, n: int, h: float, cutoff: float, rng: np.random.Generator
) -> np.ndarray:
    """Offsets (n, 3) in metres drawn from the normalised position kernel."""
    if family is KernelFamily.NUKLEI:
        # Radius density proportional to r^2 (1 - r / 2h): r / 2h ~ Beta(3, 2).
        r = 2.0 * h * rng.beta(3.0, 2.0, size=n)
        u = rng.standard_normal((n, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        return u * r[:, None]
    out = rng.standard_normal((n, 3)) * h
    bad = np.flatnonzero(np.einsum("ij,ij->i", out, out) > (cutoff * h) ** 2)
    while bad.size:
        redo = rng.standard_normal((bad.size, 3)) * h
        out[bad] = redo
        bad = bad[np.einsum("ij,ij->i", redo, redo) > (cutoff * h) ** 2]
    return out


def _wood_cosines(n: int, kappa: float, dim: int, rng: np.random.Generator) -> np.ndarray:
    """Cosines t = mu . x of vMF(kappa) samples on S^(dim-1) (Wood, 1994)."""
    if dim == 3:
        u = rng.random(n)
        # Inverse CDF of exp(k t) on [-1, 1], written to stay finite for large k.
        return 1.0 + np.log(u + (1.0 - u) * np.exp(-2.0 * kappa)) / kappa
    p1 = dim - 1.0
    b = p1 / (2.0 * kappa + math.sqrt(4.0 * kappa * kappa + p1 * p1))
    x0 = (1.0 - b) / (1.0 + b)
    c = kappa * x0 + p1 * math.log(1.0 - x0 * x0)
    out = np.empty(n)
    todo = np.arange(n)
    while todo.size:
        z = rng.beta(p1 / 2.0, p1 / 2.0, size=todo.size)
        w = (1.0 - (1.0 + b) * z) / (1.0 - (1.0 - b) * z)
        u = rng.random(todo.size)
        ok = kappa * w + p1 * np.log(1.0 - x0 * w) - c >= np.log(u)
        out[todo[ok]] = w[ok]
        todo = todo[~ok]
    return out


def sample_orientations(
    family: KernelFamily,
    means: np.ndarray,
    kappa: float,
    *,
    symmetric: bool,
    rng: np.random.Generator,
) -> np.ndarray:
    """Draw one orientation from the normalised kernel centred at each row of ``means``.

    Parameters
    ----------
    family : KernelFamily
    means : ndarray of shape (n, d)
        Unit directions (d = 3) or unit quaternions (d = 4).
    kappa : float
        Concentration from :func:`orientation_concentration`.
    symmetric : bool
        Axial directions or quaternions: the sample's sign is random.
    rng : numpy.random.Generator

    Returns
    -------
    ndarray of shape (n, d)
        Unit vectors.
    """
    n, dim = means.shape
    nuklei_fold = symmetric and family is KernelFamily.NUKLEI
    t = _wood_cosines(n, kappa, dim, rng)
    if nuklei_fold:
        # exp(k (|t| - 1)) restricted to the hemisphere t >= 0 is the vMF cut at t = 0.
        bad = np.flatnonzero(t < 0.0)
        while bad.size:
            t[bad] = _wood_cosines(bad.size, kappa, dim, rng)
            bad = bad[t[bad] < 0.0]
    g = rng.standard_normal((n, dim))
    g -= np.einsum("ij,ij->i", g, means)[:, None] * means
    g /= np.linalg.norm(g, axis=1, keepdims=True)
    s = np.sqrt(np.clip(1.0 - t * t, 0.0, None))
    x = t[:, None] * means + s[:, None] * g
    if symmetric:
        x *= np.where(rng.random(n) < 0.5, -1.0, 1.0)[:, None]
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    return x
