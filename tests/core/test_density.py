"""Tests of edgeparts.density and edgeparts.kernels.

Reference implementations here are deliberately slow and obvious: a Python double loop over
queries and kernels with the formulas written out again from NOTES.md / the paper.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, stats
from scipy.spatial.transform import Rotation
from scipy.stats import qmc

from edgeparts import geometry
from edgeparts.density import (
    OrientedPointDensity,
    PoseDensity,
    bhattacharyya,
    concatenate,
)
from edgeparts.errors import InputError
from edgeparts.kernels import KernelFamily, gaussian_truncation_error

FAMILIES = ["paper", "nuklei"]


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def random_oriented(rng, n, spread=0.05):
    return rng.normal(scale=spread, size=(n, 3)), unit(rng.normal(size=(n, 3)))


def random_poses(rng, n, spread=0.05):
    return rng.normal(scale=spread, size=(n, 3)), geometry.random_quaternions(n, rng)


def make(space, family, h=0.01, sigma=0.3, symmetry="axial", cutoff=4.0):
    if space == "se3":
        return PoseDensity(h, sigma, kernel=family, cutoff=cutoff)
    return OrientedPointDensity(h, sigma, kernel=family, symmetry=symmetry, cutoff=cutoff)


SPACES = [("r3xs2", "axial"), ("r3xs2", "directed"), ("se3", None)]


def data_for(space, rng, n, spread=0.05):
    return random_poses(rng, n, spread) if space == "se3" else random_oriented(rng, n, spread)


def reference_unnormalized(space, family, symmetry, h, sigma, cutoff, kp, ko, kw, qp, qo):
    """Slow double loop with the kernel formulas written out."""
    out = np.zeros(len(qp))
    for j in range(len(qp)):
        total = 0.0
        for i in range(len(kp)):
            d = math.dist(qp[j], kp[i])
            t = float(np.dot(ko[i], qo[j]))
            symmetric = space == "se3" or symmetry == "axial"
            if family == "nuklei":
                pos = max(0.0, 1.0 - d / (2 * h))
                k = 1 / (1 - math.cos(sigma)) if space == "r3xs2" else 1 / (1 - math.cos(sigma / 2))
                ori = math.exp(k * ((abs(t) if symmetric else t) - 1))
            else:
                pos = math.exp(-0.5 * d * d / h**2) if d <= cutoff * h else 0.0
                k = 1 / sigma**2 if space == "r3xs2" else 4 / sigma**2
                if symmetric:
                    ori = (math.exp(k * (t - 1)) + math.exp(k * (-t - 1))) / (1 + math.exp(-2 * k))
                else:
                    ori = math.exp(k * (t - 1))
            total += kw[i] * pos * ori
        out[j] = total
    return out


@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize(("space", "symmetry"), SPACES)
@pytest.mark.parametrize("spread", [0.03, 50.0])  # 50 m spreads force the sparse cell table
def test_unnormalized_matches_reference_loop(family, space, symmetry, spread):
    rng = np.random.default_rng(1)
    kp, ko = data_for(space, rng, 150, 0.03)
    if spread > 1:
        kp[::2] += spread  # two far-apart clusters: a huge, sparse grid
    kw = rng.uniform(0.2, 2.0, size=len(kp))
    qp = kp[rng.integers(0, len(kp), 60)] + rng.normal(scale=0.01, size=(60, 3))
    qo = ko[rng.integers(0, len(ko), 60)]
    qo = unit(qo + rng.normal(scale=0.2, size=qo.shape))
    h, sigma = 0.012, 0.4
    dens = make(space, family, h, sigma, symmetry or "axial").fit(kp, ko, kw)
    assert dens._index.dense == (spread < 1)
    got = dens.evaluate_unnormalized(qp, qo)
    want = reference_unnormalized(space, family, symmetry, h, sigma, 4.0, kp, ko, kw, qp, qo)
    assert got.shape == (60,)
    assert (want > 0).sum() > 20  # the test exercises real overlaps
    # Nuklei's formulas must be matched to 1e-6 of the peak (a kernel's peak is its weight).
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-6 * kw.max())


@pytest.mark.parametrize("family", FAMILIES)
def test_queries_far_from_kernels_are_zero(family):
    rng = np.random.default_rng(2)
    dens = make("r3xs2", family).fit(*random_oriented(rng, 50, 0.02))
    qp = np.array([[10.0, 0, 0], [-10.0, 0, 0], [0, 0, 1e6], [0.0, 0.0, -1e9]])
    qo = np.tile([0.0, 0.0, 1.0], (4, 1))
    np.testing.assert_array_equal(dens.evaluate_unnormalized(qp, qo), 0.0)
    assert np.all(np.isneginf(dens.score_samples(qp, qo)))


def sobol_sphere(u):
    """Map (m, 2) uniform samples to a uniform distribution on S^2 (equal-area map)."""
    z = 2 * u[:, 0] - 1
    phi = 2 * np.pi * u[:, 1]
    r = np.sqrt(1 - z * z)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def shoemake(u):
    """Map (m, 3) uniform samples to uniform unit quaternions (w, x, y, z)."""
    a, b, c = u.T
    s1, s2 = np.sqrt(1 - a), np.sqrt(a)
    return np.column_stack(
        [
            s2 * np.cos(2 * np.pi * c),
            s1 * np.sin(2 * np.pi * b),
            s1 * np.cos(2 * np.pi * b),
            s2 * np.sin(2 * np.pi * c),
        ]
    )


@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize(("space", "symmetry"), SPACES)
def test_density_integrates_to_one(family, space, symmetry):
    # Scrambled Sobol integration over a box that contains the whole support times the
    # sphere. With 2^18 points the integration error measured over seeds is < 0.6%, so the
    # 2% tolerance cannot flake (and the seed is fixed).
    rng = np.random.default_rng(3)
    h, sigma = 0.02, (0.6 if space == "r3xs2" else 1.2)
    kp, ko = data_for(space, rng, 6, 0.02)
    dens = make(space, family, h, sigma, symmetry or "axial").fit(kp, ko, rng.uniform(1, 3, 6))
    lo, hi = kp.min(0) - 4.2 * h, kp.max(0) + 4.2 * h
    dim = 5 if space == "r3xs2" else 6
    u = qmc.Sobol(dim, scramble=True, seed=4).random_base2(18)
    pos = lo + u[:, :3] * (hi - lo)
    ori = sobol_sphere(u[:, 3:]) if space == "r3xs2" else shoemake(u[:, 3:])
    area = 4 * np.pi if space == "r3xs2" else 2 * np.pi**2
    integral = np.prod(hi - lo) * area * np.exp(dens.score_samples(pos, ori)).mean()
    assert integral == pytest.approx(1.0, rel=0.02)


def test_log_normalizer_s3_nuklei_closed_form():
    # int_{S^3} exp(k(|t|-1)) = 8 pi int_0^1 sqrt(1-t^2) e^{k(t-1)} dt; check by a
    # different quadrature (in t instead of the angle).
    from edgeparts.kernels import log_normalizer

    sigma, h = 0.3, 0.01
    k = 1 / (1 - math.cos(sigma / 2))
    val, _ = integrate.quad(
        lambda t: math.sqrt(1 - t * t) * math.exp(k * (t - 1)),
        0,
        1,
        epsabs=0,
        epsrel=1e-11,
        limit=400,
    )
    want = math.log(8 * math.pi * val) + math.log(8 * math.pi / 3 * h**3)
    got = log_normalizer(KernelFamily.NUKLEI, h, sigma, 4.0, dim=4, symmetric=True)
    assert got == pytest.approx(want, rel=1e-9)


def test_gaussian_truncation_error_matches_chi_distribution():
    for c in (1.0, 2.5, 4.0, 5.0):
        assert gaussian_truncation_error(c) == pytest.approx(stats.chi(3).sf(c), rel=1e-9)


# -- sampling ---------------------------------------------------------------------------


@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize(("space", "symmetry"), SPACES)
def test_single_kernel_samples_follow_the_kernel(family, space, symmetry):
    # One kernel at the origin: position offsets and orientation cosines must follow the
    # kernel's own distributions. KS tests with a fixed seed are deterministic; with 4000
    # samples a wrong sampler (e.g. sigma off by 10%) gives p < 1e-6, a right one p ~ U(0,1).
    rng = np.random.default_rng(5)
    h, sigma = 0.01, 0.35
    mu = unit(np.arange(1.0, 2 + (space == "se3") + 2))
    dens = make(space, family, h, sigma, symmetry or "axial").fit(np.zeros((1, 3)), mu[None])
    p, o = dens.sample(4000, rng=rng)
    assert p.shape == (4000, 3)
    assert o.shape == (4000, len(mu))
    np.testing.assert_allclose(np.linalg.norm(o, axis=1), 1.0, atol=1e-12)
    r = np.linalg.norm(p, axis=1)
    if family == "nuklei":
        radius_cdf = stats.beta(3, 2, scale=2 * h).cdf
    else:
        chi = stats.chi(3, scale=h)
        radius_cdf = lambda x: np.minimum(chi.cdf(x) / chi.cdf(4 * h), 1.0)  # noqa: E731
    assert stats.kstest(r, radius_cdf).pvalue > 1e-3
    t = o @ mu
    symmetric = space == "se3" or symmetry == "axial"
    if symmetric:
        assert 0.3 < np.mean(t > 0) < 0.7  # the sign is random
        t = np.abs(t)
    kappa = dens._kappa
    area = (lambda s: 1.0) if space == "r3xs2" else (lambda s: math.sqrt(max(0.0, 1 - s * s)))
    lower = 0.0 if symmetric else -1.0

    def pdf(s):
        from edgeparts.kernels import orientation_kernel

        kern = orientation_kernel(KernelFamily(family), np.array([s]), kappa, symmetric=symmetric)
        return float(kern[0]) * area(s) * (2.0 if symmetric else 1.0)

    grid = np.linspace(lower, 1.0, 4001)
    dens_t = np.array([pdf(s) for s in grid])
    cdf_vals = np.concatenate([[0.0], np.cumsum((dens_t[1:] + dens_t[:-1]) / 2 * np.diff(grid))])
    cdf_vals /= cdf_vals[-1]
    assert stats.kstest(t, lambda x: np.interp(x, grid, cdf_vals)).pvalue > 1e-3


@pytest.mark.parametrize("space", ["r3xs2", "se3"])
def test_samples_pick_kernels_by_weight(space):
    rng = np.random.default_rng(6)
    kp = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]])
    ko = np.tile([1.0, 0, 0] + ([0.0] if space == "se3" else []), (3, 1))
    dens = make(space, "paper").fit(kp, ko, [1.0, 2.0, 5.0])
    p, _ = dens.sample(8000, rng=rng)
    counts = np.bincount(np.rint(p[:, 0]).astype(int), minlength=3)
    expected = 8000 * np.array([1, 2, 5]) / 8
    # Binomial std is at most sqrt(8000 / 4) = 45: a 5-sigma band.
    np.testing.assert_allclose(counts, expected, atol=5 * 45)


def test_sampling_is_deterministic_for_a_seed():
    kp, ko = random_poses(np.random.default_rng(7), 30)
    dens = PoseDensity(0.01, 0.2).fit(kp, ko)
    a = dens.sample(100, rng=np.random.default_rng(8))
    b = dens.sample(100, rng=np.random.default_rng(8))
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


# -- invariances ------------------------------------------------------------------------


def random_transform(rng):
    return geometry.transform_from_pq(rng.normal(size=(1, 3)), geometry.random_quaternions(1, rng))[
        0
    ]


@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize(("space", "symmetry"), SPACES)
def test_rigid_transform_of_data_and_queries_leaves_density_unchanged(family, space, symmetry):
    rng = np.random.default_rng(9)
    kp, ko = data_for(space, rng, 100, 0.03)
    qp, qo = data_for(space, rng, 50, 0.03)
    dens = make(space, family, symmetry=symmetry or "axial").fit(kp, ko)
    T = random_transform(rng)
    moved = dens.transformed(T)
    if space == "se3":
        tqp, tqo = geometry.transform_poses(T, qp, qo)
    else:
        tqp, tqo = geometry.transform_oriented_points(T, qp, qo)
    np.testing.assert_allclose(moved.score_samples(tqp, tqo), dens.score_samples(qp, qo), rtol=1e-9)
    # Fitting the transformed data directly gives the same density.
    if space == "se3":
        refit = make(space, family).fit(*geometry.transform_poses(T, kp, ko))
    else:
        refit = make(space, family, symmetry=symmetry).fit(
            *geometry.transform_oriented_points(T, kp, ko)
        )
    np.testing.assert_allclose(refit.score_samples(tqp, tqo), dens.score_samples(qp, qo), rtol=1e-9)


@pytest.mark.parametrize("family", FAMILIES)
def test_quaternion_sign_does_not_matter(family):
    rng = np.random.default_rng(10)
    kp, kq = random_poses(rng, 80, 0.03)
    qp, qq = random_poses(rng, 40, 0.03)
    flips = np.where(rng.random(80) < 0.5, -1.0, 1.0)[:, None]
    a = PoseDensity(0.02, 0.5, kernel=family).fit(kp, kq)
    b = PoseDensity(0.02, 0.5, kernel=family).fit(kp, kq * flips)
    np.testing.assert_allclose(a.score_samples(qp, qq), a.score_samples(qp, -qq), rtol=1e-12)
    np.testing.assert_allclose(a.score_samples(qp, qq), b.score_samples(qp, qq), rtol=1e-12)


@pytest.mark.parametrize("family", FAMILIES)
def test_axial_directions_ignore_sign_and_directed_do_not(family):
    rng = np.random.default_rng(11)
    kp, kd = random_oriented(rng, 80, 0.03)
    kd = unit(kd * 0.2 + [0.0, 0.0, 1.0])  # all pointing roughly up: -d is far from every kernel
    qp, qd = kp + 0.002, kd
    axial = OrientedPointDensity(0.01, 0.3, kernel=family, symmetry="axial").fit(kp, kd)
    directed = OrientedPointDensity(0.01, 0.3, kernel=family, symmetry="directed").fit(kp, kd)
    np.testing.assert_allclose(
        axial.score_samples(qp, qd), axial.score_samples(qp, -qd), rtol=1e-12
    )
    assert np.all(directed.score_samples(qp, qd) > directed.score_samples(qp, -qd) + 1.0)


@pytest.mark.parametrize(("space", "symmetry"), SPACES)
def test_weight_scaling(space, symmetry):
    rng = np.random.default_rng(12)
    kp, ko = data_for(space, rng, 60, 0.03)
    qp, qo = data_for(space, rng, 30, 0.03)
    w = rng.uniform(0.1, 1.0, 60)
    a = make(space, "paper", symmetry=symmetry or "axial").fit(kp, ko, w)
    b = make(space, "paper", symmetry=symmetry or "axial").fit(kp, ko, 7.0 * w)
    np.testing.assert_allclose(a.score_samples(qp, qo), b.score_samples(qp, qo), rtol=1e-12)
    np.testing.assert_allclose(
        b.evaluate_unnormalized(qp, qo), 7.0 * a.evaluate_unnormalized(qp, qo), rtol=1e-12
    )


def test_subset_and_concatenate_rebuild_the_density():
    rng = np.random.default_rng(13)
    kp, ko = random_oriented(rng, 100, 0.03)
    qp, qo = random_oriented(rng, 40, 0.03)
    dens = OrientedPointDensity(0.01, 0.3).fit(kp, ko, rng.uniform(0.5, 1, 100))
    mask = rng.random(100) < 0.3
    parts = [dens.subset(mask), dens.subset(~mask)]
    assert len(parts[0]) == mask.sum()
    whole = concatenate(parts)
    np.testing.assert_allclose(whole.score_samples(qp, qo), dens.score_samples(qp, qo), rtol=1e-12)
    idx = dens.subset(np.array([3, 5, 7]))
    np.testing.assert_array_equal(idx.positions_, kp[[3, 5, 7]])


def test_fitted_arrays_are_read_only_copies():
    rng = np.random.default_rng(14)
    kp, ko = random_oriented(rng, 10)
    dens = OrientedPointDensity(0.01, 0.3).fit(kp, ko)
    kp[:] = 0
    assert not np.all(dens.positions_ == 0)
    with pytest.raises(ValueError, match="read-only"):
        dens.positions_[0, 0] = 1.0


# -- Bhattacharyya ----------------------------------------------------------------------


@pytest.mark.parametrize("space", ["r3xs2", "se3"])
def test_bhattacharyya_of_identical_densities_is_one(space):
    rng = np.random.default_rng(15)
    dens = make(space, "paper").fit(*data_for(space, rng, 200))
    est = bhattacharyya(dens, dens, n_samples=2000, rng=rng)
    assert est.coefficient == pytest.approx(1.0, abs=1e-12)
    assert est.stderr == pytest.approx(0.0, abs=1e-12)
    assert est.n_samples == 2000


@pytest.mark.parametrize("space", ["r3xs2", "se3"])
@pytest.mark.parametrize("shift", [0.005, 0.015])
def test_bhattacharyya_of_shifted_gaussians_matches_closed_form(space, shift):
    # Two position Gaussians of std h, same orientation, shifted by delta:
    # BC = exp(-delta^2 / (8 h^2)). Cutoff 8 makes the truncation negligible (1e-14).
    rng = np.random.default_rng(16)
    h = 0.01
    ko = np.array([[0.0, 0, 1] + ([0.0] if space == "se3" else [])])
    ko = unit(ko)
    g = make(space, "paper", h=h, cutoff=8.0).fit(np.zeros((1, 3)), ko)
    hd = make(space, "paper", h=h, cutoff=8.0).fit(np.array([[shift, 0, 0]]), ko)
    est = bhattacharyya(hd, g, n_samples=20000, rng=rng)
    want = math.exp(-(shift**2) / (8 * h**2))
    assert abs(est.coefficient - want) < 3 * est.stderr + 1e-9
    assert est.stderr < 0.02


def test_bhattacharyya_rejects_mismatched_densities():
    rng = np.random.default_rng(17)
    a = OrientedPointDensity(0.01, 0.3).fit(*random_oriented(rng, 5))
    b = PoseDensity(0.01, 0.3).fit(*random_poses(rng, 5))
    c = OrientedPointDensity(0.01, 0.3, symmetry="directed").fit(*random_oriented(rng, 5))
    with pytest.raises(
        InputError, match="Cannot compare a OrientedPointDensity with a PoseDensity"
    ):
        bhattacharyya(a, b, rng=rng)
    with pytest.raises(InputError, match="axial with a directed"):
        bhattacharyya(a, c, rng=rng)
    with pytest.raises(InputError, match="n_samples"):
        bhattacharyya(a, a, n_samples=1, rng=rng)


# -- bad input --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"position_bandwidth": 0.0}, "position_bandwidth"),
        ({"position_bandwidth": -1.0}, "position_bandwidth"),
        ({"position_bandwidth": float("nan")}, "position_bandwidth"),
        ({"orientation_bandwidth": 0.0}, "orientation_bandwidth"),
        ({"orientation_bandwidth": 4.0}, "orientation_bandwidth"),
        ({"orientation_bandwidth": "wide"}, "orientation_bandwidth to be a number"),
        ({"kernel": "gauss"}, "Unknown kernel family 'gauss'"),
        ({"symmetry": "both"}, "Unknown direction symmetry 'both'"),
        ({"cutoff": 0.5}, "cutoff"),
    ],
)
def test_bad_parameters_raise_on_fit(kwargs, match):
    params = {"position_bandwidth": 0.01, "orientation_bandwidth": 0.2, **kwargs}
    dens = OrientedPointDensity(
        params.pop("position_bandwidth"), params.pop("orientation_bandwidth"), **params
    )
    rng = np.random.default_rng(18)
    with pytest.raises(InputError, match=match):
        dens.fit(*random_oriented(rng, 5))


def test_bad_data_raise():
    rng = np.random.default_rng(19)
    p, d = random_oriented(rng, 5)
    dens = OrientedPointDensity(0.01, 0.2)
    with pytest.raises(InputError, match=r"shape \(n, 3\)"):
        dens.fit(p[:, :2], d)
    bad = p.copy()
    bad[2, 1] = np.nan
    with pytest.raises(InputError, match="positions"):
        dens.fit(bad, d)
    with pytest.raises(InputError, match="unit"):
        dens.fit(p, 2 * d)
    with pytest.raises(InputError, match="as many directions as positions"):
        dens.fit(p, d[:4])
    with pytest.raises(InputError, match="zero points"):
        dens.fit(p[:0], d[:0])
    with pytest.raises(InputError, match="weights"):
        dens.fit(p, d, -np.ones(5))
    with pytest.raises(InputError, match="not fitted"):
        dens.score_samples(p, d)
    pose = PoseDensity(0.01, 0.2)
    q = geometry.random_quaternions(5, rng)
    with pytest.raises(InputError, match="unit"):
        pose.fit(p, q * 1.1)
    pose.fit(p, q)
    with pytest.raises(InputError, match="query positions"):
        pose.score_samples(bad, q)
    with pytest.raises(InputError, match="Generator"):
        pose.sample(3, rng=np.random.RandomState(0))  # type: ignore[arg-type]
    with pytest.raises(InputError, match="integer >= 0"):
        pose.sample(-1, rng=rng)
    with pytest.raises(InputError, match="mask"):
        pose.subset(np.ones(4, dtype=bool))


def test_concatenate_rejects_mismatched_parameters():
    rng = np.random.default_rng(20)
    a = OrientedPointDensity(0.01, 0.2).fit(*random_oriented(rng, 5))
    b = OrientedPointDensity(0.02, 0.2).fit(*random_oriented(rng, 5))
    with pytest.raises(InputError, match="does not match"):
        concatenate([a, b])
    with pytest.raises(InputError, match="empty"):
        concatenate([])


def test_scipy_rotation_reference_for_pose_kernel_angle():
    # The paper kernel's orientation factor depends on the rotation angle only:
    # (1 + e^{-2k|t|}) e^{k(|t|-1)} / (1 + e^{-2k}), t = cos(angle / 2).
    rng = np.random.default_rng(21)
    q0 = geometry.random_quaternions(1, rng)
    dens = PoseDensity(0.01, 0.3).fit(np.zeros((1, 3)), q0)
    rotvecs = rng.normal(size=(20, 3)) * 0.3
    rel = Rotation.from_rotvec(rotvecs)
    base = Rotation.from_quat(geometry.xyzw_from_wxyz(q0))
    queries = geometry.wxyz_from_xyzw((base * rel).as_quat())
    got = dens.evaluate_unnormalized(np.zeros((20, 3)), queries)
    k = 4 / 0.3**2
    t = np.cos(rel.magnitude() / 2)
    want = np.exp(k * (t - 1)) * (1 + np.exp(-2 * k * t)) / (1 + np.exp(-2 * k))
    np.testing.assert_allclose(got, want, rtol=1e-10)
